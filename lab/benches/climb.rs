//! The expected-coverage climb's cost: the observations of `--preset climb` (the claim and the
//! climb appended to o_i), against the paper's o_i on the same state. Throughput is
//! observations of the whole fleet per second (criterion's elements/s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use uavnes_envsim::{Action, Env, Policy};

fn benches(c: &mut Criterion) {
    // After 40 steps of the climb teacher, so that the UAVs are near their claims and the
    // climb searches.
    let climb_cfg = uavnes_lab::config_builder()
        .preset("climb")
        .and_then(|b| b.build())
        .expect("the climb preset");
    let mut climb_env = uavnes_lab::env(&climb_cfg);
    climb_env.reset(1);
    let mut teacher = uavnes_lab::teacher_policy(&climb_cfg).expect("o_i carries the claim");
    let mut acts = [Action::default(); 3];
    for _ in 0..40 {
        teacher.act(&climb_env, &mut acts);
        climb_env.step(&acts);
    }
    let mut paper_env = Env::new(&climb_cfg);
    paper_env.reset(1);
    let mut g = c.benchmark_group("env");
    g.throughput(Throughput::Elements(1));
    let mut climb_obs = vec![0f32; climb_env.dims.obs * climb_env.dims.n_uavs];
    g.bench_function("observations_climb", |b| {
        b.iter(|| climb_env.observations(black_box(&mut climb_obs)))
    });
    let mut obs = vec![0f32; paper_env.dims.obs * paper_env.dims.n_uavs];
    g.bench_function("observations", |b| {
        b.iter(|| paper_env.observations(black_box(&mut obs)))
    });
    g.finish();
}

criterion_group!(climb, benches);
criterion_main!(climb);
