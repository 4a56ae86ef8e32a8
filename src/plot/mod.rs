//! Plots (SVG, through plotters). A leaf: every function takes plain numbers (slices, arrays) and
//! knows no other module of the crate; the callers turn their results into series.

use std::path::Path;

use plotters::prelude::*;

/// A plot that could not be drawn or written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("plot: {0}")]
pub struct PlotError(pub String);

/// A plot's result.
pub type Result<T> = std::result::Result<T, PlotError>;

fn err<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError(e.to_string())
}

fn range(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let lo = values.clone().fold(f64::INFINITY, f64::min);
    let hi = values.fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(0.05);
    (lo - pad, hi + pad)
}

/// One panel of [`panels_svg`]: a title, a unit and an ENU 3-vector over time.
pub struct Panel {
    /// Title above the panel.
    pub title: &'static str,
    /// Unit of the y axis.
    pub unit: &'static str,
    /// `(time s, [x, y, z])` points.
    pub series: Vec<(f64, [f64; 3])>,
}

/// Panels stacked over a shared time axis, each with its x (east), y (north) and z (up) line.
pub fn panels_svg(path: &Path, panels: &[Panel], caption: &str) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 300 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 16)).map_err(err)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let t_max = panels
        .iter()
        .filter_map(|p| p.series.last().map(|x| x.0))
        .fold(1e-3, f64::max);
    for (area, panel) in areas.iter().zip(panels) {
        let (lo, hi) = range(panel.series.iter().flat_map(|(_, v)| v.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(panel.unit)
            .draw()
            .map_err(err)?;
        for (axis, (name, color)) in [("x (east)", RED), ("y (north)", GREEN), ("z (up)", BLUE)]
            .into_iter()
            .enumerate()
        {
            chart
                .draw_series(LineSeries::new(
                    panel.series.iter().map(|(t, v)| (*t, v[axis])),
                    color,
                ))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A flight: top view (x east, y north) and side view (x east, z up), with the targets.
pub fn flight_svg(
    path: &Path,
    traj: &[[f64; 3]],
    targets: &[[f64; 3]],
    caption: &str,
) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 15)).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let pts = || traj.iter().chain(targets.iter());
    for (panel, (a, b, title, yl)) in panels.iter().zip([
        (0usize, 1usize, "top view", "y north [m]"),
        (0, 2, "side view", "z up [m]"),
    ]) {
        let (x0, x1) = range(pts().map(|p| p[a]));
        let (y0, y1) = range(pts().map(|p| p[b]));
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 14))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x east [m]")
            .y_desc(yl)
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(traj.iter().map(|p| (p[a], p[b])), BLUE))
            .map_err(err)?;
        chart
            .draw_series(
                targets
                    .iter()
                    .map(|p| Circle::new((p[a], p[b]), 5, RED.filled())),
            )
            .map_err(err)?;
        if let Some(p) = traj.first() {
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    (p[a], p[b]),
                    6,
                    BLACK.filled(),
                )))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Colour steps of the wind background in [`trajectories_over_wind_svg`].
const WIND_LEVELS: f64 = 24.0;

/// The runs of equal values in `v`: (start, length, value).
fn runs(v: &[u32]) -> Vec<(usize, usize, u32)> {
    let mut out: Vec<(usize, usize, u32)> = Vec::new();
    for (i, &x) in v.iter().enumerate() {
        match out.last_mut() {
            Some((_, len, last)) if *last == x => *len += 1,
            _ => out.push((i, 1, x)),
        }
    }
    out
}

/// At most two points per horizontal pixel of a series over `0..n` drawn `width` pixels wide: in each
/// bucket of consecutive points, the lowest and the highest, in their order (the drawn envelope is
/// the full series').
fn thin(points: &[(f64, f64)], width: usize) -> Vec<(f64, f64)> {
    let per = points.len().div_ceil(width.max(1)).max(1);
    if per <= 2 {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * width);
    for bucket in points.chunks(per) {
        let lo = bucket.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = bucket.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(&lo), Some(&hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out.dedup();
    out
}

/// One trajectory to plot: positions (mission frame ENU, m), its target, whether it reached it.
pub type TrajectoryPlot = (Vec<[f64; 3]>, [f64; 3], bool);

/// Evaluation trajectories in the side view (x east, z up, mission frame) over the wind field's
/// along-x component u (it varies only along x and z), targets as dots.
pub fn trajectories_over_wind_svg(
    path: &Path,
    field: Option<&gustpilot_sim::WindField>,
    origin_enu: [f64; 3],
    trajs: &[TrajectoryPlot],
    caption: &str,
) -> Result<()> {
    let root = SVGBackend::new(path, (1100, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 15)).map_err(err)?;
    let (x0, x1, z0, z1) = (-60.0, 60.0, 0.0, 22.0);
    let mut chart = ChartBuilder::on(&root)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0..x1, z0..z1)
        .map_err(err)?;
    if let Some(f) = field {
        // Colour: u from -1 (blue) to 5 m/s (red), in WIND_LEVELS steps (0.25 m/s); a column's
        // cells of one colour are drawn as one rectangle.
        let (nx, nz) = (120, 44);
        let dx = (x1 - x0) / nx as f64;
        let dz = (z1 - z0) / nz as f64;
        let level = |x: f64, z: f64| {
            let p = nalgebra::Vector3::new(origin_enu[0] + x + 0.5, origin_enu[1], z + 0.25);
            let u = f.velocity_at(&p).map_or(0.0, |v| v.x);
            (((u + 1.0) / 6.0).clamp(0.0, 1.0) * WIND_LEVELS).round() as u32
        };
        let mut cells = Vec::new();
        for i in 0..nx {
            let x = x0 + (x1 - x0) * i as f64 / nx as f64;
            let levels: Vec<u32> = (0..nz).map(|k| level(x, z0 + dz * k as f64)).collect();
            for (start, len, l) in runs(&levels) {
                let t = f64::from(l) / WIND_LEVELS;
                let c = RGBColor(
                    (80.0 + 175.0 * t) as u8,
                    (200.0 - 60.0 * t) as u8,
                    (255.0 - 175.0 * t) as u8,
                );
                let z = z0 + dz * start as f64;
                cells.push(Rectangle::new(
                    [(x, z), (x + dx, z + dz * len as f64)],
                    c.mix(0.5).filled(),
                ));
            }
        }
        chart.draw_series(cells).map_err(err)?;
    }
    chart
        .configure_mesh()
        .x_desc(
            "x east of the mission origin [m] (background: wind u along x, blue -1 .. red 5 m/s)",
        )
        .y_desc("z up [m]")
        .draw()
        .map_err(err)?;
    for (traj, target, ok) in trajs {
        let colour = if *ok { GREEN.mix(0.9) } else { BLACK.mix(0.6) };
        chart
            .draw_series(LineSeries::new(traj.iter().map(|p| (p[0], p[2])), colour))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Circle::new(
                (target[0], target[2]),
                4,
                RED.filled(),
            )))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Success rate against a binned quantity (distance, altitude), one line per controller: `series` is
/// `(name, points)` with each point `(bin centre, success %)`; `x_range` the axis (the bins' span);
/// `x_desc` labels the quantity.
pub fn success_binned_svg(
    path: &Path,
    series: &[(String, Vec<(f64, f64)>)],
    x_range: (f64, f64),
    x_desc: &str,
    caption: &str,
) -> Result<()> {
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 15)).map_err(err)?;
    let (lo, hi) = if x_range.0 < x_range.1 {
        x_range
    } else {
        (0.0, 1.0)
    };
    let mut chart = ChartBuilder::on(&root)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(lo..hi, 0.0..100.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("success [%]")
        .draw()
        .map_err(err)?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN];
    for (j, (name, line)) in series.iter().enumerate() {
        let colour = colours[j % colours.len()];
        chart
            .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))
            .map_err(err)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
        chart
            .draw_series(line.iter().map(|p| Circle::new(*p, 3, colour.filled())))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// The paper's training-curve figure: mean reward and success rate (%) per episode over a moving
/// window (`mean_reward`, `success_pct`: one value per episode, from the first), with the periodic
/// evaluations' success rate as points `(episode, success 0..1)` on the same episode axis.
pub fn training_curve_svg(
    path: &Path,
    mean_reward: &[f64],
    success_pct: &[f64],
    evals: &[(f64, f64)],
    caption: &str,
) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 15)).map_err(err)?;
    let panels = root.split_evenly((2, 1));
    let n = mean_reward.len().max(1) as f64;
    let (mr, ms) = (mean_reward, success_pct);
    let (lo, hi) = if mr.is_empty() {
        (-1.0, 1.0)
    } else {
        range(mr.iter().copied())
    };
    let mut chart = ChartBuilder::on(&panels[0])
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .y_desc("mean reward (window 100)")
        .draw()
        .map_err(err)?;
    let series = |v: &[f64]| -> Vec<(f64, f64)> {
        let pts: Vec<(f64, f64)> = v
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64 + 1.0, *v))
            .collect();
        thin(&pts, 1000)
    };
    chart
        .draw_series(LineSeries::new(series(mr), BLUE.stroke_width(2)))
        .map_err(err)?;
    let mut chart = ChartBuilder::on(&panels[1])
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n, 0.0..100.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .y_desc("success [%]")
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(series(ms), RED.stroke_width(2)))
        .map_err(err)?
        .label("training episodes (window 100; reach radius 3 -> 2 -> 1 m)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED));
    chart
        .draw_series(
            evals.iter().map(|&(episode, success)| {
                Circle::new((episode, 100.0 * success), 4, BLACK.filled())
            }),
        )
        .map_err(err)?
        .label("periodic evaluation (held-out targets, 1 m, 1000 steps)")
        .legend(|(x, y)| Circle::new((x + 8, y), 4, BLACK.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Success (%) against minutes of training: one line per named series of `(minutes, success %)`
/// points, and a reference level (a baseline's success on the same episodes) as a dashed line.
pub fn wall_time_curve_svg(
    path: &Path,
    series: &[(String, Vec<(f64, f64)>)],
    reference: Option<(&str, f64)>,
    caption: &str,
) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 15)).map_err(err)?;
    let t_max = series
        .iter()
        .flat_map(|(_, s)| s.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_max * 1.02, 0.0..100.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("minutes since the run started (wall time)")
        .y_desc("held-out success [%]")
        .draw()
        .map_err(err)?;
    let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (k, (name, points)) in series.iter().enumerate() {
        let color = colors[k % colors.len()];
        chart
            .draw_series(LineSeries::new(points.iter().copied(), color))
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(err)?;
    }
    if let Some((name, level)) = reference {
        let dashes = (0..100).filter(|i| i % 2 == 0).map(|i| {
            let (a, b) = (t_max * i as f64 / 100.0, t_max * (i + 1) as f64 / 100.0);
            PathElement::new(vec![(a, level), (b, level)], BLACK)
        });
        chart
            .draw_series(dashes)
            .map_err(err)?
            .label(format!("{name} ({level:.1} %)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_cover_the_values_in_order() {
        let v = [3, 3, 1, 1, 1, 3, 2];
        let r = runs(&v);
        assert_eq!(r, vec![(0, 2, 3), (2, 3, 1), (5, 1, 3), (6, 1, 2)]);
        let back: Vec<u32> = r
            .iter()
            .flat_map(|&(_, len, x)| std::iter::repeat_n(x, len))
            .collect();
        assert_eq!(back, v);
        assert!(runs(&[]).is_empty());
    }

    #[test]
    fn thinning_keeps_each_buckets_extremes_and_short_series_whole() {
        let short: Vec<(f64, f64)> = (0..10).map(|i| (f64::from(i), f64::from(i % 3))).collect();
        assert_eq!(thin(&short, 1000), short);
        let long: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (f64::from(i), (f64::from(i) * 0.37).sin() * f64::from(i)))
            .collect();
        let t = thin(&long, 100);
        assert!(t.len() <= 200, "{} points", t.len());
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0), "in order");
        let max = |p: &[(f64, f64)]| p.iter().map(|q| q.1).fold(f64::MIN, f64::max);
        let min = |p: &[(f64, f64)]| p.iter().map(|q| q.1).fold(f64::MAX, f64::min);
        assert_eq!((max(&t), min(&t)), (max(&long), min(&long)));
    }
}
