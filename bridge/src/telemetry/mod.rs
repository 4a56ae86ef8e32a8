//! Telemetry, as PX4's mavlink module has it: the message streams of each link and their intervals
//! (SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL), the messages built from one [`Snapshot`] of the
//! vehicle (through [`NedState`], the one place ENU/FLU becomes NED/FRD), and STATUSTEXT
//! (chunking and flood control).

use gustpilot_sim::{AttitudeCommand, VehicleState};
use mavlink::dialects::common::*;
use nalgebra::{UnitQuaternion, Vector3};

use crate::link::LinkId;
use crate::link::codec::{LocalFrame, NedState};
use crate::link::setpoint::ManualInput;
use crate::mission::MissionManager;
use crate::mode::FlightMode;

mod statustext;

pub use statustext::StatusTexts;

/// ODOMETRY's message id: the lockstep end-of-step marker.
pub const ODOMETRY_ID: u32 = 331;

/// PX4's GCS-link defaults (Hz), plus WIND_COV.
pub const GCS_STREAMS: &[(u32, f64)] = &[
    (30, 15.0), // ATTITUDE
    (31, 10.0), // ATTITUDE_QUATERNION
    (33, 5.0),  // GLOBAL_POSITION_INT
    (24, 5.0),  // GPS_RAW_INT
    (32, 1.0),  // LOCAL_POSITION_NED
    (1, 1.0),   // SYS_STATUS
    (245, 1.0), // EXTENDED_SYS_STATE
    (74, 4.0),  // VFR_HUD
    (141, 1.0), // ALTITUDE
    (83, 2.0),  // ATTITUDE_TARGET
    (147, 0.5), // BATTERY_STATUS
    (242, 0.5), // HOME_POSITION
    (231, 1.0), // WIND_COV
    (42, 1.0),  // MISSION_CURRENT
    (65, 5.0),  // RC_CHANNELS
    (36, 1.0),  // SERVO_OUTPUT_RAW
];

/// PX4's onboard-link defaults (Hz), plus what MAVSDK's health checks read.
pub const OFFBOARD_STREAMS: &[(u32, f64)] = &[
    (105, 50.0), // HIGHRES_IMU
    (30, 100.0), // ATTITUDE
    (31, 50.0),  // ATTITUDE_QUATERNION
    (32, 30.0),  // LOCAL_POSITION_NED
    (331, 30.0), // ODOMETRY
    (33, 50.0),  // GLOBAL_POSITION_INT
    (111, 10.0), // TIMESYNC
    (1, 5.0),    // SYS_STATUS
    (245, 5.0),  // EXTENDED_SYS_STATE
    (2, 1.0),    // SYSTEM_TIME
    (24, 5.0),   // GPS_RAW_INT
    (242, 0.5),  // HOME_POSITION
    (147, 0.5),  // BATTERY_STATUS
    (231, 5.0),  // WIND_COV
    (83, 10.0),  // ATTITUDE_TARGET
    (74, 4.0),   // VFR_HUD
    (42, 1.0),   // MISSION_CURRENT
];

#[derive(Debug, Clone)]
struct Stream {
    id: u32,
    default_interval_s: f64,
    interval_s: f64,
    next_s: f64,
}

fn streams(defaults: &[(u32, f64)]) -> Vec<Stream> {
    defaults
        .iter()
        .map(|&(id, hz)| Stream {
            id,
            default_interval_s: 1.0 / hz,
            interval_s: 1.0 / hz,
            next_s: 0.0,
        })
        .collect()
}

/// What the messages are built from: the vehicle at one instant.
pub struct Snapshot<'a> {
    /// The state in MAVLink's frames.
    pub ned: NedState,
    /// The simulator's state.
    pub state: &'a VehicleState,
    /// The local frame.
    pub frame: &'a LocalFrame,
    /// Home, ENU.
    pub home_enu: Vector3<f64>,
    /// The flight mode.
    pub mode: FlightMode,
    /// Armed.
    pub armed: bool,
    /// A failsafe fired.
    pub failsafe: bool,
    /// A crash or flight termination happened.
    pub crashed: bool,
    /// The pre-arm checks of the current mode pass (arming would be accepted).
    pub prearm_ok: bool,
    /// A geofence is loaded.
    pub geofence_present: bool,
    /// The vehicle is outside the geofence.
    pub geofence_breached: bool,
    /// EXTENDED_SYS_STATE's landed state.
    pub landed_state: MavLandedState,
    /// The mission (MISSION_CURRENT).
    pub mission: &'a MissionManager,
    /// The last low-level command.
    pub last_cmd: &'a AttitudeCommand,
    /// The maximum collective thrust, N.
    pub max_thrust_n: f64,
    /// The enabled batteries (BATTERY_STATUS each; SYS_STATUS from the first).
    pub batteries: Vec<crate::battery::Report>,
    /// Sim time since boot, s.
    pub time_s: f64,
    /// The live manual input (MANUAL_CONTROL or RC override), if any (RC_CHANNELS).
    pub manual: Option<ManualInput>,
    /// The rotors' top speed, rad/s (SERVO_OUTPUT_RAW's full scale).
    pub max_rotor_rad_s: f64,
}

/// The streams of both links and what SYSTEM_TIME counts from.
#[derive(Debug, Clone)]
pub struct Telemetry {
    streams: [Vec<Stream>; 2],
    /// Unix time at boot, us: SYSTEM_TIME's Unix time runs on sim time from here (as PX4 lockstep SITL).
    unix_boot_us: u64,
}

impl Default for Telemetry {
    fn default() -> Self {
        Self::new()
    }
}

impl Telemetry {
    /// PX4's default streams on both links.
    pub fn new() -> Self {
        Self {
            streams: [streams(GCS_STREAMS), streams(OFFBOARD_STREAMS)],
            unix_boot_us: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros() as u64),
        }
    }

    /// The streams due at sim time `t` (GCS link first, each in its table's order), each at most
    /// once; their next times move on.
    pub fn due(&mut self, t: f64) -> Vec<(LinkId, u32)> {
        let mut due = Vec::new();
        for link in [LinkId::Gcs, LinkId::Offboard] {
            for s in self.streams[link as usize].iter_mut() {
                if s.interval_s.is_finite() && t + 1e-9 >= s.next_s {
                    due.push((link, s.id));
                    s.next_s = if s.next_s + s.interval_s > t {
                        s.next_s + s.interval_s
                    } else {
                        t + s.interval_s
                    };
                }
            }
        }
        due
    }

    /// SET_MESSAGE_INTERVAL on `link`: param1 the message id, param2 the interval in us (negative:
    /// stop, 0: the default). `known`: whether the vehicle has the message (one that is not a
    /// stream of the link is added). NaN or infinite values: DENIED.
    pub fn set_interval(
        &mut self,
        link: LinkId,
        param1: f32,
        param2: f32,
        known: bool,
    ) -> MavResult {
        if !(param1.is_finite() && param1 >= 0.0 && param1.fract() == 0.0 && param2.is_finite()) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let id = param1 as u32;
        let interval_us = param2;
        let link_streams = &mut self.streams[link as usize];
        let Some(stream) = link_streams.iter_mut().find(|s| s.id == id) else {
            return if known {
                // Known but not a stream of this link: add it.
                if interval_us > 0.0 {
                    link_streams.push(Stream {
                        id,
                        default_interval_s: f64::INFINITY,
                        interval_s: f64::from(interval_us) * 1e-6,
                        next_s: 0.0,
                    });
                }
                MavResult::MAV_RESULT_ACCEPTED
            } else {
                MavResult::MAV_RESULT_UNSUPPORTED
            };
        };
        stream.interval_s = if interval_us < 0.0 {
            f64::INFINITY
        } else if interval_us == 0.0 {
            stream.default_interval_s
        } else {
            f64::from(interval_us) * 1e-6
        };
        stream.next_s = 0.0;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// GET_MESSAGE_INTERVAL's answer on `link`: the interval in us, -1 for a stopped stream or a
    /// message sent only on request (`known`: the vehicle has it), 0 for a message it does not have.
    pub fn interval_us(&self, link: LinkId, id: u32, known: bool) -> i32 {
        if id == 0 {
            return 1_000_000; // HEARTBEAT, on wall time
        }
        match self.streams[link as usize].iter().find(|s| s.id == id) {
            Some(s) if s.interval_s.is_finite() => {
                (s.interval_s * 1e6).round().min(f64::from(i32::MAX)) as i32
            }
            Some(_) => -1,
            None if known => -1,
            None => 0,
        }
    }

    /// Every message with id `id`: BATTERY_STATUS once per battery (PX4's stream sends each
    /// instance), anything else as [`Telemetry::message`].
    pub fn messages(&self, id: u32, v: &Snapshot<'_>) -> Vec<MavMessage> {
        if id == 147 {
            return v
                .batteries
                .iter()
                .map(|b| MavMessage::BATTERY_STATUS(b.status.clone()))
                .collect();
        }
        self.message(id, v).into_iter().collect()
    }

    /// The message with MAVLink id `id`, built from `v`, if the vehicle produces it.
    pub fn message(&self, id: u32, v: &Snapshot<'_>) -> Option<MavMessage> {
        let n = &v.ned;
        let home_alt = v.frame.global(&v.home_enu).2;
        Some(match id {
            0 => heartbeat(v.mode, v.armed, v.failsafe, v.crashed),
            1 => sys_status(v),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.unix_boot_us + n.time_usec,
                time_boot_ms: n.time_boot_ms,
            }),
            24 => n.gps_raw_int(),
            30 => n.attitude(),
            31 => n.attitude_quaternion(),
            32 => n.local_position_ned(),
            33 => n.global_position_int(home_alt),
            36 => servo_output_raw(v),
            42 => v.mission.mission_current_msg(),
            65 => rc_channels(v),
            74 => n.vfr_hud(v.last_cmd.thrust_n / v.max_thrust_n),
            83 => attitude_target(v),
            105 => n.highres_imu(),
            115 => n.hil_state_quaternion(),
            111 => MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: (v.time_s * 1e9) as i64,
                target_system: 0,
                target_component: 0,
            }),
            141 => n.altitude(home_alt),
            147 => MavMessage::BATTERY_STATUS(v.batteries.first()?.status.clone()),
            148 => autopilot_version(),
            231 => n.wind_cov(),
            242 => home_position(v.frame, &v.home_enu, v.time_s),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: v.landed_state,
            }),
            ODOMETRY_ID => n.odometry(),
            _ => return None,
        })
    }
}

/// RC_CHANNELS: the live manual input as PX4's default channel map (1 roll, 2 pitch, 3 throttle,
/// 4 yaw; 1000..2000 us), 4 channels; without input no channels (UINT16_MAX) and RSSI 0.
fn rc_channels(v: &Snapshot<'_>) -> MavMessage {
    let none = u16::MAX;
    let pwm = |x: f64| (1500.0 + 500.0 * x.clamp(-1.0, 1.0)).round() as u16;
    let (ch, count, rssi) = match v.manual {
        Some(m) => (
            [
                pwm(m.roll),
                pwm(m.pitch),
                pwm(2.0 * m.throttle - 1.0),
                pwm(m.yaw),
            ],
            4,
            255,
        ),
        None => ([none; 4], 0, 0),
    };
    MavMessage::RC_CHANNELS(RC_CHANNELS_DATA {
        time_boot_ms: (v.time_s * 1000.0) as u32,
        chan1_raw: ch[0],
        chan2_raw: ch[1],
        chan3_raw: ch[2],
        chan4_raw: ch[3],
        chan5_raw: none,
        chan6_raw: none,
        chan7_raw: none,
        chan8_raw: none,
        chan9_raw: none,
        chan10_raw: none,
        chan11_raw: none,
        chan12_raw: none,
        chan13_raw: none,
        chan14_raw: none,
        chan15_raw: none,
        chan16_raw: none,
        chan17_raw: none,
        chan18_raw: none,
        chancount: count,
        rssi,
    })
}

/// SERVO_OUTPUT_RAW (port 0): each rotor's commanded speed as a PWM, 1000 us stopped to 2000 us at
/// full speed, 900 us disarmed (PX4's PWM_MAIN_DISARM); unused outputs 0.
fn servo_output_raw(v: &Snapshot<'_>) -> MavMessage {
    let mut out = [0u16; 8];
    for (i, o) in out.iter_mut().enumerate().take(v.state.n_rotors.min(8)) {
        *o = if v.armed {
            let frac = v.state.rotor_command_rad_s[i] / v.max_rotor_rad_s.max(1e-9);
            (1000.0 + 1000.0 * frac.clamp(0.0, 1.0)).round() as u16
        } else {
            900
        };
    }
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        time_usec: (v.time_s * 1e6) as u32,
        servo1_raw: out[0],
        servo2_raw: out[1],
        servo3_raw: out[2],
        servo4_raw: out[3],
        servo5_raw: out[4],
        servo6_raw: out[5],
        servo7_raw: out[6],
        servo8_raw: out[7],
        port: 0,
        ..Default::default()
    })
}

/// HEARTBEAT as PX4 sends it.
pub fn heartbeat(mode: FlightMode, armed: bool, failsafe: bool, crashed: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    base |= match mode {
        FlightMode::Offboard => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        FlightMode::Position => {
            MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        FlightMode::Altitude | FlightMode::Stabilized => {
            MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        }
        FlightMode::Manual => MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
        _ => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        }
    };
    let system_status = if failsafe || crashed {
        MavState::MAV_STATE_CRITICAL
    } else if armed {
        MavState::MAV_STATE_ACTIVE
    } else {
        MavState::MAV_STATE_STANDBY
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status,
        mavlink_version: 3,
    })
}

/// HOME_POSITION for home at `home_enu`.
pub fn home_position(frame: &LocalFrame, home_enu: &Vector3<f64>, time_s: f64) -> MavMessage {
    let (lat, lon, alt) = frame.global(home_enu);
    let h = frame.position_ned(home_enu);
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: (lat * 1e7).round() as i32,
        longitude: (lon * 1e7).round() as i32,
        altitude: (alt * 1e3).round() as i32,
        x: h.x as f32,
        y: h.y as f32,
        z: h.z as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
        time_usec: (time_s * 1e6) as u64,
    })
}

fn attitude_target(v: &Snapshot<'_>) -> MavMessage {
    let c = v.last_cmd;
    let q_enu = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v.state.euler_rpy()[2])
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), c.roll_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), c.pitch_rad);
    let q = gustpilot_sim::frames::attitude_enu_flu_to_ned_frd(&q_enu);
    let qc = q.quaternion();
    MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
        time_boot_ms: v.ned.time_boot_ms,
        q: [qc.w as f32, qc.i as f32, qc.j as f32, qc.k as f32],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: -c.yaw_rate_rad_s as f32,
        thrust: (c.thrust_n / v.max_thrust_n) as f32,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(0x03),
    })
}

fn sys_status(v: &Snapshot<'_>) -> MavMessage {
    use MavSysStatusSensor as S;
    let present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S::MAV_SYS_STATUS_AHRS
        | S::MAV_SYS_STATUS_SENSOR_BATTERY
        | S::MAV_SYS_STATUS_PREARM_CHECK;
    // MAVProxy announces a "fence breach" whenever the GEOFENCE health bit is clear, so without a
    // fence it is reported healthy (not present); with one, present and enabled, and healthy
    // while the vehicle is inside.
    let mut health = present | S::MAV_SYS_STATUS_GEOFENCE;
    let mut present = present;
    if v.geofence_present {
        present |= S::MAV_SYS_STATUS_GEOFENCE;
    }
    if v.geofence_breached {
        health.remove(S::MAV_SYS_STATUS_GEOFENCE);
    }
    // PX4: the health bit is set when the current mode's arming checks pass (MAVSDK's
    // `health.is_armable`).
    if !v.prearm_ok {
        health.remove(S::MAV_SYS_STATUS_PREARM_CHECK);
    }
    let (voltage_battery, battery_remaining) = match v.batteries.first() {
        Some(b) => (b.voltage_mv, b.status.battery_remaining),
        None => (u16::MAX, -1),
    };
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        load: 250,
        voltage_battery,
        current_battery: -1,
        drop_rate_comm: 0,
        errors_comm: 0,
        errors_count1: 0,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining,
        onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
    })
}

/// AUTOPILOT_VERSION as PX4 1.15 describes itself.
pub fn autopilot_version() -> MavMessage {
    use MavProtocolCapability as C;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | C::MAV_PROTOCOL_CAPABILITY_FTP,
        uid: 0x6775_7374_7069_6c74, // "gustpilt"
        flight_sw_version: (1 << 24) | (15 << 16) | 255,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use MavResult::*;

    fn due_on(t: &mut Telemetry, link: LinkId, now: f64) -> Vec<u32> {
        t.due(now)
            .into_iter()
            .filter(|(l, _)| *l == link)
            .map(|(_, id)| id)
            .collect()
    }

    #[test]
    fn every_default_stream_is_due_at_start_and_then_at_its_rate() {
        let mut t = Telemetry::new();
        assert_eq!(due_on(&mut t, LinkId::Gcs, 0.0).len(), GCS_STREAMS.len());
        // 0.05 s later on the offboard link: only the streams faster than 20 Hz (ATTITUDE 100,
        // ATTITUDE_QUATERNION / GLOBAL_POSITION_INT / HIGHRES_IMU 50, ODOMETRY / LOCAL_POSITION 30).
        let mut t = Telemetry::new();
        t.due(0.0);
        let mut ids = due_on(&mut t, LinkId::Offboard, 0.05);
        ids.sort_unstable();
        assert_eq!(ids, vec![30, 31, 32, 33, 105, ODOMETRY_ID]);
        // Each at most once however late the call.
        let mut t = Telemetry::new();
        t.due(0.0);
        let late = t.due(100.0);
        assert_eq!(late.len(), GCS_STREAMS.len() + OFFBOARD_STREAMS.len());
    }

    #[test]
    fn set_message_interval_stops_changes_and_restores_a_stream() {
        let mut t = Telemetry::new();
        // Stop ATTITUDE on the GCS link: -1 (stopped), and not due any more.
        assert_eq!(
            t.set_interval(LinkId::Gcs, 30.0, -1.0, true),
            MAV_RESULT_ACCEPTED
        );
        assert_eq!(t.interval_us(LinkId::Gcs, 30, true), -1);
        assert!(!due_on(&mut t, LinkId::Gcs, 0.0).contains(&30));
        // The offboard link keeps its own.
        assert_eq!(t.interval_us(LinkId::Offboard, 30, true), 10_000);
        // 0 restores PX4's default (15 Hz).
        assert_eq!(
            t.set_interval(LinkId::Gcs, 30.0, 0.0, true),
            MAV_RESULT_ACCEPTED
        );
        assert_eq!(t.interval_us(LinkId::Gcs, 30, true), 66_667);
        // A new interval.
        assert_eq!(
            t.set_interval(LinkId::Gcs, 30.0, 200_000.0, true),
            MAV_RESULT_ACCEPTED
        );
        assert_eq!(t.interval_us(LinkId::Gcs, 30, true), 200_000);
    }

    #[test]
    fn set_message_interval_adds_known_messages_and_refuses_the_rest() {
        let mut t = Telemetry::new();
        // ODOMETRY is no GCS stream: on request only (-1) until an interval adds it.
        assert_eq!(t.interval_us(LinkId::Gcs, ODOMETRY_ID, true), -1);
        assert_eq!(
            t.set_interval(LinkId::Gcs, ODOMETRY_ID as f32, 100_000.0, true),
            MAV_RESULT_ACCEPTED
        );
        assert_eq!(t.interval_us(LinkId::Gcs, ODOMETRY_ID, true), 100_000);
        assert!(due_on(&mut t, LinkId::Gcs, 0.0).contains(&ODOMETRY_ID));
        // A message the vehicle does not have.
        assert_eq!(
            t.set_interval(LinkId::Gcs, 9999.0, 1e5, false),
            MAV_RESULT_UNSUPPORTED
        );
        assert_eq!(t.interval_us(LinkId::Gcs, 9999, false), 0);
        // NaN, infinite, negative or fractional ids and intervals change nothing.
        for (id, us) in [
            (f32::NAN, 1e5),
            (30.0, f32::INFINITY),
            (-1.0, 1e5),
            (30.5, 1e5),
        ] {
            assert_eq!(t.set_interval(LinkId::Gcs, id, us, true), MAV_RESULT_DENIED);
        }
        assert_eq!(t.interval_us(LinkId::Gcs, 30, true), 66_667);
        // HEARTBEAT: 1 Hz on wall time.
        assert_eq!(t.interval_us(LinkId::Offboard, 0, true), 1_000_000);
    }

    #[test]
    fn heartbeat_reports_mode_arming_and_failsafe() {
        let MavMessage::HEARTBEAT(h) = heartbeat(FlightMode::Offboard, true, false, false) else {
            panic!("not a heartbeat");
        };
        assert_eq!(h.custom_mode, 0x60000);
        assert!(
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
        let MavMessage::HEARTBEAT(h) = heartbeat(FlightMode::Hold, false, true, false) else {
            panic!("not a heartbeat");
        };
        assert!(
            !h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert!(
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED)
        );
        assert_eq!(h.system_status, MavState::MAV_STATE_CRITICAL);
    }

    #[test]
    fn a_repeated_statustext_is_dropped_within_a_second() {
        let mut texts = StatusTexts::default();
        let mut out = Vec::new();
        texts.say(MavSeverity::MAV_SEVERITY_INFO, "Mode: Hold", &mut out);
        texts.say(MavSeverity::MAV_SEVERITY_INFO, "Mode: Hold", &mut out);
        texts.limit(0.0, &mut out, 0);
        assert_eq!(out.len(), 1);
        assert_eq!(texts.dropped(), 1);
        texts.say(MavSeverity::MAV_SEVERITY_INFO, "Mode: Hold", &mut out);
        texts.limit(1.5, &mut out, 1);
        assert_eq!(out.len(), 2, "again after a second");
    }
}
