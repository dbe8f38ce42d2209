//! Hot paths of the environment: one step, a VecEnv of 16, observation building, one Greedy
//! decision. Throughput is reported as steps/s (criterion's elements/s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use uavnes_envsim::baselines::{Greedy, Policy};
use uavnes_envsim::{Action, Env, EnvSpec, StepInfo, VecEnv};
use uavnes_shared::Config;

fn actions() -> [Action; 3] {
    [
        Action {
            v_mps: [12.0, -5.0],
            power_w: 0.6,
        },
        Action {
            v_mps: [-20.0, 3.0],
            power_w: 0.9,
        },
        Action {
            v_mps: [0.0, 15.0],
            power_w: 0.4,
        },
    ]
}

fn benches(c: &mut Criterion) {
    let cfg = Config::default_scenario();
    let a = actions();

    let mut g = c.benchmark_group("env");
    g.throughput(Throughput::Elements(1));
    let mut env = Env::new(&cfg);
    env.reset(1);
    let mut seed = 1;
    g.bench_function("step", |b| {
        b.iter(|| {
            let info = env.step(black_box(&a));
            if info.done {
                seed += 1;
                env.reset(seed);
            }
            info
        })
    });
    let mut obs = vec![0f32; env.dims.obs * env.dims.n_uavs];
    let mut state = vec![0f32; env.dims.state];
    g.bench_function("observations+global_state", |b| {
        b.iter(|| {
            env.observations(black_box(&mut obs));
            env.global_state(black_box(&mut state));
        })
    });
    let mut greedy = Greedy::new(&cfg);
    greedy.reset(&env, 0);
    let mut out = [Action::default(); 3];
    g.bench_function("greedy_decision", |b| {
        b.iter(|| greedy.act(black_box(&env), &mut out))
    });
    g.finish();

    let mut g = c.benchmark_group("vec_env");
    g.throughput(Throughput::Elements(16));
    let mut venv = VecEnv::new(&cfg, &EnvSpec::paper(&cfg), 16);
    for e in 0..16 {
        venv.reset(e, e as u64);
    }
    let all: Vec<Action> = (0..16).flat_map(|_| a).collect();
    let mut infos = vec![StepInfo::default(); 16];
    let mut next = 16u64;
    g.bench_function("step_16", |b| {
        b.iter(|| {
            venv.step(black_box(&all), &mut infos);
            for (e, info) in infos.iter().enumerate() {
                if info.done {
                    venv.reset(e, next);
                    next += 1;
                }
            }
        })
    });
    g.finish();
}

criterion_group!(envsim, benches);
criterion_main!(envsim);
