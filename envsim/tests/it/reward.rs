//! The reward the critics learn against eq. 27, which evaluation reports.

use uavnes_envsim::{Action, Env, baselines};
use uavnes_shared::config::ConfigBuilder;

fn env_with(sets: &[&str]) -> Env {
    let mut b = ConfigBuilder::new();
    for s in sets {
        b = b.set(s);
    }
    Env::new(&b.build().unwrap())
}

/// r_i = ω1 C_i − ω2 E_i / E_max, and the step's mean reward is their mean.
#[test]
fn the_trained_reward_is_eq_19() {
    let mut env = env_with(&[]);
    let c = ConfigBuilder::new().build().unwrap();
    let (w1, w2) = (c.reward.w_coverage, c.reward.w_energy);
    assert!(w2 > 0.0, "the energy term is exercised");
    let mut policy = baselines::by_name("random", &c).unwrap();
    let n = env.dims.n_uavs;
    let mut actions = vec![Action::default(); n];
    env.reset(5);
    policy.reset(&env, 5);
    loop {
        policy.act(&env, &mut actions);
        let info = env.step(&actions);
        let mean: f64 = env.rewards().iter().sum::<f64>() / n as f64;
        assert!((mean - info.mean_reward).abs() < 1e-12);
        let energy: f64 = (0..n)
            .map(|i| w1 * env.c_per_uav()[i] - env.rewards()[i])
            .sum();
        // Σ_i ω2 E_i / E_max, from the step's UAV energy.
        assert!((energy - w2 * info.uav_energy_j / env.e_max_j()).abs() < 1e-9);
        if info.done {
            break;
        }
    }
}
