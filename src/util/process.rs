//! Child processes that die with their parent: the lockstep vehicles of `eval --over-mavlink` and
//! `train --over-mavlink`, the demo's vehicle and controller, and the tests' vehicles.

use std::path::Path;
use std::process::{Child, Command, Stdio};

use gustpilot_bridge::faults::LinkFaults;

/// A child process killed (and reaped) when this is dropped.
#[derive(Debug)]
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `exe sim --lockstep` (the `gustpilot` binary): instance `n`, the sim config at
/// `cfg_path`, the vehicle at `origin_enu` (x, y; on the ground), the link faults `faults` (none
/// when off), stdout discarded.
///
/// # Errors
/// If the process cannot start.
pub fn spawn_sim_lockstep(
    exe: &Path,
    cfg_path: &Path,
    origin_enu: [f64; 3],
    n: u16,
    faults: &LinkFaults,
) -> std::io::Result<KillOnDrop> {
    let o = origin_enu;
    let mut cmd = Command::new(exe);
    cmd.args([
        "sim",
        "--lockstep",
        "--log",
        "warn",
        "--instance",
        &n.to_string(),
    ])
    .arg("--config")
    .arg(cfg_path)
    .arg("--start")
    .arg(format!("{},{},0", o[0], o[1]));
    if !faults.is_off() {
        cmd.arg("--link-loss")
            .arg(faults.loss.to_string())
            .arg("--link-delay")
            .arg(format!("{}s..{}s", faults.delay_s.0, faults.delay_s.1))
            .arg("--link-dup")
            .arg(faults.duplicate.to_string())
            .arg("--link-reorder")
            .arg(faults.reorder.to_string())
            .arg("--link-seed")
            .arg(faults.seed.to_string());
    }
    cmd.stdout(Stdio::null()).spawn().map(KillOnDrop)
}
