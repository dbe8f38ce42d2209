//! How far can a policy get on what o_i shows? Hand-written fleet policies that use only what a
//! UAV can be told (its own position, the partners' positions, the unserved cells' user
//! centroids and counts, its nearest users), against KNN-Fixed, which clusters every
//! sleeping-cell user; and the claim and climb teachers T(o_i) alone. docs/experiments.md has the
//! numbers.
//!
//! `cargo run --release -p uavnes-lab --features probes --example local_heuristic [EPISODES [SEED [KEY=VALUE…]]]`
//! (default 15 and evaluation seed 1: the main job's evaluation episodes; `train --seed S`
//! evaluates at seed S; KEY=VALUE as `--set` gives another scenario).

use uavnes_envsim::action::Action;
use uavnes_envsim::baselines::{KnnFixed, Policy};
use uavnes_envsim::env::Env;
use uavnes_envsim::evaluation::{evaluate, evaluate_traced};
use uavnes_lab::claim::{Assignment, ClaimRule, MeanShift};
use uavnes_lab::teacher::{MIN_POWER_FRACTION, USERS_AT_FULL_POWER};

/// Each UAV flies at up to v_max to the target of its claim ([`ClaimRule`]) and hovers there.
struct Claim {
    rule: ClaimRule,
    /// P_i = clamp(users of the claimed cell / this, MIN_POWER_FRACTION, 1)·P_max; None: 0.75·P_max.
    users_at_full_power: Option<f64>,
}

impl Policy for Claim {
    fn name(&self) -> &str {
        "claim"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        let v = env.view();
        let l = env.limits;
        for (i, a) in actions.iter_mut().enumerate() {
            let q = env.uav_xy_m()[i];
            let claim = self.rule.claim(&v, i);
            let v_mps = claim.map_or([0.0, 0.0], |c| {
                let t = c.target_xy_m;
                l.clip_velocity([(t[0] - q[0]) / env.dt_s(), (t[1] - q[1]) / env.dt_s()])
            });
            let users = claim.map_or(0.0, |c| f64::from(c.users));
            let power = self
                .users_at_full_power
                .map_or(0.75, |full| (users / full).clamp(MIN_POWER_FRACTION, 1.0));
            *a = Action {
                v_mps,
                power_w: power * l.p_max_w,
            };
        }
    }
}

/// The mean-shift step towards the 5 nearest users within 200 m of the claimed cell (the
/// observed users of o_i's slots, within its radius).
fn mean_shift(c: &uavnes_shared::Config) -> MeanShift {
    MeanShift {
        within_m: 200.0,
        users: c.observation.nearest_users as usize,
        radius_m: c.observation.radius_m,
    }
}

fn main() {
    let mut builder = uavnes_lab::config_builder();
    for kv in std::env::args().skip(3) {
        builder = builder.set(&kv);
    }
    let c = builder.build().unwrap_or_else(|e| {
        eprintln!("local_heuristic: {e}");
        std::process::exit(2)
    });
    let episodes: u32 = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("EPISODES: a positive integer"))
        .unwrap_or(15);
    let seed: u64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().expect("SEED: a non-negative integer"))
        .unwrap_or(1);
    let line = |name: &str, p: &mut dyn Policy| {
        let s = evaluate(&c, p, episodes, seed, |_| {}).summary();
        println!(
            "{name:<66} coverage {:5.1} %  reward/step {:.4}  UAV energy {:5.1} kJ",
            100.0 * s.coverage.mean,
            s.reward_per_step.mean,
            s.uav_energy_j.mean / 1e3
        );
    };
    line(
        "KNN-Fixed (k-means of every sleeping-cell user)",
        &mut KnnFixed::new(&c),
    );
    for (name, extra) in [
        (
            "the teacher T(o_i) (--preset teacher)",
            &["lab.claim=true", "lab.offset_scale_m=50"][..],
        ),
        (
            "the climb teacher T(o_i) (lab.climb)",
            &["lab.claim=true", "lab.offset_scale_m=50", "lab.climb=true"][..],
        ),
    ] {
        let mut b = uavnes_lab::config_builder();
        for kv in std::env::args()
            .skip(3)
            .map(|s| s.to_string())
            .chain(extra.iter().map(|s| s.to_string()))
        {
            b = b.set(&kv);
        }
        let c = b.build().expect("a valid teacher config");
        let s = evaluate_traced(
            &c,
            &uavnes_lab::env_spec(&c),
            &mut uavnes_lab::teacher_policy(&c).expect("o_i carries the claim"),
            episodes,
            seed,
            None,
            |_| {},
        )
        .summary();
        println!(
            "{name:<66} coverage {:5.1} %  reward/step {:.4}  UAV energy {:5.1} kJ",
            100.0 * s.coverage.mean,
            s.reward_per_step.mean,
            s.uav_energy_j.mean / 1e3
        );
    }
    for (name, mut p) in [
        (
            "claim among 4 observed cells by users / distance",
            Claim {
                rule: ClaimRule {
                    assignment: Assignment::NearestOwns,
                    cells: Some(4),
                    distance_scale_m: 1e-9,
                    shift: None,
                },
                users_at_full_power: None,
            },
        ),
        (
            "claim among 4 observed cells by users / (1 + d / 300 m)",
            Claim {
                rule: ClaimRule {
                    assignment: Assignment::NearestOwns,
                    cells: Some(4),
                    distance_scale_m: 300.0,
                    shift: None,
                },
                users_at_full_power: None,
            },
        ),
        (
            "claim among all 21 cells by users / (1 + d / 1 km)",
            Claim {
                rule: ClaimRule {
                    assignment: Assignment::NearestOwns,
                    cells: None,
                    distance_scale_m: 1000.0,
                    shift: None,
                },
                users_at_full_power: None,
            },
        ),
        (
            "  + mean shift to the 5 nearest users within 200 m",
            Claim {
                rule: ClaimRule {
                    assignment: Assignment::NearestOwns,
                    cells: None,
                    distance_scale_m: 1000.0,
                    shift: Some(mean_shift(&c)),
                },
                users_at_full_power: None,
            },
        ),
        (
            "  + power by the cell's users (full at 4)",
            Claim {
                rule: ClaimRule {
                    assignment: Assignment::NearestOwns,
                    cells: None,
                    distance_scale_m: 1000.0,
                    shift: Some(mean_shift(&c)),
                },
                users_at_full_power: Some(4.0),
            },
        ),
        (
            "greedy matching of UAVs to all cells by users / (1 + d / 1 km)",
            Claim {
                rule: ClaimRule::OBSERVED,
                users_at_full_power: None,
            },
        ),
        (
            "  + power by the cell's users (the teacher of --preset teacher)",
            Claim {
                rule: ClaimRule::OBSERVED,
                users_at_full_power: Some(USERS_AT_FULL_POWER),
            },
        ),
        (
            "  + mean shift to the 5 nearest users within 200 m",
            Claim {
                rule: ClaimRule {
                    shift: Some(mean_shift(&c)),
                    ..ClaimRule::OBSERVED
                },
                users_at_full_power: Some(USERS_AT_FULL_POWER),
            },
        ),
    ] {
        line(name, &mut p);
    }
}
