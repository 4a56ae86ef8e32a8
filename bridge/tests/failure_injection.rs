//! MAV_CMD_INJECT_FAILURE, driven directly (no sockets): the SYS_FAILURE_EN gate, motors off, slow and
//! restored, refusals that change nothing, and the reset. Sim time only, so deterministic.

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, LinkId, Out};
use gustpilot_bridge::params::ParamValue;
use gustpilot_sim::SimConfig;
use mavlink::MavHeader;
use mavlink::dialects::common::*;

use MavResult::*;

mod common;
use common::texts;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

const MOTOR: f32 = 101.0; // FAILURE_UNIT_SYSTEM_MOTOR
const OK: f32 = 0.0; // FAILURE_TYPE_OK
const OFF: f32 = 1.0; // FAILURE_TYPE_OFF
const SLOW: f32 = 5.0; // FAILURE_TYPE_SLOW
const NOMINAL: [f64; 6] = [1.0; 6];

fn command(ap: &mut Autopilot, cmd: MavCmd, p: [f32; 7]) -> (MavResult, Vec<Out>) {
    let (result, out) = ap.command_long(LinkId::Gcs, GCS, cmd, p);
    assert!(
        out.iter()
            .any(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.command == cmd)),
        "every command is acknowledged"
    );
    (result, out)
}

fn inject(ap: &mut Autopilot, unit: f32, ty: f32, instance: f32, mask: f32) -> MavResult {
    let p = [unit, ty, instance, mask, 0.0, 0.0, 0.0];
    command(ap, MavCmd::MAV_CMD_INJECT_FAILURE, p).0
}

fn run(ap: &mut Autopilot, seconds: f64) {
    let mut out = Vec::new();
    let n = (seconds / ap.tick_s()).round() as usize;
    for _ in 0..n {
        ap.tick(&mut out);
    }
}

fn altitude(ap: &Autopilot) -> f64 {
    ap.state().position_enu.z
}

fn tilt_rad(ap: &Autopilot) -> f64 {
    let [r, p, _] = ap.state().euler_rpy();
    r.hypot(p)
}

/// Armed, taken off to 10 m and holding there.
fn hovering_at_10_m() -> Autopilot {
    let mut ap = Autopilot::new(&AutopilotConfig::default(), SimConfig::default()).unwrap();
    ap.set_param("MIS_TAKEOFF_ALT", ParamValue::F32(10.0))
        .unwrap();
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        command(&mut ap, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).0,
        MAV_RESULT_ACCEPTED
    );
    command(&mut ap, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    run(&mut ap, 20.0);
    assert!((altitude(&ap) - 10.0).abs() < 0.3, "z {}", altitude(&ap));
    ap
}

#[test]
fn inject_failure_is_denied_while_sys_failure_en_is_0_and_accepted_with_1() {
    let mut ap = hovering_at_10_m();
    let p = [MOTOR, OFF, 1.0, 0.0, 0.0, 0.0, 0.0];
    let (r, out) = command(&mut ap, MavCmd::MAV_CMD_INJECT_FAILURE, p);
    assert_eq!(r, MAV_RESULT_DENIED, "PX4's default: SYS_FAILURE_EN 0");
    assert!(
        texts(&out).iter().any(|t| t.contains("SYS_FAILURE_EN")),
        "{:?}",
        texts(&out)
    );
    assert_eq!(ap.motor_efficiency(), &NOMINAL);
    ap.set_param("SYS_FAILURE_EN", ParamValue::I32(1)).unwrap();
    let (r, out) = command(&mut ap, MavCmd::MAV_CMD_INJECT_FAILURE, p);
    assert_eq!(r, MAV_RESULT_ACCEPTED);
    assert!(
        texts(&out)
            .iter()
            .any(|t| t == "Failure injection: motor 1 off")
    );
    assert_eq!(ap.motor_efficiency(), &[0.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    // Disabled again: denied, and the failure stays as it is.
    ap.set_param("SYS_FAILURE_EN", ParamValue::I32(0)).unwrap();
    assert_eq!(inject(&mut ap, MOTOR, OK, 0.0, 0.0), MAV_RESULT_DENIED);
    assert_eq!(ap.motor_efficiency()[0], 0.0);
}

#[test]
fn a_motor_off_makes_the_hovering_vehicle_sink_and_tilt_and_restoring_recovers() {
    let mut nominal = hovering_at_10_m();
    let mut failed = hovering_at_10_m();
    failed
        .set_param("SYS_FAILURE_EN", ParamValue::I32(1))
        .unwrap();
    assert_eq!(
        inject(&mut failed, MOTOR, OFF, 2.0, 0.0),
        MAV_RESULT_ACCEPTED
    );
    let (mut low, mut tilt) = (f64::INFINITY, 0.0f64);
    let (mut nominal_low, mut nominal_tilt) = (f64::INFINITY, 0.0f64);
    for _ in 0..10 {
        run(&mut failed, 0.1);
        run(&mut nominal, 0.1);
        low = low.min(altitude(&failed));
        tilt = tilt.max(tilt_rad(&failed));
        nominal_low = nominal_low.min(altitude(&nominal));
        nominal_tilt = nominal_tilt.max(tilt_rad(&nominal));
    }
    assert!(
        nominal_low > 9.8 && nominal_tilt < 0.02,
        "{nominal_low} {nominal_tilt}"
    );
    assert!(
        low < nominal_low - 0.3,
        "sinks: lowest {low}, nominal {nominal_low}"
    );
    assert!(tilt > 0.1, "tilts: {tilt} rad");
    // FAILURE_TYPE_OK for every motor (instance 0): the hold point is flown again.
    assert_eq!(
        inject(&mut failed, MOTOR, OK, 0.0, 0.0),
        MAV_RESULT_ACCEPTED
    );
    assert_eq!(failed.motor_efficiency(), &NOMINAL);
    run(&mut failed, 15.0);
    assert!(failed.armed() && !failed.state().crashed);
    assert!(
        (altitude(&failed) - 10.0).abs() < 0.5 && tilt_rad(&failed) < 0.05,
        "recovered: z {} tilt {}",
        altitude(&failed),
        tilt_rad(&failed)
    );
}

#[test]
fn slow_uses_sim_mot_slow_eff_and_the_bitmask_names_several_motors() {
    let mut ap = hovering_at_10_m();
    ap.set_param("SYS_FAILURE_EN", ParamValue::I32(1)).unwrap();
    ap.set_param("SIM_MOT_SLOW_EFF", ParamValue::F32(0.25))
        .unwrap();
    assert_eq!(inject(&mut ap, MOTOR, SLOW, 4.0, 0.0), MAV_RESULT_ACCEPTED);
    assert_eq!(ap.motor_efficiency(), &[1.0, 1.0, 1.0, 0.25, 1.0, 1.0]);
    // param3 NaN: param4 is the instance bitmask (bit 0 = motor 1).
    let mask = 0b10_0001 as f32;
    assert_eq!(
        inject(&mut ap, MOTOR, OFF, f32::NAN, mask),
        MAV_RESULT_ACCEPTED
    );
    assert_eq!(ap.motor_efficiency(), &[0.0, 1.0, 1.0, 0.25, 1.0, 0.0]);
    assert_eq!(inject(&mut ap, MOTOR, OK, 4.0, 0.0), MAV_RESULT_ACCEPTED);
    assert_eq!(ap.motor_efficiency(), &[0.0, 1.0, 1.0, 1.0, 1.0, 0.0]);
}

#[test]
fn bad_units_types_and_instances_are_refused_and_change_nothing() {
    let mut ap = hovering_at_10_m();
    ap.set_param("SYS_FAILURE_EN", ParamValue::I32(1)).unwrap();
    assert_eq!(inject(&mut ap, MOTOR, SLOW, 2.0, 0.0), MAV_RESULT_ACCEPTED);
    let before = ap.motor_efficiency().to_vec();
    let nan = f32::NAN;
    let cases = [
        // Other units: FAILURE_UNIT_SENSOR_GYRO, _SENSOR_GPS, _SYSTEM_SERVO, garbage.
        (0.0, OFF, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (5.0, OFF, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (102.0, OFF, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (nan, OFF, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (101.5, OFF, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        // Other types: STUCK, GARBAGE, WRONG, DELAYED, INTERMITTENT, DRIFT, beyond, NaN.
        (MOTOR, 2.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 3.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 4.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 6.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 7.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 8.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, 9.0, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        (MOTOR, nan, 1.0, 0.0, MAV_RESULT_UNSUPPORTED),
        // Instances: past the six motors, negative, fractional, infinite; NaN without a bitmask,
        // a bitmask beyond the motors.
        (MOTOR, OFF, 7.0, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, 255.0, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, -1.0, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, 1.5, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OK, f32::INFINITY, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, nan, 0.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, nan, nan, MAV_RESULT_DENIED),
        (MOTOR, OFF, nan, 64.0, MAV_RESULT_DENIED),
        (MOTOR, OFF, nan, 3.5, MAV_RESULT_DENIED),
    ];
    for (unit, ty, instance, mask, want) in cases {
        assert_eq!(
            inject(&mut ap, unit, ty, instance, mask),
            want,
            "unit {unit} type {ty} instance {instance} mask {mask}"
        );
        assert_eq!(ap.motor_efficiency(), before.as_slice(), "nothing changed");
    }
    run(&mut ap, 1.0);
    assert!(ap.armed());
}

#[test]
fn a_simulation_reset_restores_every_motor() {
    let mut ap = hovering_at_10_m();
    ap.set_param("SYS_FAILURE_EN", ParamValue::I32(1)).unwrap();
    assert_eq!(inject(&mut ap, MOTOR, OFF, 0.0, 0.0), MAV_RESULT_ACCEPTED);
    assert_eq!(ap.motor_efficiency(), &[0.0; 6]);
    let reset = [f32::NAN, f32::NAN, -10.0, f32::NAN, 3.0, 0.0, 0.0];
    assert_eq!(
        command(&mut ap, MavCmd::MAV_CMD_USER_1, reset).0,
        MAV_RESULT_ACCEPTED
    );
    assert_eq!(ap.motor_efficiency(), &NOMINAL);
    run(&mut ap, 3.0);
    assert!((altitude(&ap) - 10.0).abs() < 0.3, "z {}", altitude(&ap));
}
