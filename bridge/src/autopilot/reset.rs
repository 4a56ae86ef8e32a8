//! The simulation reset (MAV_CMD_USER_1): see docs/vehicle.md.

use std::sync::Arc;

use gustpilot_sim::{InitialState, RotorStart, Sim, SimModel, WindField};
use mavlink::dialects::common::MavSeverity;
use nalgebra::Vector3;

use super::Autopilot;
use crate::commander::ENVELOPE_RADIUS_M;
use crate::link::Out;
use crate::link::setpoint::yaw_ned_to_enu;

/// Why a simulation reset (MAV_CMD_USER_1) was refused (the STATUSTEXT says "Simulation reset
/// refused: " and this).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ResetRefused {
    /// A parameter is infinite.
    #[error("param{param} is infinite")]
    Infinite {
        /// 1-based.
        param: usize,
    },
    /// The position is outside the flight envelope.
    #[error("position ({n:.0}, {e:.0}, {d:.0}) m is {max_m:.0} m or more from home")]
    TooFar {
        /// North, m.
        n: f64,
        /// East, m.
        e: f64,
        /// Down, m.
        d: f64,
        /// The limit, m.
        max_m: f64,
    },
    /// The position is below the ground.
    #[error("down = {d} m is below the ground")]
    BelowGround {
        /// Down, m.
        d: f64,
    },
    /// The seed is no whole number in [0, 2^24).
    #[error("seed {seed} is not a whole number in [0, 2^24)")]
    BadSeed {
        /// param5.
        seed: f32,
    },
}

/// Whether USER_1's parameters make a reset: each one NaN (the default) or finite, the position
/// inside the flight envelope ([`ENVELOPE_RADIUS_M`]) and not below the ground, the seed a whole
/// number below 2^24.
pub(super) fn check_reset(p: &[f32; 7]) -> Result<(), ResetRefused> {
    for (i, v) in p.iter().take(5).enumerate() {
        if v.is_infinite() {
            return Err(ResetRefused::Infinite { param: i + 1 });
        }
    }
    let or0 = |v: f32| if v.is_nan() { 0.0 } else { f64::from(v) };
    let (n, e, d) = (or0(p[0]), or0(p[1]), or0(p[2]));
    if (n * n + e * e + d * d).sqrt() >= ENVELOPE_RADIUS_M {
        return Err(ResetRefused::TooFar {
            n,
            e,
            d,
            max_m: ENVELOPE_RADIUS_M,
        });
    }
    if d > 0.0 {
        return Err(ResetRefused::BelowGround { d });
    }
    let seed = p[4];
    let whole_below_2_24 = (0.0..16_777_216.0).contains(&seed) && seed.fract() == 0.0;
    if !seed.is_nan() && !whole_below_2_24 {
        return Err(ResetRefused::BadSeed { seed });
    }
    Ok(())
}

impl Autopilot {
    /// The simulation reset (MAV_CMD_USER_1), its parameters checked: see docs/vehicle.md.
    pub(super) fn reset(&mut self, p: [f32; 7], out: &mut Vec<Out>) {
        let or = |v: f32, d: f64| if v.is_finite() { f64::from(v) } else { d };
        let default_down = -self.start_altitude_m.max(3.0);
        let ned = Vector3::new(or(p[0], 0.0), or(p[1], 0.0), or(p[2], default_down));
        let yaw_ned = or(p[3], 0.0);
        self.seed = if p[4].is_finite() && p[4] >= 0.0 {
            p[4] as u64
        } else {
            self.seed.wrapping_add(1)
        };
        // Sim time of the episode that ends: telemetry time runs on across resets.
        let elapsed = self.sim.state().time_s;
        if !self.apply_wind_params(out) {
            return;
        }
        let enu = self.frame.position_enu(&ned);
        let init = InitialState {
            position_enu: enu.into(),
            yaw_rad: yaw_ned_to_enu(yaw_ned),
            velocity_enu: [0.0; 3],
            rotors: if self.commander.armed() {
                RotorStart::Hover
            } else {
                RotorStart::Stopped
            },
        };
        self.time_offset_s += elapsed;
        // The offboard timer needs no adjustment: time_s() runs on across resets.
        if let Err(e) = self.sim.reset(&init, self.seed) {
            tracing::warn!("simulation reset refused by the simulator: {e}");
            return;
        }
        self.commander.reset(self.sim.state().on_ground);
        self.batteries.reset();
        self.prev_vel = Vector3::zeros();
        self.accel_enu = Vector3::zeros();
        self.navigator
            .on_reset(self.sim.state(), self.commander.mode(), &self.mission);
        self.pos_ctl.reset();
    }

    /// Wind and gust parameters take effect at a reset: a new model when they changed. False when
    /// the new model could not start (the reset stops there).
    fn apply_wind_params(&mut self, out: &mut Vec<Out>) -> bool {
        let mut cfg = self.sim_config.clone();
        self.params.apply_wind(&mut cfg.wind);
        if cfg.wind == self.sim_config.wind {
            return true;
        }
        let field = if cfg.wind.field.is_some() {
            self.field
                .clone()
                .or_else(|| Some(Arc::new(WindField::hemicyl())))
        } else {
            None
        };
        match SimModel::with_field(&cfg, field) {
            Ok(model) => {
                self.sim = match Sim::new(Arc::new(model), &InitialState::default(), self.seed) {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::warn!("simulation reset: the new model failed: {e}");
                        return false;
                    }
                };
                self.sim_config = cfg;
            }
            Err(e) => self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Wind parameters rejected: {e}"),
                out,
            ),
        }
        true
    }
}
