//! The shaping potential on its own: the expected coverage of a fleet over a few users.

use uavnes_envsim::channel::ChannelModel;
use uavnes_envsim::layout::Xy;
use uavnes_lab::shaping::{Fleet, Users, expected_coverage};
use uavnes_shared::config::ConfigBuilder;

fn channel() -> ChannelModel {
    ChannelModel::new(&ConfigBuilder::new().build().unwrap())
}

/// Five users around (0, 0) with 2 Mbit/s each, no GBS interference.
fn run(ch: &ChannelModel, uavs: &[Xy], powers_w: &[f64]) -> Vec<f64> {
    let xy: Vec<Xy> = (0..5).map(|k| [10.0 * k as f64, -5.0 * k as f64]).collect();
    let users = Users {
        xy_m: &xy,
        demand_bps: &[2e6; 5],
        gbs_interference_w: &[0.0; 5],
    };
    let fleet = Fleet {
        xy_m: uavs,
        powers_w,
    };
    let mut gains = vec![0.0; uavs.len()];
    let mut out = vec![f64::NAN; uavs.len()];
    expected_coverage(ch, &users, &fleet, 0.5, &mut gains, &mut out);
    out
}

#[test]
fn the_potential_rises_as_a_uav_closes_in_and_counts_each_user_once() {
    let ch = channel();
    let mut last = 0.0;
    for d in [3000.0, 1500.0, 800.0, 400.0, 200.0, 0.0] {
        let c = run(&ch, &[[d, 0.0], [5000.0, 5000.0]], &[1.0, 1.0]);
        assert!(c[0] > last, "ĉ_0 {} at {d} m after {last}", c[0]);
        assert!(c.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(c.iter().sum::<f64>() <= 1.0 + 1e-12);
        last = c[0];
    }
    assert!(last > 0.9, "a UAV above its users: ĉ_0 = {last}");
    // Two UAVs over the same users share them and interfere: together below one alone.
    let both = run(&ch, &[[0.0, 0.0], [30.0, 0.0]], &[1.0, 1.0]);
    assert!(both.iter().sum::<f64>() < last);
}

#[test]
fn no_user_needing_service_gives_no_potential() {
    let ch = channel();
    let uavs = [[0.0, 0.0], [40.0, 0.0]];
    let none = Users {
        xy_m: &[],
        demand_bps: &[],
        gbs_interference_w: &[],
    };
    let fleet = Fleet {
        xy_m: &uavs,
        powers_w: &[1.0, 1.0],
    };
    let mut out = [f64::NAN; 2];
    expected_coverage(&ch, &none, &fleet, 0.5, &mut [0.0; 2], &mut out);
    assert_eq!(out, [0.0, 0.0]);
}
