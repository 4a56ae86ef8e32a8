//! `gustpilot train` end to end, small: a run stopped half-way and resumed ends bit for bit where
//! the uninterrupted run ends (networks, optimisers, statistics, logs), and `export` writes a policy
//! file that `fly`/`eval` load and that flies the task.
#![cfg(feature = "train")]

use std::path::Path;

use gustpilot::agent::SacConfig;
use gustpilot::env::{Backend, InProcess};
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{
    ControllerChoice, LbAgent, Learned, LearningBased, ModelFree, Policy, TauStart,
};
use gustpilot::scenario::Scenario;
use gustpilot::train::{Teacher, TrainConfig, TrainError, TrainOptions, WarmStart, export, train};

fn opts(controller: ControllerChoice, out: &Path, resume: bool, stop: Option<u64>) -> TrainOptions {
    opts_taus(controller, out, resume, stop, TauStart::Nominal)
}

fn opts_taus(
    controller: ControllerChoice,
    out: &Path,
    resume: bool,
    stop: Option<u64>,
    lb_taus: TauStart,
) -> TrainOptions {
    TrainOptions {
        controller,
        scenario: Scenario::paper_literal(),
        scenario_name: "paper".into(),
        cfg: TrainConfig {
            steps: 700,
            seed: 3,
            threads: 1,
            checkpoint_every: 200,
            checkpoint_replay: true,
            eval_every: 300,
            eval_episodes: 2,
            eval_seed: 7,
            log_every: 50,
            lb_taus,
            curriculum: Default::default(),
            warm_start: Default::default(),
            decision_steps: 1,
            sac: SacConfig {
                hidden: vec![16, 16],
                batch: 32,
                replay_capacity: 5000,
                initial_random_steps: 100,
                ..Default::default()
            },
        },
        out: out.to_path_buf(),
        resume,
        stop_after: stop,
        progress: false,
        stop: None,
    }
}

fn run(o: &TrainOptions) -> gustpilot::train::TrainSummary {
    let scenario = o.scenario.clone();
    let mut factory =
        || -> Result<Box<dyn Backend>, TrainError> { Ok(Box::new(InProcess::new(&scenario)?)) };
    train(o, &mut factory).unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_resumed_run_ends_bit_for_bit_where_the_uninterrupted_run_ends() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let full = run(&opts(ControllerChoice::Lb, &a, false, None));
    assert!(full.finished && full.steps >= 700, "{full:?}");
    assert_eq!(
        full.updates,
        full.steps - 100,
        "one update per step after the random ones"
    );

    let first = run(&opts(ControllerChoice::Lb, &b, false, Some(350)));
    assert!(
        !first.finished && first.steps >= 350 && first.steps < 700,
        "{first:?}"
    );
    // Without --resume, an existing run is refused.
    let scenario = Scenario::paper_literal();
    let mut factory =
        || -> Result<Box<dyn Backend>, TrainError> { Ok(Box::new(InProcess::new(&scenario)?)) };
    let e = train(&opts(ControllerChoice::Lb, &b, false, None), &mut factory).unwrap_err();
    assert!(format!("{e:#}").contains("--resume"), "{e:#}");
    // A copy of the stopped run without its replay file (as a repository keeps a checkpoint) still
    // resumes and finishes, from an empty buffer.
    let c = dir.path().join("c");
    copy_dir(&b, &c);
    for e in std::fs::read_dir(&c).unwrap() {
        let p = e.unwrap().path().join("replay.bin");
        if p.exists() {
            std::fs::remove_file(p).unwrap();
        }
    }
    let from_empty = run(&opts(ControllerChoice::Lb, &c, true, None));
    assert!(
        from_empty.finished && from_empty.steps >= 700,
        "{from_empty:?}"
    );
    // A torn row, as a kill mid-write leaves it, is dropped on resume.
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(b.join("episodes.csv"))
        .unwrap();
    std::io::Write::write_all(&mut f, b"99,99999,3,1.0,succ").unwrap();
    drop(f);
    let second = run(&opts(ControllerChoice::Lb, &b, true, None));
    assert_eq!(
        (second.steps, second.episodes, second.updates),
        (full.steps, full.episodes, full.updates)
    );

    for f in ["episodes.csv", "losses.csv", "eval.csv"] {
        assert_eq!(read(&a.join(f)), read(&b.join(f)), "{f} differs");
    }
    let pa = read(&a.join("checkpoint.json"));
    let pb = read(&b.join("checkpoint.json"));
    assert_eq!(pa, pb);
    let ckpt: serde_json::Value = serde_json::from_str(&pa).unwrap();
    let d = ckpt["dir"].as_str().unwrap();
    let sorted = |p: std::path::PathBuf| {
        let mut v = tch::Tensor::read_safetensors(p).unwrap();
        v.sort_by(|x, y| x.0.cmp(&y.0));
        v
    };
    let ta = sorted(a.join(d).join("agent.safetensors"));
    let tb = sorted(b.join(d).join("agent.safetensors"));
    assert_eq!(ta.len(), tb.len());
    for ((na, x), (nb, y)) in ta.iter().zip(&tb) {
        assert_eq!(na, nb);
        assert!(x.equal(y), "{na} differs");
    }
    assert_eq!(
        std::fs::read(a.join(d).join("replay.bin")).unwrap(),
        std::fs::read(b.join(d).join("replay.bin")).unwrap()
    );
    // Only the newest checkpoint is kept.
    let ckpts = std::fs::read_dir(&b)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("ckpt-")
        })
        .count();
    assert_eq!(ckpts, 1);
    assert!(b.join("training_curve.svg").exists());
    assert!(b.join("best.safetensors").exists());

    // Export: a file the flying side loads, equal to the run's own latest export, that flies.
    let dest = dir.path().join("lb.safetensors");
    let net = export(&b, false, &dest).unwrap();
    let loaded = PolicyNet::load(&dest).unwrap();
    assert_eq!(loaded.obs_dim(), 276);
    assert_eq!(loaded.act_dim(), 9);
    assert_eq!(
        net.metadata.get("steps").map(String::as_str),
        Some(full.steps.to_string().as_str())
    );
    let latest = PolicyNet::load(&b.join("policy.safetensors")).unwrap();
    assert_eq!(latest.to_bytes().unwrap(), loaded.to_bytes().unwrap());
    let mut lb = LearningBased::new(loaded, &Scenario::paper_literal().limits).unwrap();
    let mut env = InProcess::new(&Scenario::paper_literal()).unwrap();
    let mut obs = env.reset([0.0, 0.0, 3.0], 1).unwrap();
    lb.reset(&obs, [10.0, 5.0, 6.0]);
    for _ in 0..50 {
        let cmd = lb.act(&obs, [10.0, 5.0, 6.0], 0.05);
        obs = env.step(&cmd).unwrap();
        assert!(obs.pos.iter().all(|v| v.is_finite()));
    }
}

/// The taus a checkpoint carries into the next episode (`state.json`'s `carried`).
fn carried_taus(run: &Path) -> Option<Vec<f64>> {
    let ptr: serde_json::Value = serde_json::from_str(&read(&run.join("checkpoint.json"))).unwrap();
    let state: serde_json::Value = serde_json::from_str(&read(
        &run.join(ptr["dir"].as_str().unwrap()).join("state.json"),
    ))
    .unwrap();
    state["carried"]
        .as_array()
        .map(|a| a.iter().map(|v| v.as_f64().unwrap()).collect::<Vec<f64>>())
}

/// A run of `setting` in `dir/a`, and the same run in `dir/b` stopped at 350 steps and resumed
/// with `resume_with` on the command line: the resumed run keeps its own setting and ends bit for
/// bit where the uninterrupted one ends (logs and the carried taus). Returns (a, b).
fn stop_and_resume(
    dir: &Path,
    setting: TauStart,
    resume_with: TauStart,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let (a, b) = (dir.join("a"), dir.join("b"));
    let full = run(&opts_taus(ControllerChoice::Lb, &a, false, None, setting));
    let first = run(&opts_taus(
        ControllerChoice::Lb,
        &b,
        false,
        Some(350),
        setting,
    ));
    assert!(!first.finished, "{first:?}");
    // The stopped run's checkpoint holds taus that have moved away from the nominal poles (unless
    // its last episode failed and the setting sends the next one back to nominal).
    let mid = carried_taus(&b).expect("a carry run checkpoints its taus");
    let nominal = [2.5, 1.0, 0.875];
    let last_failed = read(&b.join("episodes.csv"))
        .lines()
        .last()
        .is_some_and(|l| l.contains(",failure,"));
    if setting == TauStart::Carry || !last_failed {
        assert!(
            mid.iter()
                .enumerate()
                .any(|(i, t)| (t - nominal[i % 3]).abs() > 1e-6),
            "{mid:?}"
        );
    }
    let second = run(&opts_taus(
        ControllerChoice::Lb,
        &b,
        true,
        None,
        resume_with,
    ));
    assert_eq!(
        (second.steps, second.episodes, second.updates),
        (full.steps, full.episodes, full.updates)
    );
    for f in ["episodes.csv", "losses.csv", "eval.csv"] {
        assert_eq!(read(&a.join(f)), read(&b.join(f)), "{f} differs");
    }
    assert_eq!(carried_taus(&a), carried_taus(&b));
    (a, b)
}

#[test]
fn an_lb_run_that_carries_its_taus_resumes_bit_for_bit_and_its_policy_flies_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = stop_and_resume(dir.path(), TauStart::Carry, TauStart::Nominal);
    // The same seed without carrying flies other episodes.
    let c = dir.path().join("c");
    run(&opts_taus(
        ControllerChoice::Lb,
        &c,
        false,
        None,
        TauStart::Nominal,
    ));
    assert_eq!(carried_taus(&c), None);
    assert_ne!(read(&a.join("episodes.csv")), read(&c.join("episodes.csv")));

    // The exported policy says how it was trained, and flies that way: in order.
    let net = export(&b, false, &dir.path().join("lb.safetensors")).unwrap();
    assert_eq!(
        net.metadata.get(TauStart::METADATA_KEY).map(String::as_str),
        Some("carry")
    );
    let lb = LearningBased::new(net, &Scenario::paper_literal().limits).unwrap();
    assert!(lb.sequential());
    let plain = PolicyNet::load(&c.join("policy.safetensors")).unwrap();
    assert_eq!(
        plain
            .metadata
            .get(TauStart::METADATA_KEY)
            .map(String::as_str),
        Some("nominal")
    );
    assert!(
        !LearningBased::new(plain, &Scenario::paper_literal().limits)
            .unwrap()
            .sequential()
    );
}

#[test]
fn an_lb_run_that_carries_its_taus_until_a_failure_resumes_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = stop_and_resume(dir.path(), TauStart::CarryUntilFailure, TauStart::Carry);
    // The checkpoint after the last episode holds the nominal poles exactly when it failed.
    let episodes = read(&a.join("episodes.csv"));
    let last_failed = episodes.lines().last().unwrap().contains(",failure,");
    let nominal = gustpilot::control::PolePlacementPid::nominal().taus();
    assert_eq!(
        carried_taus(&a).unwrap() == nominal.to_vec(),
        last_failed,
        "{episodes}"
    );
    // Failures there were, so plain `carry` with the same seed flies other episodes.
    assert!(episodes.matches(",failure,").count() > 1, "{episodes}");
    let c = dir.path().join("c");
    run(&opts_taus(
        ControllerChoice::Lb,
        &c,
        false,
        None,
        TauStart::Carry,
    ));
    assert_ne!(episodes, read(&c.join("episodes.csv")));
    let net = export(&a, false, &dir.path().join("lb.safetensors")).unwrap();
    assert_eq!(
        net.metadata.get(TauStart::METADATA_KEY).map(String::as_str),
        Some("carry-until-failure")
    );
    assert!(
        LearningBased::new(net.clone(), &Scenario::paper_literal().limits)
            .unwrap()
            .sequential()
    );

    // `eval` flies it as trained: back to nominal after a failed episode, not on as under `carry`.
    let scenario = Scenario::paper_literal();
    let episodes = gustpilot::eval::evaluation_episodes(&scenario, Some(6));
    let direct = |setting| {
        gustpilot::eval::run_parallel(
            &episodes,
            &scenario,
            1,
            |_| false,
            || {
                let agent = LbAgent::with_tau_start(&scenario.limits, setting);
                Ok((
                    InProcess::new(&scenario)?,
                    Learned::with_agent(net.clone(), agent)?,
                ))
            },
            || {},
        )
        .unwrap()
    };
    let rows = |r: &[gustpilot::eval::EpisodeResult]| {
        r.iter()
            .map(|e| (e.steps, e.outcome, e.total_reward.to_bits()))
            .collect::<Vec<_>>()
    };
    let until_failure = direct(TauStart::CarryUntilFailure);
    assert!(
        until_failure[..5]
            .iter()
            .any(|e| e.outcome == gustpilot::task::Outcome::Failure),
        "{:?}",
        rows(&until_failure)
    );
    assert_ne!(rows(&until_failure), rows(&direct(TauStart::Carry)));
    let bar = indicatif::ProgressBar::hidden();
    let runner = gustpilot::eval::run::Runner {
        threads: 2,
        over_mavlink: false,
        link_faults: Default::default(),
        bar: &bar,
    };
    let via_cli = gustpilot::eval::run::evaluate(
        &scenario,
        ControllerChoice::Lb,
        Some(&dir.path().join("lb.safetensors")),
        &episodes,
        &runner,
        |_| false,
    )
    .unwrap();
    assert_eq!(rows(&via_cli), rows(&until_failure));
}

#[test]
fn carrying_taus_is_refused_for_the_model_free_controller() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = Scenario::paper_literal();
    let mut factory =
        || -> Result<Box<dyn Backend>, TrainError> { Ok(Box::new(InProcess::new(&scenario)?)) };
    let o = opts_taus(
        ControllerChoice::Mf,
        &dir.path().join("mf"),
        false,
        None,
        TauStart::Carry,
    );
    let e = train(&o, &mut factory).unwrap_err();
    assert!(format!("{e:#}").contains("LB controller only"), "{e:#}");
}

#[test]
fn a_model_free_v2_run_trains_and_exports_within_its_action_limits() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mf");
    let mut o = opts(ControllerChoice::Mf, &out, false, None);
    o.cfg.steps = 300;
    o.cfg.eval_every = 0;
    // SAC v2 through the whole loop (checkpoint, export) too.
    o.cfg.sac.variant = gustpilot::agent::Variant::V2;
    let s = run(&o);
    assert!(s.finished);
    let losses = read(&out.join("losses.csv"));
    let last = losses.lines().last().unwrap();
    let alpha: f64 = last.split(',').nth(7).unwrap().parse().unwrap();
    assert!(alpha != 0.2 && alpha > 0.0, "v2 tunes alpha: {last}");
    let dest = dir.path().join("mf.safetensors");
    export(&out, false, &dest).unwrap();
    let net = PolicyNet::load(&dest).unwrap();
    let lim = Scenario::paper_literal().limits;
    assert_eq!((net.obs_dim(), net.act_dim()), (114, 3));
    assert!((f64::from(net.action_low[2]) - lim.min_thrust_n()).abs() < 1e-4);
    assert!((f64::from(net.action_high[2]) - lim.max_thrust_n()).abs() < 1e-4);
    ModelFree::new(net, &lim).unwrap();
    // Export of a folder that is not a run names what is missing.
    let e = export(dir.path(), false, &dest).unwrap_err();
    assert!(format!("{e:#}").contains("checkpoint.json"), "{e:#}");
}

/// A warm start by the scripted schedule: the teacher flies the first steps, the actor is cloned
/// from it and the critics fitted, then SAC goes on; the run resumes bit for bit across the warm
/// start's end; MF refuses a teacher.
#[test]
fn a_warm_start_clones_the_script_then_trains_and_resumes_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let with_ws = |out: &Path, stop: Option<u64>, resume: bool| {
        let mut o = opts(ControllerChoice::Lb, out, resume, stop);
        o.cfg.warm_start = WarmStart {
            teacher: Teacher::LbScript,
            steps: 300,
            noise: 0.0,
            clone_updates: 200,
            critic_updates: 40,
            reset_optimizer: true,
        };
        o
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let full = run(&with_ws(&a, None, false));
    assert!(full.finished, "{full:?}");
    // No SAC update while the teacher flies: the critic-only updates, then one per later step.
    assert_eq!(full.updates, 40 + (full.steps - 300), "{full:?}");
    let report: serde_json::Value =
        serde_json::from_str(&read(&a.join("warm_start.json"))).unwrap();
    assert_eq!(report["step"], 300);
    assert_eq!(report["transitions"], 300);
    let (first, last) = (
        report["clone_loss_first"].as_f64().unwrap(),
        report["clone_loss_last"].as_f64().unwrap(),
    );
    assert!(last < 0.5 * first, "cloning did not fit: {first} -> {last}");
    let cloned = PolicyNet::load(&a.join("cloned.safetensors")).unwrap();
    assert_eq!((cloned.obs_dim(), cloned.act_dim()), (276, 9));

    // Stopped before the warm start's end and resumed: the same run.
    run(&with_ws(&b, Some(150), false));
    let second = run(&with_ws(&b, None, true));
    assert_eq!((second.steps, second.updates), (full.steps, full.updates));
    for f in ["episodes.csv", "losses.csv", "eval.csv", "warm_start.json"] {
        assert_eq!(read(&a.join(f)), read(&b.join(f)), "{f} differs");
    }
    let bytes = |p: &Path| std::fs::read(p.join("cloned.safetensors")).unwrap();
    assert_eq!(bytes(&a), bytes(&b), "the clones differ");

    let mut mf = with_ws(&dir.path().join("mf"), None, false);
    mf.controller = ControllerChoice::Mf;
    let scenario = Scenario::paper_literal();
    let mut factory =
        || -> Result<Box<dyn Backend>, TrainError> { Ok(Box::new(InProcess::new(&scenario)?)) };
    let e = train(&mf, &mut factory).unwrap_err();
    assert!(format!("{e:#}").contains("LB controller only"), "{e:#}");
}

/// The decisions of a run deciding every `k` steps: the step count at the end of each, from
/// its episode lengths (every episode starts with a decision).
fn decision_ends(run: &Path, k: u64) -> Vec<u64> {
    let mut ends = Vec::new();
    let mut at = 0;
    for line in read(&run.join("episodes.csv")).lines().skip(1) {
        let steps: u64 = line.split(',').nth(2).unwrap().parse().unwrap();
        let mut left = steps;
        while left > 0 {
            let n = left.min(k);
            at += n;
            left -= n;
            ends.push(at);
        }
    }
    ends
}

#[test]
fn a_run_deciding_every_k_steps_updates_once_per_decision_and_resumes_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let k = 5;
    let every_k = |out: &Path, stop: Option<u64>, resume: bool| {
        let mut o = opts(ControllerChoice::Lb, out, resume, stop);
        o.cfg.decision_steps = k as u32;
        o
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let full = run(&every_k(&a, None, false));
    assert!(full.finished, "{full:?}");
    let ends = decision_ends(&a, k);
    assert_eq!(ends.last().copied(), Some(full.steps));
    // One update per decision once the exploration is over (100 steps) and the replay holds a
    // batch (32 transitions: one per decision).
    let updates = ends
        .iter()
        .enumerate()
        .filter(|&(i, &end)| end > 100 && i + 1 >= 32)
        .count() as u64;
    assert_eq!(full.updates, updates, "{full:?}");
    assert!(full.updates < full.steps / 4, "{full:?}");
    // The policy file says how often it decides; a controller built from it holds that long.
    let net = PolicyNet::load(&a.join("policy.safetensors")).unwrap();
    assert_eq!(net.metadata["decision_steps"], "5");
    let lb = LearningBased::new(net, &Scenario::paper_literal().limits).unwrap();
    assert_eq!(lb.decision_hold().every(), 5);

    run(&every_k(&b, Some(350), false));
    let second = run(&every_k(&b, None, true));
    assert_eq!((second.steps, second.updates), (full.steps, full.updates));
    for f in ["episodes.csv", "losses.csv", "eval.csv"] {
        assert_eq!(read(&a.join(f)), read(&b.join(f)), "{f} differs");
    }
}
