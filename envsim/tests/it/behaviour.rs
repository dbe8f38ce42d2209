//! How a policy flies: hover fraction and mean speed from the UAVs' displacements, and the
//! shared-cell count from who covers whom.

use uavnes_envsim::baselines::Policy;
use uavnes_envsim::behaviour::BehaviourTracker;
use uavnes_envsim::cells::CellState;
use uavnes_envsim::env::{Env, ExplicitState};
use uavnes_envsim::evaluation::evaluate;
use uavnes_envsim::{Action, Limits};
use uavnes_shared::Config;

/// Every UAV flies at the same constant velocity.
struct Constant {
    v_mps: [f64; 2],
    power_w: f64,
}

impl Policy for Constant {
    fn name(&self) -> &str {
        "constant"
    }
    fn reset(&mut self, _: &Env, _: u64) {}
    fn act(&mut self, _: &Env, actions: &mut [Action]) {
        for a in actions {
            *a = Action {
                v_mps: self.v_mps,
                power_w: self.power_w,
            };
        }
    }
}

#[test]
fn a_fleet_that_stays_hovers_and_one_that_flies_moves_at_its_speed() {
    let c = Config::default_scenario();
    let p = c.uav.p_max_w;
    let still = evaluate(
        &c,
        &mut Constant {
            v_mps: [0.0, 0.0],
            power_w: p,
        },
        2,
        5,
        |_| {},
    );
    let s = still.summary();
    assert_eq!((s.hover_fraction, s.mean_speed_mps), (1.0, 0.0));
    let steps = c.episode.steps * 2;
    let n = c.uav.count;
    assert_eq!(
        still.behaviour.iter().map(|b| b.uav_steps).sum::<u32>(),
        steps * n
    );
    // 12 m/s eastwards: full speed until the area's edge stops a UAV, then hovering there.
    let east = evaluate(
        &c,
        &mut Constant {
            v_mps: [12.0, 0.0],
            power_w: p,
        },
        2,
        5,
        |_| {},
    );
    let e = east.summary();
    assert!(
        e.mean_speed_mps > 0.0 && e.mean_speed_mps <= 12.0 + 1e-9,
        "{}",
        e.mean_speed_mps
    );
    let moving = 1.0 - e.hover_fraction;
    assert!(
        (e.mean_speed_mps - 12.0 * moving).abs() < 0.5,
        "a UAV either flies at 12 m/s or is stopped (bar the step that reaches the edge): {} m/s, {moving} moving",
        e.mean_speed_mps
    );
    assert!(moving > 0.05, "the UAVs did fly: {moving}");
}

/// One sleeping cell whose users sit in a 100 m line; UAV 0 at its west end, UAV 1 at
/// `uav_1_xy_m`, UAV 2 in a corner of the area.
fn one_cell(env: &Env, c: &Config, uav_1_xy_m: [f64; 2]) -> ExplicitState {
    let m = env.dims.n_users;
    let k = env.cell_states().len();
    let centre = [0.0, 300.0];
    let users_xy_m: Vec<[f64; 2]> = (0..m)
        .map(|j| {
            [
                centre[0] - 50.0 + 100.0 * j as f64 / (m - 1) as f64,
                centre[1],
            ]
        })
        .collect();
    let mut cell_states = vec![CellState::Active; k];
    cell_states[1] = CellState::Asleep;
    ExplicitState {
        users_xy_m,
        demand_mbps: vec![0.1; m],
        home_cells: Some(vec![1; m]),
        cell_states,
        uav_xy_m: vec![[centre[0] - 50.0, centre[1]], uav_1_xy_m, corner(env, 0)],
        uav_power_w: vec![c.uav.p_max_w / 2.0; 3],
    }
}

/// A corner of the flight area (0: south-west, 1: south-east), where a UAV stays put.
fn corner(env: &Env, which: usize) -> [f64; 2] {
    let a = env.view().layout.area;
    [if which == 0 { a.x_lo_m } else { a.x_hi_m }, a.y_lo_m]
}

#[test]
fn two_uavs_serving_users_of_one_cell_share_it_and_apart_they_do_not() {
    let c = Config::default_scenario();
    assert_eq!(c.uav.count, 3, "the states below place three UAVs");
    let limits = Limits::from_config(&c);
    let hover = vec![
        Action {
            v_mps: [0.0, 0.0],
            power_w: limits.p_max_w / 2.0
        };
        3
    ];
    let shared_at = |uav_1_xy_m: [f64; 2]| {
        let mut env = Env::new(&c);
        let state = one_cell(&env, &c, uav_1_xy_m);
        env.set_explicit(&state);
        let mut tracker = BehaviourTracker::default();
        tracker.before(&env);
        env.step(&hover);
        tracker.after(&env);
        let per_uav = env.coverage().covered_per_uav.clone();
        (tracker.counts, per_uav)
    };
    let (together, covered) = shared_at([50.0, 300.0]);
    assert!(
        covered[0] > 0 && covered[1] > 0,
        "both ends cover users: {covered:?}"
    );
    assert_eq!((together.steps, together.shared_cell_steps), (1, 1));
    assert_eq!((together.uav_steps, together.hover_steps), (3, 3));
    // UAV 1 far from the cell: UAV 0 serves it alone.
    let east = corner(&Env::new(&c), 1);
    let (apart, covered) = shared_at(east);
    assert_eq!(covered[1], 0, "{covered:?}");
    assert!(covered[0] > 0, "{covered:?}");
    assert_eq!((apart.steps, apart.shared_cell_steps), (1, 0));
}
