//! Do the trained critics rate a step towards the claimed target as the environment does?
//! For states of evaluation episodes under the trained actors (a run with
//! `observation.claim`), each agent more than 30 m from its claimed target takes one
//! full-speed step towards it, or away from it; then every agent follows its actor for 60
//! steps. The branches run on copies of the environment with the same random numbers, so the
//! return difference G_towards − G_away is the one step's true effect. The probe compares it
//! with the critic's Q_towards − Q_away, and reports how the actors' headings and the critics'
//! action gradients line up with the target. docs/experiments.md (session 8) has the numbers.
//!
//! `cargo run --release -p uavnes-learner --example claim_probe RUN_DIR [EPISODES]`
//! (default 10).

use anyhow::{Context, bail};
use std::path::PathBuf;
use uavnes_actor::ActorNets;
use uavnes_envsim::afterstate::Afterstate;
use uavnes_envsim::{Action, Env};
use uavnes_learner::train::{Learner, checkpoint};
use uavnes_shared::config::CriticInput;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Mlp};

/// Steps each branch runs after the probed step.
const HORIZON: u32 = 60;
/// The probed steps of each episode.
const PROBED_STEPS: [u32; 4] = [5, 20, 35, 50];
/// Targets nearer than this are reached: no direction to probe.
const MIN_DISTANCE_M: f64 = 30.0;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .context("usage: claim_probe RUN_DIR [EPISODES]")?,
    );
    let episodes: u64 = args
        .next()
        .map_or(Ok(10), |s| s.parse())
        .context("EPISODES")?;
    let trained = checkpoint::load_actors(&dir)?;
    let c = trained.config.clone();
    if !c.observation.claim || c.maddpg.critic_input != CriticInput::JointObservations {
        bail!("claim_probe needs a run with observation.claim and joint-observation critics");
    }
    if c.maddpg.action_repeat != 1 {
        bail!("claim_probe moves one step's action; this run holds decisions");
    }
    let mut learner = Learner::new(c.clone(), trained.run_seed, dir.clone())?;
    checkpoint::load(&dir, &mut learner)?;
    let critics: Vec<&Mlp> = learner.maddpg.critics.iter().map(|q| &q.net).collect();
    let afterstate = Afterstate::from_config(&c);
    let mut nets = ActorNets::from_flat(&trained.shape, trained.map, &trained.params, 1)?;
    let mut env = Env::new(&c);
    let d = env.dims;
    let n = d.n_uavs;
    let half_width_m = uavnes_envsim::layout::Layout::new(&c.layout).half_width_m;
    let offset_code = uavnes_envsim::observation::OffsetCode {
        half_width_m,
        offset_scale_m: c.observation.offset_scale_m,
    };
    let mut cache = Cache::new();
    let critic_row = |obs: &[f32], acts: &[[f32; 3]]| -> Vec<f32> {
        let flat: Vec<f32> = acts.iter().flatten().copied().collect();
        let mut x = Vec::new();
        match &afterstate {
            Some(af) => af.critic_row(obs, &flat, &mut x),
            None => x.extend(obs.iter().chain(&flat)),
        }
        x
    };
    let policy = |env: &Env, nets: &mut ActorNets, obs: &mut [f32]| -> Vec<[f32; 3]> {
        env.observations(obs);
        (0..n)
            .map(|i| {
                let mut a = [0f32; 3];
                nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut a);
                a
            })
            .collect()
    };
    let rollout = |mut env: Env, first: &[[f32; 3]], i: usize, nets: &mut ActorNets| -> f64 {
        let mut o = vec![0f32; n * d.obs];
        let (mut g, mut discount) = (0.0, 1.0);
        let mut acts = first.to_vec();
        for _ in 0..HORIZON {
            let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
            let done = env.step(&actions).done;
            g += discount * env.rewards()[i];
            discount *= c.maddpg.gamma;
            if done {
                break;
            }
            acts = policy(&env, nets, &mut o);
        }
        g
    };

    let mut obs = vec![0f32; n * d.obs];
    let (mut q_diff, mut g_diff) = (Vec::new(), Vec::new());
    let (mut heading_cos, mut gradient_cos) = (0.0f64, 0.0f64);
    for e in 0..episodes {
        env.reset(1_000_000 + e);
        loop {
            let acts = policy(&env, &mut nets, &mut obs);
            if PROBED_STEPS.contains(&env.t()) {
                for i in 0..n {
                    let o = &obs[i * d.obs..(i + 1) * d.obs];
                    let claim = &o[d.obs - 3..];
                    let offset_m = offset_code.decode((f64::from(claim[0]), f64::from(claim[1])));
                    let distance_m = offset_m[0].hypot(offset_m[1]);
                    if claim[2] == 0.0 || distance_m < MIN_DISTANCE_M {
                        continue;
                    }
                    let unit = [
                        (offset_m[0] / distance_m) as f32,
                        (offset_m[1] / distance_m) as f32,
                    ];
                    let step = |sign: f32| {
                        let mut b = acts.clone();
                        b[i][0] = sign * unit[0];
                        b[i][1] = sign * unit[1];
                        b
                    };
                    let q = |a: &[[f32; 3]], cache: &mut Cache| {
                        f64::from(critics[i].forward(&critic_row(&obs, a), 1, cache)[0])
                    };
                    q_diff.push(q(&step(1.0), &mut cache) - q(&step(-1.0), &mut cache));
                    g_diff.push(
                        rollout(env.clone(), &step(1.0), i, &mut nets)
                            - rollout(env.clone(), &step(-1.0), i, &mut nets),
                    );
                    // The actor's heading and the critic's dQ/da_i (x, y) against the target.
                    let a = acts[i];
                    heading_cos += f64::from(cos(&[a[0], a[1]], &unit));
                    let x = critic_row(&obs, &acts);
                    critics[i].forward(&x, 1, &mut cache);
                    let mut g = vec![0f32; x.len()];
                    critics[i].backward_input(&mut cache, &[1.0], 0..x.len(), &mut g);
                    let a_at = x.len() - n * ACTION_DIM + i * ACTION_DIM;
                    let mut d_a = [g[a_at], g[a_at + 1], g[a_at + 2]];
                    if let Some(af) = &afterstate {
                        af.chain(&x, &g, i, &mut d_a);
                    }
                    gradient_cos += f64::from(cos(&[d_a[0], d_a[1]], &unit));
                }
            }
            let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
            if env.step(&actions).done {
                break;
            }
        }
    }
    let k = q_diff.len().max(1) as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / k;
    let towards_wins = g_diff.iter().filter(|&&g| g > 0.0).count() as f64 / k;
    println!(
        "{} probes: a step towards the claimed target beats one away in {:.1} % of states \
         (G_towards − G_away {:+.4}); the critics say {:+.4}; correlation {:.3}; \
         mean cos(heading, target) {:+.3}; mean cos(dQ/da, target) {:+.3}",
        q_diff.len(),
        100.0 * towards_wins,
        mean(&g_diff),
        mean(&q_diff),
        correlation(&q_diff, &g_diff),
        heading_cos / k,
        gradient_cos / k,
    );
    Ok(())
}

fn cos(a: &[f32; 2], b: &[f32; 2]) -> f32 {
    let norm = a[0].hypot(a[1]) * b[0].hypot(b[1]);
    if norm > 0.0 {
        (a[0] * b[0] + a[1] * b[1]) / norm
    } else {
        0.0
    }
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let k = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / k, b.iter().sum::<f64>() / k);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}
