//! The figures of a run, each written as `<stem>.png` and `<stem>.svg`: the training curve
//! (the paper's Fig. 3), the reward per step of each policy over an evaluation episode
//! (Fig. 4), the coverage ratio per evaluation episode (Fig. 5), the energy per policy, and a
//! top-down map of one evaluation episode per policy (cells, users, UAV trajectories).
//!
//! Every figure is first described as data (panels of series), then one renderer draws that
//! description on both backends, so the figures share the frame, the axes and the legend.
//! The font (DejaVu Sans) is compiled in: a fresh machine needs nothing but the binary.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use uavnes_envsim::episode_trace::{EpisodeTrace, TraceCellState};
use uavnes_envsim::evaluation::{EpisodeStats, MeanCi, PolicyEvaluation, QosContinuity};

/// Width and height of every figure: PNG pixels, SVG user units.
pub const FIGURE_SIZE: (u32, u32) = (1000, 600);

/// The family every text style names; the embedded font is registered under it.
const FONT: &str = "sans-serif";
const LEGEND_FONT: (&str, u32) = (FONT, 16);
/// Pixels round a panel's chart (more on the right, where the last x label hangs over),
/// and of its axis-label areas.
const MARGIN: u32 = 16;
const MARGIN_RIGHT: u32 = 28;
const X_LABEL_AREA: u32 = 56;
const Y_LABEL_AREA: u32 = 84;
/// The legend's inner margin and the width of its swatch column, in pixels.
const LEGEND_MARGIN: u32 = 12;
const LEGEND_SWATCH: u32 = 32;
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Why a figure could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A line of `metrics.csv` that does not parse; `line` counts from 1 (the header).
    #[error("{}:{line}: {message}", .path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// An `eval.json` that is not JSON or lacks the expected fields.
    #[error("{}: {message}", .path.display())]
    Evaluation { path: PathBuf, message: String },
    #[error("{figure}: nothing to plot")]
    NoData { figure: &'static str },
    #[error("the embedded font could not be loaded")]
    Font,
    #[error("drawing {}: {message}", .path.display())]
    Draw { path: PathBuf, message: String },
}

/// One row of `metrics.csv` (see `train::metrics`); the losses are NaN when no update ran.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsRow {
    pub episode: u64,
    pub actor: u32,
    pub reward_per_step: f64,
    /// NaN when the episode had no sleeping-cell users.
    pub coverage: f64,
    pub uav_energy_j: f64,
    pub system_energy_j: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub updates: u64,
    pub wall_s: f64,
}

/// The columns of `metrics.csv`, looked up by name in its header (extra columns are ignored).
const COLUMNS: [&str; 10] = [
    "episode",
    "actor",
    "reward_per_step",
    "coverage",
    "uav_energy_j",
    "system_energy_j",
    "critic_loss",
    "actor_loss",
    "updates",
    "wall_s",
];

/// Reads `metrics.csv`. Blank lines are skipped; any other line that does not parse is an
/// error naming its line number.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>, FigureError> {
    let text = std::fs::read_to_string(path).map_err(|source| FigureError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let parse_error = |line: usize, message: String| FigureError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.trim().split(',').collect(),
        None => return Err(parse_error(1, "empty file, expected a header".into())),
    };
    let mut index = [0; COLUMNS.len()];
    for (slot, name) in index.iter_mut().zip(COLUMNS) {
        *slot = header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| parse_error(1, format!("header lacks the column `{name}`")))?;
    }
    let mut rows = Vec::new();
    for (n, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.trim().split(',').collect();
        if fields.len() != header.len() {
            return Err(parse_error(
                n,
                format!("expected {} fields, found {}", header.len(), fields.len()),
            ));
        }
        let field = |c: usize| fields[index[c]];
        let num = |c: usize| {
            field(c).parse::<f64>().map_err(|_| {
                parse_error(n, format!("{}: `{}` is not a number", COLUMNS[c], field(c)))
            })
        };
        let int = |c: usize| {
            field(c).parse::<u64>().map_err(|_| {
                parse_error(n, format!("{}: `{}` is not a count", COLUMNS[c], field(c)))
            })
        };
        rows.push(MetricsRow {
            episode: int(0)?,
            actor: u32::try_from(int(1)?)
                .map_err(|_| parse_error(n, format!("actor: `{}` is too large", field(1))))?,
            reward_per_step: num(2)?,
            coverage: num(3)?,
            uav_energy_j: num(4)?,
            system_energy_j: num(5)?,
            critic_loss: num(6)?,
            actor_loss: num(7)?,
            updates: int(8)?,
            wall_s: num(9)?,
        });
    }
    Ok(rows)
}

/// Reads the `"policies"` of an `eval.json` (as `evaluation_report::write_outputs` writes it;
/// its `null`s, the NaNs, come back as NaN).
pub fn read_evaluation(path: &Path) -> Result<Vec<PolicyEvaluation>, FigureError> {
    let text = std::fs::read_to_string(path).map_err(|source| FigureError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |message: String| FigureError::Evaluation {
        path: path.to_path_buf(),
        message,
    };
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let policies = json["policies"]
        .as_array()
        .ok_or_else(|| bad("no `policies` array".into()))?;
    policies
        .iter()
        .map(|p| policy_from_json(p).map_err(|m| bad(m.into())))
        .collect()
}

fn policy_from_json(p: &serde_json::Value) -> Result<PolicyEvaluation, &'static str> {
    // serde_json writes a non-finite f64 as null.
    let num = |v: &serde_json::Value| {
        if v.is_null() {
            Some(f64::NAN)
        } else {
            v.as_f64()
        }
    };
    let nums =
        |v: &serde_json::Value| -> Option<Vec<f64>> { v.as_array()?.iter().map(num).collect() };
    let episode = |e: &serde_json::Value| -> Option<EpisodeStats> {
        Some(EpisodeStats {
            coverage: num(&e["coverage"])?,
            reward_per_step: num(&e["reward_per_step"])?,
            uav_energy_j: num(&e["uav_energy_j"])?,
            system_energy_j: num(&e["system_energy_j"])?,
            all_on_energy_j: num(&e["all_on_energy_j"])?,
            steps_with_sleeping_users: u32::try_from(e["steps_with_sleeping_users"].as_u64()?)
                .ok()?,
        })
    };
    let qos = |q: &serde_json::Value| -> Option<QosContinuity> {
        Some(QosContinuity {
            held_steps: u32::try_from(q["held_steps"].as_u64()?).ok()?,
            checked_steps: u32::try_from(q["checked_steps"].as_u64()?).ok()?,
        })
    };
    Ok(PolicyEvaluation {
        policy: p["policy"]
            .as_str()
            .ok_or("a policy without a name")?
            .to_string(),
        episodes: p["episodes"]
            .as_array()
            .and_then(|es| es.iter().map(episode).collect())
            .ok_or("malformed `episodes`")?,
        qos: p["qos"]
            .as_array()
            .and_then(|qs| qs.iter().map(qos).collect())
            .ok_or("malformed `qos`")?,
        reward_by_step: nums(&p["reward_by_step"]).ok_or("malformed `reward_by_step`")?,
        coverage_by_step: nums(&p["coverage_by_step"]).ok_or("malformed `coverage_by_step`")?,
        trace: None,
    })
}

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
fn training_series(rows: &[MetricsRow], value: fn(&MetricsRow) -> f64) -> Vec<Series> {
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
fn moving_average(ys: &[f64], window: usize) -> Vec<f64> {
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

fn energy_panel(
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
fn energy_unit(largest_j: f64) -> (f64, &'static str) {
    if largest_j >= 1e6 {
        (1e6, "MJ")
    } else if largest_j >= 1e3 {
        (1e3, "kJ")
    } else {
        (1.0, "J")
    }
}

/// One line with dots per policy, in the policy's colour; an error when there is no policy.
fn per_policy(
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
fn indexed(ys: &[f64]) -> Vec<(f64, f64)> {
    ys.iter()
        .enumerate()
        .map(|(i, &y)| ((i + 1) as f64, y))
        .collect()
}

/// The paper's colours: MADDPG red, greedy green, KNN blue, random grey, All-Cell-ON black;
/// other names get a fixed colour of their own.
fn policy_colour(policy: &str) -> RGBColor {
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
fn display_name(policy: &str) -> String {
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

/// A figure's panel: a frame with a title, labelled axes, its series, dashed vertical
/// markers and a legend of the labelled series and markers.
struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    /// Names written under x = 0, 1, … instead of numbers (bar charts).
    categories: Vec<String>,
    series: Vec<Series>,
    /// Vertical dashed lines (x, legend label), drawn when x lies inside the data's range.
    markers: Vec<(f64, String)>,
    /// The y axis never extends past this interval (ratios).
    y_clamp: Option<(f64, f64)>,
}

struct Series {
    label: Option<String>,
    colour: RGBAColor,
    mark: Mark,
    /// Points whose y is not finite are left out.
    points: Vec<(f64, f64)>,
}

enum Mark {
    /// A polyline of `width` pixels, with dots of `dots` pixels' radius at the points (0: none).
    Line { width: u32, dots: u32 },
    /// A bar from 0 to y around x, with a whisker of ± `ci95` when that is finite.
    Bar { half_width: f64, ci95: f64 },
}

impl Panel {
    fn new(title: &str, x_label: &str, y_label: &str) -> Panel {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            categories: Vec::new(),
            series: Vec::new(),
            markers: Vec::new(),
            y_clamp: None,
        }
    }

    fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }

    fn x_range(&self) -> (f64, f64) {
        if !self.categories.is_empty() {
            return (-0.6, self.categories.len() as f64 - 0.4);
        }
        widen(extent(self.finite_points().map(|p| p.0)), 0.02)
    }

    fn data_y_range(&self) -> (f64, f64) {
        let mut ys: Vec<f64> = self.finite_points().map(|p| p.1).collect();
        for s in &self.series {
            if let Mark::Bar { ci95, .. } = s.mark {
                ys.push(0.0);
                ys.extend(s.points.iter().flat_map(|p| [p.1 - ci95, p.1 + ci95]));
            }
        }
        let (lo, hi) = widen(extent(ys.into_iter().filter(|y| y.is_finite())), 0.06);
        match self.y_clamp {
            Some((a, b)) if lo.max(a) < hi.min(b) => (lo.max(a), hi.min(b)),
            _ => (lo, hi),
        }
    }

    fn markers_in(&self, (x0, x1): (f64, f64)) -> impl Iterator<Item = &(f64, String)> {
        self.markers
            .iter()
            .filter(move |(x, _)| (x0..=x1).contains(x))
    }

    /// The legend's lines: the labelled series, then the markers inside the x range.
    fn legend_entries(&self, x: (f64, f64)) -> Vec<&str> {
        let series = self.series.iter().filter_map(Series::legend_label);
        series
            .chain(self.markers_in(x).map(|(_, l)| l.as_str()))
            .collect()
    }

    /// The axes' ranges and the legend's corner, for a plot of `plot_px` pixels. The legend
    /// goes into the first corner the data leave free; when none is, the y axis grows at the
    /// top by the legend's height and the legend sits above the data, at the top right.
    fn layout(&self, plot_px: (u32, u32)) -> Layout {
        use SeriesLabelPosition::{LowerLeft, LowerRight, UpperLeft, UpperRight};
        let x = self.x_range();
        let mut y = self.data_y_range();
        let entries = self.legend_entries(x);
        if entries.is_empty() {
            return Layout { x, y, legend: None };
        }
        // The box as fractions of the plot, with its 5 px offset from the edges and a gap.
        let (w, h) = legend_size(&entries);
        let bw = f64::from(w + 10) / f64::from(plot_px.0.max(1));
        let bh = (f64::from(h + 10) / f64::from(plot_px.1.max(1))).min(0.5);
        let footprint = self.footprint(x, y);
        let free = |left: bool, upper: bool| {
            !footprint.iter().any(|&(u, v)| {
                (if left { u <= bw } else { u >= 1.0 - bw })
                    && (if upper { v >= 1.0 - bh } else { v <= bh })
            })
        };
        let corners = [
            (UpperRight, false, true),
            (UpperLeft, true, true),
            (LowerRight, false, false),
            (LowerLeft, true, false),
        ];
        if let Some((corner, ..)) = corners.into_iter().find(|&(_, l, u)| free(l, u)) {
            return Layout {
                x,
                y,
                legend: Some(corner),
            };
        }
        y.1 += (y.1 - y.0) * bh / (1.0 - bh);
        Layout {
            x,
            y,
            legend: Some(UpperRight),
        }
    }

    /// Where the panel draws, as fractions (u, v) of the plot from its lower left corner,
    /// sampled along the lines, bars and markers finely enough to tell whether a legend box
    /// would cover any of them.
    fn footprint(&self, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut segment = |a: (f64, f64), b: (f64, f64)| {
            for k in 0..=8 {
                let t = f64::from(k) / 8.0;
                let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                out.push(((x - x0) / (x1 - x0), (y - y0) / (y1 - y0)));
            }
        };
        for s in &self.series {
            let points = s.finite_points();
            match s.mark {
                Mark::Line { .. } => {
                    points.windows(2).for_each(|w| segment(w[0], w[1]));
                    points.iter().for_each(|&p| segment(p, p));
                }
                Mark::Bar { half_width, .. } => {
                    for &(x, y) in &points {
                        for dx in [-half_width, 0.0, half_width] {
                            segment((x + dx, 0.0), (x + dx, y));
                        }
                    }
                }
            }
        }
        for &(x, _) in self.markers_in((x0, x1)) {
            segment((x, y0), (x, y1));
        }
        out
    }
}

/// A panel's axes' ranges and its legend's corner (None: no legend).
struct Layout {
    x: (f64, f64),
    y: (f64, f64),
    legend: Option<SeriesLabelPosition>,
}

/// The legend box's size in pixels, as plotters lays it out: the lines of text, the swatch
/// column and the margin all round.
fn legend_size(entries: &[&str]) -> (u32, u32) {
    let style = TextStyle::from(LEGEND_FONT.into_font());
    let mut text = MultiLineText::<(i32, i32), &str>::new((0, 0), &style);
    entries.iter().for_each(|e| text.push_line(*e));
    let longest = entries.iter().map(|e| e.chars().count()).max().unwrap_or(0);
    let (w, h) = text.estimate_dimension().map_or(
        (10 * longest as u32, 20 * entries.len() as u32),
        |(w, h)| (w.max(0) as u32, h.max(0) as u32),
    );
    (w + LEGEND_SWATCH + 2 * LEGEND_MARGIN, h + 2 * LEGEND_MARGIN)
}

impl Series {
    fn line(
        label: &str,
        colour: RGBAColor,
        width: u32,
        dots: u32,
        points: Vec<(f64, f64)>,
    ) -> Series {
        Series {
            label: Some(label.to_string()),
            colour,
            mark: Mark::Line { width, dots },
            points,
        }
    }

    /// The label, for a series with something to draw (no legend line for an empty one).
    fn legend_label(&self) -> Option<&str> {
        let drawn = self
            .points
            .iter()
            .any(|(x, y)| x.is_finite() && y.is_finite());
        self.label.as_deref().filter(|_| drawn)
    }

    fn finite_points(&self) -> Vec<(f64, f64)> {
        self.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect()
    }
}

/// The smallest and largest value, or None for none.
fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// The extent padded by `pad` of its width on both sides; an empty or single-valued extent
/// gets a width of its own.
fn widen(extent: Option<(f64, f64)>, pad: f64) -> (f64, f64) {
    match extent {
        None => (0.0, 1.0),
        Some((lo, hi)) if hi - lo <= f64::EPSILON * hi.abs().max(1.0) => {
            let half = (0.1 * lo.abs()).max(0.5);
            (lo - half, hi + half)
        }
        Some((lo, hi)) => (lo - pad * (hi - lo), hi + pad * (hi - lo)),
    }
}

/// The label of a category axis at x: the name at an integer position, nothing elsewhere.
fn category_label(names: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() > 1e-6 || i < 0.0 {
        return String::new();
    }
    names.get(i as usize).cloned().unwrap_or_default()
}

fn ensure_font() -> Result<(), FigureError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok { Ok(()) } else { Err(FigureError::Font) }
}

/// Something drawn the same way on both backends.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String>;
}

impl Figure for [Panel] {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        draw(root, self)
    }
}

/// Draws the panels side by side into `<stem>.png` and `<stem>.svg` in `out_dir`.
fn save(panels: &[Panel], out_dir: &Path, stem: &str) -> Result<Vec<PathBuf>, FigureError> {
    save_figure(panels, out_dir, stem)
}

fn save_figure<F: Figure + ?Sized>(
    figure: &F,
    out_dir: &Path,
    stem: &str,
) -> Result<Vec<PathBuf>, FigureError> {
    ensure_font()?;
    std::fs::create_dir_all(out_dir).map_err(|source| FigureError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let png = out_dir.join(format!("{stem}.png"));
    let svg = out_dir.join(format!("{stem}.svg"));
    let failed = |path: &Path| {
        let path = path.to_path_buf();
        move |message| FigureError::Draw { path, message }
    };
    figure
        .draw(BitMapBackend::new(&png, FIGURE_SIZE).into_drawing_area())
        .map_err(failed(&png))?;
    figure
        .draw(SVGBackend::new(&svg, FIGURE_SIZE).into_drawing_area())
        .map_err(failed(&svg))?;
    Ok(vec![png, svg])
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    for (area, panel) in root
        .split_evenly((1, panels.len().max(1)))
        .iter()
        .zip(panels)
    {
        draw_panel(area, panel).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let area = area.titled(&panel.title, (FONT, 24))?;
    let (w, h) = area.dim_in_pixel();
    let plot_px = (
        w.saturating_sub(MARGIN + MARGIN_RIGHT + Y_LABEL_AREA),
        h.saturating_sub(2 * MARGIN + X_LABEL_AREA),
    );
    let Layout { x, y, legend } = panel.layout(plot_px);
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    let category = |v: &f64| category_label(&panel.categories, *v);
    let number = |v: &f64| tick(*v);
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .x_label_formatter(&number)
        .y_label_formatter(&number);
    if !panel.categories.is_empty() {
        mesh.x_labels(panel.categories.len())
            .x_label_formatter(&category)
            .disable_x_mesh();
    }
    mesh.draw()?;
    for s in &panel.series {
        draw_series(&mut chart, s)?;
    }
    for (at, label) in panel.markers_in(x) {
        let style = BLACK.mix(0.7).stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(*at, y.0), (*at, y.1)],
                10,
                6,
                style,
            ))?
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x - 12, y), (x + 12, y)], style));
    }
    if let Some(corner) = legend {
        chart
            .configure_series_labels()
            .position(corner)
            .margin(LEGEND_MARGIN)
            .legend_area_size(LEGEND_SWATCH)
            .label_font(LEGEND_FONT)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            .draw()?;
    }
    Ok(())
}

/// An axis number: as short as it can be, integers without a decimal point, no "-0".
fn tick(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

fn draw_series<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    s: &Series,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    match s.mark {
        Mark::Line { width, dots } => {
            let style = s.colour.stroke_width(width);
            let drawn =
                chart.draw_series(LineSeries::new(s.finite_points(), style).point_size(dots))?;
            if let Some(label) = s.legend_label() {
                let swatch = s.colour.stroke_width(width.max(2));
                drawn
                    .label(label)
                    .legend(move |(x, y)| PathElement::new([(x - 12, y), (x + 12, y)], swatch));
            }
        }
        Mark::Bar { half_width, ci95 } => {
            let points = s.finite_points();
            chart.draw_series(points.iter().map(|&(x, y)| {
                Rectangle::new(
                    [(x - half_width, 0.0), (x + half_width, y)],
                    s.colour.filled(),
                )
            }))?;
            if ci95.is_finite() {
                let whisker = BLACK.stroke_width(2);
                let cap = half_width / 3.0;
                chart.draw_series(points.iter().flat_map(|&(x, y)| {
                    let (lo, hi) = (y - ci95, y + ci95);
                    [
                        PathElement::new([(x, lo), (x, hi)], whisker),
                        PathElement::new([(x - cap, lo), (x + cap, lo)], whisker),
                        PathElement::new([(x - cap, hi), (x + cap, hi)], whisker),
                    ]
                }))?;
            }
        }
    }
    Ok(())
}

/// The top-down map of a recorded evaluation episode: the sectors coloured by their state at
/// the last step, the users at that step (covered by a UAV, not covered, or served by their
/// own active cell), and each UAV's trajectory from its start (ring) to its end (dot).
/// Writes `map_<policy>.{png,svg}`.
pub fn map(trace: &EpisodeTrace, out_dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    if trace.steps.is_empty() || trace.cells.is_empty() {
        return Err(FigureError::NoData { figure: "map" });
    }
    let name: String = trace
        .policy
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    save_figure(&MapFigure(trace), out_dir, &format!("map_{name}"))
}

struct MapFigure<'a>(&'a EpisodeTrace);

fn cell_colour(s: TraceCellState) -> RGBColor {
    match s {
        TraceCellState::Active => RGBColor(205, 232, 205),
        TraceCellState::Asleep => RGBColor(190, 205, 235),
        TraceCellState::Waking => RGBColor(250, 222, 140),
        TraceCellState::Failed => RGBColor(120, 120, 120),
    }
}

fn cell_label(s: TraceCellState) -> &'static str {
    match s {
        TraceCellState::Active => "active cell",
        TraceCellState::Asleep => "sleeping cell",
        TraceCellState::Waking => "waking cell",
        TraceCellState::Failed => "failed cell (outage)",
    }
}

/// Distinct colours for the UAVs' trajectories (none of the user colours).
const UAV_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(230, 120, 20),
    RGBColor(150, 80, 190),
    RGBColor(140, 90, 60),
    RGBColor(20, 170, 190),
    RGBColor(220, 60, 160),
];

impl Figure for MapFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        draw_map(&root, self.0).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    }
}

fn draw_map<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    t: &EpisodeTrace,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let last = t.steps.last().expect("checked non-empty");
    let title = format!(
        "{}: evaluation episode {}, cells and users at its last step",
        display_name(&t.policy),
        t.episode + 1
    );
    let area = root.titled(&title, (FONT, 24))?;
    let (w, h) = area.dim_in_pixel();
    let plot_w = f64::from(
        w.saturating_sub(MARGIN + MARGIN_RIGHT + Y_LABEL_AREA)
            .max(1),
    );
    let plot_h = f64::from(h.saturating_sub(2 * MARGIN + X_LABEL_AREA).max(1));
    // One metre is as long on both axes; the room left on the right holds the legend.
    let [x0, x1, y0, y1] = t.area_m;
    let scale = ((x1 - x0) / (0.62 * plot_w)).max((y1 - y0) / plot_h);
    let x_range = (x0, x0 + scale * plot_w);
    let y_range = (y0, y0 + scale * plot_h);
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
    let number = |v: &f64| tick(*v);
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .bold_line_style(BLACK.mix(0.08))
        .light_line_style(TRANSPARENT)
        .x_label_formatter(&number)
        .y_label_formatter(&number)
        .draw()?;
    // Sectors: a wedge of ±60° round the boresight, out to the hexagon circumradius.
    let wedge = |c: usize| -> Vec<(f64, f64)> {
        let cell = t.cells[c];
        let centre = t.sites_xy_m[cell.site];
        let mut points = vec![(centre[0], centre[1])];
        for k in 0..=12 {
            let a = (cell.boresight_deg - 60.0 + 10.0 * f64::from(k)).to_radians();
            points.push((
                centre[0] + t.cell_radius_m * a.cos(),
                centre[1] + t.cell_radius_m * a.sin(),
            ));
        }
        points
    };
    for state in [
        TraceCellState::Active,
        TraceCellState::Asleep,
        TraceCellState::Waking,
        TraceCellState::Failed,
    ] {
        let cells: Vec<usize> = (0..t.cells.len())
            .filter(|&c| last.cells.get(c) == Some(&state))
            .collect();
        if cells.is_empty() {
            continue;
        }
        let colour = cell_colour(state);
        chart
            .draw_series(
                cells
                    .iter()
                    .map(|&c| Polygon::new(wedge(c), colour.filled())),
            )?
            .label(cell_label(state))
            .legend(move |(x, y)| {
                Rectangle::new([(x - 10, y - 7), (x + 10, y + 7)], colour.filled())
            });
        chart.draw_series(cells.iter().map(|&c| {
            let mut outline = wedge(c);
            outline.push(outline[0]);
            PathElement::new(outline, BLACK.mix(0.25).stroke_width(1))
        }))?;
    }
    chart.draw_series(
        t.sites_xy_m
            .iter()
            .map(|p| TriangleMarker::new((p[0], p[1]), 6, BLACK.filled())),
    )?;
    // Users at the last step.
    let sleeping: std::collections::HashSet<u32> = last
        .covered
        .iter()
        .chain(&last.uncovered)
        .copied()
        .collect();
    let served: Vec<(f64, f64)> = (0..t.users_xy_m.len() as u32)
        .filter(|u| !sleeping.contains(u))
        .map(|u| (t.users_xy_m[u as usize][0], t.users_xy_m[u as usize][1]))
        .collect();
    let users_of = |ids: &[u32]| -> Vec<(f64, f64)> {
        ids.iter()
            .filter_map(|&u| t.users_xy_m.get(u as usize))
            .map(|p| (p[0], p[1]))
            .collect()
    };
    let groups = [
        (served, RGBColor(150, 150, 150), "user served by its cell"),
        (
            users_of(&last.covered),
            RGBColor(44, 160, 44),
            "user covered by a UAV",
        ),
        (
            users_of(&last.uncovered),
            RGBColor(214, 39, 40),
            "user not covered",
        ),
    ];
    for (points, colour, label) in groups {
        if points.is_empty() {
            continue;
        }
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?
            .label(label)
            .legend(move |(x, y)| Circle::new((x, y), 4, colour.filled()));
    }
    // Trajectories.
    for i in 0..t.uav_start_xy_m.len() {
        let colour = UAV_COLOURS[i % UAV_COLOURS.len()];
        let path: Vec<(f64, f64)> = std::iter::once(t.uav_start_xy_m[i])
            .chain(t.steps.iter().filter_map(|s| s.uav_xy_m.get(i).copied()))
            .map(|p| (p[0], p[1]))
            .collect();
        let style = colour.stroke_width(2);
        chart
            .draw_series(std::iter::once(PathElement::new(path.clone(), style)))?
            .label(format!("UAV {} (start ring, end dot)", i + 1))
            .legend(move |(x, y)| PathElement::new([(x - 12, y), (x + 12, y)], style));
        let (start, end) = (path[0], path[path.len() - 1]);
        chart.draw_series([
            Circle::new(start, 6, colour.stroke_width(2)),
            Circle::new(end, 6, colour.filled()),
        ])?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .margin(LEGEND_MARGIN)
        .legend_area_size(LEGEND_SWATCH)
        .label_font(LEGEND_FONT)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}
