//! `gustpilot demo`: the main job on the built-in defaults. Two processes talk MAVLink over loopback,
//! exactly as a controller flies a real PX4: `gustpilot sim --lockstep` (the vehicle, in the gusty lee
//! of the hemicyl ridge) and `gustpilot fly --mission` (the controller). This process plays the ground
//! station: it uploads a short mission on the GCS link, starts the controller, and reports.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use gustpilot_bridge::client::{Client, ClientError};
use gustpilot_bridge::geo::GeoOrigin;
use gustpilot_sim::frames::enu_to_ned;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::flight::fly::FlySummary;
use crate::policy::ControllerChoice;

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// A file, a folder or a process.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// The ground station's link to the vehicle.
    #[error("{what}: {source}")]
    Link {
        /// What was being done.
        what: &'static str,
        /// Why it failed.
        #[source]
        source: ClientError,
    },
    /// The demo's vehicle instance has no usable ports.
    #[error("--instance: {0}")]
    Ports(gustpilot_bridge::ports::PortError),
    /// The controller process failed.
    #[error("`gustpilot fly` failed ({0})")]
    Fly(std::process::ExitStatus),
    /// The controller's summary could not be read.
    #[error("parsing {}: {source}", path.display())]
    Summary {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> DemoError {
    let what = what.into();
    move |source| DemoError::Io { what, source }
}

fn link(what: &'static str) -> impl FnOnce(ClientError) -> DemoError {
    move |source| DemoError::Link { what, source }
}

/// What the demo reports as it goes (the command line prints each as a line).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DemoEvent {
    /// The vehicle process is up.
    VehicleUp {
        /// Lockstep (else real time).
        lockstep: bool,
        /// GCS port (127.0.0.1).
        gcs_port: u16,
        /// Offboard port (127.0.0.1).
        offboard_port: u16,
        /// Gust seed.
        seed: u64,
    },
    /// The mission is on the vehicle.
    MissionUploaded {
        /// Its waypoints (after the takeoff, before the landing).
        waypoints: usize,
    },
}

impl std::fmt::Display for DemoEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DemoEvent::VehicleUp {
                lockstep,
                gcs_port,
                offboard_port,
                seed,
            } => write!(
                f,
                "vehicle: gustpilot sim{} (GCS link 127.0.0.1:{gcs_port}, offboard 127.0.0.1:{offboard_port}), gust seed {seed}",
                if *lockstep { " --lockstep" } else { "" },
            ),
            DemoEvent::MissionUploaded { waypoints } => {
                write!(
                    f,
                    "mission uploaded: takeoff 5 m, {waypoints} waypoints, land"
                )
            }
        }
    }
}

/// What the demo flies.
pub struct DemoOptions {
    /// The controller.
    pub controller: ControllerChoice,
    /// PX4 instance number for the ports (keeps clear of a PX4 SITL on instance 0).
    pub instance: u16,
    /// Gust seed.
    pub seed: u64,
    /// Output folder.
    pub out_dir: PathBuf,
    /// Real time instead of lockstep.
    pub real_time: bool,
}

/// The demo mission, mission frame ENU (m above the ground): take off to 5 m, a 20 m box through the
/// lee, back over the start, land.
pub const WAYPOINTS: [[f64; 3]; 4] = [
    [20.0, 0.0, 6.0],
    [20.0, 20.0, 8.0],
    [0.0, 20.0, 6.0],
    [0.0, 0.0, 5.0],
];

#[allow(deprecated)] // GLOBAL_RELATIVE_ALT_INT: what pymavlink and QGroundControl send
fn item(seq: u16, command: MavCmd, lat: f64, lon: f64, alt: f64) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        // The acceptance radius of a waypoint; the other items leave the slot unset (PX4 refuses
        // an item that sets a slot its command does not use).
        param2: if command == MavCmd::MAV_CMD_NAV_WAYPOINT {
            1.0
        } else {
            0.0
        },
        param3: 0.0,
        param4: f32::NAN,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: alt as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// The demo mission as MISSION_ITEM_INTs about the vehicle's default geodetic origin.
pub fn mission_items() -> Vec<MISSION_ITEM_INT_DATA> {
    let geo = GeoOrigin::default();
    let mut items = vec![item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0)];
    for (i, w) in WAYPOINTS.iter().enumerate() {
        let ned = enu_to_ned(&Vector3::new(w[0], w[1], 0.0));
        let (lat, lon, _) = geo.to_global([ned.x, ned.y, 0.0]);
        items.push(item(
            i as u16 + 1,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            lat,
            lon,
            w[2],
        ));
    }
    items.push(item(
        WAYPOINTS.len() as u16 + 1,
        MavCmd::MAV_CMD_NAV_LAND,
        0.0,
        0.0,
        0.0,
    ));
    items
}

/// Runs the demo; returns the controller's summary. `report` hears the steps as they happen.
///
/// # Errors
/// [`DemoError`].
pub fn run(
    opts: &DemoOptions,
    report: &mut dyn FnMut(&DemoEvent),
) -> Result<FlySummary, DemoError> {
    let exe = std::env::current_exe().map_err(io("locating the gustpilot binary"))?;
    std::fs::create_dir_all(&opts.out_dir)
        .map_err(io(format!("creating {}", opts.out_dir.display())))?;
    let ports = gustpilot_bridge::ports::InstancePool::Interactive
        .ports(opts.instance)
        .map_err(DemoError::Ports)?;
    let n = ports.instance;
    let tlog = opts.out_dir.join("vehicle.tlog");
    let mut sim = Command::new(&exe);
    sim.args([
        "sim",
        "--instance",
        &n.to_string(),
        "--seed",
        &opts.seed.to_string(),
        "--log",
        "warn",
    ])
    .arg("--tlog")
    .arg(&tlog)
    // The vehicle's local origin: the scenarios' mission origin in the lee.
    .arg("--start")
    .arg({
        let o = crate::scenario::Scenario::default().origin_enu;
        format!("{},{},0", o[0], o[1])
    })
    .stdout(Stdio::null());
    if !opts.real_time {
        sim.arg("--lockstep");
    }
    let _sim =
        crate::util::process::KillOnDrop(sim.spawn().map_err(io("starting `gustpilot sim`"))?);
    report(&DemoEvent::VehicleUp {
        lockstep: !opts.real_time,
        gcs_port: ports.gcs_remote,
        offboard_port: ports.offboard_remote,
        seed: opts.seed,
    });
    // The ground station: upload the mission.
    let gcs_listen = SocketAddr::from(([127, 0, 0, 1], ports.gcs_remote));
    let mut gcs = Client::bind(gcs_listen).map_err(link("binding the GCS port"))?;
    gcs.wait_heartbeat(Duration::from_secs(15))
        .map_err(link("no heartbeat from the vehicle"))?;
    gcs.upload_mission(&mission_items(), Duration::from_secs(5))
        .map_err(link("uploading the mission"))?;
    report(&DemoEvent::MissionUploaded {
        waypoints: WAYPOINTS.len(),
    });
    drop(gcs);
    // The controller: a separate process, flying the uploaded mission in OFFBOARD.
    let json = opts.out_dir.join("flight.json");
    let mut fly = Command::new(&exe);
    fly.args(["fly", "--mission", "--controller", opts.controller.name()])
        .arg("--listen")
        .arg(format!("127.0.0.1:{}", ports.offboard_remote))
        .arg("--out")
        .arg(&opts.out_dir)
        .args(["--log", "warn"]);
    if !opts.real_time {
        fly.arg("--lockstep");
    }
    let status = fly.status().map_err(io("running `gustpilot fly`"))?;
    if !status.success() {
        return Err(DemoError::Fly(status));
    }
    read_summary(&json)
}

fn read_summary(path: &Path) -> Result<FlySummary, DemoError> {
    let text = std::fs::read_to_string(path).map_err(io(format!("reading {}", path.display())))?;
    serde_json::from_str(&text).map_err(|source| DemoError::Summary {
        path: path.to_owned(),
        source,
    })
}
