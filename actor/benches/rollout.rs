//! The actor's hot path: one `Rollout::step` of 2 envs of the default scenario (decide with
//! the default actor networks and OU noise, step, write the rows), one-step rows against
//! n-step windows (`maddpg.n_step`), which add a row copy and the window's reward sums.
//! Throughput is rows/s (criterion's elements/s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use uavnes_actor::{ActorNets, Rollout};
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Head, Mlp, MlpShape};
use uavnes_shared::streams::{Stream, rng};
use uavnes_shared::{Config, Dims, RowLayout};

const ENVS: usize = 2;

fn nets(c: &Config) -> ActorNets {
    let d = Dims::from_config(c);
    let mut sizes = vec![d.obs];
    sizes.extend(c.maddpg.actor_hidden.iter().map(|&h| h as usize));
    sizes.push(ACTION_DIM);
    let shape = MlpShape {
        sizes,
        head: Head::Tanh,
    };
    let mut r = rng(1, Stream::Init, 0);
    let params: Vec<f32> = (0..d.n_uavs)
        .flat_map(|_| Mlp::new(shape.clone(), &mut r).params().to_vec())
        .collect();
    ActorNets::from_flat(&shape, d.n_uavs, &params, 1).unwrap()
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("rollout");
    g.throughput(Throughput::Elements(ENVS as u64));
    for n in [1, 3] {
        let cfg = ConfigBuilder::new()
            .set(&format!("maddpg.n_step={n}"))
            .build()
            .unwrap();
        let layout = RowLayout::from_config(&cfg);
        let mut nets = nets(&cfg);
        let spec = uavnes_envsim::EnvSpec::paper(&cfg);
        let mut rollout = Rollout::new(&cfg, &spec, layout.clone(), 0, 1, ENVS);
        let mut rows = vec![0f32; ENVS * layout.len];
        let mut finished = Vec::new();
        g.bench_function(format!("step, n_step {n}"), |b| {
            b.iter(|| {
                rollout.step(&mut nets, black_box(&mut rows), &mut finished);
                finished.clear();
            })
        });
    }
    g.finish();
}

criterion_group!(rollout, benches);
criterion_main!(rollout);
