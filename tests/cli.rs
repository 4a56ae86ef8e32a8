//! End to end: the `gustpilot` binary as a user runs it.

use std::process::Command;

fn gustpilot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gustpilot"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("gustpilot-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn simulate_on_the_defaults_writes_csv_and_svg() {
    let out = scratch("defaults");
    let status = gustpilot()
        .args(["simulate", "--duration", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(stdout.contains("after 3.0 s"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 61);
    // Starting in the lee at x = 260 m, the vehicle has drifted downwind (+x).
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(last[1] > 260.0, "x = {}", last[1]);
    assert!(out.join("trajectory.svg").exists());
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn a_broken_config_fails_with_the_field_named() {
    let out = scratch("broken");
    std::fs::create_dir_all(&out).unwrap();
    let cfg = out.join("bad.toml");
    std::fs::write(&cfg, "[airframe]\nmass_kg = -2.0\n").unwrap();
    let status = gustpilot()
        .args(["simulate", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!status.status.success());
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(stderr.contains("airframe.mass_kg"), "{stderr}");
    assert!(!out.join("trajectory.csv").exists(), "nothing written");
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn bad_arguments_are_rejected() {
    let status = gustpilot()
        .args(["simulate", "--start", "1,2"])
        .output()
        .unwrap();
    assert!(!status.status.success());
    assert!(String::from_utf8_lossy(&status.stderr).contains("x,y,z"));
}
