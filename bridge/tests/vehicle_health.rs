//! What PX4's mavsdk_tests read of a vehicle's health, driven directly (no sockets): SYS_STATUS's
//! sensor and pre-arm bits as MAVSDK's `telemetry.health()` derives them, HOME_POSITION on a change
//! and on request, EXTENDED_SYS_STATE's landed state, and the geofence (the FENCE mission list,
//! its bad input, the breach check and GF_ACTION). Sim time only, so deterministic.

#![allow(deprecated)] // GLOBAL_RELATIVE_ALT_INT, MISSION_ITEM: what clients still send

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, FlightMode, LinkId, Out};
use gustpilot_bridge::codec::Incoming;
use gustpilot_bridge::params::ParamValue;
use gustpilot_sim::SimConfig;
use mavlink::MavHeader;
use mavlink::dialects::common::*;

mod common;
use common::texts;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn new_ap() -> Autopilot {
    Autopilot::new(&AutopilotConfig::default(), SimConfig::default()).unwrap()
}

fn command(ap: &mut Autopilot, cmd: MavCmd, p: [f32; 7]) -> (MavResult, Vec<Out>) {
    ap.command_long(LinkId::Gcs, GCS, cmd, p)
}

fn send(ap: &mut Autopilot, msg: MavMessage) -> Vec<Out> {
    let mut out = Vec::new();
    ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut out);
    out
}

/// Runs `seconds` of ticks with telemetry after each, as the vehicle's loop does.
fn run(ap: &mut Autopilot, seconds: f64) -> Vec<Out> {
    let mut out = Vec::new();
    let n = (seconds / ap.tick_s()).round() as usize;
    for _ in 0..n {
        ap.tick(&mut out);
        ap.telemetry(&mut out);
    }
    out
}

fn arm(ap: &mut Autopilot) -> MavResult {
    command(
        ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
    .0
}

fn takeoff_to_hold(ap: &mut Autopilot) {
    assert_eq!(arm(ap), MavResult::MAV_RESULT_ACCEPTED);
    command(ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(ap, 10.0);
    assert_eq!(ap.mode(), FlightMode::Hold);
}

fn sys_status(ap: &Autopilot) -> SYS_STATUS_DATA {
    match ap.message(1) {
        Some(MavMessage::SYS_STATUS(s)) => s,
        other => panic!("{other:?}"),
    }
}

/// MAVSDK's telemetry health, as `TelemetryImpl::process_sys_status` derives it:
/// (is_armable, is_local_position_ok, is_global_position_ok, gyro, accel, mag).
fn mavsdk_health(s: &SYS_STATUS_DATA) -> (bool, bool, bool, bool, bool, bool) {
    use MavSysStatusSensor as S;
    let ok = |f: S| {
        s.onboard_control_sensors_present.contains(f)
            && s.onboard_control_sensors_health.contains(f)
    };
    let global = ok(S::MAV_SYS_STATUS_SENSOR_GPS);
    let local = global
        || ok(S::MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW)
        || ok(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION);
    (
        s.onboard_control_sensors_health
            .contains(S::MAV_SYS_STATUS_PREARM_CHECK),
        local,
        global,
        ok(S::MAV_SYS_STATUS_SENSOR_3D_GYRO),
        ok(S::MAV_SYS_STATUS_SENSOR_3D_ACCEL),
        ok(S::MAV_SYS_STATUS_SENSOR_3D_MAG),
    )
}

fn armable(ap: &Autopilot) -> bool {
    mavsdk_health(&sys_status(ap)).0
}

fn one_setpoint(ap: &mut Autopilot) {
    let msg = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        thrust: 0.0,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(0x07),
        ..Default::default()
    });
    send(ap, msg);
}

#[test]
fn a_healthy_vehicle_is_armable_with_local_and_global_position() {
    let ap = new_ap();
    assert_eq!(
        mavsdk_health(&sys_status(&ap)),
        (true, true, true, true, true, true)
    );
    let s = sys_status(&ap);
    assert!(
        s.onboard_control_sensors_enabled
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS)
    );
    // No fence: the GEOFENCE bit healthy (MAVProxy), not present.
    assert!(
        s.onboard_control_sensors_health
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE)
    );
    assert!(
        !s.onboard_control_sensors_present
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE)
    );
}

#[test]
fn the_prearm_bit_is_clear_while_arming_would_be_refused() {
    let mut ap = new_ap();
    // OFFBOARD taken with one setpoint; then the stream is older than COM_OF_LOSS_T: arming in
    // OFFBOARD is refused, and SYS_STATUS says so.
    one_setpoint(&mut ap);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(armable(&ap), "a live setpoint stream");
    run(&mut ap, 1.5);
    assert!(!armable(&ap), "no setpoints for 1.5 s in OFFBOARD");
    assert_eq!(arm(&mut ap), MavResult::MAV_RESULT_DENIED);
    one_setpoint(&mut ap);
    assert!(armable(&ap), "the stream is back");
    assert_eq!(arm(&mut ap), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn the_prearm_bit_is_clear_after_a_flight_termination_until_a_reset() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    assert!(armable(&ap), "armed and healthy");
    command(&mut ap, MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, [1.0; 7]);
    assert!(!armable(&ap));
    assert_eq!(arm(&mut ap), MavResult::MAV_RESULT_DENIED);
    let nan = f32::NAN;
    command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [nan, nan, nan, nan, nan, 0.0, 0.0],
    );
    assert!(armable(&ap), "a reset clears it");
}

fn home_positions(out: &[Out]) -> Vec<HOME_POSITION_DATA> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::HOME_POSITION(h) => Some(h.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn home_position_goes_out_on_a_change_at_0_5_hz_and_on_request() {
    let mut ap = new_ap();
    // The first telemetry: home at once (besides both links' 0.5 Hz streams).
    let mut out = Vec::new();
    ap.telemetry(&mut out);
    let first = home_positions(&out);
    assert!(!first.is_empty());
    // 4 s later: the 0.5 Hz stream on each link, 2 each, nothing else.
    let out = run(&mut ap, 4.0);
    assert_eq!(home_positions(&out).len(), 4, "0.5 Hz on two links");
    // DO_SET_HOME 8 m north: the next telemetry carries the new home.
    let geo = ap.frame().geo;
    let (lat, lon, alt) = geo.to_global([8.0, 0.0, 0.0]);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_HOME,
        [0.0, 0.0, 0.0, 0.0, lat as f32, lon as f32, alt as f32],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut out = Vec::new();
    ap.tick(&mut out);
    ap.telemetry(&mut out);
    let moved = home_positions(&out);
    assert_eq!(
        moved.len(),
        1,
        "one HOME_POSITION, to every link: {moved:?}"
    );
    assert!(moved[0].latitude > first[0].latitude);
    assert!((moved[0].x - 8.0).abs() < 0.5, "north 8 m: {:?}", moved[0]);
    // REQUEST_MESSAGE 242 and GET_HOME_POSITION answer it.
    for (cmd, p1) in [
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0),
        (MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0),
    ] {
        let (r, out) = command(&mut ap, cmd, [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{cmd:?}");
        assert_eq!(home_positions(&out).len(), 1, "{cmd:?}");
        assert_eq!(home_positions(&out)[0].latitude, moved[0].latitude);
    }
}

fn extended(ap: &Autopilot) -> EXTENDED_SYS_STATE_DATA {
    match ap.message(245) {
        Some(MavMessage::EXTENDED_SYS_STATE(e)) => e,
        other => panic!("{other:?}"),
    }
}

#[test]
fn extended_sys_state_goes_on_ground_takeoff_in_air_landing_on_ground() {
    use MavLandedState::*;
    let mut ap = new_ap();
    let e = extended(&ap);
    assert_eq!(e.landed_state, MAV_LANDED_STATE_ON_GROUND);
    // PX4 leaves vtol_state UNDEFINED on a vehicle that is not a VTOL.
    assert_eq!(e.vtol_state, MavVtolState::MAV_VTOL_STATE_UNDEFINED);
    ap.set_param("MIS_TAKEOFF_ALT", ParamValue::F32(5.0))
        .unwrap();
    assert_eq!(arm(&mut ap), MavResult::MAV_RESULT_ACCEPTED);
    command(&mut ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(&mut ap, 1.5);
    assert_eq!(extended(&ap).landed_state, MAV_LANDED_STATE_TAKEOFF);
    run(&mut ap, 10.0);
    assert_eq!(ap.mode(), FlightMode::Hold);
    assert_eq!(extended(&ap).landed_state, MAV_LANDED_STATE_IN_AIR);
    command(&mut ap, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    run(&mut ap, 1.0);
    assert_eq!(extended(&ap).landed_state, MAV_LANDED_STATE_LANDING);
    run(&mut ap, 15.0);
    assert_eq!(extended(&ap).landed_state, MAV_LANDED_STATE_ON_GROUND);
}

// ---- geofence ----

/// A fence item at local (north, east) m.
fn fence_item(
    ap: &Autopilot,
    seq: u16,
    command: MavCmd,
    param1: f32,
    north: f64,
    east: f64,
) -> MISSION_ITEM_INT_DATA {
    let (lat, lon, _) = ap.frame().geo.to_global([north, east, 0.0]);
    MISSION_ITEM_INT_DATA {
        param1,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: 0.0,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..Default::default()
    }
}

/// A square inclusion polygon of half-width `h` m about the origin, then an exclusion circle.
fn square_and_circle(ap: &Autopilot, h: f64) -> Vec<MISSION_ITEM_INT_DATA> {
    let incl = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    let mut items: Vec<_> = [(h, h), (h, -h), (-h, -h), (-h, h)]
        .iter()
        .enumerate()
        .map(|(i, &(n, e))| fence_item(ap, i as u16, incl, 4.0, n, e))
        .collect();
    items.push(fence_item(
        ap,
        4,
        MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        5.0,
        h / 2.0,
        0.0,
    ));
    items
}

fn count(ty: MavMissionType, n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: ty,
        opaque_id: 0,
    })
}

fn acks(out: &[Out]) -> Vec<(MavMissionResult, MavMissionType)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::MISSION_ACK(a) => Some((a.mavtype, a.mission_type)),
            _ => None,
        })
        .collect()
}

/// Uploads `items` as the fence; the MISSION_ACKs it got.
fn upload_fence(
    ap: &mut Autopilot,
    items: &[MISSION_ITEM_INT_DATA],
) -> Vec<(MavMissionResult, MavMissionType)> {
    let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let mut out = send(ap, count(fence, items.len() as u16));
    for item in items {
        out.extend(send(ap, MavMessage::MISSION_ITEM_INT(item.clone())));
    }
    acks(&out)
}

/// Downloads a list: its items.
fn download(ap: &mut Autopilot, ty: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
    let out = send(
        ap,
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: ty,
        }),
    );
    let n = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::MISSION_COUNT(c) if c.mission_type == ty => Some(c.count),
            _ => None,
        })
        .expect("MISSION_COUNT");
    (0..n)
        .map(|seq| {
            let out = send(
                ap,
                MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                    mission_type: ty,
                }),
            );
            out.iter()
                .find_map(|o| match &o.msg {
                    MavMessage::MISSION_ITEM_INT(i) => Some(i.clone()),
                    _ => None,
                })
                .expect("MISSION_ITEM_INT")
        })
        .collect()
}

fn same_items(a: &[MISSION_ITEM_INT_DATA], b: &[MISSION_ITEM_INT_DATA]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            (x.seq, x.command, x.x, x.y, x.param1, x.mission_type)
                == (y.seq, y.command, y.x, y.y, y.param1, y.mission_type)
        })
}

const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;
const ACCEPTED: (MavMissionResult, MavMissionType) =
    (MavMissionResult::MAV_MISSION_ACCEPTED, FENCE);

#[test]
fn a_fence_is_uploaded_downloaded_and_cleared_apart_from_the_mission() {
    let mut ap = new_ap();
    let items = square_and_circle(&ap, 50.0);
    assert_eq!(upload_fence(&mut ap, &items), vec![ACCEPTED]);
    let back = download(&mut ap, FENCE);
    assert!(same_items(&back, &items), "{back:?}");
    assert!(
        download(&mut ap, MavMissionType::MAV_MISSION_TYPE_MISSION).is_empty(),
        "the mission list is apart"
    );
    assert!(
        sys_status(&ap)
            .onboard_control_sensors_present
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE),
        "a fence: GEOFENCE present"
    );
    // Clearing the mission leaves the fence; clearing the fence empties it.
    let clear = |ty| {
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: ty,
        })
    };
    send(&mut ap, clear(MavMissionType::MAV_MISSION_TYPE_MISSION));
    assert_eq!(download(&mut ap, FENCE).len(), 5);
    let out = send(&mut ap, clear(FENCE));
    assert_eq!(acks(&out), vec![ACCEPTED]);
    assert!(download(&mut ap, FENCE).is_empty());
    // MISSION_TYPE_ALL clears it too.
    upload_fence(&mut ap, &items);
    send(&mut ap, clear(MavMissionType::MAV_MISSION_TYPE_ALL));
    assert!(download(&mut ap, FENCE).is_empty());
}

#[test]
fn a_bad_fence_is_refused_with_px4s_result_and_the_old_fence_stays() {
    use MavMissionResult::*;
    let mut ap = new_ap();
    let good = square_and_circle(&ap, 50.0);
    assert_eq!(upload_fence(&mut ap, &good), vec![ACCEPTED]);
    let incl = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    let two = vec![
        fence_item(&ap, 0, incl, 2.0, 0.0, 0.0),
        fence_item(&ap, 1, incl, 2.0, 10.0, 0.0),
    ];
    let mut mismatched = square_and_circle(&ap, 20.0);
    mismatched[2].param1 = 3.0;
    let mut short = square_and_circle(&ap, 20.0);
    short.remove(3);
    for (i, item) in short.iter_mut().enumerate() {
        item.seq = i as u16;
    }
    let mut waypoint = square_and_circle(&ap, 20.0);
    waypoint[4].command = MavCmd::MAV_CMD_NAV_WAYPOINT;
    let mut nan_radius = square_and_circle(&ap, 20.0);
    nan_radius[4].param1 = f32::NAN;
    let mut nan_alt = square_and_circle(&ap, 20.0);
    nan_alt[1].z = f32::INFINITY;
    for (name, items, result) in [
        ("2 vertices", two, MAV_MISSION_INVALID_PARAM1),
        (
            "vertex counts 4 and 3",
            mismatched,
            MAV_MISSION_INVALID_PARAM1,
        ),
        ("3 of 4 vertices", short, MAV_MISSION_INVALID_PARAM1),
        ("a waypoint in the fence", waypoint, MAV_MISSION_UNSUPPORTED),
        ("NaN radius", nan_radius, MAV_MISSION_INVALID_PARAM1),
        ("infinite altitude", nan_alt, MAV_MISSION_INVALID_PARAM7),
    ] {
        assert_eq!(
            upload_fence(&mut ap, &items),
            vec![(result, FENCE)],
            "{name}"
        );
        assert!(
            same_items(&download(&mut ap, FENCE), &good),
            "{name}: old fence kept"
        );
    }
    // A legacy MISSION_ITEM with a NaN latitude.
    let mut out = send(&mut ap, count(FENCE, 3));
    let d = MISSION_ITEM_DATA {
        param1: 3.0,
        x: f32::NAN,
        y: 8.5,
        seq: 0,
        command: incl,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        mission_type: FENCE,
        ..Default::default()
    };
    out.extend(send(&mut ap, MavMessage::MISSION_ITEM(d)));
    assert_eq!(acks(&out), vec![(MAV_MISSION_INVALID_PARAM5_X, FENCE)]);
    assert!(same_items(&download(&mut ap, FENCE), &good));
    // Rally points: still unsupported.
    let out = send(&mut ap, count(MavMissionType::MAV_MISSION_TYPE_RALLY, 1));
    assert_eq!(
        acks(&out),
        vec![(
            MAV_MISSION_UNSUPPORTED,
            MavMissionType::MAV_MISSION_TYPE_RALLY
        )]
    );
}

/// Airborne in Hold with an inclusion circle of 20 m about home and GF_ACTION `action`, then a
/// DO_REPOSITION 40 m north, flown for 20 s: the vehicle, everything it said, and SYS_STATUS just
/// after the first geofence text (if any).
fn fly_out_of_the_fence_at_breach(
    action: i32,
) -> (Autopilot, Vec<String>, Option<SYS_STATUS_DATA>) {
    let mut ap = new_ap();
    ap.set_param("GF_ACTION", ParamValue::I32(action)).unwrap();
    ap.set_param("MIS_TAKEOFF_ALT", ParamValue::F32(5.0))
        .unwrap();
    takeoff_to_hold(&mut ap);
    let circle = fence_item(
        &ap,
        0,
        MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        20.0,
        0.0,
        0.0,
    );
    assert_eq!(upload_fence(&mut ap, &[circle]), vec![ACCEPTED]);
    let (lat, lon, _) = ap.frame().geo.to_global([40.0, 0.0, 0.0]);
    let nan = f32::NAN;
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_REPOSITION,
        [-1.0, 1.0, 0.0, nan, lat as f32, lon as f32, nan],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut said = Vec::new();
    let mut at_breach = None;
    for _ in 0..200 {
        said.extend(texts(&run(&mut ap, 0.1)));
        if at_breach.is_none() && said.iter().any(|t| t.starts_with("Geofence")) {
            at_breach = Some(sys_status(&ap));
        }
    }
    (ap, said, at_breach)
}

fn fly_out_of_the_fence(action: i32) -> (Autopilot, Vec<String>) {
    let (ap, said, _) = fly_out_of_the_fence_at_breach(action);
    (ap, said)
}

fn north(ap: &Autopilot) -> f64 {
    ap.frame().position_ned(&ap.state().position_enu).x
}

#[test]
fn a_breach_holds_by_default_and_clears_the_geofence_and_prearm_bits() {
    let (ap, texts, at_breach) = fly_out_of_the_fence_at_breach(2);
    assert!(
        texts
            .iter()
            .any(|t| t == "Geofence breached, holding position"),
        "{texts:?}"
    );
    assert_eq!(ap.mode(), FlightMode::Hold);
    let n = north(&ap);
    // Held where the breach was found (it may settle back onto the boundary), not at the target.
    assert!(
        (18.0..30.0).contains(&n),
        "stopped at the fence: {n} m north"
    );
    assert!(ap.commander().failsafe());
    let s = at_breach.expect("SYS_STATUS at the breach");
    assert!(
        !s.onboard_control_sensors_health
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE)
    );
    assert!(!mavsdk_health(&s).0, "outside the fence arming is refused");
}

#[test]
fn gf_action_0_and_1_let_it_fly_on_3_returns_4_terminates_5_lands() {
    let (ap, texts) = fly_out_of_the_fence(0);
    assert!(north(&ap) > 38.0, "GF_ACTION 0: {} m", north(&ap));
    assert!(!texts.iter().any(|t| t.contains("eofence")), "{texts:?}");
    assert!(armable(&ap), "GF_ACTION 0: no pre-arm check");

    let (ap, texts) = fly_out_of_the_fence(1);
    assert!(north(&ap) > 38.0, "GF_ACTION 1: {} m", north(&ap));
    assert_eq!(
        texts.iter().filter(|t| *t == "Geofence violated").count(),
        1,
        "{texts:?}"
    );
    assert!(!ap.commander().failsafe());

    let (ap, texts) = fly_out_of_the_fence(3);
    assert_eq!(ap.mode(), FlightMode::Rtl, "{texts:?}");
    assert!(north(&ap) < 20.0, "returning: {} m", north(&ap));

    let (ap, texts) = fly_out_of_the_fence(4);
    assert!(!ap.armed(), "{texts:?}");
    assert!(ap.commander().crashed());
    assert!(
        texts
            .iter()
            .any(|t| t == "Geofence breached, flight termination")
    );

    let (ap, texts) = fly_out_of_the_fence(5);
    assert!(
        matches!(ap.mode(), FlightMode::Land) || !ap.armed(),
        "{:?} {texts:?}",
        ap.mode()
    );
    assert!(texts.iter().any(|t| t == "Geofence breached, landing"));
}

#[test]
fn arming_inside_an_exclusion_zone_is_refused() {
    let mut ap = new_ap();
    let circle = fence_item(
        &ap,
        0,
        MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        10.0,
        0.0,
        0.0,
    );
    assert_eq!(upload_fence(&mut ap, &[circle]), vec![ACCEPTED]);
    run(&mut ap, 0.1);
    assert!(!armable(&ap));
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t == "Arming denied: vehicle outside geofence")
    );
    ap.set_param("GF_ACTION", ParamValue::I32(0)).unwrap();
    assert!(armable(&ap));
    assert_eq!(arm(&mut ap), MavResult::MAV_RESULT_ACCEPTED);
}
