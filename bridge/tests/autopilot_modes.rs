//! The autopilot's onboard modes, driven directly (no sockets): takeoff, hold, RTL, land with
//! auto-disarm, the offboard failsafe, refusals and crash reporting. Sim time only, so deterministic.

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, Dest, FlightMode, LinkId, Out};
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

fn command(ap: &mut Autopilot, cmd: MavCmd, p: [f32; 7]) -> (MavResult, Vec<Out>) {
    // Target component 0, as pymavlink sends every command.
    let (result, out) = ap.command_long(LinkId::Gcs, GCS, cmd, p);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.command == cmd)),
        "every command is acknowledged"
    );
    (result, out)
}

/// Runs `seconds` of ticks, collecting everything sent.
fn run(ap: &mut Autopilot, seconds: f64) -> Vec<Out> {
    let mut out = Vec::new();
    let n = (seconds / ap.tick_s()).round() as usize;
    for _ in 0..n {
        ap.tick(&mut out);
    }
    out
}

fn altitude(ap: &Autopilot) -> f64 {
    ap.state().position_enu.z
}

fn new_ap() -> Autopilot {
    Autopilot::new(&AutopilotConfig::default(), SimConfig::default()).unwrap()
}

#[test]
fn takeoff_hold_rtl_land_and_auto_disarm() {
    let mut ap = new_ap();
    assert!(ap.state().on_ground);
    ap.set_param("MIS_TAKEOFF_ALT", ParamValue::F32(4.0))
        .unwrap();
    assert_eq!(
        command(
            &mut ap,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(ap.armed());
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let out = run(&mut ap, 15.0);
    assert!(
        texts(&out).iter().any(|t| t.contains("Takeoff complete")),
        "{:?}",
        texts(&out)
    );
    assert_eq!(ap.mode(), FlightMode::Hold);
    assert!((altitude(&ap) - 4.0).abs() < 0.3, "z {}", altitude(&ap));
    // Fly away in Hold? Hold keeps the position: still there 10 s later.
    let before = ap.state().position_enu;
    run(&mut ap, 10.0);
    assert!((ap.state().position_enu - before).norm() < 0.2);
    // Disarming in the air is refused without force.
    let (r, out) = command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(texts(&out).iter().any(|t| t.contains("not landed")));
    // Put the vehicle 18 m from home (home stays where it armed), then RTL: it climbs to
    // RTL_RETURN_ALT, returns home, lands, disarms.
    command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [15.0, 10.0, -4.0, 0.0, 2.0, 0.0, 0.0],
    );
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut max_alt: f64 = 0.0;
    for _ in 0..60 {
        run(&mut ap, 1.0);
        max_alt = max_alt.max(altitude(&ap));
        if !ap.armed() {
            break;
        }
    }
    assert!(max_alt > 9.0, "climbed to the return altitude: {max_alt}");
    assert!(
        ap.state().on_ground && !ap.armed(),
        "landed and auto-disarmed"
    );
    assert!(!ap.state().crashed);
    let p = ap.state().position_enu;
    assert!(
        (p.x - 260.0).abs() < 1.0 && p.y.abs() < 1.0,
        "back home: {p}"
    );
}

#[test]
fn land_descends_at_the_land_speed_and_disarms() {
    let ap_cfg = AutopilotConfig {
        start_altitude_m: 6.0,
        ..Default::default()
    };
    let mut ap = Autopilot::new(&ap_cfg, SimConfig::default()).unwrap();
    command(
        &mut ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    // Start the episode still, at 6 m.
    command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [0.0, 0.0, -6.0, 0.0, 1.0, 0.0, 0.0],
    );
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    run(&mut ap, 4.0);
    let vz = ap.state().velocity_enu.z;
    assert!((vz + 0.7).abs() < 0.1, "descends at MPC_LAND_SPEED: {vz}");
    let out = run(&mut ap, 12.0);
    assert!(ap.state().on_ground && !ap.armed());
    assert!(texts(&out).iter().any(|t| t.contains("auto disarm")));
    assert!(!ap.state().crashed, "a gentle touchdown");
}

fn setpoint(ap: &mut Autopilot, thrust: f32) {
    let mut out = Vec::new();
    let msg = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        // NED yaw 90 deg (facing east, the start heading), level.
        q: [
            std::f32::consts::FRAC_1_SQRT_2,
            0.0,
            0.0,
            std::f32::consts::FRAC_1_SQRT_2,
        ],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(0x07),
        thrust_body: [0.0; 3],
    });
    assert!(
        ap.handle(LinkId::Offboard, Incoming::Message(GCS, msg), &mut out)
            .setpoint
    );
}

fn offboard_then_lose_the_stream(action: i32) -> (Autopilot, Vec<String>) {
    let mut ap = new_ap();
    ap.set_param("COM_OBL_RC_ACT", ParamValue::I32(action))
        .unwrap();
    command(
        &mut ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    // Refused without a stream...
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(!texts(&out).is_empty(), "the refusal is explained");
    // ...accepted with one; climb for 3 s at 20 Hz.
    setpoint(&mut ap, 0.45);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..60 {
        setpoint(&mut ap, 0.45);
        run(&mut ap, 0.05);
    }
    assert!(altitude(&ap) > 1.0, "climbed: {}", altitude(&ap));
    assert_eq!(ap.mode(), FlightMode::Offboard);
    // The stream stops: 0.9 s is still fine, 1.1 s is not (COM_OF_LOSS_T = 1 s).
    let out1 = run(&mut ap, 0.9);
    assert_eq!(ap.mode(), FlightMode::Offboard);
    let out2 = run(&mut ap, 0.2);
    let mut t = texts(&out1);
    t.extend(texts(&out2));
    (ap, t)
}

#[test]
fn losing_the_offboard_stream_holds_position_by_default() {
    let (mut ap, texts) = offboard_then_lose_the_stream(0);
    assert!(
        texts
            .iter()
            .any(|t| t.contains("Failsafe") && t.contains("offboard")),
        "{texts:?}"
    );
    assert_eq!(ap.mode(), FlightMode::Hold);
    match ap.heartbeat() {
        MavMessage::HEARTBEAT(h) => {
            assert_eq!(h.custom_mode, 0x0304_0000);
            assert_eq!(h.system_status, MavState::MAV_STATE_CRITICAL);
        }
        _ => unreachable!(),
    }
    let z = altitude(&ap);
    run(&mut ap, 15.0);
    let s = ap.state();
    assert!(
        ap.armed() && (altitude(&ap) - z).abs() < 2.0,
        "holding near {z}: {}",
        altitude(&ap)
    );
    assert!(s.velocity_enu.norm() < 0.2, "settled: {}", s.velocity_enu);
}

#[test]
fn losing_the_offboard_stream_lands_or_disarms_per_com_obl_rc_act() {
    let (mut ap, _) = offboard_then_lose_the_stream(4);
    assert_eq!(ap.mode(), FlightMode::Land);
    run(&mut ap, 40.0);
    assert!(ap.state().on_ground && !ap.armed() && !ap.state().crashed);

    let (ap, _) = offboard_then_lose_the_stream(7);
    assert!(!ap.armed(), "disarmed at once");
}

#[test]
fn a_crash_is_reported_and_blocks_arming_until_a_reset() {
    // Disarmed at 20 m: the vehicle falls and hits the ground hard.
    let cfg = AutopilotConfig {
        start_altitude_m: 20.0,
        ..Default::default()
    };
    let mut ap = Autopilot::new(&cfg, SimConfig::default()).unwrap();
    let out = run(&mut ap, 4.0);
    assert!(
        texts(&out).iter().any(|t| t.starts_with("Crash detected")),
        "{:?}",
        texts(&out)
    );
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(texts(&out).iter().any(|t| t.contains("crash")));
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_USER_1, [f32::NAN; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn unknown_and_unsupported_commands_are_answered() {
    let mut ap = new_ap();
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_UNSUPPORTED);
    // MANUAL (main mode 1) needs RC: refused, explained.
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(!texts(&out).is_empty());
    // A raw unknown id is flagged for a raw UNSUPPORTED ack.
    let mut out = Vec::new();
    let h = ap.handle(
        LinkId::Gcs,
        Incoming::UnknownCommand {
            header: GCS,
            command: 31999,
            target_system: 1,
            target_component: 0,
        },
        &mut out,
    );
    assert_eq!(h.unsupported_command.map(|(c, _)| c), Some(31999));
    // Addressed to another system: ignored.
    let h = ap.handle(
        LinkId::Gcs,
        Incoming::UnknownCommand {
            header: GCS,
            command: 31999,
            target_system: 5,
            target_component: 0,
        },
        &mut out,
    );
    assert_eq!(h.unsupported_command, None);
}

#[test]
fn wind_parameters_take_effect_at_the_reset_and_time_runs_on() {
    let mut ap = new_ap();
    run(&mut ap, 2.0);
    let before = ap.time_s();
    ap.set_param("SIM_GUST_ENABLE", ParamValue::I32(1)).unwrap();
    // Not before the reset: no gusts yet.
    let mut forced = false;
    for _ in 0..300 {
        run(&mut ap, 0.1);
        forced |= ap.state().wind_force_enu.norm() > 0.0;
    }
    assert!(!forced);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [0.0, 0.0, -5.0, 0.0, 3.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        ap.time_s() >= before + 30.0,
        "time runs on across the reset: {}",
        ap.time_s()
    );
    for _ in 0..300 {
        run(&mut ap, 0.1);
        forced |= ap.state().wind_force_enu.norm() > 0.0;
    }
    assert!(forced, "gusts after the reset");
}

/// Uploads `items` (MISSION_INT protocol, answered in order) and checks the MISSION_ACK.
fn upload_mission(ap: &mut Autopilot, items: &[MISSION_ITEM_INT_DATA]) {
    let mut out = Vec::new();
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    });
    ap.handle(LinkId::Gcs, Incoming::Message(GCS, count), &mut out);
    for item in items {
        let msg = MavMessage::MISSION_ITEM_INT(item.clone());
        ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut out);
    }
    let acked = out.iter().any(|o| {
        matches!(&o.msg, MavMessage::MISSION_ACK(a)
            if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
    });
    assert!(acked, "mission accepted: {out:?}");
}

#[allow(deprecated)] // GLOBAL_RELATIVE_ALT_INT: what pymavlink and QGroundControl send
fn mission_item(ap: &Autopilot, seq: u16, command: MavCmd, ned: [f64; 3]) -> MISSION_ITEM_INT_DATA {
    let (lat, lon, _) = ap.frame().geo.to_global(ned);
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: f32::NAN,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: -ned[2] as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

fn items_reached(out: &[Out], seq: u16) -> usize {
    out.iter()
        .filter(|o| matches!(&o.msg, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == seq))
        .count()
}

/// Armed and taken off (8 s of AUTO.TAKEOFF).
fn airborne() -> Autopilot {
    let mut ap = new_ap();
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
    command(&mut ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(&mut ap, 8.0);
    ap
}

/// Runs until the vehicle disarms, at most `seconds`; everything sent.
fn run_until_disarmed(ap: &mut Autopilot, seconds: usize) -> Vec<Out> {
    let mut out = Vec::new();
    for _ in 0..seconds {
        out.extend(run(ap, 1.0));
        if !ap.armed() {
            break;
        }
    }
    out
}

/// Armed, taken off (8 s), with the mission [waypoint 6 m north at 3 m, NAV_LAND there] uploaded.
fn airborne_with_a_mission_ending_in_land() -> Autopilot {
    let mut ap = airborne();
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [6.0, 0.0, -3.0]),
        mission_item(&ap, 1, MavCmd::MAV_CMD_NAV_LAND, [6.0, 0.0, 0.0]),
    ];
    upload_mission(&mut ap, &items);
    ap
}

#[test]
fn a_mission_ending_in_nav_land_lands_disarms_and_reports_the_item_once() {
    let mut ap = airborne_with_a_mission_ending_in_land();
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut out = Vec::new();
    for _ in 0..60 {
        out.extend(run(&mut ap, 1.0));
        if !ap.armed() {
            break;
        }
    }
    assert!(
        !ap.armed(),
        "disarmed after the land item: {:?}",
        texts(&out)
    );
    assert!(ap.state().on_ground && !ap.state().crashed);
    assert!(texts(&out).iter().any(|t| t.contains("auto disarm")));
    assert_eq!(items_reached(&out, 0), 1);
    assert_eq!(items_reached(&out, 1), 1, "the land item is reported once");
    // The landing point is the item's (6 m north of the origin = ENU y).
    let p = ap.state().position_enu;
    assert!((p.y - 6.0).abs() < 1.0 && (p.x - 260.0).abs() < 1.0, "{p}");
    // It stays down: still on the ground, disarmed, a while later.
    run(&mut ap, 5.0);
    assert!(ap.state().on_ground && !ap.armed());
}

#[test]
fn mission_start_begins_at_its_first_item_parameter() {
    let mut ap = new_ap();
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
    command(&mut ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(&mut ap, 8.0);
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [30.0, 0.0, -3.0]),
        mission_item(&ap, 1, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 5.0, -3.0]),
        mission_item(&ap, 2, MavCmd::MAV_CMD_NAV_LOITER_UNLIM, [0.0, 5.0, -3.0]),
    ];
    upload_mission(&mut ap, &items);
    // Out of range: refused.
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_MISSION_START,
        [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_MISSION_START,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Mission);
    let out = run(&mut ap, 15.0);
    assert_eq!(items_reached(&out, 0), 0, "item 0 skipped");
    assert_eq!(items_reached(&out, 1), 1);
    let p = ap.state().position_enu;
    assert!(
        (p.x - 265.0).abs() < 1.5 && p.y.abs() < 1.5,
        "at item 1: {p}"
    );
}

#[test]
fn a_reset_outside_the_envelope_or_with_infinities_is_refused() {
    let mut ap = new_ap();
    let before = ap.state().position_enu;
    let nan = f32::NAN;
    for p in [
        [1e9, 0.0, -3.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 6000.0, -3.0, 0.0, 1.0, 0.0, 0.0],
        [f32::INFINITY, 0.0, -3.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, f32::NEG_INFINITY, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, -3.0, f32::INFINITY, 1.0, 0.0, 0.0],
        [0.0, 0.0, 5.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, -3.0, 0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, -3.0, 0.0, 2.5, 0.0, 0.0],
        [0.0, 0.0, -3.0, 0.0, 3e7, 0.0, 0.0],
        [0.0, 0.0, -3.0, 0.0, f32::INFINITY, 0.0, 0.0],
    ] {
        let (r, out) = command(&mut ap, MavCmd::MAV_CMD_USER_1, p);
        assert_eq!(r, MavResult::MAV_RESULT_DENIED, "{p:?}");
        assert!(
            texts(&out).iter().any(|t| t.contains("reset refused")),
            "{p:?}: {:?}",
            texts(&out)
        );
        assert_eq!(ap.state().position_enu, before, "{p:?} moved the vehicle");
    }
    // NaN still means "the default", and a position in range is taken.
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [nan, nan, nan, nan, nan, nan, nan],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [100.0, -50.0, -20.0, 0.0, 3.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let p = ap.state().position_enu;
    assert!((p.x - 210.0).abs() < 1e-6 && (p.y - 100.0).abs() < 1e-6 && (p.z - 20.0).abs() < 1e-6);
}

#[test]
fn do_set_mission_current_refuses_nan_and_fractions() {
    let mut ap = new_ap();
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [5.0, 0.0, -3.0]),
        mission_item(&ap, 1, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 5.0, -3.0]),
    ];
    upload_mission(&mut ap, &items);
    for bad in [f32::NAN, f32::INFINITY, 0.5, -1.0, 2.0, 70000.0] {
        let (r, _) = command(
            &mut ap,
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
            [bad, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_DENIED, "param1 {bad}");
    }
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::MISSION_CURRENT(c) if c.seq == 1))
    );
}

#[test]
fn a_flood_of_refused_commands_yields_few_statustexts_but_every_ack() {
    let mut ap = new_ap();
    let mut all = Vec::new();
    // 200 refused mode changes and parameter writes at one instant (as in lockstep between steps).
    for i in 0..200 {
        let (r, out) = command(
            &mut ap,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 1.0 + (i % 2) as f32 * 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_DENIED);
        all.extend(out);
    }
    let n = texts(&all).len();
    assert!((1..=10).contains(&n), "{n} STATUSTEXTs for 200 refusals");
    assert!(ap.statustexts_dropped() >= 190);
    // Later, texts flow again.
    run(&mut ap, 3.0);
    let (_, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(texts(&out).len(), 1);
}

#[test]
fn nav_takeoff_climbs_to_param7_amsl_and_never_below_the_minimum() {
    let home_amsl = ap_home_amsl();
    let mut ap = new_ap();
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
    let nan = f32::NAN;
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [nan, nan, nan, nan, nan, nan, home_amsl + 6.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let out = run(&mut ap, 20.0);
    assert!(texts(&out).iter().any(|t| t.contains("Takeoff complete")));
    assert!((altitude(&ap) - 6.0).abs() < 0.3, "z {}", altitude(&ap));
    // Below MIS_TAKEOFF_ALT (2.5 m) above home: the minimum, with a warning.
    let mut ap = new_ap();
    command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [nan, nan, nan, nan, nan, nan, home_amsl + 0.5],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t.contains("minimum takeoff altitude")),
        "{:?}",
        texts(&out)
    );
    run(&mut ap, 15.0);
    assert!((altitude(&ap) - 2.5).abs() < 0.3, "z {}", altitude(&ap));
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [nan, nan, nan, nan, nan, nan, f32::INFINITY],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
}

fn ap_home_amsl() -> f32 {
    new_ap().frame().geo.alt_m as f32
}

#[test]
fn a_long_statustext_is_sent_in_chunks() {
    let mut ap = new_ap();
    let (_, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_USER_1,
        [1e9, 0.0, -3.0, 0.0, 1.0, 0.0, 0.0],
    );
    let chunks: Vec<&STATUSTEXT_DATA> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t),
            _ => None,
        })
        .collect();
    assert!(chunks.len() >= 2, "{chunks:?}");
    assert!(chunks.iter().all(|c| c.id == chunks[0].id && c.id != 0));
    let seqs: Vec<u8> = chunks.iter().map(|c| c.chunk_seq).collect();
    assert_eq!(seqs, (0..chunks.len() as u8).collect::<Vec<_>>());
    let text: String = chunks
        .iter()
        .map(|c| String::from_utf8_lossy(c.text.as_slice()).into_owned())
        .collect::<String>()
        .trim_end_matches('\0')
        .to_owned();
    assert!(
        text.starts_with("Simulation reset refused: position") && text.ends_with("from home"),
        "{text}"
    );
    assert!(chunks.last().unwrap().text.as_slice().contains(&0));
}

/// SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED) with `mask`; true if taken as a setpoint.
fn position_target(ap: &mut Autopilot, mask: u16, pos: [f32; 3], vel: [f32; 3], yaw: f32) -> bool {
    let mut out = Vec::new();
    let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: pos[0],
        y: pos[1],
        z: pos[2],
        vx: vel[0],
        vy: vel[1],
        vz: vel[2],
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    });
    ap.handle(LinkId::Offboard, Incoming::Message(GCS, msg), &mut out)
        .setpoint
}

/// Position + yaw (MAVSDK's set_position_ned), velocity + yaw (set_velocity_ned).
const POSITION_YAW: u16 = 0b0000_1001_1111_1000;
const VELOCITY_YAW: u16 = 0b0000_1001_1100_0111;

/// Streams `f`'s setpoint every 0.1 s for `seconds`.
fn stream(ap: &mut Autopilot, seconds: f64, mut f: impl FnMut(&mut Autopilot)) -> Vec<Out> {
    let mut out = Vec::new();
    for _ in 0..(seconds * 10.0).round() as usize {
        f(ap);
        out.extend(run(ap, 0.1));
    }
    out
}

#[test]
fn position_and_velocity_setpoints_are_an_offboard_stream_and_are_flown() {
    let mut ap = new_ap();
    let nan = f32::NAN;
    // OFFBOARD is refused without a stream ...
    let mode = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_SET_MODE, mode);
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // ... and accepted with position setpoints streaming; junk (NaN, other frames) is no setpoint.
    assert!(!position_target(
        &mut ap,
        POSITION_YAW,
        [nan, 0.0, -4.0],
        [0.0; 3],
        0.0
    ));
    assert!(!position_target(&mut ap, 0xFFF, [0.0; 3], [0.0; 3], 0.0));
    let goal = [5.0, -3.0, -4.0]; // north, east, down
    assert!(position_target(&mut ap, POSITION_YAW, goal, [0.0; 3], 0.0));
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_SET_MODE, mode);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    stream(&mut ap, 20.0, |ap| {
        position_target(ap, POSITION_YAW, goal, [0.0; 3], 0.0);
    });
    assert_eq!(ap.mode(), FlightMode::Offboard);
    let p = ap.state().position_enu;
    // ENU: x = east, y = north, z = up, about the origin (260, 0, 0).
    assert!(
        (p.x - 257.0).abs() < 0.3 && (p.y - 5.0).abs() < 0.3 && (p.z - 4.0).abs() < 0.3,
        "{p}"
    );
    // Velocity: 1 m/s north, 0.5 m/s up.
    stream(&mut ap, 6.0, |ap| {
        position_target(ap, VELOCITY_YAW, [0.0; 3], [1.0, 0.0, -0.5], 0.0);
    });
    let v = ap.state().velocity_enu;
    assert!(
        (v.y - 1.0).abs() < 0.15 && v.x.abs() < 0.15 && (v.z - 0.5).abs() < 0.15,
        "{v}"
    );
    // Stopping the stream is the offboard-loss failsafe as before.
    let out = run(&mut ap, 2.0);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t.contains("offboard signal lost"))
    );
}

fn takeoff_to_hold(ap: &mut Autopilot) {
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command(ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
    command(ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(ap, 10.0);
    assert_eq!(ap.mode(), FlightMode::Hold);
}

#[test]
fn do_reposition_flies_there_in_hold_and_do_change_speed_limits_the_speed() {
    let mut ap = new_ap();
    let nan = f32::NAN;
    // Not flying: refused.
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_REPOSITION,
        [-1.0, 1.0, 0.0, nan, nan, nan, nan],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    takeoff_to_hold(&mut ap);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1.0, f32::NAN, -1.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    // COMMAND_INT as MAVSDK's goto_location: lat/lon * 1e7, altitude AMSL (frame GLOBAL).
    let geo = ap.frame().geo;
    let (lat, lon, _) = geo.to_global([0.0, 12.0, 0.0]); // 12 m east
    let msg = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: -1.0,
        param2: 1.0,
        param3: 0.0,
        param4: nan,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: geo.alt_m as f32 + 5.0,
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
    });
    let mut out = Vec::new();
    ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut out);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a)
            if a.result == MavResult::MAV_RESULT_ACCEPTED)),
        "{out:?}"
    );
    let mut top_speed: f64 = 0.0;
    for _ in 0..300 {
        run(&mut ap, 0.1);
        top_speed = top_speed.max(ap.state().velocity_enu.xy().norm());
    }
    assert_eq!(ap.mode(), FlightMode::Hold);
    let p = ap.state().position_enu;
    assert!(
        (p.x - 272.0).abs() < 0.5 && p.y.abs() < 0.5 && (p.z - 5.0).abs() < 0.3,
        "{p}"
    );
    assert!(
        top_speed < 1.8,
        "DO_CHANGE_SPEED 1.5 m/s: top speed {top_speed}"
    );
}

#[test]
fn do_pause_continue_holds_and_resumes_the_mission() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [25.0, 0.0, -3.0]),
        mission_item(&ap, 1, MavCmd::MAV_CMD_NAV_LOITER_UNLIM, [25.0, 0.0, -3.0]),
    ];
    upload_mission(&mut ap, &items);
    command(&mut ap, MavCmd::MAV_CMD_MISSION_START, [f32::NAN; 7]);
    run(&mut ap, 4.0);
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Hold);
    run(&mut ap, 5.0);
    let paused = ap.state().position_enu;
    run(&mut ap, 5.0);
    assert!(
        (ap.state().position_enu - paused).norm() < 1.0,
        "holds while paused: {paused} -> {}",
        ap.state().position_enu
    );
    assert!(
        ap.state().position_enu.y < 20.0,
        "paused short of the waypoint: {paused}"
    );
    let resume = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, resume);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Mission);
    let out = run(&mut ap, 20.0);
    assert_eq!(
        items_reached(&out, 0),
        1,
        "resumed and reached the waypoint"
    );
    // Continue with nothing paused: refused.
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, resume);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
}

fn manual_control(ap: &mut Autopilot, x: i16, y: i16, z: i16, r: i16) {
    let msg = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        y,
        z,
        r,
        buttons: 0,
        target: 1,
        ..Default::default()
    });
    ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut Vec::new());
}

#[test]
#[allow(deprecated)] // SET_MODE: what MAVROS still sends
fn the_set_mode_message_and_base_mode_only_do_set_mode_change_modes_as_px4() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    // SET_MODE (MAVROS): custom POSCTL; answered with a COMMAND_ACK for DO_SET_MODE to the sender.
    let msg = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 3 << 16,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    let mut out = Vec::new();
    ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut out);
    assert_eq!(ap.mode(), FlightMode::Position);
    assert!(
        out.iter().any(|o| o.to == Dest::Reply(LinkId::Gcs)
            && matches!(&o.msg, MavMessage::COMMAND_ACK(a)
                if a.command == MavCmd::MAV_CMD_DO_SET_MODE
                    && a.result == MavResult::MAV_RESULT_ACCEPTED)),
        "{out:?}"
    );
    // Base mode only: AUTO -> Mission.
    let auto = f32::from(MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED.bits());
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [auto, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Mission);
    let flags = |f: MavModeFlag| f32::from(f.bits());
    let manual_guided = flags(
        MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED,
    );
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [manual_guided, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Position);
    // STABILIZED needs manual input.
    let stab = flags(
        MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED,
    );
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [stab, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    manual_control(&mut ap, 0, 0, 420, 0);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [stab, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Stabilized);
}

#[test]
fn manual_control_flies_posctl_and_stabilized_and_its_loss_holds() {
    let mut ap = new_ap();
    // NAV_RCL_ACT 1: the RC-loss failsafe holds (PX4's default, 2, returns: the next test).
    ap.set_param("NAV_RCL_ACT", ParamValue::I32(1)).unwrap();
    takeoff_to_hold(&mut ap);
    let posctl = [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command(&mut ap, MavCmd::MAV_CMD_DO_SET_MODE, posctl);
    let start = ap.state().position_enu;
    // Full forward stick for 4 s: it flies along its heading (east at the start), keeping altitude.
    let mut out = Vec::new();
    for _ in 0..40 {
        manual_control(&mut ap, 1000, 0, 500, 0);
        out.extend(run(&mut ap, 0.1));
    }
    let moved = ap.state().position_enu - start;
    assert!(moved.x > 4.0 && moved.y.abs() < 1.0, "{moved}");
    assert!(moved.z.abs() < 0.5, "altitude held: {moved}");
    // Sticks centred: it stops and holds.
    for _ in 0..60 {
        manual_control(&mut ap, 0, 0, 500, 0);
        run(&mut ap, 0.1);
    }
    let here = ap.state().position_enu;
    for _ in 0..30 {
        manual_control(&mut ap, 0, 0, 500, 0);
        run(&mut ap, 0.1);
    }
    assert!((ap.state().position_enu - here).norm() < 0.5, "holds");
    // STABILIZED: throttle above hover climbs.
    let stab = [1.0, 7.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_SET_MODE, stab);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let z0 = altitude(&ap);
    for _ in 0..20 {
        manual_control(&mut ap, 0, 0, 520, 0);
        run(&mut ap, 0.1);
    }
    assert!(altitude(&ap) > z0 + 0.5, "{z0} -> {}", altitude(&ap));
    // Input lost: failsafe, hold.
    let out = run(&mut ap, 1.0);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t.contains("manual control lost")),
        "{:?}",
        texts(&out)
    );
    assert_eq!(ap.mode(), FlightMode::Hold);
}

#[test]
fn rc_override_flies_posctl() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let start = ap.state().position_enu;
    for _ in 0..40 {
        let msg = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: 1500,
            chan2_raw: 2000, // pitch: forward
            chan3_raw: 1500,
            chan4_raw: 1500,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        ap.handle(LinkId::Gcs, Incoming::Message(GCS, msg), &mut Vec::new());
        run(&mut ap, 0.1);
    }
    let moved = ap.state().position_enu - start;
    assert!(moved.x > 4.0, "{moved}");
}

#[test]
fn after_a_mission_landing_the_vehicle_is_on_the_ground_and_a_plain_disarm_is_accepted() {
    let mut ap = airborne_with_a_mission_ending_in_land();
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mut touched_down = false;
    for _ in 0..600 {
        if items_reached(&run(&mut ap, 0.1), 1) > 0 {
            touched_down = true;
            break;
        }
    }
    assert!(touched_down, "the land item was reached");
    run(&mut ap, 0.5);
    let landed = match ap.message(245) {
        Some(MavMessage::EXTENDED_SYS_STATE(e)) => e.landed_state,
        other => panic!("{other:?}"),
    };
    assert_eq!(landed, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
    assert!(ap.armed(), "still armed within COM_DISARM_LAND");
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    assert_eq!(
        r,
        MavResult::MAV_RESULT_ACCEPTED,
        "a plain disarm on the ground"
    );
    assert!(!ap.armed());
}

/// The mission states MISSION_CURRENT carried in `out`, in order, without repeats.
fn mission_states(out: &[Out]) -> Vec<MissionState> {
    let mut states: Vec<MissionState> = Vec::new();
    for o in out {
        if let MavMessage::MISSION_CURRENT(c) = &o.msg
            && states.last() != Some(&c.mission_state)
        {
            states.push(c.mission_state);
        }
    }
    states
}

#[test]
fn mission_current_reports_active_then_complete_as_px4() {
    // MAVSDK's `is_mission_finished` waits for COMPLETE: a mission ending in NAV_LAND is ACTIVE
    // while flown and COMPLETE once the land item touched down and disarmed.
    let mut ap = airborne_with_a_mission_ending_in_land();
    let mut out = Vec::new();
    let (r, o) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    out.extend(o);
    out.extend(run_until_disarmed(&mut ap, 60));
    out.extend(run(&mut ap, 1.0));
    let states = mission_states(&out);
    assert_eq!(
        states.first(),
        Some(&MissionState::MISSION_STATE_ACTIVE),
        "{states:?}"
    );
    assert_eq!(
        states.last(),
        Some(&MissionState::MISSION_STATE_COMPLETE),
        "{states:?}"
    );
    assert_eq!(
        ap.navigator().mission_state(),
        MissionState::MISSION_STATE_COMPLETE
    );
}

#[test]
fn a_mission_left_part_way_is_paused_and_a_new_upload_is_not_started() {
    let mut ap = airborne();
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [40.0, 0.0, -3.0]),
        mission_item(&ap, 1, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0, 0.0, -3.0]),
    ];
    upload_mission(&mut ap, &items);
    assert_eq!(
        ap.navigator().mission_state(),
        MissionState::MISSION_STATE_NOT_STARTED
    );
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mut out = run(&mut ap, 2.0);
    // AUTO.LOITER (Hold) part-way: paused, reported at once.
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    out.extend(run(&mut ap, 1.0));
    assert_eq!(
        mission_states(&out),
        vec![
            MissionState::MISSION_STATE_ACTIVE,
            MissionState::MISSION_STATE_PAUSED
        ]
    );
    upload_mission(&mut ap, &items);
    assert_eq!(
        ap.navigator().mission_state(),
        MissionState::MISSION_STATE_NOT_STARTED
    );
}

/// The heading change (rad, unwrapped) over `seconds` of full right yaw stick in `mode` (POSCTL 3,
/// ALTCTL 2), the other sticks centred.
fn yaw_turn(posix_mode: f32, seconds: f64) -> f64 {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, posix_mode, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mut last = ap.state().euler_rpy()[2];
    let mut turned = 0.0;
    for _ in 0..(seconds / 0.1).round() as usize {
        manual_control(&mut ap, 0, 0, 500, 1000);
        run(&mut ap, 0.1);
        let now = ap.state().euler_rpy()[2];
        let mut d = now - last;
        if d > std::f64::consts::PI {
            d -= 2.0 * std::f64::consts::PI;
        } else if d < -std::f64::consts::PI {
            d += 2.0 * std::f64::consts::PI;
        }
        turned += d;
        last = now;
    }
    turned
}

#[test]
fn full_yaw_stick_turns_at_man_yaw_rate_max_in_posctl_and_altctl() {
    // PX4: full yaw stick is MPC_MAN_Y_MAX; ours is 1 rad/s (docs/vehicle.md). Right stick turns
    // clockwise seen from above: the ENU heading decreases. After a 3 s spin-up (RotorS's yaw loop is slow), 2 s at the rate.
    for mode in [3.0, 2.0] {
        let spin_up = yaw_turn(mode, 3.0);
        let total = yaw_turn(mode, 5.0);
        let rate = (total - spin_up) / 2.0;
        assert!(
            (rate + 1.0).abs() < 0.15,
            "mode {mode}: {rate:.3} rad/s over 2 s (want -1 rad/s)"
        );
    }
}

#[test]
fn losing_the_sticks_in_posctl_runs_nav_rcl_act_and_posctl_without_sticks_holds() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    let posctl = [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    // POSCTL with no manual input ever: it holds, no failsafe.
    command(&mut ap, MavCmd::MAV_CMD_DO_SET_MODE, posctl);
    let out = run(&mut ap, 2.0);
    assert_eq!(ap.mode(), FlightMode::Position, "{:?}", texts(&out));
    // Sticks, then none: NAV_RCL_ACT's default (2) returns, as PX4.
    for _ in 0..10 {
        manual_control(&mut ap, 0, 0, 500, 0);
        run(&mut ap, 0.1);
    }
    let out = run(&mut ap, 1.0);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t.contains("manual control lost, returning")),
        "{:?}",
        texts(&out)
    );
    assert_eq!(ap.mode(), FlightMode::Rtl);
    // ALTCTL with NAV_RCL_ACT 3: land.
    let mut ap = new_ap();
    ap.set_param("NAV_RCL_ACT", ParamValue::I32(3)).unwrap();
    takeoff_to_hold(&mut ap);
    command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    manual_control(&mut ap, 0, 0, 500, 0);
    run(&mut ap, 1.0);
    assert_eq!(ap.mode(), FlightMode::Land);
}

#[test]
fn do_set_home_moves_where_rtl_returns() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    let nan = f32::NAN;
    // Malformed: refused, home unchanged.
    let before = ap.navigator().home_enu();
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_HOME,
        [0.0, 0.0, 0.0, 0.0, nan, nan, nan],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert_eq!(ap.navigator().home_enu(), before);
    // A point 8 m north of the origin, at the origin's altitude.
    let geo = ap.frame().geo;
    let (lat, lon, alt) = geo.to_global([8.0, 0.0, 0.0]);
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_HOME,
        [0.0, 0.0, 0.0, 0.0, lat as f32, lon as f32, alt as f32],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let home = ap.navigator().home_enu();
    assert!(
        (home.y - 8.0).abs() < 1.5 && (home.x - 260.0).abs() < 1.5,
        "{home}"
    );
    // RTL returns there.
    command(&mut ap, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]);
    run(&mut ap, 30.0);
    let p = ap.state().position_enu;
    assert!((p.xy() - home.xy()).norm() < 1.5, "{p} vs {home}");
    // "Here": the vehicle's position.
    let (r, _) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_SET_HOME,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!((ap.navigator().home_enu() - ap.state().position_enu).norm() < 1e-9);
}

#[test]
fn do_flighttermination_stops_the_motors_and_the_vehicle_falls() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(ap.armed(), "param1 0: nothing");
    let z0 = altitude(&ap);
    let (r, out) = command(
        &mut ap,
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!ap.armed());
    assert!(texts(&out).iter().any(|t| t.contains("termination")));
    run(&mut ap, 0.5);
    assert!(altitude(&ap) < z0 - 0.3, "falls: {z0} -> {}", altitude(&ap));
}

#[test]
fn do_land_start_flies_the_missions_landing_sequence() {
    let mut ap = new_ap();
    takeoff_to_hold(&mut ap);
    // Without a mission: FAILED.
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_LAND_START, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_FAILED);
    let mut marker = mission_item(&ap, 1, MavCmd::MAV_CMD_DO_LAND_START, [0.0, 0.0, 0.0]);
    marker.frame = MavFrame::MAV_FRAME_MISSION;
    let items = [
        mission_item(&ap, 0, MavCmd::MAV_CMD_NAV_WAYPOINT, [30.0, 0.0, -3.0]),
        marker,
        mission_item(&ap, 2, MavCmd::MAV_CMD_NAV_LAND, [0.0, 4.0, 0.0]),
    ];
    upload_mission(&mut ap, &items);
    let (r, _) = command(&mut ap, MavCmd::MAV_CMD_DO_LAND_START, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(ap.mode(), FlightMode::Mission);
    let out = run_until_disarmed(&mut ap, 60);
    assert!(!ap.armed(), "landed by the sequence: {:?}", texts(&out));
    assert_eq!(
        items_reached(&out, 0),
        0,
        "the waypoint before the marker is skipped"
    );
    let p = ap.state().position_enu;
    // The land item: 4 m east of the origin (ENU x).
    assert!((p.x - 264.0).abs() < 1.0 && p.y.abs() < 1.0, "{p}");
}

#[test]
fn rc_channels_and_servo_output_raw_are_streamed_on_the_gcs_link() {
    let mut ap = new_ap();
    let pick = |out: &[Out]| {
        let rc = out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::RC_CHANNELS(r) => Some(r.clone()),
            _ => None,
        });
        let servo = out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::SERVO_OUTPUT_RAW(s) => Some(s.clone()),
            _ => None,
        });
        (rc.expect("RC_CHANNELS"), servo.expect("SERVO_OUTPUT_RAW"))
    };
    let mut out = Vec::new();
    run(&mut ap, 1.0);
    ap.telemetry(&mut out);
    let (rc, servo) = pick(&out);
    assert_eq!((rc.chancount, rc.chan1_raw), (0, u16::MAX), "no input yet");
    assert_eq!(servo.servo1_raw, 900, "disarmed");
    takeoff_to_hold(&mut ap);
    // Full forward stick, half throttle: channel 2 at 2000 us, channel 3 at 1500 us.
    let mut out = Vec::new();
    for _ in 0..12 {
        manual_control(&mut ap, 1000, 0, 500, 0);
        out.extend(run(&mut ap, 0.1));
        ap.telemetry(&mut out);
    }
    let (rc, servo) = pick(&out);
    assert_eq!(rc.chancount, 4);
    assert_eq!(
        (rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw),
        (1500, 2000, 1500, 1500)
    );
    for s in [
        servo.servo1_raw,
        servo.servo2_raw,
        servo.servo3_raw,
        servo.servo4_raw,
        servo.servo5_raw,
        servo.servo6_raw,
    ] {
        assert!(
            (1000..=2000).contains(&s) && s > 1100,
            "a hovering rotor's PWM: {s}"
        );
    }
    assert_eq!((servo.servo7_raw, servo.servo8_raw), (0, 0), "six rotors");
}
