//! The evaluation table: one row per policy (coverage ± 95 % CI, reward per step, energies,
//! saving, QoS held), then how each policy flies. What `uavnes eval` prints and what the Python
//! package's `evaluate` returns, written once.

use crate::evaluation::{MeanCi, PolicyEvaluation};
use std::fmt::Write as _;

/// The heading line and the table, as `uavnes eval` prints them.
pub fn text(results: &[PolicyEvaluation], seed: u64, config_fingerprint: &str) -> String {
    let n = results.first().map_or(0, |r| r.episodes.len());
    format!(
        "evaluation: {n} episodes per policy, seed {seed}, config {config_fingerprint} (coverage: mean ± 95 % CI; energy per episode; QoS held: steps where no covered user lost service; hover: UAV-steps below 0.5 m/s; shared cell: steps on which two UAVs mostly serve the same cell)\n{}",
        table(results)
    )
}

fn pct(m: &MeanCi) -> String {
    if m.mean.is_nan() {
        "—".into()
    } else if m.ci95.is_nan() {
        format!("{:.2} %", 100.0 * m.mean)
    } else {
        format!("{:.2} ± {:.2} %", 100.0 * m.mean, 100.0 * m.ci95)
    }
}

fn fraction(x: f64) -> String {
    if x.is_nan() {
        "—".into()
    } else {
        format!("{:.1} %", 100.0 * x)
    }
}

/// The table as text (also what `print_table` prints).
pub fn table(results: &[PolicyEvaluation]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:>18} {:>12} {:>14} {:>16} {:>10} {:>9}",
        "policy",
        "coverage",
        "reward/step",
        "UAV energy kJ",
        "system energy kJ",
        "saving",
        "QoS held"
    );
    for r in results {
        let m = r.summary();
        let _ = writeln!(
            s,
            "{:<10} {:>18} {:>12.4} {:>14.2} {:>16.1} {:>9.2}% {:>9}",
            m.policy,
            pct(&m.coverage),
            m.reward_per_step.mean,
            m.uav_energy_j.mean / 1e3,
            m.system_energy_j.mean / 1e3,
            100.0 * m.energy_saving,
            fraction(m.qos_held)
        );
    }
    let _ = writeln!(
        s,
        "{:<10} {:>9} {:>10} {:>12}",
        "flight", "hover", "speed m/s", "shared cell"
    );
    for r in results {
        let m = r.summary();
        let _ = writeln!(
            s,
            "{:<10} {:>9} {:>10.1} {:>12}",
            m.policy,
            fraction(m.hover_fraction),
            m.mean_speed_mps,
            fraction(m.shared_cell_fraction)
        );
    }
    // Coverage is undefined in an episode where no user ever needed a UAV (its mean and CI
    // are over the others): say so when that happened.
    let run = results.first().map_or(0, |r| r.episodes.len());
    let defined = results
        .iter()
        .map(|r| r.summary().coverage.n)
        .filter(|&n| n > 0)
        .min()
        .unwrap_or(0);
    if defined < run {
        let _ = writeln!(
            s,
            "coverage is over the {defined} of {run} episodes in which some user needed a UAV (its cell asleep or failed)"
        );
    }
    s
}
