//! The autopilot's message handlers: one per message (or microservice), each routing what the codec
//! decoded to the module that owns it.

use mavlink::MavHeader;
use mavlink::dialects::common::*;

use super::Autopilot;
use crate::link::codec;
use crate::link::setpoint::{self, ManualInput};
use crate::link::{Dest, LinkId, Out};
use crate::mission::MissionEvent;

/// COMMAND_ACK of `command` to the sender `to`.
pub(super) fn cmd_ack(command: MavCmd, result: MavResult, to: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.system_id as u8,
        target_component: to.component_id,
    })
}

/// An answer to the sender of the message being handled, on `link`.
fn reply(link: LinkId, msg: MavMessage) -> Out {
    Out {
        to: Dest::Reply(link),
        msg,
    }
}

impl Autopilot {
    /// Routes one message; returns whether it was a valid offboard setpoint for this vehicle. Answers
    /// (COMMAND_ACK, PING, TIMESYNC, MAVFTP, the mission protocol) go to the sender only;
    /// PARAM_VALUE to the whole link, as PX4 (every ground station keeps its list in sync).
    pub(super) fn handle_message(
        &mut self,
        link: LinkId,
        header: MavHeader,
        msg: MavMessage,
        out: &mut Vec<Out>,
    ) -> bool {
        match &msg {
            MavMessage::SET_ATTITUDE_TARGET(d) => return self.on_attitude_target(d),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => return self.on_position_target(d),
            MavMessage::SET_MODE(d) => self.on_set_mode(link, &header, d, out),
            MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GCS => {
                let now = self.time_s();
                self.commander.gcs_heartbeat(now);
            }
            MavMessage::MANUAL_CONTROL(d) => self.on_manual_control(d),
            MavMessage::RC_CHANNELS_OVERRIDE(d) => self.on_rc_override(d),
            MavMessage::COMMAND_LONG(c) => self.on_command_long(link, &header, c, out),
            MavMessage::COMMAND_INT(c) => self.on_command_int(link, &header, c, out),
            MavMessage::PING(p) => self.on_ping(link, &header, p, out),
            MavMessage::TIMESYNC(t) => self.on_timesync(link, &header, t, out),
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => self.on_ftp(link, &header, f, out),
            MavMessage::BATTERY_STATUS(b) => self.on_battery_status(&header, b),
            MavMessage::PARAM_REQUEST_LIST(_)
            | MavMessage::PARAM_REQUEST_READ(_)
            | MavMessage::PARAM_SET(_) => self.on_param(link, &msg, out),
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_ACK(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_SET_CURRENT(_) => self.on_mission(link, &header, &msg, out),
            _ => {}
        }
        false
    }

    /// SET_ATTITUDE_TARGET: the attitude controller's offboard setpoint (and the navigator's
    /// position setpoint is no longer the newest); proof of life for the commander.
    fn on_attitude_target(&mut self, d: &SET_ATTITUDE_TARGET_DATA) -> bool {
        if !self.addressed(d.target_system, d.target_component) {
            return false;
        }
        let Some(sp) = setpoint::decode_attitude_target(d) else {
            return false;
        };
        self.att.set_offboard(sp);
        self.navigator.clear_offboard_position();
        self.commander.offboard_setpoint(self.time_s());
        true
    }

    /// SET_POSITION_TARGET_LOCAL_NED: the navigator's offboard setpoint; proof of life for the
    /// commander.
    fn on_position_target(&mut self, d: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> bool {
        if !self.addressed(d.target_system, d.target_component) {
            return false;
        }
        let here = self.sim.state().position_enu;
        let Some(sp) = setpoint::decode_position_target(d, &self.frame, here) else {
            return false;
        };
        self.navigator.set_offboard_position(sp);
        self.commander.offboard_setpoint(self.time_s());
        true
    }

    /// MANUAL_CONTROL (target 0: any vehicle): the commander's manual input.
    fn on_manual_control(&mut self, d: &MANUAL_CONTROL_DATA) {
        if d.target == self.sysid || d.target == 0 {
            self.on_manual_input(setpoint::decode_manual_control(d));
        }
    }

    /// RC_CHANNELS_OVERRIDE: the commander's manual input.
    fn on_rc_override(&mut self, d: &RC_CHANNELS_OVERRIDE_DATA) {
        if self.addressed(d.target_system, d.target_component) {
            self.on_manual_input(setpoint::decode_rc_override(d));
        }
    }

    /// MAVLink FTP addressed to this vehicle: the FTP server's replies (a burst's packets too), to
    /// the sender, `@PARAM/param.pck` from and to the parameter table; without a served directory
    /// every request is NAKed FileNotFound.
    fn on_ftp(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        f: &FILE_TRANSFER_PROTOCOL_DATA,
        out: &mut Vec<Out>,
    ) {
        if !self.addressed(f.target_system, f.target_component) {
            return;
        }
        let now = self.wall_s();
        let from = (header.system_id as u8, header.component_id);
        let sys_id = self.params.get_i32("MAV_SYS_ID");
        match &mut self.ftp {
            Some(server) => {
                for p in server.handle(from, &f.payload, now, &mut self.params) {
                    out.push(reply(link, ftp_message(p.0, header)));
                }
            }
            None => out.push(reply(link, ftp_nak(f, header))),
        }
        // a param.pck upload sets parameters as PARAM_SET does
        if self.params.get_i32("MAV_SYS_ID") != sys_id {
            self.apply_system_id(out);
        }
    }

    /// BATTERY_STATUS from another component of this system: an external battery (as PX4's
    /// mavlink receiver); other systems' and the autopilot's own are ignored.
    fn on_battery_status(&mut self, header: &MavHeader, b: &BATTERY_STATUS_DATA) {
        if header.system_id == u32::from(self.sysid) && header.component_id != super::COMPONENT_ID {
            let now = self.wall_s();
            self.batteries
                .external(header.component_id, b, now, &self.params);
        }
    }

    /// Manual input, decoded (None: refused), arrived now.
    fn on_manual_input(&mut self, m: Option<ManualInput>) {
        if let Some(m) = m {
            let now = self.time_s();
            self.commander.manual_input(m, now);
        }
    }

    /// SET_MODE: as PX4, a DO_SET_MODE (base mode, custom main, custom sub), acknowledged as one.
    fn on_set_mode(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        d: &SET_MODE_DATA,
        out: &mut Vec<Out>,
    ) {
        if d.target_system != self.sysid {
            return;
        }
        let (main, sub) = crate::mode::split_custom_mode(d.custom_mode);
        let p = [
            f32::from(d.base_mode.bits()),
            main as f32,
            sub as f32,
            0.0,
            0.0,
            0.0,
            0.0,
        ];
        self.acknowledged(link, header, MavCmd::MAV_CMD_DO_SET_MODE, p, out);
    }

    /// COMMAND_LONG addressed to this vehicle.
    fn on_command_long(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        c: &COMMAND_LONG_DATA,
        out: &mut Vec<Out>,
    ) {
        if self.addressed(c.target_system, c.target_component) {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ];
            self.acknowledged(link, header, c.command, p, out);
        }
    }

    /// COMMAND_INT addressed to this vehicle: x and y (degrees * 1e7 in global frames) and the
    /// frame travel with it while it is handled.
    fn on_command_int(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        c: &COMMAND_INT_DATA,
        out: &mut Vec<Out>,
    ) {
        if self.addressed(c.target_system, c.target_component) {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
            ];
            self.int_xy = Some((c.x, c.y, c.frame));
            self.acknowledged(link, header, c.command, p, out);
            self.int_xy = None;
        }
    }

    /// Runs a command and puts its COMMAND_ACK first, before whatever it produced (as PX4 does).
    fn acknowledged(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        cmd: MavCmd,
        p: [f32; 7],
        out: &mut Vec<Out>,
    ) {
        let mark = out.len();
        let result = self.command(link, cmd, p, out);
        out.insert(mark, reply(link, cmd_ack(cmd, result, header)));
    }

    /// PING: a request (target 0/0) is echoed back to its sender.
    fn on_ping(&mut self, link: LinkId, header: &MavHeader, p: &PING_DATA, out: &mut Vec<Out>) {
        if p.target_system == 0 && p.target_component == 0 {
            out.push(reply(
                link,
                MavMessage::PING(PING_DATA {
                    time_usec: p.time_usec,
                    seq: p.seq,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                }),
            ));
        }
    }

    /// TIMESYNC: a request (tc1 = 0) is answered with sim time.
    fn on_timesync(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        t: &TIMESYNC_DATA,
        out: &mut Vec<Out>,
    ) {
        if t.tc1 == 0 {
            out.push(reply(
                link,
                MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (self.time_s() * 1e9) as i64,
                    ts1: t.ts1,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                }),
            ));
        }
    }

    /// The parameter protocol; a changed MAV_SYS_ID takes effect at once.
    fn on_param(&mut self, link: LinkId, msg: &MavMessage, out: &mut Vec<Out>) {
        let o = self.params.handle(msg);
        out.extend(o.replies.into_iter().map(|msg| Out {
            to: Dest::Link(link),
            msg,
        }));
        if let Some(name) = o.changed {
            tracing::info!(param = name, "parameter changed");
            if name == "MAV_SYS_ID" {
                self.apply_system_id(out);
            }
        }
    }

    /// The mission protocol; an upload, a clear or a new current item tells the navigator.
    fn on_mission(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        msg: &MavMessage,
        out: &mut Vec<Out>,
    ) {
        let o = self.mission.handle(
            msg,
            header.system_id as u8,
            header.component_id,
            self.wall_s(),
        );
        out.extend(o.replies.into_iter().map(|msg| reply(link, msg)));
        match o.event {
            Some(MissionEvent::Uploaded) | Some(MissionEvent::Cleared) => {
                self.navigator.forget_progress();
            }
            Some(MissionEvent::CurrentSet(seq)) => self.navigator.set_current_item(seq),
            // The commander's geofence check reads the new fence at the next tick.
            Some(MissionEvent::FenceChanged) | None => {}
        }
    }

    /// MAV_SYS_ID changed: the vehicle takes the new id at once (PX4 at the next boot).
    fn apply_system_id(&mut self, out: &mut Vec<Out>) {
        let Some(id) = self
            .params
            .get_i32("MAV_SYS_ID")
            .and_then(|v| u8::try_from(v).ok())
            .filter(|v| (1..=250).contains(v))
        else {
            return;
        };
        if id != self.sysid {
            self.sysid = id;
            self.params.set_system_id(id);
            self.mission.set_system_id(id);
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("MAVLink system id is now {id}"),
                out,
            );
        }
    }

    /// Whether `incoming` is an offboard setpoint this autopilot would take (addressed to it, valid):
    /// what the lockstep clock steps on.
    pub fn accepts_setpoint(&self, incoming: &codec::Incoming) -> bool {
        match incoming {
            codec::Incoming::Message(_, MavMessage::SET_ATTITUDE_TARGET(d)) => {
                self.addressed(d.target_system, d.target_component)
                    && setpoint::decode_attitude_target(d).is_some()
            }
            codec::Incoming::Message(_, MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)) => {
                self.addressed(d.target_system, d.target_component)
                    && setpoint::decode_position_target(
                        d,
                        &self.frame,
                        self.sim.state().position_enu,
                    )
                    .is_some()
            }
            _ => false,
        }
    }
}

/// MAVLink FTP without a served directory: every request is answered with a NAK (FileNotFound).
fn ftp_nak(req: &FILE_TRANSFER_PROTOCOL_DATA, to: &MavHeader) -> MavMessage {
    use crate::ftp::{FtpError, Payload, op};
    let mut p = Payload(req.payload);
    let opcode = p.opcode();
    p.set_seq(p.seq().wrapping_add(1));
    p.set_opcode(op::NAK);
    p.set_req_opcode(opcode);
    p.set_data(&[FtpError::FileNotFound as u8]);
    ftp_message(p.0, to)
}

/// FILE_TRANSFER_PROTOCOL with `payload`, to the sender `to`.
fn ftp_message(payload: [u8; 251], to: &MavHeader) -> MavMessage {
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: to.system_id as u8,
        target_component: to.component_id,
        payload,
    })
}
