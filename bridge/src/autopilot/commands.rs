//! The autopilot's command handlers (COMMAND_LONG / COMMAND_INT, and SET_MODE as DO_SET_MODE): one
//! per MAV_CMD, each returning the COMMAND_ACK result.

use mavlink::dialects::common::*;

use super::Autopilot;
use crate::commander::failure_injector::{MotorFailure, decode_inject_failure};
use crate::commander::{ArmChange, ModeChange, Refusal};
use crate::link::setpoint;
use crate::link::{Dest, LinkId, Out};
use crate::mission::slots;
use crate::mode::FlightMode;
use crate::telemetry::{autopilot_version, home_position};

use MavResult::*;

impl Autopilot {
    /// Runs command `cmd` with params `p` from `link`.
    pub(super) fn command(
        &mut self,
        link: LinkId,
        cmd: MavCmd,
        p: [f32; 7],
        out: &mut Vec<Out>,
    ) -> MavResult {
        let slots = match self.int_xy {
            Some((x, y, _)) => slots::item_slots([p[0], p[1], p[2], p[3]], x, y, p[6]),
            None => p,
        };
        if slots::unused_slot_set(cmd, &slots).is_some() {
            // A slot the command does not use is set (PX4's parameter validation).
            return MAV_RESULT_DENIED;
        }
        match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.cmd_arm_disarm(&p, out),
            MavCmd::MAV_CMD_DO_SET_MODE => self.cmd_set_mode(&p, out),
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.cmd_takeoff(&p, out),
            MavCmd::MAV_CMD_NAV_LAND => {
                self.set_mode(FlightMode::Land, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_REPOSITION => self.cmd_reposition(&p, out),
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => self.navigator.change_speed(p[0], p[1]),
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => self.cmd_pause_continue(&p, out),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(FlightMode::Rtl, out);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => self.cmd_set_mission_current(&p, out),
            MavCmd::MAV_CMD_MISSION_START => self.cmd_mission_start(&p, out),
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                let home = home_position(&self.frame, &self.navigator.home_enu(), self.time_s());
                out.push(reply(link, home));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let known = p[0].is_finite() && self.message(p[0] as u32).is_some();
                self.telemetry.set_interval(link, p[0], p[1], known)
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => self.cmd_get_message_interval(link, &p, out),
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let msgs = if p[0].is_finite() {
                    self.messages(p[0] as u32)
                } else {
                    Vec::new()
                };
                if msgs.is_empty() {
                    MAV_RESULT_UNSUPPORTED
                } else {
                    out.extend(msgs.into_iter().map(|msg| reply(link, msg)));
                    MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(reply(link, autopilot_version()));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_HOME => self.cmd_set_home(&p),
            MavCmd::MAV_CMD_DO_FLIGHTTERMINATION => self.cmd_flight_termination(&p, out),
            MavCmd::MAV_CMD_DO_LAND_START => self.cmd_land_start(out),
            MavCmd::MAV_CMD_INJECT_FAILURE => self.cmd_inject_failure(&p, out),
            MavCmd::MAV_CMD_USER_1 => self.cmd_reset(&p, out),
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// COMPONENT_ARM_DISARM: the commander decides; arming sets home and the hold point.
    fn cmd_arm_disarm(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        let limits = self.limits();
        let now = self.time_s();
        let on_ground = self.sim.state().on_ground;
        match self
            .commander
            .arm_disarm(p[0], p[1], now, on_ground, &limits)
        {
            Ok(ArmChange::Unchanged) => MAV_RESULT_ACCEPTED,
            Ok(ArmChange::Armed) => {
                self.navigator.on_arm(self.sim.state());
                self.pos_ctl.reset();
                self.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Armed by external command",
                    out,
                );
                MAV_RESULT_ACCEPTED
            }
            Ok(ArmChange::Disarmed) => {
                self.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Disarmed by external command",
                    out,
                );
                MAV_RESULT_ACCEPTED
            }
            Err(r) => self.refuse(r, out),
        }
    }

    /// DO_SET_MODE: the commander decides.
    fn cmd_set_mode(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        let limits = self.limits();
        let now = self.time_s();
        match self
            .commander
            .set_mode_command([p[0], p[1], p[2]], now, &limits)
        {
            Ok(ModeChange::Switch(mode)) => {
                self.set_mode(mode, out);
                MAV_RESULT_ACCEPTED
            }
            Ok(ModeChange::Unchanged) => MAV_RESULT_ACCEPTED,
            Err(r) => self.refuse(r, out),
        }
    }

    /// NAV_TAKEOFF: AUTO.TAKEOFF to param7 (AMSL; NaN: MIS_TAKEOFF_ALT above home).
    fn cmd_takeoff(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if p[6].is_infinite() {
            return MAV_RESULT_DENIED;
        }
        self.commander.clear_failsafe();
        self.set_mode(FlightMode::Takeoff, out);
        let wanted = setpoint::decode_takeoff_altitude(p[6], &self.frame);
        self.navigator
            .set_takeoff_altitude(wanted, &self.params, &mut self.texts, out);
        MAV_RESULT_ACCEPTED
    }

    /// DO_REPOSITION: hold at the point the codec decoded, if the navigator takes it.
    fn cmd_reposition(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        let flying = self.commander.armed() && !self.sim.state().on_ground;
        let cmd = setpoint::decode_reposition(p, self.int_xy, &self.frame);
        match self.navigator.reposition(
            cmd,
            flying,
            self.sim.state(),
            &self.frame,
            &mut self.texts,
            out,
        ) {
            Ok((target, yaw)) => {
                self.commander.clear_failsafe();
                self.set_mode(FlightMode::Hold, out);
                self.navigator.hold_at(target, yaw);
                MAV_RESULT_ACCEPTED
            }
            Err(result) => result,
        }
    }

    /// DO_SET_HOME: param1 1 here, 0 the point of params 5-7 (COMMAND_INT: x, y); a point outside
    /// the flight envelope or a malformed command is DENIED.
    fn cmd_set_home(&mut self, p: &[f32; 7]) -> MavResult {
        let home = match setpoint::decode_set_home(p, self.int_xy, &self.frame) {
            Ok(Some(h)) => h,
            Ok(None) => self.sim.state().position_enu,
            Err(()) => return MAV_RESULT_DENIED,
        };
        if (home - self.frame.origin_enu).norm() >= crate::commander::ENVELOPE_RADIUS_M {
            return MAV_RESULT_DENIED;
        }
        self.navigator.set_home(home);
        MAV_RESULT_ACCEPTED
    }

    /// DO_FLIGHTTERMINATION: param1 above 0.5 stops the motors at once (PX4's termination: the
    /// vehicle falls); otherwise nothing.
    fn cmd_flight_termination(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if !p[0].is_finite() {
            return MAV_RESULT_DENIED;
        }
        if p[0] > 0.5 && self.commander.armed() {
            self.say(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                "Flight termination: motors stopped",
                out,
            );
            self.commander.set_crashed();
            self.disarm("Disarmed: flight termination", out);
        }
        MAV_RESULT_ACCEPTED
    }

    /// DO_LAND_START: fly the mission from its DO_LAND_START marker (the landing sequence), as PX4;
    /// FAILED when the mission has none, DENIED on the ground.
    fn cmd_land_start(&mut self, out: &mut Vec<Out>) -> MavResult {
        if !self.commander.armed() || self.sim.state().on_ground {
            return MAV_RESULT_DENIED;
        }
        let Some(seq) = self
            .mission
            .items()
            .iter()
            .position(|it| it.command == MavCmd::MAV_CMD_DO_LAND_START)
            .and_then(|i| u16::try_from(i).ok())
        else {
            return MAV_RESULT_FAILED;
        };
        self.mission.set_current(seq);
        out.push(Out {
            to: Dest::All,
            msg: self.mission.mission_current_msg(),
        });
        if self.commander.mode() == FlightMode::Mission {
            self.navigator.restart_mission(&self.mission);
            self.pos_ctl.reset();
        } else {
            self.navigator.forget_progress();
            self.set_mode(FlightMode::Mission, out);
        }
        MAV_RESULT_ACCEPTED
    }

    /// DO_PAUSE_CONTINUE: param1 0 pauses (Hold, PX4's AUTO.LOITER), 1 continues the paused mode.
    fn cmd_pause_continue(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if p[0] == 0.0 {
            if !self.commander.armed() || self.sim.state().on_ground {
                return MAV_RESULT_DENIED;
            }
            self.navigator.pause(self.commander.mode());
            self.set_mode(FlightMode::Hold, out);
            MAV_RESULT_ACCEPTED
        } else if p[0] == 1.0 {
            match self.navigator.resume(self.commander.mode()) {
                Some(m) => {
                    self.set_mode(m, out);
                    MAV_RESULT_ACCEPTED
                }
                None => MAV_RESULT_DENIED,
            }
        } else {
            MAV_RESULT_DENIED
        }
    }

    /// DO_SET_MISSION_CURRENT: param1 the item.
    fn cmd_set_mission_current(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0 && p[0] <= 65535.0) {
            return MAV_RESULT_DENIED;
        }
        let seq = p[0] as u16;
        if !self.mission.set_current(seq) {
            return MAV_RESULT_DENIED;
        }
        self.navigator.set_current_item(seq);
        out.push(Out {
            to: Dest::All,
            msg: self.mission.mission_current_msg(),
        });
        MAV_RESULT_ACCEPTED
    }

    /// MISSION_START: param1 the first item (-1 or NaN: the current one), as PX4; enters (or
    /// restarts) AUTO.MISSION.
    fn cmd_mission_start(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        let count = self.mission.items().len();
        if count == 0 {
            return MAV_RESULT_DENIED;
        }
        let first = p[0];
        if first.is_finite() && first >= 0.0 {
            if first.fract() != 0.0 || first as usize >= count {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Mission start: no item {first} (the mission has {count})"),
                    out,
                );
                return MAV_RESULT_DENIED;
            }
            self.mission.set_current(first as u16);
            self.navigator.forget_progress();
            out.push(Out {
                to: Dest::All,
                msg: self.mission.mission_current_msg(),
            });
        } else if !(first.is_nan() || first == -1.0) {
            return MAV_RESULT_DENIED;
        }
        if self.commander.mode() == FlightMode::Mission {
            self.navigator.restart_mission(&self.mission);
            self.pos_ctl.reset();
        } else {
            self.set_mode(FlightMode::Mission, out);
        }
        MAV_RESULT_ACCEPTED
    }

    /// GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL of param1's message on this link.
    fn cmd_get_message_interval(
        &mut self,
        link: LinkId,
        p: &[f32; 7],
        out: &mut Vec<Out>,
    ) -> MavResult {
        if !(p[0].is_finite() && p[0] >= 0.0 && p[0].fract() == 0.0) {
            return MAV_RESULT_DENIED;
        }
        let id = p[0] as u32;
        let known = self.message(id).is_some();
        let interval_us = self.telemetry.interval_us(link, id, known);
        out.push(reply(
            link,
            MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                interval_us,
                message_id: id.min(u32::from(u16::MAX)) as u16,
            }),
        ));
        MAV_RESULT_ACCEPTED
    }

    /// INJECT_FAILURE: motor failures in the simulator (SYS_FAILURE_EN = 1), answered as PX4's
    /// failure injector answers (`commander::failure_injector`); a refused command changes nothing.
    fn cmd_inject_failure(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        let enabled = self.params.get_i32("SYS_FAILURE_EN") == Some(1);
        let rotors = self.sim.state().n_rotors;
        let injection = match decode_inject_failure(p, rotors, enabled) {
            Ok(i) => i,
            Err(result) => {
                if !enabled {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Failure injection disabled: set SYS_FAILURE_EN to 1",
                        out,
                    );
                }
                return result;
            }
        };
        let (efficiency, what) = match injection.failure {
            MotorFailure::Ok => (1.0, "ok".to_owned()),
            MotorFailure::Off => (0.0, "off".to_owned()),
            MotorFailure::Slow => {
                let e = f64::from(self.params.get_f32("SIM_MOT_SLOW_EFF").unwrap_or(0.5));
                (e, format!("slow ({:.0} % thrust)", 100.0 * e))
            }
        };
        if !(0.0..=1.0).contains(&efficiency) {
            return MAV_RESULT_DENIED;
        }
        let rotors: Vec<usize> = injection.rotors().collect();
        for &r in &rotors {
            if self.sim.set_motor_efficiency(r, efficiency).is_err() {
                // Unreachable: the decoder names only the airframe's motors.
                return MAV_RESULT_FAILED;
            }
        }
        let list: Vec<String> = rotors.iter().map(|r| (r + 1).to_string()).collect();
        let noun = if list.len() == 1 { "motor" } else { "motors" };
        self.say(
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Failure injection: {noun} {} {what}", list.join(",")),
            out,
        );
        MAV_RESULT_ACCEPTED
    }

    /// USER_1: the simulation reset, if its parameters make one.
    fn cmd_reset(&mut self, p: &[f32; 7], out: &mut Vec<Out>) -> MavResult {
        if let Err(why) = super::reset::check_reset(p) {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Simulation reset refused: {why}"),
                out,
            );
            return MAV_RESULT_DENIED;
        }
        self.reset(*p, out);
        MAV_RESULT_ACCEPTED
    }

    /// A refused command: its STATUSTEXT, and the result for the COMMAND_ACK.
    fn refuse(&mut self, r: Refusal, out: &mut Vec<Out>) -> MavResult {
        if let Some((severity, text)) = r.text {
            self.say(severity, text, out);
        }
        r.result
    }
}

/// An answer to the sender of the command, on `link`.
fn reply(link: LinkId, msg: MavMessage) -> Out {
    Out {
        to: Dest::Reply(link),
        msg,
    }
}
