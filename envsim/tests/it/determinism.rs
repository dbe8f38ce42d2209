//! Same seed → identical trajectories; different seed → different ones.

use uavnes_envsim::baselines;
use uavnes_envsim::{Action, Env};
use uavnes_shared::Config;

fn trajectory(seed: u64, policy: &str) -> Vec<u64> {
    let c = Config::default_scenario();
    let mut env = Env::new(&c);
    let mut p = baselines::by_name(policy, &c).unwrap();
    env.reset(seed);
    p.reset(&env, seed);
    let mut actions = vec![Action::default(); 3];
    let mut obs = vec![0f32; env.dims.obs];
    let mut trace = Vec::new();
    loop {
        p.act(&env, &mut actions);
        let info = env.step(&actions);
        env.observation(0, &mut obs);
        trace.extend(obs.iter().map(|x| u64::from(x.to_bits())));
        trace.push(info.coverage.to_bits());
        trace.push(info.gbs_energy_j.to_bits());
        if info.done {
            return trace;
        }
    }
}

#[test]
fn same_seed_same_trajectory() {
    for policy in ["random", "knn", "greedy"] {
        assert_eq!(trajectory(7, policy), trajectory(7, policy), "{policy}");
    }
}

#[test]
fn different_seed_different_trajectory() {
    assert_ne!(trajectory(7, "random"), trajectory(8, "random"));
}

#[test]
fn reset_is_a_clean_start() {
    // An env reused after other episodes behaves exactly like a fresh one.
    let c = Config::default_scenario();
    let mut used = Env::new(&c);
    used.reset(3);
    used.step(
        &[Action {
            v_mps: [5.0, 5.0],
            power_w: 1.0,
        }; 3],
    );
    used.reset(11);
    let mut fresh = Env::new(&c);
    fresh.reset(11);
    let a = [Action {
        v_mps: [1.0, -2.0],
        power_w: 0.5,
    }; 3];
    for _ in 0..20 {
        assert_eq!(used.step(&a), fresh.step(&a));
    }
}
