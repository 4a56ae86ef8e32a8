//! One controller tick: the commander's failsafes, the mode's command (the offboard setpoint, the
//! sticks, or the navigator's target flown by the position controller), one simulator tick, then
//! the crash, flight-envelope and land-detector checks.

use gustpilot_sim::{AttitudeCommand, Command, VehicleState};
use mavlink::dialects::common::MavSeverity;
use nalgebra::Vector3;

use super::Autopilot;
use crate::commander::{GeofenceAction, envelope_exceeded};
use crate::link::{Dest, Out};
use crate::mc_att_control;
use crate::mc_pos_control::Target;
use crate::mode::FlightMode;
use crate::navigator::{NavContext, NavStep};

impl Autopilot {
    /// One controller tick: mode logic, one simulator tick, events. Telemetry is separate
    /// ([`Autopilot::telemetry`]).
    pub fn tick(&mut self, out: &mut Vec<Out>) {
        let mark = out.len();
        self.tick_inner(out);
        self.texts.limit(self.time_s(), out, mark);
    }

    fn tick_inner(&mut self, out: &mut Vec<Out>) {
        let cmd = self.control(out);
        self.last_cmd = match cmd {
            Command::Attitude(c) => c,
            _ => AttitudeCommand::default(),
        };
        let report = match self.sim.step_tick(&cmd) {
            Ok(r) => r,
            Err(e) => {
                // Unreachable for commands built here; never let it stop the vehicle.
                tracing::warn!("simulator refused a command: {e}");
                return;
            }
        };
        let s = *self.sim.state();
        self.update_estimates(&s);
        if let Some(crash) = report.crash {
            self.commander.set_crashed();
            self.say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!(
                    "Crash detected: ground impact at {:.1} m/s, tilt {:.0} deg",
                    crash.vertical_speed_m_s,
                    crash.tilt_rad.to_degrees()
                ),
                out,
            );
            self.disarm("Disarmed: crash", out);
        }
        self.check_envelope(&s, out);
        self.check_geofence(&s, out);
        self.run_land_detector(&s, out);
        self.report_mission_execution(out);
    }

    /// The mission's execution state (the navigator's) and mode into MISSION_CURRENT: sent to every
    /// link when either changes, as PX4 does, besides the 1 Hz stream.
    fn report_mission_execution(&mut self, out: &mut Vec<Out>) {
        let now = (
            self.navigator.mission_state(),
            self.commander.mode() == FlightMode::Mission,
        );
        if self.mission.execution() != now {
            self.mission.set_execution(now.0, now.1);
            out.push(Out {
                to: Dest::All,
                msg: self.mission.mission_current_msg(),
            });
        }
    }

    /// The acceleration estimate and the battery drain of the tick that just ran.
    fn update_estimates(&mut self, s: &VehicleState) {
        let dt = self.tick_s();
        self.accel_enu = (s.velocity_enu - self.prev_vel) / dt;
        self.prev_vel = s.velocity_enu;
        let thrust_frac = self.last_cmd.thrust_n / self.sim_config.airframe.max_thrust_n();
        self.batteries.drain(dt, thrust_frac, &self.params);
    }

    /// Flight termination outside the flight envelope (inverted, or too far from home).
    fn check_envelope(&mut self, s: &VehicleState, out: &mut Vec<Out>) {
        let tilt_cos = (s.attitude * Vector3::z()).z;
        let distance = (s.position_enu - self.frame.origin_enu).norm();
        if !self.commander.armed() {
            return;
        }
        if let Some(why) = envelope_exceeded(tilt_cos, distance) {
            self.say(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                &format!("Flight envelope exceeded: {why}, motors stopped"),
                out,
            );
            self.commander.set_crashed();
            self.disarm("Disarmed: flight termination", out);
        }
    }

    /// The geofence breach check (every tick, armed or not: outside the fence arming is refused)
    /// and GF_ACTION when a breach begins in flight.
    fn check_geofence(&mut self, s: &VehicleState, out: &mut Vec<Out>) {
        let breached = self.mission.fence().breached(&self.frame, &s.position_enu);
        let limits = self.limits();
        match self.commander.geofence_check(breached, &limits) {
            None => {}
            Some(GeofenceAction::Warn(text)) => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, text, out);
            }
            Some(GeofenceAction::Failsafe(fs)) => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, fs.text, out);
                self.set_mode(fs.mode, out);
            }
            Some(GeofenceAction::Terminate(text)) => {
                self.say(MavSeverity::MAV_SEVERITY_EMERGENCY, text, out);
                self.commander.set_crashed();
                self.disarm("Disarmed: flight termination", out);
            }
        }
    }

    /// The commander's land detector: auto-disarm, and the end of a landed mission or RTL.
    fn run_land_detector(&mut self, s: &VehicleState, out: &mut Vec<Out>) {
        let now = self.time_s();
        let limits = self.limits();
        let position = self.navigator.offboard_target(&self.params).is_some();
        self.commander.set_offboard_position(position);
        if !self.commander.land_detector(now, s.on_ground, &limits) {
            return;
        }
        self.disarm("Disarmed by auto disarm on land", out);
        let mode = self.commander.mode();
        if mode == FlightMode::Mission && self.navigator.mission_landed() {
            // A mission that landed is over: the next MISSION_START flies it from the top.
            self.mission.set_current(0);
            self.navigator.complete_mission();
        }
        if mode == FlightMode::Mission || mode == FlightMode::Rtl {
            self.set_mode(FlightMode::Hold, out);
        }
    }

    /// The low-level command for the current mode (motors off when disarmed).
    fn control(&mut self, out: &mut Vec<Out>) -> Command {
        if !self.commander.armed() {
            return Command::STOP;
        }
        let now = self.time_s();
        let limits = self.limits();
        if let Some(fs) = self.commander.check_failsafes(now, &limits) {
            self.say(MavSeverity::MAV_SEVERITY_CRITICAL, fs.text, out);
            self.set_mode(fs.mode, out);
            if fs.disarm {
                self.commander.disarm();
            }
            return self.control(out);
        }
        let s = *self.sim.state();
        let max_thrust = self.sim_config.airframe.max_thrust_n();
        let target = match self.commander.mode() {
            FlightMode::Offboard => match self.navigator.offboard_target(&self.params) {
                Some(t) => t,
                None => {
                    let c = self.att.offboard_command(&s, &self.last_cmd, max_thrust);
                    return Command::Attitude(c);
                }
            },
            FlightMode::Manual | FlightMode::Stabilized => match self.commander.live_manual(now) {
                Some(m) => {
                    let yaw_ned = self.ned().rpy[2];
                    let c =
                        mc_att_control::manual_command(&m, yaw_ned, &s, &self.last_cmd, max_thrust);
                    return Command::Attitude(c);
                }
                // Unreachable: the manual-loss failsafe switched to Hold above.
                None => self.navigator.hold_target(&self.params),
            },
            mode => self.navigator_target(mode, &s, out),
        };
        Command::Attitude(self.pos_ctl.update(&s, &target, self.tick_s()))
    }

    /// The navigator's target in `mode`, carrying out the mode switch a step asks for.
    fn navigator_target(
        &mut self,
        mode: FlightMode,
        s: &VehicleState,
        out: &mut Vec<Out>,
    ) -> Target {
        let ctx = NavContext {
            state: s,
            params: &self.params,
            frame: &self.frame,
        };
        let manual = self.commander.live_manual(self.time_s());
        let step = self
            .navigator
            .step(mode, &ctx, manual, &mut self.mission, &mut self.texts, out);
        match step {
            NavStep::Fly(t) => t,
            NavStep::FlyAndHold(t) => {
                self.commander.set_mode(FlightMode::Hold);
                t
            }
            NavStep::Switch(m) => {
                self.set_mode(m, out);
                self.navigator.hold_target(&self.params)
            }
        }
    }
}
