//! Starting a vehicle on loopback for a test, with a client on its offboard link.

use std::net::SocketAddr;
use std::thread::JoinHandle;
use std::time::Duration;

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig};
use gustpilot_bridge::client::Client;
use gustpilot_bridge::vehicle::{self, Clock, LinkConfig, RunSummary, VehicleConfig};
use gustpilot_sim::SimConfig;

#[allow(dead_code)] // each test binary uses a different part
pub struct TestVehicle {
    pub client: Client,
    pub gcs_addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<RunSummary>>,
}

pub const T: Duration = Duration::from_secs(5);

impl TestVehicle {
    pub fn start(clock: Clock, sim: SimConfig, ap: AutopilotConfig) -> Self {
        let client = Client::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let client_addr = client_local(&client);
        let gcs_sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let gcs = LinkConfig {
            local: "127.0.0.1:0".parse().unwrap(),
            remote: gcs_sink.local_addr().unwrap(),
        };
        let offboard = LinkConfig {
            local: "127.0.0.1:0".parse().unwrap(),
            remote: client_addr,
        };
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let links = vehicle::bind(gcs, offboard).await.unwrap();
                addr_tx.send(links.local_addrs().unwrap()).unwrap();
                let autopilot = Autopilot::new(&ap, sim).unwrap();
                let cfg = VehicleConfig {
                    clock,
                    ..Default::default()
                };
                drop(gcs_sink);
                vehicle::run(links, autopilot, cfg, async {
                    let _ = rx.await;
                })
                .await
                .unwrap()
            })
        });
        let [gcs_addr, _] = addr_rx.recv_timeout(T).unwrap();
        let mut client = client;
        client.wait_heartbeat(T).unwrap();
        TestVehicle {
            client,
            gcs_addr,
            stop: Some(tx),
            thread: Some(thread),
        }
    }

    pub fn stop(mut self) -> RunSummary {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.thread.take().unwrap().join().unwrap()
    }
}

fn client_local(c: &Client) -> SocketAddr {
    c.local_addr().unwrap()
}
