//! gustpilot-bridge: the simulated vehicle on MAVLink 2 over UDP (PX4 flavour), and the client side a
//! controller uses to fly it (or a real PX4) through messages.
//!
//! # Layout
//! ```text
//!  UDP (GCS link 18570 -> 14550, offboard link 14580 -> 14540)
//!    |  datagrams
//!  vehicle::run ---- the clock: real time x speed-up (a 1 ms pacer ticks the autopilot whenever sim
//!    |               time lags wall time) or lockstep (one agent period per offboard setpoint);
//!    |               peers per link; heartbeat at 1 Hz wall time; the .tlog writer; frames packed
//!    |               per link and tick; signing::Signing (MAVLink 2 signatures);
//!    |               faults::FaultState (simulated loss, latency, duplication, reordering)
//!    |  codec::parse_datagram -> Incoming (typed message, or an unknown command id to NAK)
//!  autopilot::Autopilot::handle ---- routes messages and commands: params::Params,
//!    |                               mission::MissionManager, MAVFTP NAK, PING, TIMESYNC, and
//!    |    commander::Commander ---- arming and its checks, mode changes, failsafes, land detector
//!    |    navigator::Navigator ---- Hold/Takeoff/Land/RTL/Mission/reposition targets, home
//!  autopilot::Autopilot::tick ---- per 0.01 s: the commander's failsafes, the mode's command
//!    |                             (offboard setpoint, or the navigator's target flown by
//!    |                             position::PositionController), one Sim tick, crash and envelope
//!    |                             checks, the commander's land detector
//!  telemetry::Telemetry ---- the streams due on each link, built by codec::NedState:
//!                            the one place ENU/FLU becomes NED/FRD (via gustpilot_sim::frames)
//! ```
//! [`mode::FlightMode`] is shared by the vehicle and the client; [`ports`] holds the PX4 instance ->
//! port scheme and the tools' instance pools.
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
pub mod client;
pub mod commander;
pub mod geo;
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
