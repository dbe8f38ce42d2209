//! The expected-coverage climb (`lab.climb`): what it appends to o_i, how it moves, and
//! that following it covers more users than the claim rule it starts from.

use rand::{Rng, SeedableRng};
use uavnes_envsim::action::Action;
use uavnes_envsim::evaluation::evaluate_traced;
use uavnes_envsim::observation::{CellStates, UserSlots};
use uavnes_lab::claim::{ClaimPart, ClaimRule};
use uavnes_lab::climb::{CLIMB_RADIUS_M, HEADINGS, SPEEDS_MPS};

/// Values of the climb's part of o_i: (v_x, v_y) / v_max.
const CLIMB_LEN: usize = 2;
use uavnes_shared::Config;
use uavnes_shared::streams::StreamRng;

fn config(d0: f64, climb: bool) -> Config {
    uavnes_lab::config_builder()
        .set("lab.claim=true")
        .set(&format!("lab.offset_scale_m={d0}"))
        .set(&format!("lab.climb={climb}"))
        .build()
        .unwrap()
}

/// o_i ends with the climb's velocity / v_max computed from the o_i before it, which is the
/// o_i without the climb; far from the claimed target the climb flies there, near it it hovers
/// or takes one of its candidate moves; the teacher flies it at the sum power's equal share.
/// Both offset codes, so the climb's decoding of o_i is checked too.
#[test]
fn the_climb_is_appended_to_o_i_and_moves_as_documented() {
    for d0 in [0.0, 50.0] {
        let (c, plain) = (config(d0, true), config(d0, false));
        let climb = uavnes_lab::climb_rule(&c);
        let teacher = uavnes_lab::claim_teacher(&c).unwrap();
        let (mut env, mut env_plain) = (uavnes_lab::env(&c), uavnes_lab::env(&plain));
        let n = env.dims.n_uavs;
        let obs = env.dims.obs;
        assert_eq!(obs, env_plain.dims.obs + CLIMB_LEN);
        let (mut o, mut o_plain) = (vec![0f32; obs], vec![0f32; obs - CLIMB_LEN]);
        let mut rng = StreamRng::seed_from_u64(5);
        let (mut flying, mut hovering, mut climbing) = (0, 0, 0);
        for seed in [3u64, 9] {
            env.reset(seed);
            env_plain.reset(seed);
            loop {
                for i in 0..n {
                    env.observation(i, &mut o);
                    env_plain.observation(i, &mut o_plain);
                    assert_eq!(o[..obs - CLIMB_LEN], o_plain[..], "t {} uav {i}", env.t());
                    let v = climb.velocity(&o_plain);
                    let v_max = climb.v_max_mps();
                    assert_eq!(o[obs - 2], (v[0] / v_max) as f32);
                    assert_eq!(o[obs - 1], (v[1] / v_max) as f32);
                    let t = teacher.action(&o);
                    if let Some(claim) = ClaimRule::OBSERVED.claim(&env.view(), i) {
                        let power = (f64::from(t[2]) + 1.0) / 2.0 * env.limits.p_max_w;
                        assert!((power - climb.power_w()).abs() < 1e-6, "{power}");
                        assert_eq!((t[0], t[1]), (o[obs - 2], o[obs - 1]));
                        let q = env.uav_xy_m()[i];
                        let to = claim.target_xy_m;
                        let d = (to[0] - q[0]).hypot(to[1] - q[1]);
                        let speed = v[0].hypot(v[1]);
                        if d > CLIMB_RADIUS_M + 1e-3 {
                            let dt = env.dt_s();
                            let want = env
                                .limits
                                .clip_velocity([(to[0] - q[0]) / dt, (to[1] - q[1]) / dt]);
                            let dv = (v[0] - want[0]).hypot(v[1] - want[1]);
                            assert!(dv < 1e-3, "seed {seed} t {} uav {i}", env.t());
                            flying += 1;
                        } else if speed == 0.0 {
                            hovering += 1;
                        } else if SPEEDS_MPS.iter().any(|s| (speed - s).abs() < 1e-9) {
                            climbing += 1;
                        } else {
                            // No user seen: it flies onto its target, less than 100 m away.
                            assert!((speed * env.dt_s() - d).abs() < 1e-3, "{speed} {d}");
                        }
                    }
                }
                let actions: Vec<Action> = (0..n)
                    .map(|_| Action {
                        v_mps: [rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)],
                        power_w: rng.random_range(0.1..0.75),
                    })
                    .collect();
                env_plain.step(&actions);
                if env.step(&actions).done {
                    break;
                }
            }
        }
        assert_eq!(HEADINGS, 8);
        assert!(
            flying > 50 && hovering > 5 && climbing > 50,
            "d0 {d0}: flying {flying} hovering {hovering} climbing {climbing}"
        );
    }
}

/// Following the climb from o_i alone covers clearly more than hovering on the claimed cell's
/// centroid, the rule it starts from (+1.3 points over the main job's 15 evaluation episodes;
/// docs/experiments.md, "The climb as a rule of o_i"). Its power, 0.75·P_max against the claim's by-users rule,
/// gives 0.1 of the 1.4 points on these episodes (measured with the search switched off); the
/// search gives the rest. A climb that read the offsets' sign wrong, or counted
/// the wrong users, loses coverage instead.
#[test]
fn the_climb_covers_more_than_the_claim_it_starts_from() {
    let coverage = |climb: bool| {
        let c = uavnes_lab::config_builder()
            .set("lab.claim=true")
            .set("lab.offset_scale_m=50")
            .set(&format!("lab.climb={climb}"))
            .build()
            .unwrap();
        let mut p = uavnes_lab::teacher_policy(&c).unwrap();
        let spec = uavnes_lab::env_spec(&c);
        evaluate_traced(&c, &spec, &mut p, 6, 1, None, |_| {})
            .summary()
            .coverage
            .mean
    };
    let (claim, climb) = (coverage(false), coverage(true));
    assert!(
        climb > claim + 0.01,
        "climb {:.2} % against the claim's {:.2} %",
        100.0 * climb,
        100.0 * claim
    );
}

/// The climb on a hand-built o_i. One active cell, site 0's 30° sector, interferes. This UAV is
/// at (200, 0) m over its claimed target, and its partners are silent in a far corner. It sees
/// one user, either 60 m east or right below it. That user's coverage is interference-limited:
/// closer means a stronger link. So over a sweep of demands the climb never moves away from
/// the user, moves towards it for some demands (23 of the 80; the test asks for 10), and
/// hovers for all of them when the user is right below. A wrong sign or scale in the decoding of the user's offset, or a wrong slot,
/// fails one of the three.
#[test]
fn the_climb_moves_towards_a_user_it_covers_better_closer() {
    let c = config(0.0, true);
    let climb = uavnes_lab::climb_rule(&c);
    let d = uavnes_lab::env(&c).dims;
    let obs = uavnes_lab::env_spec(&c).obs;
    let at = |name: &str| obs.range(name).unwrap().start;
    let (users, cell_states, claim) = (
        at(UserSlots::NAME),
        at(CellStates::NAME),
        at(ClaimPart::NAME),
    );
    let w = uavnes_envsim::layout::Layout::new(&c.layout).half_width_m;
    let q = [200.0, 0.0];
    let o_i = |user_dx_m: f64, demand_mbps: f64| {
        let mut o = vec![0f32; d.obs];
        o[0] = (q[0] / w) as f32;
        o[1] = (q[1] / w) as f32;
        o[2] = 0.75;
        for k in 1..d.n_uavs {
            o[3 * k] = 0.9;
            o[3 * k + 1] = 0.9;
        }
        o[users] = (user_dx_m / w) as f32;
        o[users + 2] = (demand_mbps / 10.0) as f32;
        o[cell_states] = 1.0;
        o[claim + 2] = 0.1;
        o
    };
    let mut moved_towards = 0;
    for step in 1..=80 {
        let demand = 0.25 * f64::from(step);
        let v = climb.velocity(&o_i(60.0, demand));
        let user = [q[0] + 60.0, q[1]];
        let before = (user[0] - q[0]).hypot(user[1] - q[1]);
        let after = (user[0] - q[0] - v[0]).hypot(user[1] - q[1] - v[1]);
        assert!(after <= before + 1e-9, "{demand} Mbit/s: {v:?}");
        moved_towards += usize::from(after < before);
        let below = climb.velocity(&o_i(0.0, demand));
        assert_eq!(below, [0.0, 0.0], "{demand} Mbit/s");
    }
    assert!(
        moved_towards >= 10,
        "it moved towards the user for {moved_towards} demands"
    );
}
