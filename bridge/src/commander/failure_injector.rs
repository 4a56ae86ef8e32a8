//! MAV_CMD_INJECT_FAILURE (420), as PX4's failure injector answers it: which motors a command
//! names and what it does to them, decided on plain values (the autopilot applies it to the
//! simulator). See docs/vehicle.md, "Failure injection".

use mavlink::dialects::common::{FailureType, FailureUnit, MavResult};

/// What an accepted MAV_CMD_INJECT_FAILURE does to each motor it names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotorFailure {
    /// FAILURE_TYPE_OK: the motor is nominal again.
    Ok,
    /// FAILURE_TYPE_OFF: the motor gives no thrust.
    Off,
    /// FAILURE_TYPE_SLOW: the motor runs slow, keeping the thrust fraction SIM_MOT_SLOW_EFF.
    Slow,
}

/// An accepted motor failure injection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Injection {
    /// What happens to the named motors.
    pub failure: MotorFailure,
    /// The motors, bit i for motor i + 1 (rotor index i).
    pub motors: u32,
}

impl Injection {
    /// The rotor indices (from 0) the injection names.
    pub fn rotors(&self) -> impl Iterator<Item = usize> + '_ {
        (0..32).filter(|i| self.motors & (1 << i) != 0)
    }
}

/// A parameter that must be a whole number: `Some(n)` for a finite whole `v`.
fn whole(v: f32) -> Option<i64> {
    (v.is_finite() && v.fract() == 0.0 && v.abs() < 1e9).then_some(v as i64)
}

/// Decodes MAV_CMD_INJECT_FAILURE's params for a vehicle with `rotors` motors and failure
/// injection `enabled` (SYS_FAILURE_EN = 1). Refusals, checked in this order, as PX4 answers:
/// disabled: DENIED; a unit other than FAILURE_UNIT_SYSTEM_MOTOR, or a failure type other than OK,
/// OFF and SLOW: UNSUPPORTED; an instance (param3) that is no whole number in 0..=rotors, or, with
/// param3 NaN, an instance bitmask (param4) that is no whole non-zero bitmask of the motors: DENIED.
pub fn decode_inject_failure(
    p: &[f32; 7],
    rotors: usize,
    enabled: bool,
) -> Result<Injection, MavResult> {
    if !enabled {
        return Err(MavResult::MAV_RESULT_DENIED);
    }
    if whole(p[0]) != Some(FailureUnit::FAILURE_UNIT_SYSTEM_MOTOR as i64) {
        return Err(MavResult::MAV_RESULT_UNSUPPORTED);
    }
    let failure = match whole(p[1]) {
        Some(t) if t == FailureType::FAILURE_TYPE_OK as i64 => MotorFailure::Ok,
        Some(t) if t == FailureType::FAILURE_TYPE_OFF as i64 => MotorFailure::Off,
        Some(t) if t == FailureType::FAILURE_TYPE_SLOW as i64 => MotorFailure::Slow,
        _ => return Err(MavResult::MAV_RESULT_UNSUPPORTED),
    };
    let all = (1u32 << rotors.min(31)) - 1;
    let motors = if p[2].is_nan() {
        // MAVLink: param3 NaN selects the instance bitmask of param4 (bit 0 = the first motor).
        match whole(p[3]) {
            Some(m) if m > 0 && m as u64 <= u64::from(all) => m as u32,
            _ => return Err(MavResult::MAV_RESULT_DENIED),
        }
    } else {
        match whole(p[2]) {
            Some(0) => all,
            Some(i) if (1..=rotors as i64).contains(&i) => 1 << (i - 1),
            _ => return Err(MavResult::MAV_RESULT_DENIED),
        }
    };
    Ok(Injection { failure, motors })
}

#[cfg(test)]
mod tests {
    use super::*;
    use MavResult::*;

    fn p(unit: f32, ty: f32, instance: f32, mask: f32) -> [f32; 7] {
        [unit, ty, instance, mask, 0.0, 0.0, 0.0]
    }

    #[test]
    fn disabled_is_denied_before_anything_else() {
        assert_eq!(
            decode_inject_failure(&p(101.0, 1.0, 1.0, 0.0), 6, false),
            Err(MAV_RESULT_DENIED)
        );
        assert_eq!(
            decode_inject_failure(&p(0.0, 9.0, 99.0, 0.0), 6, false),
            Err(MAV_RESULT_DENIED)
        );
    }

    #[test]
    fn motors_ok_off_and_slow_by_instance_or_all() {
        let ok = |ty, inst| decode_inject_failure(&p(101.0, ty, inst, 0.0), 6, true);
        assert_eq!(
            ok(1.0, 3.0),
            Ok(Injection {
                failure: MotorFailure::Off,
                motors: 0b100
            })
        );
        assert_eq!(
            ok(0.0, 0.0),
            Ok(Injection {
                failure: MotorFailure::Ok,
                motors: 0b11_1111
            })
        );
        let slow = ok(5.0, 6.0).unwrap();
        assert_eq!(slow.failure, MotorFailure::Slow);
        assert_eq!(slow.rotors().collect::<Vec<_>>(), vec![5]);
    }

    #[test]
    fn nan_instance_takes_the_bitmask() {
        let r = decode_inject_failure(&p(101.0, 1.0, f32::NAN, 5.0), 6, true).unwrap();
        assert_eq!(r.rotors().collect::<Vec<_>>(), vec![0, 2]);
        for mask in [f32::NAN, 0.0, 64.0, 2.5, -1.0, f32::INFINITY] {
            assert_eq!(
                decode_inject_failure(&p(101.0, 1.0, f32::NAN, mask), 6, true),
                Err(MAV_RESULT_DENIED),
                "mask {mask}"
            );
        }
    }

    #[test]
    fn other_units_and_types_are_unsupported_bad_instances_denied() {
        for unit in [0.0, 1.0, 100.0, 102.0, 101.5, f32::NAN] {
            assert_eq!(
                decode_inject_failure(&p(unit, 1.0, 1.0, 0.0), 6, true),
                Err(MAV_RESULT_UNSUPPORTED),
                "unit {unit}"
            );
        }
        for ty in [2.0, 3.0, 4.0, 6.0, 7.0, 8.0, 9.0, 1.5, f32::NAN] {
            assert_eq!(
                decode_inject_failure(&p(101.0, ty, 1.0, 0.0), 6, true),
                Err(MAV_RESULT_UNSUPPORTED),
                "type {ty}"
            );
        }
        for inst in [7.0, 8.0, -1.0, 2.5, f32::INFINITY, 1e12] {
            assert_eq!(
                decode_inject_failure(&p(101.0, 1.0, inst, 0.0), 6, true),
                Err(MAV_RESULT_DENIED),
                "instance {inst}"
            );
        }
    }
}
