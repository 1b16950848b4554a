//! `ugv-sim figures`: the paper's Figures 4–12 as SVG and PNG, drawn with `plotters`.
//!
//! - Fig. 4: the four references tracked by the improved I&I law (path in the plane).
//! - Figs. 5–8 (spiral) and 9–12 (spiral with the friction step 5 → 60 N·m at 10 s), for
//!   every law: position errors xe, ye, θe; velocity errors ve, ωe; estimation errors
//!   τ̂ − τd; torques τ1, τ2.
//!
//! Text needs a TrueType font: `UGV_FONT` if set, else DejaVu Sans or Liberation Sans from
//! the usual Debian paths (`.ci/run` installs `fonts-dejavu-core`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use ugv_control::Law;
use ugv_control::simulate::Step;

use crate::run;
use crate::scenario::{ReferenceName, Scenario};

/// Fonts tried in order when `UGV_FONT` is not set.
pub const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// One curve.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// One sub-plot.
pub struct Panel {
    /// Caption, e.g. "(a) xe".
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
}

/// One figure: panels stacked vertically, saved as `<name>.svg` and `<name>.png`.
pub struct Figure {
    /// File stem, e.g. `fig05_position_errors`.
    pub name: String,
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
    /// When set, each panel is drawn again on the right for x ≥ this value (the steady
    /// phase, where the errors are too small to see beside the initial transient).
    pub zoom_from: Option<f64>,
}

fn load_font() -> anyhow::Result<()> {
    let path = match std::env::var_os("UGV_FONT") {
        Some(p) => PathBuf::from(p),
        None => FONT_PATHS.iter().map(PathBuf::from).find(|p| p.exists()).with_context(|| {
            format!(
                "no TrueType font found at {}; set UGV_FONT to a .ttf file",
                FONT_PATHS.join(", ")
            )
        })?,
    };
    let bytes = std::fs::read(&path).with_context(|| format!("reading font {}", path.display()))?;
    // plotters keeps registered fonts for the life of the process.
    register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
        .map_err(|_| anyhow::anyhow!("{} is not a usable TrueType font", path.display()))
}

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo >= hi {
        let mid = if lo.is_finite() { lo } else { 0.0 };
        return mid - 1.0..mid + 1.0;
    }
    let pad = 0.05 * (hi - lo);
    lo - pad..hi + pad
}

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    BLACK,
];

/// Tick labels: plain decimals where readable, scientific otherwise.
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    from: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let all = || panel.series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0 >= from);
    let title = if from > f64::NEG_INFINITY {
        format!("{}, t ≥ {from} s", panel.title)
    } else {
        panel.title.clone()
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(range(all().map(|p| p.0)), range(all().map(|p| p.1)))?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    for (i, s) in panel.series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied().filter(|p| p.0 >= from),
                color.stroke_width(2),
            ))?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    fig: &Figure,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let columns = if fig.zoom_from.is_some() { 2 } else { 1 };
    let areas = root.split_evenly((fig.panels.len(), columns));
    for (row, panel) in areas.chunks(columns).zip(&fig.panels) {
        draw_panel(&row[0], panel, f64::NEG_INFINITY)?;
        if let (Some(zoom), Some(area)) = (fig.zoom_from, row.get(1)) {
            draw_panel(area, panel, zoom)?;
        }
    }
    root.present()
}

/// Writes `fig` as `<dir>/<name>.svg` and `<dir>/<name>.png`; returns both paths.
pub fn save(dir: &Path, fig: &Figure) -> anyhow::Result<[PathBuf; 2]> {
    let width = if fig.zoom_from.is_some() { 1600 } else { 1000 };
    let size = (width, 320 * fig.panels.len() as u32);
    let svg = dir.join(format!("{}.svg", fig.name));
    let png = dir.join(format!("{}.png", fig.name));
    draw(SVGBackend::new(&svg, size).into_drawing_area(), fig)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", svg.display()))?;
    draw(BitMapBackend::new(&png, size).into_drawing_area(), fig)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))?;
    Ok([svg, png])
}

/// Start of the steady phase drawn in the zoomed column, s (Table 4's t ≥ 2 s).
const STEADY_FROM_S: f64 = 2.0;

/// A time series of one quantity of each run.
fn over_time(runs: &[(Law, Vec<Step>)], f: impl Fn(&Step) -> f64) -> Vec<Series> {
    runs.iter()
        .map(|(law, steps)| Series {
            label: law.name().to_string(),
            points: steps.iter().map(|s| (s.t, f(s))).collect(),
        })
        .collect()
}

fn time_panel(title: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel { title: title.into(), x_label: "t [s]".into(), y_label: y_label.into(), series }
}

/// Figures 5–8 (or 9–12) from the runs of every law.
fn comparison_figures(first: usize, condition: &str, runs: &[(Law, Vec<Step>)]) -> Vec<Figure> {
    let k = |s: &Step| s.output.kinematic;
    let err = |i: usize| move |s: &Step| s.output.estimation_error(s.tau_d)[i];
    let fig = |n: usize, what: &str, panels| Figure {
        name: format!("fig{:02}_{what}", first + n),
        panels,
        zoom_from: Some(STEADY_FROM_S),
    };
    vec![
        fig(
            0,
            "position_errors",
            vec![
                time_panel(&format!("(a) xe, {condition}"), "xe [m]", over_time(runs, |s| k(s).xe)),
                time_panel(&format!("(b) ye, {condition}"), "ye [m]", over_time(runs, |s| k(s).ye)),
                time_panel(
                    &format!("(c) θe, {condition}"),
                    "θe [rad]",
                    over_time(runs, |s| k(s).theta_e),
                ),
            ],
        ),
        fig(
            1,
            "velocity_errors",
            vec![
                time_panel(
                    &format!("(a) ve, {condition}"),
                    "ve [m/s]",
                    over_time(runs, |s| s.output.ve),
                ),
                time_panel(
                    &format!("(b) ωe, {condition}"),
                    "ωe [rad/s]",
                    over_time(runs, |s| s.output.omega_e),
                ),
            ],
        ),
        fig(
            2,
            "estimation_errors",
            vec![
                time_panel(&format!("(a) τ̂1 − τd1, {condition}"), "[N·m]", over_time(runs, err(0))),
                time_panel(&format!("(b) τ̂2 − τd2, {condition}"), "[N·m]", over_time(runs, err(1))),
            ],
        ),
        fig(
            3,
            "torques",
            vec![
                time_panel(
                    &format!("(a) τ1, {condition}"),
                    "τ1 [N·m]",
                    over_time(runs, |s| s.output.tau[0]),
                ),
                time_panel(
                    &format!("(b) τ2, {condition}"),
                    "τ2 [N·m]",
                    over_time(runs, |s| s.output.tau[1]),
                ),
            ],
        ),
    ]
}

fn runs_of_every_law(base: &Scenario) -> anyhow::Result<Vec<(Law, Vec<Step>)>> {
    Law::ALL
        .into_iter()
        .map(|law| {
            let mut s = *base;
            s.run.controller = law;
            Ok((law, run::run(&s)?.samples))
        })
        .collect()
}

/// Figure 4: each reference and the improved-I&I vehicle's path, in the plane.
fn trajectories(base: &Scenario) -> anyhow::Result<Figure> {
    let refs = [
        (ReferenceName::Line, "(a) straight line"),
        (ReferenceName::Sine, "(b) trigonometric function"),
        (ReferenceName::Circle, "(c) circle"),
        (ReferenceName::Spiral, "(d) spiral"),
    ];
    let mut panels = Vec::new();
    for (reference, title) in refs {
        let mut s = *base;
        s.run.reference = reference;
        s.run.controller = Law::ImprovedIi;
        s.run.horizon_s = 20.0;
        let steps = run::run(&s)?.samples;
        let path = |f: fn(&Step) -> (f64, f64)| steps.iter().map(f).collect();
        panels.push(Panel {
            title: title.into(),
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            series: vec![
                Series {
                    label: "reference".into(),
                    points: path(|s| (s.state.reference.x, s.state.reference.y)),
                },
                Series {
                    label: "vehicle".into(),
                    points: path(|s| (s.state.plant.x, s.state.plant.y)),
                },
            ],
        });
    }
    Ok(Figure { name: "fig04_trajectories".into(), panels, zoom_from: None })
}

/// Every figure for a preset, computed.
pub fn all_figures(preset: &str) -> anyhow::Result<Vec<Figure>> {
    let mut base = Scenario::preset(preset)?;
    base.run.reference = ReferenceName::Spiral;
    let mut figures = vec![trajectories(&base)?];
    figures.extend(comparison_figures(5, "spiral", &runs_of_every_law(&base)?));
    let mut step = base;
    step.uncertainty.step_time_s = Some(10.0);
    step.uncertainty.after_nm = Some([60.0, 60.0]);
    figures.extend(comparison_figures(9, "friction step at 10 s", &runs_of_every_law(&step)?));
    Ok(figures)
}

/// A planned path against the path the rover drove, and the tracking errors.
pub fn path_tracking(preset: &str, file: &Path) -> anyhow::Result<Figure> {
    let mut s = Scenario::preset(preset)?;
    let plan = run::load_plan(file, &s)?;
    s.run.horizon_s = plan.duration() + 5.0;
    let steps = run::run_plan(&s, &plan)?.samples;
    let planned = (0..=2000)
        .map(|k| {
            let p = plan.sample(plan.duration() * k as f64 / 2000.0).pose;
            (p.x, p.y)
        })
        .collect();
    let driven = steps.iter().map(|s| (s.state.plant.x, s.state.plant.y)).collect();
    let errors = |f: fn(&Step) -> f64, label: &str| Series {
        label: label.into(),
        points: steps.iter().map(|s| (s.t, f(s))).collect(),
    };
    Ok(Figure {
        name: "path_tracking".into(),
        panels: vec![
            Panel {
                title: format!("planned vs driven: {}", file.display()),
                x_label: "x [m]".into(),
                y_label: "y [m]".into(),
                series: vec![
                    Series { label: "planned".into(), points: planned },
                    Series { label: "driven".into(), points: driven },
                ],
            },
            time_panel(
                "tracking errors (improved I&I)",
                "[m]",
                vec![
                    errors(|s| s.output.kinematic.xe, "xe"),
                    errors(|s| s.output.kinematic.ye, "ye"),
                ],
            ),
        ],
        zoom_from: None,
    })
}

/// Renders Figures 4–12 into `out` (and the path figure of `path`), printing each file.
pub fn render_all(out: &Path, preset: &str, path: Option<&Path>) -> anyhow::Result<()> {
    load_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut figures = all_figures(preset)?;
    if let Some(file) = path {
        figures.push(path_tracking(preset, file)?);
    }
    for fig in figures {
        for path in save(out, &fig)? {
            println!("{}", path.display());
        }
    }
    Ok(())
}
