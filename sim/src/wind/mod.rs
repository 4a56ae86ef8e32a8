//! Wind: what RotorS's wind plugin (`rotors_gazebo_plugins/src/gazebo_wind_plugin.cpp`) does, all of it
//! combinable, plus a seeded random gust schedule.
//!
//! Two effects reach the vehicle:
//! - the **wind velocity** at the body origin, which enters only the rotor drag and rolling moment
//!   (and the optional body drag): from the custom static wind field where one is configured and the
//!   vehicle is inside its grid, otherwise `wind_speed_mean_m_s * wind_direction`;
//!   plus, optionally, [`dryden`] turbulence on top of it;
//! - **wind forces** on the body: RotorS's constant force `wind_force_mean_n * direction`, its single gust
//!   `force_n * direction` for `start_s <= t < start_s + duration_s`, and the random gusts (a seeded
//!   schedule of such gusts, horizontal or, with `elevation_deg`, in 3-D).
//!
//! RotorS uses either the field or the constant wind and gust; here any mix is allowed (a field with
//! gusts is the "under wind gust" scenario).

pub mod dryden;
pub mod field;

use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::airframe::{finite, non_negative, positive};
use crate::error::ConfigError;
use dryden::{DrydenConfig, DrydenState};
use field::WindField;

/// Where the custom static wind field comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FieldSource {
    /// The RotorS `hemicyl` field shipped with the crate.
    Hemicyl,
    /// A file in the RotorS text format.
    File(PathBuf),
}

/// RotorS's single gust: a force on the body during a time window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GustConfig {
    /// Start time, s (RotorS `windGustStart`; its example: 40).
    pub start_s: f64,
    /// Duration, s (RotorS `windGustDuration`; its example: 2).
    pub duration_s: f64,
    /// Force magnitude, N (RotorS `windGustForceMean`; its example: 5).
    pub force_n: f64,
    /// Direction in ENU, normalised on use (RotorS `windGustDirection`; its example: (1, 1, 0)).
    pub direction: [f64; 3],
}

impl Default for GustConfig {
    fn default() -> Self {
        Self {
            start_s: 40.0,
            duration_s: 2.0,
            force_n: 5.0,
            direction: [1.0, 1.0, 0.0],
        }
    }
}

/// Time profile of a gust's force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GustShape {
    /// Full force for the whole window (RotorS).
    #[default]
    Step,
    /// `0.5 (1 - cos(2 pi t / duration))`: the classic discrete gust, smooth at both ends.
    OneMinusCosine,
}

/// A seeded random gust schedule: gusts one after another, each with a random start, duration,
/// magnitude and direction drawn uniformly from the ranges (`[min, max]`). Each gust is RotorS's gust
/// (a constant force along a 3-D direction for its duration); RotorS applies one, configured by hand,
/// and reads but never uses its variance parameters, so the schedule is this project's extension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomGustConfig {
    /// Start of the first gust after reset, s.
    pub first_start_s: [f64; 2],
    /// Calm time between the end of one gust and the start of the next, s.
    pub gap_s: [f64; 2],
    /// Gust duration, s.
    pub duration_s: [f64; 2],
    /// Force magnitude, N.
    pub force_n: [f64; 2],
    /// Horizontal direction the gust pushes towards, degrees counter-clockwise from east (ENU +x).
    pub azimuth_deg: [f64; 2],
    /// Elevation of the push above the horizontal plane, degrees (positive: upwards), drawn uniformly
    /// from the range after the azimuth; absent: horizontal gusts (and the random stream of a
    /// horizontal schedule stays what it was without this field).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elevation_deg: Option<[f64; 2]>,
    /// Time profile of each gust.
    pub shape: GustShape,
}

impl Default for RandomGustConfig {
    fn default() -> Self {
        Self {
            first_start_s: [1.0, 10.0],
            gap_s: [2.0, 10.0],
            duration_s: [0.5, 3.0],
            force_n: [1.0, 4.0],
            azimuth_deg: [0.0, 360.0],
            elevation_deg: None,
            shape: GustShape::Step,
        }
    }
}

/// The wind configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Custom static wind field (`"hemicyl"` or `{ file = "path" }`); absent: no field.
    pub field: Option<FieldSource>,
    /// Multiplies the custom field's velocities (1: the file as RotorS reads it). Not applied to the
    /// wind outside the field's grid.
    pub field_scale: f64,
    /// RotorS `windSpeedMean`, m/s: the constant wind velocity without a field, and the wind outside the
    /// field's grid with one.
    pub wind_speed_mean_m_s: f64,
    /// RotorS `windDirection` (ENU). Normalised for the constant wind; used as given (NOT normalised, as
    /// RotorS does) outside the field's grid.
    pub wind_direction: [f64; 3],
    /// RotorS `windForceMean`, N: a constant force along the normalised `wind_direction`.
    pub wind_force_mean_n: f64,
    /// RotorS `xyzOffset`: where the wind forces act, body frame (FLU), m.
    pub xyz_offset_m: [f64; 3],
    /// RotorS's single gust; absent: none.
    pub gust: Option<GustConfig>,
    /// A seeded random gust schedule; absent: none.
    pub random_gusts: Option<RandomGustConfig>,
    /// Dryden turbulence added to the wind velocity; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dryden: Option<DrydenConfig>,
}

impl Default for WindConfig {
    fn default() -> Self {
        Self {
            field: None,
            field_scale: 1.0,
            wind_speed_mean_m_s: 0.0,
            wind_direction: [1.0, 0.0, 0.0],
            wind_force_mean_n: 0.0,
            xyz_offset_m: [0.0; 3],
            gust: None,
            random_gusts: None,
            dryden: None,
        }
    }
}

fn check_range(field: &str, r: [f64; 2]) -> Result<(), ConfigError> {
    finite(&format!("{field}[0]"), r[0])?;
    finite(&format!("{field}[1]"), r[1])?;
    if r[0] > r[1] {
        return Err(ConfigError::invalid(
            field,
            format!("range min {} exceeds max {}", r[0], r[1]),
        ));
    }
    Ok(())
}

fn check_vec(field: &str, v: [f64; 3]) -> Result<(), ConfigError> {
    for (i, c) in v.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *c)?;
    }
    Ok(())
}

fn unit_or_error(field: &str, v: [f64; 3]) -> Result<Vector3<f64>, ConfigError> {
    let v = Vector3::from(v);
    let n = v.norm();
    if n > 0.0 {
        Ok(v / n)
    } else {
        Err(ConfigError::invalid(field, "direction must not be zero"))
    }
}

impl WindConfig {
    /// The same wind with every source off: no field, no constant wind or force, no gusts, no
    /// turbulence (the calm-air twin of a scenario).
    pub fn calm(&self) -> Self {
        Self {
            xyz_offset_m: self.xyz_offset_m,
            ..Self::default()
        }
    }

    /// Whether any source of wind is on.
    pub fn is_calm(&self) -> bool {
        self.field.is_none()
            && self.wind_speed_mean_m_s == 0.0
            && self.wind_force_mean_n == 0.0
            && self.gust.is_none()
            && self.random_gusts.is_none()
            && self.dryden.is_none()
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("wind.field_scale", self.field_scale)?;
        finite("wind.wind_speed_mean_m_s", self.wind_speed_mean_m_s)?;
        check_vec("wind.wind_direction", self.wind_direction)?;
        finite("wind.wind_force_mean_n", self.wind_force_mean_n)?;
        check_vec("wind.xyz_offset_m", self.xyz_offset_m)?;
        if (self.wind_speed_mean_m_s != 0.0 || self.wind_force_mean_n != 0.0)
            && self.field.is_none()
        {
            unit_or_error("wind.wind_direction", self.wind_direction)?;
        }
        if let Some(g) = &self.gust {
            finite("wind.gust.start_s", g.start_s)?;
            non_negative("wind.gust.duration_s", g.duration_s)?;
            finite("wind.gust.force_n", g.force_n)?;
            check_vec("wind.gust.direction", g.direction)?;
            unit_or_error("wind.gust.direction", g.direction)?;
        }
        if let Some(r) = &self.random_gusts {
            check_range("wind.random_gusts.first_start_s", r.first_start_s)?;
            check_range("wind.random_gusts.gap_s", r.gap_s)?;
            check_range("wind.random_gusts.duration_s", r.duration_s)?;
            check_range("wind.random_gusts.force_n", r.force_n)?;
            check_range("wind.random_gusts.azimuth_deg", r.azimuth_deg)?;
            non_negative("wind.random_gusts.gap_s[0]", r.gap_s[0])?;
            positive("wind.random_gusts.duration_s[0]", r.duration_s[0])?;
            if let Some(e) = r.elevation_deg {
                check_range("wind.random_gusts.elevation_deg", e)?;
                if e[0] < -90.0 || e[1] > 90.0 {
                    return Err(ConfigError::invalid(
                        "wind.random_gusts.elevation_deg",
                        "must lie within [-90, 90] degrees",
                    ));
                }
            }
        }
        if let Some(d) = &self.dryden {
            d.validate("wind.dryden")?;
        }
        Ok(())
    }
}

/// One gust of the schedule, in absolute sim time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    /// Start, s.
    pub start_s: f64,
    /// End (exclusive), s.
    pub end_s: f64,
    /// Peak force, world ENU, N.
    pub force_enu: Vector3<f64>,
}

/// The random gust generator's state: the gust now running or next to come, and the RNG that draws the
/// ones after it. Part of the simulation state, so that a reset with the same seed replays it exactly.
#[derive(Debug, Clone)]
pub struct GustState {
    rng: ChaCha8Rng,
    next: Gust,
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    // 53 random bits in [0, 1): the same stream on every platform.
    let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    r[0] + (r[1] - r[0]) * u
}

impl GustState {
    fn draw(rng: &mut ChaCha8Rng, cfg: &RandomGustConfig, start_s: f64) -> Gust {
        let duration = uniform(rng, cfg.duration_s);
        let force = uniform(rng, cfg.force_n);
        let azimuth = uniform(rng, cfg.azimuth_deg).to_radians();
        let direction = match cfg.elevation_deg {
            None => Vector3::new(azimuth.cos(), azimuth.sin(), 0.0),
            Some(range) => {
                let (se, ce) = uniform(rng, range).to_radians().sin_cos();
                Vector3::new(ce * azimuth.cos(), ce * azimuth.sin(), se)
            }
        };
        Gust {
            start_s,
            end_s: start_s + duration,
            force_enu: direction * force,
        }
    }

    fn new(cfg: &RandomGustConfig, seed: u64, t0: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = t0 + uniform(&mut rng, cfg.first_start_s);
        let next = Self::draw(&mut rng, cfg, start);
        Self { rng, next }
    }

    /// The gust now running or next to come.
    pub fn current(&self) -> &Gust {
        &self.next
    }
}

/// The wind model built from a validated [`WindConfig`]: immutable, shared by every simulation.
#[derive(Debug, Clone)]
pub struct WindModel {
    field: Option<Arc<WindField>>,
    /// Wind velocity without a field (normalised direction).
    constant_velocity: Vector3<f64>,
    /// Wind velocity outside the field's grid (direction as given).
    outside_velocity: Vector3<f64>,
    constant_force: Vector3<f64>,
    gust: Option<Gust>,
    random: Option<RandomGustConfig>,
    dryden: Option<DrydenConfig>,
    field_scale: f64,
    offset_flu: Vector3<f64>,
}

impl WindModel {
    /// Builds the model, loading the field file if one is configured.
    pub fn new(cfg: &WindConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let field = match &cfg.field {
            None => None,
            Some(FieldSource::Hemicyl) => Some(Arc::new(WindField::hemicyl())),
            Some(FieldSource::File(p)) => Some(Arc::new(WindField::load(p)?)),
        };
        Self::with_field(cfg, field)
    }

    /// Builds the model around an already loaded field (ignores `cfg.field`), so that many simulations
    /// can share one copy.
    pub fn with_field(
        cfg: &WindConfig,
        field: Option<Arc<WindField>>,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let dir = Vector3::from(cfg.wind_direction);
        let dir_unit = if dir.norm() > 0.0 {
            dir / dir.norm()
        } else {
            Vector3::zeros()
        };
        let gust = match &cfg.gust {
            Some(g) => Some(Gust {
                start_s: g.start_s,
                end_s: g.start_s + g.duration_s,
                force_enu: unit_or_error("wind.gust.direction", g.direction)? * g.force_n,
            }),
            None => None,
        };
        Ok(Self {
            field,
            constant_velocity: dir_unit * cfg.wind_speed_mean_m_s,
            outside_velocity: dir * cfg.wind_speed_mean_m_s,
            constant_force: dir_unit * cfg.wind_force_mean_n,
            gust,
            random: cfg.random_gusts.clone(),
            dryden: cfg.dryden.clone(),
            field_scale: cfg.field_scale,
            offset_flu: Vector3::from(cfg.xyz_offset_m),
        })
    }

    /// The static field, if any.
    pub fn field(&self) -> Option<&WindField> {
        self.field.as_deref()
    }

    /// Mean wind velocity (ENU, m/s) at the body origin `p_enu`: the field (scaled by `field_scale`)
    /// or the constant wind, without turbulence.
    #[inline]
    pub fn velocity_at(&self, p_enu: &Vector3<f64>) -> Vector3<f64> {
        match &self.field {
            Some(f) => f
                .velocity_at(p_enu)
                .map(|v| v * self.field_scale)
                .unwrap_or(self.outside_velocity),
            None => self.constant_velocity,
        }
    }

    /// A fresh turbulence state for an episode seeded with `seed`, advanced in steps of `dt_s`, or None
    /// without Dryden turbulence.
    pub fn turbulence_state(&self, seed: u64, dt_s: f64) -> Option<DrydenState> {
        self.dryden
            .as_ref()
            .map(|c| DrydenState::new(c, seed, dt_s))
    }

    /// Total wind force (ENU, N) on the body at time `t_s`.
    #[inline]
    pub fn force_at(&self, t_s: f64, gusts: Option<&mut GustState>) -> Vector3<f64> {
        let mut f = self.constant_force;
        if let Some(g) = &self.gust
            && t_s >= g.start_s
            && t_s < g.end_s
        {
            f += g.force_enu;
        }
        if let (Some(cfg), Some(state)) = (&self.random, gusts) {
            while t_s >= state.next.end_s {
                let start = state.next.end_s + uniform(&mut state.rng, cfg.gap_s);
                state.next = GustState::draw(&mut state.rng, cfg, start);
            }
            let g = &state.next;
            if t_s >= g.start_s {
                let scale = match cfg.shape {
                    GustShape::Step => 1.0,
                    GustShape::OneMinusCosine => {
                        let phase = (t_s - g.start_s) / (g.end_s - g.start_s);
                        0.5 * (1.0 - (2.0 * std::f64::consts::PI * phase).cos())
                    }
                };
                f += g.force_enu * scale;
            }
        }
        f
    }

    /// Where the wind forces act, body FLU, m.
    pub fn force_offset_flu(&self) -> &Vector3<f64> {
        &self.offset_flu
    }

    /// A fresh random-gust state for an episode starting at `t0_s`, or None without random gusts.
    pub fn gust_state(&self, seed: u64, t0_s: f64) -> Option<GustState> {
        self.random.as_ref().map(|c| GustState::new(c, seed, t0_s))
    }
}

/// The wind at a fixed point over time, as a simulation of the same model and seed would apply it
/// there: the mean wind plus the turbulence (velocity) and the constant force plus the gusts (force),
/// sampled and advanced every `dt_s` (the physics step). For plots and checks of a scenario's wind
/// without a vehicle moving through it.
#[derive(Debug, Clone)]
pub struct WindProbe<'a> {
    model: &'a WindModel,
    gusts: Option<GustState>,
    turbulence: Option<DrydenState>,
    dt_s: f64,
    t_s: f64,
}

impl<'a> WindProbe<'a> {
    /// A probe of `model` for an episode seeded with `seed`, from time 0, in steps of `dt_s`.
    pub fn new(model: &'a WindModel, seed: u64, dt_s: f64) -> Self {
        Self {
            model,
            gusts: model.gust_state(seed, 0.0),
            turbulence: model.turbulence_state(seed, dt_s),
            dt_s,
            t_s: 0.0,
        }
    }

    /// `(time s, wind velocity ENU m/s, wind force ENU N)` at `p_enu` now, then one step on.
    pub fn sample(&mut self, p_enu: &Vector3<f64>) -> (f64, Vector3<f64>, Vector3<f64>) {
        let mut v = self.model.velocity_at(p_enu);
        if let Some(t) = &mut self.turbulence {
            v += t.velocity_enu();
            t.advance();
        }
        let f = self.model.force_at(self.t_s, self.gusts.as_mut());
        let out = (self.t_s, v, f);
        self.t_s += self.dt_s;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_gust_acts_only_in_its_window() {
        let cfg = WindConfig {
            gust: Some(GustConfig::default()),
            ..Default::default()
        };
        let m = WindModel::new(&cfg).unwrap();
        let expect = Vector3::new(1.0, 1.0, 0.0).normalize() * 5.0;
        assert_eq!(m.force_at(39.99, None), Vector3::zeros());
        assert!((m.force_at(40.0, None) - expect).norm() < 1e-12);
        assert!((m.force_at(41.99, None) - expect).norm() < 1e-12);
        assert_eq!(m.force_at(42.0, None), Vector3::zeros());
    }

    #[test]
    fn constant_wind_is_normalised_outside_value_is_not() {
        let cfg = WindConfig {
            wind_speed_mean_m_s: 2.0,
            wind_direction: [1.0, 1.0, 0.0],
            ..Default::default()
        };
        let m = WindModel::new(&cfg).unwrap();
        let v = m.velocity_at(&Vector3::zeros());
        assert!((v.norm() - 2.0).abs() < 1e-12);
        let with_field = WindModel::with_field(&cfg, Some(Arc::new(WindField::hemicyl()))).unwrap();
        // Far outside the grid: mean * direction, not normalised.
        let v = with_field.velocity_at(&Vector3::new(1e5, 0.0, 10.0));
        assert_eq!(v, Vector3::new(2.0, 2.0, 0.0));
    }

    #[test]
    fn random_gusts_respect_ranges_and_replay_with_seed() {
        let rg = RandomGustConfig::default();
        let cfg = WindConfig {
            random_gusts: Some(rg.clone()),
            ..Default::default()
        };
        let m = WindModel::new(&cfg).unwrap();
        let sample = |seed| {
            let mut st = m.gust_state(seed, 0.0).unwrap();
            let mut forces = Vec::new();
            let mut gusts = Vec::new();
            for k in 0..20_000 {
                let t = k as f64 * 0.01;
                forces.push(m.force_at(t, Some(&mut st)));
                if gusts.last() != Some(st.current()) {
                    gusts.push(*st.current());
                }
            }
            (forces, gusts)
        };
        let (fa, ga) = sample(7);
        let (fb, _) = sample(7);
        let (fc, _) = sample(8);
        assert_eq!(fa, fb);
        assert_ne!(fa, fc);
        assert!(ga.len() > 5, "200 s hold many gusts");
        assert!(ga[0].start_s >= rg.first_start_s[0] && ga[0].start_s <= rg.first_start_s[1]);
        for w in ga.windows(2) {
            let gap = w[1].start_s - w[0].end_s;
            assert!(gap >= rg.gap_s[0] - 1e-9 && gap <= rg.gap_s[1] + 1e-9);
        }
        for g in &ga {
            let d = g.end_s - g.start_s;
            assert!(d >= rg.duration_s[0] && d <= rg.duration_s[1]);
            let f = g.force_enu.norm();
            assert!(f >= rg.force_n[0] - 1e-9 && f <= rg.force_n[1] + 1e-9);
            assert_eq!(g.force_enu.z, 0.0, "horizontal");
        }
        // Force is zero between gusts and equal to the gust's force inside.
        let t_mid = 0.5 * (ga[1].start_s + ga[1].end_s);
        let k = (t_mid / 0.01).round() as usize;
        assert!((fa[k] - ga[1].force_enu).norm() < 1e-12);
        let t_gap = 0.5 * (ga[1].end_s + ga[2].start_s);
        let k = (t_gap / 0.01).round() as usize;
        assert_eq!(fa[k], Vector3::zeros());
    }

    #[test]
    fn a_long_3d_schedule_has_the_configured_statistics() {
        // 3-D gusts, elevation uniform in [-30, 60] degrees: over 20,000 s, the share of time in a
        // gust, the mean force magnitude and the mean vertical share match the ranges' expectations.
        let rg = RandomGustConfig {
            first_start_s: [0.0, 1.0],
            gap_s: [1.0, 3.0],
            duration_s: [0.5, 1.5],
            force_n: [2.0, 4.0],
            azimuth_deg: [0.0, 360.0],
            elevation_deg: Some([-30.0, 60.0]),
            shape: GustShape::Step,
        };
        let cfg = WindConfig {
            random_gusts: Some(rg),
            ..Default::default()
        };
        let m = WindModel::new(&cfg).unwrap();
        let mut st = m.gust_state(5, 0.0).unwrap();
        let (dt, n) = (0.01, 2_000_000);
        let (mut on, mut sum_f, mut sum_z, mut sum_h) = (0usize, 0.0, 0.0, 0.0);
        for k in 0..n {
            let f = m.force_at(k as f64 * dt, Some(&mut st));
            if f.norm() > 0.0 {
                on += 1;
                sum_f += f.norm();
                sum_z += f.z / f.norm();
                sum_h += f.x / f.norm();
            }
        }
        let duty = on as f64 / n as f64;
        assert!((duty - 1.0 / 3.0).abs() < 0.01, "duty {duty}"); // E[d] / (E[d] + E[gap]) = 1 / 3
        let mean_f = sum_f / on as f64;
        assert!((mean_f - 3.0).abs() < 0.03, "mean force {mean_f}");
        // E[sin(e)] for e uniform in [-30, 60] deg: (cos(-30) - cos(60)) / (90 deg in rad).
        let want_z = ((-30f64).to_radians().cos() - 60f64.to_radians().cos()) / 90f64.to_radians();
        let mean_z = sum_z / on as f64;
        assert!(
            (mean_z - want_z).abs() < 0.02,
            "vertical share {mean_z} vs {want_z}"
        );
        assert!((sum_h / on as f64).abs() < 0.03, "no preferred azimuth");
    }

    #[test]
    fn turbulence_is_in_the_config_and_validated() {
        let cfg = WindConfig {
            dryden: Some(DrydenConfig {
                airspeed_m_s: 0.0,
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = WindModel::new(&cfg).unwrap_err().to_string();
        assert!(e.contains("wind.dryden.airspeed_m_s"), "{e}");
        let cfg = WindConfig {
            random_gusts: Some(RandomGustConfig {
                elevation_deg: Some([-100.0, 0.0]),
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = WindModel::new(&cfg).unwrap_err().to_string();
        assert!(e.contains("elevation_deg"), "{e}");
        assert!(!cfg.is_calm() && cfg.calm().is_calm());
    }

    #[test]
    fn a_probe_replays_with_its_seed_and_sees_every_source() {
        let cfg = WindConfig {
            wind_speed_mean_m_s: 2.0,
            random_gusts: Some(RandomGustConfig {
                first_start_s: [0.0, 0.0],
                ..Default::default()
            }),
            dryden: Some(DrydenConfig::default()),
            ..Default::default()
        };
        let m = WindModel::new(&cfg).unwrap();
        let run = |seed| {
            let mut p = WindProbe::new(&m, seed, 0.005);
            (0..2000)
                .map(|_| p.sample(&Vector3::zeros()))
                .collect::<Vec<_>>()
        };
        let (a, b) = (run(1), run(1));
        assert_eq!(a, b);
        assert_ne!(a, run(2));
        assert!((a[1].0 - 0.005).abs() < 1e-15);
        // The mean wind is 2 m/s along x; the turbulence moves it; the first gust starts at 0.
        let mean_x = a.iter().map(|s| s.1.x).sum::<f64>() / a.len() as f64;
        assert!(a.iter().any(|s| (s.1.x - 2.0).abs() > 0.05), "turbulence");
        assert!((mean_x - 2.0).abs() < 1.5, "{mean_x}");
        assert!(a[0].2.norm() > 0.0, "the gust");
    }

    #[test]
    fn bad_ranges_are_named() {
        let cfg = WindConfig {
            random_gusts: Some(RandomGustConfig {
                force_n: [3.0, 1.0],
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = WindModel::new(&cfg).unwrap_err().to_string();
        assert!(e.contains("wind.random_gusts.force_n"), "{e}");
        let cfg = WindConfig {
            gust: Some(GustConfig {
                direction: [0.0; 3],
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = WindModel::new(&cfg).unwrap_err().to_string();
        assert!(e.contains("wind.gust.direction"), "{e}");
    }
}
