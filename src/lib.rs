//! gustpilot: a software-in-the-loop hexacopter (the RotorS AscTec Firefly in the `hemicyl` wind) that
//! speaks MAVLink like a PX4 autopilot, and the learned controllers that fly it through wind gusts.
//!
//! # Layout
//! - [`gustpilot_sim`] (`sim/`): the pure, deterministic physics: airframe, RotorS motor model, wind
//!   field and gusts, the RotorS low-level attitude controller, ground. No I/O, no clock, no global RNG.
//! - `gustpilot_bridge` (`bridge/`): the vehicle on MAVLink 2 over UDP (PX4 flavour) and the blocking
//!   client a controller uses.
//! - this crate, from the bottom up (each module uses only those above it in this list):
//!   - [`util`]: atomic writes, child processes that die with their parent, the machine description;
//!   - [`plot`]: SVG plots of plain data (a leaf: it knows no other module);
//!   - [`control`]: vehicle limits, pole placement (taus -> gains), the PID law, acceleration ->
//!     attitude and thrust;
//!   - [`task`]: the paper's task: observations, the six-block state, normalisation, reward,
//!     curriculum, target sets, the [`task::Outcome`];
//!   - [`scenario`]: a run's world: vehicle, wind, task settings, limits, baselines;
//!   - [`env`](mod@env): the one copy of the episode rules ([`env::Env`]: reset, step, reward,
//!     termination vs truncation) on two backends, in process or over MAVLink in lockstep;
//!   - [`policy`]: the controllers (the fixed-pole PID, scripted taus, the learned LB and MF agents)
//!     and the policy file with its pure-Rust forward pass ([`policy::net`]);
//!   - [`gym`]: the task as a Gymnasium-style environment (flat observation and action vectors) and
//!     its native batch of many vehicles on a thread pool: what the Python package wraps;
//!   - [`agent`]: the learning agent, SAC on tch (feature `train`) in its parts (networks, Adam,
//!     replay, standardiser, `agent::sac`), and the pendulum it is tested on;
//!   - [`eval`]: the paper's evaluation protocol, its metrics and tables, the pole search;
//!   - [`flight`]: the controller process (`fly`, a mission of targets through the [`env::Env`]) and
//!     the two-process demo;
//!   - [`simulate`]: the open-loop physics without a controller (`gustpilot simulate`);
//!   - `train` (feature `train`): the SAC training loop, its run folder, logs and periodic
//!     evaluation.
//!
//! The `gustpilot` binary (`src/main.rs`, `src/cli/`) parses the command line and prints; the library
//! returns typed errors.

pub mod agent;
pub mod control;
pub mod env;
pub mod eval;
pub mod flight;
pub mod gym;
pub mod plot;
pub mod policy;
pub mod scenario;
pub mod simulate;
pub mod task;
#[cfg(feature = "train")]
pub mod train;
pub mod util;
