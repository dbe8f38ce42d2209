//! The one renderer of every panel figure, on both backends (PNG and SVG): frame, axes,
//! series, legend; and the embedded font.

use super::{FIGURE_SIZE, FigureError};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub(super) type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The family every text style names; the embedded font is registered under it.
pub(super) const FONT: &str = "sans-serif";

pub(super) const LEGEND_FONT: (&str, u32) = (FONT, 16);

/// Pixels round a panel's chart (more on the right, where the last x label hangs over),
/// and of its axis-label areas.
pub(super) const MARGIN: u32 = 16;

pub(super) const MARGIN_RIGHT: u32 = 28;

pub(super) const X_LABEL_AREA: u32 = 56;

pub(super) const Y_LABEL_AREA: u32 = 84;

/// The legend's inner margin and the width of its swatch column, in pixels.
pub(super) const LEGEND_MARGIN: u32 = 12;

pub(super) const LEGEND_SWATCH: u32 = 32;

pub(super) static FONT_BYTES: &[u8] = include_bytes!("../../../../assets/fonts/DejaVuSans.ttf");

/// A figure's panel: a frame with a title, labelled axes, its series, dashed vertical
/// markers and a legend of the labelled series and markers.
pub(super) struct Panel {
    pub(super) title: String,
    pub(super) x_label: String,
    pub(super) y_label: String,
    /// Names written under x = 0, 1, … instead of numbers (bar charts).
    pub(super) categories: Vec<String>,
    pub(super) series: Vec<Series>,
    /// Vertical dashed lines (x, legend label), drawn when x lies inside the data's range.
    pub(super) markers: Vec<(f64, String)>,
    /// The y axis never extends past this interval (ratios).
    pub(super) y_clamp: Option<(f64, f64)>,
}

pub(super) struct Series {
    pub(super) label: Option<String>,
    pub(super) colour: RGBAColor,
    pub(super) mark: Mark,
    /// Points whose y is not finite are left out.
    pub(super) points: Vec<(f64, f64)>,
}

pub(super) enum Mark {
    /// A polyline of `width` pixels, with dots of `dots` pixels' radius at the points (0: none).
    Line { width: u32, dots: u32 },
    /// A bar from 0 to y around x, with a whisker of ± `ci95` when that is finite.
    Bar { half_width: f64, ci95: f64 },
}

impl Panel {
    pub(super) fn new(title: &str, x_label: &str, y_label: &str) -> Panel {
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

    pub(super) fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }

    pub(super) fn x_range(&self) -> (f64, f64) {
        if !self.categories.is_empty() {
            return (-0.6, self.categories.len() as f64 - 0.4);
        }
        widen(extent(self.finite_points().map(|p| p.0)), 0.02)
    }

    pub(super) fn data_y_range(&self) -> (f64, f64) {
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

    pub(super) fn markers_in(&self, (x0, x1): (f64, f64)) -> impl Iterator<Item = &(f64, String)> {
        self.markers
            .iter()
            .filter(move |(x, _)| (x0..=x1).contains(x))
    }

    /// The legend's lines: the labelled series, then the markers inside the x range.
    pub(super) fn legend_entries(&self, x: (f64, f64)) -> Vec<&str> {
        let series = self.series.iter().filter_map(Series::legend_label);
        series
            .chain(self.markers_in(x).map(|(_, l)| l.as_str()))
            .collect()
    }

    /// The axes' ranges and the legend's corner, for a plot of `plot_px` pixels. The legend
    /// goes into the first corner the data leave free; when none is, the y axis grows at the
    /// top by the legend's height and the legend sits above the data, at the top right.
    pub(super) fn layout(&self, plot_px: (u32, u32)) -> Layout {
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
    pub(super) fn footprint(&self, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Vec<(f64, f64)> {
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
pub(super) struct Layout {
    pub(super) x: (f64, f64),
    pub(super) y: (f64, f64),
    pub(super) legend: Option<SeriesLabelPosition>,
}

/// The legend box's size in pixels, as plotters lays it out: the lines of text, the swatch
/// column and the margin all round.
pub(super) fn legend_size(entries: &[&str]) -> (u32, u32) {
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
    pub(super) fn line(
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
    pub(super) fn legend_label(&self) -> Option<&str> {
        let drawn = self
            .points
            .iter()
            .any(|(x, y)| x.is_finite() && y.is_finite());
        self.label.as_deref().filter(|_| drawn)
    }

    pub(super) fn finite_points(&self) -> Vec<(f64, f64)> {
        self.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect()
    }
}

/// The smallest and largest value, or None for none.
pub(super) fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// The extent padded by `pad` of its width on both sides; an empty or single-valued extent
/// gets a width of its own.
pub(super) fn widen(extent: Option<(f64, f64)>, pad: f64) -> (f64, f64) {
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
pub(super) fn category_label(names: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() > 1e-6 || i < 0.0 {
        return String::new();
    }
    names.get(i as usize).cloned().unwrap_or_default()
}

pub(super) fn ensure_font() -> Result<(), FigureError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok { Ok(()) } else { Err(FigureError::Font) }
}

/// Something drawn the same way on both backends.
pub(super) trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String>;
}

impl Figure for [Panel] {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        draw(root, self)
    }
}

/// Draws the panels side by side into `<stem>.png` and `<stem>.svg` in `out_dir`.
pub(super) fn save(
    panels: &[Panel],
    out_dir: &Path,
    stem: &str,
) -> Result<Vec<PathBuf>, FigureError> {
    save_figure(panels, out_dir, stem)
}

pub(super) fn save_figure<F: Figure + ?Sized>(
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

pub(super) fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), String> {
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

pub(super) fn draw_panel<DB: DrawingBackend>(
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
pub(super) fn tick(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

pub(super) fn draw_series<DB: DrawingBackend>(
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
