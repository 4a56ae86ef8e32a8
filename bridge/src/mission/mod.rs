//! The mission microservice (MISSION_INT protocol), PX4 flavour: upload, download, clear, set
//! current, and the MISSION_CURRENT / MISSION_ITEM_REACHED reports.
//!
//! [`MissionManager`] stores the mission as MISSION_ITEM_INT payloads and is driven by two calls:
//! [`MissionManager::handle`] for every received message (with the sender's system and component
//! ids, to which every reply is addressed) and [`MissionManager::poll`] periodically, which
//! re-sends an unanswered upload request after 0.25 s and gives the upload up after 10 requests.
//! An upload replaces the stored mission only once every item has arrived and been accepted; an
//! aborted or timed-out upload keeps the old mission. The plan (mission) and the geofence
//! (`mission_type` FENCE, checked and parsed by [`crate::geofence`]: an upload whose items do not
//! make a fence is refused with the item's MISSION_ACK result and the old fence kept) are stored;
//! the rally list is reported empty and its uploads refused with `MAV_MISSION_UNSUPPORTED`.
//!
//! Supported items: NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM,
//! DO_CHANGE_SPEED, in the frames GLOBAL, GLOBAL_INT, GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
//! and MISSION. Legacy MISSION_REQUEST is answered with MISSION_ITEM_INT (as the spec asks) and
//! legacy MISSION_ITEM is accepted, its latitude and longitude converted to degrees * 1e7.
//!
//! This module is the protocol's state machine; what an item is (which ones are stored, the legacy
//! conversion, and where an item flies to: [`item_local_position`]) is in `items`.

// The protocol has to handle deprecated messages (MISSION_ITEM, MISSION_REQUEST,
// MISSION_SET_CURRENT) and frames (GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT) that clients still send.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_INT_DATA,
    MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_INT_DATA, MavMessage, MavMissionResult,
    MavMissionType, MavSeverity, MissionState,
};

use crate::geofence::{FenceBuilder, Geofence};
use crate::params::{VEHICLE_SYSTEM_ID, addressed_to, statustext};

mod items;
pub mod slots;

pub use items::item_local_position;
use items::{check_item, from_legacy};

/// Seconds without an answer before an upload request is sent again.
pub const REQUEST_TIMEOUT_S: f64 = 0.25;
/// Requests sent for one item (the first included) before an upload is given up.
pub const MAX_REQUEST_TRIES: u32 = 10;
/// The most items a mission may have; a larger MISSION_COUNT is answered `MAV_MISSION_NO_SPACE`.
pub const MAX_MISSION_ITEMS: u16 = 1000;

/// What a handled message changed in the stored mission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionEvent {
    /// A complete new mission was accepted and replaced the old one; the current item is 0.
    Uploaded,
    /// The mission was cleared (MISSION_CLEAR_ALL, or an upload of 0 items).
    Cleared,
    /// The current item was set to this sequence number (MISSION_SET_CURRENT).
    CurrentSet(u16),
    /// A new geofence was accepted, or the geofence was cleared.
    FenceChanged,
}

/// What [`MissionManager::handle`] did with a message.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MissionOutcome {
    /// Messages to send back to the sender, in order.
    pub replies: Vec<MavMessage>,
    /// The change to the stored mission, if any.
    pub event: Option<MissionEvent>,
}

/// An upload in progress.
#[derive(Debug, Clone)]
struct Upload {
    system: u8,
    component: u8,
    /// MISSION or FENCE.
    ty: MavMissionType,
    /// A fence upload's items, checked as they come.
    fence: Option<FenceBuilder>,
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
    last_request_s: f64,
    tries: u32,
}

impl Upload {
    fn next_seq(&self) -> u16 {
        // items.len() < count <= MAX_MISSION_ITEMS, so this never saturates.
        u16::try_from(self.items.len()).unwrap_or(u16::MAX)
    }

    fn request(&self) -> MavMessage {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: self.next_seq(),
            target_system: self.system,
            target_component: self.component,
            mission_type: self.ty,
        })
    }
}

/// The vehicle's mission store and the MAVLink mission protocol state.
#[derive(Debug, Clone)]
pub struct MissionManager {
    items: Vec<MISSION_ITEM_INT_DATA>,
    fence_items: Vec<MISSION_ITEM_INT_DATA>,
    fence: Geofence,
    current: u16,
    state: MissionState,
    mission_mode: u8,
    upload: Option<Upload>,
    /// Partner, count and type of the last completed upload: a repeat of its last item re-sends
    /// the ACK.
    last_upload: Option<(u8, u8, u16, MavMissionType)>,
    system_id: u8,
}

impl Default for MissionManager {
    fn default() -> Self {
        Self::new()
    }
}

fn ack(system: u8, component: u8, result: MavMissionResult, ty: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: system,
        target_component: component,
        mavtype: result,
        mission_type: ty,
        opaque_id: 0,
    })
}

impl MissionManager {
    /// The system id the requests must address (the vehicle's own).
    pub fn set_system_id(&mut self, system_id: u8) {
        self.system_id = system_id;
    }

    /// An empty mission, no upload in progress.
    pub fn new() -> Self {
        Self {
            items: Vec::new(),
            fence_items: Vec::new(),
            fence: Geofence::default(),
            current: 0,
            state: MissionState::MISSION_STATE_NO_MISSION,
            mission_mode: 0,
            upload: None,
            last_upload: None,
            system_id: VEHICLE_SYSTEM_ID,
        }
    }

    /// The stored mission items, in sequence order (`target_system` / `target_component` 0,
    /// `mission_type` MISSION; other fields as uploaded).
    pub fn items(&self) -> &[MISSION_ITEM_INT_DATA] {
        &self.items
    }

    /// The stored geofence items, in sequence order (as [`MissionManager::items`]).
    pub fn fence_items(&self) -> &[MISSION_ITEM_INT_DATA] {
        &self.fence_items
    }

    /// The geofence the stored fence items make (empty: none).
    pub fn fence(&self) -> &Geofence {
        &self.fence
    }

    /// The current item's sequence number (0 for an empty mission).
    pub fn current(&self) -> u16 {
        self.current
    }

    /// Whether an upload is in progress.
    pub fn is_uploading(&self) -> bool {
        self.upload.is_some()
    }

    /// Makes `seq` the current item (the autopilot advancing through the mission, or
    /// MAV_CMD_DO_SET_MISSION_CURRENT). Returns whether it did: `false` (nothing changed) when no
    /// item has that number.
    pub fn set_current(&mut self, seq: u16) -> bool {
        if usize::from(seq) < self.items.len() {
            self.current = seq;
            true
        } else {
            false
        }
    }

    /// What the autopilot is doing with the mission, reported in MISSION_CURRENT's extension
    /// fields: `state` (NOT_STARTED, ACTIVE, PAUSED, COMPLETE; an empty mission always reports
    /// NO_MISSION) and whether the vehicle is in a mode that executes it (`mission_mode` 1, else
    /// 2). An upload or clear resets it to NOT_STARTED / NO_MISSION.
    pub fn set_execution(&mut self, state: MissionState, in_mission_mode: bool) {
        self.state = state;
        self.mission_mode = if in_mission_mode { 1 } else { 2 };
    }

    /// What [`MissionManager::set_execution`] set last: the state and whether in mission mode.
    pub fn execution(&self) -> (MissionState, bool) {
        (self.state, self.mission_mode == 1)
    }

    /// MISSION_CURRENT: the current sequence number, `total` the number of items (`u16::MAX` when
    /// there is no mission, as the spec asks), the mission state and mode (see
    /// [`MissionManager::set_execution`]); the mission, fence and rally ids 0 (not supported).
    pub fn mission_current_msg(&self) -> MavMessage {
        let (total, state) = if self.items.is_empty() {
            (u16::MAX, MissionState::MISSION_STATE_NO_MISSION)
        } else {
            (
                u16::try_from(self.items.len()).unwrap_or(u16::MAX),
                self.state,
            )
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.current,
            total,
            mission_state: state,
            mission_mode: self.mission_mode,
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    /// MISSION_ITEM_REACHED for an item.
    pub fn item_reached_msg(seq: u16) -> MavMessage {
        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq })
    }

    /// Handles one received message from `(from_system, from_component)` at time `now_s` (seconds
    /// on any monotonic clock, the same as [`MissionManager::poll`]'s; wall time, since clients
    /// time out in wall time). Replies are addressed to the sender. Messages whose target is
    /// another system (not 1, not 0) or another component (not 1, not 0), and messages of other
    /// protocols, give an empty outcome.
    pub fn handle(
        &mut self,
        msg: &MavMessage,
        from_system: u8,
        from_component: u8,
        now_s: f64,
    ) -> MissionOutcome {
        let from = (from_system, from_component);
        match msg {
            MavMessage::MISSION_REQUEST_LIST(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_request_list(d.mission_type, from)
            }
            MavMessage::MISSION_REQUEST_INT(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_request_item(d.seq, d.mission_type, from)
            }
            MavMessage::MISSION_REQUEST(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_request_item(d.seq, d.mission_type, from)
            }
            MavMessage::MISSION_COUNT(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_count(d, from, now_s)
            }
            MavMessage::MISSION_ITEM_INT(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_item(d.clone(), None, from, now_s)
            }
            MavMessage::MISSION_ITEM(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                let (item, err) = from_legacy(d);
                self.on_item(item, err, from, now_s)
            }
            MavMessage::MISSION_ACK(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_ack(d, from)
            }
            MavMessage::MISSION_CLEAR_ALL(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_clear(d.mission_type, from)
            }
            MavMessage::MISSION_SET_CURRENT(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.on_set_current(d.seq)
            }
            _ => MissionOutcome::default(),
        }
    }

    /// Upload housekeeping, to be called often (every 50 ms or so): re-sends the pending
    /// MISSION_REQUEST_INT when [`REQUEST_TIMEOUT_S`] passed without an answer; after
    /// [`MAX_REQUEST_TRIES`] requests for the same item, abandons the upload (the old mission is
    /// kept) and tells the partner with MISSION_ACK `MAV_MISSION_OPERATION_CANCELLED`. The messages
    /// go to the upload partner (the sender of the MISSION_COUNT).
    pub fn poll(&mut self, now_s: f64) -> Vec<MavMessage> {
        let Some(up) = self.upload.as_mut() else {
            return Vec::new();
        };
        if now_s - up.last_request_s < REQUEST_TIMEOUT_S {
            return Vec::new();
        }
        if up.tries >= MAX_REQUEST_TRIES {
            let msg = ack(
                up.system,
                up.component,
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                up.ty,
            );
            tracing::warn!(
                seq = up.next_seq(),
                tries = up.tries,
                "mission upload timed out, old mission kept"
            );
            self.upload = None;
            return vec![msg];
        }
        up.tries += 1;
        up.last_request_s = now_s;
        vec![up.request()]
    }

    fn on_request_list(&self, ty: MavMissionType, (sys, comp): (u8, u8)) -> MissionOutcome {
        let count = match ty {
            MavMissionType::MAV_MISSION_TYPE_MISSION => {
                u16::try_from(self.items.len()).unwrap_or(u16::MAX)
            }
            MavMissionType::MAV_MISSION_TYPE_FENCE => {
                u16::try_from(self.fence_items.len()).unwrap_or(u16::MAX)
            }
            MavMissionType::MAV_MISSION_TYPE_RALLY => 0,
            MavMissionType::MAV_MISSION_TYPE_ALL => {
                return reply(ack(
                    sys,
                    comp,
                    MavMissionResult::MAV_MISSION_UNSUPPORTED,
                    ty,
                ));
            }
        };
        reply(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: sys,
            target_component: comp,
            mission_type: ty,
            opaque_id: 0,
        }))
    }

    fn on_request_item(
        &self,
        seq: u16,
        ty: MavMissionType,
        (sys, comp): (u8, u8),
    ) -> MissionOutcome {
        let item = match ty {
            MavMissionType::MAV_MISSION_TYPE_MISSION => self.items.get(usize::from(seq)),
            MavMissionType::MAV_MISSION_TYPE_FENCE => self.fence_items.get(usize::from(seq)),
            _ => None,
        };
        let is_mission = ty == MavMissionType::MAV_MISSION_TYPE_MISSION;
        match item {
            Some(item) => reply(MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                target_system: sys,
                target_component: comp,
                current: u8::from(is_mission && seq == self.current),
                mission_type: ty,
                ..item.clone()
            })),
            None => reply(ack(
                sys,
                comp,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                ty,
            )),
        }
    }

    fn on_count(
        &mut self,
        d: &MISSION_COUNT_DATA,
        (sys, comp): (u8, u8),
        now_s: f64,
    ) -> MissionOutcome {
        let ty = d.mission_type;
        if !matches!(
            ty,
            MavMissionType::MAV_MISSION_TYPE_MISSION | MavMissionType::MAV_MISSION_TYPE_FENCE
        ) {
            return reply(ack(
                sys,
                comp,
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
                d.mission_type,
            ));
        }
        if let Some(up) = &self.upload
            && (up.system, up.component) != (sys, comp)
        {
            // Another client is uploading; it keeps the transaction until it ends or times out.
            return reply(ack(
                sys,
                comp,
                MavMissionResult::MAV_MISSION_DENIED,
                d.mission_type,
            ));
        }
        if d.count > MAX_MISSION_ITEMS {
            self.upload = None;
            return reply(ack(
                sys,
                comp,
                MavMissionResult::MAV_MISSION_NO_SPACE,
                d.mission_type,
            ));
        }
        if d.count == 0 {
            self.upload = None;
            self.last_upload = None;
            let event = self.clear_type(ty);
            return MissionOutcome {
                replies: vec![ack(
                    sys,
                    comp,
                    MavMissionResult::MAV_MISSION_ACCEPTED,
                    d.mission_type,
                )],
                event: Some(event),
            };
        }
        let up = Upload {
            system: sys,
            component: comp,
            ty,
            fence: (ty == MavMissionType::MAV_MISSION_TYPE_FENCE).then(FenceBuilder::default),
            count: d.count,
            items: Vec::with_capacity(usize::from(d.count)),
            last_request_s: now_s,
            tries: 1,
        };
        let request = up.request();
        self.upload = Some(up);
        self.last_upload = None;
        reply(request)
    }

    fn on_item(
        &mut self,
        mut item: MISSION_ITEM_INT_DATA,
        conversion_error: Option<MavMissionResult>,
        (sys, comp): (u8, u8),
        now_s: f64,
    ) -> MissionOutcome {
        let ty = item.mission_type;
        let Some(up) = self.upload.as_mut() else {
            // The last item again: our ACK was lost, send it again.
            if let Some((s, c, count, last_ty)) = self.last_upload
                && (s, c, last_ty) == (sys, comp, ty)
                && item.seq.checked_add(1) == Some(count)
            {
                return reply(ack(sys, comp, MavMissionResult::MAV_MISSION_ACCEPTED, ty));
            }
            return MissionOutcome::default();
        };
        if (up.system, up.component, up.ty) != (sys, comp, ty) {
            return MissionOutcome::default();
        }
        up.last_request_s = now_s;
        up.tries = 1;
        if item.seq != up.next_seq() {
            return reply(up.request());
        }
        let refused = match up.fence.as_mut() {
            Some(fence) => conversion_error.or_else(|| {
                fence.push(&item).err().map(|e| {
                    tracing::warn!("{e}");
                    e.result()
                })
            }),
            None => check_item(&item).or(conversion_error),
        };
        if let Some(result) = refused {
            tracing::warn!(seq = item.seq, command = ?item.command, frame = ?item.frame, ?result,
                ?ty, "mission item refused, upload aborted");
            self.upload = None;
            return reply(ack(sys, comp, result, ty));
        }
        item.target_system = 0;
        item.target_component = 0;
        if up.fence.is_some() {
            crate::geofence::stored_form(&mut item);
        }
        up.items.push(item);
        if up.items.len() < usize::from(up.count) {
            return reply(up.request());
        }
        let count = up.count;
        let Some(done) = self.upload.take() else {
            return MissionOutcome::default();
        };
        let event = match done.fence {
            Some(builder) => match builder.finish() {
                Ok(fence) => {
                    self.fence = fence;
                    self.fence_items = done.items;
                    tracing::info!(items = count, "geofence uploaded");
                    MissionEvent::FenceChanged
                }
                Err(e) => {
                    tracing::warn!("{e}; geofence upload refused, old fence kept");
                    return reply(ack(sys, comp, e.result(), ty));
                }
            },
            None => {
                self.items = done.items;
                self.current = 0;
                self.state = MissionState::MISSION_STATE_NOT_STARTED;
                tracing::info!(items = count, "mission uploaded");
                MissionEvent::Uploaded
            }
        };
        self.last_upload = Some((sys, comp, count, ty));
        MissionOutcome {
            replies: vec![ack(sys, comp, MavMissionResult::MAV_MISSION_ACCEPTED, ty)],
            event: Some(event),
        }
    }

    fn on_ack(&mut self, d: &MISSION_ACK_DATA, from: (u8, u8)) -> MissionOutcome {
        // A download needs no state; an ACK with an error from the upload partner cancels the
        // upload.
        if let Some(up) = &self.upload
            && (up.system, up.component) == from
            && d.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED
        {
            tracing::info!(result = ?d.mavtype, "mission upload cancelled by the client");
            self.upload = None;
        }
        MissionOutcome::default()
    }

    fn on_clear(&mut self, ty: MavMissionType, (sys, comp): (u8, u8)) -> MissionOutcome {
        let mut out = reply(ack(sys, comp, MavMissionResult::MAV_MISSION_ACCEPTED, ty));
        if ty == MavMissionType::MAV_MISSION_TYPE_RALLY {
            return out;
        }
        if self
            .upload
            .as_ref()
            .is_some_and(|up| ty == MavMissionType::MAV_MISSION_TYPE_ALL || up.ty == ty)
        {
            self.upload = None;
        }
        self.last_upload = None;
        if ty == MavMissionType::MAV_MISSION_TYPE_ALL {
            // The fence goes too; the mission's event is the one the navigator needs.
            self.clear_type(MavMissionType::MAV_MISSION_TYPE_FENCE);
            out.event = Some(self.clear_type(MavMissionType::MAV_MISSION_TYPE_MISSION));
        } else {
            out.event = Some(self.clear_type(ty));
        }
        out
    }

    /// Empties the mission (MISSION) or the fence (FENCE); what changed.
    fn clear_type(&mut self, ty: MavMissionType) -> MissionEvent {
        if ty == MavMissionType::MAV_MISSION_TYPE_FENCE {
            self.fence_items.clear();
            self.fence = Geofence::default();
            MissionEvent::FenceChanged
        } else {
            self.clear();
            MissionEvent::Cleared
        }
    }

    fn on_set_current(&mut self, seq: u16) -> MissionOutcome {
        if self.set_current(seq) {
            MissionOutcome {
                replies: vec![self.mission_current_msg()],
                event: Some(MissionEvent::CurrentSet(seq)),
            }
        } else {
            reply(statustext(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!(
                    "Mission: item {seq} out of range ({} items)",
                    self.items.len()
                ),
            ))
        }
    }

    fn clear(&mut self) {
        self.items.clear();
        self.current = 0;
        self.state = MissionState::MISSION_STATE_NO_MISSION;
    }
}

fn reply(msg: MavMessage) -> MissionOutcome {
    MissionOutcome {
        replies: vec![msg],
        event: None,
    }
}

#[cfg(test)]
mod tests;
