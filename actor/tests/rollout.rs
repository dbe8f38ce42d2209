//! `Rollout` rows against the environment stepped by hand: with `maddpg.action_repeat = k`, one
//! row per decision, holding its action k steps and carrying r = Σ_{j<k} γ^j r_{t+j} and o_{t+k};
//! the evaluation policy holds its decisions likewise. With `maddpg.n_step = n`, a row spans n
//! decisions, cut short at the episode's end, and no decision's row is lost or doubled.

use uavnes_actor::rollout::train_episode_seed;
use uavnes_actor::{ActorNets, Decentralised, Rollout};
use uavnes_envsim::{Action, Env, Policy};
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Head, Mlp, MlpShape, Norm};
use uavnes_shared::streams::{Stream, rng};
use uavnes_shared::{ActorMap, Config, Dims, RowLayout};

const RUN_SEED: u64 = 17;

fn config(action_repeat: u32) -> Config {
    config_n(action_repeat, 1)
}

fn config_n(action_repeat: u32, n_step: u32) -> Config {
    ConfigBuilder::new()
        .set("users.count=40")
        .set("uav.count=2")
        .set("episode.steps=12")
        .set("maddpg.gamma=0.9")
        .set(&format!("maddpg.action_repeat={action_repeat}"))
        .set(&format!("maddpg.n_step={n_step}"))
        .build()
        .unwrap()
}

/// Random actor networks (seeded): decisions that vary with o_i.
fn nets(c: &Config) -> ActorNets {
    let d = Dims::from_config(c);
    let shape = MlpShape {
        sizes: vec![d.obs, 16, ACTION_DIM],
        head: Head::Tanh,
        norm: Norm::None,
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

/// One decision of an episode stepped by hand: o_t, a_t, its Σ_{j<k} γ^j r and o after it.
struct Decision {
    obs: Vec<f32>,
    raw: Vec<[f32; 3]>,
    reward: Vec<f64>,
    next: Vec<f32>,
}

fn by_hand(c: &Config, nets: &mut ActorNets, episode: u64) -> Vec<Decision> {
    let d = Dims::from_config(c);
    let k = c.maddpg.action_repeat;
    let mut env = Env::new(c);
    env.reset(train_episode_seed(RUN_SEED, 0, episode));
    (0..c.episode.steps / k)
        .map(|_| {
            let mut obs = vec![0.0; d.n_uavs * d.obs];
            env.observations(&mut obs);
            let mut raw = vec![[0.0f32; 3]; d.n_uavs];
            let mut actions = vec![Action::default(); d.n_uavs];
            for i in 0..d.n_uavs {
                nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut raw[i]);
                actions[i] = env.limits.from_tanh(raw[i]);
            }
            let mut reward = vec![0.0f64; d.n_uavs];
            for j in 0..k {
                env.step(&actions);
                for (i, r) in env.rewards().iter().enumerate() {
                    reward[i] += c.maddpg.gamma.powi(j as i32) * r;
                }
            }
            let mut next = vec![0.0; d.n_uavs * d.obs];
            env.observations(&mut next);
            Decision {
                obs,
                raw,
                reward,
                next,
            }
        })
        .collect()
}

/// The row of decision `t` spanning `span` decisions of `episode`.
fn assert_row(
    c: &Config,
    l: &RowLayout,
    row: &[f32],
    episode: &[Decision],
    t: usize,
    span: usize,
    what: &str,
) {
    let g = c.maddpg.gamma.powi(c.maddpg.action_repeat as i32);
    let last = &episode[t + span - 1];
    assert_eq!(&row[l.obs.clone()], &episode[t].obs[..], "{what}: o_t");
    assert_eq!(
        &row[l.next_obs.clone()],
        &last.next[..],
        "{what}: o' after {span} decisions"
    );
    for i in 0..l.dims.n_uavs {
        assert_eq!(
            &row[l.agent_action(i)],
            &episode[t].raw[i][..],
            "{what}: a_{i}"
        );
        let want: f64 = (0..span)
            .map(|m| g.powi(m as i32) * episode[t + m].reward[i])
            .sum();
        let r = f64::from(row[l.reward.start + i]);
        assert!(
            (r - want).abs() < 1e-5,
            "{what}, agent {i}: reward {r}, Σ γ^(km) R = {want}"
        );
    }
    let discount = f64::from(row[l.discount]);
    assert!(
        (discount - g.powi(span as i32)).abs() < 1e-6,
        "{what}: γ_row {discount}"
    );
    assert_eq!(
        row[l.done] == 1.0,
        t + span == episode.len(),
        "{what}: done"
    );
}

#[test]
fn an_n_step_row_spans_n_decisions_cut_at_the_episode_end_and_none_is_lost() {
    let (k, n) = (2, 3);
    let c = config_n(k, n);
    let layout = RowLayout::from_config(&c);
    let mut nets = nets(&c);
    let mut rollout = Rollout::new(&c, layout.clone(), 0, RUN_SEED, 1);
    rollout.set_explore(false);
    let episodes = [by_hand(&c, &mut nets, 0), by_hand(&c, &mut nets, 1)];
    let decisions = episodes[0].len();
    assert_eq!(decisions, 6);
    let mut row = vec![0.0; layout.len];
    let mut finished = Vec::new();
    let n = n as usize;
    // What each of the first 2·6 + 2 steps hands out: the run's first n − 1 decisions their
    // own one-step rows, then decision t − (n − 1)'s n-step row, the end of an episode's window
    // cut short, its last n − 1 rows during the next episode's first decisions.
    let mut expected: Vec<(usize, usize, usize)> = (0..n - 1).map(|t| (0, t, 1)).collect();
    for e in 0..episodes.len() {
        expected.extend((0..decisions).map(|t| (e, t, n.min(decisions - t))));
    }
    assert_eq!(expected.len(), 2 * decisions + n - 1);
    for (step, &(e, t, span)) in expected.iter().enumerate() {
        rollout.step(&mut nets, &mut row, &mut finished);
        assert_row(
            &c,
            &layout,
            &row,
            &episodes[e],
            t,
            span,
            &format!("step {step}: episode {e}, decision {t}, {span} decisions"),
        );
    }
    assert_eq!(finished.len(), 2);
}

#[test]
fn one_step_rows_discount_by_one_decision() {
    let c = config_n(3, 1);
    let layout = RowLayout::from_config(&c);
    let mut nets = nets(&c);
    let mut rollout = Rollout::new(&c, layout.clone(), 0, RUN_SEED, 1);
    rollout.set_explore(false);
    let episode = by_hand(&c, &mut nets, 0);
    let mut row = vec![0.0; layout.len];
    for t in 0..episode.len() {
        rollout.step(&mut nets, &mut row, &mut Vec::new());
        assert_row(&c, &layout, &row, &episode, t, 1, &format!("decision {t}"));
    }
}
