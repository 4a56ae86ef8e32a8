//! gustpilot: a software-in-the-loop hexacopter (the RotorS AscTec Firefly in the `hemicyl` wind) that
//! speaks MAVLink like a PX4 autopilot, and the learned controllers that fly it through wind gusts.
//!
//! # Layout
//! - [`gustpilot_sim`] (`sim/`): the pure, deterministic physics: airframe, RotorS motor model, wind
//!   field and gusts, the RotorS low-level attitude controller, ground. No I/O, no clock, no global RNG.
//! - `gustpilot_bridge` (`bridge/`): the vehicle on MAVLink 2 over UDP, and the client side (in progress).
//! - this crate: the `gustpilot` command line and what it runs. Today: [`simulate`], an open-loop run of
//!   the simulator that writes the trajectory and the wind along it as CSV and SVG. The controllers, the
//!   waypoint task, training and evaluation come with later issues.

pub mod control;
pub mod demo;
pub mod env;
pub mod eval;
pub mod eval_cli;
pub mod fly;
pub mod nn;
pub mod plot;
pub mod policy;
#[cfg(feature = "train")]
pub mod sac;
pub mod scenario;
pub mod simulate;
pub mod task;
#[cfg(feature = "train")]
pub mod train;
