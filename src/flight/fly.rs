//! `gustpilot fly`: the controller process. It flies any MAVLink vehicle that speaks PX4's offboard
//! protocol (ours, or a real PX4) with one of the task's controllers: connect, read MPC_THR_HOVER,
//! arm, take OFFBOARD, stream SET_ATTITUDE_TARGET at the agent rate towards each target, then land.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use gustpilot_bridge::client::{Client, ClientError};
use gustpilot_bridge::codec::LocalFrame;
use gustpilot_bridge::mission::item_local_position;
use mavlink::dialects::common::*;
use serde::{Deserialize, Serialize};

use crate::control::LowLevel;
use crate::env::{Backend, Env, EnvError, Live, Rules, command_and_observe};
use crate::policy::Policy;
use crate::scenario::Scenario;
use crate::task::{Outcome, VehicleObs};

/// Failures with their own exit codes.
#[derive(Debug, thiserror::Error)]
pub enum FlyError {
    /// No heartbeat in time (exit code 2).
    #[error("no heartbeat from a vehicle on {listen} within {timeout_s} s")]
    NoHeartbeat {
        /// Where we listened.
        listen: SocketAddr,
        /// How long, s.
        timeout_s: f64,
    },
    /// The vehicle refused arming or a mode (exit code 3).
    #[error("the vehicle refused {what}: {detail}")]
    Refused {
        /// What was asked.
        what: &'static str,
        /// Its answer.
        detail: String,
    },
    /// The link went quiet (exit code 4).
    #[error("lost the link: no telemetry for {timeout_s} s")]
    LinkLost {
        /// How long, s.
        timeout_s: f64,
    },
    /// A result file could not be written (exit code 1).
    #[error(transparent)]
    Write(#[from] crate::util::fs::WriteError),
    /// A plot could not be drawn (exit code 1).
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The takeoff before the controller took over did not finish (exit code 1).
    #[error("takeoff did not complete in {0} s")]
    Takeoff(f64),
    /// The link failed otherwise (exit code 1).
    #[error(transparent)]
    Link(ClientError),
    /// The environment failed otherwise (exit code 1).
    #[error(transparent)]
    Env(EnvError),
}

impl FlyError {
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            FlyError::NoHeartbeat { .. } => 2,
            FlyError::Refused { .. } => 3,
            FlyError::LinkLost { .. } => 4,
            FlyError::Write(_)
            | FlyError::Plot(_)
            | FlyError::Takeoff(_)
            | FlyError::Link(_)
            | FlyError::Env(_) => 1,
        }
    }
}

fn link(e: ClientError) -> FlyError {
    match e {
        ClientError::Timeout { timeout_s, .. } => FlyError::LinkLost { timeout_s },
        other => FlyError::Link(other),
    }
}

/// What to fly.
pub struct FlyOptions {
    /// Where the vehicle sends (PX4 SITL's offboard link: 127.0.0.1:14540).
    pub listen: SocketAddr,
    /// Targets in the vehicle's local frame, ENU (x east, y north, z up), m; empty: fly the mission
    /// uploaded to the vehicle.
    pub targets: Vec<[f64; 3]>,
    /// Fly the vehicle's uploaded mission.
    pub mission: bool,
    /// The vehicle runs in lockstep: every setpoint is one step; wait for the end-of-step ODOMETRY.
    pub lockstep: bool,
    /// Reach radius, m.
    pub d_reached: f64,
    /// Step budget per target.
    pub max_steps: u32,
    /// Land at the end.
    pub land: bool,
    /// Heartbeat timeout, s.
    pub connect_timeout_s: f64,
    /// Trajectory outputs (CSV and SVG) go here.
    pub out_dir: Option<PathBuf>,
}

/// One target's result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LegResult {
    /// Target, local ENU, m.
    pub target: [f64; 3],
    /// Whether it was reached within d_reached.
    pub reached: bool,
    /// Agent steps taken.
    pub steps: u32,
    /// Closest approach, m.
    pub closest_m: f64,
}

/// What a flight did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FlySummary {
    /// The controller.
    pub controller: String,
    /// One entry per target.
    pub legs: Vec<LegResult>,
    /// Whether the vehicle landed and disarmed at the end.
    pub landed: bool,
    /// The trajectory: (local ENU position, wind at the vehicle if reported), per step.
    pub trajectory: Vec<([f64; 3], Option<[f64; 3]>)>,
}

/// Targets of the vehicle's mission (takeoff and waypoints) in its local ENU frame (the one the
/// vehicle's ODOMETRY uses), and whether it ends with a landing. Each item's position follows the
/// navigator's rule ([`item_local_position`]), starting from home.
pub fn mission_targets(
    c: &mut Client,
    timeout: Duration,
) -> Result<(Vec<[f64; 3]>, bool), FlyError> {
    let items = c.download_mission(timeout).map_err(link)?;
    c.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        timeout,
    )
    .map_err(link)?;
    let home = c
        .wait_for("HOME_POSITION", timeout, |m| match m {
            MavMessage::HOME_POSITION(h) => Some(h.clone()),
            _ => None,
        })
        .map_err(link)?;
    let (frame, home_enu) = LocalFrame::from_home_position(&home);
    let mut targets = Vec::new();
    let mut lands = false;
    let mut last = home_enu;
    for it in &items {
        match it.command {
            MavCmd::MAV_CMD_NAV_TAKEOFF | MavCmd::MAV_CMD_NAV_WAYPOINT => {
                last = item_local_position(it, &frame, home_enu, last);
                targets.push(last.into());
            }
            MavCmd::MAV_CMD_NAV_LAND | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => lands = true,
            _ => {}
        }
    }
    Ok((targets, lands))
}

/// What a flight reports as it goes (the command line prints each as a line, [`std::fmt::Display`]).
#[derive(Debug, Clone, PartialEq)]
pub enum FlyEvent<'a> {
    /// Connected; the vehicle's MPC_THR_HOVER.
    Connected {
        /// Hover throttle, 0..1.
        hover: f64,
    },
    /// The vehicle's mission was read.
    Mission {
        /// Targets in it.
        targets: usize,
        /// Whether it ends with a landing.
        lands: bool,
    },
    /// The vehicle takes off on its own first.
    TakingOff {
        /// To this altitude, m.
        altitude_m: f64,
    },
    /// Armed and in OFFBOARD: the controller takes over.
    Offboard {
        /// The controller's name.
        controller: &'a str,
        /// Targets to fly.
        targets: usize,
    },
    /// The altitude left the task's band: the flight gives up on the targets.
    LeftBand {
        /// Altitude, m.
        altitude_m: f64,
        /// The band, m.
        band_m: (f64, f64),
    },
    /// Every 40 steps of a leg.
    Progress {
        /// Leg, from 1.
        leg: usize,
        /// Legs in all.
        legs: usize,
        /// Its target, local ENU, m.
        target: [f64; 3],
        /// Steps so far.
        step: u32,
        /// Position, local ENU, m.
        pos: [f64; 3],
        /// Distance to go, m.
        distance_m: f64,
    },
    /// A leg ended.
    LegDone {
        /// Leg, from 1.
        leg: usize,
        /// Legs in all.
        legs: usize,
        /// Whether its target was reached.
        reached: bool,
        /// Steps taken.
        steps: u32,
        /// Closest approach, m.
        closest_m: f64,
    },
    /// AUTO.LAND taken.
    Landing,
    /// The landing ended (disarmed) or timed out.
    Landed {
        /// Whether the vehicle disarmed.
        disarmed: bool,
    },
}

impl std::fmt::Display for FlyEvent<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FlyEvent::Connected { hover } => write!(f, "connected; MPC_THR_HOVER = {hover:.3}"),
            FlyEvent::Mission { targets, lands } => write!(
                f,
                "mission: {targets} targets{}",
                if *lands { ", then land" } else { "" }
            ),
            FlyEvent::TakingOff { altitude_m } => write!(f, "taking off to {altitude_m:.1} m"),
            FlyEvent::Offboard {
                controller,
                targets,
            } => write!(f, "armed, OFFBOARD; {controller} with {targets} targets"),
            FlyEvent::LeftBand { altitude_m, band_m } => write!(
                f,
                "altitude {altitude_m:.1} m left the task's band [{}, {}] m: giving up on the targets",
                band_m.0, band_m.1
            ),
            FlyEvent::Progress {
                leg,
                legs,
                target,
                step,
                pos,
                distance_m,
            } => write!(
                f,
                "target {leg}/{legs} ({:.1}, {:.1}, {:.1}): step {step}, at ({:.1}, {:.1}, {:.1}), {distance_m:.1} m to go",
                target[0], target[1], target[2], pos[0], pos[1], pos[2],
            ),
            FlyEvent::LegDone {
                leg,
                legs,
                reached,
                steps,
                closest_m,
            } => write!(
                f,
                "target {leg}/{legs}: {} after {steps} steps (closest {closest_m:.2} m)",
                if *reached { "reached" } else { "not reached" },
            ),
            FlyEvent::Landing => f.write_str("landing"),
            FlyEvent::Landed { disarmed } => f.write_str(if *disarmed {
                "landed and disarmed"
            } else {
                "still not disarmed"
            }),
        }
    }
}

/// Flies `policy` to every target; `report` hears what happens as it happens.
pub fn run(
    opts: &FlyOptions,
    policy: &mut dyn Policy,
    scenario: &Scenario,
    report: &mut dyn FnMut(&FlyEvent<'_>),
) -> Result<FlySummary, FlyError> {
    let t = Duration::from_secs(5);
    let mut c = Client::bind(opts.listen).map_err(FlyError::Link)?;
    c.wait_heartbeat(Duration::from_secs_f64(opts.connect_timeout_s))
        .map_err(|_| FlyError::NoHeartbeat {
            listen: opts.listen,
            timeout_s: opts.connect_timeout_s,
        })?;
    let hover = f64::from(c.param_read("MPC_THR_HOVER", t).map_err(link)?);
    report(&FlyEvent::Connected { hover });
    let (targets, mission_lands) = if opts.mission {
        let (t, l) = mission_targets(&mut c, t)?;
        report(&FlyEvent::Mission {
            targets: t.len(),
            lands: l,
        });
        (t, l)
    } else {
        (opts.targets.clone(), false)
    };
    let limits = &scenario.limits;
    let dt = scenario.task.agent_dt_s;
    let period = Duration::from_secs_f64(dt);
    let hold = LowLevel::hover(limits);
    // Proof of life first: PX4 takes OFFBOARD only while setpoints arrive.
    let mut obs = current(&mut c, opts, &hold, 0.0, hover, scenario, t)?;
    for _ in 0..if opts.lockstep { 1 } else { 10 } {
        obs = current(&mut c, opts, &hold, obs.euler[2], hover, scenario, t)?;
    }
    c.arm(t).map_err(|e| FlyError::Refused {
        what: "arming",
        detail: e.to_string(),
    })?;
    if obs.pos[2] < 0.5 {
        // On the ground: the paper's controllers start in the air (they can only descend by tilting),
        // so the vehicle takes off on its own first, as with a pilot, and the controller takes over.
        c.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            t,
        )
        .map_err(|e| FlyError::Refused {
            what: "takeoff",
            detail: e.to_string(),
        })?;
        let alt = f64::from(c.param_read("MIS_TAKEOFF_ALT", t).map_err(link)?);
        report(&FlyEvent::TakingOff { altitude_m: alt });
        let deadline = Instant::now() + Duration::from_secs(30);
        while obs.pos[2] < alt - 0.3 || obs.vel[2].abs() > 0.3 {
            if Instant::now() > deadline {
                return Err(FlyError::Takeoff(30.0));
            }
            if !opts.lockstep {
                let next = Instant::now() + period;
                while Instant::now() < next {
                    let _ = c.recv(next.saturating_duration_since(Instant::now()));
                }
            }
            obs = current(&mut c, opts, &hold, obs.euler[2], hover, scenario, t)?;
        }
    }
    c.set_px4_mode(gustpilot_bridge::mode::FlightMode::Offboard, t)
        .map_err(|e| FlyError::Refused {
            what: "OFFBOARD",
            detail: e.to_string(),
        })?;
    report(&FlyEvent::Offboard {
        controller: policy.name(),
        targets: targets.len(),
    });
    let mut legs = Vec::new();
    let mut traj = Vec::new();
    // Each target is one episode of the task, begun from where the vehicle is (no reset): the Env
    // decides when it is reached, when the altitude band is left and when the step budget is spent.
    let rules = Rules {
        d_reached: opts.d_reached,
        max_steps: opts.max_steps,
        reward: scenario.task.reward,
    };
    let live = Live::new(c, opts.lockstep, hover, limits, obs.euler[2], period, t);
    let mut env = Env::new(live, rules);
    for (k, target) in targets.iter().enumerate() {
        policy.reset(&obs, *target);
        env.begin(obs, *target);
        env.backend_mut().restart_clock();
        while env.episode().outcome == Outcome::Running {
            let cmd = policy.act(&obs, *target, dt);
            let step = env.step(&cmd).map_err(env_error)?;
            obs = step.obs;
            let ep = env.episode();
            if step.outcome == Outcome::Failure {
                let band = &scenario.task.reward;
                report(&FlyEvent::LeftBand {
                    altitude_m: obs.pos[2],
                    band_m: (band.min_altitude_m, band.max_altitude_m),
                });
                break;
            }
            traj.push((obs.pos, env.backend().wind()));
            if ep.steps.is_multiple_of(40) {
                report(&FlyEvent::Progress {
                    leg: k + 1,
                    legs: targets.len(),
                    target: *target,
                    step: ep.steps,
                    pos: obs.pos,
                    distance_m: ep.distance_m,
                });
            }
        }
        let ep = *env.episode();
        let reached = ep.outcome == Outcome::Success;
        report(&FlyEvent::LegDone {
            leg: k + 1,
            legs: targets.len(),
            reached,
            steps: ep.steps,
            closest_m: ep.closest_m,
        });
        legs.push(LegResult {
            target: *target,
            reached,
            steps: ep.steps,
            closest_m: ep.closest_m,
        });
        if ep.outcome == Outcome::Failure {
            break;
        }
    }
    let mut c = env.into_backend().into_client();
    let mut landed = false;
    if opts.land || mission_lands {
        c.set_px4_mode(gustpilot_bridge::mode::FlightMode::Land, t)
            .map_err(|e| FlyError::Refused {
                what: "AUTO.LAND",
                detail: e.to_string(),
            })?;
        report(&FlyEvent::Landing);
        let deadline = Instant::now() + Duration::from_secs(if opts.lockstep { 30 } else { 90 });
        while Instant::now() < deadline {
            if opts.lockstep {
                // In lockstep the setpoints are the clock; AUTO.LAND ignores their content.
                obs = current(&mut c, opts, &hold, obs.euler[2], hover, scenario, t)?;
                traj.push((obs.pos, None));
            } else {
                let _ = c.recv(Duration::from_millis(100));
            }
            if c.telemetry.heartbeat.as_ref().is_some_and(|h| {
                !h.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
            }) {
                landed = true;
                break;
            }
        }
        report(&FlyEvent::Landed { disarmed: landed });
    }
    Ok(FlySummary {
        controller: policy.name().to_owned(),
        legs,
        landed,
        trajectory: traj,
    })
}

fn env_error(e: EnvError) -> FlyError {
    match e {
        EnvError::Link(c) => link(c),
        other => FlyError::Env(other),
    }
}

/// Sends `cmd` and returns the vehicle's state: in lockstep the end-of-step ODOMETRY, in real time the
/// latest ODOMETRY received.
fn current(
    c: &mut Client,
    opts: &FlyOptions,
    cmd: &LowLevel,
    yaw: f64,
    hover: f64,
    scenario: &Scenario,
    t: Duration,
) -> Result<VehicleObs, FlyError> {
    command_and_observe(c, opts.lockstep, cmd, yaw, hover, &scenario.limits, t).map_err(env_error)
}
