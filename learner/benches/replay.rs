//! Prioritized replay at the default size: 65 536 rows of the default joint transition (284 f32
//! with the joint-observation critic; `RowLayout::from_config`), filled before timing, so every insert overwrites and every sample walks a full
//! tree. Shapes: a 64-row actor message in, a 256- and a 1024-row minibatch out, 256 priorities
//! back.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;
use uavnes_learner::replay::{Replay, SampleBatch};
use uavnes_shared::config::Replay as ReplayConfig;
use uavnes_shared::{Config, RowLayout};

fn row_len() -> usize {
    RowLayout::from_config(&Config::default_scenario()).len
}

const CAPACITY: u32 = 65_536;
const MESSAGE_ROWS: usize = 64;

fn filled() -> Replay {
    let cfg = ReplayConfig {
        capacity: CAPACITY,
        alpha: 0.6,
        beta_start: 0.4,
        beta_end: 1.0,
        beta_episodes: 25_000,
        epsilon: 1e-6,
    };
    let mut replay = Replay::new(row_len(), &cfg);
    let message: Vec<f32> = (0..MESSAGE_ROWS * row_len())
        .map(|i| i as f32 * 1e-3)
        .collect();
    while replay.len() < replay.capacity() {
        replay.insert(&message).unwrap();
    }
    // Spread priorities over four decades so the tree is not flat.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let keys: Vec<u64> = (0..u64::from(CAPACITY))
        .map(|s| replay.key_of(s as usize))
        .collect();
    let prios: Vec<f64> = keys
        .iter()
        .map(|_| 10f64.powf(rng.random_range(-2.0..2.0)))
        .collect();
    replay.update_priorities(&keys, &prios).unwrap();
    replay
}

fn bench(c: &mut Criterion) {
    let mut replay = filled();
    eprintln!(
        "replay memory at {CAPACITY} × {} f32: {} B ({:.1} MiB)",
        row_len(),
        replay.memory_bytes(),
        replay.memory_bytes() as f64 / (1024.0 * 1024.0)
    );
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);

    let message: Vec<f32> = (0..MESSAGE_ROWS * row_len()).map(|i| i as f32).collect();
    let mut g = c.benchmark_group("replay");
    g.throughput(Throughput::Elements(MESSAGE_ROWS as u64));
    g.bench_function("insert_64_rows", |b| {
        b.iter(|| replay.insert(black_box(&message)).unwrap())
    });

    for batch in [256usize, 1024] {
        let mut out = SampleBatch::with_capacity(batch, row_len());
        g.throughput(Throughput::Elements(batch as u64));
        g.bench_function(format!("sample_{batch}"), |b| {
            b.iter(|| {
                replay.sample(batch, 0.4, &mut rng, &mut out).unwrap();
                black_box(&out.rows);
            })
        });
    }

    let mut out = SampleBatch::with_capacity(256, row_len());
    replay.sample(256, 0.4, &mut rng, &mut out).unwrap();
    let keys = out.keys.clone();
    let prios: Vec<f64> = (0..256).map(|_| rng.random_range(1e-3..10.0)).collect();
    g.throughput(Throughput::Elements(256));
    g.bench_function("update_priorities_256", |b| {
        b.iter(|| {
            replay
                .update_priorities(black_box(&keys), black_box(&prios))
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
