//! gustpilot-bridge: the simulated vehicle on MAVLink 2 over UDP (PX4 flavour), and the client side a
//! controller uses to fly it (or a real PX4) through messages.
//!
//! # Layout
//! Modules with one job each, as PX4 splits its own (commander, navigator, mc_pos_control), composed
//! by a thin autopilot; no two import each other (`gustpilot_tools.module_cycles`).
//! ```text
//!  UDP (GCS link 18570 -> 14550, offboard link 14580 -> 14540)
//!    |  datagrams
//!  vehicle::run ---- one select! over named handlers (vehicle::VehicleLoop): a datagram on either
//!    |               link, datagrams the link faults held back, the 1 Hz heartbeat, the pacer;
//!    |               the clock: real time x speed-up (a 1 ms pacer ticks the autopilot whenever sim
//!    |               time lags wall time) or lockstep (one agent period per offboard setpoint);
//!    |               vehicle/shell: peers per link, frames packed per link and tick, the .tlog
//!  link ---- the link layer: LinkId, Dest, Out;
//!    |       link::codec::parse_datagram -> Incoming (typed message, or an unknown command id to NAK);
//!    |       link::setpoint: every setpoint message -> a typed ENU/FLU setpoint;
//!    |       link::signing (MAVLink 2 signatures), link::faults (simulated loss, latency,
//!    |       duplication, reordering), link::ports (the PX4 instance -> port scheme)
//!  autopilot::Autopilot::handle ---- routes each decoded message to the module that owns it
//!    |    (autopilot/messages, autopilot/commands): params::Params, mission::MissionManager
//!    |    (the mission and the fence list, parsed by geofence::FenceBuilder), ftp::FtpServer
//!    |    (MAVLink FTP over one directory), battery::Batteries (BATTERY_STATUS of
//!    |    onboard and external batteries), PING,
//!    |    TIMESYNC, and
//!    |    commander::Commander ---- arming and its pre-arm checks, mode changes, failsafes, the flight
//!    |                              envelope, the land detector (proof of life of the offboard
//!    |                              stream, the manual input)
//!    |    navigator::Navigator ---- Hold/Takeoff/Land/RTL/Mission/reposition targets, home, the
//!    |                              offboard position setpoint
//!    |    mc_att_control ---------- the offboard attitude setpoint; attitude setpoints -> commands
//!  autopilot::Autopilot::tick ---- per 0.01 s (autopilot/tick): the commander's failsafes, the
//!    |                             mode's command (the offboard attitude setpoint, the sticks, or
//!    |                             the navigator's target flown by
//!    |                             mc_pos_control::PositionController), one Sim tick, crash and
//!    |                             envelope checks, the geofence check (geofence::Geofence,
//!    |                             GF_ACTION by the commander), the commander's land detector
//!  telemetry::Telemetry ---- the streams due on each link (autopilot/streams), built by
//!                            link::codec::NedState: the one place ENU/FLU becomes NED/FRD
//!                            (via gustpilot_sim::frames); STATUSTEXT flood control
//! ```
//! [`mode::FlightMode`] is shared by the vehicle and the client; [`mission::item_local_position`] is
//! the one rule for where a mission item flies to. The link modules are re-exported at the top
//! ([`codec`], [`setpoint`], [`signing`], [`faults`], [`ports`]).
//!
//! The client side, [`client::Client`], is blocking and standard-MAVLink only: it listens where the
//! vehicle sends, waits for the heartbeat, reads parameters, arms, switches modes, streams
//! SET_ATTITUDE_TARGET, and in lockstep waits for the end-of-step ODOMETRY.
//!
//! Everything the autopilot decides runs on sim time, so a lockstep run is deterministic: one seed and
//! one setpoint sequence give one trajectory (tested). The behaviour, the ports and the deviations from
//! PX4 are in `docs/vehicle.md`.

// PX4 still speaks PING, MISSION_ITEM, GET_HOME_POSITION and other deprecated messages.
#![allow(deprecated)]

pub use gustpilot_sim::frames;

pub mod autopilot;
pub mod battery;
pub mod client;
pub mod commander;
pub mod ftp;
pub mod geo;
pub mod geofence;
pub mod link;
pub mod mc_att_control;
pub mod mc_pos_control;
pub mod mission;
pub mod mode;
pub mod navigator;
pub mod params;
pub mod telemetry;
pub mod vehicle;

pub use link::{codec, faults, ports, setpoint, signing};

/// Errors of the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The simulator config is unusable.
    #[error(transparent)]
    Config(#[from] gustpilot_sim::ConfigError),
    /// The simulator refused a reset or a step.
    #[error(transparent)]
    Sim(#[from] gustpilot_sim::SimError),
    /// An instance has no usable ports.
    #[error(transparent)]
    Ports(#[from] ports::PortError),
    /// A parameter could not be set.
    #[error("parameter: {0}")]
    Param(String),
    /// A socket failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}
