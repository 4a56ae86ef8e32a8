//! The navigator, as PX4 splits it: where the vehicle flies in the modes the autopilot flies itself.
//! Hold (and DO_REPOSITION, `reposition`), AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL and its phases
//! (`rtl`), AUTO.MISSION's item sequencing (`mission`), POSCTL / ALTCTL stick targets
//! (`manual`), the offboard position setpoint (which it stores); home, the cruise speed
//! (DO_CHANGE_SPEED) and DO_PAUSE_CONTINUE's paused mode. It turns each into a [`Target`] for the
//! position controller ([`crate::mc_pos_control`]), which the autopilot runs.
//!
//! Which mode is flown is the commander's ([`crate::commander`]); a navigator step that ends a
//! mode (mission finished, an RTL item) asks the autopilot for the switch (`NavStep`). Plain
//! values in, targets out: no simulator, no sockets (tested here).

use gustpilot_sim::VehicleState;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::link::Out;
use crate::link::codec::LocalFrame;
use crate::link::setpoint::{ManualInput, PositionSetpoint};
use crate::mc_pos_control::{Target, Vertical, Yaw};
use crate::mission::MissionManager;
use crate::mode::FlightMode;
use crate::params::Params;
use crate::telemetry::StatusTexts;

mod manual;
mod mission;
mod reposition;
mod rtl;

use mission::MissionProgress;
use rtl::RtlPhase;

/// What one navigator step flies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum NavStep {
    /// Fly this target.
    Fly(Target),
    /// Fly this target; the mode is Hold from now on, without a mode change's effects (takeoff
    /// complete: the hold point is already the takeoff altitude).
    FlyAndHold(Target),
    /// The mode ended: switch to this mode (with its effects), then fly the hold target.
    Switch(FlightMode),
}

/// What a navigator step reads.
pub(crate) struct NavContext<'a> {
    pub state: &'a VehicleState,
    pub params: &'a Params,
    pub frame: &'a LocalFrame,
}

/// The navigator: the hold point, home, the mission progress, the RTL phase, and the offboard
/// position setpoint.
#[derive(Debug, Clone)]
pub struct Navigator {
    hold_enu: Vector3<f64>,
    hold_yaw: f64,
    home_enu: Vector3<f64>,
    progress: Option<MissionProgress>,
    rtl: RtlPhase,
    /// Where AUTO.TAKEOFF climbs to (ENU z), m.
    takeoff_alt_enu: f64,
    /// Horizontal cruise speed set by DO_CHANGE_SPEED or DO_REPOSITION, m/s (None: MPC_XY_VEL_MAX).
    cruise_speed: Option<f64>,
    /// The mode DO_PAUSE_CONTINUE paused (continue returns to it).
    paused_from: Option<FlightMode>,
    /// The sticks were centred at the previous tick (POSCTL holds where they were released).
    sticks_centred: bool,
    /// The last SET_POSITION_TARGET_LOCAL_NED, while it is the newest offboard setpoint (OFFBOARD
    /// flies it instead of the attitude setpoint).
    offboard: Option<PositionSetpoint>,
    /// Where the mission's execution stands (MISSION_CURRENT's `mission_state`, as PX4 reports it).
    execution: MissionState,
}

impl Navigator {
    /// Holding at `start_enu`, home at `home_enu` (the local origin).
    pub fn new(start_enu: Vector3<f64>, home_enu: Vector3<f64>) -> Self {
        Self {
            hold_enu: start_enu,
            hold_yaw: 0.0,
            home_enu,
            progress: None,
            rtl: RtlPhase::Climb,
            takeoff_alt_enu: home_enu.z + 2.5,
            cruise_speed: None,
            paused_from: None,
            sticks_centred: true,
            offboard: None,
            execution: MissionState::MISSION_STATE_NOT_STARTED,
        }
    }

    /// Home (ENU): where the vehicle was last armed on the ground.
    /// DO_SET_HOME: home is now `enu` (where RTL returns, what HOME_POSITION reports).
    pub(crate) fn set_home(&mut self, enu: Vector3<f64>) {
        self.home_enu = enu;
    }

    pub fn home_enu(&self) -> Vector3<f64> {
        self.home_enu
    }

    fn capture_hold(&mut self, s: &VehicleState) {
        self.hold_enu = s.position_enu;
        self.hold_yaw = s.euler_rpy()[2];
    }

    /// The navigator's part of a mode change from `old` to `new`: a new hold point (also when
    /// Hold or Position is entered again), RTL from its climb, the takeoff altitude, the mission
    /// progress. (The caller resets the position controller.)
    pub(crate) fn enter_mode(
        &mut self,
        old: FlightMode,
        new: FlightMode,
        s: &VehicleState,
        params: &Params,
        mission: &MissionManager,
    ) {
        if new != old || matches!(new, FlightMode::Hold | FlightMode::Position) {
            self.capture_hold(s);
        }
        if new == FlightMode::Rtl {
            self.rtl = RtlPhase::Climb;
        }
        if new == FlightMode::Takeoff {
            self.takeoff_alt_enu = self.home_enu.z + params.f64_or("MIS_TAKEOFF_ALT", 2.5);
        }
        if new == FlightMode::Mission && self.progress.is_none() {
            self.progress = Some(MissionProgress::start(mission.current()));
            self.execution = MissionState::MISSION_STATE_ACTIVE;
        }
        if new != FlightMode::Mission {
            self.progress = None;
            if self.execution == MissionState::MISSION_STATE_ACTIVE {
                self.execution = MissionState::MISSION_STATE_PAUSED;
            }
        }
    }

    /// Armed: home is here if on the ground; hold here; the cruise speed of a DO_CHANGE_SPEED
    /// before is forgotten (PX4 starts every flight at its default speed).
    pub(crate) fn on_arm(&mut self, s: &VehicleState) {
        if s.on_ground {
            self.home_enu = s.position_enu;
        }
        self.capture_hold(s);
        self.cruise_speed = None;
    }

    /// A simulation reset: hold where the vehicle now is; a mission restarts at its current item.
    pub(crate) fn on_reset(
        &mut self,
        s: &VehicleState,
        mode: FlightMode,
        mission: &MissionManager,
    ) {
        self.capture_hold(s);
        self.progress = None;
        if mode == FlightMode::Mission {
            self.progress = Some(MissionProgress::start(mission.current()));
            self.execution = MissionState::MISSION_STATE_ACTIVE;
        }
    }

    /// After AUTO.TAKEOFF was entered: the altitude asked for (ENU z; None: MIS_TAKEOFF_ALT above
    /// home), never below MIS_TAKEOFF_ALT above home, as PX4.
    pub(crate) fn set_takeoff_altitude(
        &mut self,
        wanted_enu_z: Option<f64>,
        params: &Params,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) {
        let min_above_home = params.f64_or("MIS_TAKEOFF_ALT", 2.5);
        let min = self.home_enu.z + min_above_home;
        if let Some(wanted) = wanted_enu_z {
            if wanted < min - 0.1 {
                texts.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Using minimum takeoff altitude: {min_above_home:.2} m"),
                    out,
                );
            }
            self.takeoff_alt_enu = wanted.max(min);
        }
    }

    /// DO_CHANGE_SPEED: param1 0 airspeed, 1 ground speed (both the horizontal speed of a
    /// multicopter); param2 m/s, -1 the default, -2 unchanged.
    pub(crate) fn change_speed(&mut self, kind: f32, speed: f32) -> MavResult {
        if !(kind == 0.0 || kind == 1.0) {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        if speed == -1.0 {
            self.cruise_speed = None;
        } else if speed == -2.0 {
        } else if speed.is_finite() && speed > 0.0 {
            self.cruise_speed = Some(f64::from(speed));
        } else {
            return MavResult::MAV_RESULT_DENIED;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// DO_PAUSE_CONTINUE's pause in `mode`: Mission, RTL, Land and Takeoff are remembered for the
    /// continue. (The caller switches to Hold.)
    pub(crate) fn pause(&mut self, mode: FlightMode) {
        if matches!(
            mode,
            FlightMode::Mission | FlightMode::Rtl | FlightMode::Land | FlightMode::Takeoff
        ) {
            self.paused_from = Some(mode);
        }
    }

    /// DO_PAUSE_CONTINUE's continue in `mode`: the paused mode to return to, if the vehicle still
    /// holds where it paused. The pause is forgotten either way.
    pub(crate) fn resume(&mut self, mode: FlightMode) -> Option<FlightMode> {
        self.paused_from.take().filter(|_| mode == FlightMode::Hold)
    }

    /// The horizontal speed limit of Hold, Mission, RTL and DO_REPOSITION, m/s.
    pub(crate) fn cruise_speed(&self, params: &Params) -> f64 {
        let max = params.f64_or("MPC_XY_VEL_MAX", 5.0);
        self.cruise_speed.map_or(max, |v| v.min(max))
    }

    /// The descent speed of a landing (LAND, RTL's descent, a mission's land item) at the vehicle's
    /// height over home, as PX4's: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below
    /// MPC_LAND_ALT2, linear in between.
    pub(crate) fn land_speed(&self, ctx: &NavContext<'_>) -> f64 {
        let p = ctx.params;
        let slow = p.f64_or("MPC_LAND_SPEED", 0.7);
        let fast = p.f64_or("MPC_Z_V_AUTO_DN", 1.5).max(slow);
        let (alt1, alt2) = (
            p.f64_or("MPC_LAND_ALT1", 10.0),
            p.f64_or("MPC_LAND_ALT2", 5.0),
        );
        let h = ctx.state.position_enu.z - self.home_enu.z;
        if h <= alt2 || alt1 <= alt2 {
            slow
        } else if h >= alt1 {
            fast
        } else {
            slow + (fast - slow) * (h - alt2) / (alt1 - alt2)
        }
    }

    /// The horizontal speed of full stick in POSCTL: MPC_VEL_MANUAL, at most MPC_XY_VEL_MAX (as PX4,
    /// whatever DO_CHANGE_SPEED set for the automatic modes).
    pub(crate) fn manual_speed(&self, params: &Params) -> f64 {
        let max = params.f64_or("MPC_XY_VEL_MAX", 5.0);
        params.f64_or("MPC_VEL_MANUAL", 10.0).min(max)
    }

    /// Holds at `target` (ENU), with `yaw` if given (DO_REPOSITION, after the switch to Hold).
    pub(crate) fn hold_at(&mut self, target: Vector3<f64>, yaw: Option<f64>) {
        self.hold_enu = target;
        if let Some(y) = yaw {
            self.hold_yaw = y;
        }
    }

    /// Hold's target: the hold point and heading at the cruise speed.
    pub(crate) fn hold_target(&self, params: &Params) -> Target {
        Target {
            xy: [self.hold_enu.x, self.hold_enu.y],
            vertical: Vertical::Altitude(self.hold_enu.z),
            yaw: Yaw::Heading(self.hold_yaw),
            max_speed_xy: self.cruise_speed(params),
            xy_velocity: None,
        }
    }

    /// A SET_POSITION_TARGET_LOCAL_NED arrived: OFFBOARD flies it from now on.
    pub(crate) fn set_offboard_position(&mut self, sp: PositionSetpoint) {
        self.offboard = Some(sp);
    }

    /// A SET_ATTITUDE_TARGET arrived: OFFBOARD flies that instead of the position setpoint.
    pub(crate) fn clear_offboard_position(&mut self) {
        self.offboard = None;
    }

    /// OFFBOARD's position / velocity setpoint as a target (at MPC_XY_VEL_MAX), while it is the
    /// newest offboard setpoint.
    pub(crate) fn offboard_target(&self, params: &Params) -> Option<Target> {
        self.offboard.map(|sp| Target {
            xy: sp.xy.unwrap_or([sp.here.x, sp.here.y]),
            vertical: sp.vertical,
            yaw: sp.yaw.map_or(Yaw::Keep, Yaw::Heading),
            max_speed_xy: params.f64_or("MPC_XY_VEL_MAX", 5.0),
            xy_velocity: sp.velocity_xy,
        })
    }

    /// The step of `mode` (Position, Altitude, Hold, Takeoff, Land, RTL, Mission; the others are
    /// flown elsewhere and hold here). `manual`: the live manual input, if any.
    pub(crate) fn step(
        &mut self,
        mode: FlightMode,
        ctx: &NavContext<'_>,
        manual: Option<ManualInput>,
        mission: &mut MissionManager,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> NavStep {
        let vmax = self.cruise_speed(ctx.params);
        let land_speed = self.land_speed(ctx);
        match mode {
            FlightMode::Position | FlightMode::Altitude => {
                NavStep::Fly(self.manual_position_target(ctx, manual))
            }
            FlightMode::Takeoff => self.takeoff_step(ctx, texts, out),
            FlightMode::Land => NavStep::Fly(Target {
                vertical: Vertical::Speed(-land_speed),
                ..self.hold_target(ctx.params)
            }),
            FlightMode::Rtl => NavStep::Fly(self.rtl_target(ctx, vmax, land_speed)),
            FlightMode::Mission => {
                match self.mission_target(ctx, vmax, land_speed, mission, texts, out) {
                    Ok(Some(t)) => NavStep::Fly(t),
                    Ok(None) => NavStep::Fly(self.hold_target(ctx.params)),
                    Err(m) => NavStep::Switch(m),
                }
            }
            FlightMode::Hold
            | FlightMode::Offboard
            | FlightMode::Manual
            | FlightMode::Stabilized => NavStep::Fly(self.hold_target(ctx.params)),
        }
    }

    /// AUTO.TAKEOFF: climb over the hold point to the takeoff altitude; there, "Takeoff complete"
    /// and Hold.
    fn takeoff_step(
        &mut self,
        ctx: &NavContext<'_>,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> NavStep {
        let s = ctx.state;
        let alt = self.takeoff_alt_enu;
        let done = (s.position_enu.z - alt).abs() < 0.2 && s.velocity_enu.z.abs() < 0.3;
        if done {
            texts.say(MavSeverity::MAV_SEVERITY_INFO, "Takeoff complete", out);
            self.hold_enu = Vector3::new(self.hold_enu.x, self.hold_enu.y, alt);
        }
        let t = Target {
            vertical: Vertical::Altitude(alt),
            ..self.hold_target(ctx.params)
        };
        if done {
            NavStep::FlyAndHold(t)
        } else {
            NavStep::Fly(t)
        }
    }

    /// EXTENDED_SYS_STATE's landed state in `mode`, as PX4 sets it: ON_GROUND when landed, else
    /// TAKEOFF or LANDING while an automatic mode flies a takeoff or land setpoint (AUTO.TAKEOFF,
    /// a mission's NAV_TAKEOFF item; AUTO.LAND, RTL's descent, a mission's NAV_LAND item), else
    /// IN_AIR.
    pub(crate) fn landed_state(&self, mode: FlightMode, on_ground: bool) -> MavLandedState {
        let mission = self.progress.filter(|_| mode == FlightMode::Mission);
        if on_ground {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else if mode == FlightMode::Takeoff || mission.is_some_and(|p| p.takeoff) {
            MavLandedState::MAV_LANDED_STATE_TAKEOFF
        } else if mode == FlightMode::Land
            || (mode == FlightMode::Rtl && self.rtl == RtlPhase::Land)
            || mission.is_some_and(|p| p.landing)
        {
            MavLandedState::MAV_LANDED_STATE_LANDING
        } else {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        }
    }
}

#[cfg(test)]
mod tests;
