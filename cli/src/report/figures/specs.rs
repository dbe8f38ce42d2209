//! What each figure shows, as panels of series: the training curve (the paper's Fig. 3), the
//! reward per step of each policy over an evaluation episode (Fig. 4), the coverage per
//! evaluation episode (Fig. 5) and the energy per policy.

use super::FigureError;
use super::render::*;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use uavnes_envsim::evaluation::{EpisodeStats, MeanCi, PolicyEvaluation};
use uavnes_learner::train::metrics::{MetricsRow, read_metrics};

/// The paper's Fig. 3: the average reward per step of each training episode (faint) and its
/// trailing moving average over max(10, n/50) episodes, with a dashed marker at the episode
/// where the learning rate decays (when that lies inside the plotted range). Also draws the
/// coverage ratio of the same episodes as a second figure. Writes `training_curve.{png,svg}`
/// and `training_coverage.{png,svg}`.
pub fn training_curve(
    metrics_csv: &Path,
    out_dir: &Path,
    lr_decay_episode: Option<u64>,
) -> Result<Vec<PathBuf>, FigureError> {
    let mut rows = read_metrics(metrics_csv)?;
    if rows.is_empty() {
        return Err(FigureError::NoData {
            figure: "training_curve",
        });
    }
    rows.sort_by_key(|r| r.episode);
    let markers: Vec<(f64, String)> = lr_decay_episode
        .map(|e| (e as f64, format!("learning-rate decay (episode {e})")))
        .into_iter()
        .collect();
    let reward = Panel {
        series: training_series(&rows, |r| r.reward_per_step),
        markers: markers.clone(),
        ..Panel::new(
            "Average reward per step during training",
            "training episode",
            "average reward per step (per UAV)",
        )
    };
    let coverage = Panel {
        series: training_series(&rows, |r| r.coverage),
        markers,
        y_clamp: Some((0.0, 1.0)),
        ..Panel::new(
            "Coverage ratio during training",
            "training episode",
            "coverage ratio of sleeping-cell users (0–1)",
        )
    };
    let mut paths = save(&[reward], out_dir, "training_curve")?;
    paths.extend(save(&[coverage], out_dir, "training_coverage")?);
    Ok(paths)
}

/// The raw value per episode (faint) and its moving average.
pub(super) fn training_series(rows: &[MetricsRow], value: fn(&MetricsRow) -> f64) -> Vec<Series> {
    let colour = policy_colour("maddpg");
    let window = (rows.len() / 50).max(10);
    let ys: Vec<f64> = rows.iter().map(value).collect();
    let xy = |ys: &[f64]| -> Vec<(f64, f64)> {
        rows.iter()
            .zip(ys)
            .map(|(r, &y)| (r.episode as f64, y))
            .collect()
    };
    vec![
        Series::line("per episode", colour.mix(0.3), 1, 0, xy(&ys)),
        Series::line(
            &format!("moving average ({window} episodes)"),
            colour.to_rgba(),
            3,
            0,
            xy(&moving_average(&ys, window)),
        ),
    ]
}

/// The trailing mean of the last `window` values at each index (fewer at the start); NaNs are
/// left out of the means, and a window with none but NaNs gives NaN.
pub(super) fn moving_average(ys: &[f64], window: usize) -> Vec<f64> {
    let mut sum = 0.0;
    let mut count = 0usize;
    let mut out = Vec::with_capacity(ys.len());
    for (i, &y) in ys.iter().enumerate() {
        if y.is_finite() {
            sum += y;
            count += 1;
        }
        if i >= window && ys[i - window].is_finite() {
            sum -= ys[i - window];
            count -= 1;
        }
        out.push(if count > 0 {
            sum / count as f64
        } else {
            f64::NAN
        });
    }
    out
}

/// The learning protocol's curves (`uavnes bench learning`) of the `trained` policy: the coverage of the training
/// episodes of each seed's run (faint: its moving average over max(10, n/50) episodes) and their
/// mean over the seeds (bold), against environment steps and against training wall time, with
/// each baseline's evaluated coverage (mean over the seeds) as a level line, all as the
/// coverage ratio of sleeping-cell users (0–1). `runs` are the
/// seeds' `metrics.csv` rows, sorted by episode; `steps_per_episode` is T. Writes
/// `learning_curve.{png,svg}`.
pub fn learning_curves(
    runs: &[Vec<MetricsRow>],
    trained: &str,
    steps_per_episode: u32,
    levels: &[(String, f64)],
    out_dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let shortest = runs.iter().map(Vec::len).min().unwrap_or(0);
    if shortest == 0 {
        return Err(FigureError::NoData {
            figure: "learning_curve",
        });
    }
    let window = (shortest / 50).max(10);
    let smoothed: Vec<Vec<f64>> = runs
        .iter()
        .map(|rows| moving_average(&rows.iter().map(|r| r.coverage).collect::<Vec<_>>(), window))
        .collect();
    let colour = policy_colour(trained);
    let env_steps = |r: &MetricsRow| ((r.episode + 1) * u64::from(steps_per_episode)) as f64;
    let panel = |title: &str, x_label: &str, x: &dyn Fn(&MetricsRow) -> f64, y_label: &str| {
        let mut series: Vec<Series> = runs
            .iter()
            .zip(&smoothed)
            .map(|(rows, ys)| Series {
                label: None,
                colour: colour.mix(0.25),
                mark: Mark::Line { width: 1, dots: 0 },
                points: rows.iter().zip(ys).map(|(r, &y)| (x(r), y)).collect(),
            })
            .collect();
        let mean: Vec<(f64, f64)> = (0..shortest)
            .map(|i| {
                let n = runs.len() as f64;
                let xs = runs.iter().map(|rows| x(&rows[i])).sum::<f64>() / n;
                (xs, smoothed.iter().map(|ys| ys[i]).sum::<f64>() / n)
            })
            .collect();
        let x_end = mean.last().map_or(0.0, |p| p.0);
        series.push(Series::line(
            &format!("{}, {} seeds", display_name(trained), runs.len()),
            colour.to_rgba(),
            3,
            0,
            mean,
        ));
        for (policy, level) in levels {
            series.push(Series::line(
                &display_name(policy),
                policy_colour(policy).to_rgba(),
                2,
                0,
                vec![(0.0, *level), (x_end, *level)],
            ));
        }
        Panel {
            series,
            y_clamp: Some((0.0, 1.0)),
            ..Panel::new(title, x_label, y_label)
        }
    };
    let y = format!("coverage ({window}-episode average; lines: evaluated)");
    let by_steps = panel(
        "Training coverage against environment steps",
        "environment steps",
        &env_steps,
        &y,
    );
    let by_time = panel(
        "Training coverage against wall time",
        "training wall time (s)",
        &|r| r.wall_s,
        &y,
    );
    save(&[by_steps, by_time], out_dir, "learning_curve")
}

/// The paper's Fig. 4: the reward at each time step of an evaluation episode, averaged over
/// the test episodes, one line per policy. Writes `reward_by_step.{png,svg}`.
pub fn reward_by_step(
    results: &[PolicyEvaluation],
    out_dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let panel = Panel {
        series: per_policy(results, "reward_by_step", |r| indexed(&r.reward_by_step))?,
        ..Panel::new(
            "Reward per time step (mean over test episodes)",
            "time step t",
            "average reward per step (per UAV)",
        )
    };
    save(&[panel], out_dir, "reward_by_step")
}

/// The paper's Fig. 5: the coverage ratio of each evaluation episode, one line per policy;
/// episodes without sleeping-cell users (NaN coverage) are left out. Writes
/// `coverage_by_episode.{png,svg}`.
pub fn coverage_by_episode(
    results: &[PolicyEvaluation],
    out_dir: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let panel = Panel {
        series: per_policy(results, "coverage_by_episode", |r| {
            indexed(&r.episodes.iter().map(|e| e.coverage).collect::<Vec<_>>())
        })?,
        y_clamp: Some((0.0, 1.0)),
        ..Panel::new(
            "Coverage ratio per test episode",
            "test episode",
            "coverage ratio of sleeping-cell users (0–1)",
        )
    };
    save(&[panel], out_dir, "coverage_by_episode")
}

/// The energy of each policy: the mean UAV energy and the mean system energy (ground base
/// stations plus UAVs) per evaluation episode, as bars with 95 % confidence whiskers, in two
/// panels side by side. Writes `energy.{png,svg}`.
pub fn energy(results: &[PolicyEvaluation], out_dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    if results.is_empty() {
        return Err(FigureError::NoData { figure: "energy" });
    }
    let uav = energy_panel(results, "UAV energy per test episode", "UAV energy", |e| {
        e.uav_energy_j
    });
    let system = energy_panel(
        results,
        "System energy per test episode",
        "system energy (GBSs + UAVs)",
        |e| e.system_energy_j,
    );
    save(&[uav, system], out_dir, "energy")
}

pub(super) fn energy_panel(
    results: &[PolicyEvaluation],
    title: &str,
    quantity: &str,
    joules: fn(&EpisodeStats) -> f64,
) -> Panel {
    let stats: Vec<MeanCi> = results
        .iter()
        .map(|r| MeanCi::of(&r.episodes.iter().map(joules).collect::<Vec<_>>()))
        .collect();
    let largest = stats.iter().map(|m| m.mean.abs()).fold(0.0, f64::max);
    let (scale, unit) = energy_unit(largest);
    let series = results
        .iter()
        .zip(&stats)
        .enumerate()
        .map(|(i, (r, m))| Series {
            label: None,
            colour: policy_colour(&r.policy).to_rgba(),
            mark: Mark::Bar {
                half_width: 0.3,
                ci95: m.ci95 / scale,
            },
            points: vec![(i as f64, m.mean / scale)],
        })
        .collect();
    Panel {
        series,
        categories: results.iter().map(|r| display_name(&r.policy)).collect(),
        ..Panel::new(title, "policy", &format!("{quantity} per episode ({unit})"))
    }
}

/// The unit that keeps the numbers on an energy axis short.
pub(super) fn energy_unit(largest_j: f64) -> (f64, &'static str) {
    if largest_j >= 1e6 {
        (1e6, "MJ")
    } else if largest_j >= 1e3 {
        (1e3, "kJ")
    } else {
        (1.0, "J")
    }
}

/// One line with dots per policy, in the policy's colour; an error when there is no policy.
pub(super) fn per_policy(
    results: &[PolicyEvaluation],
    figure: &'static str,
    points: impl Fn(&PolicyEvaluation) -> Vec<(f64, f64)>,
) -> Result<Vec<Series>, FigureError> {
    if results.is_empty() {
        return Err(FigureError::NoData { figure });
    }
    Ok(results
        .iter()
        .map(|r| {
            let points = points(r);
            // Dots mark the points while there are few enough to tell apart.
            let dots = if points.len() <= 60 { 3 } else { 0 };
            let colour = policy_colour(&r.policy).to_rgba();
            Series::line(&display_name(&r.policy), colour, 2, dots, points)
        })
        .collect())
}

/// (1, y₀), (2, y₁), …: steps and episodes are numbered from 1 on the axes.
pub(super) fn indexed(ys: &[f64]) -> Vec<(f64, f64)> {
    ys.iter()
        .enumerate()
        .map(|(i, &y)| ((i + 1) as f64, y))
        .collect()
}

/// The paper's colours: MADDPG red, greedy green, KNN blue, random grey, All-Cell-ON black;
/// other names get a fixed colour of their own.
pub(super) fn policy_colour(policy: &str) -> RGBColor {
    const OTHERS: [RGBColor; 4] = [
        RGBColor(230, 140, 20),
        RGBColor(150, 80, 190),
        RGBColor(140, 90, 60),
        RGBColor(20, 170, 190),
    ];
    match policy {
        "maddpg" => RGBColor(214, 39, 40),
        "greedy" => RGBColor(44, 160, 44),
        "knn" => RGBColor(31, 119, 180),
        "random" => RGBColor(127, 127, 127),
        "all-on" => BLACK,
        other => OTHERS[other.bytes().map(usize::from).sum::<usize>() % OTHERS.len()],
    }
}

/// The names the paper uses in its legends.
pub(super) fn display_name(policy: &str) -> String {
    match policy {
        "maddpg" => "MADDPG",
        "greedy" => "Greedy",
        "knn" => "KNN",
        "random" => "Random",
        "all-on" => "All-Cell-ON",
        other => other,
    }
    .to_string()
}
