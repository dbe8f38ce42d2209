//! The traffic generator reproduces each class's mean (surges off) within 10 % over long runs,
//! and the surge chain raises demand as configured.

use rand::SeedableRng;
use uavnes_envsim::traffic::Traffic;
use uavnes_shared::Config;
use uavnes_shared::streams::StreamRng;

fn class_means(surge: f64, steps: usize) -> (Vec<f64>, Vec<f64>) {
    let mut c = Config::default_scenario();
    c.traffic.surge_probability = surge;
    let mut t = Traffic::new(&c.traffic);
    let mut rng = StreamRng::seed_from_u64(5);
    let users = 500;
    t.reset(users, &mut rng);
    let k = c.traffic.classes.len();
    let mut sum = vec![0.0; k];
    let mut n = vec![0usize; k];
    for _ in 0..steps {
        t.step(&mut rng);
        for j in 0..users {
            sum[t.class_of(j)] += t.demand_mbps()[j];
            n[t.class_of(j)] += 1;
        }
    }
    let means = sum.iter().zip(&n).map(|(s, n)| s / *n as f64).collect();
    (
        means,
        c.traffic.classes.iter().map(|k| k.mean_mbps).collect(),
    )
}

#[test]
fn class_means_within_ten_percent() {
    let (got, want) = class_means(0.0, 4000);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!((g - w).abs() <= 0.1 * w, "class {k}: mean {g} vs {w}");
    }
}

#[test]
fn surges_raise_demand() {
    let (calm, _) = class_means(0.0, 1000);
    let (surging, _) = class_means(0.02, 1000);
    // Surges (×2–4 for 5–20 steps, p = 0.02) lift every steady class's mean by 20 % or more.
    assert!(surging[0] > 1.2 * calm[0], "{surging:?} vs {calm:?}");
}

#[test]
fn demand_is_capped() {
    let c = Config::default_scenario();
    let mut t = Traffic::new(&c.traffic);
    let mut rng = StreamRng::seed_from_u64(9);
    t.reset(300, &mut rng);
    for _ in 0..500 {
        t.step(&mut rng);
        assert!(
            t.demand_mbps()
                .iter()
                .all(|&d| (0.0..=c.traffic.demand_cap_mbps).contains(&d))
        );
    }
}
