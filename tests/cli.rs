//! End to end: the `gustpilot` binary as a user runs it.

use std::process::Command;

fn gustpilot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gustpilot"))
}

/// Runs `cmd` and asserts that it succeeded (printing its stderr if not).
fn succeed(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("gustpilot-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn simulate_on_the_defaults_writes_csv_and_svg() {
    let out = scratch("defaults");
    let status = succeed(
        gustpilot()
            .args(["simulate", "--duration", "3", "--out"])
            .arg(&out),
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

use gustpilot::util::process::KillOnDrop as Kill;

/// Starts `gustpilot sim` on `instance` and flies `fly --target 8,-6,5` against it; returns fly's
/// stdout after checking it exited successfully.
fn fly_against_sim(instance: u16, lockstep: bool, out: &std::path::Path) -> String {
    let mut sim = gustpilot();
    sim.args(["sim", "--instance", &instance.to_string(), "--log", "warn"])
        .stdout(std::process::Stdio::null());
    let mut fly = gustpilot();
    fly.arg("fly")
        .arg("--listen")
        .arg(format!("127.0.0.1:{}", 14540 + instance))
        .args(["--target", "8,-6,5", "--out"])
        .arg(out);
    if lockstep {
        sim.arg("--lockstep");
        fly.arg("--lockstep");
    }
    let _sim = Kill(sim.spawn().unwrap());
    let status = fly.output().unwrap();
    let stdout = String::from_utf8_lossy(&status.stdout).into_owned();
    assert!(
        status.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&status.stderr)
    );
    stdout
}

#[test]
fn fly_against_sim_over_loopback_reaches_its_target_and_lands() {
    let out = scratch("fly");
    // Instance 6: the vehicle sends its offboard traffic to 127.0.0.1:14546.
    let stdout = fly_against_sim(6, true, &out);
    assert!(stdout.contains("reached 1/1 targets"), "{stdout}");
    assert!(stdout.contains("landed and disarmed"), "{stdout}");
    let json = std::fs::read_to_string(out.join("flight.json")).unwrap();
    assert!(json.contains("\"reached\": true"));
    assert!(out.join("flight.svg").exists() && out.join("flight.csv").exists());
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn fly_without_a_vehicle_exits_with_the_no_heartbeat_code() {
    let status = gustpilot()
        .args([
            "fly",
            "--listen",
            "127.0.0.1:14549",
            "--target",
            "1,1,3",
            "--connect-timeout",
            "1",
        ])
        .output()
        .unwrap();
    assert_eq!(
        status.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(String::from_utf8_lossy(&status.stderr).contains("no heartbeat"));
}

#[test]
fn the_demo_flies_its_mission_through_two_processes() {
    demo_flies(&[], 7);
}

#[test]
fn the_demo_flies_its_mission_with_the_direct_controller() {
    demo_flies(&["--controller", "direct"], 5);
}

fn demo_flies(extra: &[&str], instance: u16) {
    let out = scratch(&format!("demo-{instance}"));
    let status = gustpilot()
        .arg("demo")
        .args(extra)
        .args(["--instance", &instance.to_string(), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(
        status.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(stdout.contains("demo summary"), "{stdout}");
    assert!(stdout.contains("landed and disarmed"), "{stdout}");
    assert!(out.join("flight.svg").exists());
    assert!(std::fs::metadata(out.join("vehicle.tlog")).unwrap().len() > 10_000);
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn fly_in_real_time_takes_off_reaches_the_target_and_lands() {
    // Regression: in real time the controller must read the newest telemetry, not the oldest queued.
    let out = scratch("fly-rt");
    let stdout = fly_against_sim(8, false, &out);
    assert!(
        stdout.contains("taking off") && stdout.contains("reached 1/1 targets"),
        "{stdout}"
    );
    assert!(stdout.contains("landed and disarmed"), "{stdout}");
    std::fs::remove_dir_all(out).unwrap();
}

/// A training vehicle outside the training pool is refused before anything starts, naming the pool:
/// instance 90 (the old default) shares port 14640 with eval's first vehicle.
#[cfg(feature = "train")]
#[test]
fn training_over_mavlink_refuses_an_instance_outside_its_pool() {
    let dir = scratch("train_instance_pool");
    std::fs::create_dir_all(&dir).unwrap();
    let o = gustpilot()
        .args(["train", "--controller", "lb", "--quiet", "--steps", "10"])
        .args(["--over-mavlink", "--instance", "90", "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--instance 90") && err.contains("train"),
        "{err}"
    );
}

/// Training through the lockstep vehicle over MAVLink sees exactly the episodes training in process
/// sees (same seed: same targets, gusts, actions, rewards), and `export` writes the policy file.
#[cfg(feature = "train")]
#[test]
fn training_over_mavlink_equals_training_in_process() {
    let dir = scratch("train_over_mavlink");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("small.toml");
    std::fs::write(
        &cfg,
        "steps = 400\nthreads = 1\neval_every = 0\ncheckpoint_every = 1000\n\
         [sac]\nhidden = [16, 16]\nbatch = 32\nreplay_capacity = 2000\ninitial_random_steps = 100\n",
    )
    .unwrap();
    let run = |out: &str, extra: &[&str]| {
        let o = gustpilot()
            .args([
                "train",
                "--controller",
                "lb",
                "--quiet",
                "--log",
                "warn",
                "--config",
            ])
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join(out))
            .args(extra)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "train {extra:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let stdout = run("inproc", &[]);
    assert!(stdout.contains("finished"), "{stdout}");
    run("mavlink", &["--over-mavlink", "--instance", "151"]);
    let episodes = |d: &str| std::fs::read_to_string(dir.join(d).join("episodes.csv")).unwrap();
    let (a, b) = (episodes("inproc"), episodes("mavlink"));
    assert!(a.lines().count() > 2, "{a}");
    assert_eq!(a, b, "the two backends gave different episodes");

    let dest = dir.join("lb.safetensors");
    let o = gustpilot()
        .args(["export", "--run"])
        .arg(dir.join("mavlink"))
        .arg("--out")
        .arg(&dest)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let net = gustpilot::policy::net::PolicyNet::load(&dest).unwrap();
    assert_eq!((net.obs_dim(), net.act_dim()), (276, 9));
    // Running again without --resume is refused; --resume on a finished run does nothing more.
    let o = gustpilot()
        .args(["train", "--controller", "lb", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("inproc"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
}

/// SIGTERM (or Ctrl-C) stops a training run at the next episode boundary with a checkpoint that
/// `--resume` continues; nothing is lost.
#[cfg(all(unix, feature = "train"))]
#[test]
fn sigterm_stops_training_with_a_checkpoint_that_resumes() {
    let dir = scratch("train_sigterm");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("small.toml");
    std::fs::write(
        &cfg,
        "steps = 1000000\nthreads = 1\neval_every = 0\n\
         [sac]\nhidden = [8]\nbatch = 16\nreplay_capacity = 100000\ninitial_random_steps = 50\n",
    )
    .unwrap();
    let out = dir.join("run");
    let spawn = |resume: bool| {
        let mut c = gustpilot();
        c.args([
            "train",
            "--controller",
            "mf",
            "--quiet",
            "--log",
            "warn",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
        if resume {
            c.arg("--resume");
        }
        c.spawn().unwrap()
    };
    let stop = |child: std::process::Child| {
        // Let it get past the first episodes, then ask it to stop.
        std::thread::sleep(std::time::Duration::from_secs(3));
        let ok = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let first = stop(spawn(false));
    assert!(first.contains("stopped: continue with --resume"), "{first}");
    let ptr: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap())
            .unwrap();
    let step1 = ptr["step"].as_u64().unwrap();
    assert!(step1 > 0);
    let episodes1 = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let last_step: u64 = episodes1
        .lines()
        .last()
        .and_then(|l| l.split(',').nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap();
    assert_eq!(
        last_step, step1,
        "the checkpoint is at the last logged episode"
    );
    stop(spawn(true));
    let ptr: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap())
            .unwrap();
    assert!(
        ptr["step"].as_u64().unwrap() > step1,
        "the resumed run went on"
    );
    let episodes2 = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    assert!(
        episodes2.starts_with(&episodes1),
        "the log continues where it stopped"
    );
}

#[test]
fn the_shipped_policies_are_found_from_any_working_directory() {
    // `policies/*.safetensors` are looked up in the working directory, then in the source tree the
    // binary was built from; an evaluation started elsewhere still flies the learned controllers.
    let out = scratch("shipped-policies");
    std::fs::create_dir_all(&out).unwrap();
    succeed(gustpilot().current_dir(&out).args([
        "eval",
        "--controllers",
        "lb,mf",
        "--episodes",
        "2",
        "--out",
        "eval",
    ]));
    let table = std::fs::read_to_string(out.join("eval/table.md")).unwrap();
    assert!(table.contains("| lb | gustpilot | 2 |"), "{table}");
    assert!(table.contains("| mf | gustpilot | 2 |"), "{table}");
    assert!(table.contains("Success by target altitude"), "{table}");
    std::fs::remove_dir_all(out).unwrap();
    // A missing policy file passed explicitly is a clear error.
    let status = gustpilot()
        .args(["eval", "--controllers", "lb", "--episodes", "1", "--policy"])
        .arg("lb=/nonexistent/lb.safetensors")
        .args(["--out"])
        .arg(scratch("missing-policy"))
        .output()
        .unwrap();
    assert!(!status.status.success());
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(stderr.contains("/nonexistent/lb.safetensors"), "{stderr}");
}

#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_the_process_quietly_after_its_files_are_written() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let out = scratch("closed-stdout");
    let mut child = gustpilot()
        .args(["eval", "--controllers", "pid", "--episodes", "4", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // as `gustpilot eval | head -0` would
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        result.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}",
        result.status
    );
    assert!(out.join("summary.json").exists() && out.join("table.md").exists());
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn eval_over_a_faulty_link_repeats_exactly_and_differs_from_a_clean_one() {
    let run = |name: &str, faults: &[&str]| {
        let out = scratch(name);
        succeed(
            gustpilot()
                .args([
                    "--log",
                    "warn",
                    "eval",
                    "--controllers",
                    "pid",
                    "--episodes",
                    "3",
                    "--threads",
                    "1",
                    "--over-mavlink",
                    "--out",
                ])
                .arg(&out)
                .args(faults),
        );
        let csv = std::fs::read_to_string(out.join("episodes_pid.csv")).unwrap();
        let _ = std::fs::remove_dir_all(&out);
        csv
    };
    let faults = [
        "--link-loss",
        "0.3",
        "--link-delay",
        "50ms..100ms",
        "--link-seed",
        "4",
    ];
    let a = run("faults-a", &faults);
    let b = run("faults-b", &faults);
    assert_eq!(a, b, "one seed, one result");
    let clean = run("faults-clean", &[]);
    assert_ne!(a, clean, "the faults change the flight");
    // Link faults without MAVLink links are refused.
    let out = gustpilot()
        .args(["eval", "--episodes", "1", "--link-loss", "0.1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--over-mavlink"));
}

#[test]
fn the_shipped_direct_policies_fly_over_mavlink_as_in_process() {
    // `eval --over-mavlink` flies each episode through a lockstep `gustpilot sim`: the same episodes,
    // bit for bit, as in process, for both shipped direct policies in their scenarios.
    for (scenario, policy) in [
        ("lee-gust", "policies/direct.safetensors"),
        ("paper-literal", "policies/direct-paper-literal.safetensors"),
    ] {
        let run = |name: &str, extra: &[&str]| {
            let out = scratch(name);
            succeed(
                gustpilot()
                    .args(["--log", "warn", "eval", "--scenario", scenario])
                    .args([
                        "--controllers",
                        "direct",
                        "--episodes",
                        "2",
                        "--threads",
                        "1",
                    ])
                    .arg("--policy")
                    .arg(format!(
                        "direct={}",
                        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                            .join(policy)
                            .display()
                    ))
                    .args(extra)
                    .arg("--out")
                    .arg(&out),
            );
            let csv = std::fs::read_to_string(out.join("episodes_direct.csv")).unwrap();
            let _ = std::fs::remove_dir_all(&out);
            csv
        };
        let local = run(&format!("direct-local-{scenario}"), &[]);
        let remote = run(&format!("direct-mavlink-{scenario}"), &["--over-mavlink"]);
        assert_eq!(local, remote, "{scenario}");
        assert_eq!(local.lines().count(), 3, "{local}");
    }
}
