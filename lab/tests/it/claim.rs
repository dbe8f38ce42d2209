//! The claimed target of o_i (`lab.claim`), checked against a direct recomputation
//! from the environment's users and cells, and the properties that make it a coordination
//! rule: no two UAVs claim the same cell, and none idles while an unserved cell is left.

use crate::common;
use rand::{Rng, SeedableRng};

use uavnes_envsim::layout::Xy;
use uavnes_envsim::{Action, Env};
use uavnes_lab::claim::{ClaimPart, ClaimRule};
use uavnes_lab::teacher::USERS_AT_FULL_POWER;
use uavnes_shared::Config;
use uavnes_shared::streams::StreamRng;

fn config(claim: bool) -> Config {
    uavnes_lab::config_builder()
        .set(&format!("lab.claim={claim}"))
        .build()
        .unwrap()
}

fn dist(a: Xy, b: Xy) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Every UAV's claimed cell by the rule's definition, written out with allocation and sorting:
/// all (UAV, cell) pairs sorted by score users / (1 + d / 1 km), highest first (ties to the
/// lower UAV, then cell, index), matched greedily.
fn expected_cells(env: &Env) -> Vec<Option<(usize, Xy, u32)>> {
    let cells: Vec<(usize, Xy, u32)> = common::unserved_cells(env)
        .into_iter()
        .map(|c| (c.cell, c.centroid_xy_m, c.users))
        .collect();
    let uavs = env.uav_xy_m();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, q) in uavs.iter().enumerate() {
        for (slot, &(_, at, users)) in cells.iter().enumerate() {
            pairs.push((f64::from(users) / (1.0 + dist(*q, at) / 1000.0), i, slot));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![None; uavs.len()];
    let mut taken = vec![false; cells.len()];
    for (_, i, slot) in pairs {
        if out[i].is_none() && !taken[slot] {
            out[i] = Some(cells[slot]);
            taken[slot] = true;
        }
    }
    out
}

fn random_actions(rng: &mut StreamRng, n: usize) -> Vec<Action> {
    (0..n)
        .map(|_| Action {
            v_mps: [rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)],
            power_w: rng.random_range(0.1..0.75),
        })
        .collect()
}

#[test]
fn the_claim_matches_a_recomputation_and_is_appended_to_o_i() {
    let mut env = uavnes_lab::env(&config(true));
    let mut paper = uavnes_lab::env(&config(false));
    assert_eq!(env.dims.obs, paper.dims.obs + ClaimPart::LEN);
    let n = env.dims.n_uavs;
    let (mut o, mut po) = (vec![0f32; env.dims.obs], vec![0f32; paper.dims.obs]);
    let mut rng = StreamRng::seed_from_u64(5);
    let (mut claims, mut none) = (0, 0);
    for seed in [2u64, 7, 19] {
        env.reset(seed);
        paper.reset(seed);
        loop {
            let view = env.view();
            let expected = expected_cells(&env);
            for (i, want_cell) in expected.iter().enumerate() {
                env.observation(i, &mut o);
                paper.observation(i, &mut po);
                assert_eq!(&o[..po.len()], &po[..], "prefix = o_i without the claim");
                let tail = &o[po.len()..];
                let got = ClaimRule::OBSERVED.claim(&view, i);
                match (*want_cell, got) {
                    (None, None) => {
                        none += 1;
                        assert_eq!(tail, [0.0; ClaimPart::LEN], "no claim is zero");
                    }
                    (Some((cell, centroid, users)), Some(c)) => {
                        claims += 1;
                        assert_eq!(c.cell, cell, "seed {seed} t {} uav {i}", env.t());
                        assert_eq!(c.users, users);
                        let q = env.uav_xy_m()[i];
                        assert!(dist(c.target_xy_m, centroid) < 1e-6, "the centroid");
                        let w = view.layout.half_width_m;
                        let want = [
                            (c.target_xy_m[0] - q[0]) / w,
                            (c.target_xy_m[1] - q[1]) / w,
                            f64::from(users) / 10.0,
                        ];
                        for v in 0..ClaimPart::LEN {
                            assert!(
                                (f64::from(tail[v]) - want[v]).abs() < 1e-5,
                                "{tail:?} {want:?}"
                            );
                        }
                    }
                    (e, g) => panic!(
                        "seed {seed} t {} uav {i}: expected {e:?}, got {g:?}",
                        env.t()
                    ),
                }
            }
            let actions = random_actions(&mut rng, n);
            paper.step(&actions);
            if env.step(&actions).done {
                break;
            }
        }
    }
    assert!(claims > 300, "claims {claims}, none {none}");
}

#[test]
fn every_uav_claims_a_cell_of_its_own_while_cells_last() {
    let mut env = uavnes_lab::env(&config(true));
    let n = env.dims.n_uavs;
    let mut rng = StreamRng::seed_from_u64(9);
    let mut steps_with_two_claims = 0;
    for seed in 0..20u64 {
        env.reset(seed);
        loop {
            let view = env.view();
            let cells: Vec<usize> = (0..n)
                .filter_map(|i| ClaimRule::OBSERVED.claim(&view, i).map(|c| c.cell))
                .collect();
            let mut unique = cells.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(
                unique.len(),
                cells.len(),
                "seed {seed} t {}: {cells:?}",
                env.t()
            );
            // The matching leaves no UAV idle while an unserved cell is left.
            let unserved = common::unserved_cells(&env).len();
            assert_eq!(cells.len(), n.min(unserved), "seed {seed} t {}", env.t());
            steps_with_two_claims += usize::from(cells.len() >= 2);
            if env.step(&random_actions(&mut rng, n)).done {
                break;
            }
        }
    }
    assert!(steps_with_two_claims > 100, "{steps_with_two_claims}");
}

/// T(o_i) through the tanh mapping is the claim rule's flight computed from the environment:
/// velocity (target − q)/Δt clipped to v_max, power by the claimed cell's users. Both offset
/// codes, so the decoding of o_i is checked too.
#[test]
fn the_teacher_flies_to_the_claim_from_o_i_alone() {
    for d0 in [0.0, 50.0] {
        let c = uavnes_lab::config_builder()
            .set("lab.claim=true")
            .set(&format!("lab.offset_scale_m={d0}"))
            .build()
            .unwrap();
        let teacher = uavnes_lab::claim_teacher(&c).expect("o_i carries the claim");
        assert!(uavnes_lab::claim_teacher(&config(false)).is_none());
        let mut env = uavnes_lab::env(&c);
        let n = env.dims.n_uavs;
        let mut o = vec![0f32; env.dims.obs];
        let mut rng = StreamRng::seed_from_u64(13);
        let (mut flying, mut hovering) = (0, 0);
        for seed in [4u64, 8] {
            env.reset(seed);
            loop {
                let view = env.view();
                for i in 0..n {
                    env.observation(i, &mut o);
                    let got = env.limits.from_tanh(teacher.action(&o));
                    let q = env.uav_xy_m()[i];
                    let want = match ClaimRule::OBSERVED.claim(&view, i) {
                        Some(claim) => {
                            let t = claim.target_xy_m;
                            let dt = env.dt_s();
                            let v = env
                                .limits
                                .clip_velocity([(t[0] - q[0]) / dt, (t[1] - q[1]) / dt]);
                            let p = (f64::from(claim.users) / USERS_AT_FULL_POWER).clamp(0.1, 1.0);
                            Action {
                                v_mps: v,
                                power_w: p * env.limits.p_max_w,
                            }
                        }
                        None => Action {
                            v_mps: [0.0, 0.0],
                            power_w: 0.1 * env.limits.p_max_w,
                        },
                    };
                    let dv = (got.v_mps[0] - want.v_mps[0]).hypot(got.v_mps[1] - want.v_mps[1]);
                    assert!(
                        dv < 1e-3,
                        "d0 {d0} seed {seed} t {} uav {i}: {got:?} vs {want:?}",
                        env.t()
                    );
                    assert!(
                        (got.power_w - want.power_w).abs() < 1e-6,
                        "{got:?} vs {want:?}"
                    );
                    if want.v_mps[0].hypot(want.v_mps[1]) < env.limits.v_max_mps {
                        hovering += 1;
                    } else {
                        flying += 1;
                    }
                }
                if env.step(&random_actions(&mut rng, n)).done {
                    break;
                }
            }
        }
        assert!(
            flying > 50 && hovering > 5,
            "flying {flying}, near the target {hovering}"
        );
    }
}
