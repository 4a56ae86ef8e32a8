//! The mission module's tests.

use super::*;
use mavlink::dialects::common::{
    MISSION_CLEAR_ALL_DATA, MISSION_ITEM_DATA, MISSION_REQUEST_DATA, MISSION_REQUEST_LIST_DATA,
    MISSION_SET_CURRENT_DATA, MavCmd, MavFrame,
};

const GCS: (u8, u8) = (255, 190);

fn item(
    seq: u16,
    command: MavCmd,
    frame: MavFrame,
    x: i32,
    y: i32,
    z: f32,
) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        // A waypoint's acceptance radius; other commands leave param2 unset (PX4's validation).
        param2: if command == MavCmd::MAV_CMD_NAV_WAYPOINT {
            2.0
        } else {
            0.0
        },
        param3: 0.0,
        param4: f32::NAN,
        x,
        y,
        z,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

fn plan() -> Vec<MISSION_ITEM_INT_DATA> {
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            rel,
            473_977_420,
            85_455_940,
            5.0,
        ),
        item(
            1,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            473_986_420,
            85_455_940,
            10.0,
        ),
        item(
            2,
            MavCmd::MAV_CMD_NAV_LAND,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            473_986_420,
            85_469_000,
            0.0,
        ),
    ]
}

fn count(n: u16, ty: MavMissionType) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: ty,
        opaque_id: 0,
    })
}

fn request_list(ty: MavMissionType, target_system: u8) -> MavMessage {
    MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system,
        target_component: 0,
        mission_type: ty,
    })
}

fn request_int(seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

fn requested_seq(out: &[MavMessage]) -> Vec<u16> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        })
        .collect()
}

fn ack_of(out: &[MavMessage]) -> Option<MISSION_ACK_DATA> {
    out.iter().find_map(|m| match m {
        MavMessage::MISSION_ACK(a) => Some(a.clone()),
        _ => None,
    })
}

/// Uploads `items` in order, checking each request; returns the last outcome.
fn upload(m: &mut MissionManager, items: &[MISSION_ITEM_INT_DATA]) -> MissionOutcome {
    let n = items.len() as u16;
    let mut out = m.handle(
        &count(n, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    for (k, it) in items.iter().enumerate() {
        assert_eq!(requested_seq(&out.replies), vec![k as u16]);
        out = m.handle(
            &MavMessage::MISSION_ITEM_INT(it.clone()),
            GCS.0,
            GCS.1,
            0.01 * k as f64,
        );
        if out.event.is_none() && ack_of(&out.replies).is_some() {
            return out;
        }
    }
    out
}

fn uploaded() -> MissionManager {
    let mut m = MissionManager::new();
    let out = upload(&mut m, &plan());
    assert_eq!(out.event, Some(MissionEvent::Uploaded));
    m
}

type ItemKey = (u16, MavCmd, MavFrame, i32, i32, u32, [u32; 4], u8, u8);

/// The fields a download must reproduce (target addressing excluded; floats by bits, so that
/// NaN compares equal).
fn key(i: &MISSION_ITEM_INT_DATA) -> ItemKey {
    (
        i.seq,
        i.command,
        i.frame,
        i.x,
        i.y,
        i.z.to_bits(),
        [
            i.param1.to_bits(),
            i.param2.to_bits(),
            i.param3.to_bits(),
            i.param4.to_bits(),
        ],
        i.current,
        i.autocontinue,
    )
}

fn keys(items: &[MISSION_ITEM_INT_DATA]) -> Vec<ItemKey> {
    items.iter().map(key).collect()
}

#[test]
fn upload_of_three_items_then_download_yields_the_same_items() {
    let mut m = MissionManager::new();
    let items = plan();
    let out = upload(&mut m, &items);
    assert_eq!(out.event, Some(MissionEvent::Uploaded));
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!((a.target_system, a.target_component), GCS);
    assert_eq!(m.items().len(), 3);
    assert_eq!(m.current(), 0);

    let out = m.handle(
        &request_list(MavMissionType::MAV_MISSION_TYPE_MISSION, 1),
        GCS.0,
        GCS.1,
        1.0,
    );
    let MavMessage::MISSION_COUNT(c) = &out.replies[0] else {
        panic!("expected MISSION_COUNT, got {:?}", out.replies);
    };
    assert_eq!(c.count, 3);
    assert_eq!((c.target_system, c.target_component), GCS);
    assert_eq!(c.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);

    for (k, sent) in items.iter().enumerate() {
        let out = m.handle(&request_int(k as u16), GCS.0, GCS.1, 1.1);
        let MavMessage::MISSION_ITEM_INT(got) = &out.replies[0] else {
            panic!("expected MISSION_ITEM_INT, got {:?}", out.replies);
        };
        assert_eq!(key(got), key(sent));
        assert_eq!((got.target_system, got.target_component), GCS);
        assert_eq!(got.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);
    }
    // The client's final ACK ends the download without a reply.
    let done = ack(
        1,
        1,
        MavMissionResult::MAV_MISSION_ACCEPTED,
        MavMissionType::MAV_MISSION_TYPE_MISSION,
    );
    assert_eq!(
        m.handle(&done, GCS.0, GCS.1, 1.2),
        MissionOutcome::default()
    );
}

#[test]
fn legacy_request_is_answered_with_mission_item_int_and_bad_seq_is_nacked() {
    let mut m = uploaded();
    let legacy = MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq: 1,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let out = m.handle(&legacy, GCS.0, GCS.1, 0.0);
    let MavMessage::MISSION_ITEM_INT(i) = &out.replies[0] else {
        panic!("expected MISSION_ITEM_INT, got {:?}", out.replies);
    };
    assert_eq!((i.seq, i.x), (1, 473_986_420));
    let out = m.handle(&request_int(3), GCS.0, GCS.1, 0.0);
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE);
}

#[test]
fn legacy_mission_item_converts_degrees_to_1e7() {
    let mut m = MissionManager::new();
    let out = m.handle(
        &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(requested_seq(&out.replies), vec![0]);
    let legacy = MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: 47.397_742,
        y: 8.545_594,
        z: 20.0,
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: 1,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let out = m.handle(&legacy, GCS.0, GCS.1, 0.1);
    assert_eq!(out.event, Some(MissionEvent::Uploaded));
    let it = &m.items()[0];
    // f32 keeps about 7 digits: within 1e-5 degrees (about 1 m).
    assert!((it.x - 473_977_420).abs() < 100, "x {}", it.x);
    assert!((it.y - 85_455_940).abs() < 100, "y {}", it.y);
    assert_eq!(it.z, 20.0);
}

#[test]
fn legacy_item_with_nan_position_is_refused() {
    let mut m = uploaded();
    m.handle(
        &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    let legacy = MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: f32::NAN,
        y: 8.5,
        z: 20.0,
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        current: 1,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let out = m.handle(&legacy, GCS.0, GCS.1, 0.1);
    assert_eq!(out.event, None);
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X)
    );
    assert_eq!(m.items().len(), 3);
}

#[test]
fn wrong_seq_re_requests_the_expected_one() {
    let mut m = MissionManager::new();
    let items = plan();
    m.handle(
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(items[0].clone()),
        GCS.0,
        GCS.1,
        0.1,
    );
    assert_eq!(requested_seq(&out.replies), vec![1]);
    // Item 2 before item 1: item 1 is asked for again, nothing stored.
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(items[2].clone()),
        GCS.0,
        GCS.1,
        0.2,
    );
    assert_eq!(requested_seq(&out.replies), vec![1]);
    assert_eq!(out.event, None);
    // A repeat of item 0 too.
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(items[0].clone()),
        GCS.0,
        GCS.1,
        0.3,
    );
    assert_eq!(requested_seq(&out.replies), vec![1]);
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(items[1].clone()),
        GCS.0,
        GCS.1,
        0.4,
    );
    assert_eq!(requested_seq(&out.replies), vec![2]);
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(items[2].clone()),
        GCS.0,
        GCS.1,
        0.5,
    );
    assert_eq!(out.event, Some(MissionEvent::Uploaded));
    assert_eq!(
        m.items().iter().map(|i| i.seq).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
}

#[test]
fn requests_are_addressed_to_the_sender() {
    let mut m = MissionManager::new();
    let out = m.handle(
        &count(2, MavMissionType::MAV_MISSION_TYPE_MISSION),
        42,
        7,
        0.0,
    );
    let MavMessage::MISSION_REQUEST_INT(r) = &out.replies[0] else {
        panic!("{:?}", out.replies);
    };
    assert_eq!((r.target_system, r.target_component, r.seq), (42, 7, 0));
    assert_eq!(r.mission_type, MavMissionType::MAV_MISSION_TYPE_MISSION);
    // Items from someone else are ignored, and a second uploader is denied.
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(plan()[0].clone()),
        GCS.0,
        GCS.1,
        0.1,
    );
    assert_eq!(out, MissionOutcome::default());
    let out = m.handle(
        &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.1,
    );
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_DENIED)
    );
    assert!(m.is_uploading());
}

#[test]
fn unsupported_command_aborts_and_keeps_the_old_mission() {
    let mut m = uploaded();
    let old: Vec<_> = m.items().to_vec();
    let mut bad = plan();
    bad[1].command = MavCmd::MAV_CMD_DO_SET_SERVO;
    let out = upload(&mut m, &bad);
    assert_eq!(out.event, None);
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_UNSUPPORTED)
    );
    assert!(!m.is_uploading());
    assert_eq!(keys(m.items()), keys(&old));
    // The rest of the aborted upload is ignored.
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(bad[2].clone()),
        GCS.0,
        GCS.1,
        1.0,
    );
    assert_eq!(out, MissionOutcome::default());
    assert_eq!(keys(m.items()), keys(&old));
}

#[test]
fn unsupported_frame_aborts_with_unsupported_frame() {
    let mut m = uploaded();
    let mut bad = plan();
    bad[0].frame = MavFrame::MAV_FRAME_LOCAL_NED;
    let out = upload(&mut m, &bad);
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
    );
    assert_eq!(m.items().len(), 3);
    let mut bad = plan();
    bad[2].x = 950_000_000; // latitude 95 degrees
    let out = upload(&mut m, &bad);
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X)
    );
    assert_eq!(key(&m.items()[2]), key(&plan()[2]));
}

#[test]
fn all_supported_commands_and_frames_are_accepted() {
    let mut m = MissionManager::new();
    let frames = [
        MavFrame::MAV_FRAME_GLOBAL,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MavFrame::MAV_FRAME_MISSION,
    ];
    let cmds = [
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        MavCmd::MAV_CMD_NAV_LOITER_UNLIM,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MavCmd::MAV_CMD_NAV_LAND,
        MavCmd::MAV_CMD_NAV_DELAY,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
    ];
    let items: Vec<_> = (0..16u16)
        .map(|k| {
            let cmd = cmds[usize::from(k) % cmds.len()];
            // x, y, z are no slots of these (PX4's parameter validation): left unset.
            let position = !matches!(
                cmd,
                MavCmd::MAV_CMD_DO_CHANGE_SPEED
                    | MavCmd::MAV_CMD_NAV_DELAY
                    | MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
            );
            let (x, y, z) = if position {
                (473_977_420, 85_455_940, 5.0)
            } else {
                (0, 0, 0.0)
            };
            item(k, cmd, frames[usize::from(k) % frames.len()], x, y, z)
        })
        .collect();
    let out = upload(&mut m, &items);
    assert_eq!(out.event, Some(MissionEvent::Uploaded));
    assert_eq!(m.items().len(), 16);
}

#[test]
fn count_zero_and_clear_all_clear_the_mission() {
    let mut m = uploaded();
    let out = m.handle(
        &count(0, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(out.event, Some(MissionEvent::Cleared));
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert!(m.items().is_empty());

    let mut m = uploaded();
    let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let out = m.handle(&clear, GCS.0, GCS.1, 0.0);
    assert_eq!(out.event, Some(MissionEvent::Cleared));
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!((a.target_system, a.target_component), GCS);
    assert!(m.items().is_empty());
    let MavMessage::MISSION_CURRENT(c) = m.mission_current_msg() else {
        panic!("not MISSION_CURRENT");
    };
    assert_eq!(c.total, u16::MAX);
    assert_eq!(c.mission_state, MissionState::MISSION_STATE_NO_MISSION);
}

#[test]
fn set_current_in_and_out_of_range() {
    let mut m = uploaded();
    let set = |seq| {
        MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
            seq,
            target_system: 1,
            target_component: 0,
        })
    };
    let out = m.handle(&set(2), GCS.0, GCS.1, 0.0);
    assert_eq!(out.event, Some(MissionEvent::CurrentSet(2)));
    let MavMessage::MISSION_CURRENT(c) = &out.replies[0] else {
        panic!("{:?}", out.replies);
    };
    assert_eq!((c.seq, c.total), (2, 3));
    assert_eq!(c.mission_state, MissionState::MISSION_STATE_NOT_STARTED);
    assert_eq!(m.current(), 2);
    // The download marks the current item.
    let out = m.handle(&request_int(2), GCS.0, GCS.1, 0.0);
    assert!(matches!(&out.replies[0], MavMessage::MISSION_ITEM_INT(i) if i.current == 1));
    let out = m.handle(&request_int(0), GCS.0, GCS.1, 0.0);
    assert!(matches!(&out.replies[0], MavMessage::MISSION_ITEM_INT(i) if i.current == 0));

    let out = m.handle(&set(3), GCS.0, GCS.1, 0.0);
    assert_eq!(out.event, None);
    let MavMessage::STATUSTEXT(t) = &out.replies[0] else {
        panic!("expected STATUSTEXT, got {:?}", out.replies);
    };
    assert_eq!(t.severity, MavSeverity::MAV_SEVERITY_WARNING);
    assert!(t.text.to_str().is_ok_and(|s| s.contains("out of range")));
    assert_eq!(m.current(), 2);
    assert!(!m.set_current(5));
    assert_eq!(m.current(), 2);
    assert!(m.set_current(1));
    assert_eq!(m.current(), 1);
    m.set_execution(MissionState::MISSION_STATE_ACTIVE, true);
    let MavMessage::MISSION_CURRENT(c) = m.mission_current_msg() else {
        panic!("not MISSION_CURRENT");
    };
    assert_eq!(
        (c.seq, c.mission_state, c.mission_mode),
        (1, MissionState::MISSION_STATE_ACTIVE, 1)
    );
    // A new upload resets the current item.
    upload(&mut m, &plan());
    assert_eq!(m.current(), 0);
}

#[test]
fn the_rally_list_is_empty_and_its_upload_unsupported() {
    let mut m = uploaded();
    let ty = MavMissionType::MAV_MISSION_TYPE_RALLY;
    let out = m.handle(&request_list(ty, 0), GCS.0, GCS.1, 0.0);
    let MavMessage::MISSION_COUNT(c) = &out.replies[0] else {
        panic!("{:?}", out.replies);
    };
    assert_eq!((c.count, c.mission_type), (0, ty));
    let out = m.handle(&count(2, ty), GCS.0, GCS.1, 0.0);
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(
        (a.mavtype, a.mission_type),
        (MavMissionResult::MAV_MISSION_UNSUPPORTED, ty)
    );
    assert!(!m.is_uploading());
    assert_eq!(m.items().len(), 3);
}

fn fence_circle(seq: u16, radius: f32) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: radius,
        x: 473_977_420,
        y: 85_455_940,
        seq,
        command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..Default::default()
    }
}

#[test]
fn a_fence_upload_asks_for_fence_items_and_leaves_the_mission_alone() {
    let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let mut m = uploaded();
    let out = m.handle(&request_list(fence, 0), GCS.0, GCS.1, 0.0);
    let MavMessage::MISSION_COUNT(c) = &out.replies[0] else {
        panic!("{:?}", out.replies);
    };
    assert_eq!((c.count, c.mission_type), (0, fence), "no fence yet");
    let out = m.handle(&count(2, fence), GCS.0, GCS.1, 0.0);
    let MavMessage::MISSION_REQUEST_INT(r) = &out.replies[0] else {
        panic!("{:?}", out.replies);
    };
    assert_eq!((r.seq, r.mission_type), (0, fence));
    // A mission item in the middle of a fence upload is not the fence's.
    let stray = MavMessage::MISSION_ITEM_INT(plan()[0].clone());
    assert!(m.handle(&stray, GCS.0, GCS.1, 0.0).replies.is_empty());
    m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(0, 30.0)),
        GCS.0,
        GCS.1,
        0.0,
    );
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(1, 60.0)),
        GCS.0,
        GCS.1,
        0.0,
    );
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(
        (a.mavtype, a.mission_type),
        (MavMissionResult::MAV_MISSION_ACCEPTED, fence)
    );
    assert_eq!(out.event, Some(MissionEvent::FenceChanged));
    assert_eq!(m.fence_items().len(), 2);
    assert_eq!(m.fence().shapes().len(), 2);
    assert_eq!(m.items().len(), 3, "the mission is untouched");
    // The last fence item again: the ACK again, with the fence's type.
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(1, 60.0)),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(ack_of(&out.replies).map(|a| a.mission_type), Some(fence));
    // A fence upload that times out is cancelled with the fence's type; the fence stays.
    m.handle(&count(1, fence), GCS.0, GCS.1, 10.0);
    let mut t = 10.0;
    let mut cancelled = None;
    for _ in 0..MAX_REQUEST_TRIES + 1 {
        t += 0.3;
        for msg in m.poll(t) {
            if let MavMessage::MISSION_REQUEST_INT(r) = &msg {
                assert_eq!(r.mission_type, fence);
            }
            if let MavMessage::MISSION_ACK(a) = msg {
                cancelled = Some((a.mavtype, a.mission_type));
            }
        }
    }
    assert_eq!(
        cancelled,
        Some((MavMissionResult::MAV_MISSION_OPERATION_CANCELLED, fence))
    );
    assert_eq!(m.fence_items().len(), 2);
    // Count 0 clears the fence only.
    let out = m.handle(&count(0, fence), GCS.0, GCS.1, 20.0);
    assert_eq!(out.event, Some(MissionEvent::FenceChanged));
    assert!(m.fence().is_empty() && m.fence_items().is_empty());
    assert_eq!(m.items().len(), 3);
}

#[test]
fn a_bad_fence_item_aborts_the_upload_and_keeps_the_old_fence() {
    let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let mut m = MissionManager::new();
    m.handle(&count(1, fence), GCS.0, GCS.1, 0.0);
    m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(0, 30.0)),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(m.fence_items().len(), 1);
    m.handle(&count(2, fence), GCS.0, GCS.1, 0.0);
    m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(0, 10.0)),
        GCS.0,
        GCS.1,
        0.0,
    );
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(fence_circle(1, f32::NAN)),
        GCS.0,
        GCS.1,
        0.0,
    );
    let a = ack_of(&out.replies).expect("ack");
    assert_eq!(
        (a.mavtype, a.mission_type),
        (MavMissionResult::MAV_MISSION_INVALID_PARAM1, fence)
    );
    assert_eq!(out.event, None);
    assert!(!m.is_uploading());
    assert_eq!(m.fence_items().len(), 1);
    assert_eq!(m.fence_items()[0].param1, 30.0, "the old fence");
}

#[test]
fn poll_resends_then_gives_up_keeping_the_old_mission() {
    let mut m = uploaded();
    let old = m.items().to_vec();
    m.handle(
        &count(2, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        10.0,
    );
    assert!(m.poll(10.1).is_empty(), "no resend before 0.25 s");
    let mut t = 10.0;
    for _ in 1..MAX_REQUEST_TRIES {
        t += 0.3;
        let out = m.poll(t);
        assert_eq!(requested_seq(&out), vec![0]);
        assert!(m.poll(t + 0.01).is_empty());
    }
    t += 0.3;
    let out = m.poll(t);
    let a = ack_of(&out).expect("cancel ack");
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
    assert_eq!((a.target_system, a.target_component), GCS);
    assert!(!m.is_uploading());
    assert!(m.poll(t + 1.0).is_empty());
    assert_eq!(keys(m.items()), keys(&old));
}

#[test]
fn an_answer_restarts_the_retry_budget() {
    let mut m = MissionManager::new();
    let items = plan();
    m.handle(
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    let mut t = 0.0;
    for _ in 1..MAX_REQUEST_TRIES {
        t += 0.3;
        assert_eq!(requested_seq(&m.poll(t)), vec![0]);
    }
    m.handle(
        &MavMessage::MISSION_ITEM_INT(items[0].clone()),
        GCS.0,
        GCS.1,
        t,
    );
    t += 0.3;
    assert_eq!(requested_seq(&m.poll(t)), vec![1]);
    assert!(m.is_uploading());
}

#[test]
fn a_repeated_last_item_gets_the_ack_again() {
    let mut m = uploaded();
    let out = m.handle(
        &MavMessage::MISSION_ITEM_INT(plan()[2].clone()),
        GCS.0,
        GCS.1,
        1.0,
    );
    assert_eq!(out.event, None);
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
}

#[test]
fn client_cancel_ends_the_upload() {
    let mut m = uploaded();
    m.handle(
        &count(2, MavMissionType::MAV_MISSION_TYPE_MISSION),
        GCS.0,
        GCS.1,
        0.0,
    );
    let cancel = ack(
        1,
        1,
        MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
        MavMissionType::MAV_MISSION_TYPE_MISSION,
    );
    m.handle(&cancel, GCS.0, GCS.1, 0.1);
    assert!(!m.is_uploading());
    assert!(m.poll(5.0).is_empty());
    assert_eq!(m.items().len(), 3);
}

#[test]
fn messages_for_other_systems_are_ignored() {
    let mut m = uploaded();
    let out = m.handle(
        &request_list(MavMissionType::MAV_MISSION_TYPE_MISSION, 7),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(out, MissionOutcome::default());
    let mut c = count(0, MavMissionType::MAV_MISSION_TYPE_MISSION);
    if let MavMessage::MISSION_COUNT(d) = &mut c {
        d.target_system = 7;
    }
    assert_eq!(m.handle(&c, GCS.0, GCS.1, 0.0), MissionOutcome::default());
    assert_eq!(m.items().len(), 3);
    // Broadcast system id is answered.
    let out = m.handle(
        &request_list(MavMissionType::MAV_MISSION_TYPE_MISSION, 0),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert!(matches!(&out.replies[0], MavMessage::MISSION_COUNT(c) if c.count == 3));
}

#[test]
fn too_many_items_is_no_space() {
    let mut m = MissionManager::new();
    let out = m.handle(
        &count(
            MAX_MISSION_ITEMS + 1,
            MavMissionType::MAV_MISSION_TYPE_MISSION,
        ),
        GCS.0,
        GCS.1,
        0.0,
    );
    assert_eq!(
        ack_of(&out.replies).map(|a| a.mavtype),
        Some(MavMissionResult::MAV_MISSION_NO_SPACE)
    );
    assert!(!m.is_uploading());
}

#[test]
fn item_reached_and_empty_mission_current() {
    assert_eq!(
        MissionManager::item_reached_msg(4),
        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 4 })
    );
    let MavMessage::MISSION_CURRENT(c) = MissionManager::new().mission_current_msg() else {
        panic!("not MISSION_CURRENT");
    };
    assert_eq!(
        (c.seq, c.total, c.mission_state),
        (0, u16::MAX, MissionState::MISSION_STATE_NO_MISSION)
    );
}
