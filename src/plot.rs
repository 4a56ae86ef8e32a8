//! Plots (SVG, through plotters).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::simulate::Sample;

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plot: {e}")
}

fn range(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let lo = values.clone().fold(f64::INFINITY, f64::min);
    let hi = values.fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(0.05);
    (lo - pad, hi + pad)
}

/// Three panels over time: position (ENU), wind velocity at the vehicle, wind force on it.
pub fn trajectory_svg(path: &Path, samples: &[Sample], caption: &str) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(caption, ("sans-serif", 16)).map_err(err)?;
    let panels = root.split_evenly((3, 1));
    let t_max = samples.last().map_or(1.0, |s| s.state.time_s).max(1e-3);
    type Getter = fn(&Sample) -> [f64; 3];
    let specs: [(&str, &str, Getter); 3] = [
        ("position offset from start (ENU)", "m", |s| {
            s.state.position_enu.into()
        }),
        ("wind velocity at the vehicle (ENU)", "m/s", |s| {
            s.state.wind_velocity_enu.into()
        }),
        ("wind force on the body (ENU)", "N", |s| {
            s.state.wind_force_enu.into()
        }),
    ];
    let origin = samples
        .first()
        .map_or([0.0; 3], |s| s.state.position_enu.into());
    for (i, (panel, (title, unit, get))) in panels.iter().zip(specs).enumerate() {
        let value = |s: &Sample, axis: usize| {
            let v = get(s)[axis];
            if i == 0 { v - origin[axis] } else { v }
        };
        let (lo, hi) = range(
            samples
                .iter()
                .flat_map(|s| (0..3).map(move |a| value(s, a))),
        );
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(unit)
            .draw()
            .map_err(err)?;
        for (axis, (name, color)) in [("x (east)", RED), ("y (north)", GREEN), ("z (up)", BLUE)]
            .into_iter()
            .enumerate()
        {
            chart
                .draw_series(LineSeries::new(
                    samples.iter().map(|s| (s.state.time_s, value(s, axis))),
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
