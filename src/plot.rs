//! SVG figures: the plan with its covariance ellipses, landmarks shaded by
//! sensing quality and keep-out zones; executed and estimated trajectories;
//! the solver's convergence.

use plotters::prelude::*;
use std::path::Path;

/// What a figure of the plane shows besides trajectories.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// Landmarks with `(base_var, var_per_dist2)` of their sensor.
    pub landmarks: Vec<([f64; 2], f64, f64)>,
    /// Position-sensor lights with `(base_var, var_per_dist2)`.
    pub lights: Vec<([f64; 2], f64, f64)>,
    /// Keep-out zones `(centre, radius)`.
    pub keep_out: Vec<([f64; 2], f64)>,
    /// Goal position and radius.
    pub goal: Option<([f64; 2], f64)>,
    /// Start position.
    pub start: [f64; 2],
}

/// A plotting failure.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The file.
    pub path: String,
    /// Why.
    pub message: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Values beyond this magnitude are left out of every axis range: no
/// figure shows them, and plotters' tick placement does not end on a range
/// whose span overflows or drowns in rounding.
const LIMIT: f64 = 1e12;

/// Whether `v` can set an axis range (finite, within [`LIMIT`]).
fn plottable(v: f64) -> bool {
    v.abs() <= LIMIT
}

/// The smallest and largest plottable value of `values`, `None` if there
/// is none.
fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| plottable(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((a, b)) => Some((a.min(v), b.max(v))),
        })
}

/// An axis over `extent` (`fallback` where there is none), widened by
/// `pad` on each side and to at least `1e-9` of its magnitude, so that it
/// never collapses to a point.
fn axis(extent: Option<(f64, f64)>, pad: f64, fallback: (f64, f64)) -> std::ops::Range<f64> {
    let (lo, hi) = extent.unwrap_or(fallback);
    let w = (hi - lo).max(1e-9 * (1.0 + lo.abs().max(hi.abs())));
    let (mid, half) = (0.5 * (lo + hi), 0.5 * w);
    (mid - half - pad)..(mid + half + pad)
}

/// The plane's ranges, and the points drawn in them.
#[derive(Clone, Copy)]
struct View {
    x: (f64, f64),
    y: (f64, f64),
}

impl View {
    /// `p` moved to within ten spans of the ranges (plotters' rasteriser
    /// overflows on pixel coordinates near `i32::MAX`); `None` for a NaN.
    fn pt(&self, p: (f64, f64)) -> Option<(f64, f64)> {
        let clamp = |v: f64, (a, b): (f64, f64)| {
            let w = 10.0 * (b - a);
            v.clamp(a - w, b + w)
        };
        (!(p.0.is_nan() || p.1.is_nan())).then(|| (clamp(p.0, self.x), clamp(p.1, self.y)))
    }

    /// The drawable points of `pts`, as [`View::pt`] moves them.
    fn path(&self, pts: impl IntoIterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
        pts.into_iter().filter_map(|p| self.pt(p)).collect()
    }
}

fn circle(c: [f64; 2], r: f64) -> Vec<(f64, f64)> {
    (0..=48)
        .map(|k| {
            let a = k as f64 / 48.0 * std::f64::consts::TAU;
            (c[0] + r * a.cos(), c[1] + r * a.sin())
        })
        .collect()
}

/// The 1-sigma ellipse of a 2x2 covariance `[[a, b], [b, c]]` at `m`.
pub fn ellipse(m: [f64; 2], a: f64, b: f64, c: f64) -> Vec<(f64, f64)> {
    let tr = 0.5 * (a + c);
    let disc = (0.25 * (a - c).powi(2) + b * b).sqrt();
    let (l1, l2) = ((tr + disc).max(0.0), (tr - disc).max(0.0));
    let th = 0.5 * (2.0 * b).atan2(a - c);
    let (s, co) = th.sin_cos();
    (0..=40)
        .map(|k| {
            let t = k as f64 / 40.0 * std::f64::consts::TAU;
            let (u, v) = (l1.sqrt() * t.cos(), l2.sqrt() * t.sin());
            (m[0] + co * u - s * v, m[1] + s * u + co * v)
        })
        .collect()
}

/// Square plot ranges around every plottable point (see [`LIMIT`]), with
/// a margin.
fn bounds(scene: &Scene, paths: &[&[(f64, f64)]]) -> ((f64, f64), (f64, f64)) {
    let mut pts: Vec<(f64, f64)> = paths.iter().flat_map(|p| p.iter().copied()).collect();
    pts.extend(scene.landmarks.iter().map(|l| (l.0[0], l.0[1])));
    pts.extend(scene.lights.iter().map(|l| (l.0[0], l.0[1])));
    for (c, r) in &scene.keep_out {
        pts.extend([(c[0] - r, c[1] - r), (c[0] + r, c[1] + r)]);
    }
    if let Some((g, r)) = scene.goal {
        pts.extend([(g[0] - r, g[1] - r), (g[0] + r, g[1] + r)]);
    }
    pts.push((scene.start[0], scene.start[1]));
    pts.retain(|p| plottable(p.0) && plottable(p.1));
    let ((x0, x1), (y0, y1)) = match (
        extent(pts.iter().map(|p| p.0)),
        extent(pts.iter().map(|p| p.1)),
    ) {
        (Some(x), Some(y)) => (x, y),
        _ => ((-1.0, 1.0), (-1.0, 1.0)),
    };
    let span = (x1 - x0).max(y1 - y0).max(1e-3) * 1.15;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    (
        (cx - span / 2.0, cx + span / 2.0),
        (cy - span / 2.0, cy + span / 2.0),
    )
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Draws the scene: sensing-quality shading, keep-out zones, goal, start.
fn draw_scene(chart: &mut Chart<'_, '_>, scene: &Scene, v: View) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<std::io::Error>| x.to_string();
    // Sensing quality: rings where the noise variance is 1.5, 2, 3, 5 times
    // its value at the landmark, darker where measurements are better.
    for (p, base, per) in scene.landmarks.iter().chain(scene.lights.iter()) {
        for (j, f) in [5.0, 3.0, 2.0, 1.5].iter().enumerate() {
            if *per <= 0.0 {
                break;
            }
            let r = ((f - 1.0) * base / per).sqrt();
            let shade = RGBColor(255, 200, 0).mix(0.12 + 0.08 * j as f64);
            chart
                .draw_series(std::iter::once(Polygon::new(
                    v.path(circle(*p, r)),
                    shade.filled(),
                )))
                .map_err(e)?;
        }
    }
    chart
        .draw_series(
            scene
                .landmarks
                .iter()
                .filter_map(|(p, ..)| v.pt((p[0], p[1])))
                .map(|p| TriangleMarker::new(p, 8, BLACK.filled())),
        )
        .map_err(e)?
        .label("landmark (shade: sensing quality)")
        .legend(|(x, y)| TriangleMarker::new((x, y), 6, BLACK.filled()));
    if !scene.lights.is_empty() {
        chart
            .draw_series(
                scene
                    .lights
                    .iter()
                    .filter_map(|(p, ..)| v.pt((p[0], p[1])))
                    .map(|p| Circle::new(p, 6, RGBColor(200, 120, 0).filled())),
            )
            .map_err(e)?
            .label("position-sensor light")
            .legend(|(x, y)| Circle::new((x, y), 5, RGBColor(200, 120, 0).filled()));
    }
    for (k, (c, r)) in scene.keep_out.iter().enumerate() {
        chart
            .draw_series(std::iter::once(Polygon::new(
                v.path(circle(*c, *r)),
                RED.mix(0.25).filled(),
            )))
            .map_err(e)?;
        let s = chart
            .draw_series(LineSeries::new(v.path(circle(*c, *r)), RED.stroke_width(2)))
            .map_err(e)?;
        if k == 0 {
            s.label("keep-out zone").legend(|(x, y)| {
                Rectangle::new([(x - 6, y - 4), (x + 6, y + 4)], RED.mix(0.5).filled())
            });
        }
    }
    if let Some((g, r)) = scene.goal {
        chart
            .draw_series(LineSeries::new(v.path(circle(g, r)), GREEN.stroke_width(2)))
            .map_err(e)?
            .label("goal ball")
            .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], GREEN.stroke_width(2)));
    }
    chart
        .draw_series(
            v.pt((scene.start[0], scene.start[1]))
                .map(|p| Cross::new(p, 7, BLACK.stroke_width(2))),
        )
        .map_err(e)?
        .label("start")
        .legend(|(x, y)| Cross::new((x, y), 5, BLACK.stroke_width(2)));
    Ok(())
}

fn plane<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    title: &str,
    scene: &Scene,
    paths: &[&[(f64, f64)]],
) -> Result<(Chart<'a, 'b>, View), String> {
    let ((x0, x1), (y0, y1)) = bounds(scene, paths);
    let view = View {
        x: (x0, x1),
        y: (y0, y1),
    };
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(46)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("x")
        .y_desc("y")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    draw_scene(&mut chart, scene, view)?;
    Ok((chart, view))
}

fn finish<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| e.to_string())
}

/// The planned trajectory with its 1-sigma position ellipses.
pub fn plan_svg(
    path: &Path,
    title: &str,
    scene: &Scene,
    traj: &[(f64, f64)],
    cov: &[[f64; 3]],
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (820, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let run = || -> Result<(), String> {
        let (mut chart, v) = plane(&root, title, scene, &[traj])?;
        let every = (traj.len() / 20).max(1);
        for (k, (p, c)) in traj.iter().zip(cov).enumerate().step_by(every) {
            if !(plottable(p.0) && plottable(p.1) && c.iter().all(|v| plottable(*v))) {
                continue;
            }
            let s = chart
                .draw_series(LineSeries::new(
                    v.path(ellipse([p.0, p.1], c[0], c[1], c[2])),
                    BLUE.mix(0.6),
                ))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                s.label("1-sigma position covariance")
                    .legend(|(x, y)| Circle::new((x, y), 5, BLUE.mix(0.6)));
            }
        }
        let traj = v.path(traj.iter().copied());
        chart
            .draw_series(LineSeries::new(traj.iter().copied(), BLUE.stroke_width(3)))
            .map_err(|e| e.to_string())?
            .label("planned trajectory")
            .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLUE.stroke_width(3)));
        chart
            .draw_series(traj.iter().map(|p| Circle::new(*p, 2, BLUE.filled())))
            .map_err(|e| e.to_string())?;
        finish(&mut chart)
    };
    run().map_err(|m| err(path, m))?;
    root.present().map_err(|e| err(path, e))
}

/// Several executed (true) trajectories against the plan.
pub fn execution_svg(
    path: &Path,
    title: &str,
    scene: &Scene,
    plan: &[(f64, f64)],
    runs: &[Vec<(f64, f64)>],
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (820, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let run = || -> Result<(), String> {
        let mut all: Vec<&[(f64, f64)]> = vec![plan];
        all.extend(runs.iter().map(|r| r.as_slice()));
        let (mut chart, v) = plane(&root, title, scene, &all)?;
        for (k, r) in runs.iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(v.path(r.iter().copied()), BLACK.mix(0.35)))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                s.label("executions (true state)").legend(|(x, y)| {
                    PathElement::new(vec![(x - 8, y), (x + 8, y)], BLACK.mix(0.35))
                });
            }
        }
        chart
            .draw_series(LineSeries::new(
                v.path(plan.iter().copied()),
                BLUE.stroke_width(3),
            ))
            .map_err(|e| e.to_string())?
            .label("plan")
            .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLUE.stroke_width(3)));
        finish(&mut chart)
    };
    run().map_err(|m| err(path, m))?;
    root.present().map_err(|e| err(path, e))
}

/// One run: the true trajectory and the EKF's estimate.
pub fn estimate_svg(
    path: &Path,
    title: &str,
    scene: &Scene,
    truth: &[(f64, f64)],
    estimate: &[(f64, f64)],
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (820, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let run = || -> Result<(), String> {
        let (mut chart, v) = plane(&root, title, scene, &[truth, estimate])?;
        chart
            .draw_series(LineSeries::new(
                v.path(truth.iter().copied()),
                BLACK.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label("true state")
            .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLACK.stroke_width(2)));
        let estimate = v.path(estimate.iter().copied());
        chart
            .draw_series(LineSeries::new(
                estimate.iter().copied(),
                MAGENTA.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label("EKF estimate")
            .legend(|(x, y)| {
                PathElement::new(vec![(x - 8, y), (x + 8, y)], MAGENTA.stroke_width(2))
            });
        chart
            .draw_series(
                estimate
                    .iter()
                    .map(|p| Circle::new(*p, 2, MAGENTA.filled())),
            )
            .map_err(|e| e.to_string())?;
        finish(&mut chart)
    };
    run().map_err(|m| err(path, m))?;
    root.present().map_err(|e| err(path, e))
}

/// The solver's convergence: objective, and log10 of the primal and dual
/// infeasibility, per iteration.
pub fn convergence_svg(
    path: &Path,
    title: &str,
    objective: &[f64],
    primal: &[f64],
    dual: &[f64],
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (900, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let run = || -> Result<(), String> {
        let (top, bottom) = root.split_vertically(300);
        let n = objective.len().max(2) as f64;
        let ext = extent(objective.iter().copied());
        let pad = ext.map_or(0.0, |(lo, hi)| 0.1 * (hi - lo));
        let mut c1 = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n - 1.0, axis(ext, pad, (0.0, 1.0)))
            .map_err(|e| e.to_string())?;
        c1.configure_mesh()
            .x_desc("iteration")
            .y_desc("objective J")
            .draw()
            .map_err(|e| e.to_string())?;
        c1.draw_series(LineSeries::new(
            objective
                .iter()
                .enumerate()
                .filter(|(_, v)| plottable(**v))
                .map(|(i, &v)| (i as f64, v)),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?;
        // (log10 of a NaN or an infinity is not plottable and is left out.)
        let lg = |v: f64| v.max(1e-16).log10();
        let logs = extent(primal.iter().chain(dual).map(|&v| lg(v)));
        let (ymin, ymax) = logs.map_or((-16.0, 0.0), |(a, b)| (a.min(0.0), b.max(-16.0)));
        let mut c2 = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n - 1.0, axis(Some((ymin, ymax)), 0.5, (-16.0, 0.0)))
            .map_err(|e| e.to_string())?;
        c2.configure_mesh()
            .x_desc("iteration")
            .y_desc("log10 infeasibility")
            .draw()
            .map_err(|e| e.to_string())?;
        c2.draw_series(LineSeries::new(
            primal
                .iter()
                .enumerate()
                .map(|(i, &v)| (i as f64, lg(v)))
                .filter(|p| plottable(p.1)),
            RED.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label("primal (largest constraint violation)")
        .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], RED.stroke_width(2)));
        c2.draw_series(LineSeries::new(
            dual.iter()
                .enumerate()
                .map(|(i, &v)| (i as f64, lg(v)))
                .filter(|p| plottable(p.1)),
            GREEN.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label("dual (largest Lagrangian gradient entry)")
        .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], GREEN.stroke_width(2)));
        c2.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())
    };
    run().map_err(|m| err(path, m))?;
    root.present().map_err(|e| err(path, e))
}

/// The separation experiment: `|mean| / std` of the cost error against
/// `eps` (log-log, with the slope-1 line of the first-order theory through
/// the largest `eps`), and `eps^2 ln P(exit)` against `eps`. The three
/// slices have one entry per `eps`, at least one.
pub fn separation_svg(
    path: &Path,
    title: &str,
    eps: &[f64],
    ratio: &[f64],
    scaled_log_exit: &[f64],
) -> Result<(), PlotError> {
    if eps.is_empty() || ratio.len() != eps.len() || scaled_log_exit.len() != eps.len() {
        return Err(err(
            path,
            format!(
                "needs one ratio and one exit value per eps, at least one eps (got {}, {}, {})",
                eps.len(),
                ratio.len(),
                scaled_log_exit.len()
            ),
        ));
    }
    let root = SVGBackend::new(path, (900, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let run = || -> Result<(), String> {
        let (top, bottom) = root.split_vertically(320);
        let lx: Vec<f64> = eps.iter().map(|e| e.log10()).collect();
        let ly: Vec<f64> = ratio.iter().map(|r| r.max(1e-6).log10()).collect();
        let mut c1 = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(
                axis(extent(lx.iter().copied()), 0.1, (-1.0, 0.0)),
                axis(extent(ly.iter().copied()), 0.3, (-1.0, 0.0)),
            )
            .map_err(|e| e.to_string())?;
        c1.configure_mesh()
            .x_desc("log10 eps")
            .y_desc("log10 |mean|/std of J^pi - J^p")
            .draw()
            .map_err(|e| e.to_string())?;
        let (ax, ay) = (lx[0], ly[0]);
        c1.draw_series(LineSeries::new(
            lx.iter().map(|&x| (x, ay + (x - ax))),
            BLACK.mix(0.5),
        ))
        .map_err(|e| e.to_string())?
        .label("slope 1 (first-order theory)")
        .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLACK.mix(0.5)));
        c1.draw_series(LineSeries::new(
            lx.iter().copied().zip(ly.iter().copied()),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label("measured")
        .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLUE.stroke_width(2)));
        c1.draw_series(
            lx.iter()
                .zip(&ly)
                .map(|(&x, &y)| Circle::new((x, y), 4, BLUE.filled())),
        )
        .map_err(|e| e.to_string())?;
        c1.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        let pts: Vec<(f64, f64)> = eps
            .iter()
            .zip(scaled_log_exit)
            .filter(|(_, v)| v.is_finite())
            .map(|(&e, &v)| (e, v))
            .collect();
        let (v0, v1) =
            extent(pts.iter().map(|p| p.1)).map_or((0.0, 0.0), |(a, b)| (a.min(0.0), b.max(0.0)));
        let (e0, e1) = extent(eps.iter().copied()).unwrap_or((0.1, 1.0));
        let mut c2 = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(
                axis(Some((0.9 * e0, 1.05 * e1)), 0.0, (0.1, 1.0)),
                axis(Some((v0, v1)), 0.02, (0.0, 0.0)),
            )
            .map_err(|e| e.to_string())?;
        c2.configure_mesh()
            .x_desc("eps")
            .y_desc("eps^2 ln P(leave tube)")
            .draw()
            .map_err(|e| e.to_string())?;
        c2.draw_series(LineSeries::new(pts.iter().copied(), RED.stroke_width(2)))
            .map_err(|e| e.to_string())?;
        c2.draw_series(pts.iter().map(|&p| Circle::new(p, 4, RED.filled())))
            .map_err(|e| e.to_string())?;
        Ok(())
    };
    run().map_err(|m| err(path, m))?;
    root.present().map_err(|e| err(path, e))
}
