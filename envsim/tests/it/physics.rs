//! Properties of the physics, checked on random inputs (proptest).

use proptest::prelude::*;
use uavnes_envsim::action::{Action, Limits};
use uavnes_envsim::baselines::{self, Policy};
use uavnes_envsim::channel::ChannelModel;
use uavnes_envsim::energy::UavEnergyModel;
use uavnes_envsim::env::Env;
use uavnes_envsim::layout::{Layout, azimuth_deg, wrap_deg};
use uavnes_envsim::radio::{Coverage, Links};
use uavnes_shared::Config;

fn cfg() -> Config {
    Config::default_scenario()
}

fn links_for(ch: &ChannelModel, users: &[[f64; 2]], uavs: &[[f64; 2]], gbs_w: f64) -> Links {
    let mut l = Links::default();
    l.clear(uavs.len());
    for (j, u) in users.iter().enumerate() {
        l.fading.extend(std::iter::repeat_n(1.0, uavs.len()));
        l.push_user(j as u32, *u, 1.0, gbs_w);
    }
    l.set_positions(ch, uavs);
    l
}

proptest! {
    #[test]
    fn a2g_path_loss_decreases_with_distance(r in 0.0f64..3000.0, dr in 0.01f64..500.0, excess in any::<bool>()) {
        let mut ch = ChannelModel::new(&cfg());
        ch.a2g_excess_loss = excess;
        prop_assert!(ch.a2g_gain_lin(r + dr) < ch.a2g_gain_lin(r));
    }

    #[test]
    fn gbs_path_loss_decreases_with_distance(d in 35.0f64..3000.0, dd in 0.01f64..500.0) {
        let ch = ChannelModel::new(&cfg());
        let pl = |d: f64| ch.gbs_pathloss_intercept_db + ch.gbs_pathloss_slope_db * d.log10();
        prop_assert!(pl(d + dd) > pl(d));
    }

    #[test]
    fn sinr_monotone_in_own_and_interferer_power(
        ux in -700.0f64..700.0, uy in -700.0f64..700.0,
        p0 in 0.01f64..1.0, p1 in 0.0f64..1.0, dp in 0.001f64..0.5,
        gbs in 0.0f64..1e-8,
    ) {
        let ch = ChannelModel::new(&cfg());
        let l = links_for(&ch, &[[ux, uy]], &[[0.0, 0.0], [300.0, 100.0]], gbs);
        let base = l.sinr(&ch, &[p0, p1], 0, 0);
        prop_assert!(l.sinr(&ch, &[p0 + dp, p1], 0, 0) > base);
        prop_assert!(l.sinr(&ch, &[p0, p1 + dp], 0, 0) < base);
        prop_assert!(ch.rate_bps(base) >= 0.0);
    }

    /// The climb's "covered?" compares SINRs with the demand's; that must be the rate's answer.
    #[test]
    fn the_sinr_a_rate_needs_inverts_the_rate(rate_mbps in 0.0f64..25.0) {
        let ch = ChannelModel::new(&cfg());
        let r = rate_mbps * 1e6;
        let s = ch.sinr_for_rate(r);
        prop_assert!((ch.rate_bps(s) - r).abs() <= 1e-9 * r.max(1.0));
        prop_assert!(ch.rate_bps(s * (1.0 + 1e-9) + 1e-300) >= r);
        prop_assert!(ch.rate_bps(s * (1.0 - 1e-6)) < r || r == 0.0);
    }

    #[test]
    fn every_user_is_associated_once_and_coverage_is_a_fraction(
        users in prop::collection::vec((-780.0f64..780.0, -720.0f64..720.0), 1..60),
        uavs in prop::collection::vec((-780.0f64..780.0, -720.0f64..720.0, 0.0f64..1.0), 1..6),
    ) {
        let ch = ChannelModel::new(&cfg());
        let users: Vec<[f64; 2]> = users.into_iter().map(|(x, y)| [x, y]).collect();
        let pos: Vec<[f64; 2]> = uavs.iter().map(|u| [u.0, u.1]).collect();
        let powers: Vec<f64> = uavs.iter().map(|u| u.2).collect();
        let l = links_for(&ch, &users, &pos, 1e-10);
        let mut c = Coverage::default();
        l.evaluate(&ch, &powers, &mut c);
        prop_assert_eq!(c.uav_of.len(), users.len());
        prop_assert!(c.uav_of.iter().all(|&i| (i as usize) < pos.len()));
        let covered = c.covered.iter().filter(|&&x| x).count() as u32;
        prop_assert_eq!(covered, c.total_covered());
        let frac = f64::from(c.total_covered()) / users.len() as f64;
        prop_assert!((0.0..=1.0).contains(&frac));
    }

    #[test]
    fn clipping_respects_every_limit(
        v in prop::collection::vec((-1e3f64..1e3, -1e3f64..1e3), 3),
        p in prop::collection::vec(-5.0f64..5.0, 3),
    ) {
        let c = cfg();
        let l = Limits { v_max_mps: c.uav.v_max_mps, p_max_w: c.uav.p_max_w, sum_power_cap_w: 2.25 };
        let mut powers = p.clone();
        l.cap_powers(&mut powers);
        prop_assert!(powers.iter().all(|&x| (0.0..=l.p_max_w).contains(&x)));
        prop_assert!(powers.iter().sum::<f64>() <= l.sum_power_cap_w * (1.0 + 1e-12));
        let energy = UavEnergyModel::new(&c);
        for (vx, vy) in v {
            let vc = l.clip_velocity([vx, vy]);
            let speed = vc[0].hypot(vc[1]);
            prop_assert!(speed <= l.v_max_mps * (1.0 + 1e-12));
            for &pw in &powers {
                let e = energy.energy_j(speed, pw);
                prop_assert!(e >= 0.0 && e <= energy.e_max_j() * (1.0 + 1e-12));
            }
        }
    }

    #[test]
    fn env_steps_keep_limits_and_coverage_bounds(seed in 0u64..1000, acts in prop::collection::vec(-3.0f32..3.0, 9)) {
        let c = cfg();
        let mut env = Env::new(&c);
        env.reset(seed);
        let actions: Vec<Action> = acts.chunks(3).map(|a| env.limits.from_tanh([a[0], a[1], a[2]])).collect();
        for _ in 0..5 {
            let info = env.step(&actions);
            prop_assert!((0.0..=1.0 + 1e-12).contains(&info.coverage));
            prop_assert!(info.uav_energy_j >= 0.0);
            prop_assert!(env.uav_power_w().iter().sum::<f64>() <= env.limits.sum_power_cap_w * (1.0 + 1e-12));
            prop_assert!(env.uav_xy_m().iter().all(|q| env.layout.area.contains(*q)));
        }
    }
}

#[test]
fn every_user_has_exactly_one_home_cell_facing_it() {
    let c = cfg();
    let layout = Layout::new(&c.layout);
    let mut env = Env::new(&c);
    for seed in 0..20 {
        env.reset(seed);
        for (p, &home) in env.users_xy_m().iter().zip(env.home_cells()) {
            assert!(home < layout.n_cells());
            let cell = layout.cells[home];
            let off =
                wrap_deg(azimuth_deg(layout.sites_xy_m[cell.site], *p) - cell.boresight_deg).abs();
            // Three sectors at 120° spacing: the home sector's boresight is within 60° (+ rounding).
            assert!(off <= 60.0 + 1e-9, "user {p:?} home {home} off {off}");
            assert_eq!(cell.site, layout.nearest_site(*p));
        }
    }
}

#[test]
fn sector_boresights_are_30_150_270() {
    let layout = Layout::new(&cfg().layout);
    for (k, cell) in layout.cells.iter().enumerate() {
        assert_eq!(k, cell.site * 3 + cell.sector);
        assert_eq!(cell.boresight_deg, [30.0, 150.0, 270.0][cell.sector]);
    }
}

#[test]
fn all_cell_on_has_no_sleeping_cell_users() {
    let mut c = cfg();
    c.cells.mode = uavnes_shared::config::CellMode::AllOn;
    let mut env = Env::new(&c);
    let mut policy = baselines::AllOn;
    let mut actions = vec![Action::default(); 3];
    for seed in 0..10 {
        env.reset(seed);
        policy.reset(&env, seed);
        loop {
            assert!(env.needs_service().iter().all(|&n| !n));
            policy.act(&env, &mut actions);
            let info = env.step(&actions);
            assert_eq!(info.sleeping_users, 0);
            assert_eq!(info.gbs_energy_j, info.all_on_energy_j);
            if info.done {
                break;
            }
        }
    }
}

#[test]
fn energy_saving_cells_sleep_at_episode_start() {
    let c = cfg();
    let mut env = Env::new(&c);
    let (mut asleep, mut total) = (0usize, 0usize);
    for seed in 0..100 {
        env.reset(seed);
        asleep += env.cell_states().iter().filter(|s| !s.is_active()).count();
        total += env.cell_states().len();
    }
    let frac = asleep as f64 / total as f64;
    assert!((0.2..=0.4).contains(&frac), "asleep at start {frac}");
}
