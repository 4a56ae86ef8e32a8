//! Link benchmarks (BENCHMARKS.md):
//! 1. lockstep round trips per second (setpoint -> 0.05 s step -> telemetry -> end-of-step ODOMETRY)
//!    with the Rust client, against `gustpilot sim --lockstep` (the binary, as a separate process);
//! 2. in real time, the delay from a setpoint's arrival to the controller tick that applies it
//!    (p50, p99), measured inside an in-process vehicle while a client streams at 50 Hz.
//!
//! `cargo build --release --bin gustpilot && cargo run --release -p gustpilot-bridge --example bench_link`

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig};
use gustpilot_bridge::client::Client;
use gustpilot_bridge::mode::FlightMode;
use gustpilot_bridge::ports::InstancePorts;
use gustpilot_bridge::vehicle::{Clock, LinkConfig, VehicleConfig, VehicleThread};
use gustpilot_sim::SimConfig;
use nalgebra::UnitQuaternion;

const T: Duration = Duration::from_secs(5);

fn lockstep_round_trips(binary: &str, steps: usize) -> f64 {
    let instance = 9u16;
    let mut child = Command::new(binary)
        .args([
            "sim",
            "--lockstep",
            "--instance",
            &instance.to_string(),
            "--log",
            "warn",
        ])
        .stdout(Stdio::null())
        .spawn()
        .expect("start gustpilot sim (build it with cargo build --release --bin gustpilot)");
    let ports = InstancePorts::for_instance(instance).expect("instance 9 has ports");
    let localhost = std::net::IpAddr::from([127, 0, 0, 1]);
    let (_, listen) = ports.offboard(localhost, localhost);
    let mut c = Client::bind(listen).expect("bind the offboard client port");
    c.wait_heartbeat(T).expect("heartbeat");
    let hover = f64::from(c.param_read("MPC_THR_HOVER", T).unwrap());
    let level = UnitQuaternion::identity();
    c.lockstep_step(&level, hover, T).unwrap();
    c.arm(T).unwrap();
    c.set_px4_mode(FlightMode::Offboard, T).unwrap();
    c.reset_simulation([0.0, 0.0, -10.0], f32::NAN, 1.0, T)
        .unwrap();
    let north = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    for _ in 0..200 {
        c.lockstep_step(&north, hover, T).unwrap(); // warm-up
    }
    let t0 = Instant::now();
    for _ in 0..steps {
        c.lockstep_step(&north, hover, T).unwrap();
    }
    let rate = steps as f64 / t0.elapsed().as_secs_f64();
    let _ = child.kill();
    let _ = child.wait();
    rate
}

fn setpoint_delays(seconds: f64) -> Vec<f64> {
    let client = Client::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let gcs = LinkConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: sink.local_addr().unwrap(),
    };
    let offboard = LinkConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: client.local_addr().unwrap(),
    };
    let ap = Autopilot::new(&AutopilotConfig::default(), SimConfig::default()).unwrap();
    let cfg = VehicleConfig {
        clock: Clock::RealTime { speedup: 1.0 },
        ..Default::default()
    };
    let vehicle = VehicleThread::spawn(gcs, offboard, ap, cfg).unwrap();
    let mut c = client;
    c.wait_heartbeat(T).unwrap();
    let level = UnitQuaternion::identity();
    let t0 = Instant::now();
    let mut next = t0;
    while t0.elapsed().as_secs_f64() < seconds {
        c.set_attitude(&level, 0.0).unwrap();
        next += Duration::from_millis(20);
        while Instant::now() < next {
            let _ = c.recv(next.saturating_duration_since(Instant::now()));
        }
    }
    let mut d = vehicle.stop().unwrap().setpoint_delays_s;
    d.sort_by(f64::total_cmp);
    d
}

fn main() {
    let binary = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "target/release/gustpilot".to_owned());
    let steps = 20_000;
    let mut rates = Vec::new();
    for _ in 0..3 {
        rates.push(lockstep_round_trips(&binary, steps));
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "lockstep round trips (Rust client, {steps} steps x 3 runs): median {:.0}/s (min {:.0}, max {:.0}) = {:.0}x real time",
        rates[1],
        rates[0],
        rates[2],
        rates[1] * 0.05
    );
    let d = setpoint_delays(10.0);
    let q = |p: f64| d[((d.len() - 1) as f64 * p).round() as usize] * 1e3;
    println!(
        "real time, setpoint arrival -> applied ({} setpoints): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        d.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}
