//! Do the trained critics rate a step towards the claimed target as the environment does?
//! For states of evaluation episodes under the trained actors (a run with
//! `lab.claim`), each agent more than 30 m from its claimed target takes one
//! full-speed step towards it, or away from it; then every agent follows its actor for 60
//! steps. The branches run on copies of the environment with the same random numbers, so the
//! return difference G_towards − G_away is the one step's true effect. The probe compares it
//! with the critic's Q_towards − Q_away, and reports how the actors' headings and the critics'
//! action gradients line up with the target. docs/experiments.md, "What the critics say
//! about a step towards the target", has the numbers.
//!
//! `cargo run --release -p uavnes-lab --features probes --example claim_probe RUN_DIR [EPISODES]`
//! (default 10).

mod probe;

use anyhow::bail;
use probe::{TrainedRun, rollout};
use uavnes_lab::LabConfig;
use uavnes_lab::claim::ClaimPart;
use uavnes_shared::nn::Cache;

/// Targets nearer than this are reached: no direction to probe.
const MIN_DISTANCE_M: f64 = 30.0;

fn main() -> anyhow::Result<()> {
    let (dir, episodes, _) = probe::run_and_episodes("claim_probe RUN_DIR [EPISODES]")?;
    let mut run = TrainedRun::load(&dir, "claim_probe")?;
    let c = run.config.clone();
    let lab = LabConfig::of(&c);
    if !lab.claim {
        bail!("claim_probe needs a run with lab.claim: o_i must carry the target");
    }
    let d = run.learner.layout.dims;
    let claim_at = run
        .learner
        .spec
        .env
        .obs
        .range(ClaimPart::NAME)
        .expect("o_i carries the claim");
    let claim_part = uavnes_lab::claim_part(&c, &lab);
    let gamma = c.maddpg.gamma;
    let mut cache = Cache::new();
    let (mut q_diff, mut g_diff) = (Vec::new(), Vec::new());
    let (mut heading_cos, mut gradient_cos) = (0.0f64, 0.0f64);
    probe::each_probed_state(&mut run, episodes, |run, env, obs, acts, i| {
        let at = i * d.obs + claim_at.start;
        let Some((offset_m, _)) = claim_part.target(&obs[at..at + ClaimPart::LEN]) else {
            return;
        };
        let distance_m = offset_m[0].hypot(offset_m[1]);
        if distance_m < MIN_DISTANCE_M {
            return;
        }
        let unit = [
            (offset_m[0] / distance_m) as f32,
            (offset_m[1] / distance_m) as f32,
        ];
        let step_to = |sign: f32| {
            let mut b = acts.to_vec();
            b[i][0] = sign * unit[0];
            b[i][1] = sign * unit[1];
            b
        };
        let (towards, away) = (step_to(1.0), step_to(-1.0));
        let mut q = |a: &[[f32; 3]]| {
            f64::from(run.q_and_gradient(i, &run.critic_row(obs, a), &mut cache).0)
        };
        q_diff.push(q(&towards) - q(&away));
        g_diff.push(
            rollout(env.clone(), &towards, i, &mut run.nets, gamma)
                - rollout(env.clone(), &away, i, &mut run.nets, gamma),
        );
        // The actor's heading and the critic's dQ/da_i (x, y) against the target.
        let a = acts[i];
        heading_cos += f64::from(cos([a[0], a[1]], unit));
        let (_, grad) = run.q_and_gradient(i, &run.critic_row(obs, acts), &mut cache);
        gradient_cos += f64::from(cos([grad[0], grad[1]], unit));
    });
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

fn cos(a: [f32; 2], b: [f32; 2]) -> f32 {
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
