//! The evaluation table on the terminal and as files, and every figure of a run:
//! `eval.csv` (one row per policy and episode), `eval_summary.csv` (the table), `eval.json`
//! (everything the figures need), `map.json` (the recorded episodes), the PNG/SVG figures.
//! [`regenerate`] redraws them all from those files without running anything (`uavnes report`).

pub mod figures;

use figures::FigureError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use uavnes_envsim::baselines::BASELINES;
use uavnes_envsim::episode_trace::EpisodeTrace;
use uavnes_envsim::evaluation::PolicyEvaluation;
use uavnes_envsim::evaluation::evaluate_traced;
use uavnes_envsim::evaluation_table;
use uavnes_envsim::{EnvSpec, Policy};
use uavnes_learner::policy_evaluation::{MAP_EPISODE, all_policies, evaluate_policies};
use uavnes_learner::train::checkpoint::TrainedActors;
use uavnes_shared::Config;
use uavnes_shared::durable::write_atomic;

pub const EVAL_CSV: &str = "eval.csv";
pub const SUMMARY_CSV: &str = "eval_summary.csv";
pub const EVAL_JSON: &str = "eval.json";
pub const MAP_JSON: &str = "map.json";
pub const METRICS_CSV: &str = "metrics.csv";

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{} is missing: {why}", .path.display())]
    Missing { path: PathBuf, why: &'static str },
    #[error("{}: {message}", .path.display())]
    Malformed { path: PathBuf, message: String },
    #[error(transparent)]
    Figure(#[from] FigureError),
}

/// What the figures and CSVs are drawn from, besides the per-policy results.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportMeta {
    pub seed: u64,
    pub config_fingerprint: String,
    /// Where the training curve marks the learning-rate decay.
    pub lr_decay_episode: Option<u64>,
}

impl ReportMeta {
    pub fn of(config: &Config, seed: u64) -> ReportMeta {
        ReportMeta {
            seed,
            config_fingerprint: format!("{:016x}", config.fingerprint()),
            lr_decay_episode: Some(config.maddpg.lr_decay_episode),
        }
    }
}

pub fn print_table(results: &[PolicyEvaluation], meta: &ReportMeta) {
    print!(
        "{}",
        evaluation_table::text(results, meta.seed, &meta.config_fingerprint)
    );
}

/// `eval.csv`: one row per policy and evaluation episode.
pub fn episodes_csv(results: &[PolicyEvaluation]) -> String {
    let mut csv = String::from(
        "policy,episode,coverage,reward_per_step,uav_energy_j,system_energy_j,all_on_energy_j,steps_with_sleeping_users,qos_held_steps,qos_checked_steps\n",
    );
    for r in results {
        for (e, x) in r.episodes.iter().enumerate() {
            let q = r.qos.get(e).copied().unwrap_or_default();
            let _ = writeln!(
                csv,
                "{},{e},{},{},{},{},{},{},{},{}",
                r.policy,
                x.coverage,
                x.reward_per_step,
                x.uav_energy_j,
                x.system_energy_j,
                x.all_on_energy_j,
                x.steps_with_sleeping_users,
                q.held_steps,
                q.checked_steps
            );
        }
    }
    csv
}

/// `eval_summary.csv`: the table, one row per policy (NaN where a figure does not apply).
pub fn summary_csv(results: &[PolicyEvaluation]) -> String {
    let mut csv = String::from(
        "policy,episodes,coverage_mean,coverage_ci95,reward_per_step,uav_energy_j,system_energy_j,energy_saving,qos_held,hover_fraction,mean_speed_mps,shared_cell_fraction\n",
    );
    for r in results {
        let m = r.summary();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            m.policy,
            m.episodes,
            m.coverage.mean,
            m.coverage.ci95,
            m.reward_per_step.mean,
            m.uav_energy_j.mean,
            m.system_energy_j.mean,
            m.energy_saving,
            m.qos_held,
            m.hover_fraction,
            m.mean_speed_mps,
            m.shared_cell_fraction
        );
    }
    csv
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes every file of an evaluation into `dir` (JSON included) and draws the figures; the
/// training curve too when `dir` holds a `metrics.csv`. Returns the figures' paths.
pub fn write_outputs(
    dir: &Path,
    results: &[PolicyEvaluation],
    meta: &ReportMeta,
) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let json = serde_json::json!({
        "seed": meta.seed,
        "config_fingerprint": meta.config_fingerprint,
        "lr_decay_episode": meta.lr_decay_episode,
        "summaries": results.iter().map(PolicyEvaluation::summary).collect::<Vec<_>>(),
        "policies": results,
    });
    let path = dir.join(EVAL_JSON);
    let text = serde_json::to_string_pretty(&json).expect("plain data serialises");
    write_atomic(&path, text.as_bytes()).map_err(io(&path))?;
    let traces: Vec<&EpisodeTrace> = results.iter().filter_map(|r| r.trace.as_ref()).collect();
    let path = dir.join(MAP_JSON);
    let text = serde_json::to_string(&serde_json::json!({ "episodes": traces }))
        .expect("plain data serialises");
    write_atomic(&path, text.as_bytes()).map_err(io(&path))?;
    let traces: Vec<EpisodeTrace> = traces.into_iter().cloned().collect();
    draw_all(dir, results, &traces, meta)
}

/// The CSVs and figures from results already in memory (what both writing and regenerating
/// end with, so the two give the same bytes).
fn draw_all(
    dir: &Path,
    results: &[PolicyEvaluation],
    traces: &[EpisodeTrace],
    meta: &ReportMeta,
) -> Result<Vec<PathBuf>, ReportError> {
    let path = dir.join(EVAL_CSV);
    write_atomic(&path, episodes_csv(results).as_bytes()).map_err(io(&path))?;
    let path = dir.join(SUMMARY_CSV);
    write_atomic(&path, summary_csv(results).as_bytes()).map_err(io(&path))?;
    let mut out = Vec::new();
    let metrics = dir.join(METRICS_CSV);
    if metrics.exists() {
        out.extend(figures::training_curve(
            &metrics,
            dir,
            meta.lr_decay_episode,
        )?);
    }
    // The paper's Figs. 4 and 5 and the energy comparison, next to the numbers they show.
    out.extend(figures::reward_by_step(results, dir)?);
    out.extend(figures::coverage_by_episode(results, dir)?);
    out.extend(figures::energy(results, dir)?);
    for t in traces {
        out.extend(figures::map(t, dir)?);
    }
    Ok(out)
}

/// Reads what [`write_outputs`] wrote into `dir` and rewrites the CSVs and every figure from
/// it, without simulating anything. `eval.json` is required; `map.json` and `metrics.csv` are
/// drawn when present (an evaluation-only directory has no training curve).
pub fn regenerate(
    dir: &Path,
) -> Result<(Vec<PolicyEvaluation>, ReportMeta, Vec<PathBuf>), ReportError> {
    let eval = dir.join(EVAL_JSON);
    if !eval.exists() {
        return Err(ReportError::Missing {
            path: eval,
            why: "not an evaluated run directory (uavnes train or uavnes eval --out write it)",
        });
    }
    let results = figures::read_evaluation(&eval)?;
    let malformed = |path: &Path, message: String| ReportError::Malformed {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(&eval).map_err(io(&eval))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| malformed(&eval, e.to_string()))?;
    let meta = ReportMeta {
        seed: json["seed"]
            .as_u64()
            .ok_or_else(|| malformed(&eval, "no `seed`".into()))?,
        config_fingerprint: json["config_fingerprint"]
            .as_str()
            .ok_or_else(|| malformed(&eval, "no `config_fingerprint`".into()))?
            .to_string(),
        lr_decay_episode: json["lr_decay_episode"].as_u64(),
    };
    let map = dir.join(MAP_JSON);
    let traces = if map.exists() {
        let text = std::fs::read_to_string(&map).map_err(io(&map))?;
        #[derive(serde::Deserialize)]
        struct MapFile {
            episodes: Vec<EpisodeTrace>,
        }
        serde_json::from_str::<MapFile>(&text)
            .map_err(|e| malformed(&map, e.to_string()))?
            .episodes
    } else {
        Vec::new()
    };
    let figures = draw_all(dir, &results, &traces, &meta)?;
    Ok((results, meta, figures))
}

/// Prints the figures' paths, PNG and SVG of each on one line.
pub fn print_figures(paths: &[PathBuf]) {
    for png in paths
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
    {
        println!("figure {} (+ .svg)", png.display());
    }
}

/// The end of `train`: the trained policy and the baselines on `episodes` evaluation
/// episodes; prints the table, writes the CSV/JSON and figures into `run_dir` and prints
/// their paths.
pub fn evaluate_run(
    config: &Config,
    env: &EnvSpec,
    actors: &TrainedActors,
    episodes: u32,
    seed: u64,
    run_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let results = evaluate_policies(
        config,
        env,
        &all_policies(),
        Some(actors),
        episodes,
        seed,
        |_, _| {},
    )?;
    report_run(config, &results, seed, run_dir)
}

/// The end of a `train` whose learner is not MADDPG (`lab.algo`): its `policy`, then every
/// baseline, on the same episodes, reported as [`evaluate_run`] does.
pub fn evaluate_policy_run(
    config: &Config,
    env: &EnvSpec,
    policy: &mut dyn Policy,
    episodes: u32,
    seed: u64,
    run_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut results = vec![evaluate_traced(
        config,
        env,
        policy,
        episodes,
        seed,
        Some(MAP_EPISODE),
        |_| {},
    )];
    let baselines: Vec<String> = BASELINES.iter().map(|b| b.to_string()).collect();
    results.extend(evaluate_policies(
        config,
        env,
        &baselines,
        None,
        episodes,
        seed,
        |_, _| {},
    )?);
    report_run(config, &results, seed, run_dir)
}

/// Prints the table, writes the CSV/JSON and figures into `run_dir` and prints their paths.
fn report_run(
    config: &Config,
    results: &[PolicyEvaluation],
    seed: u64,
    run_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let meta = ReportMeta::of(config, seed);
    print_table(results, &meta);
    let figures = write_outputs(run_dir, results, &meta)?;
    println!(
        "wrote {dir}/eval.csv, {dir}/eval_summary.csv, {dir}/eval.json, {dir}/map.json",
        dir = run_dir.display()
    );
    print_figures(&figures);
    Ok(figures)
}
