//! Fixtures the test binaries of several crates share, written once: a random replay batch,
//! the fields a config builder refuses, the digest of a short pinned run's evaluation, and an
//! allocation-counting allocator. Only a dev-dependency; nothing in the product links it.

pub mod alloc_count;

use rand::Rng;
use std::path::PathBuf;
use uavnes_learner::extensions::Extensions;
use uavnes_learner::policy_evaluation::{actors_of, all_policies, digest, evaluate_policies};
use uavnes_learner::replay::SampleBatch;
use uavnes_learner::train::Learner;
use uavnes_learner::train::in_process::InProcess;
use uavnes_shared::config::{ConfigBuilder, ConfigError};
use uavnes_shared::{Config, RowLayout};

/// `b` rows of uniform values in [−1, 1), every agent's reward `reward(row)`, each row's γ_row
/// the one-step γ of `c`, uniform weights and probabilities.
pub fn random_batch(
    l: &RowLayout,
    c: &Config,
    rng: &mut impl Rng,
    b: usize,
    reward: impl Fn(&[f32]) -> f32,
) -> SampleBatch {
    let mut batch = SampleBatch::default();
    for _ in 0..b {
        let mut row: Vec<f32> = (0..l.len)
            .map(|_| rng.random::<f32>() * 2.0 - 1.0)
            .collect();
        row[l.discount] = c.maddpg.gamma as f32;
        let r = reward(&row);
        for i in 0..l.dims.n_uavs {
            row[l.reward.start + i] = r;
        }
        batch.rows.extend(row);
    }
    batch.weights = vec![1.0; b];
    batch.indices = vec![0; b];
    batch.keys = vec![0; b];
    batch.probabilities = vec![1.0 / b as f64; b];
    batch
}

/// The largest |a_k − b_k|.
pub fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The fields `builder` with `overrides` refuses, in the order it names them; panics if it
/// builds.
pub fn invalid_fields(mut builder: ConfigBuilder, overrides: &[&str]) -> Vec<String> {
    for o in overrides {
        builder = builder.set(o);
    }
    match builder.build() {
        Err(ConfigError::Invalid(errors)) => errors.into_iter().map(|e| e.field).collect(),
        other => panic!("expected invalid fields for {overrides:?}, got {other:?}"),
    }
}

/// The pinned run: 60 episodes of `c` in process with 2 actor threads at seed 3, then the
/// trained policy and the baselines on 3 evaluation episodes; returns the evaluation's digest
/// and the trained policy's coverage.
pub fn pinned_run_digest(c: &Config, ext: &Extensions, tag: &str) -> (u64, f64) {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("uavnes-digest-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut l = Learner::with_extensions(c.clone(), ext, 3, dir.clone()).unwrap();
    let mut t = InProcess::start(c, &l.spec, &l.actor_shape(), 2, 3);
    l.run(&mut t, 60, |_, _| {}).unwrap();
    t.stop();
    let results = evaluate_policies(
        c,
        &l.spec.env,
        &all_policies(),
        Some(&actors_of(&l)),
        3,
        3,
        |_, _| {},
    )
    .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    (digest(&results), results[0].summary().coverage.mean)
}
