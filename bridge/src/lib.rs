//! gustpilot-bridge: the simulated vehicle on MAVLink 2 over UDP (PX4 flavour), and the client side a
//! controller uses to fly it (or a real PX4) through messages.
//!
//! Not built yet: this crate is the workspace's place for it (issue "The SITL vehicle on MAVLink").
//! The plan, from `architecture.md`: `vehicle::run(links, sim, config, shutdown)` owning the clock (real
//! time, speed-up or lockstep), the autopilot logic and the telemetry schedule; one codec module, the
//! only caller of [`gustpilot_sim::frames`], mapping ENU/FLU to NED/FRD; and a `Client` with a
//! blocking wrapper. It depends on `gustpilot-sim` only.

pub use gustpilot_sim::frames;

pub mod geo;
pub mod mission;
pub mod params;
