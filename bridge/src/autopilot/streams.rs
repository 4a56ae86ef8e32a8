//! The autopilot's telemetry: the snapshot of the vehicle each message is built from, the streams
//! due on each link, and the lockstep end-of-step ODOMETRY.

use mavlink::dialects::common::MavMessage;

use super::Autopilot;
use crate::link::codec::NedState;
use crate::link::{Dest, LinkId, Out};
use crate::telemetry::{ODOMETRY_ID, Snapshot, home_position};

impl Autopilot {
    /// The vehicle state in MAVLink's frames, now.
    pub(super) fn ned(&self) -> NedState {
        NedState::new(
            self.sim.state(),
            &self.frame,
            &self.accel_enu,
            self.sim_config.gravity_m_s2,
            self.time_s(),
        )
    }

    fn snapshot(&self) -> Snapshot<'_> {
        let s = self.sim.state();
        let mode = self.commander.mode();
        Snapshot {
            ned: self.ned(),
            state: s,
            frame: &self.frame,
            home_enu: self.navigator.home_enu(),
            mode,
            armed: self.commander.armed(),
            failsafe: self.commander.failsafe(),
            crashed: self.commander.crashed(),
            prearm_ok: self
                .commander
                .prearm_check(self.time_s(), &self.limits())
                .is_ok(),
            geofence_present: !self.mission.fence().is_empty(),
            geofence_breached: self.commander.geofence_breached(),
            landed_state: self.navigator.landed_state(mode, s.on_ground),
            mission: &self.mission,
            last_cmd: &self.last_cmd,
            max_thrust_n: self.sim_config.airframe.max_thrust_n(),
            batteries: self.batteries.reports(&self.params, self.wall_s()),
            time_s: self.time_s(),
            manual: self.commander.live_manual(self.time_s()),
            max_rotor_rad_s: self.sim_config.airframe.max_rot_velocity_rad_s,
        }
    }

    /// Appends the streams of every link that are due at the current sim time, each at most once.
    pub fn telemetry(&mut self, out: &mut Vec<Out>) {
        self.telemetry_except(out, None);
    }

    /// Lockstep: the due streams, then ODOMETRY last on `link` as the end-of-step marker (its own
    /// stream on that link is folded into the marker, so it comes once).
    pub fn lockstep_telemetry(&mut self, link: LinkId, out: &mut Vec<Out>) {
        self.telemetry_except(out, Some((link, ODOMETRY_ID)));
        out.push(Out {
            to: Dest::Link(link),
            msg: self.odometry(),
        });
    }

    fn telemetry_except(&mut self, out: &mut Vec<Out>, skip: Option<(LinkId, u32)>) {
        let due = self.telemetry.due(self.time_s());
        let home = self.navigator.home_enu();
        let home_changed = self.home_sent != Some(home);
        self.home_sent = Some(home);
        let v = self.snapshot();
        if home_changed {
            // HOME_POSITION at once when home is set or moves (arming, DO_SET_HOME), besides the
            // 0.5 Hz stream, so that a client's home is never stale.
            out.push(Out {
                to: Dest::All,
                msg: home_position(v.frame, &v.home_enu, v.time_s),
            });
        }
        for (link, id) in due {
            if skip == Some((link, id)) {
                continue;
            }
            for msg in self.telemetry.messages(id, &v) {
                out.push(Out {
                    to: Dest::Link(link),
                    msg,
                });
            }
        }
    }

    /// ODOMETRY now, as the lockstep end-of-step marker.
    pub fn odometry(&self) -> MavMessage {
        self.ned().odometry()
    }

    /// The message with MAVLink id `id`, built from the current state, if the vehicle produces it
    /// (BATTERY_STATUS: the first battery's).
    pub fn message(&self, id: u32) -> Option<MavMessage> {
        self.telemetry.message(id, &self.snapshot())
    }

    /// Every message with id `id` now: one per instance (BATTERY_STATUS: one per battery), else as
    /// [`Autopilot::message`].
    pub fn messages(&self, id: u32) -> Vec<MavMessage> {
        self.telemetry.messages(id, &self.snapshot())
    }
}
