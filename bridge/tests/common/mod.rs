//! Starting a vehicle on loopback for a test, with a client on its offboard link.

use std::net::SocketAddr;
use std::time::Duration;

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, Out};
use gustpilot_bridge::client::Client;
use gustpilot_bridge::mode::FlightMode;
use gustpilot_bridge::vehicle::{Clock, LinkConfig, RunSummary, VehicleConfig, VehicleThread};
use gustpilot_sim::SimConfig;
use mavlink::dialects::common::MavMessage;

#[allow(dead_code)] // each test binary uses a different part
pub struct TestVehicle {
    pub client: Client,
    pub gcs_addr: SocketAddr,
    vehicle: VehicleThread,
    _gcs_sink: std::net::UdpSocket,
}

pub const T: Duration = Duration::from_secs(5);

#[allow(dead_code)] // each test binary uses a different part
impl TestVehicle {
    pub fn start(clock: Clock, sim: SimConfig, ap: AutopilotConfig) -> Self {
        Self::start_with(
            VehicleConfig {
                clock,
                ..Default::default()
            },
            sim,
            ap,
        )
    }

    pub fn start_with(cfg: VehicleConfig, sim: SimConfig, ap: AutopilotConfig) -> Self {
        let mut client = Client::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let gcs_sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let gcs = LinkConfig {
            local: "127.0.0.1:0".parse().unwrap(),
            remote: gcs_sink.local_addr().unwrap(),
        };
        let offboard = LinkConfig {
            local: "127.0.0.1:0".parse().unwrap(),
            remote: client.local_addr().unwrap(),
        };
        let vehicle =
            VehicleThread::spawn(gcs, offboard, Autopilot::new(&ap, sim).unwrap(), cfg).unwrap();
        client.wait_heartbeat(T).unwrap();
        TestVehicle {
            client,
            gcs_addr: vehicle.local_addrs[0],
            vehicle,
            _gcs_sink: gcs_sink,
        }
    }

    /// Reads MPC_THR_HOVER, sends one level setpoint (one step in lockstep), arms and takes OFFBOARD.
    /// Returns the hover thrust fraction.
    pub fn arm_offboard(&mut self) -> f64 {
        let c = &mut self.client;
        let hover = f64::from(c.param_read("MPC_THR_HOVER", T).unwrap());
        c.lockstep_step(&nalgebra::UnitQuaternion::identity(), hover, T)
            .unwrap();
        c.arm(T).unwrap();
        c.set_px4_mode(FlightMode::Offboard, T).unwrap();
        hover
    }

    pub fn stop(self) -> RunSummary {
        self.vehicle.stop().unwrap()
    }
}

/// The STATUSTEXTs among `out`, as text.
#[allow(dead_code)] // each test binary uses a different part
pub fn texts(out: &[Out]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(s) => Some(
                s.text
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_owned(),
            ),
            _ => None,
        })
        .collect()
}
