//! SVG plots like the paper's Figures 1–5, plus energy and sweep plots.

use crate::observe::series::Series;
use glam::DVec3;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::Shift;
use plotters::prelude::*;
use shared_types::Obstacle;
use std::path::Path;

/// A plot could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw plot: {message}")]
pub struct PlotError {
    /// The file.
    pub path: String,
    /// What plotters said.
    pub message: String,
}

fn err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError {
        path: path.display().to_string(),
        message,
    }
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// One law's run to draw.
pub struct RunPlot<'a> {
    /// Legend label (the law).
    pub label: &'a str,
    /// Its series.
    pub series: &'a Series,
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Keeps at most ~`max` points of a series for drawing.
fn thin<'a>(t: &'a [f64], y: impl Fn(usize) -> f64 + 'a, max: usize) -> impl Iterator<Item = (f64, f64)> + 'a {
    let stride = (t.len() / max.max(1)).max(1);
    (0..t.len())
        .step_by(stride)
        .map(move |i| (t[i], y(i)))
        .filter(|p| p.1.is_finite())
}

/// Figure 1: trajectories in the three projections, one row per law, start
/// (cross) and end (filled circle) marked, obstacles in green.
pub fn trajectories(path: &Path, obstacles: &[Obstacle], runs: &[RunPlot]) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (1200, 400 * runs.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let rows = root.split_evenly((runs.len().max(1), 3));
    let all = runs
        .iter()
        .flat_map(|r| r.series.paths.iter().flatten().copied())
        .chain(obstacles.iter().map(|o| DVec3::from_array(o.center)));
    let (lo, hi) = all.fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(l, h), p| (l.min(p), h.max(p)),
    );
    let axes = [(0usize, 1usize, "x", "y"), (0, 2, "x", "z"), (1, 2, "y", "z")];
    for (ri, run) in runs.iter().enumerate() {
        for (ci, &(a, b, an, bn)) in axes.iter().enumerate() {
            let area = &rows[ri * 3 + ci];
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{}: {an}-{bn}", run.label), ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(40)
                .build_cartesian_2d(lo[a] - 0.5..hi[a] + 0.5, lo[b] - 0.5..hi[b] + 0.5)
                .map_err(|x| e(x.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(format!("{an} (m)"))
                .y_desc(format!("{bn} (m)"))
                .draw()
                .map_err(|x| e(x.to_string()))?;
            chart
                .draw_series(
                    obstacles
                        .iter()
                        .map(|o| Circle::new((o.center[a], o.center[b]), 2, GREEN.mix(0.6).filled())),
                )
                .map_err(|x| e(x.to_string()))?;
            for (i, p) in run.series.paths.iter().enumerate() {
                let c = COLORS[i % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(p.iter().map(|q| (q[a], q[b])), c.stroke_width(2)))
                    .map_err(|x| e(x.to_string()))?;
                if let (Some(s), Some(f)) = (p.first(), p.last()) {
                    chart
                        .draw_series([Cross::new((s[a], s[b]), 6, c.stroke_width(2))])
                        .map_err(|x| e(x.to_string()))?;
                    chart
                        .draw_series([Circle::new((f[a], f[b]), 5, c.filled())])
                        .map_err(|x| e(x.to_string()))?;
                }
            }
        }
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// A time plot of one quantity for each law (Figures 2 and 5, energy).
/// With `log_y` the axis is logarithmic (values are clamped to ≥ 1e-3).
pub fn over_time(
    path: &Path,
    title: &str,
    y_desc: &str,
    runs: &[RunPlot],
    pick: fn(&Series, usize) -> f64,
    log_y: bool,
) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let t_max = runs
        .iter()
        .filter_map(|r| r.series.t.last().copied())
        .fold(1e-9, f64::max);
    let (y0, y1) = range(
        runs.iter()
            .flat_map(|r| (0..r.series.t.len()).map(|i| pick(r.series, i))),
    );
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60);
    if log_y {
        let lo = y0.max(1e-3) * 0.8;
        let hi = (y1 * 1.25).max(lo * 10.0);
        let chart = builder
            .build_cartesian_2d(0.0..t_max, (lo..hi).log_scale())
            .map_err(|x| e(x.to_string()))?;
        draw_time_series(chart, y_desc, runs, |s, k| pick(s, k).max(lo), 1).map_err(&e)?;
    } else {
        let chart = builder
            .build_cartesian_2d(0.0..t_max, y0..y1)
            .map_err(|x| e(x.to_string()))?;
        draw_time_series(chart, y_desc, runs, pick, 2).map_err(&e)?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// The mesh, one line per law and the legend of [`over_time`], on either axis kind.
fn draw_time_series<'a, X, Y>(
    mut chart: ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    y_desc: &str,
    runs: &[RunPlot],
    pick: impl Fn(&Series, usize) -> f64,
    width: u32,
) -> Result<(), String>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(|x| x.to_string())?;
    for (i, r) in runs.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let s = r.series;
        chart
            .draw_series(LineSeries::new(thin(&s.t, |k| pick(s, k), 3000), c.stroke_width(width)))
            .map_err(|x| x.to_string())?
            .label(r.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| x.to_string())
}

/// Figures 3–4: per-axis maximum over robots of the avoidance action's
/// amplitude, one panel per law, each on its own scale.
pub fn control_amplitude(path: &Path, runs: &[RunPlot]) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (900, 350 * runs.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let panels = root.split_evenly((runs.len().max(1), 1));
    let t_max = runs
        .iter()
        .filter_map(|r| r.series.t.last().copied())
        .fold(1e-9, f64::max);
    for (panel, r) in panels.iter().zip(runs) {
        let (_, y1) = range(r.series.uo_max.iter().flatten().copied());
        draw_axes_panel(panel, r, t_max, y1).map_err(&e)?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

fn draw_axes_panel(panel: &DrawingArea<SVGBackend, Shift>, r: &RunPlot, t_max: f64, y1: f64) -> Result<(), String> {
    let mut chart = ChartBuilder::on(panel)
        .caption(
            format!("{}: max over robots of |u_o| per axis", r.label),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, 0.0..y1.max(1e-9))
        .map_err(|x| x.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("N")
        .draw()
        .map_err(|x| x.to_string())?;
    let s = r.series;
    for (axis, name) in ["x", "y", "z"].iter().enumerate() {
        let c = COLORS[axis];
        chart
            .draw_series(LineSeries::new(
                thin(&s.t, |k| s.uo_max[k][axis], 3000),
                c.stroke_width(1),
            ))
            .map_err(|x| x.to_string())?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| x.to_string())?;
    Ok(())
}

/// One curve of an x–y plot.
pub struct Curve<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points.
    pub points: Vec<(f64, f64)>,
}

/// Draws `curves` (lines with their points) and the legend on `chart`.
fn draw_curves<'a, DB: DrawingBackend + 'a, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
    curves: &[(&str, Vec<(f64, f64)>)],
    legend_at: Option<SeriesLabelPosition>,
    e: &impl Fn(String) -> PlotError,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, (label, points)) in curves.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(points.iter().copied(), col.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 4, col.filled())))
            .map_err(|x| e(x.to_string()))?;
    }
    let mut labels = chart.configure_series_labels();
    labels.background_style(WHITE.mix(0.85)).border_style(BLACK);
    if let Some(at) = legend_at {
        labels.position(at);
    }
    labels.draw().map_err(|x| e(x.to_string()))
}

/// Panels of x–y curves sharing an x axis, on linear axes (`log`: false,
/// the sweep plot) or log–log ones (points that are not positive left out).
fn panels(path: &Path, title: &str, x_desc: &str, panels: &[(&str, Vec<Curve>)], log: bool) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (900, 300 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(|x| e(x.to_string()))?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (area, (y_desc, curves)) in areas.iter().zip(panels) {
        let keep = |&(x, y): &(f64, f64)| !log || (x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite());
        let curves: Vec<(&str, Vec<(f64, f64)>)> = curves
            .iter()
            .map(|c| (c.label, c.points.iter().copied().filter(keep).collect()))
            .collect();
        let xs = || curves.iter().flat_map(|c| c.1.iter().map(|p| p.0));
        let ys = || curves.iter().flat_map(|c| c.1.iter().map(|p| p.1));
        let mut builder = ChartBuilder::on(area);
        builder.margin(10).x_label_area_size(35).y_label_area_size(60);
        if log {
            if curves.iter().all(|c| c.1.is_empty()) {
                continue;
            }
            // a factor 1.5 of room on either side, in log space
            let lo_hi = |v: &mut dyn Iterator<Item = f64>| {
                v.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)))
            };
            let ((x0, x1), (y0, y1)) = (lo_hi(&mut xs()), lo_hi(&mut ys()));
            let mut chart = builder
                .build_cartesian_2d((x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 1.5..y1 * 1.5).log_scale())
                .map_err(|x| e(x.to_string()))?;
            draw_curves(
                &mut chart,
                x_desc,
                y_desc,
                &curves,
                Some(SeriesLabelPosition::UpperLeft),
                &e,
            )?;
        } else {
            let ((x0, x1), (y0, y1)) = (range(xs()), range(ys()));
            let mut chart = builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|x| e(x.to_string()))?;
            draw_curves(&mut chart, x_desc, y_desc, &curves, None, &e)?;
        }
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Panels of x–y curves sharing an x axis (the sweep plot).
pub fn xy_panels(path: &Path, title: &str, x_desc: &str, panels_: &[(&str, Vec<Curve>)]) -> Result<(), PlotError> {
    panels(path, title, x_desc, panels_, false)
}

/// [`xy_panels`] on log–log axes (the latency harness's scaling plot);
/// points that are not positive are left out.
pub fn loglog_panels(path: &Path, title: &str, x_desc: &str, panels_: &[(&str, Vec<Curve>)]) -> Result<(), PlotError> {
    panels(path, title, x_desc, panels_, true)
}

/// λ₂ and the estimators' λ̂₂ (least and largest over the robots) over
/// time, and the worst robot's relative error, for a run with the
/// decentralized estimator (at most ~2000 points a curve).
pub fn lambda2_estimate(path: &Path, series: &Series) -> Result<(), PlotError> {
    let n = series.lambda2.len().min(series.t.len());
    let step = n.div_ceil(2000).max(1);
    let pts = |f: &dyn Fn((f64, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        (0..n)
            .step_by(step)
            .map(|k| (series.t[k], f(series.lambda2[k])))
            .collect()
    };
    let error = |(l, lo, hi): (f64, f64, f64)| (l - lo).abs().max((hi - l).abs()) / l;
    xy_panels(
        path,
        "λ₂ (exact) and the robots' decentralized estimates λ̂₂",
        "t (s)",
        &[
            (
                "λ₂",
                vec![
                    Curve {
                        label: "exact λ₂",
                        points: pts(&|v| v.0),
                    },
                    Curve {
                        label: "least λ̂₂",
                        points: pts(&|v| v.1),
                    },
                    Curve {
                        label: "largest λ̂₂",
                        points: pts(&|v| v.2),
                    },
                ],
            ),
            (
                "worst |λ̂₂ − λ₂|/λ₂",
                vec![Curve {
                    label: "worst robot",
                    points: pts(&|v| error(v).min(2.0)),
                }],
            ),
        ],
    )
}

/// Writes the figures of one or more runs of the same world into `dir`:
/// `trajectories.svg`, `distortion.svg`, `control_amplitude.svg`,
/// `min_distance.svg`, `energy.svg`, and `lambda2.svg` for a run with the
/// decentralized λ₂ estimator.
pub fn figures(dir: &Path, obstacles: &[Obstacle], runs: &[RunPlot]) -> Result<(), PlotError> {
    trajectories(&dir.join("trajectories.svg"), obstacles, runs)?;
    if let Some(r) = runs.iter().find(|r| !r.series.lambda2.is_empty()) {
        lambda2_estimate(&dir.join("lambda2.svg"), r.series)?;
    }
    over_time(
        &dir.join("distortion.svg"),
        "Distortion index δ = |u_d + u_o| / |u_d| (mean over robots)",
        "δ (log scale)",
        runs,
        |s, i| s.delta[i],
        true,
    )?;
    control_amplitude(&dir.join("control_amplitude.svg"), runs)?;
    over_time(
        &dir.join("min_distance.svg"),
        "Minimum robot–obstacle distance (surface to surface)",
        "m",
        runs,
        |s, i| s.min_robot_obstacle[i],
        false,
    )?;
    over_time(
        &dir.join("energy.svg"),
        "Total energy U_d + K",
        "J",
        runs,
        |s, i| s.energy[i],
        false,
    )
}

/// Latency percentile plot: x is the percentile on a logarithmic
/// 1/(1 − p) axis (as HdrHistogram's plotter draws it), y the latency.
pub fn latency_percentiles(path: &Path, report: &crate::observe::latency::IpcReport) -> Result<(), PlotError> {
    let series: Vec<(String, &hdrhistogram::Histogram<u64>)> =
        report.series().iter().map(|(n, h)| (n.to_string(), *h)).collect();
    percentile_plot(path, "Latency by percentile (µs)", &series)
}

/// Histograms (ns) drawn against the percentile on a log axis, as
/// HdrHistogram's plotter draws them: x = 1/(1 − p), from p50 up.
pub fn percentile_plot(
    path: &Path,
    title: &str,
    series: &[(String, &hdrhistogram::Histogram<u64>)],
) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut curves: Vec<(&str, Vec<(f64, f64)>)> = Vec::new();
    let mut y_max = 1.0f64;
    for (name, h) in series {
        if h.is_empty() {
            continue;
        }
        let mut pts = Vec::new();
        for i in 0..=60 {
            // p from 0 to 1 − 10^-6, evenly in log10(1/(1−p))
            let x = 10f64.powf(i as f64 / 10.0);
            let p = 1.0 - 1.0 / x;
            let v = h.value_at_quantile(p) as f64 / 1000.0;
            y_max = y_max.max(v);
            pts.push((x, v.max(0.1)));
        }
        curves.push((name.as_str(), pts));
    }
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((1.0f64..1e6).log_scale(), (0.1f64..y_max * 1.5).log_scale())
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("µs")
        .x_label_formatter(&|x| {
            let p = 100.0 * (1.0 - 1.0 / x);
            if p < 99.0 {
                format!("{p:.0}%")
            } else {
                let t = format!("{p:.4}");
                format!("{}%", t.trim_end_matches('0').trim_end_matches('.'))
            }
        })
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, (name, pts)) in curves.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}
