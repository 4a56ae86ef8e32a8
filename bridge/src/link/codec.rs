//! The MAVLink codec: frames in and out of UDP datagrams, and the one place where simulator values
//! (ENU world, FLU body, SI units) become MAVLink fields (NED world, FRD body, MAVLink's scaled units)
//! and back: [`NedState`] for what the vehicle sends, [`LocalFrame`] for positions, and the setpoints
//! ([`super::setpoint`], re-exported here) for what it receives.

use gustpilot_sim::VehicleState;
use gustpilot_sim::frames::{
    attitude_enu_flu_to_ned_frd, attitude_ned_frd_to_enu_flu, enu_to_ned, euler_rpy, flu_to_frd,
};
use mavlink::dialects::common::*;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub use super::setpoint::{
    AttitudeSetpoint, ManualInput, decode_attitude_target, decode_manual_control,
    decode_rc_override, manual_attitude_setpoint, yaw_ned_to_enu,
};
use crate::geo::GeoOrigin;

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const SIGNED: u8 = 0x01;

/// What one received frame turned into. (Messages are stored inline: they are handled at once,
/// never stored in bulk.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A message of the common dialect.
    Message(MavHeader, MavMessage),
    /// A COMMAND_LONG or COMMAND_INT whose command id the dialect does not know: it still deserves a
    /// COMMAND_ACK (UNSUPPORTED).
    UnknownCommand {
        /// Sender.
        header: MavHeader,
        /// Raw command id.
        command: u16,
        /// Addressed system.
        target_system: u8,
        /// Addressed component.
        target_component: u8,
    },
}

/// Counters of what a datagram held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParseStats {
    /// Frames decoded.
    pub ok: u32,
    /// Frames with a bad checksum.
    pub bad_crc: u32,
    /// Frames with a message id outside the dialect, or a payload that did not decode.
    pub undecodable: u32,
    /// Bytes skipped while looking for a frame start, or in truncated frames.
    pub junk_bytes: u32,
}

/// Decodes every MAVLink frame (v1 or v2) in a datagram, skipping junk, bad checksums and unknown ids.
/// Never panics, whatever the bytes.
pub fn parse_datagram(buf: &[u8], out: &mut Vec<Incoming>) -> ParseStats {
    parse_datagram_spans(buf, out, None)
}

/// [`parse_datagram`], also recording in `spans` where each frame that went to `out` lies in `buf`:
/// complete frames with a good checksum, for the telemetry log.
pub fn parse_datagram_spans(
    buf: &[u8],
    out: &mut Vec<Incoming>,
    mut spans: Option<&mut Vec<std::ops::Range<usize>>>,
) -> ParseStats {
    let mut stats = ParseStats::default();
    let mut i = 0;
    while i < buf.len() {
        let stx = buf[i];
        if stx != STX_V1 && stx != STX_V2 {
            stats.junk_bytes += 1;
            i += 1;
            continue;
        }
        match parse_frame(&buf[i..], &mut stats) {
            FrameResult::Frame(len, incoming) => {
                if let Some(m) = incoming {
                    out.push(m);
                    if let Some(spans) = spans.as_deref_mut() {
                        spans.push(i..i + len);
                    }
                }
                i += len;
            }
            FrameResult::Truncated => {
                stats.junk_bytes += (buf.len() - i) as u32;
                break;
            }
            FrameResult::BadCrc => {
                stats.bad_crc += 1;
                i += 1;
            }
        }
    }
    stats
}

#[allow(clippy::large_enum_variant)]
enum FrameResult {
    /// Length consumed and the decoded message, if it decoded.
    Frame(usize, Option<Incoming>),
    Truncated,
    BadCrc,
}

fn parse_frame(b: &[u8], stats: &mut ParseStats) -> FrameResult {
    let v2 = b[0] == STX_V2;
    let header_len = if v2 { 10 } else { 6 };
    if b.len() < header_len {
        return FrameResult::Truncated;
    }
    let payload_len = b[1] as usize;
    let (seq, sys, comp, msgid, sig_len) = if v2 {
        let sig = if b[2] & SIGNED != 0 { 13 } else { 0 };
        let id = b[7] as u32 | (b[8] as u32) << 8 | (b[9] as u32) << 16;
        (b[4], b[5], b[6], id, sig)
    } else {
        (b[2], b[3], b[4], b[5] as u32, 0)
    };
    let total = header_len + payload_len + 2 + sig_len;
    if b.len() < total {
        return FrameResult::Truncated;
    }
    let payload = &b[header_len..header_len + payload_len];
    let crc_lo = b[header_len + payload_len];
    let crc_hi = b[header_len + payload_len + 1];
    let crc = u16::from_le_bytes([crc_lo, crc_hi]);
    let extra = MavMessage::extra_crc(msgid);
    if MavMessage::default_message_from_id(msgid).is_none() {
        // Unknown to the dialect: its CRC cannot be checked; skip the whole frame.
        stats.undecodable += 1;
        return FrameResult::Frame(total, None);
    }
    if mavlink::calculate_crc(&b[1..header_len + payload_len], extra) != crc {
        return FrameResult::BadCrc;
    }
    let header = MavHeader {
        system_id: u32::from(sys),
        component_id: comp,
        sequence: seq,
    };
    let version = if v2 {
        MavlinkVersion::V2
    } else {
        MavlinkVersion::V1
    };
    match MavMessage::parse(version, msgid, payload) {
        Ok(msg) => {
            stats.ok += 1;
            FrameResult::Frame(total, Some(Incoming::Message(header, msg)))
        }
        Err(_) => {
            stats.undecodable += 1;
            FrameResult::Frame(total, unknown_command(header, msgid, payload))
        }
    }
}

/// COMMAND_LONG (76) and COMMAND_INT (75) with an unknown command id: read the id from the payload.
fn unknown_command(header: MavHeader, msgid: u32, payload: &[u8]) -> Option<Incoming> {
    if msgid != 75 && msgid != 76 {
        return None;
    }
    // Both carry command (u16) at byte 28, target system at 30, target component at 31; MAVLink 2 trims
    // trailing zero bytes, so pad.
    let mut p = [0u8; 32];
    let n = payload.len().min(32);
    p[..n].copy_from_slice(&payload[..n]);
    Some(Incoming::UnknownCommand {
        header,
        command: u16::from_le_bytes([p[28], p[29]]),
        target_system: p[30],
        target_component: p[31],
    })
}

/// The message id of a complete frame (MAVLink 1 or 2).
pub fn frame_message_id(frame: &[u8]) -> u32 {
    match frame {
        [STX_V2, _, _, _, _, _, _, a, b, c, ..] => {
            u32::from(*a) | u32::from(*b) << 8 | u32::from(*c) << 16
        }
        [STX_V1, _, _, _, _, id, ..] => u32::from(*id),
        _ => u32::MAX,
    }
}

/// Serialises `msg` as a MAVLink 2 frame, appended to `out`.
pub fn encode(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    out.extend_from_slice(raw.raw_bytes());
}

/// A COMMAND_ACK (UNSUPPORTED) for a command id the dialect does not know, as raw MAVLink 2 bytes
/// appended to `out`.
pub fn encode_unsupported_ack(header: MavHeader, command: u16, to: &MavHeader, out: &mut Vec<u8>) {
    // COMMAND_ACK (77): command u16, result u8, progress u8, result_param2 i32, target system, component.
    let mut payload = [0u8; 10];
    payload[0..2].copy_from_slice(&command.to_le_bytes());
    payload[2] = MavResult::MAV_RESULT_UNSUPPORTED as u8;
    payload[8] = to.system_id as u8;
    payload[9] = to.component_id;
    let mut len = payload.len();
    while len > 1 && payload[len - 1] == 0 {
        len -= 1; // MAVLink 2 trims trailing zeros
    }
    let start = out.len();
    out.extend_from_slice(&[
        STX_V2,
        len as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        77,
        0,
        0,
    ]);
    out.extend_from_slice(&payload[..len]);
    let crc = mavlink::calculate_crc(&out[start + 1..], MavMessage::extra_crc(77));
    out.extend_from_slice(&crc.to_le_bytes());
}

/// A STATUSTEXT (text cut to 50 bytes).
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut bytes = [0u8; 50];
    let t = text.as_bytes();
    let n = t.len().min(50);
    bytes[..n].copy_from_slice(&t[..n]);
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: bytes.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// A text as STATUSTEXT chunks (MAVLink 2): one message with id 0 when it fits in 50 bytes, else
/// chunks of 50 bytes (cut at character boundaries) with `id` and chunk_seq 0, 1, ...; the last chunk
/// holds a NUL (an empty chunk follows a text that fills its last one exactly), as the spec asks.
pub fn statustext_chunks(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    if text.len() <= 50 {
        return vec![statustext(severity, text)];
    }
    let mut chunks = Vec::new();
    let mut rest = text;
    let mut seq = 0u8;
    loop {
        let mut end = rest.len().min(50);
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        let (head, tail) = rest.split_at(end);
        let mut bytes = [0u8; 50];
        bytes[..head.len()].copy_from_slice(head.as_bytes());
        chunks.push(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: bytes.into(),
            id,
            chunk_seq: seq,
        }));
        if head.len() < 50 || seq == u8::MAX {
            break;
        }
        rest = tail;
        seq += 1;
    }
    chunks
}

/// Where the local NED frame sits in the simulator's ENU world, and its geodetic origin.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    /// The local origin in sim ENU coordinates, m.
    pub origin_enu: Vector3<f64>,
    /// The geodetic coordinates of the local origin.
    pub geo: GeoOrigin,
}

impl LocalFrame {
    /// Sim ENU position to local NED, m.
    pub fn position_ned(&self, p_enu: &Vector3<f64>) -> Vector3<f64> {
        enu_to_ned(&(p_enu - self.origin_enu))
    }

    /// Local NED position to sim ENU, m.
    pub fn position_enu(&self, p_ned: &Vector3<f64>) -> Vector3<f64> {
        enu_to_ned(p_ned) + self.origin_enu
    }

    /// The sim ENU x, y of a latitude and longitude (deg), on the local origin's tangent plane.
    pub fn enu_xy_of_global(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        let ned = self.geo.to_local_ned(lat_deg, lon_deg, self.geo.alt_m);
        let enu = self.position_enu(&Vector3::new(ned[0], ned[1], 0.0));
        [enu.x, enu.y]
    }

    /// The sim ENU z of an altitude AMSL, m.
    pub fn enu_z_of_amsl(&self, alt_amsl_m: f64) -> f64 {
        self.origin_enu.z + alt_amsl_m - self.geo.alt_m
    }

    /// The local frame as a client sees it through HOME_POSITION, and home in it: the local origin at
    /// ENU (0, 0, 0), its geodetic coordinates recovered from home's (latitude, longitude,
    /// altitude) and home's local position (x, y, z NED). With [`crate::mission::item_local_position`]
    /// a client converts the mission items it downloaded the way the vehicle flies them.
    pub fn from_home_position(h: &HOME_POSITION_DATA) -> (Self, Vector3<f64>) {
        let home_geo = GeoOrigin {
            lat_deg: f64::from(h.latitude) * 1e-7,
            lon_deg: f64::from(h.longitude) * 1e-7,
            alt_m: f64::from(h.altitude) * 1e-3,
        };
        let home_ned = Vector3::new(f64::from(h.x), f64::from(h.y), f64::from(h.z));
        let (lat_deg, lon_deg, alt_m) = home_geo.to_global([-home_ned.x, -home_ned.y, -home_ned.z]);
        let frame = Self {
            origin_enu: Vector3::zeros(),
            geo: GeoOrigin {
                lat_deg,
                lon_deg,
                alt_m,
            },
        };
        let home_enu = frame.position_enu(&home_ned);
        (frame, home_enu)
    }

    /// Latitude, longitude (deg) and altitude AMSL (m) of a sim ENU position.
    pub fn global(&self, p_enu: &Vector3<f64>) -> (f64, f64, f64) {
        let n = self.position_ned(p_enu);
        self.geo.to_global([n.x, n.y, n.z])
    }
}

/// The vehicle state converted to MAVLink's frames, once per telemetry send.
#[derive(Debug, Clone, Copy)]
pub struct NedState {
    /// Milliseconds since boot (sim time).
    pub time_boot_ms: u32,
    /// Microseconds since boot (sim time).
    pub time_usec: u64,
    /// Position, local NED, m.
    pub pos: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub vel: Vector3<f64>,
    /// Attitude FRD -> NED.
    pub q: UnitQuaternion<f64>,
    /// Roll, pitch, yaw (NED/FRD), rad.
    pub rpy: [f64; 3],
    /// Body rates, FRD, rad/s.
    pub rates: Vector3<f64>,
    /// Specific force (accelerometer), FRD, m/s^2.
    pub accel_frd: Vector3<f64>,
    /// Wind velocity, NED, m/s.
    pub wind: Vector3<f64>,
    /// Latitude, longitude (deg), altitude AMSL (m).
    pub global: (f64, f64, f64),
}

impl NedState {
    /// Converts `s` (with its world acceleration `accel_enu`, m/s^2, and gravity) at sim time `t_s`.
    pub fn new(
        s: &VehicleState,
        frame: &LocalFrame,
        accel_enu: &Vector3<f64>,
        gravity: f64,
        t_s: f64,
    ) -> Self {
        let q = attitude_enu_flu_to_ned_frd(&s.attitude);
        // The accelerometer measures acceleration minus gravity, in body axes.
        let specific_enu = accel_enu + Vector3::new(0.0, 0.0, gravity);
        let specific_flu = s.attitude.inverse() * specific_enu;
        NedState {
            time_boot_ms: (t_s * 1e3).round() as u32,
            time_usec: (t_s * 1e6).round() as u64,
            pos: frame.position_ned(&s.position_enu),
            vel: enu_to_ned(&s.velocity_enu),
            q,
            rpy: euler_rpy(&q),
            rates: flu_to_frd(&s.omega_flu),
            accel_frd: flu_to_frd(&specific_flu),
            wind: enu_to_ned(&s.wind_velocity_enu),
            global: frame.global(&s.position_enu),
        }
    }

    fn q_wxyz(&self) -> [f32; 4] {
        let c = self.q.quaternion();
        [c.w as f32, c.i as f32, c.j as f32, c.k as f32]
    }

    /// Heading in [0, 360) degrees.
    pub fn heading_deg(&self) -> f64 {
        self.rpy[2].to_degrees().rem_euclid(360.0)
    }

    /// ATTITUDE.
    pub fn attitude(&self) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: self.time_boot_ms,
            roll: self.rpy[0] as f32,
            pitch: self.rpy[1] as f32,
            yaw: self.rpy[2] as f32,
            rollspeed: self.rates.x as f32,
            pitchspeed: self.rates.y as f32,
            yawspeed: self.rates.z as f32,
        })
    }

    /// ATTITUDE_QUATERNION.
    pub fn attitude_quaternion(&self) -> MavMessage {
        let q = self.q_wxyz();
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: self.time_boot_ms,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            rollspeed: self.rates.x as f32,
            pitchspeed: self.rates.y as f32,
            yawspeed: self.rates.z as f32,
            repr_offset_q: [0.0; 4],
        })
    }

    /// LOCAL_POSITION_NED.
    pub fn local_position_ned(&self) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: self.time_boot_ms,
            x: self.pos.x as f32,
            y: self.pos.y as f32,
            z: self.pos.z as f32,
            vx: self.vel.x as f32,
            vy: self.vel.y as f32,
            vz: self.vel.z as f32,
        })
    }

    /// ODOMETRY (pose in local NED, velocity in NED as PX4 sends it, rates FRD).
    pub fn odometry(&self) -> MavMessage {
        let mut cov = [f32::NAN; 21];
        cov[0] = 1e-4;
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: self.time_usec,
            x: self.pos.x as f32,
            y: self.pos.y as f32,
            z: self.pos.z as f32,
            q: self.q_wxyz(),
            vx: self.vel.x as f32,
            vy: self.vel.y as f32,
            vz: self.vel.z as f32,
            rollspeed: self.rates.x as f32,
            pitchspeed: self.rates.y as f32,
            yawspeed: self.rates.z as f32,
            pose_covariance: cov,
            velocity_covariance: cov,
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            reset_counter: 0,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
            quality: 100,
        })
    }

    /// HIGHRES_IMU (ideal sensors; standard atmosphere pressure at the altitude).
    pub fn highres_imu(&self) -> MavMessage {
        let alt = self.global.2;
        let pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt).powf(5.25588);
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: self.time_usec,
            xacc: self.accel_frd.x as f32,
            yacc: self.accel_frd.y as f32,
            zacc: self.accel_frd.z as f32,
            xgyro: self.rates.x as f32,
            ygyro: self.rates.y as f32,
            zgyro: self.rates.z as f32,
            xmag: 0.21,
            ymag: 0.0,
            zmag: 0.42,
            abs_pressure: pressure_hpa as f32,
            diff_pressure: 0.0,
            pressure_alt: alt as f32,
            temperature: 15.0,
            fields_updated: HighresImuUpdatedFlags::all(),
            id: 0,
        })
    }

    /// GLOBAL_POSITION_INT; `home_alt_m` is the AMSL altitude of home.
    pub fn global_position_int(&self, home_alt_m: f64) -> MavMessage {
        let (lat, lon, alt) = self.global;
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: self.time_boot_ms,
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: (alt * 1e3).round() as i32,
            relative_alt: ((alt - home_alt_m) * 1e3).round() as i32,
            vx: (self.vel.x * 100.0).round() as i16,
            vy: (self.vel.y * 100.0).round() as i16,
            vz: (self.vel.z * 100.0).round() as i16,
            hdg: (self.heading_deg() * 100.0).round() as u16 % 36000,
        })
    }

    /// HIL_STATE_QUATERNION: the ground truth (PX4 SITL streams it on request; MAVSDK's
    /// `telemetry.ground_truth()` reads it). NED velocity, FRD rates, the specific force.
    pub fn hil_state_quaternion(&self) -> MavMessage {
        let (lat, lon, alt) = self.global;
        let q = self.q.quaternion();
        let speed = self.vel.norm();
        let mg = |a: f64| (a / 9.80665 * 1000.0).round().clamp(-32768.0, 32767.0) as i16;
        let cm = |v: f64| (v * 100.0).round().clamp(-32768.0, 32767.0) as i16;
        MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
            time_usec: self.time_usec,
            attitude_quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            rollspeed: self.rates.x as f32,
            pitchspeed: self.rates.y as f32,
            yawspeed: self.rates.z as f32,
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: (alt * 1e3).round() as i32,
            vx: cm(self.vel.x),
            vy: cm(self.vel.y),
            vz: cm(self.vel.z),
            ind_airspeed: (speed * 100.0).round().min(65535.0) as u16,
            true_airspeed: (speed * 100.0).round().min(65535.0) as u16,
            xacc: mg(self.accel_frd.x),
            yacc: mg(self.accel_frd.y),
            zacc: mg(self.accel_frd.z),
        })
    }

    /// GPS_RAW_INT with a 3D fix.
    pub fn gps_raw_int(&self) -> MavMessage {
        let (lat, lon, alt) = self.global;
        let ground_speed = self.vel.xy().norm();
        let cog = self.vel.y.atan2(self.vel.x).to_degrees().rem_euclid(360.0);
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: self.time_usec,
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: (alt * 1e3).round() as i32,
            eph: 80,
            epv: 120,
            vel: (ground_speed * 100.0).round() as u16,
            cog: (cog * 100.0).round() as u16 % 36000,
            fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: 14,
            alt_ellipsoid: (alt * 1e3).round() as i32,
            h_acc: 500,
            v_acc: 800,
            vel_acc: 200,
            hdg_acc: 0,
            yaw: 0,
        })
    }

    /// VFR_HUD; `throttle` in [0, 1]; `home_alt_m` AMSL.
    pub fn vfr_hud(&self, throttle: f64) -> MavMessage {
        let air = (self.vel - self.wind).norm();
        MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed: air as f32,
            groundspeed: self.vel.xy().norm() as f32,
            alt: self.global.2 as f32,
            climb: -self.vel.z as f32,
            heading: self.heading_deg().round() as i16 % 360,
            throttle: (throttle.clamp(0.0, 1.0) * 100.0).round() as u16,
        })
    }

    /// ALTITUDE.
    pub fn altitude(&self, home_alt_m: f64) -> MavMessage {
        let amsl = self.global.2;
        MavMessage::ALTITUDE(ALTITUDE_DATA {
            time_usec: self.time_usec,
            altitude_monotonic: amsl as f32,
            altitude_amsl: amsl as f32,
            altitude_local: -self.pos.z as f32,
            altitude_relative: (amsl - home_alt_m) as f32,
            altitude_terrain: f32::NAN,
            bottom_clearance: -self.pos.z as f32,
        })
    }

    /// WIND_COV: the wind at the vehicle (NED, m/s; the velocity the air moves with).
    pub fn wind_cov(&self) -> MavMessage {
        MavMessage::WIND_COV(WIND_COV_DATA {
            time_usec: self.time_usec,
            wind_x: self.wind.x as f32,
            wind_y: self.wind.y as f32,
            wind_z: self.wind.z as f32,
            var_horiz: 0.0,
            var_vert: 0.0,
            wind_alt: self.global.2 as f32,
            horiz_accuracy: 0.0,
            vert_accuracy: 0.0,
        })
    }
}

/// Encodes an attitude setpoint (simulator frames) as SET_ATTITUDE_TARGET, as a client sends it:
/// attitude + thrust, body rates ignored (type_mask 0x07), like MAVSDK.
pub fn encode_attitude_target(
    time_boot_ms: u32,
    attitude_enu_flu: &UnitQuaternion<f64>,
    thrust: f64,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    let q = attitude_enu_flu_to_ned_frd(attitude_enu_flu);
    let c = q.quaternion();
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: [c.w as f32, c.i as f32, c.j as f32, c.k as f32],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: thrust as f32,
        target_system,
        target_component,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(0x07),
        thrust_body: [0.0; 3],
    })
}

/// Decodes ODOMETRY (as [`NedState::odometry`] writes it) back into simulator frames: position in the
/// local frame (ENU offset from the local origin), velocity ENU, attitude FLU -> ENU, rates FLU.
pub fn decode_odometry(
    m: &ODOMETRY_DATA,
) -> (
    Vector3<f64>,
    Vector3<f64>,
    UnitQuaternion<f64>,
    Vector3<f64>,
) {
    let pos = enu_to_ned(&Vector3::new(m.x, m.y, m.z).cast::<f64>());
    let vel = enu_to_ned(&Vector3::new(m.vx, m.vy, m.vz).cast::<f64>());
    let [w, x, y, z] = m.q.map(f64::from);
    let q =
        attitude_ned_frd_to_enu_flu(&UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)));
    let rates = flu_to_frd(&Vector3::new(m.rollspeed, m.pitchspeed, m.yawspeed).cast::<f64>());
    (pos, vel, q, rates)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> LocalFrame {
        LocalFrame {
            origin_enu: Vector3::new(260.0, 0.0, 0.0),
            geo: GeoOrigin {
                lat_deg: 47.397742,
                lon_deg: 8.545594,
                alt_m: 488.0,
            },
        }
    }

    fn state(p: [f64; 3], v: [f64; 3], q: UnitQuaternion<f64>) -> VehicleState {
        VehicleState {
            time_s: 1.0,
            position_enu: Vector3::from(p),
            velocity_enu: Vector3::from(v),
            attitude: q,
            omega_flu: Vector3::new(0.1, 0.2, 0.3),
            rotor_speed_rad_s: [0.0; 8],
            rotor_command_rad_s: [0.0; 8],
            n_rotors: 6,
            wind_velocity_enu: Vector3::new(2.0, 0.0, -0.5),
            wind_force_enu: Vector3::zeros(),
            on_ground: false,
            crashed: false,
        }
    }

    #[test]
    fn home_position_gives_back_the_local_frame() {
        let f = frame();
        for home_enu in [f.origin_enu, f.origin_enu + Vector3::new(30.0, -40.0, 2.0)] {
            let (lat, lon, alt) = f.global(&home_enu);
            let ned = f.position_ned(&home_enu);
            let h = HOME_POSITION_DATA {
                latitude: (lat * 1e7).round() as i32,
                longitude: (lon * 1e7).round() as i32,
                altitude: (alt * 1e3).round() as i32,
                x: ned.x as f32,
                y: ned.y as f32,
                z: ned.z as f32,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: 0,
            };
            let (seen, home) = LocalFrame::from_home_position(&h);
            assert!((home - (home_enu - f.origin_enu)).norm() < 1e-5, "{home:?}");
            // A point 100 m away lands where the vehicle puts it, within a few centimetres (1e-7
            // degrees of HOME_POSITION).
            let (plat, plon, palt) = f.global(&(f.origin_enu + Vector3::new(100.0, 50.0, 10.0)));
            let xy = seen.enu_xy_of_global(plat, plon);
            assert!(
                (xy[0] - 100.0).abs() < 0.05 && (xy[1] - 50.0).abs() < 0.05,
                "{xy:?}"
            );
            assert!((seen.enu_z_of_amsl(palt) - 10.0).abs() < 0.01);
        }
    }

    #[test]
    fn climbing_makes_local_z_more_negative() {
        let f = frame();
        let s = state(
            [261.0, 2.0, 5.0],
            [0.0, 0.0, 1.0],
            UnitQuaternion::identity(),
        );
        let n = NedState::new(&s, &f, &Vector3::zeros(), 9.8, 1.0);
        assert!((n.pos - Vector3::new(2.0, 1.0, -5.0)).norm() < 1e-12);
        assert!(n.vel.z < 0.0);
        // Level and still: the accelerometer reads -g on FRD z.
        assert!((n.accel_frd.z + 9.8).abs() < 1e-9);
        // Wind along +x east blows along NED y.
        assert!((n.wind - Vector3::new(0.0, 2.0, 0.5)).norm() < 1e-12);
        // Heading: nose east is 90 degrees.
        assert!((n.heading_deg() - 90.0).abs() < 1e-9);
        // Above home: relative altitude 5 m.
        match n.global_position_int(488.0) {
            MavMessage::GLOBAL_POSITION_INT(g) => assert_eq!(g.relative_alt, 5000),
            _ => unreachable!(),
        }
    }

    #[test]
    fn nose_up_frd_target_tilts_the_thrust_backwards() {
        // A nose-up pitch in FRD (positive) while facing north (NED yaw 0).
        let q_ned = UnitQuaternion::from_euler_angles(0.0, 0.2, 0.0);
        let c = q_ned.quaternion();
        let msg = SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [c.w as f32, c.i as f32, c.j as f32, c.k as f32],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: 0.5,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(0x07),
            thrust_body: [0.0; 3],
        };
        let sp = decode_attitude_target(&msg).unwrap();
        let q = sp.attitude_enu_flu.unwrap();
        // Facing north = ENU +y; thrust tilts towards -y (backwards, south).
        let forward = q * Vector3::x();
        assert!((forward - Vector3::new(0.0, 1.0, 0.0)).norm() < 0.25);
        let thrust_dir = q * Vector3::z();
        assert!(thrust_dir.y < -0.1, "{thrust_dir}");
        assert_eq!(sp.thrust, Some(0.5));
        assert_eq!(sp.yaw_rate_flu, None);
    }

    #[test]
    fn attitude_target_round_trips_and_nan_is_dropped() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let m = encode_attitude_target(5, &q, 0.42, 1, 1);
        let MavMessage::SET_ATTITUDE_TARGET(d) = m else {
            unreachable!()
        };
        let sp = decode_attitude_target(&d).unwrap();
        assert!(sp.attitude_enu_flu.unwrap().angle_to(&q) < 1e-6);
        let mut bad = d.clone();
        bad.thrust = f32::NAN;
        assert!(decode_attitude_target(&bad).is_none());
        let mut bad = d;
        bad.q = [0.0; 4];
        assert!(decode_attitude_target(&bad).is_none());
    }

    #[test]
    fn frames_round_trip_and_junk_is_skipped() {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 7,
        };
        let msg = MavMessage::PING(PING_DATA {
            time_usec: 123,
            seq: 9,
            target_system: 1,
            target_component: 1,
        });
        let mut buf = vec![1, 2, 3];
        encode(h, &msg, &mut buf);
        buf.extend_from_slice(&[0xFD, 0x01]); // a truncated frame at the end
        let mut out = Vec::new();
        let stats = parse_datagram(&buf, &mut out);
        assert_eq!(out, vec![Incoming::Message(h, msg.clone())]);
        assert_eq!(stats.ok, 1);
        assert!(stats.junk_bytes >= 3);
        // A flipped payload byte fails the CRC.
        let mut bad = Vec::new();
        encode(h, &msg, &mut bad);
        bad[12] ^= 0xFF;
        let mut out = Vec::new();
        let stats = parse_datagram(&bad, &mut out);
        assert!(out.is_empty() && stats.bad_crc == 1);
    }

    #[test]
    fn spans_cover_exactly_the_good_frames() {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 1,
        };
        let msg = MavMessage::PING(PING_DATA {
            time_usec: 5,
            seq: 1,
            target_system: 0,
            target_component: 0,
        });
        let mut good = Vec::new();
        encode(h, &msg, &mut good);
        let mut bad = good.clone();
        bad[11] ^= 0x10;
        let mut unknown = good.clone();
        unknown[7] = 0xEE;
        unknown[8] = 0xEE;
        let mut buf = vec![0x00, 0x42];
        buf.extend_from_slice(&bad);
        let a = buf.len();
        buf.extend_from_slice(&good);
        let b = buf.len();
        buf.extend_from_slice(&unknown);
        buf.extend_from_slice(&good[..good.len() - 3]);
        let mut out = Vec::new();
        let mut spans = Vec::new();
        parse_datagram_spans(&buf, &mut out, Some(&mut spans));
        assert_eq!(out.len(), 1);
        assert_eq!(spans, vec![a..b]);
        assert_eq!(&buf[a..b], &good[..]);
    }

    #[test]
    fn statustext_chunks_split_at_50_bytes_and_end_with_a_nul() {
        let one = statustext_chunks(MavSeverity::MAV_SEVERITY_INFO, "short", 9);
        assert!(matches!(&one[..], [MavMessage::STATUSTEXT(t)] if t.id == 0));
        let exact = "x".repeat(100);
        let c = statustext_chunks(MavSeverity::MAV_SEVERITY_INFO, &exact, 3);
        assert_eq!(c.len(), 3, "two full chunks and an empty last one");
        let long = "é".repeat(40); // 80 bytes, never split inside a character
        let c = statustext_chunks(MavSeverity::MAV_SEVERITY_INFO, &long, 4);
        let text: Vec<u8> = c
            .iter()
            .flat_map(|m| match m {
                MavMessage::STATUSTEXT(t) => t.text.as_slice().to_vec(),
                _ => Vec::new(),
            })
            .filter(|b| *b != 0)
            .collect();
        assert_eq!(String::from_utf8(text).unwrap(), long);
    }

    #[test]
    fn unknown_command_ids_are_recovered_for_the_ack() {
        // Build a COMMAND_LONG with a known command, then patch the id to one the dialect lacks.
        let h = MavHeader {
            system_id: 255,
            component_id: 0,
            sequence: 0,
        };
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 0,
            confirmation: 0,
        });
        let mut buf = Vec::new();
        encode(h, &msg, &mut buf);
        let payload_start = 10;
        let id: u16 = 31999;
        buf[payload_start + 28..payload_start + 30].copy_from_slice(&id.to_le_bytes());
        let len = buf[1] as usize;
        let crc = mavlink::calculate_crc(&buf[1..10 + len], MavMessage::extra_crc(76));
        buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        let mut out = Vec::new();
        parse_datagram(&buf, &mut out);
        assert_eq!(
            out,
            vec![Incoming::UnknownCommand {
                header: h,
                command: 31999,
                target_system: 1,
                target_component: 0
            }]
        );
    }
}
