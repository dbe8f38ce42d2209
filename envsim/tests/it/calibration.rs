//! The default scenario lands in the paper's regime (SCENARIO.md, "Calibration"): Greedy
//! 70–85 %, Random below 45 %, KNN-Fixed in between. 30 fixed evaluation episodes.

use uavnes_envsim::baselines;
use uavnes_envsim::evaluation::evaluate;
use uavnes_shared::Config;

#[test]
fn default_scenario_is_in_the_papers_regime() {
    let c = Config::default_scenario();
    let cov = |name: &str| {
        let mut p = baselines::by_name(name, &c).unwrap();
        evaluate(&c, p.as_mut(), 30, 2024, |_| {})
            .summary()
            .coverage
            .mean
    };
    let (greedy, knn, random) = (cov("greedy"), cov("knn"), cov("random"));
    assert!((0.70..=0.85).contains(&greedy), "greedy {greedy}");
    assert!(random < 0.45, "random {random}");
    assert!(
        random < knn && knn < greedy,
        "knn {knn} not between random {random} and greedy {greedy}"
    );
}
