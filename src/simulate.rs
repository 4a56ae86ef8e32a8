//! `gustpilot simulate`: run the simulator open loop (a held hover command) and record what the wind
//! does to the vehicle. It shows the physics without any controller in the way: in the hemicyl lee the
//! vehicle drifts downwind, and each gust kicks it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use gustpilot_sim::{ConfigError, SimError};

use crate::util::fs::write_atomic;
use gustpilot_sim::{Command, InitialState, Sim, SimConfig, SimModel, VehicleState};

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimulateOptions {
    /// The simulator config (TOML already parsed and validated).
    pub config: SimConfig,
    /// Where the run starts.
    pub initial: InitialState,
    /// Seed of the random gusts.
    pub seed: u64,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Sampling period of the log, s (a whole number of controller ticks).
    pub sample_s: f64,
    /// Output folder (created).
    pub out_dir: PathBuf,
}

/// One logged sample.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// The state at the sample time.
    pub state: VehicleState,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct SimulateSummary {
    /// Every sample, starting with the initial state.
    pub samples: Vec<Sample>,
    /// The CSV file written.
    pub csv: PathBuf,
    /// The SVG plot written.
    pub svg: PathBuf,
    /// Number of crashes (hard ground contact).
    pub crashes: usize,
}

/// Why an open-loop simulation stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The simulator settings.
    #[error("building the simulator model: {0}")]
    Model(ConfigError),
    /// The initial state.
    #[error("resetting the simulator: {0}")]
    Reset(SimError),
    /// A step.
    #[error("stepping the simulator: {0}")]
    Step(SimError),
    /// The output folder.
    #[error("creating {}: {error}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// A result file.
    #[error(transparent)]
    Write(#[from] crate::util::fs::WriteError),
    /// A plot.
    #[error("plotting {}: {error}", path.display())]
    Plot {
        /// The file.
        path: PathBuf,
        /// Why.
        error: crate::plot::PlotError,
    },
}

type Result<T> = std::result::Result<T, SimulateError>;

fn folder(path: &Path) -> impl FnOnce(std::io::Error) -> SimulateError {
    let path = path.to_owned();
    move |error| SimulateError::Folder { path, error }
}

fn plot(path: &Path) -> impl FnOnce(crate::plot::PlotError) -> SimulateError {
    let path = path.to_owned();
    move |error| SimulateError::Plot { path, error }
}

/// Runs the simulation and writes `trajectory.csv` and `trajectory.svg` into `out_dir`.
pub fn run(opts: &SimulateOptions) -> Result<SimulateSummary> {
    let model = Arc::new(SimModel::new(&opts.config).map_err(SimulateError::Model)?);
    let mut sim = Sim::new(model, &opts.initial, opts.seed).map_err(SimulateError::Reset)?;
    let hover = Command::Attitude(sim.hover_command());
    let steps = (opts.duration_s / opts.sample_s).round() as usize;
    let mut samples = Vec::with_capacity(steps + 1);
    samples.push(Sample {
        state: *sim.state(),
    });
    let mut crashes = 0;
    for _ in 0..steps {
        let report = sim
            .step_for(&hover, opts.sample_s)
            .map_err(SimulateError::Step)?;
        crashes += usize::from(report.crash.is_some());
        samples.push(Sample {
            state: *sim.state(),
        });
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(folder(&opts.out_dir))?;
    let csv = opts.out_dir.join("trajectory.csv");
    write_csv(&csv, &samples)?;
    let svg = opts.out_dir.join("trajectory.svg");
    trajectory_svg(&svg, &samples, &caption(opts)).map_err(plot(&svg))?;
    Ok(SimulateSummary {
        samples,
        csv,
        svg,
        crashes,
    })
}

/// What a wind probe produced.
#[derive(Debug, Clone)]
pub struct ProbeSummary {
    /// `(time s, wind velocity ENU, wind force ENU)` every sample period.
    pub samples: Vec<(f64, [f64; 3], [f64; 3])>,
    /// The CSV file written.
    pub csv: PathBuf,
    /// The SVG plot written.
    pub svg: PathBuf,
}

/// The wind alone at the start point, without a vehicle (`gustpilot simulate --probe`): the velocity
/// (mean wind plus turbulence) and the force (gusts) the simulator would apply there, advanced at the
/// physics step and logged every `sample_s`; writes `wind.csv` and `wind.svg` into `out_dir`.
///
/// # Errors
/// On an invalid config or an unwritable folder.
pub fn probe(opts: &SimulateOptions) -> Result<ProbeSummary> {
    let model = SimModel::new(&opts.config).map_err(SimulateError::Model)?;
    let dt = model.physics_dt_s();
    let per_sample = (opts.sample_s / dt).round().max(1.0) as usize;
    let steps = (opts.duration_s / dt).round() as usize;
    let at = nalgebra::Vector3::from(opts.initial.position_enu);
    let mut probe = gustpilot_sim::WindProbe::new(model.wind(), opts.seed, dt);
    let mut samples: Vec<(f64, [f64; 3], [f64; 3])> = Vec::with_capacity(steps / per_sample + 1);
    for k in 0..=steps {
        let (t, v, f) = probe.sample(&at);
        if k % per_sample == 0 {
            samples.push((t, v.into(), f.into()));
        }
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(folder(&opts.out_dir))?;
    let mut text =
        String::from("time_s,wind_x_m_s,wind_y_m_s,wind_z_m_s,force_x_n,force_y_n,force_z_n\n");
    for (t, v, f) in &samples {
        let cols: Vec<String> = std::iter::once(*t)
            .chain(v.iter().copied())
            .chain(f.iter().copied())
            .map(|x| format!("{x:.6}"))
            .collect();
        text.push_str(&cols.join(","));
        text.push('\n');
    }
    let csv = opts.out_dir.join("wind.csv");
    write_atomic(&csv, text.as_bytes())?;
    let svg = opts.out_dir.join("wind.svg");
    let p = opts.initial.position_enu;
    let caption = format!(
        "gustpilot simulate --probe: the wind at ({:.0}, {:.0}, {:.0}) m ENU, seed {} ({})",
        p[0],
        p[1],
        p[2],
        opts.seed,
        crate::util::machine::machine()
    );
    let panels = [
        crate::plot::Panel {
            title: "wind velocity: field + turbulence (ENU)",
            unit: "m/s",
            series: samples.iter().map(|(t, v, _)| (*t, *v)).collect(),
        },
        crate::plot::Panel {
            title: "wind force on the body: gusts (ENU)",
            unit: "N",
            series: samples.iter().map(|(t, _, f)| (*t, *f)).collect(),
        },
    ];
    crate::plot::panels_svg(&svg, &panels, &caption).map_err(plot(&svg))?;
    Ok(ProbeSummary { samples, csv, svg })
}

fn caption(opts: &SimulateOptions) -> String {
    let p = opts.initial.position_enu;
    format!(
        "gustpilot simulate: hover command held from ({:.0}, {:.0}, {:.0}) m ENU, seed {}, dt {} s",
        p[0], p[1], p[2], opts.seed, opts.config.physics_dt_s
    )
}

/// Writes the samples as CSV, atomically (a temporary file renamed into place).
pub fn write_csv(path: &Path, samples: &[Sample]) -> Result<()> {
    let mut text = String::from(
        "time_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,roll_rad,pitch_rad,yaw_rad,\
         wind_x_m_s,wind_y_m_s,wind_z_m_s,force_x_n,force_y_n,force_z_n,on_ground,crashed\n",
    );
    for s in samples {
        let st = &s.state;
        let [r, p, y] = st.euler_rpy();
        let row = [
            st.time_s,
            st.position_enu.x,
            st.position_enu.y,
            st.position_enu.z,
            st.velocity_enu.x,
            st.velocity_enu.y,
            st.velocity_enu.z,
            r,
            p,
            y,
            st.wind_velocity_enu.x,
            st.wind_velocity_enu.y,
            st.wind_velocity_enu.z,
            st.wind_force_enu.x,
            st.wind_force_enu.y,
            st.wind_force_enu.z,
        ];
        let cols: Vec<String> = row.iter().map(|v| format!("{v:.6}")).collect();
        text.push_str(&cols.join(","));
        text.push_str(&format!(",{},{}\n", st.on_ground as u8, st.crashed as u8));
    }
    Ok(write_atomic(path, text.as_bytes())?)
}

/// Three panels over time: position (ENU), wind velocity at the vehicle, wind force on it.
pub fn trajectory_svg(
    path: &Path,
    samples: &[Sample],
    caption: &str,
) -> std::result::Result<(), crate::plot::PlotError> {
    let origin: [f64; 3] = samples
        .first()
        .map_or([0.0; 3], |s| s.state.position_enu.into());
    let series = |get: &dyn Fn(&Sample) -> [f64; 3]| -> Vec<(f64, [f64; 3])> {
        samples.iter().map(|s| (s.state.time_s, get(s))).collect()
    };
    let panels = [
        crate::plot::Panel {
            title: "position offset from start (ENU)",
            unit: "m",
            series: series(&|s| {
                let p: [f64; 3] = s.state.position_enu.into();
                [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]]
            }),
        },
        crate::plot::Panel {
            title: "wind velocity at the vehicle (ENU)",
            unit: "m/s",
            series: series(&|s| s.state.wind_velocity_enu.into()),
        },
        crate::plot::Panel {
            title: "wind force on the body (ENU)",
            unit: "N",
            series: series(&|s| s.state.wind_force_enu.into()),
        },
    ];
    crate::plot::panels_svg(path, &panels, caption)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gustpilot_sim::FieldSource;

    #[test]
    fn a_run_in_the_lee_drifts_downwind_and_writes_its_files() {
        let dir = std::env::temp_dir().join(format!("gustpilot-simulate-{}", std::process::id()));
        let mut config = SimConfig::default();
        config.wind.field = Some(FieldSource::Hemicyl);
        let opts = SimulateOptions {
            config,
            initial: InitialState {
                position_enu: [300.0, 0.0, 10.0],
                ..Default::default()
            },
            seed: 3,
            duration_s: 4.0,
            sample_s: 0.05,
            out_dir: dir.clone(),
        };
        let s = run(&opts).unwrap();
        assert_eq!(s.samples.len(), 81);
        assert!(s.samples.last().unwrap().state.position_enu.x > 300.1);
        let csv = std::fs::read_to_string(&s.csv).unwrap();
        assert_eq!(csv.lines().count(), 82, "header + samples");
        let svg = std::fs::read_to_string(&s.svg).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polyline"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_probe_logs_the_wind_where_the_vehicle_would_be_and_nothing_moves() {
        let dir = std::env::temp_dir().join(format!("gustpilot-probe-{}", std::process::id()));
        let scenario = crate::scenario::Scenario::lee_gust();
        let opts = SimulateOptions {
            config: scenario.sim.clone(),
            initial: InitialState {
                position_enu: [250.0, 0.0, 10.0],
                ..Default::default()
            },
            seed: 3,
            duration_s: 30.0,
            sample_s: 0.05,
            out_dir: dir.clone(),
        };
        let p = probe(&opts).unwrap();
        assert_eq!(p.samples.len(), 601);
        assert!((p.samples[1].0 - 0.05).abs() < 1e-9);
        // The 3-D gusts push up or down at some point in 30 s; the turbulence moves the field's wind.
        assert!(p.samples.iter().any(|s| s.2[2].abs() > 1.0));
        let vx: Vec<f64> = p.samples.iter().map(|s| s.1[0]).collect();
        assert!(vx.windows(2).any(|w| w[0] != w[1]));
        assert_eq!(probe(&opts).unwrap().samples, p.samples, "seeded");
        let csv = std::fs::read_to_string(&p.csv).unwrap();
        assert_eq!(csv.lines().count(), 602);
        assert!(
            std::fs::read_to_string(&p.svg)
                .unwrap()
                .contains("polyline")
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
