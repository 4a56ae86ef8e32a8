//! The client side: what a controller process uses to fly a MAVLink vehicle (ours, or a real PX4) on
//! the offboard link. Blocking, on a plain UDP socket, so that synchronous control loops (and the
//! learning code) can use it without an async runtime.
//!
//! It knows nothing about the simulator: it listens where the vehicle sends (PX4 SITL: 14540+N),
//! waits for a heartbeat, answers to whoever sent it, and speaks only standard MAVLink (plus the
//! documented simulation-reset command, which a real PX4 answers UNSUPPORTED).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::UnitQuaternion;

use crate::link::codec::{self, Incoming};
use crate::mode::FlightMode;

/// Client errors.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// A socket operation failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// Nothing arrived in time.
    #[error("timed out after {timeout_s:.1} s waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// How long, s.
        timeout_s: f64,
    },
    /// The vehicle refused a command.
    #[error("command {command:?} refused: {result:?}")]
    Refused {
        /// The command.
        command: MavCmd,
        /// The vehicle's answer.
        result: MavResult,
    },
    /// Nothing to send to yet (no heartbeat seen).
    #[error("no vehicle heard yet")]
    NoVehicle,
}

/// The latest telemetry the client has seen.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// Last HEARTBEAT of the vehicle.
    pub heartbeat: Option<HEARTBEAT_DATA>,
    /// Last ODOMETRY.
    pub odometry: Option<ODOMETRY_DATA>,
    /// When the last ODOMETRY arrived.
    pub odometry_at: Option<Instant>,
    /// Last LOCAL_POSITION_NED.
    pub local_position: Option<LOCAL_POSITION_NED_DATA>,
    /// Last WIND_COV.
    pub wind: Option<WIND_COV_DATA>,
    /// STATUSTEXTs received, oldest first (at most the last 100).
    pub statustexts: Vec<String>,
}

/// A MAVLink client on one UDP socket.
pub struct Client {
    sock: UdpSocket,
    vehicle: Option<SocketAddr>,
    target_system: u8,
    target_component: u8,
    /// Whether `target_system` came from the vehicle's HEARTBEAT (it is 1 until then).
    locked: bool,
    seq: u8,
    /// What the vehicle has reported.
    pub telemetry: Telemetry,
    rx: Vec<u8>,
    tx: Vec<u8>,
    queue: std::collections::VecDeque<MavMessage>,
    started: Instant,
}

/// Our identity: an onboard companion computer (MAV_COMP_ID_ONBOARD_COMPUTER).
const SOURCE: (u32, u8) = (1, 191);

impl Client {
    /// Listens on `listen` (where the vehicle sends, e.g. 127.0.0.1:14540).
    pub fn bind(listen: SocketAddr) -> Result<Self, ClientError> {
        let sock = UdpSocket::bind(listen).map_err(|e| ClientError::Io {
            context: format!("binding {listen}"),
            source: e,
        })?;
        Ok(Self {
            sock,
            vehicle: None,
            target_system: 1,
            target_component: 1,
            locked: false,
            seq: 0,
            telemetry: Telemetry::default(),
            rx: vec![0; 65_536],
            tx: Vec::with_capacity(300),
            queue: Default::default(),
            started: Instant::now(),
        })
    }

    /// Also sends to `addr` from the start (to reach a vehicle that does not send first).
    pub fn with_vehicle(mut self, addr: SocketAddr) -> Self {
        self.vehicle = Some(addr);
        self
    }

    /// The local address the client listens on.
    pub fn local_addr(&self) -> Result<SocketAddr, ClientError> {
        self.sock
            .local_addr()
            .map_err(Self::io("reading the local address"))
    }

    /// The vehicle's system id: from its HEARTBEAT once heard (1 before).
    pub fn target_system(&self) -> u8 {
        self.target_system
    }

    /// Where the vehicle's datagrams come from, once heard.
    pub fn vehicle_addr(&self) -> Option<SocketAddr> {
        self.vehicle
    }

    fn io(context: &str) -> impl FnOnce(std::io::Error) -> ClientError + '_ {
        move |e| ClientError::Io {
            context: context.to_owned(),
            source: e,
        }
    }

    /// Sends one message to the vehicle.
    pub fn send(&mut self, msg: &MavMessage) -> Result<(), ClientError> {
        let to = self.vehicle.ok_or(ClientError::NoVehicle)?;
        self.tx.clear();
        let header = MavHeader {
            system_id: SOURCE.0,
            component_id: SOURCE.1,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        codec::encode(header, msg, &mut self.tx);
        self.sock
            .send_to(&self.tx, to)
            .map_err(Self::io("sending to the vehicle"))?;
        Ok(())
    }

    /// The next message from the vehicle within `timeout`, or None.
    pub fn recv(&mut self, timeout: Duration) -> Result<Option<MavMessage>, ClientError> {
        if let Some(m) = self.queue.pop_front() {
            return Ok(Some(m));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.sock
                .set_read_timeout(Some(left.max(Duration::from_micros(100))))
                .map_err(Self::io("setting a timeout"))?;
            let (n, from) = match self.sock.recv_from(&mut self.rx) {
                Ok(r) => r,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None);
                }
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(Self::io("receiving")(e)),
            };
            let mut frames = Vec::new();
            codec::parse_datagram(&self.rx[..n], &mut frames);
            for f in frames {
                let Incoming::Message(h, m) = f else { continue };
                if let MavMessage::HEARTBEAT(hb) = &m {
                    let autopilot = hb.mavtype != MavType::MAV_TYPE_GCS
                        && hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID;
                    // The vehicle is the first autopilot heard (PX4 SITL: system id instance + 1);
                    // it may change its id (MAV_SYS_ID) from the same address.
                    if autopilot && (!self.locked || self.vehicle == Some(from)) {
                        self.target_system = h.system_id as u8;
                        self.locked = true;
                    }
                }
                if self.locked && h.system_id != u32::from(self.target_system) {
                    continue;
                }
                if let MavMessage::HEARTBEAT(hb) = &m {
                    if hb.mavtype == MavType::MAV_TYPE_GCS || !self.locked {
                        continue;
                    }
                    self.vehicle.get_or_insert(from);
                    self.target_component = h.component_id;
                    self.telemetry.heartbeat = Some(hb.clone());
                }
                self.observe(&m);
                self.queue.push_back(m);
            }
            if let Some(m) = self.queue.pop_front() {
                return Ok(Some(m));
            }
        }
    }

    fn observe(&mut self, m: &MavMessage) {
        let t = &mut self.telemetry;
        match m {
            MavMessage::ODOMETRY(o) => {
                t.odometry = Some(o.clone());
                t.odometry_at = Some(Instant::now());
            }
            MavMessage::LOCAL_POSITION_NED(p) => t.local_position = Some(p.clone()),
            MavMessage::WIND_COV(w) => t.wind = Some(w.clone()),
            MavMessage::STATUSTEXT(s) => {
                let text = s
                    .text
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_owned();
                if t.statustexts.len() >= 100 {
                    t.statustexts.remove(0);
                }
                t.statustexts.push(text);
            }
            _ => {}
        }
    }

    /// Waits for the first message matching `pick`.
    pub fn wait_for<T>(
        &mut self,
        what: &str,
        timeout: Duration,
        mut pick: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Result<T, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout {
                    what: what.to_owned(),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            if let Some(m) = self.recv(left)?
                && let Some(t) = pick(&m)
            {
                return Ok(t);
            }
        }
    }

    /// Waits for the vehicle's heartbeat.
    pub fn wait_heartbeat(&mut self, timeout: Duration) -> Result<HEARTBEAT_DATA, ClientError> {
        self.wait_for("a heartbeat", timeout, |m| match m {
            MavMessage::HEARTBEAT(h) if h.mavtype != MavType::MAV_TYPE_GCS => Some(h.clone()),
            _ => None,
        })
    }

    /// Sends COMMAND_LONG and waits for its COMMAND_ACK; a refusal is an error.
    pub fn command(
        &mut self,
        command: MavCmd,
        params: [f32; 7],
        timeout: Duration,
    ) -> Result<(), ClientError> {
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
            command,
            target_system: self.target_system,
            target_component: self.target_component,
            confirmation: 0,
        });
        self.send(&msg)?;
        let result = self.wait_for(
            &format!("the COMMAND_ACK of {command:?}"),
            timeout,
            |m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                _ => None,
            },
        )?;
        if result == MavResult::MAV_RESULT_ACCEPTED {
            Ok(())
        } else {
            Err(ClientError::Refused { command, result })
        }
    }

    /// Reads one parameter by name (the raw f32 field; INT32 parameters are bytewise-encoded).
    pub fn param_read(&mut self, name: &str, timeout: Duration) -> Result<f32, ClientError> {
        let mut id = [0u8; 16];
        let n = name.len().min(16);
        id[..n].copy_from_slice(&name.as_bytes()[..n]);
        self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: self.target_system,
            target_component: self.target_component,
            param_id: id.into(),
        }))?;
        self.wait_for(&format!("parameter {name}"), timeout, |m| match m {
            MavMessage::PARAM_VALUE(v)
                if v.param_id.to_str().ok()?.trim_end_matches('\0') == name =>
            {
                Some(v.param_value)
            }
            _ => None,
        })
    }

    /// Arms the motors.
    pub fn arm(&mut self, timeout: Duration) -> Result<(), ClientError> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }

    /// Switches to a PX4 mode (DO_SET_MODE with PX4's main and sub mode, [`FlightMode::encode`]).
    pub fn set_px4_mode(&mut self, mode: FlightMode, timeout: Duration) -> Result<(), ClientError> {
        let (main, sub) = mode.encode();
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }

    /// Sends an attitude setpoint (FLU -> ENU attitude, thrust as a fraction of the maximum).
    pub fn set_attitude(
        &mut self,
        attitude_enu_flu: &UnitQuaternion<f64>,
        thrust: f64,
    ) -> Result<(), ClientError> {
        let t = self.started.elapsed().as_millis() as u32;
        let msg = codec::encode_attitude_target(
            t,
            attitude_enu_flu,
            thrust,
            self.target_system,
            self.target_component,
        );
        self.send(&msg)
    }

    /// Lockstep: sends a setpoint and waits for the vehicle's end-of-step ODOMETRY.
    pub fn lockstep_step(
        &mut self,
        attitude_enu_flu: &UnitQuaternion<f64>,
        thrust: f64,
        timeout: Duration,
    ) -> Result<ODOMETRY_DATA, ClientError> {
        let last = self.telemetry.odometry.as_ref().map_or(0, |o| o.time_usec);
        self.set_attitude(attitude_enu_flu, thrust)?;
        self.wait_for("the end-of-step ODOMETRY", timeout, |m| match m {
            MavMessage::ODOMETRY(o) if o.time_usec > last => Some(o.clone()),
            _ => None,
        })
    }

    /// Resets the simulated episode (MAV_CMD_USER_1; see docs/vehicle.md): local NED position, NED yaw,
    /// gust seed (NaN: defaults).
    pub fn reset_simulation(
        &mut self,
        ned: [f32; 3],
        yaw: f32,
        seed: f32,
        timeout: Duration,
    ) -> Result<(), ClientError> {
        self.command(
            MavCmd::MAV_CMD_USER_1,
            [ned[0], ned[1], ned[2], yaw, seed, 0.0, 0.0],
            timeout,
        )
    }

    /// Downloads the vehicle's mission (MISSION_INT protocol).
    pub fn download_mission(
        &mut self,
        timeout: Duration,
    ) -> Result<Vec<MISSION_ITEM_INT_DATA>, ClientError> {
        self.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: self.target_system,
                target_component: self.target_component,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            },
        ))?;
        let count = self.wait_for("MISSION_COUNT", timeout, |m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        })?;
        let mut items = Vec::with_capacity(count as usize);
        for seq in 0..count {
            self.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: self.target_system,
                target_component: self.target_component,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }))?;
            let item = self.wait_for(&format!("mission item {seq}"), timeout, |m| match m {
                MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => Some(i.clone()),
                _ => None,
            })?;
            items.push(item);
        }
        self.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: self.target_system,
            target_component: self.target_component,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }))?;
        Ok(items)
    }

    /// Uploads a mission (MISSION_INT protocol); `seq` and the targets of the items are filled in.
    pub fn upload_mission(
        &mut self,
        items: &[MISSION_ITEM_INT_DATA],
        timeout: Duration,
    ) -> Result<(), ClientError> {
        self.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: self.target_system,
            target_component: self.target_component,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }))?;
        loop {
            let next = self.wait_for("the mission upload", timeout, |m| match m {
                MavMessage::MISSION_REQUEST_INT(r) => Some(Ok(r.seq)),
                MavMessage::MISSION_REQUEST(r) => Some(Ok(r.seq)),
                MavMessage::MISSION_ACK(a) => Some(Err(a.mavtype)),
                _ => None,
            })?;
            match next {
                Ok(seq) => {
                    let Some(item) = items.get(seq as usize) else {
                        continue;
                    };
                    let mut item = item.clone();
                    item.seq = seq;
                    item.target_system = self.target_system;
                    item.target_component = self.target_component;
                    self.send(&MavMessage::MISSION_ITEM_INT(item))?;
                }
                Err(MavMissionResult::MAV_MISSION_ACCEPTED) => return Ok(()),
                Err(_) => {
                    return Err(ClientError::Refused {
                        command: MavCmd::MAV_CMD_MISSION_START,
                        result: MavResult::MAV_RESULT_DENIED,
                    });
                }
            }
        }
    }
}
