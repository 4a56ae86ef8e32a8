//! The GCS link in real time: a second client, message intervals, requested messages.

mod common;

use std::time::{Duration, Instant};

use common::{T, TestVehicle};
use gustpilot_bridge::autopilot::AutopilotConfig;
use gustpilot_bridge::client::Client;
use gustpilot_bridge::vehicle::Clock;
use gustpilot_sim::SimConfig;
use mavlink::dialects::common::*;

fn count(c: &mut Client, id: u32, secs: f64) -> usize {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut n = 0;
    while let Some(m) = c
        .recv(end.saturating_duration_since(Instant::now()))
        .unwrap()
    {
        if <MavMessage as mavlink::Message>::message_id(&m) == id {
            n += 1;
        }
    }
    n
}

#[test]
fn the_gcs_link_serves_a_second_client_and_honours_message_intervals() {
    let v = TestVehicle::start(
        Clock::RealTime { speedup: 1.0 },
        SimConfig::default(),
        AutopilotConfig::default(),
    );
    let mut gcs = Client::bind("127.0.0.1:0".parse().unwrap())
        .unwrap()
        .with_vehicle(v.gcs_addr);
    // Writing to the link makes us a peer: the heartbeat follows.
    gcs.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        T,
    )
    .unwrap();
    let caps = gcs
        .wait_for("AUTOPILOT_VERSION", T, |m| match m {
            MavMessage::AUTOPILOT_VERSION(a) => Some(a.capabilities),
            _ => None,
        })
        .unwrap();
    assert!(caps.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2));
    assert!(caps.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE));
    let hb = gcs.wait_heartbeat(T).unwrap();
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    // PX4's GCS default: ATTITUDE at 15 Hz. Then 2 Hz on request.
    let default_rate = count(&mut gcs, 30, 2.0) as f64 / 2.0;
    assert!((10.0..=20.0).contains(&default_rate), "{default_rate} Hz");
    gcs.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        T,
    )
    .unwrap();
    let slow = count(&mut gcs, 30, 3.0) as f64 / 3.0;
    assert!((1.0..=3.0).contains(&slow), "{slow} Hz");
    // An unknown message id is refused.
    let r = gcs.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [9999.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        T,
    );
    assert!(r.is_err());
    v.stop();
}
