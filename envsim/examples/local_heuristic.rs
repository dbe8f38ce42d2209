//! How far can a policy get on what o_i shows? A hand-written fleet policy that uses only what
//! an observation with `observation.clusters` carries (its own position, the partners'
//! positions, the unserved cells' user centroids and counts, its nearest users), against
//! KNN-Fixed, which clusters every sleeping-cell user. docs/experiments.md has the numbers.
//!
//! `cargo run --release -p uavnes-envsim --example local_heuristic [EPISODES]` (default 15,
//! evaluation seed 1: the main job's evaluation episodes).

use uavnes_envsim::action::Action;
use uavnes_envsim::baselines::{KnnFixed, Policy};
use uavnes_envsim::env::Env;
use uavnes_envsim::evaluation::evaluate;
use uavnes_envsim::layout::Xy;
use uavnes_envsim::observation::View;
use uavnes_shared::Config;

/// Each UAV claims, among the `cells` nearest unserved cells, the one of most
/// users / (1 + distance / `scale_m`) that no partner is nearer to, flies to its users'
/// centroid at up to v_max, and hovers there.
struct Claim {
    cells: usize,
    scale_m: f64,
    /// Within this distance of the centroid, follow the mean of the nearest observed users
    /// (a mean-shift step towards the local density peak).
    shift_m: Option<f64>,
    /// P_i = clamp(users of the claimed cell / this, 0.1, 1)·P_max; None: 0.75·P_max.
    users_at_full_power: Option<f64>,
}

impl Claim {
    fn target(&self, v: &View, uavs: &[Xy], i: usize) -> Option<(Xy, u32)> {
        let q = uavs[i];
        let d = |a: Xy, b: Xy| (a[0] - b[0]).hypot(a[1] - b[1]);
        let mut cells: Vec<(f64, usize)> = (0..v.cell_unserved.len())
            .filter(|&k| v.cell_unserved[k] > 0)
            .map(|k| (d(q, v.cell_centroid_xy_m[k]), k))
            .collect();
        cells.sort_by(|a, b| a.0.total_cmp(&b.0));
        cells.truncate(self.cells);
        let claimed = cells
            .into_iter()
            .filter(|&(mine, k)| {
                let c = v.cell_centroid_xy_m[k];
                !(0..uavs.len())
                    .any(|j| j != i && (d(uavs[j], c) < mine || (d(uavs[j], c) == mine && j < i)))
            })
            .max_by(|a, b| {
                let score = |(dist, k): (f64, usize)| {
                    f64::from(v.cell_unserved[k]) / (1.0 + dist / self.scale_m)
                };
                score(*a).total_cmp(&score(*b))
            })?;
        let (dist, k) = claimed;
        let mut t = v.cell_centroid_xy_m[k];
        if self.shift_m.is_some_and(|r| dist < r) {
            let (near, m) = v.nearest_users(q);
            if m > 0 {
                let sum = near[..m].iter().fold([0.0, 0.0], |s, &(_, j)| {
                    [s[0] + v.users_xy_m[j][0], s[1] + v.users_xy_m[j][1]]
                });
                t = [sum[0] / m as f64, sum[1] / m as f64];
            }
        }
        Some((t, v.cell_unserved[k]))
    }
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
            let target = self.target(&v, env.uav_xy_m(), i);
            let v_mps = target.map_or([0.0, 0.0], |(t, _)| {
                l.clip_velocity([(t[0] - q[0]) / env.dt_s(), (t[1] - q[1]) / env.dt_s()])
            });
            let users = target.map_or(0.0, |(_, n)| f64::from(n));
            let power = self
                .users_at_full_power
                .map_or(0.75, |full| (users / full).clamp(0.1, 1.0));
            *a = Action {
                v_mps,
                power_w: power * l.p_max_w,
            };
        }
    }
}

fn main() {
    let c = Config::default_scenario();
    let episodes: u32 = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("EPISODES: a positive integer"))
        .unwrap_or(15);
    let line = |name: &str, p: &mut dyn Policy| {
        let s = evaluate(&c, p, episodes, 1, |_| {}).summary();
        println!(
            "{name:<58} coverage {:5.1} %  reward/step {:.4}  UAV energy {:5.1} kJ",
            100.0 * s.coverage.mean,
            s.reward_per_step.mean,
            s.uav_energy_j.mean / 1e3
        );
    };
    line(
        "KNN-Fixed (k-means of every sleeping-cell user)",
        &mut KnnFixed::new(&c),
    );
    for (name, mut p) in [
        (
            "claim among 4 observed cells by users / distance",
            Claim {
                cells: 4,
                scale_m: 1e-9,
                shift_m: None,
                users_at_full_power: None,
            },
        ),
        (
            "claim among 4 observed cells by users / (1 + d / 300 m)",
            Claim {
                cells: 4,
                scale_m: 300.0,
                shift_m: None,
                users_at_full_power: None,
            },
        ),
        (
            "claim among all 21 cells by users / (1 + d / 1 km)",
            Claim {
                cells: 21,
                scale_m: 1000.0,
                shift_m: None,
                users_at_full_power: None,
            },
        ),
        (
            "  + mean shift to the 5 nearest users within 200 m",
            Claim {
                cells: 21,
                scale_m: 1000.0,
                shift_m: Some(200.0),
                users_at_full_power: None,
            },
        ),
        (
            "  + power by the cell's users (full at 4)",
            Claim {
                cells: 21,
                scale_m: 1000.0,
                shift_m: Some(200.0),
                users_at_full_power: Some(4.0),
            },
        ),
    ] {
        line(name, &mut p);
    }
}
