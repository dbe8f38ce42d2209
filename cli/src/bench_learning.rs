//! `uavnes bench learning`: the learning protocol. One configuration is trained on several
//! seeds (the run is the unit); each run is evaluated against the baselines on the same
//! episodes (its seed's); the table gives each policy's coverage, reward per step and flight
//! (hover, speed, shared cell) as the mean ± 95 % CI over the seeds, and the paired difference
//! to KNN-Fixed per seed, so that a claim rests on runs and not on one run's luck.
//!
//! Every seed is a real `uavnes train` (a child process of this binary) in `OUT/seed-S`. A seed
//! whose run directory already holds the evaluation of this configuration is read, not trained
//! again; one with a checkpoint but no evaluation (an interrupted run) is resumed. So an
//! interrupted protocol continues where it stopped when the same command is run again.

use crate::report::figures::{self, MetricsRow, read_evaluation, read_metrics};
use anyhow::{Context, bail};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;
use uavnes_envsim::evaluation::{MeanCi, Summary};
use uavnes_shared::Config;
use uavnes_shared::durable::write_atomic;

/// Fewer seeds than this make a measurement, not a learning claim (docs/experiments.md).
pub const CLAIM_SEEDS: usize = 7;

/// The policy every other is compared with.
pub const REFERENCE: &str = "knn";

/// What to run.
#[derive(Debug, Clone)]
pub struct LearningSpec {
    /// The effective configuration (what each run's `config.toml` must be).
    pub config: Config,
    pub seeds: Vec<u64>,
    pub out: PathBuf,
    /// Arguments of every `uavnes train`: actors, budget, and the configuration flags.
    pub train_args: Vec<String>,
}

/// One seed's evaluation and training figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeedResult {
    pub seed: u64,
    /// Training wall time, s (the last `metrics.csv` row).
    pub train_s: f64,
    pub episodes: u64,
    pub summaries: Vec<Summary>,
    #[serde(skip)]
    pub metrics: Vec<MetricsRow>,
}

impl SeedResult {
    fn summary(&self, policy: &str) -> Option<&Summary> {
        self.summaries.iter().find(|s| s.policy == policy)
    }
}

/// One policy over the seeds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PolicyRow {
    pub policy: String,
    pub coverage: MeanCi,
    /// Per seed: coverage − KNN-Fixed's on the same episodes.
    pub coverage_vs_reference: MeanCi,
    pub reward_per_step: MeanCi,
    pub reward_vs_reference: MeanCi,
    pub uav_energy_j: MeanCi,
    pub hover_fraction: MeanCi,
    pub mean_speed_mps: MeanCi,
    pub shared_cell_fraction: MeanCi,
}

/// Every policy the seeds have in common, over the seeds, in the first seed's order.
pub fn aggregate(seeds: &[SeedResult]) -> Vec<PolicyRow> {
    let Some(first) = seeds.first() else {
        return Vec::new();
    };
    first
        .summaries
        .iter()
        .map(|s| s.policy.as_str())
        .filter(|p| seeds.iter().all(|r| r.summary(p).is_some()))
        .map(|policy| {
            let over = |f: &dyn Fn(&Summary) -> f64| {
                MeanCi::of(
                    &seeds
                        .iter()
                        .map(|r| f(r.summary(policy).unwrap()))
                        .collect::<Vec<_>>(),
                )
            };
            let paired = |f: &dyn Fn(&Summary) -> f64| {
                MeanCi::of(
                    &seeds
                        .iter()
                        .map(|r| match r.summary(REFERENCE) {
                            Some(k) => f(r.summary(policy).unwrap()) - f(k),
                            None => f64::NAN,
                        })
                        .collect::<Vec<_>>(),
                )
            };
            PolicyRow {
                policy: policy.to_string(),
                coverage: over(&|s| s.coverage.mean),
                coverage_vs_reference: paired(&|s| s.coverage.mean),
                reward_per_step: over(&|s| s.reward_per_step.mean),
                reward_vs_reference: paired(&|s| s.reward_per_step.mean),
                uav_energy_j: over(&|s| s.uav_energy_j.mean),
                hover_fraction: over(&|s| s.hover_fraction),
                mean_speed_mps: over(&|s| s.mean_speed_mps),
                shared_cell_fraction: over(&|s| s.shared_cell_fraction),
            }
        })
        .collect()
}

fn mean_ci(m: &MeanCi, scale: f64, digits: usize) -> String {
    if m.mean.is_nan() {
        "—".into()
    } else if m.ci95.is_nan() {
        format!("{:.digits$}", scale * m.mean)
    } else {
        format!("{:.digits$} ± {:.digits$}", scale * m.mean, scale * m.ci95)
    }
}

/// The protocol's table as text.
pub fn table(rows: &[PolicyRow], seeds: &[SeedResult]) -> String {
    let mut s = String::new();
    let w = rows
        .iter()
        .map(|r| r.policy.len())
        .max()
        .unwrap_or(0)
        .max(8);
    let _ = writeln!(
        s,
        "{:<w$} {:>14} {:>14} {:>17} {:>17} {:>12} {:>8} {:>9} {:>8}",
        "policy",
        "coverage %",
        "vs KNN (pts)",
        "reward/step",
        "vs KNN",
        "UAV kJ",
        "hover %",
        "speed m/s",
        "shared %"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<w$} {:>14} {:>14} {:>17} {:>17} {:>12} {:>8} {:>9} {:>8}",
            r.policy,
            mean_ci(&r.coverage, 100.0, 1),
            mean_ci(&r.coverage_vs_reference, 100.0, 1),
            mean_ci(&r.reward_per_step, 1.0, 4),
            mean_ci(&r.reward_vs_reference, 1.0, 4),
            mean_ci(&r.uav_energy_j, 1e-3, 0),
            mean_ci(
                &MeanCi {
                    ci95: f64::NAN,
                    ..r.hover_fraction
                },
                100.0,
                0
            ),
            mean_ci(
                &MeanCi {
                    ci95: f64::NAN,
                    ..r.mean_speed_mps
                },
                1.0,
                1
            ),
            mean_ci(
                &MeanCi {
                    ci95: f64::NAN,
                    ..r.shared_cell_fraction
                },
                100.0,
                0
            ),
        );
    }
    let _ = writeln!(s, "per seed: coverage % of each policy, training s");
    for r in seeds {
        let _ = write!(s, "  seed {:<4}", r.seed);
        // All-Cell-ON leaves no user to cover: it has no coverage.
        for p in r.summaries.iter().filter(|p| p.coverage.mean.is_finite()) {
            let _ = write!(s, " {} {:.1}", p.policy, 100.0 * p.coverage.mean);
        }
        let _ = writeln!(s, "  ({:.0} s)", r.train_s);
    }
    s
}

/// Seeds from `1-7`, `1,3,5` or `1-3,9`: each once, in the order given.
pub fn parse_seeds(text: &str) -> anyhow::Result<Vec<u64>> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim) {
        let number = |s: &str| {
            s.trim()
                .parse::<u64>()
                .with_context(|| format!("--seeds: `{s}` is not a seed (a whole number)"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (number(a)?, number(b)?);
                anyhow::ensure!(a <= b, "--seeds: the range `{part}` is empty");
                anyhow::ensure!(
                    b - a < 1000,
                    "--seeds: the range `{part}` has over 1 000 seeds"
                );
                seeds.extend(a..=b);
            }
            None => seeds.push(number(part)?),
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = seeds.iter().find(|s| !seen.insert(**s)) {
        bail!("--seeds: seed {dup} is given twice");
    }
    Ok(seeds)
}

/// What a seed's run directory holds.
enum SeedState {
    Evaluated,
    Interrupted,
    Fresh,
}

fn seed_state(dir: &Path, config: &Config, seed: u64) -> anyhow::Result<SeedState> {
    let eval = dir.join(crate::report::EVAL_JSON);
    let state = dir.join(uavnes_learner::train::checkpoint::STATE_FILE);
    let want = format!("{:016x}", config.fingerprint());
    if eval.exists() {
        let text = std::fs::read_to_string(&eval)
            .with_context(|| format!("reading {}", eval.display()))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", eval.display()))?;
        let (fp, s) = (json["config_fingerprint"].as_str(), json["seed"].as_u64());
        anyhow::ensure!(
            fp == Some(want.as_str()) && s == Some(seed),
            "{} holds an evaluation of config {} seed {}, not of this config ({want}) and seed {seed}: use another --out",
            dir.display(),
            fp.unwrap_or("?"),
            s.map_or("?".into(), |s| s.to_string())
        );
        return Ok(SeedState::Evaluated);
    }
    if state.exists() {
        let toml = dir.join("config.toml");
        let text = std::fs::read_to_string(&toml)
            .with_context(|| format!("reading {}", toml.display()))?;
        anyhow::ensure!(
            text == config.to_toml(),
            "{} holds a run of another configuration: use another --out",
            dir.display()
        );
        return Ok(SeedState::Interrupted);
    }
    Ok(SeedState::Fresh)
}

/// Trains (or resumes) one seed as a child `uavnes train`, its output in `dir/train.log`.
fn train_seed(spec: &LearningSpec, seed: u64, dir: &Path, resume: bool) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let log_path = dir.join("train.log");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    let exe = std::env::current_exe().context("locating the uavnes binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("train");
    if resume {
        cmd.arg("--resume").arg(dir);
        // The run's own config; only the budget and the actors travel.
        let mut args = spec.train_args.iter();
        while let Some(a) = args.next() {
            match a.as_str() {
                "--preset" | "--config" | "--set" => {
                    args.next();
                }
                _ => {
                    cmd.arg(a);
                }
            }
        }
    } else {
        cmd.args(["--seed", &seed.to_string()])
            .arg("--out")
            .arg(dir);
        cmd.args(&spec.train_args);
    }
    let status = cmd
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .status()
        .context("starting uavnes train")?;
    let last = std::fs::read_to_string(&log_path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_default();
    anyhow::ensure!(
        status.success(),
        "seed {seed}: uavnes train failed ({status}): {last} (log: {})",
        log_path.display()
    );
    anyhow::ensure!(
        dir.join(crate::report::EVAL_JSON).exists(),
        "seed {seed} stopped before its evaluation ({last}); run the same command again to continue it"
    );
    Ok(())
}

fn read_seed(dir: &Path, seed: u64) -> anyhow::Result<SeedResult> {
    let results = read_evaluation(&dir.join(crate::report::EVAL_JSON))?;
    let mut metrics = read_metrics(&dir.join("metrics.csv"))?;
    metrics.sort_by_key(|r| r.episode);
    Ok(SeedResult {
        seed,
        train_s: metrics.last().map_or(f64::NAN, |r| r.wall_s),
        episodes: metrics.len() as u64,
        summaries: results.iter().map(|r| r.summary()).collect(),
        metrics,
    })
}

/// Runs the protocol: trains what is missing, then prints and writes the table, the per-seed
/// CSV, the curves and the figure.
pub fn run(spec: &LearningSpec) -> anyhow::Result<Vec<SeedResult>> {
    anyhow::ensure!(!spec.seeds.is_empty(), "--seeds: no seed");
    std::fs::create_dir_all(&spec.out)
        .with_context(|| format!("creating {}", spec.out.display()))?;
    let fingerprint = format!("{:016x}", spec.config.fingerprint());
    println!(
        "learning protocol: config {fingerprint}, seeds {:?}, runs in {}",
        spec.seeds,
        spec.out.display()
    );
    if spec.seeds.len() < CLAIM_SEEDS {
        println!(
            "note: {} seed(s); a learning claim needs at least {CLAIM_SEEDS} (docs/experiments.md, Protocol)",
            spec.seeds.len()
        );
    }
    let started = Instant::now();
    let mut results = Vec::with_capacity(spec.seeds.len());
    for (k, &seed) in spec.seeds.iter().enumerate() {
        let dir = spec.out.join(format!("seed-{seed}"));
        let what = match seed_state(&dir, &spec.config, seed)? {
            SeedState::Evaluated => "read (already evaluated)",
            SeedState::Interrupted => {
                println!(
                    "seed {seed} ({}/{}): resuming {}",
                    k + 1,
                    spec.seeds.len(),
                    dir.display()
                );
                train_seed(spec, seed, &dir, true)?;
                "resumed"
            }
            SeedState::Fresh => {
                println!(
                    "seed {seed} ({}/{}): training into {} (log: train.log there)",
                    k + 1,
                    spec.seeds.len(),
                    dir.display()
                );
                train_seed(spec, seed, &dir, false)?;
                "trained"
            }
        };
        let r = read_seed(&dir, seed)?;
        let cov = |p: &str| r.summary(p).map_or(f64::NAN, |s| 100.0 * s.coverage.mean);
        let trained = r.summaries.first().map_or("?", |s| s.policy.as_str());
        println!(
            "seed {seed}: {what}; {trained} {:.1} %, knn {:.1} %, {} episodes in {:.0} s ({:.0} s so far)",
            cov(trained),
            cov(REFERENCE),
            r.episodes,
            r.train_s,
            started.elapsed().as_secs_f64()
        );
        results.push(r);
    }
    let rows = aggregate(&results);
    println!(
        "over {} seeds (mean ± 95 % CI over the seeds; vs KNN: per seed, the difference on the same episodes):",
        results.len()
    );
    let text = table(&rows, &results);
    print!("{text}");
    write_outputs(spec, &results, &rows, &fingerprint)?;
    Ok(results)
}

fn write_outputs(
    spec: &LearningSpec,
    seeds: &[SeedResult],
    rows: &[PolicyRow],
    fingerprint: &str,
) -> anyhow::Result<()> {
    let out = &spec.out;
    let json = serde_json::json!({
        "config_fingerprint": fingerprint,
        "seeds": spec.seeds,
        "reference": REFERENCE,
        "policies": rows,
        "per_seed": seeds,
    });
    let path = out.join("learning.json");
    write_atomic(&path, serde_json::to_string_pretty(&json)?.as_bytes())?;
    let mut csv = String::from(
        "seed,policy,coverage,reward_per_step,uav_energy_j,hover_fraction,mean_speed_mps,shared_cell_fraction,train_s\n",
    );
    for r in seeds {
        for s in &r.summaries {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{}",
                r.seed,
                s.policy,
                s.coverage.mean,
                s.reward_per_step.mean,
                s.uav_energy_j.mean,
                s.hover_fraction,
                s.mean_speed_mps,
                s.shared_cell_fraction,
                r.train_s
            );
        }
    }
    let path = out.join("learning.csv");
    write_atomic(&path, csv.as_bytes())?;
    let runs: Vec<Vec<MetricsRow>> = seeds.iter().map(|r| r.metrics.clone()).collect();
    // The first policy of each table is the trained one; the others are levels.
    let trained = rows.first().map_or("maddpg", |r| r.policy.as_str());
    let levels: Vec<(String, f64)> = rows
        .iter()
        .skip(1)
        .filter(|r| !r.coverage.mean.is_nan())
        .map(|r| (r.policy.clone(), r.coverage.mean))
        .collect();
    let figures =
        figures::learning_curves(&runs, trained, spec.config.episode.steps, &levels, out)?;
    println!("wrote {0}/learning.json, {0}/learning.csv", out.display());
    crate::report::print_figures(&figures);
    Ok(())
}
