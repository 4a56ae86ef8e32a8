//! The setpoints as the modules above the link see them: each setpoint message (SET_ATTITUDE_TARGET,
//! SET_POSITION_TARGET_LOCAL_NED, MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, DO_REPOSITION) decoded into a
//! typed value in the simulator's frames (ENU world, FLU body, SI units). No other module reads a
//! setpoint's MAVLink fields.

use gustpilot_sim::frames::attitude_ned_frd_to_enu_flu;
use mavlink::dialects::common::*;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::codec::LocalFrame;
use crate::mc_pos_control::{Vertical, wrap_pi};

/// Stick deflections below this fraction count as centred.
pub const STICK_DEADBAND: f64 = 0.05;
/// The yaw rate of a full yaw stick, rad/s (PX4's MPC_MAN_Y_MAX, 150 deg/s, is more than RotorS's
/// yaw loop follows).
pub const MAN_YAW_RATE_MAX: f64 = 1.0;

/// Stick positions from MANUAL_CONTROL or RC_CHANNELS_OVERRIDE, PX4's convention: pitch +1 forward,
/// roll +1 right, yaw +1 clockwise (right), throttle 0..1 (0.5: centre, hold altitude in POSCTL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ManualInput {
    /// Forward (+) / back, -1..1.
    pub pitch: f64,
    /// Right (+) / left, -1..1.
    pub roll: f64,
    /// 0..1.
    pub throttle: f64,
    /// Clockwise (+) / counter-clockwise, -1..1.
    pub yaw: f64,
}

/// MANUAL_CONTROL: x forward, y right, z throttle 0..1000, r yaw, each of -1000..1000 (INT16_MAX:
/// invalid). None when an axis is out of range or invalid.
pub fn decode_manual_control(m: &MANUAL_CONTROL_DATA) -> Option<ManualInput> {
    let axis = |v: i16, lo: f64| {
        let f = f64::from(v) / 1000.0;
        (v != i16::MAX && (lo..=1.0).contains(&f)).then_some(f)
    };
    Some(ManualInput {
        pitch: axis(m.x, -1.0)?,
        roll: axis(m.y, -1.0)?,
        throttle: axis(m.z, 0.0)?,
        yaw: axis(m.r, -1.0)?,
    })
}

/// RC_CHANNELS_OVERRIDE with PX4's default channel map (1 roll, 2 pitch, 3 throttle, 4 yaw), PWM
/// 1000..2000 us (0 or 65535 on any of the four: no override). None when not all four are set.
pub fn decode_rc_override(m: &RC_CHANNELS_OVERRIDE_DATA) -> Option<ManualInput> {
    let ch = |v: u16| (1000..=2000).contains(&v).then_some(f64::from(v));
    Some(ManualInput {
        roll: (ch(m.chan1_raw)? - 1500.0) / 500.0,
        pitch: (ch(m.chan2_raw)? - 1500.0) / 500.0,
        throttle: (ch(m.chan3_raw)? - 1000.0) / 1000.0,
        yaw: (ch(m.chan4_raw)? - 1500.0) / 500.0,
    })
}

/// A NED heading (clockwise from north, rad) as the simulator's ENU yaw (counter-clockwise from
/// east): pi/2 - psi, not wrapped. The one place MAVLink's yaw parameters (DO_REPOSITION,
/// SET_POSITION_TARGET_LOCAL_NED, the reset command) become ENU.
pub fn yaw_ned_to_enu(yaw_ned: f64) -> f64 {
    std::f64::consts::FRAC_PI_2 - yaw_ned
}

/// MANUAL / STABILIZED: sticks as an attitude setpoint. Roll and pitch (FRD, up to `max_tilt_rad`)
/// about the current NED heading `yaw_ned`, the throttle as the thrust fraction, the yaw stick as a
/// yaw rate (FRD, up to `max_yaw_rate`); converted to ENU/FLU here.
pub fn manual_attitude_setpoint(
    m: &ManualInput,
    yaw_ned: f64,
    max_tilt_rad: f64,
    max_yaw_rate: f64,
    deadband: f64,
) -> AttitudeSetpoint {
    let dz = |v: f64| if v.abs() < deadband { 0.0 } else { v };
    let roll = dz(m.roll) * max_tilt_rad;
    let pitch = -dz(m.pitch) * max_tilt_rad; // forward stick: nose down
    let q_ned_frd = UnitQuaternion::from_euler_angles(roll, pitch, yaw_ned);
    let rate_frd = Vector3::new(0.0, 0.0, dz(m.yaw) * max_yaw_rate);
    AttitudeSetpoint {
        attitude_enu_flu: Some(attitude_ned_frd_to_enu_flu(&q_ned_frd)),
        thrust: Some(m.throttle.clamp(0.0, 1.0)),
        yaw_rate_flu: Some(gustpilot_sim::frames::frd_to_flu(&rate_frd).z),
    }
}

/// An offboard attitude setpoint, decoded from SET_ATTITUDE_TARGET into the simulator's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    /// Desired attitude FLU -> ENU, unless the attitude is ignored (type_mask 128).
    pub attitude_enu_flu: Option<UnitQuaternion<f64>>,
    /// Collective thrust as a fraction of the maximum, [0, 1], unless ignored (type_mask 64).
    pub thrust: Option<f64>,
    /// Feed-forward yaw rate about FLU z (counter-clockwise from above), rad/s, unless ignored (type_mask 4).
    pub yaw_rate_flu: Option<f64>,
}

/// type_mask bits of SET_ATTITUDE_TARGET.
const IGNORE_YAW_RATE: u8 = 4;
const USE_THRUST_BODY: u8 = 32;
const IGNORE_THRUST: u8 = 64;
const IGNORE_ATTITUDE: u8 = 128;

/// Decodes SET_ATTITUDE_TARGET. Returns None when a used field is not finite, the thrust lies outside
/// [0, 1] or the quaternion is far from unit norm (the setpoint is then dropped, and does not count as
/// proof of life).
pub fn decode_attitude_target(m: &SET_ATTITUDE_TARGET_DATA) -> Option<AttitudeSetpoint> {
    let mask = m.type_mask.bits();
    let attitude_enu_flu = if mask & IGNORE_ATTITUDE != 0 {
        None
    } else {
        let [w, x, y, z] = m.q.map(f64::from);
        let q = Quaternion::new(w, x, y, z);
        let n = q.norm();
        if !(0.5..=1.5).contains(&n) {
            return None;
        }
        Some(attitude_ned_frd_to_enu_flu(&UnitQuaternion::new_normalize(
            q,
        )))
    };
    let thrust = if mask & IGNORE_THRUST != 0 {
        None
    } else {
        let t = if mask & USE_THRUST_BODY != 0 {
            // thrust_body is FRD: upward thrust is negative z.
            -f64::from(m.thrust_body[2])
        } else {
            f64::from(m.thrust)
        };
        // Out of [0, 1] is a malformed setpoint: drop it (PX4 would clamp; a controller sending 5.0
        // has a bug worth noticing, and the vehicle keeps the last good setpoint meanwhile).
        if !(-1e-3..=1.0 + 1e-3).contains(&t) {
            return None;
        }
        Some(t.clamp(0.0, 1.0))
    };
    let yaw_rate_flu = if mask & IGNORE_YAW_RATE != 0 {
        None
    } else {
        let r = f64::from(m.body_yaw_rate);
        if !r.is_finite() {
            return None;
        }
        Some(-r)
    };
    Some(AttitudeSetpoint {
        attitude_enu_flu,
        thrust,
        yaw_rate_flu,
    })
}

/// A position / velocity offboard setpoint in the simulator's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    /// Horizontal position (ENU), or None to fly `velocity_xy`.
    pub xy: Option<[f64; 2]>,
    /// Horizontal velocity (ENU), when no position is given (None with no position: hold where the
    /// setpoint arrived).
    pub velocity_xy: Option<[f64; 2]>,
    /// Where the vehicle was when the setpoint arrived (for axes the setpoint leaves free).
    pub here: Vector3<f64>,
    /// Vertical behaviour.
    pub vertical: Vertical,
    /// Heading (ENU), or None to keep it.
    pub yaw: Option<f64>,
}

/// SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) as a setpoint, if its used fields are
/// finite: x/y/z position (type_mask bits 0-2 clear), else vx/vy/vz (bits 3-5), yaw (bit 10).
/// Accelerations, forces and the yaw rate are ignored. `here`: where the vehicle is (ENU).
pub fn decode_position_target(
    d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    frame: &LocalFrame,
    here: Vector3<f64>,
) -> Option<PositionSetpoint> {
    if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return None;
    }
    let m = d.type_mask.bits();
    let used = |bit: u16| m & bit == 0;
    let fin = |v: f32| v.is_finite().then_some(f64::from(v));
    let xy = if used(1) && used(2) {
        let ned = Vector3::new(fin(d.x)?, fin(d.y)?, 0.0);
        let enu = frame.position_enu(&ned);
        Some([enu.x, enu.y])
    } else {
        None
    };
    let velocity_xy = if xy.is_none() && used(8) && used(16) {
        let v = gustpilot_sim::frames::ned_to_enu(&Vector3::new(fin(d.vx)?, fin(d.vy)?, 0.0));
        Some([v.x, v.y])
    } else {
        None
    };
    let vertical = if used(4) {
        let z = frame.position_enu(&Vector3::new(0.0, 0.0, fin(d.z)?)).z;
        Vertical::Altitude(z)
    } else if used(32) {
        Vertical::Speed(-fin(d.vz)?)
    } else {
        Vertical::Altitude(here.z)
    };
    if xy.is_none() && velocity_xy.is_none() && !used(4) && !used(32) {
        return None; // neither position nor velocity
    }
    let yaw = if used(1024) {
        Some(wrap_pi(yaw_ned_to_enu(fin(d.yaw)?)))
    } else {
        None
    };
    Some(PositionSetpoint {
        xy,
        velocity_xy,
        here,
        vertical,
        yaw,
    })
}

/// The altitude of a DO_REPOSITION.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RepositionAltitude {
    /// An altitude AMSL, as the simulator's ENU z, m.
    Enu(f64),
    /// Metres above home (COMMAND_INT in a GLOBAL_RELATIVE_ALT frame): the navigator adds home.
    AboveHome(f64),
}

/// DO_SET_HOME decoded (sim ENU): `None` for "here" (param1 1), else the position of params 5-7 (or
/// COMMAND_INT's x, y: latitude and longitude, and param 7 the altitude AMSL). `Err(())` for a
/// malformed command: param1 neither 0 nor 1, or a missing or non-finite coordinate.
#[allow(clippy::result_unit_err)]
pub fn decode_set_home(
    p: &[f32; 7],
    int_xy: Option<(i32, i32, MavFrame)>,
    frame: &LocalFrame,
) -> Result<Option<Vector3<f64>>, ()> {
    if p[0] == 1.0 {
        return Ok(None);
    }
    if p[0] != 0.0 {
        return Err(());
    }
    let (lat, lon) = match int_xy {
        Some((x, y, _)) => (f64::from(x) * 1e-7, f64::from(y) * 1e-7),
        None => (f64::from(p[4]), f64::from(p[5])),
    };
    let alt = f64::from(p[6]);
    if !(lat.is_finite() && lon.is_finite() && alt.is_finite())
        || lat.abs() > 90.0
        || lon.abs() > 180.0
    {
        return Err(());
    }
    let [x, y] = frame.enu_xy_of_global(lat, lon);
    Ok(Some(Vector3::new(x, y, frame.enu_z_of_amsl(alt))))
}

/// DO_REPOSITION decoded: where to hold and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reposition {
    /// The horizontal point (ENU), or None to keep the current one.
    pub xy: Option<[f64; 2]>,
    /// The altitude, or None to keep the current one.
    pub altitude: Option<RepositionAltitude>,
    /// The ground speed (param1 when positive), m/s.
    pub speed: Option<f64>,
    /// The heading (ENU, wrapped; param4), or None to keep it.
    pub yaw: Option<f64>,
}

/// DO_REPOSITION: (lat, lon, alt AMSL) in param5..7, or COMMAND_INT's x, y (degrees * 1e7) and
/// frame in `int_xy` (a GLOBAL_RELATIVE_ALT frame makes param7 relative to home); NaN keeps the
/// current coordinate (so does x = y = 0 in a COMMAND_INT); param1 the ground speed, param4 the yaw
/// (NaN: unchanged). None for infinite or out-of-range coordinates (refused, DENIED).
pub fn decode_reposition(
    p: &[f32; 7],
    int_xy: Option<(i32, i32, MavFrame)>,
    frame: &LocalFrame,
) -> Option<Reposition> {
    let (lat, lon) = match int_xy {
        // INT32_MAX: the coordinate is unset (MAVLink's COMMAND_INT), as PX4 reads it.
        Some((x, y, _)) if x != 0 || y != 0 => {
            let deg = |v: i32| {
                if v == i32::MAX {
                    f64::NAN
                } else {
                    f64::from(v) * 1e-7
                }
            };
            (deg(x), deg(y))
        }
        Some(_) => (f64::NAN, f64::NAN),
        None => (f64::from(p[4]), f64::from(p[5])),
    };
    // param2, MAV_DO_REPOSITION_FLAGS, must be a number (PX4 refuses a malformed bitmask).
    if !p[1].is_finite()
        || lat.is_infinite()
        || lon.is_infinite()
        || p[6].is_infinite()
        || p[3].is_infinite()
    {
        return None;
    }
    if lat.is_finite() != lon.is_finite() || lat.abs() > 90.0 || lon.abs() > 180.0 {
        return None;
    }
    let xy = lat.is_finite().then(|| frame.enu_xy_of_global(lat, lon));
    let relative = matches!(
        int_xy,
        Some((
            _,
            _,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        ))
    );
    let altitude = p[6].is_finite().then(|| {
        if relative {
            RepositionAltitude::AboveHome(f64::from(p[6]))
        } else {
            RepositionAltitude::Enu(frame.enu_z_of_amsl(f64::from(p[6])))
        }
    });
    let speed = (p[0].is_finite() && p[0] > 0.0).then(|| f64::from(p[0]));
    let yaw = p[3]
        .is_finite()
        .then(|| wrap_pi(yaw_ned_to_enu(f64::from(p[3]))));
    Some(Reposition {
        xy,
        altitude,
        speed,
        yaw,
    })
}

/// NAV_TAKEOFF's param7, the altitude AMSL, as the simulator's ENU z (None: NaN, the default).
pub fn decode_takeoff_altitude(param7: f32, frame: &LocalFrame) -> Option<f64> {
    param7
        .is_finite()
        .then(|| frame.enu_z_of_amsl(f64::from(param7)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::GeoOrigin;

    fn frame() -> LocalFrame {
        LocalFrame {
            origin_enu: Vector3::new(260.0, 0.0, 0.0),
            geo: GeoOrigin::default(),
        }
    }

    fn position_target(
        type_mask: u16,
        xyz: [f32; 3],
        v: [f32; 3],
        yaw: f32,
    ) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 0,
            x: xyz[0],
            y: xyz[1],
            z: xyz[2],
            vx: v[0],
            vy: v[1],
            vz: v[2],
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(type_mask),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        }
    }

    #[test]
    fn a_local_ned_position_target_becomes_an_enu_setpoint() {
        let here = Vector3::new(261.0, 1.0, 2.0);
        // Position and yaw used (velocities, accelerations, yaw rate ignored).
        let d = position_target(0b0000_1001_1111_1000, [10.0, 5.0, -3.0], [0.0; 3], 0.0);
        let sp = decode_position_target(&d, &frame(), here).expect("valid");
        assert_eq!(sp.xy, Some([265.0, 10.0]), "north is +y, east is +x");
        assert_eq!(sp.vertical, Vertical::Altitude(3.0));
        let yaw = sp.yaw.expect("a yaw");
        assert!(
            (yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "NED 0 (north) is ENU pi/2"
        );
        // Velocities only: north 1 m/s is ENU +y; down 0.5 m/s is a descent.
        let d = position_target(0b0000_1101_1100_0111, [0.0; 3], [1.0, 0.0, 0.5], 0.0);
        let sp = decode_position_target(&d, &frame(), here).expect("valid");
        assert_eq!((sp.xy, sp.here), (None, here));
        let v = sp.velocity_xy.expect("a velocity");
        assert!(v[0].abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12, "{v:?}");
        assert_eq!(sp.vertical, Vertical::Speed(-0.5));
        // A used NaN, another frame, or nothing used: no setpoint.
        let nan = position_target(0b0000_1101_1111_1000, [f32::NAN, 0.0, 0.0], [0.0; 3], 0.0);
        assert_eq!(decode_position_target(&nan, &frame(), here), None);
        let mut body = position_target(0b0000_1101_1111_1000, [1.0; 3], [0.0; 3], 0.0);
        body.coordinate_frame = MavFrame::MAV_FRAME_BODY_NED;
        assert_eq!(decode_position_target(&body, &frame(), here), None);
        let none = position_target(0b0000_1111_1111_1111, [1.0; 3], [1.0; 3], 0.0);
        assert_eq!(decode_position_target(&none, &frame(), here), None);
    }

    #[test]
    fn set_home_is_here_or_a_global_point_and_refuses_bad_ones() {
        let nan = f32::NAN;
        assert_eq!(
            decode_set_home(&[1.0, 0.0, 0.0, 0.0, nan, nan, nan], None, &frame()),
            Ok(None)
        );
        let geo = GeoOrigin::default();
        let (lat, lon, _) = geo.to_global([10.0, 0.0, 0.0]);
        let p = [
            0.0,
            0.0,
            0.0,
            0.0,
            lat as f32,
            lon as f32,
            (geo.alt_m + 2.0) as f32,
        ];
        let h = decode_set_home(&p, None, &frame())
            .unwrap()
            .expect("a point");
        assert!((h.x - 260.0).abs() < 2.0 && (h.y - 10.0).abs() < 2.0, "{h}");
        assert!((h.z - 2.0).abs() < 1e-3, "{h}");
        for bad in [
            [2.0, 0.0, 0.0, 0.0, lat as f32, lon as f32, 0.0],
            [nan, 0.0, 0.0, 0.0, lat as f32, lon as f32, 0.0],
            [0.0, 0.0, 0.0, 0.0, nan, lon as f32, 0.0],
            [0.0, 0.0, 0.0, 0.0, lat as f32, lon as f32, f32::INFINITY],
            [0.0, 0.0, 0.0, 0.0, 91.0, 8.0, 0.0],
        ] {
            assert_eq!(decode_set_home(&bad, None, &frame()), Err(()), "{bad:?}");
        }
    }

    #[test]
    fn reposition_refuses_a_non_finite_flags_param() {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let p = [f32::NAN, bad, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN];
            assert!(
                decode_reposition(&p, None, &frame()).is_none(),
                "param2 {bad}"
            );
        }
        let p = [f32::NAN, 1.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN];
        assert!(decode_reposition(&p, None, &frame()).is_some());
    }

    #[test]
    fn command_int_x_y_of_int32_max_are_unset() {
        let nan = f32::NAN;
        let unset = Some((
            i32::MAX,
            i32::MAX,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ));
        let r = decode_reposition(&[nan, 0.0, nan, nan, 0.0, 0.0, 15.0], unset, &frame())
            .expect("x, y unset: keeps the point");
        assert_eq!(r.xy, None);
        assert_eq!(r.altitude, Some(RepositionAltitude::AboveHome(15.0)));
        // Only one of them unset: half a coordinate, refused.
        let half = Some((473_977_420, i32::MAX, MavFrame::MAV_FRAME_GLOBAL_INT));
        assert!(decode_reposition(&[nan, 0.0, nan, nan, 0.0, 0.0, nan], half, &frame()).is_none());
    }

    #[test]
    fn reposition_decodes_global_coordinates_and_refuses_bad_ones() {
        let geo = GeoOrigin::default();
        let (lat, lon, _) = geo.to_global([20.0, 0.0, 0.0]);
        let p = [
            3.0,
            0.0,
            0.0,
            0.0,
            lat as f32,
            lon as f32,
            (geo.alt_m + 10.0) as f32,
        ];
        let r = decode_reposition(&p, None, &frame()).expect("valid");
        let [x, y] = r.xy.expect("a point");
        // f32 degrees: about a metre.
        assert!((x - 260.0).abs() < 2.0 && (y - 20.0).abs() < 2.0, "{x} {y}");
        assert!(matches!(r.altitude, Some(RepositionAltitude::Enu(z)) if (z - 10.0).abs() < 1e-3));
        assert_eq!(r.speed, Some(3.0));
        assert!((r.yaw.expect("a yaw") - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // COMMAND_INT: degrees * 1e7, a relative altitude, x = y = 0 keeps the point.
        let int = Some((
            (lat * 1e7).round() as i32,
            (lon * 1e7).round() as i32,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ));
        let r = decode_reposition(
            &[f32::NAN, 0.0, 0.0, f32::NAN, 0.0, 0.0, 4.0],
            int,
            &frame(),
        )
        .expect("valid");
        let [x, y] = r.xy.expect("a point");
        assert!(
            (x - 260.0).abs() < 0.02 && (y - 20.0).abs() < 0.02,
            "{x} {y}"
        );
        assert_eq!(r.altitude, Some(RepositionAltitude::AboveHome(4.0)));
        assert_eq!((r.speed, r.yaw), (None, None));
        let keep = Some((0, 0, MavFrame::MAV_FRAME_GLOBAL_INT));
        let nan = f32::NAN;
        let r =
            decode_reposition(&[nan, 0.0, nan, nan, nan, nan, nan], keep, &frame()).expect("valid");
        assert_eq!((r.xy, r.altitude), (None, None));
        // Refused: infinite, half a coordinate, out of range.
        for bad in [
            [nan, 0.0, 0.0, f32::INFINITY, nan, nan, nan],
            [nan, 0.0, 0.0, nan, 47.0, nan, nan],
            [nan, 0.0, 0.0, nan, 91.0, 8.0, nan],
            [nan, 0.0, 0.0, nan, 47.0, 181.0, nan],
            [nan, 0.0, 0.0, nan, nan, nan, f32::NEG_INFINITY],
        ] {
            assert_eq!(decode_reposition(&bad, None, &frame()), None, "{bad:?}");
        }
    }

    #[test]
    fn takeoff_altitude_is_amsl() {
        let amsl = GeoOrigin::default().alt_m as f32 + 6.0;
        let z = decode_takeoff_altitude(amsl, &frame()).expect("an altitude");
        assert!((z - 6.0).abs() < 1e-4, "{z}");
        assert_eq!(decode_takeoff_altitude(f32::NAN, &frame()), None);
    }
}
