//! Flying a vehicle: the controller process ([`fly`]: a list of targets or the vehicle's mission,
//! each one episode of the task through the [`crate::env::Env`]) and the two-process [`demo`].

pub mod demo;
pub mod fly;
