//! gustpilot: a software-in-the-loop hexacopter (the RotorS AscTec Firefly in the `hemicyl` wind) that
//! speaks MAVLink like a PX4 autopilot, and the learned controllers that fly it through wind gusts.
//!
//! # Layout
//! - [`gustpilot_sim`] (`sim/`): the pure, deterministic physics: airframe, RotorS motor model, wind
//!   field and gusts, the RotorS low-level attitude controller, ground. No I/O, no clock, no global RNG.
//! - `gustpilot_bridge` (`bridge/`): the vehicle on MAVLink 2 over UDP (PX4 flavour) and the blocking
//!   client a controller uses.
//! - this crate: the `gustpilot` command line and what it runs: the controllers ([`control`],
//!   [`policy`]), the paper's task ([`task`], [`scenario`]), one environment with two backends
//!   ([`env`](mod@env): in process, or over MAVLink in lockstep), evaluation ([`eval`], [`eval_cli`]), the
//!   controller process ([`fly`]), the two-process [`demo`], the policy file and its pure-Rust forward
//!   pass ([`nn`]), and with the `train` feature SAC on tch (`sac`) and its training loop (`train`).

pub mod control;
pub mod demo;
pub mod env;
pub mod eval;
pub mod eval_cli;
pub mod fly;
pub mod nn;
pub mod pendulum;
pub mod plot;
pub mod pole_search;
pub mod policy;
#[cfg(feature = "train")]
pub mod sac;
pub mod scenario;
pub mod simulate;
pub mod task;
#[cfg(feature = "train")]
pub mod train;
