//! Reusable plotting helpers: a [`Figure`] of line-chart panels, written as PNG and SVG with
//! plotters. The font (`DejaVu Sans`, `xtask/assets/`) is embedded with `include_bytes!` and
//! registered once, so no system font library is needed (see `../shared/STACK.md`).
//!
//! A [`Figure`] is plain data (serde): the JSON written beside each plot holds exactly the
//! plotted series.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

/// The embedded font.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font as "sans-serif" (once per process).
///
/// # Errors
/// If the font cannot be parsed (a corrupt asset).
pub(crate) fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok { Ok(()) } else { Err(anyhow!("the embedded DejaVu Sans font could not be registered")) }
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum Style {
    /// A solid line.
    #[default]
    Line,
    /// A dashed line (bounds, fitted laws).
    Dashed,
    /// Dots, no line.
    Points,
}

/// One plotted series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Series {
    /// Legend label.
    pub(crate) label: String,
    /// Abscissae.
    pub(crate) x: Vec<f64>,
    /// Ordinates (same length).
    pub(crate) y: Vec<f64>,
    /// How it is drawn.
    #[serde(default)]
    pub(crate) style: Style,
    /// Colour index (into the palette); by position in the panel when absent.
    #[serde(default)]
    pub(crate) colour: Option<usize>,
}

impl Series {
    /// A solid line.
    #[must_use]
    pub(crate) fn line(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self { label: label.into(), x, y, style: Style::Line, colour: None }
    }

    /// The same series with a fixed colour (palette index), e.g. one per estimator across
    /// panels. An empty label leaves the series out of the legend.
    #[must_use]
    pub(crate) fn colour(mut self, index: usize) -> Self {
        self.colour = Some(index);
        self
    }

    /// The same series drawn with another style.
    #[must_use]
    pub(crate) fn styled(mut self, style: Style) -> Self {
        self.style = style;
        self
    }
}

/// One chart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Panel {
    /// Title above the chart.
    pub(crate) title: String,
    /// Label of the x axis.
    pub(crate) x_label: String,
    /// Label of the y axis.
    pub(crate) y_label: String,
    /// Logarithmic x axis.
    #[serde(default)]
    pub(crate) log_x: bool,
    /// Logarithmic y axis.
    #[serde(default)]
    pub(crate) log_y: bool,
    /// Category names of a categorical x axis: the labels of the x positions `0, 1, ...`
    /// (the series then give each point's category index as its abscissa).
    #[serde(default)]
    pub(crate) categories: Option<Vec<String>>,
    /// Fixed y range; computed from the data when absent.
    #[serde(default)]
    pub(crate) y_range: Option<(f64, f64)>,
    /// The series.
    pub(crate) series: Vec<Series>,
}

impl Panel {
    /// A panel with linear axes.
    #[must_use]
    pub(crate) fn new(title: &str, x_label: &str, y_label: &str, series: Vec<Series>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_x: false,
            log_y: false,
            categories: None,
            y_range: None,
            series,
        }
    }

    /// The same panel with a logarithmic y axis.
    #[must_use]
    pub(crate) fn log_y(mut self) -> Self {
        self.log_y = true;
        self
    }

    /// The same panel with a logarithmic x axis.
    #[must_use]
    pub(crate) fn log_x(mut self) -> Self {
        self.log_x = true;
        self
    }

    /// The same panel with a categorical x axis: `names[i]` at `x = i`.
    #[must_use]
    pub(crate) fn categories(mut self, names: Vec<String>) -> Self {
        self.categories = Some(names);
        self
    }

    /// The same panel with a fixed y range.
    #[must_use]
    pub(crate) fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }
}

/// A figure: panels on a grid, filled row by row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Figure {
    /// Short name (file stem), e.g. `fig1`.
    pub(crate) name: String,
    /// Title over the whole figure.
    pub(crate) title: String,
    /// Grid rows.
    pub(crate) rows: usize,
    /// Grid columns.
    pub(crate) cols: usize,
    /// The panels.
    pub(crate) panels: Vec<Panel>,
    /// Pixel size of one panel; 620 x 460 when absent.
    #[serde(default)]
    pub(crate) panel_size: Option<(u32, u32)>,
}

/// The colour of series `i`: a colour-blind-friendly cycle of eight (Okabe-Ito), then six
/// darker ones for figures with many series (the matrix's estimators).
fn colour(i: usize) -> RGBColor {
    const CYCLE: [RGBColor; 14] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(86, 180, 233),
        RGBColor(230, 159, 0),
        RGBColor(0, 0, 0),
        RGBColor(120, 120, 120),
        RGBColor(128, 0, 38),
        RGBColor(102, 102, 0),
        RGBColor(84, 39, 143),
        RGBColor(1, 102, 94),
        RGBColor(140, 81, 10),
        RGBColor(197, 27, 125),
    ];
    CYCLE[i % CYCLE.len()]
}

fn finite_range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    // Headroom above the data for the legend (upper right).
    if log {
        let span = (hi / lo).max(10.0);
        return (lo / 1.5, hi * span.powf(0.45));
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1e-9) };
    (lo - pad, hi + pad + 0.45 * (hi - lo))
}

/// Tick labels: whole numbers on long integer-like axes, else a compact general format.
fn tick(v: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{v:.0}")
    } else if v == 0.0 || (v.abs() >= 1e-3 && v.abs() < 1e4) {
        let s = format!("{v:.6}");
        let s = s.trim_end_matches('0');
        s.trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// The x range: the data's, without padding or headroom (a categorical axis: half a
/// category either side; a logarithmic one: the positive values, a little padded).
fn x_range(panel: &Panel) -> (f64, f64) {
    if let Some(names) = &panel.categories {
        return (-0.5, names.len().max(1) as f64 - 0.5);
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let xs = panel.series.iter().flat_map(|s| s.x.iter().copied());
    for v in xs.filter(|v| v.is_finite() && (!panel.log_x || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || hi <= lo {
        return if panel.log_x { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if panel.log_x { (lo / 1.2, hi * 1.2) } else { (lo, hi) }
}

/// The label of the x tick at `v`: a category's name at its position (none between), else a
/// number.
fn x_tick(panel: &Panel, v: f64, span: f64) -> String {
    match &panel.categories {
        Some(names) => {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        }
        None => tick(v, span),
    }
}

fn draw_panel<DB, X, Y>(area: &DrawingArea<DB, Shift>, panel: &Panel, x: X, y: Y) -> Result<()>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let (x0, x1) = x_range(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(78)
        .build_cartesian_2d(x, y)
        .map_err(|e| anyhow!("chart '{}': {e}", panel.title))?;
    let x_labels = panel.categories.as_ref().map_or(10, |c| 2 * c.len() + 1);
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .label_style(("sans-serif", 14))
        .x_labels(x_labels)
        .x_label_formatter(&|v| x_tick(panel, *v, x1 - x0))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| anyhow!("mesh '{}': {e}", panel.title))?;
    for (i, s) in panel.series.iter().enumerate() {
        let c = colour(s.colour.unwrap_or(i));
        let pts: Vec<(f64, f64)> =
            s.x.iter()
                .zip(&s.y)
                .filter(|(x, y)| {
                    x.is_finite()
                        && y.is_finite()
                        && (!panel.log_y || **y > 0.0)
                        && (!panel.log_x || **x > 0.0)
                })
                .map(|(x, y)| (*x, *y))
                .collect();
        let legend = move |(x, y): (i32, i32)| {
            PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(3))
        };
        let anno = match s.style {
            Style::Line => chart.draw_series(LineSeries::new(pts, c.stroke_width(2))),
            Style::Dashed => chart.draw_series(DashedLineSeries::new(pts, 8, 5, c.stroke_width(2))),
            Style::Points => {
                let r = if panel.categories.is_some() { 5 } else { 2 };
                chart.draw_series(pts.into_iter().map(|p| Circle::new(p, r, c.filled())))
            }
        }
        .map_err(|e| anyhow!("series '{}': {e}", s.label))?;
        if !s.label.is_empty() {
            anno.label(s.label.as_str()).legend(legend);
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(|e| anyhow!("legend '{}': {e}", panel.title))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> Result<()> {
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root.titled(&fig.title, ("sans-serif", 24)).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((fig.rows, fig.cols));
    for (area, panel) in areas.iter().zip(&fig.panels) {
        let (lo, hi) = panel.y_range.unwrap_or_else(|| {
            finite_range(panel.series.iter().flat_map(|s| s.y.iter().copied()), panel.log_y)
        });
        let (x0, x1) = x_range(panel);
        match (panel.log_x, panel.log_y) {
            (false, false) => draw_panel(area, panel, x0..x1, lo..hi)?,
            (false, true) => draw_panel(area, panel, x0..x1, (lo..hi).log_scale())?,
            (true, false) => draw_panel(area, panel, (x0..x1).log_scale(), lo..hi)?,
            (true, true) => {
                draw_panel(area, panel, (x0..x1).log_scale(), (lo..hi).log_scale())?;
            }
        }
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// The pixel size of a figure: its panel size (620 x 460 by default) times the grid, plus
/// the title.
fn size(fig: &Figure) -> (u32, u32) {
    let (w, h) = fig.panel_size.unwrap_or((620, 460));
    (w * fig.cols as u32, h * fig.rows as u32 + 40)
}

/// Writes `<dir>/<name>.png` and `<dir>/<name>.svg`.
///
/// # Errors
/// If the directory cannot be written or plotters fails.
pub(crate) fn write(fig: &Figure, dir: &Path) -> Result<()> {
    register_font()?;
    if fig.panels.len() > fig.rows * fig.cols {
        return Err(anyhow!(
            "figure {}: {} panels on a {}x{} grid",
            fig.name,
            fig.panels.len(),
            fig.rows,
            fig.cols
        ));
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let png = dir.join(format!("{}.png", fig.name));
    draw(BitMapBackend::new(&png, size(fig)).into_drawing_area(), fig)
        .with_context(|| format!("writing {}", png.display()))?;
    let svg = dir.join(format!("{}.svg", fig.name));
    draw(SVGBackend::new(&svg, size(fig)).into_drawing_area(), fig)
        .with_context(|| format!("writing {}", svg.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_the_embedded_font() {
        let dir = std::env::temp_dir().join(format!("segslam-plot-test-{}", std::process::id()));
        let x: Vec<f64> = (0..50).map(f64::from).collect();
        let fig = Figure {
            name: "test".into(),
            title: "A test".into(),
            rows: 1,
            cols: 2,
            panels: vec![
                Panel::new("lin", "k", "y", vec![Series::line("a", x.clone(), x.clone())]),
                Panel::new(
                    "log",
                    "k",
                    "y",
                    vec![
                        Series::line("b", x.clone(), x.iter().map(|v| 1.0 + v * v).collect())
                            .styled(Style::Dashed),
                    ],
                )
                .log_y(),
            ],
            panel_size: None,
        };
        write(&fig, &dir).expect("plots");
        let png = std::fs::read(dir.join("test.png")).expect("png");
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.join("test.svg")).expect("svg");
        assert!(svg.contains("<svg") && svg.contains("A test"));
        // Log-log and categorical axes.
        let both = Figure {
            name: "axes".into(),
            panels: vec![
                Panel::new("log-log", "n", "t", vec![Series::line("c", x.clone(), x.clone())])
                    .log_x()
                    .log_y(),
                Panel::new(
                    "categories",
                    "",
                    "e",
                    vec![Series::line("d", vec![0.0, 1.0], vec![1.0, 2.0]).styled(Style::Points)],
                )
                .categories(vec!["first".into(), "second".into()]),
            ],
            ..fig.clone()
        };
        write(&both, &dir).expect("plots");
        let svg = std::fs::read_to_string(dir.join("axes.svg")).expect("svg");
        assert!(svg.contains("first") && svg.contains("second"), "category names drawn");
        let too_many = Figure { rows: 1, cols: 1, ..fig };
        assert!(write(&too_many, &dir).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
