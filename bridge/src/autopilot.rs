//! The autopilot: PX4's behaviour as a MAVLink peer sees it, around one simulated vehicle. Synchronous
//! and clock-free: the vehicle loop ([`crate::vehicle`]) feeds it messages and calls [`Autopilot::tick`]
//! once per controller period; everything it decides uses sim time, so a lockstep run is deterministic.
//!
//! Split the way PX4 splits it, by composition: the [`Autopilot`] owns the simulator, the parameters
//! and the mission store, routes messages and commands, and holds
//! - a [`Commander`] (arming and its checks, mode changes, failsafes, the land detector),
//! - a [`Navigator`] (Hold, Takeoff, Land, RTL, Mission, reposition: the targets of the position
//!   controller),
//! - a [`Telemetry`] (the streams of each link and the messages they carry) and the STATUSTEXT
//!   flood control ([`StatusTexts`]).

use std::sync::Arc;

use gustpilot_sim::{
    AttitudeCommand, Command, InitialState, RotorStart, Sim, SimConfig, SimModel, VehicleState,
    WindField,
};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::BridgeError;
use crate::codec::{self, AttitudeSetpoint, Incoming, LocalFrame, NedState};
use crate::commander::{ArmChange, Commander, Limits, ModeChange};
use crate::geo::GeoOrigin;
use crate::mission::{MissionEvent, MissionManager};
use crate::navigator::{
    MAN_YAW_RATE_MAX, NavContext, NavStep, Navigator, STICK_DEADBAND, decode_position_target,
};
use crate::params::{ParamValue, Params, vehicle_params};
use crate::position::{Gains, PositionController, wrap_pi};
use crate::telemetry::{ODOMETRY_ID, Snapshot, StatusTexts, Telemetry};

pub use crate::commander::MANUAL_LOSS_S;
pub use crate::mode::FlightMode;
pub use crate::telemetry::autopilot_version;

/// Heading P gain, 1/s, on top of RotorS's slow yaw-rate loop (critically damped near 0.13).
const YAW_P: f64 = 0.15;

/// The default system id (PX4 SITL instance 0; `gustpilot sim --instance N` is N + 1, as PX4).
pub const SYSTEM_ID: u8 = 1;
/// MAV_COMP_ID_AUTOPILOT1.
pub const COMPONENT_ID: u8 = 1;
/// The simulation-reset command (MAV_CMD_USER_1).
pub const CMD_RESET: u16 = 31010;
/// The largest tilt the sticks command in MANUAL and STABILIZED, rad (PX4's MPC_MAN_TILT_MAX, 35 deg).
const MAN_TILT_MAX: f64 = 0.61;
/// A reset position must be closer to home than this, m (the flight envelope is 5 km).
pub const RESET_MAX_DISTANCE_M: f64 = 4999.0;

/// The two links, as PX4 SITL has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkId {
    /// The ground-station link (QGroundControl, MAVProxy, pymavlink scripts).
    Gcs = 0,
    /// The offboard/API link (MAVSDK, offboard controllers), with the "onboard" stream rates.
    Offboard = 1,
}

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    /// Every link.
    All,
    /// One link (its remote address and every live peer).
    Link(LinkId),
    /// The sender of the message being handled, on its link (COMMAND_ACK and other direct answers);
    /// the whole link when there is no such sender.
    Reply(LinkId),
}

/// An outgoing message.
#[derive(Debug, Clone, PartialEq)]
pub struct Out {
    /// Where it goes.
    pub to: Dest,
    /// The message.
    pub msg: MavMessage,
}

/// Fixed settings of the autopilot.
#[derive(Debug, Clone)]
pub struct AutopilotConfig {
    /// The local NED origin in the simulator's ENU world (on the ground), m.
    pub origin_enu: [f64; 3],
    /// Geodetic coordinates of the local origin.
    pub geo: GeoOrigin,
    /// Gust seed of the first episode.
    pub seed: u64,
    /// Altitude of the start point above the local origin, m (0: on the ground).
    pub start_altitude_m: f64,
    /// MAVLink system id (MAV_SYS_ID): PX4 SITL uses instance + 1.
    pub system_id: u8,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        Self {
            origin_enu: [260.0, 0.0, 0.0],
            geo: GeoOrigin::default(),
            seed: 0,
            start_altitude_m: 0.0,
            system_id: SYSTEM_ID,
        }
    }
}

/// What [`Autopilot::handle`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handled {
    /// A valid SET_ATTITUDE_TARGET for this vehicle arrived (the lockstep clock ticks on these).
    pub setpoint: bool,
    /// A command the dialect does not know, addressed to this vehicle: the caller answers it with a raw
    /// COMMAND_ACK (UNSUPPORTED), since the typed message cannot carry its id.
    pub unsupported_command: Option<(u16, MavHeader)>,
}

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

/// The autopilot and the vehicle it flies.
pub struct Autopilot {
    sim: Sim,
    sim_config: SimConfig,
    field: Option<Arc<WindField>>,
    frame: LocalFrame,
    params: Params,
    mission: MissionManager,
    commander: Commander,
    navigator: Navigator,
    telemetry: Telemetry,
    texts: StatusTexts,
    prev_vel: Vector3<f64>,
    accel_enu: Vector3<f64>,
    last_cmd: AttitudeCommand,
    seed: u64,
    /// Sim time at which the current episode started (telemetry time keeps running across resets).
    time_offset_s: f64,
    battery_used: f64,
    start_altitude_m: f64,
    seq: u8,
    boot: std::time::Instant,
    sysid: u8,
    /// While a COMMAND_INT is handled: its x, y (degrees * 1e7 in global frames) and frame.
    int_xy: Option<(i32, i32, MavFrame)>,
}

fn cmd_ack(command: MavCmd, result: MavResult, to: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.system_id as u8,
        target_component: to.component_id,
    })
}

impl Autopilot {
    /// An autopilot on the ground at the local origin (or `start_altitude_m` above it), disarmed, in Hold.
    pub fn new(config: &AutopilotConfig, sim_config: SimConfig) -> Result<Self, BridgeError> {
        let model = SimModel::new(&sim_config)?;
        let field = model.wind().field().map(|f| Arc::new(f.clone()));
        let origin = Vector3::from(config.origin_enu);
        let af = &sim_config.airframe;
        let hover = (af.mass_kg * sim_config.gravity_m_s2 / af.max_thrust_n()) as f32;
        if !(1..=250).contains(&config.system_id) {
            return Err(BridgeError::Param(format!(
                "system id {} outside MAV_SYS_ID's range 1..250",
                config.system_id
            )));
        }
        let mut params = Params::new(vehicle_params(hover, &sim_config.wind));
        params.set_system_id(config.system_id);
        params
            .set("MAV_SYS_ID", ParamValue::I32(i32::from(config.system_id)))
            .map_err(|e| BridgeError::Param(e.to_string()))?;
        let mut mission = MissionManager::default();
        mission.set_system_id(config.system_id);
        let start = InitialState {
            position_enu: [origin.x, origin.y, origin.z + config.start_altitude_m],
            rotors: if config.start_altitude_m > 0.0 {
                RotorStart::Hover
            } else {
                RotorStart::Stopped
            },
            ..Default::default()
        };
        let sim = Sim::new(Arc::new(model), &start, config.seed)?;
        let pos_ctl = PositionController::new(
            Gains::default(),
            af.mass_kg,
            sim_config.gravity_m_s2,
            af.max_thrust_n(),
        );
        let p0 = sim.state().position_enu;
        Ok(Self {
            frame: LocalFrame {
                origin_enu: origin,
                geo: config.geo,
            },
            params,
            mission,
            commander: Commander::new(),
            navigator: Navigator::new(pos_ctl, p0, origin),
            telemetry: Telemetry::new(),
            texts: StatusTexts::default(),
            prev_vel: Vector3::zeros(),
            accel_enu: Vector3::zeros(),
            last_cmd: AttitudeCommand::default(),
            seed: config.seed,
            time_offset_s: 0.0,
            battery_used: 0.0,
            start_altitude_m: config.start_altitude_m,
            seq: 0,
            boot: std::time::Instant::now(),
            sysid: config.system_id,
            int_xy: None,
            sim,
            sim_config,
            field,
        })
    }

    /// The vehicle state.
    pub fn state(&self) -> &VehicleState {
        self.sim.state()
    }

    /// Sim time since boot, s (keeps running across resets).
    pub fn time_s(&self) -> f64 {
        self.time_offset_s + self.sim.state().time_s
    }

    /// The controller period, s.
    pub fn tick_s(&self) -> f64 {
        self.sim.model().control_period_s()
    }

    /// The flight mode.
    pub fn mode(&self) -> FlightMode {
        self.commander.mode()
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.commander.armed()
    }

    /// The commander (arming, mode, failsafe state).
    pub fn commander(&self) -> &Commander {
        &self.commander
    }

    /// The navigator (home, hold point, mission progress).
    pub fn navigator(&self) -> &Navigator {
        &self.navigator
    }

    /// The local frame (origin and geodetic origin).
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The MAVLink system id (MAV_SYS_ID).
    pub fn system_id(&self) -> u8 {
        self.sysid
    }

    /// Whether a message addressed to (system, component) is for this autopilot (0 = broadcast).
    fn addressed(&self, system: u8, component: u8) -> bool {
        crate::params::addressed_to(self.sysid, system, component)
    }

    /// The next outgoing sequence number.
    pub fn next_header(&mut self) -> MavHeader {
        let h = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: COMPONENT_ID,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        h
    }

    /// HEARTBEAT as PX4 sends it.
    pub fn heartbeat(&self) -> MavMessage {
        let c = &self.commander;
        crate::telemetry::heartbeat(c.mode(), c.armed(), c.failsafe(), c.crashed())
    }

    fn say(&mut self, severity: MavSeverity, text: &str, out: &mut Vec<Out>) {
        self.texts.say(severity, text, out);
    }

    /// The commander's limits from the parameters (COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_DISARM_LAND).
    fn limits(&self) -> Limits {
        Limits {
            offboard_loss_s: self.params.f64_or("COM_OF_LOSS_T", 1.0),
            offboard_loss_action: self.params.get_i32("COM_OBL_RC_ACT").unwrap_or(0),
            disarm_land_s: self.params.f64_or("COM_DISARM_LAND", 2.0),
        }
    }

    /// STATUSTEXTs dropped by the flood control so far.
    pub fn statustexts_dropped(&self) -> u64 {
        self.texts.dropped()
    }

    /// Handles one received frame from `link`.
    pub fn handle(&mut self, link: LinkId, incoming: Incoming, out: &mut Vec<Out>) -> Handled {
        let mark = out.len();
        let handled = self.handle_inner(link, incoming, out);
        self.texts.limit(self.time_s(), out, mark);
        handled
    }

    fn handle_inner(&mut self, link: LinkId, incoming: Incoming, out: &mut Vec<Out>) -> Handled {
        match incoming {
            Incoming::UnknownCommand {
                header,
                command,
                target_system,
                target_component,
            } => Handled {
                setpoint: false,
                unsupported_command: self
                    .addressed(target_system, target_component)
                    .then_some((command, header)),
            },
            Incoming::Message(header, msg) => Handled {
                setpoint: self.handle_message(link, header, msg, out),
                unsupported_command: None,
            },
        }
    }

    /// Whether `incoming` is an offboard setpoint this autopilot would take (addressed to it, valid):
    /// what the lockstep clock steps on.
    pub fn accepts_setpoint(&self, incoming: &Incoming) -> bool {
        match incoming {
            Incoming::Message(_, MavMessage::SET_ATTITUDE_TARGET(d)) => {
                self.addressed(d.target_system, d.target_component)
                    && codec::decode_attitude_target(d).is_some()
            }
            Incoming::Message(_, MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)) => {
                self.addressed(d.target_system, d.target_component)
                    && decode_position_target(d, &self.frame, self.sim.state().position_enu)
                        .is_some()
            }
            _ => false,
        }
    }

    /// Sends this autopilot a COMMAND_LONG from `from` on `link`, as a value (no sockets), and returns
    /// its COMMAND_ACK result with everything it produced: for in-process drivers and tests.
    pub fn command_long(
        &mut self,
        link: LinkId,
        from: MavHeader,
        command: MavCmd,
        p: [f32; 7],
    ) -> (MavResult, Vec<Out>) {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: self.sysid,
            target_component: 0,
            confirmation: 0,
        });
        let mut out = Vec::new();
        self.handle(link, Incoming::Message(from, msg), &mut out);
        let result = out
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                _ => None,
            })
            .unwrap_or(MavResult::MAV_RESULT_FAILED);
        (result, out)
    }

    fn handle_message(
        &mut self,
        link: LinkId,
        header: MavHeader,
        msg: MavMessage,
        out: &mut Vec<Out>,
    ) -> bool {
        // Answers (COMMAND_ACK, PING, TIMESYNC, MAVFTP, the mission protocol) go to the sender only;
        // PARAM_VALUE to the whole link, as PX4 (every ground station keeps its list in sync).
        let reply = |msg| Out {
            to: Dest::Reply(link),
            msg,
        };
        let to_link = |msg| Out {
            to: Dest::Link(link),
            msg,
        };
        match &msg {
            MavMessage::SET_ATTITUDE_TARGET(d) => {
                if !self.addressed(d.target_system, d.target_component) {
                    return false;
                }
                match codec::decode_attitude_target(d) {
                    Some(sp) => {
                        let now = self.time_s();
                        self.commander.attitude_setpoint(sp, now);
                        true
                    }
                    None => false,
                }
            }
            MavMessage::SET_MODE(d) => {
                // As PX4: a DO_SET_MODE (base mode, custom main, custom sub), acknowledged as one.
                if d.target_system == self.sysid {
                    let (main, sub) = crate::mode::split_custom_mode(d.custom_mode);
                    let p = [
                        f32::from(d.base_mode.bits()),
                        main as f32,
                        sub as f32,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                    ];
                    let mark = out.len();
                    let cmd = MavCmd::MAV_CMD_DO_SET_MODE;
                    let result = self.command(link, &header, cmd, p, out);
                    out.insert(mark, reply(cmd_ack(cmd, result, &header)));
                }
                false
            }
            MavMessage::MANUAL_CONTROL(d) => {
                if (d.target == self.sysid || d.target == 0)
                    && let Some(m) = codec::decode_manual_control(d)
                {
                    let now = self.time_s();
                    self.commander.manual_input(m, now);
                }
                false
            }
            MavMessage::RC_CHANNELS_OVERRIDE(d) => {
                if self.addressed(d.target_system, d.target_component)
                    && let Some(m) = codec::decode_rc_override(d)
                {
                    let now = self.time_s();
                    self.commander.manual_input(m, now);
                }
                false
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
                if !self.addressed(d.target_system, d.target_component) {
                    return false;
                }
                match decode_position_target(d, &self.frame, self.sim.state().position_enu) {
                    Some(sp) => {
                        let now = self.time_s();
                        self.commander.position_setpoint(sp, now);
                        true
                    }
                    None => false,
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                if self.addressed(c.target_system, c.target_component) {
                    let p = [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ];
                    // The ACK goes first, then whatever the command produced (as PX4 does).
                    let mark = out.len();
                    let result = self.command(link, &header, c.command, p, out);
                    out.insert(mark, reply(cmd_ack(c.command, result, &header)));
                }
                false
            }
            MavMessage::COMMAND_INT(c) => {
                if self.addressed(c.target_system, c.target_component) {
                    let p = [
                        c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                    ];
                    // The ACK goes first, then whatever the command produced (as PX4 does).
                    let mark = out.len();
                    self.int_xy = Some((c.x, c.y, c.frame));
                    let result = self.command(link, &header, c.command, p, out);
                    self.int_xy = None;
                    out.insert(mark, reply(cmd_ack(c.command, result, &header)));
                }
                false
            }
            MavMessage::PING(p) => {
                // A request (target 0/0) is echoed back to its sender.
                if p.target_system == 0 && p.target_component == 0 {
                    out.push(reply(MavMessage::PING(PING_DATA {
                        time_usec: p.time_usec,
                        seq: p.seq,
                        target_system: header.system_id as u8,
                        target_component: header.component_id,
                    })));
                }
                false
            }
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    out.push(reply(MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1: (self.time_s() * 1e9) as i64,
                        ts1: t.ts1,
                        target_system: header.system_id as u8,
                        target_component: header.component_id,
                    })));
                }
                false
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                if self.addressed(f.target_system, f.target_component) {
                    out.push(reply(ftp_nak(f, &header)));
                }
                false
            }
            MavMessage::PARAM_REQUEST_LIST(_)
            | MavMessage::PARAM_REQUEST_READ(_)
            | MavMessage::PARAM_SET(_) => {
                let o = self.params.handle(&msg);
                out.extend(o.replies.into_iter().map(to_link));
                if let Some(name) = o.changed {
                    tracing::info!(param = name, "parameter changed");
                    if name == "MAV_SYS_ID" {
                        self.apply_system_id(out);
                    }
                }
                false
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_ACK(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_SET_CURRENT(_) => {
                let o = self.mission.handle(
                    &msg,
                    header.system_id as u8,
                    header.component_id,
                    self.wall_s(),
                );
                out.extend(o.replies.into_iter().map(reply));
                match o.event {
                    Some(MissionEvent::Uploaded) | Some(MissionEvent::Cleared) => {
                        self.navigator.forget_progress();
                    }
                    Some(MissionEvent::CurrentSet(seq)) => self.navigator.set_current_item(seq),
                    None => {}
                }
                false
            }
            _ => false,
        }
    }

    /// MAV_SYS_ID changed: the vehicle takes the new id at once (PX4 at the next boot).
    fn apply_system_id(&mut self, out: &mut Vec<Out>) {
        let Some(id) = self
            .params
            .get_i32("MAV_SYS_ID")
            .and_then(|v| u8::try_from(v).ok())
            .filter(|v| (1..=250).contains(v))
        else {
            return;
        };
        if id != self.sysid {
            self.sysid = id;
            self.params.set_system_id(id);
            self.mission.set_system_id(id);
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("MAVLink system id is now {id}"),
                out,
            );
        }
    }

    /// Wall-clock seconds since start: the mission protocol's retries run on it, since sim time
    /// stands still in lockstep between setpoints.
    fn wall_s(&self) -> f64 {
        self.boot.elapsed().as_secs_f64()
    }

    /// Polls the time-driven microservices (mission upload retries, on wall-clock time).
    pub fn poll(&mut self, out: &mut Vec<Out>) {
        let now = self.wall_s();
        out.extend(
            self.mission
                .poll(now)
                .into_iter()
                .map(|msg| Out { to: Dest::All, msg }),
        );
    }

    /// Switches to `mode`: "Mode: ..." when it changes, the navigator's entry into it.
    fn set_mode(&mut self, mode: FlightMode, out: &mut Vec<Out>) {
        let old = self.commander.mode();
        if old != mode {
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mode: {}", mode.name()),
                out,
            );
        }
        self.navigator
            .enter_mode(old, mode, self.sim.state(), &self.params, &self.mission);
        self.commander.set_mode(mode);
    }

    /// Disarms (crash, termination, auto-disarm), saying `why` if it was armed.
    fn disarm(&mut self, why: &str, out: &mut Vec<Out>) {
        if self.commander.disarm() {
            self.say(MavSeverity::MAV_SEVERITY_INFO, why, out);
        }
    }

    fn command(
        &mut self,
        link: LinkId,
        from: &MavHeader,
        cmd: MavCmd,
        p: [f32; 7],
        out: &mut Vec<Out>,
    ) -> MavResult {
        use MavResult::*;
        let now = self.time_s();
        match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let limits = self.limits();
                let on_ground = self.sim.state().on_ground;
                match self
                    .commander
                    .arm_disarm(p[0], p[1], now, on_ground, &limits)
                {
                    Ok(ArmChange::Unchanged) => MAV_RESULT_ACCEPTED,
                    Ok(ArmChange::Armed) => {
                        self.navigator.on_arm(self.sim.state());
                        self.say(
                            MavSeverity::MAV_SEVERITY_INFO,
                            "Armed by external command",
                            out,
                        );
                        MAV_RESULT_ACCEPTED
                    }
                    Ok(ArmChange::Disarmed) => {
                        self.say(
                            MavSeverity::MAV_SEVERITY_INFO,
                            "Disarmed by external command",
                            out,
                        );
                        MAV_RESULT_ACCEPTED
                    }
                    Err(r) => self.refuse(r, out),
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let limits = self.limits();
                match self
                    .commander
                    .set_mode_command([p[0], p[1], p[2]], now, &limits)
                {
                    Ok(ModeChange::Switch(mode)) => {
                        self.set_mode(mode, out);
                        MAV_RESULT_ACCEPTED
                    }
                    Ok(ModeChange::Unchanged) => MAV_RESULT_ACCEPTED,
                    Err(r) => self.refuse(r, out),
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if p[6].is_infinite() {
                    return MAV_RESULT_DENIED;
                }
                self.commander.clear_failsafe();
                self.set_mode(FlightMode::Takeoff, out);
                self.navigator.set_takeoff_altitude(
                    p[6],
                    &self.frame,
                    &self.params,
                    &mut self.texts,
                    out,
                );
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.set_mode(FlightMode::Land, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_REPOSITION => {
                let flying = self.commander.armed() && !self.sim.state().on_ground;
                match self.navigator.reposition(
                    &p,
                    self.int_xy,
                    flying,
                    self.sim.state(),
                    &self.frame,
                    &mut self.texts,
                    out,
                ) {
                    Ok((target, yaw)) => {
                        self.commander.clear_failsafe();
                        self.set_mode(FlightMode::Hold, out);
                        self.navigator.hold_at(target, yaw);
                        MAV_RESULT_ACCEPTED
                    }
                    Err(result) => result,
                }
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => self.navigator.change_speed(p[0], p[1]),
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => {
                if p[0] == 0.0 {
                    // Pause: hold where it is (PX4: AUTO.LOITER).
                    if !self.commander.armed() || self.sim.state().on_ground {
                        return MAV_RESULT_DENIED;
                    }
                    self.navigator.pause(self.commander.mode());
                    self.set_mode(FlightMode::Hold, out);
                    MAV_RESULT_ACCEPTED
                } else if p[0] == 1.0 {
                    match self.navigator.resume(self.commander.mode()) {
                        Some(m) => {
                            self.set_mode(m, out);
                            MAV_RESULT_ACCEPTED
                        }
                        None => MAV_RESULT_DENIED,
                    }
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(FlightMode::Rtl, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0 && p[0] <= 65535.0) {
                    return MAV_RESULT_DENIED;
                }
                let seq = p[0] as u16;
                if !self.mission.set_current(seq) {
                    return MAV_RESULT_DENIED;
                }
                self.navigator.set_current_item(seq);
                out.push(Out {
                    to: Dest::All,
                    msg: self.mission.mission_current_msg(),
                });
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_MISSION_START => {
                let count = self.mission.items().len();
                if count == 0 {
                    return MAV_RESULT_DENIED;
                }
                // param1: the first item (-1 or NaN: the current one), as PX4.
                let first = p[0];
                if first.is_finite() && first >= 0.0 {
                    if first.fract() != 0.0 || first as usize >= count {
                        self.say(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("Mission start: no item {first} (the mission has {count})"),
                            out,
                        );
                        return MAV_RESULT_DENIED;
                    }
                    self.mission.set_current(first as u16);
                    self.navigator.forget_progress();
                    out.push(Out {
                        to: Dest::All,
                        msg: self.mission.mission_current_msg(),
                    });
                } else if !(first.is_nan() || first == -1.0) {
                    return MAV_RESULT_DENIED;
                }
                // Enters (or restarts) AUTO.MISSION at the mission's current item.
                if self.commander.mode() == FlightMode::Mission {
                    self.navigator.restart_mission(&self.mission);
                } else {
                    self.set_mode(FlightMode::Mission, out);
                }
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                out.push(Out {
                    to: Dest::Reply(link),
                    msg: crate::telemetry::home_position(
                        &self.frame,
                        &self.navigator.home_enu(),
                        now,
                    ),
                });
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let known = p[0].is_finite() && self.message(p[0] as u32).is_some();
                self.telemetry.set_interval(link, p[0], p[1], known)
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0) {
                    return MAV_RESULT_DENIED;
                }
                let id = p[0] as u32;
                let known = self.message(id).is_some();
                let interval_us = self.telemetry.interval_us(link, id, known);
                out.push(Out {
                    to: Dest::Reply(link),
                    msg: MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us,
                        message_id: id.min(u32::from(u16::MAX)) as u16,
                    }),
                });
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => match self.message(p[0] as u32) {
                Some(msg) => {
                    out.push(Out {
                        to: Dest::Reply(link),
                        msg,
                    });
                    MAV_RESULT_ACCEPTED
                }
                None => MAV_RESULT_UNSUPPORTED,
            },
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(Out {
                    to: Dest::Reply(link),
                    msg: autopilot_version(),
                });
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_USER_1 => {
                let _ = from;
                if let Err(why) = self.check_reset(&p) {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Simulation reset refused: {why}"),
                        out,
                    );
                    return MAV_RESULT_DENIED;
                }
                self.reset(p, out);
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// A refused command: its STATUSTEXT, and the result for the COMMAND_ACK.
    fn refuse(&mut self, r: crate::commander::Refusal, out: &mut Vec<Out>) -> MavResult {
        if let Some((severity, text)) = r.text {
            self.say(severity, text, out);
        }
        r.result
    }

    /// Whether USER_1's parameters make a reset: each one NaN (the default) or finite, the position
    /// inside the flight envelope and not below the ground, the seed a whole number below 2^24.
    fn check_reset(&self, p: &[f32; 7]) -> Result<(), ResetRefused> {
        for (i, v) in p.iter().take(5).enumerate() {
            if v.is_infinite() {
                return Err(ResetRefused::Infinite { param: i + 1 });
            }
        }
        let or0 = |v: f32| if v.is_nan() { 0.0 } else { f64::from(v) };
        let (n, e, d) = (or0(p[0]), or0(p[1]), or0(p[2]));
        if (n * n + e * e + d * d).sqrt() >= RESET_MAX_DISTANCE_M {
            return Err(ResetRefused::TooFar {
                n,
                e,
                d,
                max_m: RESET_MAX_DISTANCE_M,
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

    /// The simulation reset (MAV_CMD_USER_1): see docs/vehicle.md.
    fn reset(&mut self, p: [f32; 7], out: &mut Vec<Out>) {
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
        // Wind and gust parameters take effect here.
        let mut cfg = self.sim_config.clone();
        self.params.apply_wind(&mut cfg.wind);
        if cfg.wind != self.sim_config.wind {
            let field = if cfg.wind.field.is_some() {
                self.field
                    .clone()
                    .or_else(|| Some(Arc::new(WindField::hemicyl())))
            } else {
                None
            };
            match SimModel::with_field(&cfg, field) {
                Ok(model) => {
                    self.sim = match Sim::new(Arc::new(model), &InitialState::default(), self.seed)
                    {
                        Ok(s) => s,
                        Err(e) => {
                            tracing::warn!("simulation reset: the new model failed: {e}");
                            return;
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
        }
        let enu = self.frame.position_enu(&ned);
        let init = InitialState {
            position_enu: enu.into(),
            yaw_rad: codec::yaw_ned_to_enu(yaw_ned),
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
        self.battery_used = 0.0;
        self.prev_vel = Vector3::zeros();
        self.accel_enu = Vector3::zeros();
        self.navigator
            .on_reset(self.sim.state(), self.commander.mode(), &self.mission);
    }

    /// MANUAL / STABILIZED: the sticks as an attitude setpoint about the current heading.
    fn manual_attitude(&self, m: &codec::ManualInput) -> AttitudeCommand {
        let yaw_ned = self.ned().rpy[2];
        let sp = codec::manual_attitude_setpoint(
            m,
            yaw_ned,
            MAN_TILT_MAX,
            MAN_YAW_RATE_MAX,
            STICK_DEADBAND,
        );
        self.attitude_command(&sp)
    }

    fn offboard_command(&self) -> AttitudeCommand {
        let sp = self
            .commander
            .attitude_target()
            .unwrap_or(AttitudeSetpoint {
                attitude_enu_flu: None,
                thrust: None,
                yaw_rate_flu: None,
            });
        self.attitude_command(&sp)
    }

    fn attitude_command(&self, sp: &AttitudeSetpoint) -> AttitudeCommand {
        let s = self.sim.state();
        let max_thrust = self.sim_config.airframe.max_thrust_n();
        let thrust_n = sp.thrust.map_or(self.last_cmd.thrust_n, |t| t * max_thrust);
        let (roll, pitch, yaw_err) = match sp.attitude_enu_flu {
            Some(q) => {
                // Decompose q = Rz(psi) Rx(phi) Ry(theta), RotorS's convention for R_des.
                let r = q.to_rotation_matrix();
                let phi = r[(2, 1)].clamp(-1.0, 1.0).asin();
                let theta = (-r[(2, 0)]).atan2(r[(2, 2)]);
                let psi = (-r[(0, 1)]).atan2(r[(1, 1)]);
                let current = s.euler_rpy()[2];
                (phi, theta, Some(wrap_pi(psi - current)))
            }
            None => (self.last_cmd.roll_rad, self.last_cmd.pitch_rad, None),
        };
        // The RotorS yaw-rate loop is slow (J_z / k_w,z = 4 s): a gentle heading P keeps it from ringing.
        let yaw_rate = sp.yaw_rate_flu.unwrap_or(0.0) + yaw_err.map_or(0.0, |e| YAW_P * e);
        AttitudeCommand {
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rate_rad_s: yaw_rate.clamp(-2.0, 2.0),
            thrust_n,
        }
    }

    /// The low-level command for the current mode (motors off when disarmed).
    fn control(&mut self, out: &mut Vec<Out>) -> Command {
        if !self.commander.armed() {
            return Command::STOP;
        }
        let now = self.time_s();
        let limits = self.limits();
        if let Some(fs) = self.commander.check_failsafes(now, &limits) {
            self.say(MavSeverity::MAV_SEVERITY_CRITICAL, fs.text, out);
            self.set_mode(fs.mode, out);
            if fs.disarm {
                self.commander.disarm();
            }
            return self.control(out);
        }
        let s = *self.sim.state();
        let dt = self.tick_s();
        let mode = self.commander.mode();
        let target = match mode {
            FlightMode::Offboard => match self.commander.position_target() {
                Some(sp) => Navigator::offboard_position_target(&sp, &self.params),
                None => return Command::Attitude(self.offboard_command()),
            },
            FlightMode::Manual | FlightMode::Stabilized => match self.commander.live_manual(now) {
                Some(m) => return Command::Attitude(self.manual_attitude(&m)),
                // Unreachable: the manual-loss failsafe switched to Hold above.
                None => self.navigator.hold_target(&self.params),
            },
            _ => {
                let ctx = NavContext {
                    state: &s,
                    params: &self.params,
                    frame: &self.frame,
                    dt,
                };
                let manual = self.commander.live_manual(now);
                match self.navigator.step(
                    mode,
                    &ctx,
                    manual,
                    &mut self.mission,
                    &mut self.texts,
                    out,
                ) {
                    NavStep::Fly(t) => t,
                    NavStep::FlyAndHold(t) => {
                        self.commander.set_mode(FlightMode::Hold);
                        t
                    }
                    NavStep::Switch(m) => {
                        self.set_mode(m, out);
                        self.navigator.hold_target(&self.params)
                    }
                }
            }
        };
        Command::Attitude(self.navigator.fly(&s, &target, dt))
    }

    /// One controller tick: mode logic, one simulator tick, events. Telemetry is separate
    /// ([`Autopilot::telemetry`]).
    pub fn tick(&mut self, out: &mut Vec<Out>) {
        let mark = out.len();
        self.tick_inner(out);
        self.texts.limit(self.time_s(), out, mark);
    }

    fn tick_inner(&mut self, out: &mut Vec<Out>) {
        let cmd = self.control(out);
        if let Command::Attitude(c) = cmd {
            self.last_cmd = c;
        } else {
            self.last_cmd = AttitudeCommand::default();
        }
        let report = match self.sim.step_tick(&cmd) {
            Ok(r) => r,
            Err(e) => {
                // Unreachable for commands built here; never let it stop the vehicle.
                tracing::warn!("simulator refused a command: {e}");
                return;
            }
        };
        let s = *self.sim.state();
        let dt = self.tick_s();
        self.accel_enu = (s.velocity_enu - self.prev_vel) / dt;
        self.prev_vel = s.velocity_enu;
        let thrust_frac = self.last_cmd.thrust_n / self.sim_config.airframe.max_thrust_n();
        self.battery_used = (self.battery_used + dt * (0.0004 + 0.004 * thrust_frac)).min(0.5);
        if let Some(crash) = report.crash {
            self.commander.set_crashed();
            self.say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!(
                    "Crash detected: ground impact at {:.1} m/s, tilt {:.0} deg",
                    crash.vertical_speed_m_s,
                    crash.tilt_rad.to_degrees()
                ),
                out,
            );
            self.disarm("Disarmed: crash", out);
        }
        let tilt_cos = (s.attitude * Vector3::z()).z;
        let far = (s.position_enu - self.frame.origin_enu).norm() > 5000.0;
        if self.commander.armed() && (tilt_cos < 0.0 || far) {
            let why = if far {
                "more than 5 km from home"
            } else {
                "attitude beyond 90 deg"
            };
            self.say(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                &format!("Flight envelope exceeded: {why}, motors stopped"),
                out,
            );
            self.commander.set_crashed();
            self.disarm("Disarmed: flight termination", out);
        }
        let now = self.time_s();
        let limits = self.limits();
        if self.commander.land_detector(now, s.on_ground, &limits) {
            self.disarm("Disarmed by auto disarm on land", out);
            let mode = self.commander.mode();
            if mode == FlightMode::Mission && self.navigator.mission_landed() {
                // A mission that landed is over: the next MISSION_START flies it from the top.
                self.mission.set_current(0);
            }
            if mode == FlightMode::Mission || mode == FlightMode::Rtl {
                self.set_mode(FlightMode::Hold, out);
            }
        }
    }

    fn ned(&self) -> NedState {
        NedState::new(
            self.sim.state(),
            &self.frame,
            &self.accel_enu,
            self.sim_config.gravity_m_s2,
            self.time_s(),
        )
    }

    fn snapshot(&self) -> Snapshot<'_> {
        let s = self.sim.state();
        let mode = self.commander.mode();
        Snapshot {
            ned: self.ned(),
            state: s,
            frame: &self.frame,
            home_enu: self.navigator.home_enu(),
            mode,
            armed: self.commander.armed(),
            failsafe: self.commander.failsafe(),
            crashed: self.commander.crashed(),
            landed_state: self.navigator.landed_state(mode, s.on_ground),
            mission: &self.mission,
            last_cmd: &self.last_cmd,
            max_thrust_n: self.sim_config.airframe.max_thrust_n(),
            battery_used: self.battery_used,
            time_s: self.time_s(),
        }
    }

    /// Appends the streams of every link that are due at the current sim time, each at most once.
    pub fn telemetry(&mut self, out: &mut Vec<Out>) {
        self.telemetry_except(out, None);
    }

    /// Lockstep: the due streams, then ODOMETRY last on `link` as the end-of-step marker (its own
    /// stream on that link is folded into the marker, so it comes once).
    pub fn lockstep_telemetry(&mut self, link: LinkId, out: &mut Vec<Out>) {
        self.telemetry_except(out, Some((link, ODOMETRY_ID)));
        out.push(Out {
            to: Dest::Link(link),
            msg: self.odometry(),
        });
    }

    fn telemetry_except(&mut self, out: &mut Vec<Out>, skip: Option<(LinkId, u32)>) {
        let due = self.telemetry.due(self.time_s());
        let v = self.snapshot();
        for (link, id) in due {
            if skip == Some((link, id)) {
                continue;
            }
            if let Some(msg) = self.telemetry.message(id, &v) {
                out.push(Out {
                    to: Dest::Link(link),
                    msg,
                });
            }
        }
    }

    /// ODOMETRY now, as the lockstep end-of-step marker.
    pub fn odometry(&self) -> MavMessage {
        self.ned().odometry()
    }

    /// The message with MAVLink id `id`, built from the current state, if the vehicle produces it.
    pub fn message(&self, id: u32) -> Option<MavMessage> {
        self.telemetry.message(id, &self.snapshot())
    }

    /// Changes a parameter locally (for tests and the command line).
    pub fn set_param(&mut self, name: &str, value: ParamValue) -> Result<(), BridgeError> {
        self.params
            .set(name, value)
            .map_err(|e| BridgeError::Param(e.to_string()))
    }
}

/// MAVFTP: every request is answered with a NAK (ERR_FileNotFound), so clients fall back at once.
fn ftp_nak(req: &FILE_TRANSFER_PROTOCOL_DATA, to: &MavHeader) -> MavMessage {
    let p = &req.payload;
    let seq = u16::from_le_bytes([p[0], p[1]]).wrapping_add(1);
    let mut payload = [0u8; 251];
    payload[0..2].copy_from_slice(&seq.to_le_bytes());
    payload[2] = p[2]; // session
    payload[3] = 129; // NAK
    payload[4] = 1; // size
    payload[5] = p[3]; // the request's opcode
    payload[12] = 10; // ERR_FileNotFound
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: to.system_id as u8,
        target_component: to.component_id,
        payload,
    })
}
