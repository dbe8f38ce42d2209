//! The reward the critics learn (`reward.coverage`) against eq. 19, which evaluation reports.

use uavnes_envsim::{Action, Env, baselines};
use uavnes_shared::config::ConfigBuilder;

fn env(coverage: &str) -> Env {
    let c = ConfigBuilder::new()
        .set(&format!("reward.coverage=\"{coverage}\""))
        .build()
        .unwrap();
    Env::new(&c)
}

#[test]
fn team_reward_is_fleet_coverage_minus_own_energy_and_eq19_is_still_reported() {
    let (mut own, mut team) = (env("own"), env("team"));
    let c = ConfigBuilder::new().build().unwrap();
    let w1 = c.reward.w_coverage;
    assert!(c.reward.w_energy > 0.0, "the energy term is exercised");
    let mut policy = baselines::by_name("random", &c).unwrap();
    let mut actions = vec![Action::default(); own.dims.n_uavs];
    let mut differed = 0;
    for seed in [5u64, 8] {
        own.reset(seed);
        team.reset(seed);
        policy.reset(&own, seed);
        loop {
            policy.act(&own, &mut actions);
            let a = own.step(&actions);
            let b = team.step(&actions);
            assert_eq!(
                a.mean_reward.to_bits(),
                b.mean_reward.to_bits(),
                "eq. 19 reported"
            );
            assert_eq!(a.coverage.to_bits(), b.coverage.to_bits());
            let n = own.dims.n_uavs as f64;
            let mean_own: f64 = own.rewards().iter().sum::<f64>() / n;
            assert!((mean_own - a.mean_reward).abs() < 1e-12, "own = eq. 19");
            for i in 0..own.dims.n_uavs {
                // Energy term of UAV i, recovered from eq. 19: ω2 E_i / E_max = ω1 C_i − r_i.
                let energy = w1 * own.c_per_uav()[i] - own.rewards()[i];
                assert!(energy >= 0.0);
                let want = w1 * a.coverage - energy;
                assert!((team.rewards()[i] - want).abs() < 1e-12, "team r_{i}");
                if (team.rewards()[i] - own.rewards()[i]).abs() > 1e-9 {
                    differed += 1;
                }
            }
            if a.done {
                break;
            }
        }
    }
    assert!(
        differed > 50,
        "team and own rewards differed only {differed} times"
    );
}

fn env_with(sets: &[&str]) -> Env {
    let mut b = ConfigBuilder::new();
    for s in sets {
        b = b.set(s);
    }
    Env::new(&b.build().unwrap())
}

/// The difference reward against C_{−i} measured directly: the same episode (same fading,
/// which no action changes) stepped with UAV i's power at 0.
#[test]
fn difference_reward_is_the_coverage_the_uav_adds_to_the_fleet() {
    let mut diff = env_with(&["reward.coverage=\"difference\""]);
    let mut own = env("own");
    let n = own.dims.n_uavs;
    let mut silent: Vec<Env> = (0..n).map(|_| env("own")).collect();
    let w1 = ConfigBuilder::new().build().unwrap().reward.w_coverage;
    let p = 0.5 * own.limits.p_max_w; // Σ P under the cap, so silencing one rescales no other
    let (mut positive, mut below_own) = (0, 0);
    for seed in [3u64, 11] {
        diff.reset(seed);
        own.reset(seed);
        silent.iter_mut().for_each(|e| e.reset(seed));
        for t in 0..own.steps() {
            let turn = f64::from(t) * 0.3 + seed as f64;
            let actions: Vec<Action> = (0..n)
                .map(|i| Action {
                    v_mps: [
                        15.0 * (turn + i as f64).cos(),
                        15.0 * (turn + i as f64).sin(),
                    ],
                    power_w: p,
                })
                .collect();
            let d = diff.step(&actions);
            let o = own.step(&actions);
            assert_eq!(d, o, "the reward changes nothing the environment does");
            for i in 0..n {
                let mut quiet = actions.clone();
                quiet[i].power_w = 0.0;
                let without = silent[i].step(&quiet).coverage;
                // Same speed and power in `diff` and `own`: the energy terms are equal.
                let energy = w1 * own.c_per_uav()[i] - own.rewards()[i];
                let want = w1 * (d.coverage - without) - energy;
                assert!(
                    (diff.rewards()[i] - want).abs() < 1e-12,
                    "seed {seed} t {t} r_{i}: {} vs {want}",
                    diff.rewards()[i]
                );
                positive += usize::from(d.coverage - without > 0.0);
                below_own += usize::from(d.coverage - without < own.c_per_uav()[i] - 1e-12);
            }
        }
    }
    assert!(positive > 100, "UAVs added coverage only {positive} times");
    assert!(
        below_own > 20,
        "C − C_−i fell below C_i only {below_own} times: the partners never overlapped"
    );
}

/// Potential-based shaping: the environment steps as without it, and the added terms of an
/// episode telescope to γ^T Φ_i(s_T) − Φ_i(s_0).
#[test]
fn shaping_adds_a_telescoping_potential_difference_and_changes_nothing_else() {
    for coverage in ["own", "team", "difference"] {
        let cov = format!("reward.coverage=\"{coverage}\"");
        let mut shaped = env_with(&[&cov, "reward.shaping=1.5"]);
        let mut plain = env_with(&[&cov]);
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
