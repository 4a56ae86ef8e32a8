//! The navigator, as PX4 splits it: where the vehicle flies in the modes the autopilot flies itself.
//! Hold (and DO_REPOSITION), AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL and its phases, AUTO.MISSION's item
//! sequencing, POSCTL / ALTCTL stick targets, the offboard position setpoint; home, the cruise speed
//! (DO_CHANGE_SPEED) and DO_PAUSE_CONTINUE's paused mode. It turns each into a
//! [`position::Target`](crate::position::Target) for the position controller it owns.
//!
//! Which mode is flown is the commander's ([`crate::commander`]); a navigator step that ends a
//! mode (mission finished, an RTL item) asks the autopilot for the switch ([`NavStep`]).

use gustpilot_sim::{AttitudeCommand, VehicleState};
use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::autopilot::{Dest, Out, RESET_MAX_DISTANCE_M};
use crate::codec::{self, LocalFrame, ManualInput};
use crate::mission::MissionManager;
use crate::mode::FlightMode;
use crate::params::Params;
use crate::position::{PositionController, Target, Vertical, wrap_pi};
use crate::telemetry::StatusTexts;

/// Stick deflections below this fraction count as centred.
pub(crate) const STICK_DEADBAND: f64 = 0.05;
/// The yaw rate of a full yaw stick, rad/s (PX4's MPC_MAN_Y_MAX, 150 deg/s, is more than RotorS's
/// yaw loop follows).
pub(crate) const MAN_YAW_RATE_MAX: f64 = 1.0;

/// A position / velocity offboard setpoint in the simulator's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    /// Horizontal position (ENU), or None to fly `velocity_xy`.
    pub xy: Option<[f64; 2]>,
    /// Horizontal velocity (ENU), when no position is given (None with no position: hold where the
    /// setpoint arrived).
    pub velocity_xy: Option<[f64; 2]>,
    /// Where the vehicle was when the setpoint arrived (for axes the setpoint leaves free).
    pub here: Vector3<f64>,
    /// Vertical behaviour.
    pub vertical: Vertical,
    /// Heading (ENU), or None to keep it.
    pub yaw: Option<f64>,
}

/// The mission progress while in AUTO.MISSION.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MissionProgress {
    seq: u16,
    /// Where the current item flies to (ENU), set when the item starts.
    target: Option<Vector3<f64>>,
    landing: bool,
    /// The current item was reached and MISSION_ITEM_REACHED sent (a land item stays current on the
    /// ground until the land detector disarms).
    reached: bool,
}

impl MissionProgress {
    fn start(seq: u16) -> Self {
        Self {
            seq,
            target: None,
            landing: false,
            reached: false,
        }
    }
}

/// RTL phases.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
    Land,
}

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
    /// The controller period, s.
    pub dt: f64,
}

/// The navigator: the hold point, home, the mission progress, the RTL phase, and the position
/// controller that flies them.
#[derive(Debug, Clone)]
pub struct Navigator {
    pos_ctl: PositionController,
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
}

impl Navigator {
    /// Holding at `start_enu`, home at `home_enu` (the local origin).
    pub fn new(
        pos_ctl: PositionController,
        start_enu: Vector3<f64>,
        home_enu: Vector3<f64>,
    ) -> Self {
        Self {
            pos_ctl,
            hold_enu: start_enu,
            hold_yaw: 0.0,
            home_enu,
            progress: None,
            rtl: RtlPhase::Climb,
            takeoff_alt_enu: home_enu.z + 2.5,
            cruise_speed: None,
            paused_from: None,
            sticks_centred: true,
        }
    }

    /// Home (ENU): where the vehicle was last armed on the ground.
    pub fn home_enu(&self) -> Vector3<f64> {
        self.home_enu
    }

    fn capture_hold(&mut self, s: &VehicleState) {
        self.hold_enu = s.position_enu;
        self.hold_yaw = s.euler_rpy()[2];
    }

    /// The navigator's part of a mode change from `old` to `new`: a new hold point (also when
    /// Hold or Position is entered again), RTL from its climb, the takeoff altitude, the mission
    /// progress, a fresh position controller.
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
        }
        if new != FlightMode::Mission {
            self.progress = None;
        }
        self.pos_ctl.reset();
    }

    /// Armed: home is here if on the ground; hold here.
    pub(crate) fn on_arm(&mut self, s: &VehicleState) {
        if s.on_ground {
            self.home_enu = s.position_enu;
        }
        self.capture_hold(s);
        self.pos_ctl.reset();
    }

    /// A simulation reset: hold where the vehicle now is; a mission restarts at its current item.
    pub(crate) fn on_reset(
        &mut self,
        s: &VehicleState,
        mode: FlightMode,
        mission: &MissionManager,
    ) {
        self.capture_hold(s);
        self.pos_ctl.reset();
        self.progress = None;
        if mode == FlightMode::Mission {
            self.progress = Some(MissionProgress::start(mission.current()));
        }
    }

    /// The mission was uploaded or cleared: no progress.
    pub(crate) fn forget_progress(&mut self) {
        self.progress = None;
    }

    /// The mission's current item changed to `seq` (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT).
    pub(crate) fn set_current_item(&mut self, seq: u16) {
        if let Some(p) = &mut self.progress {
            p.seq = seq;
            p.target = None;
            p.reached = false;
        }
    }

    /// MISSION_START while in AUTO.MISSION: start over at the mission's current item.
    pub(crate) fn restart_mission(&mut self, mission: &MissionManager) {
        self.pos_ctl.reset();
        self.progress = Some(MissionProgress::start(mission.current()));
    }

    /// Whether the mission's land item touched down (the land detector then ends the mission).
    pub(crate) fn mission_landed(&self) -> bool {
        self.progress.is_some_and(|p| p.reached)
    }

    /// After AUTO.TAKEOFF was entered: param7, the altitude AMSL (NaN: MIS_TAKEOFF_ALT above home),
    /// never below MIS_TAKEOFF_ALT above home, as PX4.
    pub(crate) fn set_takeoff_altitude(
        &mut self,
        param7: f32,
        frame: &LocalFrame,
        params: &Params,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) {
        let min_above_home = params.f64_or("MIS_TAKEOFF_ALT", 2.5);
        let min = self.home_enu.z + min_above_home;
        if param7.is_finite() {
            let wanted = frame.origin_enu.z + f64::from(param7) - frame.geo.alt_m;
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

    /// DO_REPOSITION: the point (ENU) and yaw to hold, from (lat, lon, alt AMSL) in param5..7 (or
    /// COMMAND_INT's x, y and frame in `int_xy`); NaN keeps the current coordinate; param1 the
    /// ground speed (taken here), param4 the yaw (NaN: unchanged). Refused (DENIED) while not
    /// flying, for infinite or out-of-range coordinates, outside the flight envelope or below the
    /// ground. The caller switches to Hold and then calls [`Navigator::hold_at`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn reposition(
        &mut self,
        p: &[f32; 7],
        int_xy: Option<(i32, i32, MavFrame)>,
        flying: bool,
        s: &VehicleState,
        frame: &LocalFrame,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> Result<(Vector3<f64>, Option<f64>), MavResult> {
        if !flying {
            texts.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: not flying",
                out,
            );
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        let here = s.position_enu;
        let (lat, lon) = match int_xy {
            Some((x, y, _)) if x != 0 || y != 0 => (f64::from(x) * 1e-7, f64::from(y) * 1e-7),
            Some(_) => (f64::NAN, f64::NAN),
            None => (f64::from(p[4]), f64::from(p[5])),
        };
        if lat.is_infinite() || lon.is_infinite() || p[6].is_infinite() || p[3].is_infinite() {
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        if lat.is_finite() != lon.is_finite() || lat.abs() > 90.0 || lon.abs() > 180.0 {
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        let mut target = here;
        if lat.is_finite() {
            let ned = frame.geo.to_local_ned(lat, lon, frame.geo.alt_m);
            let enu = frame.position_enu(&Vector3::new(ned[0], ned[1], 0.0));
            target.x = enu.x;
            target.y = enu.y;
        }
        let relative = matches!(
            int_xy,
            Some((
                _,
                _,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            ))
        );
        if p[6].is_finite() {
            target.z = if relative {
                self.home_enu.z + f64::from(p[6])
            } else {
                frame.origin_enu.z + f64::from(p[6]) - frame.geo.alt_m
            };
        }
        if (target - frame.origin_enu).norm() >= RESET_MAX_DISTANCE_M
            || target.z < frame.origin_enu.z
        {
            texts.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: outside the flight envelope",
                out,
            );
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        if p[0].is_finite() && p[0] > 0.0 {
            self.cruise_speed = Some(f64::from(p[0]));
        }
        let yaw = if p[3].is_finite() {
            Some(wrap_pi(codec::yaw_ned_to_enu(f64::from(p[3]))))
        } else {
            None
        };
        Ok((target, yaw))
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
            yaw_rad: Some(self.hold_yaw),
            max_speed_xy: self.cruise_speed(params),
            xy_velocity: None,
        }
    }

    /// OFFBOARD's position / velocity setpoint as a target (at MPC_XY_VEL_MAX).
    pub(crate) fn offboard_position_target(sp: &PositionSetpoint, params: &Params) -> Target {
        Target {
            xy: sp.xy.unwrap_or([sp.here.x, sp.here.y]),
            vertical: sp.vertical,
            yaw_rad: sp.yaw,
            max_speed_xy: params.f64_or("MPC_XY_VEL_MAX", 5.0),
            xy_velocity: sp.velocity_xy,
        }
    }

    /// One position-controller update towards `target`.
    pub(crate) fn fly(&mut self, s: &VehicleState, target: &Target, dt: f64) -> AttitudeCommand {
        self.pos_ctl.update(s, target, dt)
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
        let s = ctx.state;
        let vmax = self.cruise_speed(ctx.params);
        let land_speed = ctx.params.f64_or("MPC_LAND_SPEED", 0.7);
        match mode {
            FlightMode::Position | FlightMode::Altitude => {
                NavStep::Fly(self.manual_position_target(ctx, manual))
            }
            FlightMode::Takeoff => {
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

    fn rtl_target(&mut self, ctx: &NavContext<'_>, vmax: f64, land_speed: f64) -> Target {
        let s = ctx.state;
        let alt = self.home_enu.z + ctx.params.f64_or("RTL_RETURN_ALT", 10.0);
        let climb_to = alt.max(s.position_enu.z);
        let home_xy = [self.home_enu.x, self.home_enu.y];
        let d = (s.position_enu.xy() - self.home_enu.xy()).norm();
        match self.rtl {
            RtlPhase::Climb => {
                if s.position_enu.z >= alt - 0.3 || d < 1.0 {
                    self.rtl = RtlPhase::Return;
                    self.hold_enu.z = climb_to;
                }
                Target {
                    vertical: Vertical::Altitude(alt.max(self.hold_enu.z)),
                    ..self.hold_target(ctx.params)
                }
            }
            RtlPhase::Return => {
                if d < 0.5 {
                    self.rtl = RtlPhase::Land;
                }
                Target {
                    xy: home_xy,
                    vertical: Vertical::Altitude(self.hold_enu.z),
                    yaw_rad: Some(self.hold_yaw),
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }
            }
            RtlPhase::Land => Target {
                xy: home_xy,
                vertical: Vertical::Speed(-land_speed),
                yaw_rad: Some(self.hold_yaw),
                max_speed_xy: vmax,
                xy_velocity: None,
            },
        }
    }

    /// POSCTL / ALTCTL: sticks fly velocities (forward/right up to the cruise speed, climb and
    /// descent up to 3 / 1.5 m/s, yaw rate); centred sticks (or no input) hold position, captured
    /// where they were released.
    fn manual_position_target(
        &mut self,
        ctx: &NavContext<'_>,
        manual: Option<ManualInput>,
    ) -> Target {
        let Some(m) = manual else {
            self.sticks_centred = true;
            return self.hold_target(ctx.params);
        };
        let s = ctx.state;
        let dz = |v: f64| if v.abs() < STICK_DEADBAND { 0.0 } else { v };
        let (fwd, right, up, yaw) = (
            dz(m.pitch),
            dz(m.roll),
            dz(2.0 * m.throttle - 1.0),
            dz(m.yaw),
        );
        let centred = fwd == 0.0 && right == 0.0 && up == 0.0 && yaw == 0.0;
        if centred {
            if !self.sticks_centred {
                self.capture_hold(s);
            }
            self.sticks_centred = true;
            return self.hold_target(ctx.params);
        }
        self.sticks_centred = false;
        let heading = s.euler_rpy()[2];
        let v = self.cruise_speed(ctx.params);
        // Body forward / right in ENU about the heading (ENU yaw from east, counter-clockwise).
        let (sh, ch) = heading.sin_cos();
        let vel = [v * (fwd * ch + right * sh), v * (fwd * sh - right * ch)];
        self.hold_yaw = wrap_pi(self.hold_yaw - yaw * MAN_YAW_RATE_MAX * ctx.dt);
        self.hold_enu.x = s.position_enu.x;
        self.hold_enu.y = s.position_enu.y;
        if up != 0.0 {
            self.hold_enu.z = s.position_enu.z;
        }
        let vertical = if up == 0.0 {
            Vertical::Altitude(self.hold_enu.z)
        } else if up > 0.0 {
            Vertical::Speed(up * 3.0)
        } else {
            Vertical::Speed(up * 1.5)
        };
        Target {
            xy: [s.position_enu.x, s.position_enu.y],
            vertical,
            yaw_rad: Some(self.hold_yaw),
            max_speed_xy: v,
            xy_velocity: (fwd != 0.0 || right != 0.0).then_some(vel),
        }
    }

    /// The position target of the current mission item; advances through reached items. Ok(None):
    /// no progress (hold); Err(mode): the mission ended in a switch to `mode`.
    fn mission_target(
        &mut self,
        ctx: &NavContext<'_>,
        vmax: f64,
        land_speed: f64,
        mission: &mut MissionManager,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> Result<Option<Target>, FlightMode> {
        let items = mission.items().to_vec();
        let Some(mut progress) = self.progress else {
            return Ok(None);
        };
        let s = ctx.state;
        let acc_rad = ctx.params.f64_or("NAV_ACC_RAD", 2.0);
        loop {
            let Some(item) = items.get(progress.seq as usize) else {
                // Past the last item: hold there.
                self.progress = None;
                texts.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Mission finished, holding",
                    out,
                );
                return Err(FlightMode::Hold);
            };
            let target = match progress.target {
                Some(t) => t,
                None => {
                    let t = self.item_position(item, s, ctx.frame);
                    progress.target = Some(t);
                    progress.landing = item.command == MavCmd::MAV_CMD_NAV_LAND;
                    t
                }
            };
            if progress.reached && item.command == MavCmd::MAV_CMD_NAV_LAND {
                // Touched down: keep pushing down at the land speed over the landing point (no hold
                // target from the air: that would lift off again) until the land detector disarms.
                self.progress = Some(progress);
                return Ok(Some(Target {
                    xy: [target.x, target.y],
                    vertical: Vertical::Speed(-land_speed),
                    yaw_rad: None,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }));
            }
            let reached = match item.command {
                MavCmd::MAV_CMD_NAV_TAKEOFF => (s.position_enu.z - target.z).abs() < 0.5,
                MavCmd::MAV_CMD_NAV_WAYPOINT => {
                    (s.position_enu.xy() - target.xy()).norm() < acc_rad
                        && (s.position_enu.z - target.z).abs() < 1.0
                }
                MavCmd::MAV_CMD_NAV_LAND => s.on_ground,
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                    mission.set_current(progress.seq);
                    self.progress = None;
                    return Err(FlightMode::Rtl);
                }
                MavCmd::MAV_CMD_NAV_LOITER_UNLIM => false,
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                    if item.param2 == -1.0 {
                        self.cruise_speed = None;
                    } else if item.param2.is_finite() && item.param2 > 0.0 {
                        self.cruise_speed = Some(f64::from(item.param2));
                    }
                    true
                }
                _ => true, // DO_ items take effect at once
            };
            if !reached {
                self.progress = Some(progress);
                let vertical = if progress.landing {
                    Vertical::Speed(-land_speed)
                } else {
                    Vertical::Altitude(target.z)
                };
                return Ok(Some(Target {
                    xy: [target.x, target.y],
                    vertical,
                    yaw_rad: None,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }));
            }
            out.push(Out {
                to: Dest::All,
                msg: MissionManager::item_reached_msg(progress.seq),
            });
            if item.command == MavCmd::MAV_CMD_NAV_LAND {
                // Landed: reported once; the land detector disarms.
                progress.reached = true;
                continue;
            }
            progress.seq += 1;
            progress.target = None;
            progress.reached = false;
            if (progress.seq as usize) < items.len() {
                mission.set_current(progress.seq);
                out.push(Out {
                    to: Dest::All,
                    msg: mission.mission_current_msg(),
                });
            }
        }
    }

    fn item_position(
        &self,
        item: &MISSION_ITEM_INT_DATA,
        s: &VehicleState,
        frame: &LocalFrame,
    ) -> Vector3<f64> {
        let here = s.position_enu;
        let global = matches!(
            item.frame,
            MavFrame::MAV_FRAME_GLOBAL
                | MavFrame::MAV_FRAME_GLOBAL_INT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        );
        let relative = matches!(
            item.frame,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        );
        let has_xy = global && (item.x != 0 || item.y != 0);
        let xy = if has_xy {
            let ned = frame.geo.to_local_ned(
                f64::from(item.x) * 1e-7,
                f64::from(item.y) * 1e-7,
                frame.geo.alt_m,
            );
            let enu = frame.position_enu(&Vector3::new(ned[0], ned[1], 0.0));
            [enu.x, enu.y]
        } else {
            [here.x, here.y]
        };
        let z = if !item.z.is_finite() || (item.command == MavCmd::MAV_CMD_NAV_LAND) {
            here.z
        } else if relative {
            self.home_enu.z + f64::from(item.z)
        } else if global {
            frame.origin_enu.z + f64::from(item.z) - frame.geo.alt_m
        } else {
            here.z
        };
        Vector3::new(xy[0], xy[1], z)
    }

    /// EXTENDED_SYS_STATE's landed state in `mode`.
    pub(crate) fn landed_state(&self, mode: FlightMode, on_ground: bool) -> MavLandedState {
        if on_ground {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else if mode == FlightMode::Takeoff {
            MavLandedState::MAV_LANDED_STATE_TAKEOFF
        } else if mode == FlightMode::Land
            || (mode == FlightMode::Rtl && self.rtl == RtlPhase::Land)
            || self.progress.is_some_and(|p| p.landing)
        {
            MavLandedState::MAV_LANDED_STATE_LANDING
        } else {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        }
    }
}

/// SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) as a setpoint, if its used fields are
/// finite: x/y/z position (type_mask bits 0-2 clear), else vx/vy/vz (bits 3-5), yaw (bit 10).
/// Accelerations, forces and the yaw rate are ignored. `here`: where the vehicle is (ENU).
pub(crate) fn decode_position_target(
    d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    frame: &LocalFrame,
    here: Vector3<f64>,
) -> Option<PositionSetpoint> {
    if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return None;
    }
    let m = d.type_mask.bits();
    let used = |bit: u16| m & bit == 0;
    let fin = |v: f32| v.is_finite().then_some(f64::from(v));
    let xy = if used(1) && used(2) {
        let ned = Vector3::new(fin(d.x)?, fin(d.y)?, 0.0);
        let enu = frame.position_enu(&ned);
        Some([enu.x, enu.y])
    } else {
        None
    };
    let velocity_xy = if xy.is_none() && used(8) && used(16) {
        let v = gustpilot_sim::frames::ned_to_enu(&Vector3::new(fin(d.vx)?, fin(d.vy)?, 0.0));
        Some([v.x, v.y])
    } else {
        None
    };
    let vertical = if used(4) {
        let z = frame.position_enu(&Vector3::new(0.0, 0.0, fin(d.z)?)).z;
        Vertical::Altitude(z)
    } else if used(32) {
        Vertical::Speed(-fin(d.vz)?)
    } else {
        Vertical::Altitude(here.z)
    };
    if xy.is_none() && velocity_xy.is_none() && !used(4) && !used(32) {
        return None; // neither position nor velocity
    }
    let yaw = if used(1024) {
        Some(wrap_pi(codec::yaw_ned_to_enu(fin(d.yaw)?)))
    } else {
        None
    };
    Some(PositionSetpoint {
        xy,
        velocity_xy,
        here,
        vertical,
        yaw,
    })
}
