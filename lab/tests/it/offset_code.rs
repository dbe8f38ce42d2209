//! `lab.offset_scale_m` = d₀: the observed users' offsets are written as Δ/(‖Δ‖ + d₀) instead of
//! Δ/half-width, and nothing else of o_i changes.

use uavnes_envsim::Env;
use uavnes_envsim::layout::Layout;
use uavnes_envsim::observation::{OffsetCode, UserSlots};

#[test]
fn offset_scale_rewrites_the_user_offsets_and_nothing_else() {
    let d0 = 50.0;
    let plain_cfg = uavnes_shared::Config::default_scenario();
    let soft_cfg = uavnes_lab::config_builder()
        .set(&format!("lab.offset_scale_m={d0}"))
        .build()
        .unwrap();
    let mut plain = Env::new(&plain_cfg);
    let mut soft = uavnes_lab::env(&soft_cfg);
    assert_eq!(soft.dims, plain.dims);
    let w = Layout::new(&plain_cfg.layout).half_width_m;
    let users = plain.spec().obs.range(UserSlots::NAME).unwrap();
    assert_eq!(soft.spec().obs.range(UserSlots::NAME), Some(users.clone()));
    let (mut a, mut b) = (vec![0f32; plain.dims.obs], vec![0f32; plain.dims.obs]);
    let mut offsets = 0;
    for seed in [11u64, 12, 13] {
        plain.reset(seed);
        soft.reset(seed);
        for i in 0..plain.dims.n_uavs {
            plain.observation(i, &mut a);
            soft.observation(i, &mut b);
            for k in (0..a.len()).filter(|k| !users.contains(k)) {
                assert_eq!(a[k], b[k], "value {k} of o_{i} is not a user offset");
            }
            for (p, s) in a[users.clone()]
                .chunks_exact(3)
                .zip(b[users.clone()].chunks_exact(3))
            {
                assert_eq!(p[2], s[2], "the demand is written as before");
                // Back to metres from the paper's code, then forward to the saturating one.
                let (dx, dy) = (f64::from(p[0]) * w, f64::from(p[1]) * w);
                if dx == 0.0 && dy == 0.0 {
                    assert_eq!((s[0], s[1]), (0.0, 0.0), "an empty slot stays zero");
                    continue;
                }
                let r = dx.hypot(dy) + d0;
                assert!(
                    (f64::from(s[0]) - dx / r).abs() < 1e-4,
                    "Δx {dx} m: {}",
                    s[0]
                );
                assert!(
                    (f64::from(s[1]) - dy / r).abs() < 1e-4,
                    "Δy {dy} m: {}",
                    s[1]
                );
                offsets += 1;
            }
        }
    }
    assert!(offsets > 10, "only {offsets} observed users");
}

#[test]
fn the_saturating_code_decodes_what_it_encodes() {
    let code = OffsetCode {
        half_width_m: 1000.0,
        saturation_m: 50.0,
    };
    for d in [[0.0, 0.0], [3.0, -4.0], [-480.0, 120.0], [900.0, 900.0]] {
        let (u, v) = code.encode(d);
        assert!(u.hypot(v) < 1.0, "‖code‖ < 1 at {d:?}");
        let back = code.decode((u, v));
        assert!(
            (back[0] - d[0]).abs() < 1e-9 && (back[1] - d[1]).abs() < 1e-9,
            "{d:?} → {back:?}"
        );
    }
}
