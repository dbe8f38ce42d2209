//! The reward the critics learn against eq. 19, which evaluation reports.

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

/// Potential-based shaping: the environment steps as without it, and the added terms of an
/// episode telescope to γ^T Φ_i(s_T) − Φ_i(s_0).
#[test]
fn shaping_adds_a_telescoping_potential_difference_and_changes_nothing_else() {
    {
        let coverage = "eq. 19";
        let mut shaped = env_with(&["reward.shaping=1.5"]);
        let mut plain = env_with(&[]);
        let c = ConfigBuilder::new().build().unwrap();
        let gamma = c.maddpg.gamma;
        let mut policy = baselines::by_name("random", &c).unwrap();
        let n = plain.dims.n_uavs;
        let mut actions = vec![Action::default(); n];
        for seed in [2u64, 9] {
            shaped.reset(seed);
            plain.reset(seed);
            policy.reset(&plain, seed);
            let phi_0: Vec<f64> = (0..n).map(|i| shaped.potential(i)).collect();
            assert!(
                phi_0.iter().any(|p| *p != 0.0),
                "{coverage}: Φ(s_0) is all 0"
            );
            let mut added = vec![0.0; n];
            let mut discount = 1.0;
            let mut nonzero = 0;
            loop {
                policy.act(&plain, &mut actions);
                let a = shaped.step(&actions);
                let b = plain.step(&actions);
                assert_eq!(a, b, "{coverage}: shaping changed the environment");
                for ((sum, r), p) in added.iter_mut().zip(shaped.rewards()).zip(plain.rewards()) {
                    let f = r - p;
                    nonzero += usize::from(f.abs() > 1e-9);
                    *sum += discount * f;
                }
                discount *= gamma;
                if a.done {
                    break;
                }
            }
            assert!(nonzero > 50, "{coverage}: shaping added {nonzero} terms");
            for i in 0..n {
                // `discount` is γ^T now.
                let want = discount * shaped.potential(i) - phi_0[i];
                assert!(
                    (added[i] - want).abs() < 1e-9 * (1.0 + want.abs()),
                    "{coverage} seed {seed} agent {i}: Σ γ^t F_t = {} vs {want}",
                    added[i]
                );
            }
        }
    }
}
