//! The autopilot: PX4's behaviour as a MAVLink peer sees it, around one simulated vehicle. Synchronous
//! and clock-free: the vehicle loop ([`crate::vehicle`]) feeds it messages and calls [`Autopilot::tick`]
//! once per controller period; everything it decides uses sim time, so a lockstep run is deterministic.

use std::sync::Arc;

use gustpilot_sim::{
    AttitudeCommand, Command, InitialState, RotorStart, Sim, SimConfig, SimModel, VehicleState,
    WindField,
};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::{UnitQuaternion, Vector3};

use crate::BridgeError;
use crate::codec::{self, AttitudeSetpoint, Incoming, LocalFrame, NedState};
use crate::geo::GeoOrigin;
use crate::mission::{MissionEvent, MissionManager};
pub use crate::mode::FlightMode;
use crate::params::{ParamValue, Params, vehicle_params};
use crate::position::{Gains, PositionController, Target, Vertical, wrap_pi};

/// Heading P gain, 1/s, on top of RotorS's slow yaw-rate loop (critically damped near 0.13).
const YAW_P: f64 = 0.15;

/// The default system id (PX4 SITL instance 0; `gustpilot sim --instance N` is N + 1, as PX4).
pub const SYSTEM_ID: u8 = 1;
/// MAV_COMP_ID_AUTOPILOT1.
pub const COMPONENT_ID: u8 = 1;
/// The simulation-reset command (MAV_CMD_USER_1).
pub const CMD_RESET: u16 = 31010;
/// Manual input older than this is lost (PX4's COM_RC_LOSS_T default), s.
pub const MANUAL_LOSS_S: f64 = 0.5;
/// Stick deflections below this fraction count as centred.
const STICK_DEADBAND: f64 = 0.05;
/// The largest tilt the sticks command in MANUAL and STABILIZED, rad (PX4's MPC_MAN_TILT_MAX, 35 deg).
const MAN_TILT_MAX: f64 = 0.61;
/// The yaw rate of a full yaw stick, rad/s (PX4's MPC_MAN_Y_MAX, 150 deg/s, is more than RotorS's
/// yaw loop follows).
const MAN_YAW_RATE_MAX: f64 = 1.0;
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

struct Stream {
    id: u32,
    default_interval_s: f64,
    interval_s: f64,
    next_s: f64,
}

fn streams(defaults: &[(u32, f64)]) -> Vec<Stream> {
    defaults
        .iter()
        .map(|&(id, hz)| Stream {
            id,
            default_interval_s: 1.0 / hz,
            interval_s: 1.0 / hz,
            next_s: 0.0,
        })
        .collect()
}

/// PX4's GCS-link defaults (Hz), plus WIND_COV.
const GCS_STREAMS: &[(u32, f64)] = &[
    (30, 15.0), // ATTITUDE
    (31, 10.0), // ATTITUDE_QUATERNION
    (33, 5.0),  // GLOBAL_POSITION_INT
    (24, 5.0),  // GPS_RAW_INT
    (32, 1.0),  // LOCAL_POSITION_NED
    (1, 1.0),   // SYS_STATUS
    (245, 1.0), // EXTENDED_SYS_STATE
    (74, 4.0),  // VFR_HUD
    (141, 1.0), // ALTITUDE
    (83, 2.0),  // ATTITUDE_TARGET
    (147, 0.5), // BATTERY_STATUS
    (242, 0.5), // HOME_POSITION
    (231, 1.0), // WIND_COV
    (42, 1.0),  // MISSION_CURRENT
];

/// PX4's onboard-link defaults (Hz), plus what MAVSDK's health checks read.
const OFFBOARD_STREAMS: &[(u32, f64)] = &[
    (105, 50.0), // HIGHRES_IMU
    (30, 100.0), // ATTITUDE
    (31, 50.0),  // ATTITUDE_QUATERNION
    (32, 30.0),  // LOCAL_POSITION_NED
    (331, 30.0), // ODOMETRY
    (33, 50.0),  // GLOBAL_POSITION_INT
    (111, 10.0), // TIMESYNC
    (1, 5.0),    // SYS_STATUS
    (245, 5.0),  // EXTENDED_SYS_STATE
    (2, 1.0),    // SYSTEM_TIME
    (24, 5.0),   // GPS_RAW_INT
    (242, 0.5),  // HOME_POSITION
    (147, 0.5),  // BATTERY_STATUS
    (231, 5.0),  // WIND_COV
    (83, 10.0),  // ATTITUDE_TARGET
    (74, 4.0),   // VFR_HUD
    (42, 1.0),   // MISSION_CURRENT
];

/// What [`Autopilot::handle`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handled {
    /// A valid SET_ATTITUDE_TARGET for this vehicle arrived (the lockstep clock ticks on these).
    pub setpoint: bool,
    /// A command the dialect does not know, addressed to this vehicle: the caller answers it with a raw
    /// COMMAND_ACK (UNSUPPORTED), since the typed message cannot carry its id.
    pub unsupported_command: Option<(u16, MavHeader)>,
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

/// A position / velocity offboard setpoint in the simulator's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PositionSetpoint {
    /// Horizontal position (ENU), or None to fly `velocity_xy`.
    xy: Option<[f64; 2]>,
    /// Horizontal velocity (ENU), when no position is given (None with no position: hold where the
    /// setpoint arrived).
    velocity_xy: Option<[f64; 2]>,
    /// Where the vehicle was when the setpoint arrived (for axes the setpoint leaves free).
    here: Vector3<f64>,
    vertical: Vertical,
    yaw: Option<f64>,
}

/// RTL phases.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
    Land,
}

/// The autopilot and the vehicle it flies.
pub struct Autopilot {
    sim: Sim,
    sim_config: SimConfig,
    field: Option<Arc<WindField>>,
    frame: LocalFrame,
    params: Params,
    mission: MissionManager,
    mode: FlightMode,
    armed: bool,
    failsafe: bool,
    crashed: bool,
    setpoint: Option<AttitudeSetpoint>,
    /// The last SET_POSITION_TARGET_LOCAL_NED, resolved (ENU); flown instead of `setpoint` when it
    /// is the newer one.
    position_setpoint: Option<PositionSetpoint>,
    last_setpoint_s: Option<f64>,
    pos_ctl: PositionController,
    hold_enu: Vector3<f64>,
    hold_yaw: f64,
    home_enu: Vector3<f64>,
    progress: Option<MissionProgress>,
    rtl: RtlPhase,
    was_airborne: bool,
    landed_since_s: Option<f64>,
    armed_since_s: f64,
    prev_vel: Vector3<f64>,
    accel_enu: Vector3<f64>,
    last_cmd: AttitudeCommand,
    streams: [Vec<Stream>; 2],
    seed: u64,
    /// Sim time at which the current episode started (telemetry time keeps running across resets).
    time_offset_s: f64,
    battery_used: f64,
    start_altitude_m: f64,
    seq: u8,
    boot: std::time::Instant,
    texts: TextLimiter,
    sysid: u8,
    /// Where AUTO.TAKEOFF climbs to (ENU z), m.
    takeoff_alt_enu: f64,
    /// Horizontal cruise speed set by DO_CHANGE_SPEED or DO_REPOSITION, m/s (None: MPC_XY_VEL_MAX).
    cruise_speed: Option<f64>,
    /// The mode DO_PAUSE_CONTINUE paused (continue returns to it).
    paused_from: Option<FlightMode>,
    /// While a COMMAND_INT is handled: its x, y (degrees * 1e7 in global frames) and frame.
    int_xy: Option<(i32, i32, MavFrame)>,
    /// The last manual input (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE) and when it came (sim time).
    manual: Option<(codec::ManualInput, f64)>,
    /// The sticks were centred at the previous tick (POSCTL holds where they were released).
    sticks_centred: bool,
    /// Unix time at boot, us: SYSTEM_TIME's Unix time runs on sim time from here (as PX4 lockstep SITL).
    unix_boot_us: u64,
    /// The id of the last chunked STATUSTEXT (0: none yet).
    text_id: u16,
}

/// STATUSTEXT flood control (sim time, so lockstep stays deterministic): the same text again within
/// [`TextLimiter::REPEAT_S`] is dropped, and at most [`TextLimiter::BURST`] texts go out at once,
/// refilled at [`TextLimiter::RATE_HZ`]. Dropped texts are counted.
#[derive(Debug, Clone, Default)]
struct TextLimiter {
    tokens: f64,
    last_s: f64,
    started: bool,
    recent: Vec<(f64, String)>,
    dropped: u64,
}

impl TextLimiter {
    const BURST: f64 = 10.0;
    const RATE_HZ: f64 = 2.0;
    const REPEAT_S: f64 = 1.0;

    fn allow(&mut self, now_s: f64, text: &str) -> bool {
        if !self.started {
            self.started = true;
            self.tokens = Self::BURST;
            self.last_s = now_s;
        }
        let dt = (now_s - self.last_s).max(0.0);
        self.tokens = (self.tokens + dt * Self::RATE_HZ).min(Self::BURST);
        self.last_s = now_s;
        self.recent.retain(|(t, _)| now_s - t < Self::REPEAT_S);
        if self.tokens < 1.0 || self.recent.iter().any(|(_, r)| r == text) {
            self.dropped += 1;
            return false;
        }
        self.tokens -= 1.0;
        self.recent.push((now_s, text.to_owned()));
        true
    }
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
            mode: FlightMode::Hold,
            armed: false,
            failsafe: false,
            crashed: false,
            setpoint: None,
            position_setpoint: None,
            last_setpoint_s: None,
            pos_ctl,
            hold_enu: p0,
            hold_yaw: 0.0,
            home_enu: origin,
            progress: None,
            rtl: RtlPhase::Climb,
            was_airborne: false,
            landed_since_s: None,
            armed_since_s: 0.0,
            prev_vel: Vector3::zeros(),
            accel_enu: Vector3::zeros(),
            last_cmd: AttitudeCommand::default(),
            streams: [streams(GCS_STREAMS), streams(OFFBOARD_STREAMS)],
            seed: config.seed,
            time_offset_s: 0.0,
            battery_used: 0.0,
            start_altitude_m: config.start_altitude_m,
            seq: 0,
            boot: std::time::Instant::now(),
            texts: TextLimiter::default(),
            sysid: config.system_id,
            takeoff_alt_enu: origin.z + 2.5,
            cruise_speed: None,
            paused_from: None,
            int_xy: None,
            manual: None,
            sticks_centred: true,
            unix_boot_us: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros() as u64),
            text_id: 0,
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
        self.mode
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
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
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        base |= match self.mode {
            FlightMode::Offboard => {
                MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
            }
            FlightMode::Position => {
                MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
            }
            FlightMode::Altitude | FlightMode::Stabilized => {
                MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            }
            FlightMode::Manual => MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
            _ => {
                MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
            }
        };
        let system_status = if self.failsafe || self.crashed {
            MavState::MAV_STATE_CRITICAL
        } else if self.armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_HEXAROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status,
            mavlink_version: 3,
        })
    }

    fn say(&mut self, severity: MavSeverity, text: &str, out: &mut Vec<Out>) {
        tracing::info!("STATUSTEXT: {text}");
        let id = if text.len() > 50 {
            self.text_id = self.text_id.wrapping_add(1).max(1);
            self.text_id
        } else {
            0
        };
        for msg in codec::statustext_chunks(severity, text, id) {
            out.push(Out { to: Dest::All, msg });
        }
    }

    fn param_f(&self, name: &str, default: f64) -> f64 {
        self.params.get_f32(name).map_or(default, f64::from)
    }

    /// A MANUAL_CONTROL or RC override arrived within COM_RC_LOSS_T (0.5 s of sim time).
    fn manual_alive(&self) -> bool {
        self.manual
            .is_some_and(|(_, t)| self.time_s() - t <= MANUAL_LOSS_S + 1e-9)
    }

    fn offboard_alive(&self) -> bool {
        let timeout = self.param_f("COM_OF_LOSS_T", 1.0);
        self.last_setpoint_s
            .is_some_and(|t| self.time_s() - t <= timeout + 1e-9)
    }

    /// STATUSTEXTs dropped by the flood control so far.
    pub fn statustexts_dropped(&self) -> u64 {
        self.texts.dropped
    }

    /// Applies the STATUSTEXT flood control to what was appended to `out` after `mark`.
    fn limit_texts(&mut self, out: &mut Vec<Out>, mark: usize) {
        let now = self.time_s();
        let mut i = mark;
        let mut dropped_ids: Vec<u16> = Vec::new();
        while i < out.len() {
            let keep = match &out[i].msg {
                MavMessage::STATUSTEXT(t) if t.chunk_seq > 0 => {
                    // Later chunks of one long text go (or are dropped) with the first.
                    !dropped_ids.contains(&t.id)
                }
                MavMessage::STATUSTEXT(t) => {
                    let text = String::from_utf8_lossy(t.text.as_slice())
                        .trim_end_matches('\0')
                        .to_owned();
                    let ok = self.texts.allow(now, &text);
                    if !ok && t.id != 0 {
                        dropped_ids.push(t.id);
                    }
                    ok
                }
                _ => true,
            };
            if keep {
                i += 1;
            } else {
                out.remove(i);
            }
        }
    }

    /// Handles one received frame from `link`.
    pub fn handle(&mut self, link: LinkId, incoming: Incoming, out: &mut Vec<Out>) -> Handled {
        let mark = out.len();
        let handled = self.handle_inner(link, incoming, out);
        self.limit_texts(out, mark);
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
                    && self.decode_position_target(d).is_some()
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
                        self.setpoint = Some(sp);
                        self.position_setpoint = None;
                        self.last_setpoint_s = Some(self.time_s());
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
                    self.manual = Some((m, self.time_s()));
                }
                false
            }
            MavMessage::RC_CHANNELS_OVERRIDE(d) => {
                if self.addressed(d.target_system, d.target_component)
                    && let Some(m) = codec::decode_rc_override(d)
                {
                    self.manual = Some((m, self.time_s()));
                }
                false
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
                if !self.addressed(d.target_system, d.target_component) {
                    return false;
                }
                match self.decode_position_target(d) {
                    Some(sp) => {
                        self.position_setpoint = Some(sp);
                        self.last_setpoint_s = Some(self.time_s());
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
                        self.progress = None;
                    }
                    Some(MissionEvent::CurrentSet(seq)) => {
                        if let Some(p) = &mut self.progress {
                            p.seq = seq;
                            p.target = None;
                            p.reached = false;
                        }
                    }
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

    fn set_mode(&mut self, mode: FlightMode, out: &mut Vec<Out>) {
        if self.mode != mode {
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mode: {}", mode.name()),
                out,
            );
        }
        let s = *self.sim.state();
        if mode != self.mode || matches!(mode, FlightMode::Hold | FlightMode::Position) {
            self.hold_enu = s.position_enu;
            self.hold_yaw = s.euler_rpy()[2];
        }
        if mode == FlightMode::Rtl {
            self.rtl = RtlPhase::Climb;
        }
        if mode == FlightMode::Takeoff {
            self.takeoff_alt_enu = self.home_enu.z + self.param_f("MIS_TAKEOFF_ALT", 2.5);
        }
        if mode == FlightMode::Mission && self.progress.is_none() {
            self.progress = Some(MissionProgress {
                seq: self.mission.current(),
                target: None,
                landing: false,
                reached: false,
            });
        }
        if mode != FlightMode::Mission {
            self.progress = None;
        }
        self.pos_ctl.reset();
        self.mode = mode;
    }

    /// Enters (or restarts) AUTO.MISSION at the mission's current item.
    fn mode_for_mission_start(&mut self, out: &mut Vec<Out>) {
        if self.mode == FlightMode::Mission {
            self.progress = Some(MissionProgress {
                seq: self.mission.current(),
                target: None,
                landing: false,
                reached: false,
            });
        } else {
            self.set_mode(FlightMode::Mission, out);
        }
    }

    fn arm(&mut self, arm: bool, force: bool, out: &mut Vec<Out>) -> MavResult {
        if arm == self.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if arm {
            if !force {
                if self.crashed {
                    self.say(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arming denied: crash detected, reset the simulation",
                        out,
                    );
                    return MavResult::MAV_RESULT_DENIED;
                }
                if self.mode == FlightMode::Offboard && !self.offboard_alive() {
                    self.say(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arming denied: no offboard setpoints",
                        out,
                    );
                    return MavResult::MAV_RESULT_DENIED;
                }
            }
            self.armed = true;
            self.armed_since_s = self.time_s();
            self.was_airborne = !self.sim.state().on_ground;
            self.landed_since_s = None;
            if self.sim.state().on_ground {
                self.home_enu = self.sim.state().position_enu;
            }
            let s = *self.sim.state();
            self.hold_enu = s.position_enu;
            self.hold_yaw = s.euler_rpy()[2];
            self.pos_ctl.reset();
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                "Armed by external command",
                out,
            );
        } else {
            if !force && !self.sim.state().on_ground {
                self.say(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Disarming denied: not landed",
                    out,
                );
                return MavResult::MAV_RESULT_DENIED;
            }
            self.disarm("Disarmed by external command", out);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn disarm(&mut self, why: &str, out: &mut Vec<Out>) {
        if self.armed {
            self.armed = false;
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
        match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = (p[1] - 21196.0).abs() < 0.5;
                if p[0] == 1.0 {
                    self.arm(true, force, out)
                } else if p[0] == 0.0 {
                    self.arm(false, force, out)
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if !p[0].is_finite() || !(0.0..=255.0).contains(&p[0]) {
                    return MAV_RESULT_DENIED;
                }
                let base = p[0] as u32;
                let mode = if base & 1 == 0 {
                    // Base mode only, as PX4: AUTO -> Mission; MANUAL_INPUT with GUIDED -> POSCTL,
                    // with STABILIZE -> STABILIZED, alone -> MANUAL; anything else changes nothing.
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
                        return MAV_RESULT_ACCEPTED;
                    }
                } else {
                    FlightMode::decode(p[1] as u8, p[2] as u8)
                };
                if matches!(mode, Some(FlightMode::Manual | FlightMode::Stabilized))
                    && !self.manual_alive()
                {
                    self.say(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Mode not available: no manual control input",
                        out,
                    );
                    return MAV_RESULT_DENIED;
                }
                let Some(mode) = mode else {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Mode not available on this vehicle (no RC)",
                        out,
                    );
                    return MAV_RESULT_DENIED;
                };
                if mode == FlightMode::Offboard && !self.offboard_alive() {
                    self.say(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Switching to Offboard is currently not available: no setpoints",
                        out,
                    );
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
                self.failsafe = false;
                self.set_mode(mode, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if p[6].is_infinite() {
                    return MAV_RESULT_DENIED;
                }
                self.failsafe = false;
                self.set_mode(FlightMode::Takeoff, out);
                // param7: the altitude AMSL (NaN: MIS_TAKEOFF_ALT above home); never below
                // MIS_TAKEOFF_ALT above home, as PX4.
                let min = self.home_enu.z + self.param_f("MIS_TAKEOFF_ALT", 2.5);
                if p[6].is_finite() {
                    let wanted = self.frame.origin_enu.z + f64::from(p[6]) - self.frame.geo.alt_m;
                    if wanted < min - 0.1 {
                        self.say(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!(
                                "Using minimum takeoff altitude: {:.2} m",
                                self.param_f("MIS_TAKEOFF_ALT", 2.5)
                            ),
                            out,
                        );
                    }
                    self.takeoff_alt_enu = wanted.max(min);
                }
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.set_mode(FlightMode::Land, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_REPOSITION => self.reposition(&p, out),
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                // param1: 0 airspeed, 1 ground speed (both the horizontal speed of a multicopter);
                // param2: m/s, -1 the default, -2 unchanged.
                let (kind, speed) = (p[0], p[1]);
                if !(kind == 0.0 || kind == 1.0) {
                    return MAV_RESULT_UNSUPPORTED;
                }
                if speed == -1.0 {
                    self.cruise_speed = None;
                } else if speed == -2.0 {
                } else if speed.is_finite() && speed > 0.0 {
                    self.cruise_speed = Some(f64::from(speed));
                } else {
                    return MAV_RESULT_DENIED;
                }
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => {
                if p[0] == 0.0 {
                    // Pause: hold where it is (PX4: AUTO.LOITER).
                    if !self.armed || self.sim.state().on_ground {
                        return MAV_RESULT_DENIED;
                    }
                    if matches!(
                        self.mode,
                        FlightMode::Mission
                            | FlightMode::Rtl
                            | FlightMode::Land
                            | FlightMode::Takeoff
                    ) {
                        self.paused_from = Some(self.mode);
                    }
                    self.set_mode(FlightMode::Hold, out);
                    MAV_RESULT_ACCEPTED
                } else if p[0] == 1.0 {
                    match self.paused_from.take() {
                        Some(FlightMode::Mission) if self.mode == FlightMode::Hold => {
                            self.set_mode(FlightMode::Mission, out);
                            MAV_RESULT_ACCEPTED
                        }
                        Some(m) if self.mode == FlightMode::Hold => {
                            self.set_mode(m, out);
                            MAV_RESULT_ACCEPTED
                        }
                        _ => MAV_RESULT_DENIED,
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
                if let Some(pr) = &mut self.progress {
                    pr.seq = seq;
                    pr.target = None;
                    pr.reached = false;
                }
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
                    self.progress = None;
                    out.push(Out {
                        to: Dest::All,
                        msg: self.mission.mission_current_msg(),
                    });
                } else if !(first.is_nan() || first == -1.0) {
                    return MAV_RESULT_DENIED;
                }
                if self.mode == FlightMode::Mission {
                    self.progress = None;
                    self.pos_ctl.reset();
                }
                self.mode_for_mission_start(out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                out.push(Out {
                    to: Dest::Reply(link),
                    msg: self.home_position(),
                });
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0 && p[1].is_finite()) {
                    return MAV_RESULT_DENIED;
                }
                let id = p[0] as u32;
                let interval_us = p[1];
                let Some(stream) = self.streams[link as usize].iter_mut().find(|s| s.id == id)
                else {
                    return if self.message(id).is_some() {
                        // Known but not a stream of this link: add it.
                        if interval_us > 0.0 {
                            self.streams[link as usize].push(Stream {
                                id,
                                default_interval_s: f64::INFINITY,
                                interval_s: f64::from(interval_us) * 1e-6,
                                next_s: 0.0,
                            });
                        }
                        MAV_RESULT_ACCEPTED
                    } else {
                        MAV_RESULT_UNSUPPORTED
                    };
                };
                stream.interval_s = if interval_us < 0.0 {
                    f64::INFINITY
                } else if interval_us == 0.0 {
                    stream.default_interval_s
                } else {
                    f64::from(interval_us) * 1e-6
                };
                stream.next_s = 0.0;
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0) {
                    return MAV_RESULT_DENIED;
                }
                let id = p[0] as u32;
                let interval_us = if id == 0 {
                    1_000_000 // HEARTBEAT, on wall time
                } else {
                    match self.streams[link as usize].iter().find(|s| s.id == id) {
                        Some(s) if s.interval_s.is_finite() => {
                            (s.interval_s * 1e6).round().min(f64::from(i32::MAX)) as i32
                        }
                        Some(_) => -1,
                        None if self.message(id).is_some() => -1,
                        None => 0,
                    }
                };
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

    /// Whether USER_1's parameters make a reset: each one NaN (the default) or finite, the position
    /// inside the flight envelope and not below the ground, the seed a whole number below 2^24.
    fn check_reset(&self, p: &[f32; 7]) -> Result<(), String> {
        for (i, v) in p.iter().take(5).enumerate() {
            if v.is_infinite() {
                return Err(format!("param{} is infinite", i + 1));
            }
        }
        let or0 = |v: f32| if v.is_nan() { 0.0 } else { f64::from(v) };
        let (n, e, d) = (or0(p[0]), or0(p[1]), or0(p[2]));
        if (n * n + e * e + d * d).sqrt() >= RESET_MAX_DISTANCE_M {
            return Err(format!(
                "position ({n:.0}, {e:.0}, {d:.0}) m is {RESET_MAX_DISTANCE_M:.0} m or more from home"
            ));
        }
        if d > 0.0 {
            return Err(format!("down = {d} m is below the ground"));
        }
        let seed = p[4];
        let whole_below_2_24 = (0.0..16_777_216.0).contains(&seed) && seed.fract() == 0.0;
        if !seed.is_nan() && !whole_below_2_24 {
            return Err(format!("seed {seed} is not a whole number in [0, 2^24)"));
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
                        Err(_) => return,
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
            // NED yaw psi (clockwise from north) is ENU yaw pi/2 - psi.
            yaw_rad: std::f64::consts::FRAC_PI_2 - yaw_ned,
            velocity_enu: [0.0; 3],
            rotors: if self.armed {
                RotorStart::Hover
            } else {
                RotorStart::Stopped
            },
        };
        self.time_offset_s += elapsed;
        // The offboard timer needs no adjustment: time_s() runs on across resets.
        if self.sim.reset(&init, self.seed).is_err() {
            return;
        }
        self.crashed = false;
        self.failsafe = false;
        self.battery_used = 0.0;
        self.was_airborne = !self.sim.state().on_ground;
        self.landed_since_s = None;
        self.prev_vel = Vector3::zeros();
        self.accel_enu = Vector3::zeros();
        let s = *self.sim.state();
        self.hold_enu = s.position_enu;
        self.hold_yaw = s.euler_rpy()[2];
        self.pos_ctl.reset();
        self.progress = None;
        if self.mode == FlightMode::Mission {
            self.progress = Some(MissionProgress {
                seq: self.mission.current(),
                target: None,
                landing: false,
                reached: false,
            });
        }
    }

    /// The horizontal speed limit of Hold, Mission, RTL and DO_REPOSITION, m/s.
    fn cruise_speed(&self) -> f64 {
        let max = self.param_f("MPC_XY_VEL_MAX", 5.0);
        self.cruise_speed.map_or(max, |v| v.min(max))
    }

    /// SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) as a setpoint, if its used fields are
    /// finite: x/y/z position (type_mask bits 0-2 clear), else vx/vy/vz (bits 3-5), yaw (bit 10).
    /// Accelerations, forces and the yaw rate are ignored.
    fn decode_position_target(
        &self,
        d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) -> Option<PositionSetpoint> {
        if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
            return None;
        }
        let m = d.type_mask.bits();
        let used = |bit: u16| m & bit == 0;
        let fin = |v: f32| v.is_finite().then_some(f64::from(v));
        let here = self.sim.state().position_enu;
        let xy = if used(1) && used(2) {
            let ned = Vector3::new(fin(d.x)?, fin(d.y)?, 0.0);
            let enu = self.frame.position_enu(&ned);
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
            let z = self
                .frame
                .position_enu(&Vector3::new(0.0, 0.0, fin(d.z)?))
                .z;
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
            // NED yaw psi (clockwise from north) is ENU yaw pi/2 - psi.
            Some(wrap_pi(std::f64::consts::FRAC_PI_2 - fin(d.yaw)?))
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

    fn offboard_position_target(&self, sp: &PositionSetpoint) -> Target {
        Target {
            xy: sp.xy.unwrap_or([sp.here.x, sp.here.y]),
            vertical: sp.vertical,
            yaw_rad: sp.yaw,
            max_speed_xy: self.param_f("MPC_XY_VEL_MAX", 5.0),
            xy_velocity: sp.velocity_xy,
        }
    }

    /// DO_REPOSITION: fly to (lat, lon, alt AMSL) in Hold and stay there; NaN keeps the current
    /// coordinate; param1 the ground speed (-1 or NaN: unchanged), param4 the yaw (NaN: unchanged).
    fn reposition(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if !self.armed || self.sim.state().on_ground {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: not flying",
                out,
            );
            return MavResult::MAV_RESULT_DENIED;
        }
        let here = self.sim.state().position_enu;
        let (lat, lon) = match self.int_xy {
            Some((x, y, _)) if x != 0 || y != 0 => (f64::from(x) * 1e-7, f64::from(y) * 1e-7),
            Some(_) => (f64::NAN, f64::NAN),
            None => (f64::from(p[4]), f64::from(p[5])),
        };
        if lat.is_infinite() || lon.is_infinite() || p[6].is_infinite() || p[3].is_infinite() {
            return MavResult::MAV_RESULT_DENIED;
        }
        if lat.is_finite() != lon.is_finite() || lat.abs() > 90.0 || lon.abs() > 180.0 {
            return MavResult::MAV_RESULT_DENIED;
        }
        let mut target = here;
        if lat.is_finite() {
            let ned = self.frame.geo.to_local_ned(lat, lon, self.frame.geo.alt_m);
            let enu = self.frame.position_enu(&Vector3::new(ned[0], ned[1], 0.0));
            target.x = enu.x;
            target.y = enu.y;
        }
        let relative = matches!(
            self.int_xy,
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
                self.frame.origin_enu.z + f64::from(p[6]) - self.frame.geo.alt_m
            };
        }
        if (target - self.frame.origin_enu).norm() >= RESET_MAX_DISTANCE_M
            || target.z < self.frame.origin_enu.z
        {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: outside the flight envelope",
                out,
            );
            return MavResult::MAV_RESULT_DENIED;
        }
        if p[0].is_finite() && p[0] > 0.0 {
            self.cruise_speed = Some(f64::from(p[0]));
        }
        let yaw = if p[3].is_finite() {
            Some(wrap_pi(std::f64::consts::FRAC_PI_2 - f64::from(p[3])))
        } else {
            None
        };
        self.failsafe = false;
        self.set_mode(FlightMode::Hold, out);
        self.hold_enu = target;
        if let Some(y) = yaw {
            self.hold_yaw = y;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn hold_target(&self) -> Target {
        Target {
            xy: [self.hold_enu.x, self.hold_enu.y],
            vertical: Vertical::Altitude(self.hold_enu.z),
            yaw_rad: Some(self.hold_yaw),
            max_speed_xy: self.cruise_speed(),
            xy_velocity: None,
        }
    }

    /// The low-level command for the current mode (motors off when disarmed).
    fn control(&mut self, out: &mut Vec<Out>) -> Command {
        if !self.armed {
            return Command::STOP;
        }
        let s = *self.sim.state();
        let dt = self.tick_s();
        let vmax = self.cruise_speed();
        let land_speed = self.param_f("MPC_LAND_SPEED", 0.7);
        let target = match self.mode {
            FlightMode::Offboard => {
                if self.offboard_alive() {
                    match self.position_setpoint {
                        Some(sp) => self.offboard_position_target(&sp),
                        None => return Command::Attitude(self.offboard_command()),
                    }
                } else {
                    self.offboard_lost(out);
                    return self.control(out);
                }
            }
            FlightMode::Manual | FlightMode::Stabilized => {
                match self.manual.filter(|_| self.manual_alive()) {
                    Some((m, _)) => return Command::Attitude(self.manual_attitude(&m)),
                    None => {
                        self.failsafe = true;
                        self.say(
                            MavSeverity::MAV_SEVERITY_CRITICAL,
                            "Failsafe activated: manual control lost, holding position",
                            out,
                        );
                        self.set_mode(FlightMode::Hold, out);
                        return self.control(out);
                    }
                }
            }
            FlightMode::Position | FlightMode::Altitude => self.manual_position_target(),
            FlightMode::Hold => self.hold_target(),
            FlightMode::Takeoff => {
                let alt = self.takeoff_alt_enu;
                if (s.position_enu.z - alt).abs() < 0.2 && s.velocity_enu.z.abs() < 0.3 {
                    self.say(MavSeverity::MAV_SEVERITY_INFO, "Takeoff complete", out);
                    self.hold_enu = Vector3::new(self.hold_enu.x, self.hold_enu.y, alt);
                    self.mode = FlightMode::Hold;
                }
                Target {
                    vertical: Vertical::Altitude(alt),
                    ..self.hold_target()
                }
            }
            FlightMode::Land => Target {
                vertical: Vertical::Speed(-land_speed),
                ..self.hold_target()
            },
            FlightMode::Rtl => {
                let alt = self.home_enu.z + self.param_f("RTL_RETURN_ALT", 10.0);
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
                            ..self.hold_target()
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
            FlightMode::Mission => match self.mission_target(out) {
                Some(t) => t,
                None => self.hold_target(),
            },
        };
        Command::Attitude(self.pos_ctl.update(&s, &target, dt))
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

    /// POSCTL / ALTCTL: sticks fly velocities (forward/right up to the cruise speed, climb and
    /// descent up to 3 / 1.5 m/s, yaw rate); centred sticks (or no input) hold position, captured
    /// where they were released.
    fn manual_position_target(&mut self) -> Target {
        let Some((m, _)) = self.manual.filter(|_| self.manual_alive()) else {
            self.sticks_centred = true;
            return self.hold_target();
        };
        let s = *self.sim.state();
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
                self.hold_enu = s.position_enu;
                self.hold_yaw = s.euler_rpy()[2];
            }
            self.sticks_centred = true;
            return self.hold_target();
        }
        self.sticks_centred = false;
        let heading = s.euler_rpy()[2];
        let v = self.cruise_speed();
        // Body forward / right in ENU about the heading (ENU yaw from east, counter-clockwise).
        let (sh, ch) = heading.sin_cos();
        let vel = [v * (fwd * ch + right * sh), v * (fwd * sh - right * ch)];
        self.hold_yaw = wrap_pi(self.hold_yaw - yaw * MAN_YAW_RATE_MAX * self.tick_s());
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

    fn offboard_command(&self) -> AttitudeCommand {
        let sp = self.setpoint.unwrap_or(AttitudeSetpoint {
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

    fn offboard_lost(&mut self, out: &mut Vec<Out>) {
        let action = self.params.get_i32("COM_OBL_RC_ACT").unwrap_or(0);
        let (mode, text) = match action {
            3 => (
                Some(FlightMode::Rtl),
                "Failsafe activated: offboard signal lost, returning",
            ),
            4 => (
                Some(FlightMode::Land),
                "Failsafe activated: offboard signal lost, landing",
            ),
            6 | 7 => (None, "Failsafe activated: offboard signal lost, disarming"),
            _ => (
                Some(FlightMode::Hold),
                "Failsafe activated: offboard signal lost, holding position",
            ),
        };
        self.failsafe = true;
        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, text, out);
        match mode {
            Some(m) => self.set_mode(m, out),
            None => {
                self.set_mode(FlightMode::Hold, out);
                self.armed = false;
            }
        }
    }

    /// The position target of the current mission item; advances through reached items.
    fn mission_target(&mut self, out: &mut Vec<Out>) -> Option<Target> {
        let items = self.mission.items().to_vec();
        let mut progress = self.progress?;
        let s = *self.sim.state();
        let acc_rad = self.param_f("NAV_ACC_RAD", 2.0);
        let vmax = self.cruise_speed();
        let land_speed = self.param_f("MPC_LAND_SPEED", 0.7);
        loop {
            let Some(item) = items.get(progress.seq as usize) else {
                // Past the last item: hold there.
                self.progress = None;
                self.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Mission finished, holding",
                    out,
                );
                self.set_mode(FlightMode::Hold, out);
                return None;
            };
            let target = match progress.target {
                Some(t) => t,
                None => {
                    let t = self.item_position(item, &s);
                    progress.target = Some(t);
                    progress.landing = item.command == MavCmd::MAV_CMD_NAV_LAND;
                    t
                }
            };
            if progress.reached && item.command == MavCmd::MAV_CMD_NAV_LAND {
                // Touched down: keep pushing down at the land speed over the landing point (no hold
                // target from the air: that would lift off again) until the land detector disarms.
                self.progress = Some(progress);
                return Some(Target {
                    xy: [target.x, target.y],
                    vertical: Vertical::Speed(-land_speed),
                    yaw_rad: None,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                });
            }
            let reached = match item.command {
                MavCmd::MAV_CMD_NAV_TAKEOFF => (s.position_enu.z - target.z).abs() < 0.5,
                MavCmd::MAV_CMD_NAV_WAYPOINT => {
                    (s.position_enu.xy() - target.xy()).norm() < acc_rad
                        && (s.position_enu.z - target.z).abs() < 1.0
                }
                MavCmd::MAV_CMD_NAV_LAND => s.on_ground,
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                    self.mission.set_current(progress.seq);
                    self.progress = None;
                    self.set_mode(FlightMode::Rtl, out);
                    return None;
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
                return Some(Target {
                    xy: [target.x, target.y],
                    vertical,
                    yaw_rad: None,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                });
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
                self.mission.set_current(progress.seq);
                out.push(Out {
                    to: Dest::All,
                    msg: self.mission.mission_current_msg(),
                });
            }
        }
    }

    fn item_position(&self, item: &MISSION_ITEM_INT_DATA, s: &VehicleState) -> Vector3<f64> {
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
            let ned = self.frame.geo.to_local_ned(
                f64::from(item.x) * 1e-7,
                f64::from(item.y) * 1e-7,
                self.frame.geo.alt_m,
            );
            let enu = self.frame.position_enu(&Vector3::new(ned[0], ned[1], 0.0));
            [enu.x, enu.y]
        } else {
            [here.x, here.y]
        };
        let z = if !item.z.is_finite() || (item.command == MavCmd::MAV_CMD_NAV_LAND) {
            here.z
        } else if relative {
            self.home_enu.z + f64::from(item.z)
        } else if global {
            self.frame.origin_enu.z + f64::from(item.z) - self.frame.geo.alt_m
        } else {
            here.z
        };
        Vector3::new(xy[0], xy[1], z)
    }

    /// One controller tick: mode logic, one simulator tick, events. Telemetry is separate
    /// ([`Autopilot::telemetry`]).
    pub fn tick(&mut self, out: &mut Vec<Out>) {
        let mark = out.len();
        self.tick_inner(out);
        self.limit_texts(out, mark);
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
            self.crashed = true;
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
        if self.armed && (tilt_cos < 0.0 || far) {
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
            self.crashed = true;
            self.disarm("Disarmed: flight termination", out);
        }
        if !s.on_ground {
            self.was_airborne = true;
            self.landed_since_s = None;
        } else if self.armed {
            let t = self.time_s();
            let since = *self.landed_since_s.get_or_insert(t);
            let landed_for = t - since;
            let after_flight = self.was_airborne && self.mode != FlightMode::Offboard;
            let preflight_idle = !self.was_airborne
                && matches!(
                    self.mode,
                    FlightMode::Hold
                        | FlightMode::Position
                        | FlightMode::Altitude
                        | FlightMode::Land
                )
                && t - self.armed_since_s > 10.0;
            if (after_flight && landed_for >= self.param_f("COM_DISARM_LAND", 2.0))
                || preflight_idle
            {
                self.disarm("Disarmed by auto disarm on land", out);
                if self.mode == FlightMode::Mission && self.progress.is_some_and(|p| p.reached) {
                    // A mission that landed is over: the next MISSION_START flies it from the top.
                    self.mission.set_current(0);
                }
                if self.mode == FlightMode::Mission || self.mode == FlightMode::Rtl {
                    self.set_mode(FlightMode::Hold, out);
                }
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

    /// Appends the streams of every link that are due at the current sim time, each at most once.
    pub fn telemetry(&mut self, out: &mut Vec<Out>) {
        self.telemetry_except(out, None);
    }

    /// Lockstep: the due streams, then ODOMETRY last on `link` as the end-of-step marker (its own
    /// stream on that link is folded into the marker, so it comes once).
    pub fn lockstep_telemetry(&mut self, link: LinkId, out: &mut Vec<Out>) {
        self.telemetry_except(out, Some((link, 331)));
        out.push(Out {
            to: Dest::Link(link),
            msg: self.odometry(),
        });
    }

    fn telemetry_except(&mut self, out: &mut Vec<Out>, skip: Option<(LinkId, u32)>) {
        let t = self.time_s();
        for link in [LinkId::Gcs, LinkId::Offboard] {
            let mut due = Vec::new();
            for s in self.streams[link as usize].iter_mut() {
                if s.interval_s.is_finite() && t + 1e-9 >= s.next_s {
                    due.push(s.id);
                    s.next_s = if s.next_s + s.interval_s > t {
                        s.next_s + s.interval_s
                    } else {
                        t + s.interval_s
                    };
                }
            }
            for id in due {
                if skip == Some((link, id)) {
                    continue;
                }
                if let Some(msg) = self.message(id) {
                    out.push(Out {
                        to: Dest::Link(link),
                        msg,
                    });
                }
            }
        }
    }

    /// ODOMETRY now, as the lockstep end-of-step marker.
    pub fn odometry(&self) -> MavMessage {
        self.ned().odometry()
    }

    fn home_position(&self) -> MavMessage {
        let (lat, lon, alt) = self.frame.global(&self.home_enu);
        let h = self.frame.position_ned(&self.home_enu);
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: (alt * 1e3).round() as i32,
            x: h.x as f32,
            y: h.y as f32,
            z: h.z as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: 0.0,
            approach_y: 0.0,
            approach_z: 0.0,
            time_usec: (self.time_s() * 1e6) as u64,
        })
    }

    /// The message with MAVLink id `id`, built from the current state, if the vehicle produces it.
    pub fn message(&self, id: u32) -> Option<MavMessage> {
        let n = self.ned();
        let home_alt = self.frame.global(&self.home_enu).2;
        let max_thrust = self.sim_config.airframe.max_thrust_n();
        Some(match id {
            0 => self.heartbeat(),
            1 => self.sys_status(),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.unix_boot_us + n.time_usec,
                time_boot_ms: n.time_boot_ms,
            }),
            24 => n.gps_raw_int(),
            30 => n.attitude(),
            31 => n.attitude_quaternion(),
            32 => n.local_position_ned(),
            33 => n.global_position_int(home_alt),
            42 => self.mission.mission_current_msg(),
            74 => n.vfr_hud(self.last_cmd.thrust_n / max_thrust),
            83 => self.attitude_target(n.time_boot_ms, max_thrust),
            105 => n.highres_imu(),
            111 => MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: (self.time_s() * 1e9) as i64,
                target_system: 0,
                target_component: 0,
            }),
            141 => n.altitude(home_alt),
            147 => self.battery_status(),
            148 => autopilot_version(),
            231 => n.wind_cov(),
            242 => self.home_position(),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: self.landed_state(),
            }),
            331 => n.odometry(),
            _ => return None,
        })
    }

    fn landed_state(&self) -> MavLandedState {
        let s = self.sim.state();
        if s.on_ground {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else if self.mode == FlightMode::Takeoff {
            MavLandedState::MAV_LANDED_STATE_TAKEOFF
        } else if self.mode == FlightMode::Land
            || (self.mode == FlightMode::Rtl && self.rtl == RtlPhase::Land)
            || self.progress.is_some_and(|p| p.landing)
        {
            MavLandedState::MAV_LANDED_STATE_LANDING
        } else {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        }
    }

    fn attitude_target(&self, time_boot_ms: u32, max_thrust: f64) -> MavMessage {
        let c = &self.last_cmd;
        let q_enu =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.state().euler_rpy()[2])
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), c.roll_rad)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), c.pitch_rad);
        let q = gustpilot_sim::frames::attitude_enu_flu_to_ned_frd(&q_enu);
        let qc = q.quaternion();
        MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
            time_boot_ms,
            q: [qc.w as f32, qc.i as f32, qc.j as f32, qc.k as f32],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: -c.yaw_rate_rad_s as f32,
            thrust: (c.thrust_n / max_thrust) as f32,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(0x03),
        })
    }

    fn sys_status(&self) -> MavMessage {
        use MavSysStatusSensor as S;
        let present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S::MAV_SYS_STATUS_SENSOR_3D_MAG
            | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | S::MAV_SYS_STATUS_SENSOR_GPS
            | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | S::MAV_SYS_STATUS_AHRS
            | S::MAV_SYS_STATUS_SENSOR_BATTERY
            | S::MAV_SYS_STATUS_PREARM_CHECK;
        // No fence here; but MAVProxy announces a "fence breach" whenever the GEOFENCE health bit is
        // clear, so it is reported healthy (not present).
        let mut health = present | S::MAV_SYS_STATUS_GEOFENCE;
        if self.crashed {
            health.remove(S::MAV_SYS_STATUS_PREARM_CHECK);
        }
        let (voltage, remaining) = self.battery();
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            onboard_control_sensors_enabled: present,
            onboard_control_sensors_health: health,
            load: 250,
            voltage_battery: (voltage * 1e3) as u16,
            current_battery: -1,
            drop_rate_comm: 0,
            errors_comm: 0,
            errors_count1: 0,
            errors_count2: 0,
            errors_count3: 0,
            errors_count4: 0,
            battery_remaining: (remaining * 100.0) as i8,
            onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
            onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
            onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
        })
    }

    /// Voltage (V) and remaining charge (0..1): a 4S pack draining with thrust, held at 50 % or more
    /// like PX4 SITL's simulated battery, full again after a reset.
    fn battery(&self) -> (f64, f64) {
        let remaining = 1.0 - self.battery_used;
        (4.0 * (3.5 + 0.7 * remaining), remaining)
    }

    fn battery_status(&self) -> MavMessage {
        let (v, remaining) = self.battery();
        let mut voltages = [u16::MAX; 10];
        for c in voltages.iter_mut().take(4) {
            *c = (v / 4.0 * 1e3) as u16;
        }
        MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            current_consumed: (self.battery_used * 5000.0) as i32,
            energy_consumed: -1,
            temperature: i16::MAX,
            voltages,
            current_battery: -1,
            id: 0,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: (remaining * 100.0) as i8,
            time_remaining: 0,
            charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            voltages_ext: [0; 4],
            mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
            fault_bitmask: MavBatteryFault::empty(),
        })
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

/// AUTOPILOT_VERSION as PX4 1.15 describes itself.
pub fn autopilot_version() -> MavMessage {
    use MavProtocolCapability as C;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        uid: 0x6775_7374_7069_6c74, // "gustpilt"
        flight_sw_version: (1 << 24) | (15 << 16) | 255,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}
