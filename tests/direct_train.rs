//! `gustpilot train --controller direct` end to end, small: a run writes its curve and policy files,
//! the same seed gives the same policy bit for bit, the policy loads as the `direct` controller and
//! flies the task, and bad settings are refused before anything runs.
#![cfg(feature = "train")]

use std::path::Path;

use gustpilot::env::InProcess;
use gustpilot::eval;
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{self, ControllerChoice, Direct};
use gustpilot::scenario::Scenario;
use gustpilot::task::episode_set;
use gustpilot::train::{DirectConfig, TrainError, train_direct};

fn tiny(seed: u64) -> DirectConfig {
    let mut c = DirectConfig {
        steps: 3000,
        max_minutes: 0.0,
        seed,
        threads: 1,
        num_envs: 4,
        updates_per_env_step: 0.25,
        eval_every: 1500,
        eval_episodes: 2,
        max_steps: Some(200),
        ..DirectConfig::default()
    };
    c.sac.initial_random_steps = 1000;
    c.sac.batch = 32;
    c.sac.hidden = vec![16, 16];
    c.sac.replay_capacity = 10_000;
    c
}

fn run(cfg: &DirectConfig, out: &Path) -> gustpilot::train::DirectSummary {
    train_direct(&Scenario::lee_gust(), "lee-gust", cfg, out, true).expect("training runs")
}

/// One test for every training run: torch's global generator (the networks' initialisation) is
/// shared by the tests of a binary running side by side, so runs in parallel tests would not be
/// reproducible.
#[test]
fn a_direct_run_writes_a_policy_that_flies_and_the_same_seed_trains_it_bit_for_bit() {
    a_direct_run_writes_its_curve_and_a_policy_that_flies();
    the_same_seed_trains_the_same_policy_bit_for_bit();
}

fn a_direct_run_writes_its_curve_and_a_policy_that_flies() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(&tiny(3), dir.path());
    assert!(s.env_steps >= 3000, "{s:?}");
    // 0.25 updates per env step once the 1000 random steps are over (a batch of 4 envs at a time).
    let want = (s.env_steps - 1000) as f64 * 0.25;
    assert!(
        (s.updates as f64 - want).abs() <= 8.0,
        "{} updates, {want} expected",
        s.updates
    );
    assert!(!s.cut_by_time);
    // Two evaluations on the way and one at the end: 1500, 3000 (and the first at 0 is not due).
    let curve = std::fs::read_to_string(dir.path().join("curve.csv")).unwrap();
    let rows: Vec<&str> = curve.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{curve}");
    assert!(dir.path().join("curve.svg").exists());
    for f in ["policy.safetensors", "best.safetensors"] {
        let net = PolicyNet::load(&dir.path().join(f)).expect(f);
        assert_eq!(net.kind, ControllerChoice::Direct);
        assert_eq!(net.obs_dim(), 6 * gustpilot::task::DIRECT_OBS);
        assert_eq!(net.act_dim(), 3);
    }
    // The file flies as `--controller direct --policy FILE` does, within the PID's limits.
    let scenario = Scenario::lee_gust();
    let path = dir.path().join("policy.safetensors");
    let mut p = policy::build(ControllerChoice::Direct, Some(&path), &scenario).unwrap();
    assert_eq!(p.name(), "direct");
    let mut backend = InProcess::new(&scenario).unwrap();
    let spec = &episode_set(5, 1, &scenario.task.evaluation_area)[0];
    let r = eval::run_episode(&mut backend, p.as_mut(), spec, &scenario, 1.0, 50, true).unwrap();
    assert!(r.steps > 0);
    assert_eq!(
        r.trajectory.as_ref().map(Vec::len),
        Some(r.steps as usize + 1)
    );
    // The MF loader refuses it (another controller's file).
    let net = PolicyNet::load(&path).unwrap();
    assert!(gustpilot::policy::ModelFree::new(net.clone(), &scenario.mf_limits).is_err());
    assert!(Direct::new(net, &scenario.limits, &scenario.task.reward).is_ok());
}

fn the_same_seed_trains_the_same_policy_bit_for_bit() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    run(&tiny(1), a.path());
    run(&tiny(1), b.path());
    run(&tiny(2), c.path());
    let bytes = |d: &Path| std::fs::read(d.join("policy.safetensors")).unwrap();
    assert!(
        bytes(a.path()) == bytes(b.path()),
        "same seed, other policy"
    );
    assert!(
        bytes(a.path()) != bytes(c.path()),
        "another seed, same policy"
    );
    let curve = |d: &Path| {
        std::fs::read_to_string(d.join("curve.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').skip(2).collect::<Vec<_>>().join(","))
            .collect::<Vec<_>>()
    };
    // Everything but the seconds is the same.
    assert_eq!(curve(a.path()), curve(b.path()));
}

#[test]
fn bad_settings_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = Scenario::lee_gust();
    let cases: Vec<(DirectConfig, &str)> = vec![
        (
            DirectConfig {
                eval_seed: Some(scenario.eval_seed),
                ..tiny(0)
            },
            "evaluation's own seed",
        ),
        (
            DirectConfig {
                num_envs: 0,
                ..tiny(0)
            },
            "num_envs",
        ),
        (
            DirectConfig {
                updates_per_env_step: f64::NAN,
                ..tiny(0)
            },
            "updates_per_env_step",
        ),
        (
            DirectConfig {
                area: "moon".into(),
                ..tiny(0)
            },
            "area",
        ),
    ];
    for (cfg, want) in cases {
        let out = dir.path().join("run");
        let e = train_direct(&scenario, "lee-gust", &cfg, &out, true).unwrap_err();
        assert!(matches!(e, TrainError::Config(_)), "{e}");
        assert!(e.to_string().contains(want), "{e} lacks {want}");
        assert!(!out.exists(), "nothing is written for a refused config");
    }
    // A config file with an unknown field names the file.
    let f = dir.path().join("direct.toml");
    std::fs::write(&f, "stepz = 3\n").unwrap();
    let e = DirectConfig::load(&f).unwrap_err();
    assert!(e.to_string().contains("direct.toml"), "{e}");
}
