//! Bad input never crashes or stalls the vehicle: 100,000+ malformed datagrams (random bytes,
//! truncated frames, bad checksums, unknown message ids, wrong target ids, NaN and out-of-range
//! setpoints) on both links while it flies in OFFBOARD; afterwards it still answers and holds its
//! state.

mod common;

use common::{T, TestVehicle};
use gustpilot_bridge::autopilot::AutopilotConfig;
use gustpilot_bridge::codec;
use gustpilot_bridge::vehicle::Clock;
use gustpilot_sim::SimConfig;
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::UnitQuaternion;

/// xorshift64*: a fixed, seeded stream of junk.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn setpoint(target_system: u8, thrust: f32, q: [f32; 4]) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust,
        target_system,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(0x07),
        thrust_body: [0.0; 3],
    })
}

fn junk(rng: &mut Rng) -> Vec<u8> {
    let h = MavHeader {
        system_id: 42,
        component_id: 1,
        sequence: rng.below(256) as u8,
    };
    let mut out = Vec::new();
    match rng.below(7) {
        0 => {
            // Random bytes, sometimes starting like a frame.
            let n = 1 + rng.below(300) as usize;
            out = (0..n).map(|_| rng.next() as u8).collect();
            if rng.below(2) == 0 {
                out[0] = 0xFD;
            }
        }
        1 => {
            // A valid frame cut short.
            codec::encode(h, &setpoint(1, 0.9, [1.0, 0.0, 0.0, 0.0]), &mut out);
            out.truncate(rng.below(out.len() as u64) as usize);
        }
        2 => {
            // A bad checksum.
            codec::encode(h, &setpoint(1, 0.9, [1.0, 0.0, 0.0, 0.0]), &mut out);
            let i = 10 + rng.below(out.len() as u64 - 10) as usize;
            out[i] ^= 1 + rng.below(255) as u8;
        }
        3 => {
            // An unknown message id.
            codec::encode(h, &setpoint(1, 0.9, [1.0, 0.0, 0.0, 0.0]), &mut out);
            out[7] = 0xEE;
            out[8] = 0xEE;
        }
        4 => {
            // Addressed to another system: full thrust that must be ignored.
            codec::encode(h, &setpoint(7, 1.0, [1.0, 0.0, 0.0, 0.0]), &mut out);
        }
        5 => {
            // NaN or out-of-range fields.
            let (thrust, q) = match rng.below(4) {
                0 => (f32::NAN, [1.0, 0.0, 0.0, 0.0]),
                1 => (5.0, [1.0, 0.0, 0.0, 0.0]),
                2 => (0.5, [f32::NAN, 0.0, 0.0, 0.0]),
                _ => (0.5, [0.0, 0.0, 0.0, 0.0]),
            };
            codec::encode(h, &setpoint(1, thrust, q), &mut out);
        }
        _ => {
            // Commands with wrong targets (a disarm for system 9, a mode change for component 77).
            let target = if rng.below(2) == 0 { (9, 1) } else { (1, 77) };
            let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 0.0,
                param2: 21196.0,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                target_system: target.0,
                target_component: target.1,
                confirmation: 0,
            });
            codec::encode(h, &m, &mut out);
        }
    }
    out
}

#[test]
fn the_vehicle_survives_100k_malformed_datagrams_in_offboard() {
    let ap = AutopilotConfig {
        start_altitude_m: 5.0,
        ..Default::default()
    };
    let mut v = TestVehicle::start(
        Clock::Lockstep {
            agent_period_s: 0.05,
        },
        SimConfig::default(),
        ap,
    );
    let hover = v.arm_offboard();
    let gcs = v.gcs_addr;
    let c = &mut v.client;
    // The episode starts here: at 5 m, still, rotors at hover (arming state and mode are kept).
    c.reset_simulation([0.0, 0.0, -5.0], 0.0, 1.0, T).unwrap();
    // Facing north (the reset's NED yaw 0) and level: a pure hover.
    let level = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    let start = c.lockstep_step(&level, hover, T).unwrap();
    assert!((start.z + 5.0).abs() < 0.01, "{}", start.z);

    let attacker = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let offboard = c.vehicle_addr().unwrap();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let total = 100_000;
    let mut steps = 0u64;
    for k in 0..total {
        // Both links: the offboard one the vehicle flies by, and the GCS one.
        let target = if k % 2 == 0 { offboard } else { gcs };
        attacker.send_to(&junk(&mut rng), target).unwrap();
        // Keep flying (and keep the socket buffers from overflowing) with a real setpoint now and then.
        if k % 50 == 49 {
            let o = c.lockstep_step(&level, hover, T).unwrap();
            steps += 1;
            // Each good setpoint advances exactly one 0.05 s step: the junk advanced nothing.
            assert_eq!(
                o.time_usec,
                start.time_usec + steps * 50_000,
                "at datagram {k}"
            );
        }
    }
    // Still answering, still armed in OFFBOARD, still hovering where it was.
    let end = c.lockstep_step(&level, hover, T).unwrap();
    let hb = c.wait_heartbeat(T).unwrap();
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!((hb.custom_mode >> 16) & 0xff, 6);
    assert!((c.param_read("COM_OF_LOSS_T", T).unwrap() - 1.0).abs() < 1e-6);
    assert!(
        (end.z - start.z).abs() < 0.05,
        "altitude held: {} -> {}",
        start.z,
        end.z
    );
    let summary = v.stop();
    assert!(
        summary.datagrams >= total,
        "the vehicle read every datagram: {}",
        summary.datagrams
    );
    assert!(summary.frames.bad_crc > 10_000 && summary.frames.junk_bytes > 100_000);
}

/// Datagrams a socket receives within `secs`.
fn datagrams_within(sock: &std::net::UdpSocket, secs: f64) -> usize {
    sock.set_read_timeout(Some(std::time::Duration::from_millis(50)))
        .unwrap();
    let mut buf = [0u8; 2048];
    let mut n = 0;
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(secs);
    while std::time::Instant::now() < end {
        if sock.recv_from(&mut buf).is_ok() {
            n += 1;
        }
    }
    n
}

#[test]
fn junk_does_not_make_its_sender_a_peer_but_a_valid_frame_does() {
    let v = TestVehicle::start(
        Clock::RealTime { speedup: 1.0 },
        SimConfig::default(),
        AutopilotConfig::default(),
    );
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    // 20 bytes of junk, a bad checksum and an id the dialect does not know: no telemetry back.
    let mut rng = Rng(7);
    let mut bad = Vec::new();
    codec::encode(
        MavHeader::default(),
        &setpoint(1, 0.5, [1.0, 0.0, 0.0, 0.0]),
        &mut bad,
    );
    bad[12] ^= 0x55;
    let mut unknown = Vec::new();
    codec::encode(
        MavHeader::default(),
        &setpoint(1, 0.5, [1.0, 0.0, 0.0, 0.0]),
        &mut unknown,
    );
    unknown[7] = 0xEE;
    unknown[8] = 0xEE;
    let junk: Vec<u8> = (0..20).map(|_| rng.next() as u8).collect();
    for d in [&junk, &bad, &unknown] {
        stranger.send_to(d, v.gcs_addr).unwrap();
    }
    assert_eq!(datagrams_within(&stranger, 1.5), 0, "junk bought telemetry");
    // One valid frame (a HEARTBEAT of a ground station) makes it a peer.
    let mut hb = Vec::new();
    codec::encode(
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
        &mut hb,
    );
    stranger.send_to(&hb, v.gcs_addr).unwrap();
    assert!(datagrams_within(&stranger, 1.5) > 5);
    v.stop();
}
