//! The in-process backend: the autopilot and its simulator in this process, handed MAVLink messages
//! as values.

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, FlightMode, LinkId, Out};
use gustpilot_bridge::codec::{self, Incoming};
use mavlink::MavHeader;
use mavlink::dialects::common::*;

use super::{Backend, EnvError, observe, reset_params, setpoint};
use crate::control::{ControlLimits, LowLevel};
use crate::scenario::Scenario;
use crate::task::VehicleObs;

const ME: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

/// The autopilot and simulator in this process.
pub struct InProcess {
    ap: Autopilot,
    limits: ControlLimits,
    hover: f64,
    ticks: u32,
    yaw: f64,
    out: Vec<Out>,
}

fn odometry(ap: &Autopilot) -> ODOMETRY_DATA {
    match ap.odometry() {
        MavMessage::ODOMETRY(o) => o,
        _ => unreachable!("Autopilot::odometry returns ODOMETRY"),
    }
}

impl InProcess {
    /// Builds the vehicle of `scenario`, armed in OFFBOARD, ready for [`Backend::reset`].
    pub fn new(scenario: &Scenario) -> Result<Self, EnvError> {
        let cfg = AutopilotConfig {
            origin_enu: scenario.origin_enu,
            start_altitude_m: scenario.task.start_altitude_m,
            ..Default::default()
        };
        let ap = Autopilot::new(&cfg, scenario.sim.clone())?;
        let af = &scenario.sim.airframe;
        let hover = af.mass_kg * scenario.sim.gravity_m_s2 / af.max_thrust_n();
        let ticks = (scenario.task.agent_dt_s / ap.tick_s()).round().max(1.0) as u32;
        let mut env = Self {
            ap,
            limits: scenario.limits.clone(),
            // What MPC_THR_HOVER says (an f32 parameter), as a client reads it.
            hover: f64::from(hover as f32),
            ticks,
            yaw: 0.0,
            out: Vec::new(),
        };
        env.send_setpoint(&LowLevel::hover(&scenario.limits));
        env.arm_offboard()?;
        Ok(env)
    }

    fn arm_offboard(&mut self) -> Result<(), EnvError> {
        self.command(
            "arming",
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )?;
        self.command(
            "OFFBOARD",
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    /// The autopilot (for tests and plots).
    pub fn autopilot(&self) -> &Autopilot {
        &self.ap
    }

    fn command(&mut self, what: &'static str, cmd: MavCmd, p: [f32; 7]) -> Result<(), EnvError> {
        let (result, _) = self.ap.command_long(LinkId::Offboard, ME, cmd, p);
        if result == MavResult::MAV_RESULT_ACCEPTED {
            Ok(())
        } else {
            Err(EnvError::Refused { what, result })
        }
    }

    fn send_setpoint(&mut self, cmd: &LowLevel) {
        let (q, thrust) = setpoint(cmd, self.yaw, self.hover, &self.limits);
        let msg = codec::encode_attitude_target(0, &q, thrust, 1, 1);
        self.out.clear();
        self.ap
            .handle(LinkId::Offboard, Incoming::Message(ME, msg), &mut self.out);
    }
}

impl Backend for InProcess {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        let p = reset_params(start, gust_seed);
        self.command("the simulation reset", MavCmd::MAV_CMD_USER_1, p)?;
        // A crash in the last episode disarmed the vehicle (and a failsafe leaves OFFBOARD), and the
        // reset keeps that: re-arm, take OFFBOARD, and reset again so the episode starts with the
        // rotors at hover like every other. Over MAVLink the same sequence runs unconditionally;
        // on an armed vehicle in OFFBOARD it changes nothing (a reset is idempotent).
        if !(self.ap.armed() && self.ap.mode() == FlightMode::Offboard) {
            self.arm_offboard()?;
            self.command("the simulation reset", MavCmd::MAV_CMD_USER_1, p)?;
        }
        let obs = observe(&odometry(&self.ap));
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        self.send_setpoint(cmd);
        for _ in 0..self.ticks {
            self.out.clear();
            self.ap.tick(&mut self.out);
        }
        let obs = observe(&odometry(&self.ap));
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn wind(&self) -> Option<[f64; 3]> {
        Some(self.ap.state().wind_velocity_enu.into())
    }

    fn wind_force(&self) -> Option<[f64; 3]> {
        Some(self.ap.state().wind_force_enu.into())
    }
}
