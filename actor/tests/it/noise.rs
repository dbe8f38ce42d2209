//! The OU exploration noise: σ decays to its floor and the process reverts to μ.

use rand::SeedableRng;
use uavnes_actor::noise::OuNoise;

#[test]
fn sigma_decays_to_its_floor_and_noise_reverts_to_mu() {
    let c = uavnes_shared::Config::default_scenario();
    let mut n = OuNoise::new(&c.noise, 3, 1.0);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
    n.sample(&mut rng);
    assert!((n.sigma() - 0.2 * 0.9999).abs() < 1e-12);
    for _ in 0..100_000 {
        n.sample(&mut rng);
    }
    assert_eq!(n.sigma(), 0.01);
    // With σ at its floor the process stays near μ = 0 (stationary sd σ/√(2θ) ≈ 0.018).
    let mean_abs: f64 = (0..1000).map(|_| n.sample(&mut rng)[0].abs()).sum::<f64>() / 1000.0;
    assert!(mean_abs < 0.05, "{mean_abs}");
}
