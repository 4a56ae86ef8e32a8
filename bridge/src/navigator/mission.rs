//! AUTO.MISSION: the item sequencing (reached checks, MISSION_ITEM_REACHED / MISSION_CURRENT, the
//! items that end the mission). Where an item flies to is the mission module's rule
//! ([`crate::mission::item_local_position`]).

use mavlink::dialects::common::*;
use nalgebra::Vector3;

use super::{NavContext, Navigator};
use crate::link::{Dest, Out};
use crate::mc_pos_control::{Target, Vertical, Yaw};
use crate::mission::{MissionManager, item_local_position};
use crate::mode::FlightMode;
use crate::telemetry::StatusTexts;

/// The mission progress while in AUTO.MISSION.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct MissionProgress {
    pub(super) seq: u16,
    /// Where the current item flies to (ENU), set when the item starts.
    pub(super) target: Option<Vector3<f64>>,
    pub(super) landing: bool,
    /// The current item is a NAV_TAKEOFF (EXTENDED_SYS_STATE's TAKEOFF, as PX4's takeoff setpoint).
    pub(super) takeoff: bool,
    /// The current item was reached and MISSION_ITEM_REACHED sent (a land item stays current on the
    /// ground until the land detector disarms).
    pub(super) reached: bool,
    /// When the current item started, sim time (NAV_DELAY counts from here), s.
    pub(super) started_s: f64,
}

impl MissionProgress {
    pub(super) fn start(seq: u16) -> Self {
        Self {
            seq,
            target: None,
            landing: false,
            takeoff: false,
            reached: false,
            started_s: f64::NAN,
        }
    }
}

impl Navigator {
    /// The mission was uploaded or cleared: no progress, not started.
    pub(crate) fn forget_progress(&mut self) {
        self.progress = None;
        self.execution = MissionState::MISSION_STATE_NOT_STARTED;
    }

    /// Where the mission's execution stands, as PX4 reports it in MISSION_CURRENT: NOT_STARTED
    /// after an upload, ACTIVE while AUTO.MISSION flies it, PAUSED when another mode took over
    /// part-way, COMPLETE once its last item is done (past the last item, its RTL item, or its land
    /// item touched down and disarmed). An empty mission is reported as NO_MISSION whatever this says.
    pub fn mission_state(&self) -> MissionState {
        self.execution
    }

    /// The mission's land item touched down and the land detector disarmed: the mission is over.
    pub(crate) fn complete_mission(&mut self) {
        self.execution = MissionState::MISSION_STATE_COMPLETE;
    }

    /// The mission's current item changed to `seq` (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT).
    pub(crate) fn set_current_item(&mut self, seq: u16) {
        if let Some(p) = &mut self.progress {
            p.seq = seq;
            p.target = None;
            p.reached = false;
        }
    }

    /// MISSION_START while in AUTO.MISSION: start over at the mission's current item. (The caller
    /// resets the position controller.)
    pub(crate) fn restart_mission(&mut self, mission: &MissionManager) {
        self.progress = Some(MissionProgress::start(mission.current()));
        self.execution = MissionState::MISSION_STATE_ACTIVE;
    }

    /// Whether the mission's land item touched down (the land detector then ends the mission).
    pub(crate) fn mission_landed(&self) -> bool {
        self.progress.is_some_and(|p| p.reached)
    }

    /// The position target of the current mission item; advances through reached items. Ok(None):
    /// no progress (hold); Err(mode): the mission ended in a switch to `mode`.
    pub(super) fn mission_target(
        &mut self,
        ctx: &NavContext<'_>,
        vmax: f64,
        land_speed: f64,
        mission: &mut MissionManager,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> Result<Option<Target>, FlightMode> {
        let items = mission.items().to_vec();
        let Some(mut progress) = self.progress else {
            return Ok(None);
        };
        let s = ctx.state;
        let acc_rad = ctx.params.f64_or("NAV_ACC_RAD", 2.0);
        loop {
            let Some(item) = items.get(progress.seq as usize) else {
                // Past the last item: hold there.
                self.progress = None;
                self.execution = MissionState::MISSION_STATE_COMPLETE;
                texts.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Mission finished, holding",
                    out,
                );
                return Err(FlightMode::Hold);
            };
            let target = match progress.target {
                Some(t) => t,
                None => {
                    let t = item_local_position(item, ctx.frame, self.home_enu, s.position_enu);
                    progress.target = Some(t);
                    progress.landing = item.command == MavCmd::MAV_CMD_NAV_LAND;
                    progress.takeoff = item.command == MavCmd::MAV_CMD_NAV_TAKEOFF;
                    progress.started_s = s.time_s;
                    t
                }
            };
            if progress.reached && item.command == MavCmd::MAV_CMD_NAV_LAND {
                // Touched down: keep pushing down at the land speed over the landing point (no hold
                // target from the air: that would lift off again) until the land detector disarms.
                self.progress = Some(progress);
                return Ok(Some(Target {
                    xy: [target.x, target.y],
                    vertical: Vertical::Speed(-land_speed),
                    yaw: Yaw::Keep,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }));
            }
            let reached = match item.command {
                MavCmd::MAV_CMD_NAV_TAKEOFF => (s.position_enu.z - target.z).abs() < 0.5,
                MavCmd::MAV_CMD_NAV_WAYPOINT => {
                    (s.position_enu.xy() - target.xy()).norm() < acc_rad
                        && (s.position_enu.z - target.z).abs() < 1.0
                }
                MavCmd::MAV_CMD_NAV_LAND => s.on_ground,
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                    mission.set_current(progress.seq);
                    self.progress = None;
                    self.execution = MissionState::MISSION_STATE_COMPLETE;
                    return Err(FlightMode::Rtl);
                }
                MavCmd::MAV_CMD_NAV_LOITER_UNLIM => false,
                // Hold where it is for param1 s (the time-of-day form, param1 < 0, goes on at once).
                MavCmd::MAV_CMD_NAV_DELAY => {
                    let delay = f64::from(item.param1);
                    delay.is_nan() || delay <= 0.0 || s.time_s - progress.started_s >= delay
                }
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                    if item.param2 == -1.0 {
                        self.cruise_speed = None;
                    } else if item.param2.is_finite() && item.param2 > 0.0 {
                        self.cruise_speed = Some(f64::from(item.param2));
                    }
                    true
                }
                _ => true, // DO_ items take effect at once
            };
            if !reached {
                self.progress = Some(progress);
                let vertical = if progress.landing {
                    Vertical::Speed(-land_speed)
                } else {
                    Vertical::Altitude(target.z)
                };
                return Ok(Some(Target {
                    xy: [target.x, target.y],
                    vertical,
                    yaw: Yaw::Keep,
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }));
            }
            out.push(Out {
                to: Dest::All,
                msg: MissionManager::item_reached_msg(progress.seq),
            });
            if item.command == MavCmd::MAV_CMD_NAV_LAND {
                // Landed: reported once; the land detector disarms.
                progress.reached = true;
                continue;
            }
            progress.seq += 1;
            progress.target = None;
            progress.reached = false;
            if (progress.seq as usize) < items.len() {
                mission.set_current(progress.seq);
                out.push(Out {
                    to: Dest::All,
                    msg: mission.mission_current_msg(),
                });
            }
        }
    }
}
