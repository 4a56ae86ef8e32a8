//! gustpilot-sim: the AscTec Firefly hexacopter as RotorS simulates it, in the RotorS wind, as a pure,
//! deterministic Rust library.
//!
//! No I/O (but for loading a wind field file on request), no clock, no async, no global RNG: the same
//! config, seed and commands give a bit-identical trajectory on the same build.
//!
//! # Data flow
//! ```text
//! SimConfig (TOML, RotorS defaults) --SimModel::new--> SimModel (validated; shared through Arc)
//!                                                         |
//! Sim::new(model, InitialState, seed) --> Sim { VehicleState, gust RNG }
//!
//! Sim::step_for(Command, 0.05 s) = 5 controller ticks; each tick:
//!   controller (100 Hz): Command::Attitude(roll, pitch, yaw rate, thrust)
//!       -> RotorS RollPitchYawrateThrustController -> allocation A^T (A A^T)^-1 diag(J, 1) -> rotor speed commands
//!       (or Command::RotorSpeeds straight to the motors), clamped to [0, max_rot_velocity]
//!   then physics_dt_s steps (0.005 s by default, 2 per tick); each step:
//!       wind: velocity at the body origin (field or constant, plus turbulence) for the rotor drag;
//!       forces (constant + gusts)
//!       motors: first-order lag towards the command (tau up 0.0125 s / down 0.025 s), exact in time;
//!       a motor of efficiency e < 1 (a fault, [`faults`]) lags towards sqrt(e) x its command
//!       forces and torques: thrust k_T w^2 at each rotor, rotor drag -|w| c_D v_perp against (rotor-point
//!       velocity - wind), rolling moment, yaw torque -dir c_M T, wind forces, gravity
//!       rigid body: classical RK4 on position, velocity, quaternion (renormalised) and body rates
//!       ground: contact at z = contact height; resting, lift-off, touchdown and crash detection
//!   -> VehicleState: position/velocity (ENU), attitude (quaternion, Euler), body rates (FLU), rotor
//!      speeds, wind velocity and force at the vehicle, sim time, ground and crash flags; StepReport: events
//! ```
//!
//! # Frames and units
//! World ENU (x east, y north, z up), body FLU (x forward, y left, z up), like RotorS and ROS. The
//! attitude quaternion rotates body FLU coordinates into world ENU. A positive pitch puts the nose down
//! and accelerates along +x. SI units throughout, named in the fields (`thrust_n`, `omega_flu`,
//! `vel_enu`). [`frames`] holds the only ENU/FLU <-> NED/FRD conversions, for the MAVLink edge.
//!
//! # Deviations from RotorS (each deliberate)
//! - **Integrator**: RotorS (Gazebo/ODE) takes semi-implicit Euler steps of 0.01 s and the motor model
//!   applies the rotor speed of the previous step. Here: RK4 at 0.005 s, the motor lag solved exactly
//!   within each step (its value at the end of the step equals RotorS's discrete filter
//!   `alpha w_prev + (1 - alpha) w_cmd`). The wind velocity and wind forces are sampled once per physics
//!   step and held, as Gazebo does; this makes the whole scheme first order in the step: the position
//!   error after 4 s of manoeuvring in the field with a gust halves with each halving of the step
//!   (0.29 mm at 0.01 s, 0.14 mm at 0.005 s; see the convergence test).
//! - **Rotors are not separate bodies**: RotorS simulates each rotor as a link on a revolute joint;
//!   here the rotors are point masses in the rigid body (their inertia is added: about 2%) and their
//!   gyroscopic effect is ignored. The rotor speed follows the motor model directly.
//! - **Centre of mass at the body origin**: the rotors sit 0.037 m above it, which would move the
//!   centre of mass up by 0.7 mm; ignored. Rotor drag still acts at the rotor height, as in RotorS.
//! - **Ground**: RotorS has Gazebo contacts with the landing gear and no notion of a crash. Here the
//!   ground is a flat plane at z = 0 with a kinematic contact: the vehicle rests (velocity and body rates
//!   zero, attitude level, heading kept) while the net vertical force is downward, lifts off when it turns
//!   upward, and a touchdown faster than `crash_speed_m_s` (2 m/s) or more tilted than `crash_tilt_deg`
//!   (45 deg) is reported as a crash. The hemicyl ridge is not a collision surface.
//! - **Wind modes combined**: RotorS uses either the custom field (no body force) or the constant wind
//!   and one gust; here any combination, plus a seeded random schedule of RotorS's gusts (force pulses
//!   with random start, duration, magnitude and direction, horizontal or in 3-D; step or 1-cos shape),
//!   plus Dryden turbulence ([`wind::dryden`], MIL-F-8785C forms) on the wind velocity, plus a scale
//!   factor on the field's velocities. All off by default.
//! - **Wind field arithmetic in f64**: RotorS parses the field into `f32` and computes the column factors
//!   in `f32`; differences stay below 1e-5 m/s (see [`wind::field`]). Points less than one cell left of
//!   `min_x` (or below `min_y`) are outside; RotorS's unsigned index arithmetic reads out of bounds there.
//! - **Gravity and mass**: the RotorS world's g = 9.8 and the Firefly's total 1.545 kg are the defaults;
//!   the paper's 1.544 kg and 9.81 belong to its control equations (the task side), not to the plant.
//! - **Options RotorS lacks**, all off by default: linear body drag, gust shapes, up to 8 rotors,
//!   motor faults ([`faults`]: a per-motor efficiency, set at run time or scheduled per episode with
//!   the episode seed; the low-level controller allocates as RotorS does, without reallocating).
//!
//! # Reproducibility
//! Bitwise: the same binary, config, seed and command sequence give the same trajectory (tested). The
//! random gusts come from ChaCha8 seeded with the episode seed, so their schedule does not depend on the
//! platform; the floating-point trajectory may differ in the last bits across compilers, CPUs or
//! optimisation levels.
pub mod airframe;
pub mod controller;
pub mod error;
pub mod faults;
pub mod frames;
pub mod sim;
pub mod wind;

pub use airframe::{Airframe, MAX_ROTORS, Rotor, Spin};
pub use controller::{AttitudeCommand, AttitudeController, ControllerConfig};
pub use error::{ConfigError, SimError};
pub use faults::{FaultConfig, FaultConfigError, ScheduledFault};
pub use sim::{
    Command, GroundConfig, InitialState, RotorStart, Sim, SimConfig, SimModel, StepReport,
    Touchdown, VehicleState,
};
pub use wind::dryden::{DrydenConfig, DrydenState};
pub use wind::field::{WindField, WindFieldError};
pub use wind::{
    FieldSource, GustConfig, GustShape, RandomGustConfig, WindConfig, WindModel, WindProbe,
};
