//! Every vector of `tests/vectors/` (copied from the shared conformance set) reproduced within
//! its stated tolerance. `tests/vectors/README.md` fixes the conventions.

use serde_json::Value;
use uavnes_envsim::action::{Action, Limits, move_uav};
use uavnes_envsim::cells::CellState;
use uavnes_envsim::channel::{ChannelModel, lin_to_db};
use uavnes_envsim::energy::{GbsPowerModel, UavEnergyModel};
use uavnes_envsim::env::{Env, ExplicitState};
use uavnes_envsim::layout::{Layout, Xy, azimuth_deg, distance_m, wrap_deg};
use uavnes_envsim::radio::{Coverage, Links, coverage_fraction};
use uavnes_shared::Config;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/vectors/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect(&path)).expect("valid JSON")
}

/// |got − expected| ≤ rel·|expected| + abs, abs = 0 for `_W`, `_bps`, `_lin` fields.
fn close(field: &str, got: f64, expected: f64, rel: f64, abs: f64) {
    let abs = if field.ends_with("_W") || field.ends_with("_bps") || field.ends_with("_lin") {
        0.0
    } else {
        abs
    };
    assert!(
        (got - expected).abs() <= rel * expected.abs() + abs,
        "{field}: got {got:e}, expected {expected:e} (diff {:e})",
        got - expected
    );
}

fn check(field: &str, got: f64, expected: &Value) {
    close(
        field,
        got,
        expected
            .as_f64()
            .unwrap_or_else(|| panic!("{field} not a number")),
        1e-6,
        1e-9,
    );
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn xy(v: &Value) -> Xy {
    [f(&v[0]), f(&v[1])]
}

fn state_of(code: i64) -> CellState {
    match code {
        1 => CellState::Active,
        0 => CellState::Asleep,
        -1 => CellState::Failed,
        _ => panic!("cell state {code}"),
    }
}

fn setup() -> (Config, Layout, ChannelModel) {
    let c = Config::default_scenario();
    (c.clone(), Layout::new(&c.layout), ChannelModel::new(&c))
}

#[test]
fn a2g_gain() {
    let v = load("a2g_gain.json");
    let (_, _, ch) = setup();
    let mut plain = ch.clone();
    plain.a2g_excess_loss = false;
    check("beta0_lin", ch.beta0_lin, &v["constants"]["beta0_lin"]);
    for case in v["cases"].as_array().unwrap() {
        let r = f(&case["input"]["ground_distance_m"]);
        let e = &case["expected"];
        let elevation = ch.altitude_m.atan2(r).to_degrees();
        check("d_m", ch.altitude_m.hypot(r), &e["d_m"]);
        check("elevation_deg", elevation, &e["elevation_deg"]);
        check("p_los", ch.p_los(elevation), &e["p_los"]);
        check("eta_db", ch.eta_db(elevation), &e["eta_db"]);
        check(
            "w_without_excess_lin",
            plain.a2g_gain_lin(r),
            &e["w_without_excess_lin"],
        );
        check(
            "w_without_excess_db",
            lin_to_db(plain.a2g_gain_lin(r)),
            &e["w_without_excess_db"],
        );
        check(
            "w_with_excess_lin",
            ch.a2g_gain_lin(r),
            &e["w_with_excess_lin"],
        );
        check(
            "w_with_excess_db",
            lin_to_db(ch.a2g_gain_lin(r)),
            &e["w_with_excess_db"],
        );
    }
}

#[test]
fn gbs_gain() {
    let v = load("gbs_gain.json");
    let (_, layout, ch) = setup();
    check("P_BS_W", ch.gbs_power_w, &v["constants"]["P_BS_W"]);
    for case in v["cases"].as_array().unwrap() {
        let i = &case["input"];
        let e = &case["expected"];
        let cell = &layout.cells[i["cell"].as_u64().unwrap() as usize];
        assert_eq!(cell.site as u64, i["site"].as_u64().unwrap());
        let site = layout.sites_xy_m[cell.site];
        check("site_xy", site[0], &i["site_xy_m"][0]);
        check("site_xy", site[1], &i["site_xy_m"][1]);
        check("boresight_deg", cell.boresight_deg, &i["boresight_deg"]);
        let u = xy(&i["user_xy_m"]);
        let d_used = ch.gbs_distance_m(site, u);
        let off = wrap_deg(azimuth_deg(site, u) - cell.boresight_deg);
        let elev = (ch.bs_height_m - ch.user_height_m)
            .atan2(d_used)
            .to_degrees();
        check("d_2d_m", distance_m(site, u), &e["d_2d_m"]);
        check("d_used_m", d_used, &e["d_used_m"]);
        check("azimuth_deg", azimuth_deg(site, u), &e["azimuth_deg"]);
        check("off_boresight_deg", off, &e["off_boresight_deg"]);
        check(
            "a_h_db",
            ch.antenna.horizontal_attenuation_db(off),
            &e["a_h_db"],
        );
        check("elevation_deg", elev, &e["elevation_deg"]);
        check(
            "a_v_db",
            ch.antenna.vertical_attenuation_db(elev),
            &e["a_v_db"],
        );
        check(
            "antenna_gain_dbi",
            ch.antenna.gain_dbi(off, elev),
            &e["antenna_gain_dbi"],
        );
        let g = ch.gbs_gain_lin(site, cell.boresight_deg, u);
        check("gain_db", lin_to_db(g), &e["gain_db"]);
        check("gain_lin", g, &e["gain_lin"]);
        check("rx_power_W", ch.gbs_power_w * g, &e["rx_power_W"]);
    }
}

#[test]
fn layout_and_home_cells() {
    let v = load("layout.json");
    let (_, layout, _) = setup();
    let sites = v["sites_xy_m"].as_array().unwrap();
    assert_eq!(layout.sites_xy_m.len(), sites.len());
    for (got, want) in layout.sites_xy_m.iter().zip(sites) {
        check("site_x", got[0], &want[0]);
        check("site_y", got[1], &want[1]);
    }
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(layout.cells.len(), cells.len());
    for (k, (got, want)) in layout.cells.iter().zip(cells).enumerate() {
        assert_eq!(want["cell"].as_u64().unwrap() as usize, k);
        assert_eq!(want["site"].as_u64().unwrap() as usize, got.site);
        assert_eq!(want["sector"].as_u64().unwrap() as usize, got.sector);
        check("boresight_deg", got.boresight_deg, &want["boresight_deg"]);
    }
    let a = &v["area"];
    check("x_lo_m", layout.area.x_lo_m, &a["x_lo_m"]);
    check("x_hi_m", layout.area.x_hi_m, &a["x_hi_m"]);
    check("y_lo_m", layout.area.y_lo_m, &a["y_lo_m"]);
    check("y_hi_m", layout.area.y_hi_m, &a["y_hi_m"]);
    check("half_width_m", layout.half_width_m, &a["half_width_m"]);
    for u in v["users"].as_array().unwrap() {
        let p = xy(&u["input"]["user_xy_m"]);
        let e = &u["expected"];
        let site = layout.nearest_site(p);
        assert_eq!(site as u64, e["nearest_site"].as_u64().unwrap(), "{p:?}");
        check(
            "site_distance_m",
            distance_m(p, layout.sites_xy_m[site]),
            &e["site_distance_m"],
        );
        check(
            "azimuth_from_site_deg",
            azimuth_deg(layout.sites_xy_m[site], p),
            &e["azimuth_from_site_deg"],
        );
        assert_eq!(
            layout.home_cell(p) as u64,
            e["home_cell"].as_u64().unwrap(),
            "user at {p:?}"
        );
    }
}

fn radio_case(name: &str) {
    let v = load(name);
    let (c, layout, ch) = setup();
    check("noise_W", ch.noise_w, &v["constants"]["noise_W"]);
    let input = &v["input"];
    let e = &v["expected"];
    let states: Vec<CellState> = input["cell_states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| state_of(s.as_i64().unwrap()))
        .collect();
    let loads: Vec<f64> = input["cell_demand_mbps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| ch.load(f(d)))
        .collect();
    for (k, l) in loads.iter().enumerate() {
        check("cell_load", *l, &e["cell_load"][k]);
    }
    let n = c.uav.count as usize;
    let limits = Limits {
        v_max_mps: c.uav.v_max_mps,
        p_max_w: c.uav.p_max_w,
        sum_power_cap_w: 0.75 * n as f64,
    };
    let mut powers: Vec<f64> = input["uav_power_requested_W"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .collect();
    let scale = limits.cap_powers(&mut powers);
    check("power_scale_factor", scale, &e["power_scale_factor"]);
    for (i, p) in powers.iter().enumerate() {
        check("uav_power_used_W", *p, &e["uav_power_used_W"][i]);
    }
    let uav_xy: Vec<Xy> = input["uav_xy_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(xy)
        .collect();
    let users = input["users"].as_array().unwrap();
    let mut links = Links::default();
    links.clear(n);
    for (idx, u) in users.iter().enumerate() {
        let p = xy(&u["xy_m"]);
        let home = layout.home_cell(p);
        assert_eq!(
            home as u64,
            e["home_cells"][idx].as_u64().unwrap(),
            "home cell of user {idx}"
        );
        let needs = !states[home].is_active();
        assert_eq!(needs, e["needs_service"][idx].as_bool().unwrap());
        if !needs {
            continue;
        }
        let mut interference = 0.0;
        for (k, cell) in layout.cells.iter().enumerate() {
            if states[k].is_active() {
                interference += loads[k]
                    * ch.gbs_power_w
                    * ch.gbs_gain_lin(layout.sites_xy_m[cell.site], cell.boresight_deg, p);
            }
        }
        links.fading.extend(std::iter::repeat_n(1.0, n));
        links.push_user(
            u["user"].as_u64().unwrap() as u32,
            p,
            f(&u["demand_mbps"]),
            interference,
        );
    }
    let sleeping: Vec<u64> = links.users.iter().map(|&u| u64::from(u)).collect();
    let want: Vec<u64> = e["sleeping_cell_users"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert_eq!(sleeping, want);
    links.set_positions(&ch, &uav_xy);
    for link in e["links"].as_array().unwrap() {
        let i = link["uav"].as_u64().unwrap() as usize;
        let user = link["user"].as_u64().unwrap() as u32;
        let s = links.users.iter().position(|&u| u == user).unwrap();
        check("w_lin", links.gain[s * n + i], &link["w_lin"]);
        check(
            "interference_gbs_W",
            links.gbs_interference_w[s],
            &link["interference_gbs_W"],
        );
        let sinr = links.sinr(&ch, &powers, s, i);
        check("sinr_lin", sinr, &link["sinr_lin"]);
        check("rate_bps", ch.rate_bps(sinr), &link["rate_bps"]);
    }
    let mut cov = Coverage::default();
    links.evaluate(&ch, &powers, &mut cov);
    for u in e["users"].as_array().unwrap() {
        let user = u["user"].as_u64().unwrap() as u32;
        let s = links.users.iter().position(|&x| x == user).unwrap();
        assert_eq!(
            u64::from(cov.uav_of[s]),
            u["associated_uav"].as_u64().unwrap(),
            "association of user {user}"
        );
        check("best_rate_bps", cov.best_rate_bps[s], &u["best_rate_bps"]);
        assert_eq!(
            cov.covered[s],
            u["covered"].as_bool().unwrap(),
            "coverage of user {user}"
        );
    }
    let counts: Vec<u64> = cov.covered_per_uav.iter().map(|&x| u64::from(x)).collect();
    let want: Vec<u64> = e["covered_count_per_uav"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert_eq!(counts, want);
    assert_eq!(links.len() as u64, e["S"].as_u64().unwrap());
    let mut total = 0.0;
    for (i, &k) in cov.covered_per_uav.iter().enumerate() {
        let ci = coverage_fraction(k, links.len());
        check("C_per_uav", ci, &e["C_per_uav"][i]);
        total += ci;
    }
    check("coverage", total, &e["coverage"]);
}

#[test]
fn radio_case_1_basic() {
    radio_case("radio_case_1_basic.json");
}

#[test]
fn radio_case_2_power_cap() {
    radio_case("radio_case_2_power_cap.json");
}

#[test]
fn radio_case_3_tie() {
    radio_case("radio_case_3_tie.json");
}

#[test]
fn radio_case_4_outage() {
    radio_case("radio_case_4_outage.json");
}

#[test]
fn energy_and_clipping() {
    let v = load("energy.json");
    let c = Config::default_scenario();
    let layout = Layout::new(&c.layout);
    let model = UavEnergyModel::new(&c);
    let limits = Limits {
        v_max_mps: 20.0,
        p_max_w: 1.0,
        sum_power_cap_w: 2.25,
    };
    check("E_max_J", model.e_max_j(), &v["E_max_J"]);
    for fleet in v["fleet_steps"].as_array().unwrap() {
        let i = &fleet["input"];
        let e = &fleet["expected"];
        let mut powers: Vec<f64> = i["power_W"].as_array().unwrap().iter().map(f).collect();
        let scale = limits.cap_powers(&mut powers);
        check("power_scale_factor", scale, &e["power_scale_factor"]);
        let mut total = 0.0;
        for (k, u) in e["uavs"].as_array().unwrap().iter().enumerate() {
            let v_req = xy(&i["velocity_mps"][k]);
            let v_clip = limits.clip_velocity(v_req);
            let speed = v_clip[0].hypot(v_clip[1]);
            check(
                "speed_requested_mps",
                v_req[0].hypot(v_req[1]),
                &u["speed_requested_mps"],
            );
            check("velocity_mps", v_clip[0], &u["velocity_mps"][0]);
            check("velocity_mps", v_clip[1], &u["velocity_mps"][1]);
            check("speed_mps", speed, &u["speed_mps"]);
            let q = move_uav(&layout.area, xy(&i["uav_xy_m"][k]), v_clip, 1.0);
            check("position_after_m", q[0], &u["position_after_m"][0]);
            check("position_after_m", q[1], &u["position_after_m"][1]);
            check("power_W", powers[k], &u["power_W"]);
            check(
                "propulsion_J",
                model.propulsion_j(speed),
                &u["propulsion_J"],
            );
            let energy = model.energy_j(speed, powers[k]);
            check("energy_J", energy, &u["energy_J"]);
            let reward = f(&i["C_per_uav"][k]) - 0.1 * energy / model.e_max_j();
            check("reward", reward, &u["reward"]);
            total += energy;
        }
        check("uav_energy_total_J", total, &e["uav_energy_total_J"]);
    }
    for case in v["tanh_action_mapping"]["cases"].as_array().unwrap() {
        let e = &case["expected"];
        let acts: Vec<Action> = case["input"]["action"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| limits.from_tanh([f(&a[0]) as f32, f(&a[1]) as f32, f(&a[2]) as f32]))
            .collect();
        let mut powers: Vec<f64> = acts.iter().map(|a| a.power_w).collect();
        for (k, a) in acts.iter().enumerate() {
            check(
                "velocity_mapped_mps",
                a.v_mps[0],
                &e["velocity_mapped_mps"][k][0],
            );
            check(
                "velocity_mapped_mps",
                a.v_mps[1],
                &e["velocity_mapped_mps"][k][1],
            );
            check("power_mapped_W", a.power_w, &e["power_mapped_W"][k]);
        }
        check(
            "power_scale_factor",
            limits.cap_powers(&mut powers),
            &e["power_scale_factor"],
        );
        for (k, a) in acts.iter().enumerate() {
            let v_clip = limits.clip_velocity(a.v_mps);
            let speed = v_clip[0].hypot(v_clip[1]);
            check("velocity_mps", v_clip[0], &e["velocity_mps"][k][0]);
            check("velocity_mps", v_clip[1], &e["velocity_mps"][k][1]);
            check("speed_mps", speed, &e["speed_mps"][k]);
            check("power_W", powers[k], &e["power_W"][k]);
            check(
                "energy_J",
                model.energy_j(speed, powers[k]),
                &e["energy_J"][k],
            );
        }
    }
    let gbs = GbsPowerModel::new(&c.gbs_power);
    let ch = ChannelModel::new(&c);
    let cell_power = |state: i64, load: f64| {
        if state == 1 {
            gbs.active_w(load)
        } else {
            gbs.inactive_w()
        }
    };
    for case in v["earth_cells"].as_array().unwrap() {
        let state = case["input"]["state"].as_i64().unwrap();
        let load = ch.load(f(&case["input"]["demand_mbps"]));
        check("load", load, &case["expected"]["load"]);
        check(
            "power_W",
            cell_power(state, load),
            &case["expected"]["power_W"],
        );
    }
    let s = &v["system_energy"];
    let mut gbs_j = 0.0;
    let mut all_on = 0.0;
    for (k, (st, d)) in s["input"]["cell_states"]
        .as_array()
        .unwrap()
        .iter()
        .zip(s["input"]["cell_demand_mbps"].as_array().unwrap())
        .enumerate()
    {
        let load = ch.load(f(d));
        check("cell_load", load, &s["expected"]["cell_load"][k]);
        let p = cell_power(st.as_i64().unwrap(), load);
        check("cell_power_W", p, &s["expected"]["cell_power_W"][k]);
        gbs_j += p;
        all_on += gbs.active_w(load);
    }
    let uav: f64 = s["input"]["uav_energy_J"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .sum();
    check("gbs_energy_J", gbs_j, &s["expected"]["gbs_energy_J"]);
    check(
        "system_energy_J",
        gbs_j + uav,
        &s["expected"]["system_energy_J"],
    );
    check(
        "all_cell_on_energy_J",
        all_on,
        &s["expected"]["all_cell_on_energy_J"],
    );
    check(
        "energy_saving",
        1.0 - (gbs_j + uav) / all_on,
        &s["expected"]["energy_saving"],
    );
}

#[test]
fn observation_and_global_state() {
    let v = load("observation.json");
    let c = Config::default_scenario();
    let mut env = Env::new(&c);
    let i = &v["input"];
    let users = i["users"].as_array().unwrap();
    let state = ExplicitState {
        users_xy_m: users.iter().map(|u| xy(&u["xy_m"])).collect(),
        demand_mbps: users.iter().map(|u| f(&u["demand_mbps"])).collect(),
        home_cells: Some(
            i["home_cells"]
                .as_array()
                .unwrap()
                .iter()
                .map(|h| h.as_u64().unwrap() as usize)
                .collect(),
        ),
        cell_states: i["cell_states"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| state_of(s.as_i64().unwrap()))
            .collect(),
        uav_xy_m: i["uav_xy_m"].as_array().unwrap().iter().map(xy).collect(),
        uav_power_w: i["uav_power_W"].as_array().unwrap().iter().map(f).collect(),
    };
    env.set_explicit(&state);
    let e = &v["expected"];
    let needs: Vec<bool> = e["needs_service"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_bool().unwrap())
        .collect();
    assert_eq!(env.needs_service(), &needs[..]);
    let view = env.view();
    let mut obs = vec![0f32; env.dims.obs];
    for (k, per) in e["per_uav"].as_array().unwrap().iter().enumerate() {
        let (nearest, n) =
            view.nearest_users(state.uav_xy_m[k], env.dims.n_slots, c.observation.radius_m);
        let got: Vec<u64> = nearest[..n].iter().map(|&(_, j)| j as u64).collect();
        let want: Vec<u64> = per["nearest_users"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect();
        assert_eq!(got, want, "nearest users of UAV {k}");
        env.observation(k, &mut obs);
        let want = e["observations"][k].as_array().unwrap();
        assert_eq!(obs.len(), want.len());
        for (idx, (g, w)) in obs.iter().zip(want).enumerate() {
            close(
                &format!("observation[{k}][{idx}]"),
                f64::from(*g),
                f(w),
                1e-6,
                1e-6,
            );
        }
    }
    let mut s = vec![0f32; env.dims.state];
    env.global_state(&mut s);
    let want = e["global_state"].as_array().unwrap();
    assert_eq!(s.len(), want.len());
    for (idx, (g, w)) in s.iter().zip(want).enumerate() {
        close(
            &format!("global_state[{idx}]"),
            f64::from(*g),
            f(w),
            1e-6,
            1e-6,
        );
    }
}
