//! The evaluation table on the terminal and as CSV / JSON files.

use std::fmt::Write as _;
use std::path::Path;
use uavnes_envsim::evaluation::{MeanCi, PolicyEvaluation};
use uavnes_shared::Config;

fn pct(m: &MeanCi) -> String {
    if m.mean.is_nan() {
        "—".into()
    } else if m.ci95.is_nan() {
        format!("{:.2} %", 100.0 * m.mean)
    } else {
        format!("{:.2} ± {:.2} %", 100.0 * m.mean, 100.0 * m.ci95)
    }
}

/// The table as text (also what `print_table` prints).
pub fn table(results: &[PolicyEvaluation]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:>18} {:>12} {:>14} {:>16} {:>10}",
        "policy", "coverage", "reward/step", "UAV energy kJ", "system energy kJ", "saving"
    );
    for r in results {
        let m = r.summary();
        let _ = writeln!(
            s,
            "{:<10} {:>18} {:>12.4} {:>14.2} {:>16.1} {:>9.2}%",
            m.policy,
            pct(&m.coverage),
            m.reward_per_step.mean,
            m.uav_energy_j.mean / 1e3,
            m.system_energy_j.mean / 1e3,
            100.0 * m.energy_saving
        );
    }
    s
}

pub fn print_table(results: &[PolicyEvaluation], config: &Config, seed: u64) {
    let n = results.first().map_or(0, |r| r.episodes.len());
    println!(
        "evaluation: {n} episodes per policy, seed {seed}, config {:016x} (coverage: mean ± 95 % CI; energy per episode)",
        config.fingerprint()
    );
    print!("{}", table(results));
}

/// `eval.csv` (one row per policy and episode, then the summaries), `eval.json`, and the
/// evaluation figures (PNG and SVG).
pub fn write_outputs(
    dir: &Path,
    results: &[PolicyEvaluation],
    config: &Config,
    seed: u64,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut csv = String::from(
        "policy,episode,coverage,reward_per_step,uav_energy_j,system_energy_j,all_on_energy_j,steps_with_sleeping_users\n",
    );
    for r in results {
        for (e, x) in r.episodes.iter().enumerate() {
            let _ = writeln!(
                csv,
                "{},{e},{},{},{},{},{},{}",
                r.policy,
                x.coverage,
                x.reward_per_step,
                x.uav_energy_j,
                x.system_energy_j,
                x.all_on_energy_j,
                x.steps_with_sleeping_users
            );
        }
    }
    write_atomic(&dir.join("eval.csv"), csv.as_bytes())?;
    let json = serde_json::json!({
        "seed": seed,
        "config_fingerprint": format!("{:016x}", config.fingerprint()),
        "summaries": results.iter().map(PolicyEvaluation::summary).collect::<Vec<_>>(),
        "policies": results,
    });
    write_atomic(
        &dir.join("eval.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    // The paper's Figs. 4 and 5 and the energy comparison, next to the numbers they show.
    let mut figures = Vec::new();
    for r in [
        crate::figures::reward_by_step(results, dir),
        crate::figures::coverage_by_episode(results, dir),
        crate::figures::energy(results, dir),
    ] {
        figures.extend(r.map_err(std::io::Error::other)?);
    }
    for f in figures
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
    {
        println!("figure {}", f.display());
    }
    Ok(())
}

/// Write to a temporary file, fsync, rename, fsync the directory: a crash never leaves a
/// half-written file, and a rename that returned survives a power loss. On failure the
/// temporary file is removed, the old file is untouched, and the error names the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let r = write_synced(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .and_then(|()| sync_dir(path.parent().unwrap_or(Path::new("."))));
    r.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        std::io::Error::new(e.kind(), format!("writing {}: {e}", path.display()))
    })
}

/// Creates (truncates) `path`, writes `bytes` and fsyncs the file.
pub fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// fsyncs a directory, so the renames and creations in it are durable.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    std::fs::File::open(dir)?.sync_all()
}
