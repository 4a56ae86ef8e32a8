//! Flying the vehicle through the client, over loopback, in lockstep: arming, OFFBOARD, climbing,
//! refusals, the simulation reset, and determinism.

mod common;

use common::{T, TestVehicle};
use gustpilot_bridge::autopilot::AutopilotConfig;
use gustpilot_bridge::client::ClientError;
use gustpilot_bridge::faults::LinkFaults;
use gustpilot_bridge::mode::FlightMode;
use gustpilot_bridge::vehicle::{Clock, VehicleConfig};
use gustpilot_sim::{FieldSource, RandomGustConfig, SimConfig};
use mavlink::dialects::common::{MavModeFlag, MavResult};
use nalgebra::UnitQuaternion;

fn lockstep() -> Clock {
    Clock::Lockstep {
        agent_period_s: 0.05,
    }
}

fn gusty() -> SimConfig {
    let mut c = SimConfig::default();
    c.wind.field = Some(FieldSource::Hemicyl);
    c.wind.random_gusts = Some(RandomGustConfig::default());
    c
}

#[test]
fn offboard_climb_in_lockstep_follows_the_thrust() {
    let mut v = TestVehicle::start(lockstep(), SimConfig::default(), AutopilotConfig::default());
    let c = &mut v.client;
    let hover = c.param_read("MPC_THR_HOVER", T).unwrap() as f64;
    assert!((hover - 0.42).abs() < 0.01, "hover {hover}");
    // OFFBOARD is refused without a setpoint stream.
    match c.set_px4_mode(FlightMode::Offboard, T) {
        Err(ClientError::Refused { result, .. }) => {
            assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    let level = UnitQuaternion::identity();
    let start = c.lockstep_step(&level, hover, T).unwrap();
    c.arm(T).unwrap();
    c.set_px4_mode(FlightMode::Offboard, T).unwrap();
    let hb = c.wait_heartbeat(T).unwrap();
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!((hb.custom_mode >> 16) & 0xff, 6);
    let mut odo = start.clone();
    for _ in 0..60 {
        odo = c.lockstep_step(&level, hover + 0.1, T).unwrap();
    }
    // 3 s of sim time at +0.1 thrust: NED z is well below (more negative than) the start.
    assert!(odo.z < start.z - 1.0, "z {} -> {}", start.z, odo.z);
    assert!((odo.time_usec - start.time_usec) as f64 > 2.9e6);
    let summary = v.stop();
    assert!(summary.lockstep_steps >= 61);
}

fn fly_episode(seed: f32) -> Vec<(f32, f32, f32)> {
    let ap = AutopilotConfig {
        start_altitude_m: 3.0,
        ..Default::default()
    };
    let mut v = TestVehicle::start(lockstep(), gusty(), ap);
    let hover = v.arm_offboard();
    let c = &mut v.client;
    c.reset_simulation([0.0, 0.0, -3.0], 0.0, seed, T).unwrap();
    let tilt = UnitQuaternion::from_euler_angles(0.05, -0.05, 0.0);
    let mut out = Vec::new();
    for _ in 0..100 {
        let o = c.lockstep_step(&tilt, hover, T).unwrap();
        out.push((o.x, o.y, o.z));
    }
    v.stop();
    out
}

#[test]
fn one_seed_gives_one_trajectory_over_mavlink() {
    let a = fly_episode(7.0);
    let b = fly_episode(7.0);
    assert_eq!(a, b);
    // After the reset the episode starts at 3 m (NED z = -3).
    assert!((a[0].2 + 3.0).abs() < 0.2, "{:?}", a[0]);
}

#[test]
fn a_nose_up_frd_attitude_target_moves_the_vehicle_backwards() {
    let ap = AutopilotConfig {
        start_altitude_m: 10.0,
        ..Default::default()
    };
    let mut v = TestVehicle::start(lockstep(), SimConfig::default(), ap);
    let hover = v.arm_offboard();
    let c = &mut v.client;
    // Facing north, still, at 10 m.
    c.reset_simulation([0.0, 0.0, -10.0], 0.0, 0.0, T).unwrap();
    // MAVLink frames: nose up is a positive FRD pitch, heading north (NED yaw 0).
    let q_ned = UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0);
    let q_enu = gustpilot_sim::frames::attitude_ned_frd_to_enu_flu(&q_ned);
    let mut o = None;
    for _ in 0..40 {
        o = Some(c.lockstep_step(&q_enu, hover / 0.1f64.cos(), T).unwrap());
    }
    let o = o.unwrap();
    // Backwards = south = negative NED x; no sideways drift to speak of.
    assert!(o.vx < -0.5, "vx {}", o.vx);
    assert!(o.vy.abs() < 0.1 * o.vx.abs(), "vy {}", o.vy);
    assert!(o.x < -0.5);
    v.stop();
}

#[test]
fn the_client_flies_a_vehicle_of_any_system_id() {
    let ap = AutopilotConfig {
        system_id: 7,
        ..Default::default()
    };
    let mut v = TestVehicle::start(lockstep(), SimConfig::default(), ap);
    let c = &mut v.client;
    assert_eq!(c.target_system(), 7, "learnt from the HEARTBEAT");
    let hover = c.param_read("MPC_THR_HOVER", T).unwrap() as f64;
    let level = UnitQuaternion::identity();
    let start = c.lockstep_step(&level, hover, T).unwrap();
    c.arm(T).unwrap();
    c.set_px4_mode(FlightMode::Offboard, T).unwrap();
    let mut odo = start.clone();
    for _ in 0..40 {
        odo = c.lockstep_step(&level, hover + 0.1, T).unwrap();
    }
    assert!(odo.z < start.z - 0.3, "z {} -> {}", start.z, odo.z);
    assert_eq!(
        c.param_read("MAV_SYS_ID", T).unwrap().to_bits(),
        7,
        "MAV_SYS_ID (INT32, bytewise) is the id in use"
    );
    v.stop();
}

/// A lockstep episode with a varying thrust, through `faults`: the trajectory.
fn fly_through_faults(faults: LinkFaults) -> (Vec<(f32, f32, f32)>, u64) {
    let ap = AutopilotConfig {
        start_altitude_m: 3.0,
        ..Default::default()
    };
    let cfg = VehicleConfig {
        clock: lockstep(),
        faults,
        ..Default::default()
    };
    let mut v = TestVehicle::start_with(cfg, gusty(), ap);
    let c = &mut v.client;
    let hover = c.param_read("MPC_THR_HOVER", T).unwrap() as f64;
    let level = UnitQuaternion::identity();
    for _ in 0..5 {
        c.lockstep_step(&level, hover, T).unwrap();
    }
    c.arm(T).unwrap();
    c.set_px4_mode(FlightMode::Offboard, T).unwrap();
    c.reset_simulation([0.0, 0.0, -3.0], 0.0, 3.0, T).unwrap();
    let mut out = Vec::new();
    for k in 0..150 {
        let thrust = hover + 0.15 * (f64::from(k) / 6.0).sin();
        let o = c.lockstep_step(&level, thrust, T).unwrap();
        out.push((o.x, o.y, o.z));
    }
    let summary = v.stop();
    (out, summary.fault_lost)
}

#[test]
fn link_faults_in_lockstep_are_reproducible_and_change_the_flight() {
    let faults = LinkFaults {
        loss: 0.2,
        delay_s: (0.0, 0.12),
        duplicate: 0.05,
        reorder: 0.1,
        seed: 11,
    };
    let (a, lost_a) = fly_through_faults(faults);
    let (b, lost_b) = fly_through_faults(faults);
    assert_eq!(a, b, "one seed, one trajectory, faults included");
    assert_eq!(lost_a, lost_b);
    assert!(lost_a > 10, "about 20 % of 160 setpoints lost: {lost_a}");
    let (clean, lost) = fly_through_faults(LinkFaults::default());
    assert_eq!(lost, 0);
    assert_ne!(a, clean, "lost and late setpoints change the flight");
    let (other, _) = fly_through_faults(LinkFaults { seed: 12, ..faults });
    assert_ne!(a, other, "another fault seed, another flight");
}
