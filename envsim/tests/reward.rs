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
