//! `Rollout` rows against the environment stepped by hand: one row per env step, carrying o_t,
//! a_t, r_t and o_{t+1}; with `maddpg.n_step = n`, a row spans n steps, cut short at the
//! episode's end, and no step's row is lost or doubled. The evaluation policy acts on each o_i
//! without noise.

use uavnes_actor::rollout::train_episode_seed;
use uavnes_actor::{ActorNets, Decentralised, Rollout};
use uavnes_envsim::{Action, Env, EnvSpec, Policy};
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Head, Mlp, MlpShape};
use uavnes_shared::streams::{Stream, rng};
use uavnes_shared::{Config, Dims, RowLayout};

const RUN_SEED: u64 = 17;

fn config(n_step: u32) -> Config {
    ConfigBuilder::new()
        .set("users.count=40")
        .set("uav.count=2")
        .set("episode.steps=12")
        .set("maddpg.gamma=0.9")
        .set(&format!("maddpg.n_step={n_step}"))
        .build()
        .unwrap()
}

/// Random actor networks (seeded): actions that vary with o_i.
fn nets(c: &Config) -> ActorNets {
    let d = Dims::from_config(c);
    let shape = MlpShape {
        sizes: vec![d.obs, 16, ACTION_DIM],
        head: Head::Tanh,
    };
    let mut r = rng(RUN_SEED, Stream::Init, 0);
    let params: Vec<f32> = (0..d.n_uavs)
        .flat_map(|_| Mlp::new(shape.clone(), &mut r).params().to_vec())
        .collect();
    ActorNets::from_flat(&shape, d.n_uavs, &params, 1).unwrap()
}

/// One step of an episode stepped by hand: o_t, a_t, r_t, o_{t+1}.
struct Step {
    obs: Vec<f32>,
    raw: Vec<[f32; 3]>,
    reward: Vec<f64>,
    next: Vec<f32>,
}

fn by_hand(c: &Config, nets: &mut ActorNets, episode: u64) -> Vec<Step> {
    let d = Dims::from_config(c);
    let mut env = Env::new(c);
    env.reset(train_episode_seed(RUN_SEED, 0, episode));
    (0..c.episode.steps)
        .map(|_| {
            let mut obs = vec![0.0; d.n_uavs * d.obs];
            env.observations(&mut obs);
            let mut raw = vec![[0.0f32; 3]; d.n_uavs];
            let mut actions = vec![Action::default(); d.n_uavs];
            for i in 0..d.n_uavs {
                nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut raw[i]);
                actions[i] = env.limits.from_tanh(raw[i]);
            }
            env.step(&actions);
            let reward = env.rewards().to_vec();
            let mut next = vec![0.0; d.n_uavs * d.obs];
            env.observations(&mut next);
            Step {
                obs,
                raw,
                reward,
                next,
            }
        })
        .collect()
}

/// The row of step `t` spanning `span` steps of `episode`.
fn assert_row(
    c: &Config,
    l: &RowLayout,
    row: &[f32],
    episode: &[Step],
    t: usize,
    span: usize,
    what: &str,
) {
    let g = c.maddpg.gamma;
    let last = &episode[t + span - 1];
    assert_eq!(&row[l.obs.clone()], &episode[t].obs[..], "{what}: o_t");
    assert_eq!(
        &row[l.next_obs.clone()],
        &last.next[..],
        "{what}: o' after {span} steps"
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
            "{what}, agent {i}: reward {r}, Σ γ^m r = {want}"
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
fn one_step_rows_are_the_env_stepped_by_hand() {
    let c = config(1);
    let layout = RowLayout::from_config(&c);
    let mut nets = nets(&c);
    let mut rollout = Rollout::new(&c, &EnvSpec::paper(&c), layout.clone(), 0, RUN_SEED, 1);
    rollout.set_explore(false);
    let episode = by_hand(&c, &mut nets, 0);
    let mut row = vec![0.0; layout.len];
    let mut finished = Vec::new();
    for t in 0..episode.len() {
        rollout.step(&mut nets, &mut row, &mut finished);
        assert_row(&c, &layout, &row, &episode, t, 1, &format!("step {t}"));
    }
    assert_eq!(finished.len(), 1, "one episode of T = 12 steps");
    assert_eq!(rollout.steps_per_batch(256), 256, "one env: a row per step");
}

#[test]
fn an_n_step_row_spans_n_steps_cut_at_the_episode_end_and_none_is_lost() {
    let n = 3;
    let c = config(n);
    let layout = RowLayout::from_config(&c);
    let mut nets = nets(&c);
    let mut rollout = Rollout::new(&c, &EnvSpec::paper(&c), layout.clone(), 0, RUN_SEED, 1);
    rollout.set_explore(false);
    let episodes = [by_hand(&c, &mut nets, 0), by_hand(&c, &mut nets, 1)];
    let steps = episodes[0].len();
    assert_eq!(steps, 12);
    let mut row = vec![0.0; layout.len];
    let mut finished = Vec::new();
    let n = n as usize;
    // What each of the first 2·12 + 2 steps hands out: the run's first n − 1 steps their own
    // one-step rows, then step t − (n − 1)'s n-step row, the end of an episode's window cut
    // short, its last n − 1 rows during the next episode's first steps.
    let mut expected: Vec<(usize, usize, usize)> = (0..n - 1).map(|t| (0, t, 1)).collect();
    for e in 0..episodes.len() {
        expected.extend((0..steps).map(|t| (e, t, n.min(steps - t))));
    }
    assert_eq!(expected.len(), 2 * steps + n - 1);
    for (k, &(e, t, span)) in expected.iter().enumerate() {
        rollout.step(&mut nets, &mut row, &mut finished);
        assert_row(
            &c,
            &layout,
            &row,
            &episodes[e],
            t,
            span,
            &format!("call {k}: episode {e}, step {t}, {span} steps"),
        );
    }
    assert_eq!(finished.len(), 2);
}

#[test]
fn the_evaluation_policy_acts_on_each_observation_without_noise() {
    let c = config(1);
    let d = Dims::from_config(&c);
    let mut reference = nets(&c);
    let mut policy = Decentralised::new(nets(&c), d.obs);
    let mut env = Env::new(&c);
    env.reset(5);
    policy.reset(&env, 5);
    let mut actions = vec![Action::default(); d.n_uavs];
    let mut o = vec![0.0; d.obs];
    let mut raw = [0.0f32; 3];
    let mut changed = 0;
    let mut previous = actions.clone();
    for t in 0..c.episode.steps {
        policy.act(&env, &mut actions);
        for (i, a) in actions.iter().enumerate() {
            env.observation(i, &mut o);
            reference.act(i, &o, &mut raw);
            assert_eq!(*a, env.limits.from_tanh(raw), "step {t}, UAV {i}");
        }
        changed += usize::from(t > 0 && previous != actions);
        previous.clone_from(&actions);
        env.step(&actions);
    }
    assert!(changed > 0, "the actions change with the observations");
}
