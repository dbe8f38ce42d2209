//! Potential-based shaping (`lab.shaping`): the environment steps as without it, and the added
//! terms of an episode telescope to γ^T Φ_i(s_T) − Φ_i(s_0).

use uavnes_envsim::{Action, Env, baselines};
use uavnes_lab::shaping::Shaping;

fn env_with(sets: &[&str]) -> Env {
    let mut b = uavnes_lab::config_builder();
    for s in sets {
        b = b.set(s);
    }
    uavnes_lab::env(&b.build().unwrap())
}

/// Φ_i of the env's current state.
fn potential(env: &Env, i: usize) -> f64 {
    env.reward_term()
        .and_then(|t| t.as_any().downcast_ref::<Shaping>())
        .expect("the env shapes its rewards")
        .potential(i)
}

/// Potential-based shaping: the environment steps as without it, and the added terms of an
/// episode telescope to γ^T Φ_i(s_T) − Φ_i(s_0).
#[test]
fn shaping_adds_a_telescoping_potential_difference_and_changes_nothing_else() {
    let mut shaped = env_with(&["lab.shaping=1.5"]);
    let mut plain = env_with(&[]);
    let c = uavnes_shared::Config::default_scenario();
    let gamma = c.maddpg.gamma;
    let mut policy = baselines::by_name("random", &c).unwrap();
    let n = plain.dims.n_uavs;
    let mut actions = vec![Action::default(); n];
    for seed in [2u64, 9] {
        shaped.reset(seed);
        plain.reset(seed);
        policy.reset(&plain, seed);
        let phi_0: Vec<f64> = (0..n).map(|i| potential(&shaped, i)).collect();
        assert!(phi_0.iter().any(|p| *p != 0.0), "Φ(s_0) is all 0");
        let mut added = vec![0.0; n];
        let mut discount = 1.0;
        let mut nonzero = 0;
        loop {
            policy.act(&plain, &mut actions);
            let a = shaped.step(&actions);
            let b = plain.step(&actions);
            assert_eq!(a, b, "shaping changed the environment");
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
        assert!(nonzero > 50, "shaping added {nonzero} terms");
        for i in 0..n {
            // `discount` is γ^T now.
            let want = discount * potential(&shaped, i) - phi_0[i];
            assert!(
                (added[i] - want).abs() < 1e-9 * (1.0 + want.abs()),
                "seed {seed} agent {i}: Σ γ^t F_t = {} vs {want}",
                added[i]
            );
        }
    }
}
