//! The top-down map of one evaluation episode per policy: cells (by state), sleeping-cell
//! users (covered or not), and each UAV's trajectory.

use super::FigureError;
use super::render::*;
use super::specs::display_name;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use uavnes_envsim::episode_trace::{EpisodeTrace, TraceCellState};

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

pub(super) struct MapFigure<'a>(&'a EpisodeTrace);

pub(super) fn cell_colour(s: TraceCellState) -> RGBColor {
    match s {
        TraceCellState::Active => RGBColor(205, 232, 205),
        TraceCellState::Asleep => RGBColor(190, 205, 235),
        TraceCellState::Waking => RGBColor(250, 222, 140),
        TraceCellState::Failed => RGBColor(120, 120, 120),
    }
}

pub(super) fn cell_label(s: TraceCellState) -> &'static str {
    match s {
        TraceCellState::Active => "active cell",
        TraceCellState::Asleep => "sleeping cell",
        TraceCellState::Waking => "waking cell",
        TraceCellState::Failed => "failed cell (outage)",
    }
}

/// Distinct colours for the UAVs' trajectories (none of the user colours).
pub(super) const UAV_COLOURS: [RGBColor; 6] = [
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

pub(super) fn draw_map<DB: DrawingBackend>(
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
    // One metre is as long on both axes, and the axes span the layout's area: the map takes
    // at most 62 % of the width, the legend the room on its right.
    let [x0, x1, y0, y1] = t.area_m;
    let scale = ((x1 - x0) / (0.62 * plot_w)).max((y1 - y0) / plot_h);
    let map_w = ((x1 - x0) / scale).ceil() as u32 + MARGIN + MARGIN_RIGHT + Y_LABEL_AREA;
    let (map_area, legend_area) = area.split_horizontally(map_w.min(w));
    let x_range = (x0, x1);
    let y_range = (y0, y0 + scale * plot_h);
    let mut legend = ChartBuilder::on(&legend_area)
        .margin(MARGIN)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    let mut chart = ChartBuilder::on(&map_area)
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
        chart.draw_series(
            cells
                .iter()
                .map(|&c| Polygon::new(wedge(c), colour.filled())),
        )?;
        legend
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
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
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        legend
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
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
        chart.draw_series(std::iter::once(PathElement::new(path.clone(), style)))?;
        legend
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(format!("UAV {} (start ring, end dot)", i + 1))
            .legend(move |(x, y)| PathElement::new([(x - 12, y), (x + 12, y)], style));
        let (start, end) = (path[0], path[path.len() - 1]);
        chart.draw_series([
            Circle::new(start, 6, colour.stroke_width(2)),
            Circle::new(end, 6, colour.filled()),
        ])?;
    }
    legend
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(LEGEND_MARGIN)
        .legend_area_size(LEGEND_SWATCH)
        .label_font(LEGEND_FONT)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}
