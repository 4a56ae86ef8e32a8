//! The commander, as PX4 splits it: the vehicle's state machine. Arming and its checks, disarming,
//! mode changes (DO_SET_MODE and what each mode needs), the offboard-loss and manual-loss
//! failsafes, the flight envelope, and the land detector's auto-disarm (`land_detector`). It holds
//! the inputs these decisions rest on: when the last offboard setpoint arrived (the setpoints
//! themselves are stored by the modules that fly them) and the manual input, with the time it came.
//! Its failure injector (`failure_injector`, PX4's FailureInjector) decodes MAV_CMD_INJECT_FAILURE.
//!
//! No vehicle, no clock and no sockets: the caller ([`crate::autopilot::Autopilot`]) tells it the
//! sim time and whether the vehicle is on the ground, and carries out what it decides (the
//! navigator's part of a mode change, the STATUSTEXTs it returns), so every rule is unit-tested
//! here on plain values.

use mavlink::dialects::common::{MavModeFlag, MavResult, MavSeverity};

use crate::link::setpoint::ManualInput;
use crate::mode::FlightMode;

pub mod failure_injector;
mod land_detector;

/// Manual input older than this is lost (PX4's COM_RC_LOSS_T default), s.
pub const MANUAL_LOSS_S: f64 = 0.5;
/// A vehicle armed on the ground that never takes off disarms after this long in Hold, Position,
/// Altitude or Land, s (PX4's COM_DISARM_PRFLT default).
pub const PREFLIGHT_DISARM_S: f64 = 10.0;
/// ARM_DISARM's param2 that forces arming or disarming (PX4's magic number).
pub const FORCE_MAGIC: f32 = 21196.0;
/// The flight envelope's radius about the local origin, m: an armed vehicle farther out is
/// terminated, and a reset or reposition target must lie closer.
pub const ENVELOPE_RADIUS_M: f64 = 5000.0;
/// GF_ACTION 0: no geofence action (and no pre-arm check).
pub const GF_ACTION_NONE: i32 = 0;
/// GF_ACTION's default, as PX4: 2, hold position.
pub const GF_ACTION_DEFAULT: i32 = 2;

/// Why an armed vehicle at `distance_m` from the local origin, with its body z axis at `tilt_cos`
/// (the cosine of the tilt), is outside the flight envelope, if it is: then the motors stop.
pub fn envelope_exceeded(tilt_cos: f64, distance_m: f64) -> Option<&'static str> {
    if distance_m > ENVELOPE_RADIUS_M {
        Some("more than 5 km from home")
    } else if tilt_cos < 0.0 {
        Some("attitude beyond 90 deg")
    } else {
        None
    }
}

/// A refused command: the COMMAND_ACK result and the STATUSTEXT that explains it (if any).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refusal {
    /// The COMMAND_ACK result.
    pub result: MavResult,
    /// The STATUSTEXT to send, with its severity.
    pub text: Option<(MavSeverity, &'static str)>,
}

impl Refusal {
    fn denied(severity: MavSeverity, text: &'static str) -> Self {
        Self {
            result: MavResult::MAV_RESULT_DENIED,
            text: Some((severity, text)),
        }
    }

    fn silent(result: MavResult) -> Self {
        Self { result, text: None }
    }
}

/// What an accepted ARM_DISARM changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmChange {
    /// Nothing: the vehicle already was in the state asked for.
    Unchanged,
    /// Armed now (the caller sends "Armed by external command" and sets home and hold).
    Armed,
    /// Disarmed now (the caller sends "Disarmed by external command").
    Disarmed,
}

/// What an accepted DO_SET_MODE asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeChange {
    /// Switch to this mode (the failsafe flag is already cleared).
    Switch(FlightMode),
    /// Accepted, but it changes nothing (a base mode PX4 does not map to a mode).
    Unchanged,
}

/// A failsafe that fired: the mode to switch to, whether to disarm after switching, and the
/// STATUSTEXT (severity CRITICAL).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Failsafe {
    /// The mode the vehicle switches to.
    pub mode: FlightMode,
    /// Disarm after the switch (COM_OBL_RC_ACT 6 and 7).
    pub disarm: bool,
    /// What the vehicle says.
    pub text: &'static str,
}

/// The commander's limits, read from parameters by the caller at each decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// COM_OF_LOSS_T: an offboard stream older than this is lost, s.
    pub offboard_loss_s: f64,
    /// COM_OBL_RC_ACT: what the offboard-loss failsafe does (0/1/2/5 Hold, 3 RTL, 4 Land, 6/7 disarm).
    pub offboard_loss_action: i32,
    /// COM_DISARM_LAND: auto-disarm this long after touchdown, s.
    pub disarm_land_s: f64,
    /// NAV_RCL_ACT: what the manual-control-loss failsafe does (0/1 Hold, 2 RTL, 3 Land, 5/6 disarm).
    pub rc_loss_action: i32,
    /// GF_ACTION: what a geofence breach does (0 none, 1 warning, 2 Hold, 3 RTL, 4 terminate, 5 Land).
    pub geofence_action: i32,
    /// COM_DL_LOSS_T: no ground-station HEARTBEAT for this long is a lost data link, s.
    pub datalink_loss_s: f64,
    /// NAV_DLL_ACT: what the data-link-loss failsafe does (0 nothing, 1 Hold, 2 RTL, 3 Land, 5/6 disarm).
    pub datalink_loss_action: i32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            offboard_loss_s: 1.0,
            offboard_loss_action: 0,
            disarm_land_s: 2.0,
            rc_loss_action: 2,
            geofence_action: GF_ACTION_DEFAULT,
            datalink_loss_s: 10.0,
            datalink_loss_action: 0,
        }
    }
}

/// The commander: arming state, flight mode, failsafe and crash flags, and the inputs they rest on.
#[derive(Debug, Clone)]
pub struct Commander {
    mode: FlightMode,
    armed: bool,
    failsafe: bool,
    crashed: bool,
    /// When the last offboard setpoint (attitude or position) arrived, sim time.
    last_setpoint_s: Option<f64>,
    /// The last manual input (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE) and when it came (sim time).
    manual: Option<(ManualInput, f64)>,
    /// Land detector: the vehicle was in the air since it was armed (or reset).
    was_airborne: bool,
    /// Land detector: since when the armed vehicle is on the ground.
    landed_since_s: Option<f64>,
    armed_since_s: f64,
    /// The vehicle is outside the geofence (the last check's result).
    geofence_breached: bool,
    /// When the last ground-station HEARTBEAT (MAV_TYPE_GCS) arrived, sim time.
    gcs_heartbeat_s: Option<f64>,
    /// The data-link-loss failsafe fired and no ground-station HEARTBEAT came since.
    datalink_lost: bool,
    /// OFFBOARD is flown by the onboard position controller (a position or velocity setpoint is
    /// the newest), so the land detector disarms after a touchdown as in the other modes.
    offboard_position: bool,
}

impl Default for Commander {
    fn default() -> Self {
        Self::new()
    }
}

impl Commander {
    /// Disarmed, in Hold (PX4 SITL's start: AUTO.LOITER), no inputs yet.
    pub fn new() -> Self {
        Self {
            mode: FlightMode::Hold,
            armed: false,
            failsafe: false,
            crashed: false,
            last_setpoint_s: None,
            manual: None,
            was_airborne: false,
            landed_since_s: None,
            armed_since_s: 0.0,
            geofence_breached: false,
            gcs_heartbeat_s: None,
            datalink_lost: false,
            offboard_position: false,
        }
    }

    /// Whether OFFBOARD is flown by the onboard position controller (position or velocity
    /// setpoints) rather than by attitude setpoints (the land detector's concern).
    pub fn set_offboard_position(&mut self, position: bool) {
        self.offboard_position = position;
    }

    /// A ground station's HEARTBEAT arrived (the data link is there).
    pub fn gcs_heartbeat(&mut self, now_s: f64) {
        self.gcs_heartbeat_s = Some(now_s);
        self.datalink_lost = false;
    }

    /// The flight mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Whether a failsafe fired (cleared by the next commanded mode change or a reset).
    pub fn failsafe(&self) -> bool {
        self.failsafe
    }

    /// Whether a crash or a flight termination happened (cleared by a reset).
    pub fn crashed(&self) -> bool {
        self.crashed
    }

    /// Sets the mode. The mode's entry (hold point, mission progress) is the navigator's: the
    /// caller does both.
    pub fn set_mode(&mut self, mode: FlightMode) {
        self.mode = mode;
    }

    /// Clears the failsafe flag (a commanded takeoff, reposition or mode change).
    pub fn clear_failsafe(&mut self) {
        self.failsafe = false;
    }

    /// A crash or a flight termination: arming is refused until a reset. (The caller disarms.)
    pub fn set_crashed(&mut self) {
        self.crashed = true;
    }

    /// A valid offboard setpoint (SET_ATTITUDE_TARGET or SET_POSITION_TARGET_LOCAL_NED) arrived at
    /// `now_s`: proof of life of the offboard stream.
    pub fn offboard_setpoint(&mut self, now_s: f64) {
        self.last_setpoint_s = Some(now_s);
    }

    /// Manual input arrived at `now_s`.
    pub fn manual_input(&mut self, m: ManualInput, now_s: f64) {
        self.manual = Some((m, now_s));
    }

    /// An offboard setpoint arrived within `loss_s` (COM_OF_LOSS_T) of `now_s`.
    pub fn offboard_alive(&self, now_s: f64, loss_s: f64) -> bool {
        self.last_setpoint_s
            .is_some_and(|t| now_s - t <= loss_s + 1e-9)
    }

    /// The manual input, if it arrived within COM_RC_LOSS_T ([`MANUAL_LOSS_S`]) of `now_s`.
    pub fn live_manual(&self, now_s: f64) -> Option<ManualInput> {
        self.manual
            .filter(|(_, t)| now_s - t <= MANUAL_LOSS_S + 1e-9)
            .map(|(m, _)| m)
    }

    /// ARM_DISARM (param1 1 arm, 0 disarm; param2 = 21196 forces). Arming is refused after a
    /// crash and in OFFBOARD without a live setpoint stream; disarming is refused in the air.
    pub fn arm_disarm(
        &mut self,
        param1: f32,
        param2: f32,
        now_s: f64,
        on_ground: bool,
        limits: &Limits,
    ) -> Result<ArmChange, Refusal> {
        let force = (param2 - FORCE_MAGIC).abs() < 0.5;
        if param1 == 1.0 {
            self.arm(force, now_s, on_ground, limits)
        } else if param1 == 0.0 {
            self.disarm_request(force, on_ground)
        } else {
            Err(Refusal::silent(MavResult::MAV_RESULT_DENIED))
        }
    }

    fn arm(
        &mut self,
        force: bool,
        now_s: f64,
        on_ground: bool,
        limits: &Limits,
    ) -> Result<ArmChange, Refusal> {
        if self.armed {
            return Ok(ArmChange::Unchanged);
        }
        if !force {
            self.prearm_check(now_s, limits)?;
        }
        self.armed = true;
        self.armed_since_s = now_s;
        self.was_airborne = !on_ground;
        self.landed_since_s = None;
        Ok(ArmChange::Armed)
    }

    /// The pre-arm checks of the current mode (PX4's `HealthAndArmingChecks`, whose result for the
    /// current mode is SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK health bit): refused after a crash
    /// or flight termination, in OFFBOARD without a live setpoint stream, and outside the geofence
    /// while GF_ACTION is not 0. The refusal is what an ARM_DISARM without force gets.
    pub fn prearm_check(&self, now_s: f64, limits: &Limits) -> Result<(), Refusal> {
        if self.crashed {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Arming denied: crash detected, reset the simulation",
            ));
        }
        if self.mode == FlightMode::Offboard && !self.offboard_alive(now_s, limits.offboard_loss_s)
        {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Arming denied: no offboard setpoints",
            ));
        }
        if self.geofence_breached && limits.geofence_action != GF_ACTION_NONE {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Arming denied: vehicle outside geofence",
            ));
        }
        Ok(())
    }

    fn disarm_request(&mut self, force: bool, on_ground: bool) -> Result<ArmChange, Refusal> {
        if !self.armed {
            return Ok(ArmChange::Unchanged);
        }
        if !force && !on_ground {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Disarming denied: not landed",
            ));
        }
        self.armed = false;
        Ok(ArmChange::Disarmed)
    }

    /// Disarms whatever the state (crash, flight termination, auto-disarm, failsafe); returns
    /// whether it was armed.
    pub fn disarm(&mut self) -> bool {
        std::mem::replace(&mut self.armed, false)
    }

    /// DO_SET_MODE (param1 base mode, param2 / param3 PX4's main / sub mode when base bit 0 is set).
    /// Base mode only, as PX4: AUTO -> Mission; MANUAL_INPUT with GUIDED -> Position, with
    /// STABILIZE -> Stabilized, alone -> Manual; other base modes are accepted and change nothing.
    /// Refused: Manual and Stabilized without live manual input (DENIED), modes the vehicle does
    /// not fly (DENIED), OFFBOARD without a live setpoint stream (TEMPORARILY_REJECTED). An accepted
    /// switch clears the failsafe flag.
    pub fn set_mode_command(
        &mut self,
        p: [f32; 3],
        now_s: f64,
        limits: &Limits,
    ) -> Result<ModeChange, Refusal> {
        if !p[0].is_finite() || !(0.0..=255.0).contains(&p[0]) {
            return Err(Refusal::silent(MavResult::MAV_RESULT_DENIED));
        }
        let base = p[0] as u32;
        let mode = if base & 1 == 0 {
            let f = MavModeFlag::from_bits_truncate(base as u8);
            if f.contains(MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED) {
                Some(FlightMode::Mission)
            } else if f.contains(MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED) {
                Some(if f.contains(MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED) {
                    FlightMode::Position
                } else if f.contains(MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED) {
                    FlightMode::Stabilized
                } else {
                    FlightMode::Manual
                })
            } else {
                return Ok(ModeChange::Unchanged);
            }
        } else {
            // Saturating casts: anything out of range is no mode.
            FlightMode::decode(p[1] as u8, p[2] as u8)
        };
        if matches!(mode, Some(FlightMode::Manual | FlightMode::Stabilized))
            && self.live_manual(now_s).is_none()
        {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Mode not available: no manual control input",
            ));
        }
        let Some(mode) = mode else {
            return Err(Refusal::denied(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode not available on this vehicle (no RC)",
            ));
        };
        if mode == FlightMode::Offboard && !self.offboard_alive(now_s, limits.offboard_loss_s) {
            return Err(Refusal {
                result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                text: Some((
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Switching to Offboard is currently not available: no setpoints",
                )),
            });
        }
        self.failsafe = false;
        Ok(ModeChange::Switch(mode))
    }

    /// The failsafe checks of an armed vehicle, once per controller tick: in OFFBOARD, a setpoint
    /// stream older than COM_OF_LOSS_T triggers COM_OBL_RC_ACT; in the modes flown by the sticks
    /// (MANUAL, STABILIZED, POSCTL, ALTCTL), manual input that came and is now older than
    /// COM_RC_LOSS_T triggers NAV_RCL_ACT, as PX4's RC-loss failsafe (POSCTL and ALTCTL without any
    /// input ever hold). Sets the failsafe flag when one fires; the caller switches modes (and
    /// disarms) as the returned [`Failsafe`] says.
    pub fn check_failsafes(&mut self, now_s: f64, limits: &Limits) -> Option<Failsafe> {
        if !self.armed {
            return None;
        }
        // The data link: a ground station's HEARTBEAT that came and is now older than
        // COM_DL_LOSS_T fires NAV_DLL_ACT once per loss, in any mode (PX4's data-link-loss failsafe).
        if limits.datalink_loss_action != 0
            && !self.datalink_lost
            && self
                .gcs_heartbeat_s
                .is_some_and(|t| now_s - t > limits.datalink_loss_s)
        {
            self.datalink_lost = true;
            self.failsafe = true;
            return Some(
                self.on_ground_disarms(datalink_loss_failsafe(limits.datalink_loss_action)),
            );
        }
        let fs = match self.mode {
            FlightMode::Offboard if !self.offboard_alive(now_s, limits.offboard_loss_s) => {
                offboard_loss_failsafe(limits.offboard_loss_action)
            }
            FlightMode::Manual | FlightMode::Stabilized if self.live_manual(now_s).is_none() => {
                rc_loss_failsafe(limits.rc_loss_action)
            }
            FlightMode::Position | FlightMode::Altitude
                if self.manual.is_some() && self.live_manual(now_s).is_none() =>
            {
                rc_loss_failsafe(limits.rc_loss_action)
            }
            _ => return None,
        };
        self.failsafe = true;
        Some(self.on_ground_disarms(fs))
    }

    /// A failsafe that fires on the ground after a flight (touched down, not yet disarmed) disarms
    /// there instead of flying a Return, a Land or a Hold from the ground, as PX4 does.
    fn on_ground_disarms(&self, fs: Failsafe) -> Failsafe {
        if self.was_airborne && self.landed_since_s.is_some() {
            Failsafe {
                mode: FlightMode::Hold,
                disarm: true,
                text: "Failsafe activated on the ground: disarming",
            }
        } else {
            fs
        }
    }

    /// Whether the last geofence check found the vehicle outside the fence.
    pub fn geofence_breached(&self) -> bool {
        self.geofence_breached
    }

    /// The geofence check's result (`breached`: outside the fence), once per controller tick. A
    /// breach that begins while armed fires GF_ACTION once (a vehicle that stays outside, or whose
    /// pilot takes over, is not pushed again until it has been back inside); the failsafe flag is
    /// set unless the action is none or a warning. Outside the fence arming is refused
    /// ([`Commander::prearm_check`]) unless GF_ACTION is 0.
    pub fn geofence_check(&mut self, breached: bool, limits: &Limits) -> Option<GeofenceAction> {
        let began = breached && !self.geofence_breached;
        self.geofence_breached = breached;
        if !(began && self.armed) {
            return None;
        }
        let action = geofence_action(limits.geofence_action)?;
        if !matches!(action, GeofenceAction::Warn(_)) {
            self.failsafe = true;
        }
        Some(action)
    }

    /// A simulation reset: crash and failsafe flags cleared, the land detector restarted (arming,
    /// mode and the offboard stream timer are kept).
    pub fn reset(&mut self, on_ground: bool) {
        self.crashed = false;
        self.failsafe = false;
        self.was_airborne = !on_ground;
        self.landed_since_s = None;
    }
}

/// What a geofence breach does (GF_ACTION).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeofenceAction {
    /// GF_ACTION 1: a warning only.
    Warn(&'static str),
    /// GF_ACTION 2, 3, 5: switch to Hold, RTL or Land.
    Failsafe(Failsafe),
    /// GF_ACTION 4: flight termination (motors stopped, as DO_FLIGHTTERMINATION; the caller stops
    /// them and disarms).
    Terminate(&'static str),
}

/// GF_ACTION as PX4 has it: 0 none, 1 warning, 2 Hold, 3 RTL, 4 terminate, 5 Land; other values
/// (the parameter's range refuses them) hold, as 2.
pub fn geofence_action(action: i32) -> Option<GeofenceAction> {
    let failsafe = |mode, text| {
        GeofenceAction::Failsafe(Failsafe {
            mode,
            disarm: false,
            text,
        })
    };
    Some(match action {
        GF_ACTION_NONE => return None,
        1 => GeofenceAction::Warn("Geofence violated"),
        3 => failsafe(FlightMode::Rtl, "Geofence breached, returning"),
        4 => GeofenceAction::Terminate("Geofence breached, flight termination"),
        5 => failsafe(FlightMode::Land, "Geofence breached, landing"),
        _ => failsafe(FlightMode::Hold, "Geofence breached, holding position"),
    })
}

/// NAV_DLL_ACT: 1 Hold, 2 RTL, 3 Land, 5 / 6 disarm (in Hold; PX4's terminate and lockdown).
pub fn datalink_loss_failsafe(action: i32) -> Failsafe {
    let (mode, disarm, text) = match action {
        2 => (
            FlightMode::Rtl,
            false,
            "Failsafe activated: no connection to the ground station, returning",
        ),
        3 => (
            FlightMode::Land,
            false,
            "Failsafe activated: no connection to the ground station, landing",
        ),
        5 | 6 => (
            FlightMode::Hold,
            true,
            "Failsafe activated: no connection to the ground station, disarming",
        ),
        _ => (
            FlightMode::Hold,
            false,
            "Failsafe activated: no connection to the ground station, holding position",
        ),
    };
    Failsafe { mode, disarm, text }
}

/// NAV_RCL_ACT: 2 RTL, 3 Land, 5 / 6 disarm (in Hold; PX4's terminate and lockdown), anything else
/// Hold.
pub fn rc_loss_failsafe(action: i32) -> Failsafe {
    let (mode, disarm, text) = match action {
        2 => (
            FlightMode::Rtl,
            false,
            "Failsafe activated: manual control lost, returning",
        ),
        3 => (
            FlightMode::Land,
            false,
            "Failsafe activated: manual control lost, landing",
        ),
        5 | 6 => (
            FlightMode::Hold,
            true,
            "Failsafe activated: manual control lost, disarming",
        ),
        _ => (
            FlightMode::Hold,
            false,
            "Failsafe activated: manual control lost, holding position",
        ),
    };
    Failsafe { mode, disarm, text }
}

/// COM_OBL_RC_ACT: 3 RTL, 4 Land, 6 / 7 disarm (in Hold), anything else Hold.
pub fn offboard_loss_failsafe(action: i32) -> Failsafe {
    let (mode, disarm, text) = match action {
        3 => (
            FlightMode::Rtl,
            false,
            "Failsafe activated: offboard signal lost, returning",
        ),
        4 => (
            FlightMode::Land,
            false,
            "Failsafe activated: offboard signal lost, landing",
        ),
        6 | 7 => (
            FlightMode::Hold,
            true,
            "Failsafe activated: offboard signal lost, disarming",
        ),
        _ => (
            FlightMode::Hold,
            false,
            "Failsafe activated: offboard signal lost, holding position",
        ),
    };
    Failsafe { mode, disarm, text }
}

#[cfg(test)]
mod tests {
    use super::*;
    use MavResult::*;

    const L: Limits = Limits {
        offboard_loss_s: 1.0,
        offboard_loss_action: 0,
        disarm_land_s: 2.0,
        rc_loss_action: 1,
        geofence_action: GF_ACTION_DEFAULT,
        datalink_loss_s: 10.0,
        datalink_loss_action: 0,
    };
    /// DO_SET_MODE's param1 with the custom-mode bit.
    const CUSTOM: f32 = 1.0;

    fn sticks() -> ManualInput {
        ManualInput {
            pitch: 0.0,
            roll: 0.0,
            throttle: 0.5,
            yaw: 0.0,
        }
    }

    fn mode_cmd(m: FlightMode) -> [f32; 3] {
        let (main, sub) = m.encode();
        [CUSTOM, f32::from(main), f32::from(sub)]
    }

    /// Switches `c` to `m` as the autopilot would, asserting it is accepted.
    fn switch(c: &mut Commander, m: FlightMode, now: f64) {
        assert_eq!(
            c.set_mode_command(mode_cmd(m), now, &L),
            Ok(ModeChange::Switch(m))
        );
        c.set_mode(m);
    }

    fn arm(c: &mut Commander, now: f64, on_ground: bool) -> Result<ArmChange, Refusal> {
        c.arm_disarm(1.0, 0.0, now, on_ground, &L)
    }

    #[test]
    fn a_lost_ground_station_fires_nav_dll_act_once_per_loss() {
        let rtl = Limits {
            datalink_loss_action: 2,
            ..L
        };
        let mut c = Commander::new();
        assert!(arm(&mut c, 0.0, true).is_ok());
        // Never a ground station: no data link to lose.
        assert_eq!(c.check_failsafes(100.0, &rtl), None);
        c.gcs_heartbeat(100.0);
        assert_eq!(
            c.check_failsafes(110.0, &rtl),
            None,
            "10 s is not more than COM_DL_LOSS_T"
        );
        let fs = c
            .check_failsafes(110.1, &rtl)
            .expect("lost after COM_DL_LOSS_T");
        assert_eq!((fs.mode, fs.disarm), (FlightMode::Rtl, false));
        assert!(c.failsafe());
        c.set_mode(fs.mode);
        // Once per loss: not again until a heartbeat came back and was lost again.
        assert_eq!(c.check_failsafes(130.0, &rtl), None);
        c.gcs_heartbeat(131.0);
        c.set_mode(FlightMode::Hold);
        assert_eq!(c.check_failsafes(140.0, &rtl), None);
        assert!(c.check_failsafes(141.5, &rtl).is_some());
        // NAV_DLL_ACT 0 (PX4's default): disabled.
        let mut c = Commander::new();
        assert!(arm(&mut c, 0.0, true).is_ok());
        c.gcs_heartbeat(0.0);
        assert_eq!(c.check_failsafes(1000.0, &L), None);
    }

    #[test]
    fn the_flight_envelope_ends_at_5_km_and_at_90_degrees_of_tilt() {
        assert_eq!(envelope_exceeded(1.0, ENVELOPE_RADIUS_M), None);
        assert_eq!(
            envelope_exceeded(1.0, ENVELOPE_RADIUS_M + 0.1),
            Some("more than 5 km from home")
        );
        assert_eq!(
            envelope_exceeded(-0.1, 10.0),
            Some("attitude beyond 90 deg")
        );
        assert_eq!(
            envelope_exceeded(-0.1, ENVELOPE_RADIUS_M + 1.0),
            Some("more than 5 km from home")
        );
    }

    #[test]
    fn starts_disarmed_in_hold() {
        let c = Commander::new();
        assert_eq!(c.mode(), FlightMode::Hold);
        assert!(!c.armed() && !c.failsafe() && !c.crashed());
    }

    #[test]
    fn arms_on_the_ground_in_hold_and_twice_is_a_no_op() {
        let mut c = Commander::new();
        assert_eq!(arm(&mut c, 0.0, true), Ok(ArmChange::Armed));
        assert!(c.armed());
        assert_eq!(arm(&mut c, 0.1, true), Ok(ArmChange::Unchanged));
        assert!(c.armed());
    }

    #[test]
    fn arming_is_refused_after_a_crash_unless_forced_and_allowed_after_a_reset() {
        let mut c = Commander::new();
        c.set_crashed();
        let r = arm(&mut c, 0.0, true).expect_err("crashed");
        assert_eq!(r.result, MAV_RESULT_DENIED);
        assert!(r.text.is_some_and(|(_, t)| t.contains("crash")), "{r:?}");
        assert!(!c.armed());
        // Forced (param2 21196): armed anyway.
        assert_eq!(
            c.arm_disarm(1.0, FORCE_MAGIC, 0.0, true, &L),
            Ok(ArmChange::Armed)
        );
        c.disarm();
        c.reset(true);
        assert!(!c.crashed());
        assert_eq!(arm(&mut c, 0.0, true), Ok(ArmChange::Armed));
    }

    #[test]
    fn arming_in_offboard_needs_a_live_setpoint_stream() {
        let mut c = Commander::new();
        c.offboard_setpoint(0.0);
        switch(&mut c, FlightMode::Offboard, 0.5);
        // The stream stopped at 0: 1.5 s later it is stale (COM_OF_LOSS_T 1 s).
        let r = arm(&mut c, 1.5, true).expect_err("no setpoints");
        assert_eq!(r.result, MAV_RESULT_DENIED);
        assert_eq!(
            r.text.map(|(_, t)| t),
            Some("Arming denied: no offboard setpoints")
        );
        c.offboard_setpoint(1.6);
        assert_eq!(arm(&mut c, 1.7, true), Ok(ArmChange::Armed));
    }

    #[test]
    fn arm_disarm_with_another_param1_is_denied() {
        let mut c = Commander::new();
        let r = c
            .arm_disarm(0.5, 0.0, 0.0, true, &L)
            .expect_err("param1 0.5");
        assert_eq!(r, Refusal::silent(MAV_RESULT_DENIED));
        assert!(!c.armed());
    }

    #[test]
    fn disarming_in_the_air_is_refused_unless_forced() {
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        let r = c
            .arm_disarm(0.0, 0.0, 1.0, false, &L)
            .expect_err("in the air");
        assert_eq!(r.result, MAV_RESULT_DENIED);
        assert_eq!(r.text.map(|(_, t)| t), Some("Disarming denied: not landed"));
        assert!(c.armed());
        assert_eq!(
            c.arm_disarm(0.0, FORCE_MAGIC, 1.0, false, &L),
            Ok(ArmChange::Disarmed)
        );
        assert!(!c.armed());
        // Disarming a disarmed vehicle: accepted, nothing changes.
        assert_eq!(
            c.arm_disarm(0.0, 0.0, 1.0, false, &L),
            Ok(ArmChange::Unchanged)
        );
    }

    #[test]
    fn disarming_on_the_ground_is_accepted() {
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        assert_eq!(
            c.arm_disarm(0.0, 0.0, 1.0, true, &L),
            Ok(ArmChange::Disarmed)
        );
        assert!(!c.armed());
        assert!(!c.disarm(), "already disarmed");
    }

    #[test]
    fn offboard_needs_a_setpoint_within_com_of_loss_t() {
        let mut c = Commander::new();
        // Never a setpoint: temporarily rejected, mode unchanged.
        let r = c
            .set_mode_command(mode_cmd(FlightMode::Offboard), 0.0, &L)
            .expect_err("no stream");
        assert_eq!(r.result, MAV_RESULT_TEMPORARILY_REJECTED);
        assert_eq!(c.mode(), FlightMode::Hold);
        // A setpoint at 2.0: accepted at 3.0 (1 s old), rejected at 3.1.
        c.offboard_setpoint(2.0);
        assert_eq!(
            c.set_mode_command(mode_cmd(FlightMode::Offboard), 3.0, &L),
            Ok(ModeChange::Switch(FlightMode::Offboard))
        );
        assert_eq!(
            c.set_mode_command(mode_cmd(FlightMode::Offboard), 3.1, &L)
                .map_err(|r| r.result),
            Err(MAV_RESULT_TEMPORARILY_REJECTED)
        );
        // A longer COM_OF_LOSS_T accepts the same stream.
        let lax = Limits {
            offboard_loss_s: 5.0,
            ..L
        };
        assert!(
            c.set_mode_command(mode_cmd(FlightMode::Offboard), 3.1, &lax)
                .is_ok()
        );
    }

    #[test]
    fn manual_modes_need_live_manual_input() {
        let mut c = Commander::new();
        for m in [FlightMode::Manual, FlightMode::Stabilized] {
            let r = c
                .set_mode_command(mode_cmd(m), 0.0, &L)
                .expect_err("no sticks");
            assert_eq!(r.result, MAV_RESULT_DENIED, "{m:?}");
        }
        c.manual_input(sticks(), 1.0);
        assert!(
            c.set_mode_command(mode_cmd(FlightMode::Manual), 1.5, &L)
                .is_ok()
        );
        // 0.6 s old: lost.
        assert!(
            c.set_mode_command(mode_cmd(FlightMode::Stabilized), 1.6, &L)
                .is_err()
        );
        // Position and Altitude fly without sticks (they hold).
        for m in [FlightMode::Position, FlightMode::Altitude] {
            assert!(c.set_mode_command(mode_cmd(m), 10.0, &L).is_ok(), "{m:?}");
        }
    }

    #[test]
    fn auto_modes_are_accepted_and_unknown_modes_denied() {
        let mut c = Commander::new();
        for m in [
            FlightMode::Hold,
            FlightMode::Takeoff,
            FlightMode::Land,
            FlightMode::Rtl,
            FlightMode::Mission,
        ] {
            assert_eq!(
                c.set_mode_command(mode_cmd(m), 0.0, &L),
                Ok(ModeChange::Switch(m))
            );
        }
        // ACRO (5) and AUTO.READY (4, 1): not flown here.
        for (main, sub) in [(5.0, 0.0), (4.0, 1.0), (99.0, 0.0)] {
            let r = c
                .set_mode_command([CUSTOM, main, sub], 0.0, &L)
                .expect_err("unknown mode");
            assert_eq!(r.result, MAV_RESULT_DENIED);
        }
        // A base mode outside 0..255, or NaN: denied without a text.
        for base in [f32::NAN, 256.0, -1.0] {
            assert_eq!(
                c.set_mode_command([base, 4.0, 3.0], 0.0, &L),
                Err(Refusal::silent(MAV_RESULT_DENIED))
            );
        }
    }

    #[test]
    fn base_modes_map_as_px4() {
        let mut c = Commander::new();
        c.manual_input(sticks(), 0.0);
        let auto = f32::from(MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED.bits());
        let manual = MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
        let with = |f: MavModeFlag| f32::from((manual | f).bits());
        let cases = [
            (auto, ModeChange::Switch(FlightMode::Mission)),
            (
                with(MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED),
                ModeChange::Switch(FlightMode::Position),
            ),
            (
                with(MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED),
                ModeChange::Switch(FlightMode::Stabilized),
            ),
            (
                f32::from(manual.bits()),
                ModeChange::Switch(FlightMode::Manual),
            ),
            (
                f32::from(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED.bits()),
                ModeChange::Unchanged,
            ),
        ];
        for (base, want) in cases {
            assert_eq!(
                c.set_mode_command([base, 0.0, 0.0], 0.1, &L),
                Ok(want),
                "{base}"
            );
        }
    }

    #[test]
    fn a_commanded_mode_change_clears_the_failsafe() {
        let mut c = Commander::new();
        c.offboard_setpoint(0.0);
        switch(&mut c, FlightMode::Offboard, 0.0);
        arm(&mut c, 0.0, true).expect("arms");
        let fs = c.check_failsafes(2.0, &L).expect("stream lost");
        c.set_mode(fs.mode);
        assert!(c.failsafe());
        switch(&mut c, FlightMode::Position, 2.5);
        assert!(!c.failsafe());
    }

    /// Arms in OFFBOARD with a stream that stops at `last`.
    fn flying_offboard(last: f64) -> Commander {
        let mut c = Commander::new();
        c.offboard_setpoint(0.0);
        switch(&mut c, FlightMode::Offboard, 0.0);
        arm(&mut c, 0.0, true).expect("arms");
        c.offboard_setpoint(last);
        c
    }

    #[test]
    fn offboard_loss_holds_after_com_of_loss_t() {
        let mut c = flying_offboard(5.0);
        // Within COM_OF_LOSS_T (1 s) of the last setpoint: nothing.
        for t in [5.0, 5.5, 6.0] {
            assert_eq!(c.check_failsafes(t, &L), None, "t = {t}");
        }
        assert!(!c.failsafe());
        let fs = c.check_failsafes(6.01, &L).expect("lost");
        assert_eq!(
            fs,
            Failsafe {
                mode: FlightMode::Hold,
                disarm: false,
                text: "Failsafe activated: offboard signal lost, holding position"
            }
        );
        assert!(c.failsafe());
        // The caller switches; in Hold the failsafe does not fire again.
        c.set_mode(fs.mode);
        assert_eq!(c.check_failsafes(7.0, &L), None);
    }

    #[test]
    fn offboard_loss_does_what_com_obl_rc_act_says() {
        let cases = [
            (0, FlightMode::Hold, false),
            (1, FlightMode::Hold, false),
            (2, FlightMode::Hold, false),
            (3, FlightMode::Rtl, false),
            (4, FlightMode::Land, false),
            (5, FlightMode::Hold, false),
            (6, FlightMode::Hold, true),
            (7, FlightMode::Hold, true),
        ];
        for (action, mode, disarm) in cases {
            let mut c = flying_offboard(0.0);
            let limits = Limits {
                offboard_loss_action: action,
                ..L
            };
            let fs = c.check_failsafes(1.5, &limits).expect("lost");
            assert_eq!(
                (fs.mode, fs.disarm),
                (mode, disarm),
                "COM_OBL_RC_ACT {action}"
            );
        }
    }

    #[test]
    fn offboard_loss_needs_armed_and_offboard() {
        // Disarmed in OFFBOARD: no failsafe.
        let mut c = Commander::new();
        c.offboard_setpoint(0.0);
        switch(&mut c, FlightMode::Offboard, 0.0);
        assert_eq!(c.check_failsafes(10.0, &L), None);
        // Armed in Hold with a dead stream: none either.
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        assert_eq!(c.check_failsafes(10.0, &L), None);
    }

    #[test]
    fn manual_loss_holds_position() {
        let mut c = Commander::new();
        c.manual_input(sticks(), 0.0);
        switch(&mut c, FlightMode::Stabilized, 0.0);
        arm(&mut c, 0.0, true).expect("arms");
        c.manual_input(sticks(), 1.0);
        assert_eq!(c.check_failsafes(1.5, &L), None);
        let fs = c.check_failsafes(1.51, &L).expect("sticks lost");
        assert_eq!(fs.mode, FlightMode::Hold);
        assert!(!fs.disarm);
        assert!(fs.text.contains("manual control lost"), "{}", fs.text);
        assert!(c.failsafe());
    }

    #[test]
    fn land_detector_disarms_com_disarm_land_after_touchdown() {
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        switch(&mut c, FlightMode::Takeoff, 0.0);
        c.land_detector(1.0, false, &L); // airborne
        switch(&mut c, FlightMode::Land, 5.0);
        assert!(!c.land_detector(8.0, true, &L), "touchdown at 8");
        assert!(!c.land_detector(9.9, true, &L));
        assert!(c.land_detector(10.0, true, &L), "2 s after touchdown");
    }

    #[test]
    fn land_detector_disarms_offboard_position_control_after_touchdown() {
        let mut c = flying_offboard(0.0);
        c.set_offboard_position(true);
        c.land_detector(1.0, false, &L);
        assert!(!c.land_detector(2.0, true, &L), "touchdown at 2");
        assert!(
            c.land_detector(4.0, true, &L),
            "2 s after touchdown, velocity setpoints"
        );
    }

    #[test]
    fn manual_loss_after_touchdown_disarms_instead_of_returning() {
        let rtl = Limits {
            rc_loss_action: 2,
            ..L
        };
        let mut c = Commander::new();
        c.manual_input(sticks(), 0.0);
        switch(&mut c, FlightMode::Position, 0.0);
        arm(&mut c, 0.0, true).expect("arms");
        c.land_detector(1.0, false, &rtl); // airborne
        c.manual_input(sticks(), 10.0);
        assert!(!c.land_detector(10.0, true, &rtl), "touchdown at 10");
        let fs = c.check_failsafes(10.6, &rtl).expect("sticks lost");
        assert_eq!((fs.mode, fs.disarm), (FlightMode::Hold, true));
        // In the air the same loss returns.
        let mut c = Commander::new();
        c.manual_input(sticks(), 0.0);
        switch(&mut c, FlightMode::Position, 0.0);
        arm(&mut c, 0.0, true).expect("arms");
        c.land_detector(1.0, false, &rtl);
        let fs = c.check_failsafes(0.6, &rtl).expect("sticks lost");
        assert_eq!((fs.mode, fs.disarm), (FlightMode::Rtl, false));
    }

    #[test]
    fn land_detector_leaves_offboard_alone_and_restarts_on_lift_off() {
        let mut c = flying_offboard(0.0);
        c.land_detector(1.0, false, &L);
        assert!(!c.land_detector(2.0, true, &L));
        assert!(!c.land_detector(30.0, true, &L), "OFFBOARD: never");
        // In Hold: the touchdown timer runs from the first tick on the ground; a hop restarts it.
        c.set_mode(FlightMode::Hold);
        assert!(!c.land_detector(31.0, false, &L));
        assert!(!c.land_detector(32.0, true, &L));
        assert!(!c.land_detector(33.9, true, &L));
        assert!(c.land_detector(34.0, true, &L));
    }

    #[test]
    fn land_detector_disarms_an_idle_vehicle_after_ten_seconds() {
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        assert!(!c.land_detector(PREFLIGHT_DISARM_S, true, &L));
        assert!(c.land_detector(PREFLIGHT_DISARM_S + 0.01, true, &L));
        // Not in Takeoff (a takeoff that has not left the ground yet).
        let mut c = Commander::new();
        arm(&mut c, 0.0, true).expect("arms");
        c.set_mode(FlightMode::Takeoff);
        assert!(!c.land_detector(60.0, true, &L));
        // And never while disarmed.
        let mut c = Commander::new();
        assert!(!c.land_detector(60.0, true, &L));
    }

    #[test]
    fn the_prearm_check_is_what_arming_needs() {
        let mut c = Commander::new();
        assert_eq!(c.prearm_check(0.0, &L), Ok(()));
        switch_offboard_without_setpoints(&mut c);
        let r = c.prearm_check(10.0, &L).unwrap_err();
        assert_eq!(r.result, MAV_RESULT_DENIED);
        assert_eq!(
            arm(&mut c, 10.0, true),
            Err(r),
            "arming refuses what the check refuses"
        );
        c.set_mode(FlightMode::Hold);
        assert_eq!(c.prearm_check(10.0, &L), Ok(()));
        c.set_crashed();
        assert!(c.prearm_check(10.0, &L).is_err());
        c.reset(true);
        assert_eq!(c.prearm_check(10.0, &L), Ok(()));
    }

    fn switch_offboard_without_setpoints(c: &mut Commander) {
        c.set_mode(FlightMode::Offboard);
        assert!(!c.offboard_alive(10.0, L.offboard_loss_s));
    }

    #[test]
    fn outside_the_geofence_arming_is_refused_unless_gf_action_is_0() {
        let mut c = Commander::new();
        assert_eq!(c.geofence_check(true, &L), None, "disarmed: no action");
        assert!(c.geofence_breached());
        let r = arm(&mut c, 0.0, true).unwrap_err();
        assert_eq!(
            r.text.map(|t| t.1),
            Some("Arming denied: vehicle outside geofence")
        );
        let none = Limits {
            geofence_action: GF_ACTION_NONE,
            ..L
        };
        assert_eq!(c.prearm_check(0.0, &none), Ok(()));
        c.geofence_check(false, &L);
        assert_eq!(arm(&mut c, 0.0, true), Ok(ArmChange::Armed));
    }

    #[test]
    fn a_breach_fires_gf_action_once_until_back_inside() {
        for (action, expect) in [
            (0, None),
            (1, Some(GeofenceAction::Warn("Geofence violated"))),
            (2, geofence_action(2)),
            (3, geofence_action(3)),
            (4, geofence_action(4)),
            (5, geofence_action(5)),
        ] {
            let limits = Limits {
                geofence_action: action,
                ..L
            };
            let mut c = Commander::new();
            arm(&mut c, 0.0, true).unwrap();
            assert_eq!(c.geofence_check(false, &limits), None);
            assert_eq!(
                c.geofence_check(true, &limits),
                expect,
                "GF_ACTION {action}"
            );
            assert_eq!(
                c.failsafe(),
                action >= 2,
                "GF_ACTION {action}: failsafe flag"
            );
            assert_eq!(c.geofence_check(true, &limits), None, "still outside: once");
            c.geofence_check(false, &limits);
            assert_eq!(c.geofence_check(true, &limits), expect, "a second breach");
        }
        let modes: Vec<_> = [2, 3, 5]
            .iter()
            .map(|&a| match geofence_action(a) {
                Some(GeofenceAction::Failsafe(f)) => (f.mode, f.disarm),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(
            modes,
            [
                (FlightMode::Hold, false),
                (FlightMode::Rtl, false),
                (FlightMode::Land, false)
            ]
        );
        assert!(matches!(
            geofence_action(4),
            Some(GeofenceAction::Terminate(_))
        ));
    }
}
