//! The unserved-cell part of o_i (`observation.clusters`), checked against a direct
//! recomputation from the environment's users, cells and last coverage.

mod common;

use uavnes_envsim::{Action, Env, baselines};
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::PER_CLUSTER;

fn config(clusters: u32) -> Config {
    ConfigBuilder::new()
        .set(&format!("observation.clusters={clusters}"))
        .build()
        .unwrap()
}

/// (distance, Δx/w, Δy/w, users/10, uncovered/10) of every cell with users needing service,
/// nearest first, from the users' positions, home cells and the coverage of the last step.
fn expected(env: &Env, i: usize, covered_last: &[bool]) -> Vec<[f64; 5]> {
    let q = env.uav_xy_m()[i];
    let w = env.view().half_width_m;
    let mut out: Vec<[f64; 5]> = common::unserved_cells(env, Some(covered_last))
        .into_iter()
        .map(|c| {
            let [x, y] = c.centroid_xy_m;
            let d = (x - q[0]).hypot(y - q[1]);
            [
                d,
                (x - q[0]) / w,
                (y - q[1]) / w,
                f64::from(c.users) / 10.0,
                f64::from(c.uncovered) / 10.0,
            ]
        })
        .collect();
    out.sort_by(|a, b| a[0].total_cmp(&b[0]));
    out
}

#[test]
fn zero_clusters_is_the_papers_observation() {
    let env = Env::new(&config(0));
    assert_eq!(
        env.dims.obs,
        3 + 6 + 15 + 21,
        "|o_i| of the paper with N = 3, 5 slots, K = 21"
    );
}

#[test]
fn clusters_append_to_the_papers_observation_and_match_a_recomputation() {
    let slots = 4;
    let c = config(slots);
    let mut env = Env::new(&c);
    let mut paper = Env::new(&config(0));
    assert_eq!(env.dims.obs, paper.dims.obs + PER_CLUSTER * slots as usize);
    let mut policy = baselines::by_name("knn", &c).unwrap();
    let mut checked_uncovered = 0;
    for seed in [3u64, 11, 29] {
        env.reset(seed);
        paper.reset(seed);
        policy.reset(&env, seed);
        let m = env.users_xy_m().len();
        let mut covered_last = vec![false; m];
        let mut actions = vec![Action::default(); env.dims.n_uavs];
        let (mut o, mut po) = (vec![0f32; env.dims.obs], vec![0f32; paper.dims.obs]);
        loop {
            for i in 0..env.dims.n_uavs {
                env.observation(i, &mut o);
                paper.observation(i, &mut po);
                assert_eq!(&o[..po.len()], &po[..], "prefix = the paper's o_i");
                let want = expected(&env, i, &covered_last);
                let tail = &o[po.len()..];
                for (s, slot) in tail.chunks(PER_CLUSTER).enumerate() {
                    match want.get(s) {
                        Some(e) => {
                            for v in 0..PER_CLUSTER {
                                let diff = (f64::from(slot[v]) - e[v + 1]).abs();
                                assert!(
                                    diff < 1e-5,
                                    "seed {seed} t {} uav {i} slot {s}: {slot:?} vs {e:?}",
                                    env.t()
                                );
                            }
                            if e[4] < e[3] {
                                checked_uncovered += 1;
                            }
                        }
                        None => assert_eq!(slot, [0.0; PER_CLUSTER], "empty slot is zero"),
                    }
                }
            }
            policy.act(&env, &mut actions);
            // The step evaluates coverage on this step's links; its end rebuilds them for t + 1.
            let users = env.links().users.clone();
            let info = env.step(&actions);
            paper.step(&actions);
            covered_last.iter_mut().for_each(|c| *c = false);
            for (&j, &cov) in users.iter().zip(&env.coverage().covered) {
                covered_last[j as usize] = cov;
            }
            if info.done {
                break;
            }
        }
    }
    assert!(
        checked_uncovered > 100,
        "the uncovered count was below the total only {checked_uncovered} times"
    );
}

/// `observation.offset_scale_m` = d₀ re-encodes only the offsets to observed users and cells,
/// as Δ/(‖Δ‖ + d₀): same layout, the same slots, everything else unchanged.
#[test]
fn offset_scale_encodes_user_and_cell_offsets_only() {
    let d0 = 50.0;
    let plain_cfg = config(4);
    let soft_cfg = ConfigBuilder::new()
        .set("observation.clusters=4")
        .set(&format!("observation.offset_scale_m={d0}"))
        .build()
        .unwrap();
    let (mut plain, mut soft) = (Env::new(&plain_cfg), Env::new(&soft_cfg));
    plain.reset(11);
    soft.reset(11);
    let d = plain.dims;
    assert_eq!(soft.dims, d);
    let w = plain.view().half_width_m;
    let n = d.n_uavs;
    let users_at = 3 * n;
    let cells_at = users_at + 3 * d.n_slots + d.n_cells;
    let (mut a, mut b) = (vec![0f32; d.obs], vec![0f32; d.obs]);
    let mut checked = 0;
    for i in 0..n {
        plain.observation(i, &mut a);
        soft.observation(i, &mut b);
        let mut slots: Vec<usize> = (0..d.n_slots).map(|s| users_at + 3 * s).collect();
        slots.extend((0..d.n_clusters).map(|s| cells_at + PER_CLUSTER * s));
        for k in 0..d.obs {
            let offset = slots.iter().any(|&s| k == s || k == s + 1);
            if !offset {
                assert_eq!(a[k], b[k], "value {k} of o_{i} is not an offset");
            }
        }
        for &s in &slots {
            // Back to metres from the paper's encoding, then forward to the soft one.
            let (dx, dy) = (f64::from(a[s]) * w, f64::from(a[s + 1]) * w);
            if dx == 0.0 && dy == 0.0 {
                assert_eq!((b[s], b[s + 1]), (0.0, 0.0), "an empty slot stays zero");
                continue;
            }
            let r = dx.hypot(dy) + d0;
            assert!((f64::from(b[s]) - dx / r).abs() < 1e-4, "Δx of slot at {s}");
            assert!(
                (f64::from(b[s + 1]) - dy / r).abs() < 1e-4,
                "Δy of slot at {s}"
            );
            assert!(f64::from(b[s]).hypot(f64::from(b[s + 1])) < 1.0);
            checked += 1;
        }
    }
    assert!(checked >= n, "some slots were filled: {checked}");
}
