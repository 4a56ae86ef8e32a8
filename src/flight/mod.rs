//! Flying a vehicle: the controller process ([`fly`]: a list of targets or the vehicle's mission,
//! each one episode of the task through the [`crate::env::Env`]), the two-process [`demo`], and the
//! open-loop [`simulate`] (the physics without a controller).

pub mod demo;
pub mod fly;
pub mod simulate;
