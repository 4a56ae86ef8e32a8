//! The navigator on plain values: vehicle states, parameters and a mission in, targets out.

use gustpilot_sim::{VehicleState, WindConfig};
use mavlink::dialects::common::*;
use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::geo::GeoOrigin;
use crate::link::setpoint::{Reposition, RepositionAltitude};
use crate::params::vehicle_params;

const ORIGIN: [f64; 3] = [260.0, 0.0, 0.0];
/// MPC_LAND_SPEED's default (an f32 parameter) as a descent.
const LAND: Vertical = Vertical::Speed(-(0.7f32 as f64));

fn params() -> Params {
    Params::new(vehicle_params(0.5, &WindConfig::default()))
}

fn frame() -> LocalFrame {
    LocalFrame {
        origin_enu: Vector3::from(ORIGIN),
        geo: GeoOrigin::default(),
    }
}

/// A vehicle at `p` (ENU) moving at `v`, level, heading `yaw` (ENU), in the air.
fn at(p: [f64; 3], v: [f64; 3], yaw: f64) -> VehicleState {
    VehicleState {
        time_s: 0.0,
        position_enu: Vector3::from(p),
        velocity_enu: Vector3::from(v),
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        omega_flu: Vector3::zeros(),
        rotor_speed_rad_s: [0.0; 8],
        rotor_command_rad_s: [0.0; 8],
        n_rotors: 6,
        wind_velocity_enu: Vector3::zeros(),
        wind_force_enu: Vector3::zeros(),
        on_ground: false,
        crashed: false,
    }
}

fn on_ground(p: [f64; 3]) -> VehicleState {
    VehicleState {
        on_ground: true,
        ..at(p, [0.0; 3], 0.0)
    }
}

/// A navigator armed on the ground at the origin (home there), then in `mode` at `s`.
fn navigator_in(mode: FlightMode, s: &VehicleState, mission: &MissionManager) -> Navigator {
    let origin = Vector3::from(ORIGIN);
    let mut n = Navigator::new(origin, origin);
    n.on_arm(&on_ground(ORIGIN));
    n.enter_mode(FlightMode::Hold, mode, s, &params(), mission);
    n
}

/// One step of `mode` at `s`, with its STATUSTEXTs and other messages.
fn step(
    n: &mut Navigator,
    mode: FlightMode,
    s: &VehicleState,
    manual: Option<ManualInput>,
    mission: &mut MissionManager,
) -> (NavStep, Vec<Out>) {
    let p = params();
    let f = frame();
    let ctx = NavContext {
        state: s,
        params: &p,
        frame: &f,
    };
    let mut texts = StatusTexts::default();
    let mut out = Vec::new();
    let st = n.step(mode, &ctx, manual, mission, &mut texts, &mut out);
    (st, out)
}

fn texts(out: &[Out]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(
                String::from_utf8_lossy(t.text.as_slice())
                    .trim_end_matches('\0')
                    .to_owned(),
            ),
            _ => None,
        })
        .collect()
}

fn fly(st: NavStep) -> Target {
    match st {
        NavStep::Fly(t) | NavStep::FlyAndHold(t) => t,
        NavStep::Switch(m) => panic!("switched to {m:?}"),
    }
}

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
        param2: 0.0,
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

/// A mission store holding `items` (uploaded through the protocol).
fn mission_of(items: &[MISSION_ITEM_INT_DATA]) -> MissionManager {
    let mut m = MissionManager::new();
    m.handle(
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }),
        255,
        190,
        0.0,
    );
    for it in items {
        m.handle(&MavMessage::MISSION_ITEM_INT(it.clone()), 255, 190, 0.0);
    }
    assert_eq!(m.items().len(), items.len(), "uploaded");
    m
}

#[test]
fn hold_captures_the_position_and_heading_at_the_cruise_speed() {
    let s = at([265.0, 3.0, 4.0], [0.0; 3], 0.7);
    let mut m = MissionManager::new();
    let mut n = navigator_in(FlightMode::Hold, &s, &m);
    let t = fly(step(
        &mut n,
        FlightMode::Hold,
        &at([266.0, 3.0, 4.0], [0.0; 3], 0.0),
        None,
        &mut m,
    )
    .0);
    assert_eq!(t.xy, [265.0, 3.0]);
    assert_eq!(t.vertical, Vertical::Altitude(4.0));
    let Yaw::Heading(h) = t.yaw else {
        panic!("a heading: {:?}", t.yaw)
    };
    assert!((h - 0.7).abs() < 1e-12);
    assert_eq!(t.max_speed_xy, 5.0, "MPC_XY_VEL_MAX");
    assert_eq!(n.home_enu(), Vector3::from(ORIGIN));
}

#[test]
fn takeoff_climbs_to_mis_takeoff_alt_then_holds_there() {
    let mut m = MissionManager::new();
    let ground = on_ground(ORIGIN);
    let mut n = navigator_in(FlightMode::Takeoff, &ground, &m);
    let (st, out) = step(
        &mut n,
        FlightMode::Takeoff,
        &at([260.0, 0.0, 1.0], [0.0, 0.0, 1.0], 0.0),
        None,
        &mut m,
    );
    assert!(matches!(st, NavStep::Fly(_)));
    assert_eq!(fly(st).vertical, Vertical::Altitude(2.5));
    assert!(texts(&out).is_empty());
    let (st, out) = step(
        &mut n,
        FlightMode::Takeoff,
        &at([260.0, 0.0, 2.45], [0.0, 0.0, 0.1], 0.0),
        None,
        &mut m,
    );
    assert!(matches!(st, NavStep::FlyAndHold(_)), "{st:?}");
    assert_eq!(texts(&out), vec!["Takeoff complete"]);
    let t = fly(step(
        &mut n,
        FlightMode::Hold,
        &at([260.0, 0.0, 2.45], [0.0; 3], 0.0),
        None,
        &mut m,
    )
    .0);
    assert_eq!(
        t.vertical,
        Vertical::Altitude(2.5),
        "holds the takeoff altitude"
    );
}

#[test]
fn a_takeoff_altitude_below_the_minimum_is_raised_to_it_with_a_warning() {
    let m = MissionManager::new();
    let mut n = navigator_in(FlightMode::Takeoff, &on_ground(ORIGIN), &m);
    let (mut t, mut out) = (StatusTexts::default(), Vec::new());
    n.set_takeoff_altitude(Some(1.0), &params(), &mut t, &mut out);
    assert_eq!(texts(&out), vec!["Using minimum takeoff altitude: 2.50 m"]);
    assert_eq!(n.takeoff_alt_enu, 2.5);
    out.clear();
    n.set_takeoff_altitude(Some(7.0), &params(), &mut t, &mut out);
    assert!(out.is_empty());
    assert_eq!(n.takeoff_alt_enu, 7.0);
    n.set_takeoff_altitude(None, &params(), &mut t, &mut out);
    assert_eq!(n.takeoff_alt_enu, 7.0, "no altitude: unchanged");
}

#[test]
fn land_descends_at_mpc_land_speed_over_the_hold_point() {
    let mut m = MissionManager::new();
    // Below MPC_LAND_ALT2 (5 m over home): MPC_LAND_SPEED.
    let s = at([270.0, 5.0, 4.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Land, &s, &m);
    let t = fly(step(&mut n, FlightMode::Land, &s, None, &mut m).0);
    assert_eq!(t.xy, [270.0, 5.0]);
    assert_eq!(t.vertical, LAND);
    assert_eq!(
        n.landed_state(FlightMode::Land, false),
        MavLandedState::MAV_LANDED_STATE_LANDING
    );
}

#[test]
fn rtl_climbs_returns_over_home_and_lands() {
    let mut m = MissionManager::new();
    let away = at([280.0, 0.0, 4.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Rtl, &away, &m);
    // Climb to RTL_RETURN_ALT (10 m above home) over where it is.
    let t = fly(step(&mut n, FlightMode::Rtl, &away, None, &mut m).0);
    assert_eq!((t.xy, t.vertical), ([280.0, 0.0], Vertical::Altitude(10.0)));
    // High enough: return over home at that altitude.
    let high = at([280.0, 0.0, 9.8], [0.0; 3], 0.0);
    fly(step(&mut n, FlightMode::Rtl, &high, None, &mut m).0);
    let t = fly(step(&mut n, FlightMode::Rtl, &high, None, &mut m).0);
    assert_eq!((t.xy, t.vertical), ([260.0, 0.0], Vertical::Altitude(10.0)));
    assert_eq!(
        n.landed_state(FlightMode::Rtl, false),
        MavLandedState::MAV_LANDED_STATE_IN_AIR
    );
    // Over home: land (at 10 m over home, MPC_LAND_ALT1: MPC_Z_V_AUTO_DN, as PX4).
    let over = at([260.2, 0.0, 10.0], [0.0; 3], 0.0);
    fly(step(&mut n, FlightMode::Rtl, &over, None, &mut m).0);
    let t = fly(step(&mut n, FlightMode::Rtl, &over, None, &mut m).0);
    assert_eq!((t.xy, t.vertical), ([260.0, 0.0], Vertical::Speed(-1.5)));
    assert_eq!(
        n.landed_state(FlightMode::Rtl, false),
        MavLandedState::MAV_LANDED_STATE_LANDING
    );
}

#[test]
fn a_mission_flies_its_items_in_turn_and_holds_after_the_last() {
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    let geo = GeoOrigin::default();
    // 20 m north of the origin, 5 m above home.
    let (lat, lon, _) = geo.to_global([20.0, 0.0, 0.0]);
    let (x, y) = ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32);
    let mut m = mission_of(&[
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, rel, 0, 0, 5.0),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, rel, x, y, 5.0),
    ]);
    let ground = on_ground(ORIGIN);
    let mut n = navigator_in(FlightMode::Mission, &ground, &m);
    let t = fly(step(&mut n, FlightMode::Mission, &ground, None, &mut m).0);
    assert_eq!((t.xy, t.vertical), ([260.0, 0.0], Vertical::Altitude(5.0)));
    // Climbing on the takeoff item: TAKEOFF, as PX4's takeoff setpoint; not in another mode.
    assert_eq!(
        n.landed_state(FlightMode::Mission, false),
        MavLandedState::MAV_LANDED_STATE_TAKEOFF
    );
    assert_eq!(
        n.landed_state(FlightMode::Hold, false),
        MavLandedState::MAV_LANDED_STATE_IN_AIR
    );
    assert_eq!(
        n.landed_state(FlightMode::Mission, true),
        MavLandedState::MAV_LANDED_STATE_ON_GROUND
    );
    // The takeoff altitude reached: MISSION_ITEM_REACHED 0, MISSION_CURRENT 1, and the waypoint.
    let up = at([260.0, 0.0, 4.8], [0.0; 3], 0.0);
    let (st, out) = step(&mut n, FlightMode::Mission, &up, None, &mut m);
    let t = fly(st);
    assert_eq!(
        n.landed_state(FlightMode::Mission, false),
        MavLandedState::MAV_LANDED_STATE_IN_AIR,
        "on the waypoint"
    );
    // 1e-7 degrees is about a centimetre.
    assert!(
        (t.xy[0] - 260.0).abs() < 0.02 && (t.xy[1] - 20.0).abs() < 0.02,
        "{t:?}"
    );
    assert_eq!(t.vertical, Vertical::Altitude(5.0));
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0))
    );
    assert_eq!(m.current(), 1);
    // The waypoint reached: the mission is over, Hold.
    let there = at([260.5, 19.0, 5.2], [0.0; 3], 0.0);
    let (st, out) = step(&mut n, FlightMode::Mission, &there, None, &mut m);
    assert_eq!(st, NavStep::Switch(FlightMode::Hold));
    assert_eq!(texts(&out), vec!["Mission finished, holding"]);
}

#[test]
fn a_mission_rtl_item_switches_to_rtl_and_a_land_item_lands_where_it_is() {
    let mission_frame = MavFrame::MAV_FRAME_MISSION;
    let mut m = mission_of(&[item(
        0,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mission_frame,
        0,
        0,
        0.0,
    )]);
    let s = at([270.0, 0.0, 4.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Mission, &s, &m);
    assert_eq!(
        step(&mut n, FlightMode::Mission, &s, None, &mut m).0,
        NavStep::Switch(FlightMode::Rtl)
    );

    let mut m = mission_of(&[item(
        0,
        MavCmd::MAV_CMD_NAV_LAND,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        0,
        0,
        0.0,
    )]);
    let mut n = navigator_in(FlightMode::Mission, &s, &m);
    let t = fly(step(&mut n, FlightMode::Mission, &s, None, &mut m).0);
    assert_eq!((t.xy, t.vertical), ([270.0, 0.0], LAND));
    assert_eq!(
        n.landed_state(FlightMode::Mission, false),
        MavLandedState::MAV_LANDED_STATE_LANDING
    );
    assert!(!n.mission_landed());
    let (_, out) = step(
        &mut n,
        FlightMode::Mission,
        &on_ground([270.0, 0.0, 0.0]),
        None,
        &mut m,
    );
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0))
    );
    assert!(
        n.mission_landed(),
        "touched down: the land detector ends the mission"
    );
}

fn reposition_to(xy: Option<[f64; 2]>, altitude: Option<RepositionAltitude>) -> Reposition {
    Reposition {
        xy,
        altitude,
        speed: Some(2.0),
        yaw: Some(0.5),
    }
}

#[test]
fn reposition_holds_at_the_point_and_takes_its_speed() {
    let m = MissionManager::new();
    let s = at([265.0, 1.0, 5.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Hold, &s, &m);
    let (mut t, mut out) = (StatusTexts::default(), Vec::new());
    let r = reposition_to(
        Some([280.0, -4.0]),
        Some(RepositionAltitude::AboveHome(8.0)),
    );
    let (target, yaw) = n
        .reposition(Some(r), true, &s, &frame(), &mut t, &mut out)
        .expect("accepted");
    assert_eq!(target, Vector3::new(280.0, -4.0, 8.0));
    assert_eq!(yaw, Some(0.5));
    assert_eq!(n.cruise_speed(&params()), 2.0);
    // Coordinates left out are the current ones.
    let kept = n.reposition_point(&reposition_to(None, None), s.position_enu);
    assert_eq!(kept, s.position_enu);
    let amsl = n.reposition_point(
        &reposition_to(None, Some(RepositionAltitude::Enu(3.0))),
        s.position_enu,
    );
    assert_eq!(amsl, Vector3::new(265.0, 1.0, 3.0));
    n.hold_at(target, yaw);
    let h = n.hold_target(&params());
    assert_eq!(
        (h.xy, h.vertical, h.yaw),
        ([280.0, -4.0], Vertical::Altitude(8.0), Yaw::Heading(0.5))
    );
}

#[test]
fn reposition_is_refused_on_the_ground_outside_the_envelope_and_for_bad_coordinates() {
    let m = MissionManager::new();
    let s = at([265.0, 1.0, 5.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Hold, &s, &m);
    let (mut t, mut out) = (StatusTexts::default(), Vec::new());
    let r = reposition_to(Some([270.0, 0.0]), None);
    let denied = Err(MavResult::MAV_RESULT_DENIED);
    assert_eq!(
        n.reposition(Some(r), false, &s, &frame(), &mut t, &mut out),
        denied
    );
    assert_eq!(texts(&out), vec!["Reposition refused: not flying"]);
    out.clear();
    assert_eq!(
        n.reposition(None, true, &s, &frame(), &mut t, &mut out),
        denied
    );
    assert!(out.is_empty(), "bad coordinates: refused silently");
    let far = reposition_to(
        Some([260.0 + crate::commander::ENVELOPE_RADIUS_M, 0.0]),
        None,
    );
    assert_eq!(
        n.reposition(Some(far), true, &s, &frame(), &mut t, &mut out),
        denied
    );
    let below = reposition_to(None, Some(RepositionAltitude::Enu(-1.0)));
    assert_eq!(
        n.reposition(Some(below), true, &s, &frame(), &mut t, &mut out),
        denied
    );
    assert_eq!(
        texts(&out),
        vec!["Reposition refused: outside the flight envelope"; 2]
    );
    assert_eq!(
        n.cruise_speed(&params()),
        5.0,
        "a refused reposition keeps the speed"
    );
}

#[test]
fn change_speed_pause_and_continue() {
    let m = MissionManager::new();
    let s = at([265.0, 1.0, 5.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Mission, &s, &m);
    assert_eq!(n.change_speed(1.0, 3.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(n.cruise_speed(&params()), 3.0);
    assert_eq!(n.change_speed(1.0, -2.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(n.cruise_speed(&params()), 3.0, "-2: unchanged");
    assert_eq!(n.change_speed(0.0, 50.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(n.cruise_speed(&params()), 5.0, "capped at MPC_XY_VEL_MAX");
    assert_eq!(n.change_speed(1.0, -1.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(n.cruise_speed(&params()), 5.0);
    assert_eq!(n.change_speed(2.0, 3.0), MavResult::MAV_RESULT_UNSUPPORTED);
    assert_eq!(n.change_speed(1.0, f32::NAN), MavResult::MAV_RESULT_DENIED);
    n.pause(FlightMode::Mission);
    assert_eq!(n.resume(FlightMode::Position), None, "no longer holding");
    assert_eq!(n.resume(FlightMode::Hold), None, "forgotten");
    n.pause(FlightMode::Mission);
    assert_eq!(n.resume(FlightMode::Hold), Some(FlightMode::Mission));
    n.pause(FlightMode::Position);
    assert_eq!(
        n.resume(FlightMode::Hold),
        None,
        "Position is not remembered"
    );
}

#[test]
fn the_offboard_position_setpoint_is_flown_until_an_attitude_setpoint_replaces_it() {
    let origin = Vector3::from(ORIGIN);
    let mut n = Navigator::new(origin, origin);
    assert_eq!(n.offboard_target(&params()), None);
    n.set_offboard_position(PositionSetpoint {
        xy: None,
        velocity_xy: Some([1.0, 0.0]),
        here: Vector3::new(261.0, 2.0, 3.0),
        vertical: Vertical::Altitude(3.0),
        yaw: None,
    });
    let t = n.offboard_target(&params()).expect("a target");
    assert_eq!(t.xy, [261.0, 2.0], "no position: where it arrived");
    assert_eq!(t.xy_velocity, Some([1.0, 0.0]));
    assert_eq!(t.max_speed_xy, 5.0);
    n.clear_offboard_position();
    assert_eq!(n.offboard_target(&params()), None);
}

#[test]
fn position_mode_sticks_fly_velocities_and_centred_sticks_hold_where_released() {
    let mut m = MissionManager::new();
    let s = at([265.0, 1.0, 5.0], [0.0; 3], 0.0);
    let mut n = navigator_in(FlightMode::Position, &s, &m);
    let sticks = |pitch: f64, throttle: f64| ManualInput {
        pitch,
        roll: 0.0,
        throttle,
        yaw: 0.0,
    };
    // Full forward, heading east: east at the cruise speed, altitude held.
    let t = fly(step(
        &mut n,
        FlightMode::Position,
        &s,
        Some(sticks(1.0, 0.5)),
        &mut m,
    )
    .0);
    let v = t.xy_velocity.expect("a velocity");
    assert!((v[0] - 5.0).abs() < 1e-12 && v[1].abs() < 1e-12, "{v:?}");
    assert_eq!(t.vertical, Vertical::Altitude(5.0));
    // Full throttle: climb at 3 m/s.
    let t = fly(step(
        &mut n,
        FlightMode::Position,
        &s,
        Some(sticks(0.0, 1.0)),
        &mut m,
    )
    .0);
    assert_eq!(t.vertical, Vertical::Speed(3.0));
    // Released further on: hold there.
    let later = at([270.0, 1.0, 6.0], [0.0; 3], 0.0);
    let t = fly(step(
        &mut n,
        FlightMode::Position,
        &later,
        Some(sticks(0.0, 0.5)),
        &mut m,
    )
    .0);
    assert_eq!(
        (t.xy, t.vertical, t.xy_velocity),
        ([270.0, 1.0], Vertical::Altitude(6.0), None)
    );
}

#[test]
fn do_change_speed_is_forgotten_at_the_next_arming_and_never_caps_the_sticks() {
    let p = params();
    let mut n = navigator_in(
        FlightMode::Hold,
        &at(ORIGIN, [0.0; 3], 0.0),
        &MissionManager::new(),
    );
    assert_eq!(n.change_speed(1.0, 1.5), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(n.cruise_speed(&p), 1.5);
    // POSCTL's full stick: MPC_VEL_MANUAL (10) capped by MPC_XY_VEL_MAX (5), not the mission speed.
    assert_eq!(n.manual_speed(&p), 5.0);
    // Landed, disarmed, armed again: the default speed.
    n.on_arm(&on_ground(ORIGIN));
    assert_eq!(n.cruise_speed(&p), 5.0);
}

#[test]
fn a_landing_descends_faster_above_mpc_land_alt1_and_alt2_as_px4() {
    let mut m = MissionManager::new();
    let speed_at = |h: f64, m: &mut MissionManager| {
        let s = at([270.0, 5.0, h], [0.0; 3], 0.0);
        let mut n = navigator_in(FlightMode::Land, &s, m);
        match fly(step(&mut n, FlightMode::Land, &s, None, m).0).vertical {
            Vertical::Speed(v) => -v,
            other => panic!("a descent: {other:?}"),
        }
    };
    let slow = f64::from(0.7f32);
    assert_eq!(
        speed_at(30.0, &mut m),
        1.5,
        "MPC_Z_V_AUTO_DN above MPC_LAND_ALT1"
    );
    assert_eq!(speed_at(10.0, &mut m), 1.5);
    assert!(
        (speed_at(7.5, &mut m) - (slow + 1.5) / 2.0).abs() < 1e-9,
        "halfway"
    );
    assert_eq!(
        speed_at(5.0, &mut m),
        slow,
        "MPC_LAND_SPEED below MPC_LAND_ALT2"
    );
    assert_eq!(speed_at(1.0, &mut m), slow);
}
