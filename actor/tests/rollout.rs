//! `Rollout` rows against the environment stepped by hand: with `maddpg.action_repeat = k`, one
//! row per decision, holding its action k steps and carrying r = Σ_{j<k} γ^j r_{t+j} and o_{t+k};
//! the evaluation policy holds its decisions likewise.

use uavnes_actor::rollout::train_episode_seed;
use uavnes_actor::{ActorNets, Decentralised, Rollout};
use uavnes_envsim::{Action, Env, Policy};
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Head, Mlp, MlpShape};
use uavnes_shared::streams::{Stream, rng};
use uavnes_shared::{ActorMap, Config, Dims, RowLayout};

const RUN_SEED: u64 = 17;

fn config(action_repeat: u32) -> Config {
    ConfigBuilder::new()
        .set("users.count=40")
        .set("uav.count=2")
        .set("episode.steps=12")
        .set("maddpg.gamma=0.9")
        .set(&format!("maddpg.action_repeat={action_repeat}"))
        .build()
        .unwrap()
}

/// Random actor networks (seeded): decisions that vary with o_i.
fn nets(c: &Config) -> ActorNets {
    let d = Dims::from_config(c);
    let shape = MlpShape {
        sizes: vec![d.obs, 16, ACTION_DIM],
        head: Head::Tanh,
    };
    let map = ActorMap::from_config(c);
    let mut r = rng(RUN_SEED, Stream::Init, 0);
    let params: Vec<f32> = (0..map.n_nets())
        .flat_map(|_| Mlp::new(shape.clone(), &mut r).params().to_vec())
        .collect();
    ActorNets::from_flat(&shape, map, &params, 1).unwrap()
}

#[test]
fn a_held_decision_is_one_row_with_the_discounted_reward_of_its_steps() {
    let k = 3;
    let c = config(k);
    let layout = RowLayout::from_config(&c);
    let d = layout.dims;
    let mut nets = nets(&c);
    let mut rollout = Rollout::new(&c, layout.clone(), 0, RUN_SEED, 1);
    rollout.set_explore(false);
    // The same episode by hand.
    let mut env = Env::new(&c);
    env.reset(train_episode_seed(RUN_SEED, 0, 0));
    let mut obs = vec![0.0; d.n_uavs * d.obs];
    let mut raw = vec![[0.0f32; 3]; d.n_uavs];
    let mut row = vec![0.0; layout.len];
    let mut finished = Vec::new();
    let decisions = c.episode.steps / k;
    for decision in 0..decisions {
        env.observations(&mut obs);
        let mut actions = vec![Action::default(); d.n_uavs];
        for i in 0..d.n_uavs {
            nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut raw[i]);
            actions[i] = env.limits.from_tanh(raw[i]);
        }
        let mut ret = vec![0.0f64; d.n_uavs];
        let mut done = false;
        for j in 0..k {
            done = env.step(&actions).done;
            for (i, r) in env.rewards().iter().enumerate() {
                ret[i] += 0.9f64.powi(j as i32) * r;
            }
        }
        rollout.step(&mut nets, &mut row, &mut finished);
        assert_eq!(
            &row[layout.obs.clone()],
            &obs[..],
            "decision {decision}: o_t"
        );
        for i in 0..d.n_uavs {
            assert_eq!(&row[layout.agent_action(i)], &raw[i][..], "a_{i}");
            let r = row[layout.reward.start + i];
            assert!(
                (f64::from(r) - ret[i]).abs() < 1e-5,
                "decision {decision}, agent {i}: row reward {r}, Σ γ^j r = {}",
                ret[i]
            );
        }
        let mut next = vec![0.0; d.n_uavs * d.obs];
        env.observations(&mut next);
        assert_eq!(&row[layout.next_obs.clone()], &next[..], "o_(t+k)");
        assert_eq!(row[layout.done] == 1.0, done, "decision {decision}: done");
        assert_eq!(
            done,
            decision + 1 == decisions,
            "done on the last decision only"
        );
    }
    assert_eq!(finished.len(), 1, "one episode of T = 12 steps in 4 rows");
    assert_eq!(
        rollout.decisions_per_batch(256),
        256 / 3,
        "a batch spans the env time of 256 one-step rows"
    );
}

#[test]
fn the_evaluation_policy_holds_each_decision_for_k_steps() {
    let k = 4;
    let c = config(k);
    let d = Dims::from_config(&c);
    let mut reference = nets(&c);
    let mut policy = Decentralised::new(nets(&c), d.obs, k);
    let mut env = Env::new(&c);
    env.reset(5);
    policy.reset(&env, 5);
    let mut actions = vec![Action::default(); d.n_uavs];
    let mut decided = actions.clone();
    let mut o = vec![0.0; d.obs];
    let mut raw = [0.0f32; 3];
    let mut changed = 0;
    for t in 0..c.episode.steps {
        policy.act(&env, &mut actions);
        if t % k == 0 {
            let previous = decided.clone();
            for (i, a) in decided.iter_mut().enumerate() {
                env.observation(i, &mut o);
                reference.act(i, &o, &mut raw);
                *a = env.limits.from_tanh(raw);
            }
            changed += usize::from(t > 0 && previous != decided);
        }
        assert_eq!(
            actions,
            decided,
            "step {t}: the decision of step {}",
            t - t % k
        );
        env.step(&actions);
    }
    assert!(changed > 0, "the decisions change between holds");
}
