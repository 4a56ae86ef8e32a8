//! gustpilot-bridge: the simulated vehicle on MAVLink 2 over UDP (PX4 flavour), and the client side a
//! controller uses to fly it (or a real PX4) through messages.
//!
//! Not built yet: this crate is the workspace's place for it (issue "The SITL vehicle on MAVLink").
//! The plan, from `architecture.md`: `vehicle::run(links, sim, config, shutdown)` owning the clock (real
//! time, speed-up or lockstep), the autopilot logic and the telemetry schedule; one codec module, the
//! only caller of [`gustpilot_sim::frames`], mapping ENU/FLU to NED/FRD; and a `Client` with a
//! blocking wrapper. It depends on `gustpilot-sim` only.

// PX4 still speaks PING, MISSION_ITEM, GET_HOME_POSITION and other deprecated messages.
#![allow(deprecated)]

pub use gustpilot_sim::frames;

pub mod autopilot;
pub mod client;
pub mod codec;
pub mod geo;
pub mod mission;
pub mod params;
pub mod position;
pub mod vehicle;

/// Errors of the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The simulator config is unusable.
    #[error(transparent)]
    Config(#[from] gustpilot_sim::ConfigError),
    /// The simulator refused a reset or a step.
    #[error(transparent)]
    Sim(#[from] gustpilot_sim::SimError),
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
