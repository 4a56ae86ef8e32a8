//! The autopilot: PX4's behaviour as a MAVLink peer sees it, around one simulated vehicle. Synchronous
//! and clock-free: the vehicle loop ([`crate::vehicle`]) feeds it messages and calls [`Autopilot::tick`]
//! once per controller period; everything it decides uses sim time, so a lockstep run is deterministic.
//!
//! Split the way PX4 splits it, by composition: the [`Autopilot`] owns the simulator, the parameters
//! and the mission store, routes what the codec decoded to the module that owns it, and holds
//! - a [`Commander`] (arming and its checks, mode changes, failsafes, the flight envelope, the land
//!   detector),
//! - a [`Navigator`] (Hold, Takeoff, Land, RTL, Mission, reposition, the offboard position
//!   setpoint: the targets of the position controller),
//! - a [`PositionController`] (PX4's mc_pos_control: a target to an attitude command) and an
//!   [`AttitudeControl`] (the offboard attitude setpoint and the sticks to an attitude command),
//! - a [`Telemetry`] (the streams of each link and the messages they carry) and the STATUSTEXT
//!   flood control ([`StatusTexts`]).
//!
//! The handlers are split by job: `messages` (one per message), `commands` (one per MAV_CMD),
//! `tick` (one controller tick), `streams` (telemetry), `reset` (the simulation reset).

use std::sync::Arc;

use gustpilot_sim::{
    AttitudeCommand, InitialState, RotorStart, Sim, SimConfig, SimModel, VehicleState, WindField,
};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::BridgeError;
use crate::battery::Batteries;
use crate::commander::{Commander, GF_ACTION_DEFAULT, Limits};
use crate::ftp::FtpServer;
use crate::geo::GeoOrigin;
use crate::link::codec::{Incoming, LocalFrame};
use crate::mc_att_control::AttitudeControl;
use crate::mc_pos_control::{Gains, PositionController};
use crate::mission::MissionManager;
use crate::navigator::Navigator;
use crate::params::{ParamValue, Params, vehicle_params};
use crate::telemetry::{StatusTexts, Telemetry};

mod commands;
mod messages;
mod reset;
mod streams;
mod tick;

pub use crate::commander::MANUAL_LOSS_S;
pub use crate::link::{Dest, LinkId, Out};
pub use crate::mode::FlightMode;
pub use crate::telemetry::autopilot_version;
pub use reset::ResetRefused;

/// The default system id (PX4 SITL instance 0; `gustpilot sim --instance N` is N + 1, as PX4).
pub const SYSTEM_ID: u8 = 1;
/// MAV_COMP_ID_AUTOPILOT1.
pub const COMPONENT_ID: u8 = 1;
/// The simulation-reset command (MAV_CMD_USER_1).
pub const CMD_RESET: u16 = 31010;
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
    pos_ctl: PositionController,
    att: AttitudeControl,
    telemetry: Telemetry,
    texts: StatusTexts,
    prev_vel: Vector3<f64>,
    accel_enu: Vector3<f64>,
    last_cmd: AttitudeCommand,
    seed: u64,
    /// Sim time at which the current episode started (telemetry time keeps running across resets).
    time_offset_s: f64,
    batteries: Batteries,
    /// Home as last sent in HOME_POSITION on a change (None: not yet sent).
    home_sent: Option<Vector3<f64>>,
    start_altitude_m: f64,
    seq: u8,
    boot: std::time::Instant,
    sysid: u8,
    /// While a COMMAND_INT is handled: its x, y (degrees * 1e7 in global frames) and frame.
    int_xy: Option<(i32, i32, MavFrame)>,
    /// MAVLink FTP over the served directory (None: every request NAKed FileNotFound).
    ftp: Option<FtpServer>,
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
            navigator: Navigator::new(p0, origin),
            pos_ctl,
            att: AttitudeControl::default(),
            telemetry: Telemetry::new(),
            texts: StatusTexts::default(),
            prev_vel: Vector3::zeros(),
            accel_enu: Vector3::zeros(),
            last_cmd: AttitudeCommand::default(),
            seed: config.seed,
            time_offset_s: 0.0,
            batteries: Batteries::new(),
            home_sent: None,
            start_altitude_m: config.start_altitude_m,
            seq: 0,
            boot: std::time::Instant::now(),
            sysid: config.system_id,
            int_xy: None,
            ftp: None,
            sim,
            sim_config,
            field,
        })
    }

    /// The vehicle state.
    pub fn state(&self) -> &VehicleState {
        self.sim.state()
    }

    /// Each motor's efficiency in the simulator (1 nominal, 0 off): MAV_CMD_INJECT_FAILURE and the
    /// configured fault schedule change it, a reset restores it.
    pub fn motor_efficiency(&self) -> &[f64] {
        self.sim.motor_efficiency()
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
            rc_loss_action: self.params.get_i32("NAV_RCL_ACT").unwrap_or(2),
            geofence_action: self
                .params
                .get_i32("GF_ACTION")
                .unwrap_or(GF_ACTION_DEFAULT),
            disarm_land_s: self.params.f64_or("COM_DISARM_LAND", 2.0),
            datalink_loss_s: self.params.f64_or("COM_DL_LOSS_T", 10.0),
            datalink_loss_action: self.params.get_i32("NAV_DLL_ACT").unwrap_or(0),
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

    /// Wall-clock seconds since start: the mission protocol's retries run on it, since sim time
    /// stands still in lockstep between setpoints.
    fn wall_s(&self) -> f64 {
        self.boot.elapsed().as_secs_f64()
    }

    /// Serves MAVLink FTP with `server` (`gustpilot sim --ftp-root`).
    pub fn serve_ftp(&mut self, server: FtpServer) {
        self.ftp = Some(server);
    }

    /// Polls the time-driven microservices (mission upload retries, FTP's idle sessions, on
    /// wall-clock time).
    pub fn poll(&mut self, out: &mut Vec<Out>) {
        let now = self.wall_s();
        if let Some(ftp) = &mut self.ftp {
            ftp.poll(now);
        }
        out.extend(
            self.mission
                .poll(now)
                .into_iter()
                .map(|msg| Out { to: Dest::All, msg }),
        );
    }

    /// Switches to `mode`: "Mode: ..." when it changes, the navigator's entry into it, a fresh
    /// position controller.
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
        self.pos_ctl.reset();
        self.commander.set_mode(mode);
    }

    /// Disarms (crash, termination, auto-disarm), saying `why` if it was armed.
    fn disarm(&mut self, why: &str, out: &mut Vec<Out>) {
        if self.commander.disarm() {
            self.say(MavSeverity::MAV_SEVERITY_INFO, why, out);
        }
    }

    /// Changes a parameter locally (for tests and the command line).
    pub fn set_param(&mut self, name: &str, value: ParamValue) -> Result<(), BridgeError> {
        self.params
            .set(name, value)
            .map_err(|e| BridgeError::Param(e.to_string()))
    }
}
