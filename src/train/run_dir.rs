//! A run folder: its state (counters, random streams, statistics: [`TrainState`]), starting a run or
//! resuming it from the last published checkpoint, its `config.json`, and writing checkpoints
//! (`ckpt-<step>/` complete first, then published by renaming `checkpoint.json`).

use std::path::Path;

use super::error::{Result, io, json};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use serde::{Deserialize, Serialize};

use super::TrainOptions;
use super::config::TrainConfig;
use super::logs::{LossSums, truncate_csv};
use crate::agent::{Replay, Sac};
use crate::policy::ControllerChoice;
use crate::task::RunningNorm;
use crate::util::fs::write_atomic;

/// The loop's counters and random streams: everything beyond the networks and the replay that a
/// resumed run needs to continue exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// Format marker.
    pub format: String,
    /// The controller.
    pub controller: ControllerChoice,
    /// The settings the run started with.
    pub cfg: TrainConfig,
    /// Environment steps taken.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// SAC updates made.
    pub updates: u64,
    /// Targets and gust seeds.
    pub env_rng: ChaCha8Rng,
    /// Exploration, batches and the policy's noise.
    pub learn_rng: ChaCha8Rng,
    /// Observation statistics (of the six-block state).
    pub norm: RunningNorm,
    /// The step of the next checkpoint.
    pub next_checkpoint: u64,
    /// The step of the next periodic evaluation.
    pub next_eval: u64,
    /// Best periodic evaluation so far: (success rate, mean reward).
    pub best_eval: Option<(f64, f64)>,
    /// Wall time spent in the loop, s (all invocations).
    pub wall_s: f64,
    /// Whether the replay file is part of the checkpoint.
    pub with_replay: bool,
    /// Loss sums of the `losses.csv` row in progress.
    pub loss_acc: LossSums,
    /// Updates summed in `loss_acc`.
    pub loss_n: u64,
    /// The scenario's name or file, as given.
    pub scenario: String,
    /// The vehicle limits of the run (the MF action bounds).
    pub limits: crate::control::ControlLimits,
    /// What the agent carries into the next episode (the LB taus under `lb_taus = "carry"`), as
    /// of this checkpoint.
    #[serde(default)]
    pub carried: Option<[f64; 9]>,
}

pub(super) const STATE_FORMAT: &str = "gustpilot-train/1";

pub(super) static TORCH_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The pointer to the newest complete checkpoint.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct Pointer {
    pub(super) dir: String,
    pub(super) step: u64,
}

/// The networks, optimisers and replay of a run, with its state.
pub(super) type Learner = (TrainState, Sac, Replay);

/// Resumes the run in `opts.out` from its last published checkpoint (`pointer_path`): the state, the
/// networks and the replay; the CSV rows written after the checkpoint are dropped.
pub(super) fn resume(
    opts: &TrainOptions,
    pointer_path: &Path,
    obs_dim: usize,
    low: &[f32],
    high: &[f32],
) -> Result<Learner> {
    let out = &opts.out;
    let act_dim = low.len();
    let what = || format!("reading {}", pointer_path.display());
    let bytes = std::fs::read(pointer_path).map_err(io(what()))?;
    let p: Pointer = serde_json::from_slice(&bytes).map_err(json(what()))?;
    let dir = out.join(&p.dir);
    let st = read_state(&dir.join("state.json"))?;
    if st.format != STATE_FORMAT {
        refuse!(
            "{}: format {}, expected {STATE_FORMAT}",
            dir.display(),
            st.format
        );
    }
    if st.controller != opts.controller {
        refuse!(
            "{} holds a {} run, not {}",
            out.display(),
            st.controller.name(),
            opts.controller.name()
        );
    }
    let preset = crate::scenario::Preset::from_name;
    let same_scenario = st.scenario == opts.scenario_name
        || matches!(
            (preset(&st.scenario), preset(&opts.scenario_name)),
            (Some(a), Some(b)) if a == b
        );
    if !same_scenario {
        refuse!(
            "{} was trained in scenario `{}`, not `{}`: resume it with --scenario {}",
            out.display(),
            st.scenario,
            opts.scenario_name,
            st.scenario
        );
    }
    st.norm.validate(obs_dim)?;
    tch::set_num_threads(st.cfg.threads as i32);
    let mut sac = Sac::new(obs_dim, low, high, st.cfg.sac_per_decision())?;
    sac.load(&dir.join("agent.safetensors"))?;
    let mut replay = Replay::new(st.cfg.sac.replay_capacity, obs_dim, act_dim);
    let replay_file = dir.join("replay.bin");
    if st.with_replay && replay_file.exists() {
        replay.load(&replay_file)?;
    } else {
        // A checkpoint copied without its (large) replay file still resumes: the networks,
        // optimisers, statistics and counters go on; the buffer refills from here.
        tracing::warn!(
            "the checkpoint has no replay file: resuming with an empty buffer (not bit-exact)"
        );
    }
    // The settings of the run stay; only the length may be extended.
    let mut st = st;
    if opts.cfg.steps != st.cfg.steps {
        tracing::info!(
            from = st.cfg.steps,
            to = opts.cfg.steps,
            "changing the run length"
        );
        st.cfg.steps = opts.cfg.steps;
    }
    for (file, col) in [("episodes.csv", 1), ("losses.csv", 0), ("eval.csv", 0)] {
        truncate_csv(&out.join(file), col, st.step)?;
    }
    tracing::info!(step = st.step, episodes = st.episodes, dir = %dir.display(), "resuming");
    Ok((st, sac, replay))
}

/// Starts a new run in `opts.out` (refused if it already holds one): networks from the seed, an
/// empty replay, fresh counters and random streams.
pub(super) fn start(
    opts: &TrainOptions,
    pointer_path: &Path,
    obs_dim: usize,
    low: &[f32],
    high: &[f32],
) -> Result<Learner> {
    let out = &opts.out;
    let act_dim = low.len();
    let scenario = &opts.scenario;
    if pointer_path.exists() {
        refuse!(
            "{} already holds a run; pass --resume to continue it or choose another --out",
            out.display()
        );
    }
    for f in ["episodes.csv", "losses.csv", "eval.csv"] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let cfg = opts.cfg.clone();
    cfg.validate()?;
    tch::set_num_threads(cfg.threads as i32);
    let sac = {
        // torch's generator is global: hold it while seeding and drawing the initial weights,
        // so runs started side by side (tests) still start from their own seed's networks.
        let _guard = TORCH_INIT
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        tch::manual_seed(cfg.seed as i64);
        Sac::new(obs_dim, low, high, cfg.sac_per_decision())?
    };
    let replay = Replay::new(cfg.sac.replay_capacity, obs_dim, act_dim);
    let mut env_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    env_rng.set_stream(1);
    let mut learn_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    learn_rng.set_stream(2);
    let st = TrainState {
        format: STATE_FORMAT.into(),
        controller: opts.controller,
        next_checkpoint: cfg.checkpoint_every,
        next_eval: if cfg.eval_every > 0 {
            cfg.eval_every
        } else {
            u64::MAX
        },
        cfg,
        step: 0,
        episodes: 0,
        updates: 0,
        env_rng,
        learn_rng,
        norm: RunningNorm::new(obs_dim),
        best_eval: None,
        wall_s: 0.0,
        with_replay: false,
        loss_acc: LossSums::default(),
        loss_n: 0,
        scenario: opts.scenario_name.clone(),
        limits: opts.controller.limits(scenario).clone(),
        carried: None,
    };
    Ok((st, sac, replay))
}

/// Writes the run's `config.json`: the controller, the scenario, the settings, the task, the limits.
pub(super) fn write_config(opts: &TrainOptions, cfg: &TrainConfig) -> Result<()> {
    let out = &opts.out;
    let scenario = &opts.scenario;
    let mut config_json = serde_json::json!({
        "controller": opts.controller.name(),
        "scenario": opts.scenario_name,
        "train": cfg,
        "task": scenario.task,
        "limits": opts.controller.limits(scenario),
    });
    if let Some(o) = config_json.as_object_mut() {
        o.insert("gustpilot".into(), env!("CARGO_PKG_VERSION").into());
    }
    write_atomic(
        &out.join("config.json"),
        serde_json::to_string_pretty(&config_json)
            .map_err(json("encoding config.json"))?
            .as_bytes(),
    )?;

    Ok(())
}

pub(super) fn checkpoint(
    out: &Path,
    st: &mut TrainState,
    sac: &Sac,
    replay: &Replay,
    cfg: &TrainConfig,
) -> Result<()> {
    let name = format!("ckpt-{:09}", st.step);
    let dir = out.join(&name);
    std::fs::create_dir_all(&dir).map_err(io(format!("creating {}", dir.display())))?;
    sac.save(&dir.join("agent.safetensors"))?;
    st.with_replay = cfg.checkpoint_replay;
    if st.with_replay {
        replay.save(&dir.join("replay.bin"))?;
    }
    write_atomic(
        &dir.join("state.json"),
        serde_json::to_string(st)
            .map_err(json("encoding state.json"))?
            .as_bytes(),
    )?;
    let ptr = Pointer {
        dir: name.clone(),
        step: st.step,
    };
    write_atomic(
        &out.join("checkpoint.json"),
        serde_json::to_string_pretty(&ptr)
            .map_err(json("encoding checkpoint.json"))?
            .as_bytes(),
    )?;
    // Older checkpoints go once the new one is published.
    if let Ok(entries) = std::fs::read_dir(out) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("ckpt-") && n != name {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    tracing::info!(step = st.step, dir = %dir.display(), "checkpoint");
    Ok(())
}

/// A checkpoint's `state.json`. Settings added since a run was saved take the value that reproduces
/// how that run trained, not today's default: `sac.unit_actions` is off for runs saved before it
/// existed.
pub(super) fn read_state(path: &Path) -> Result<TrainState> {
    let bytes = std::fs::read(path).map_err(io(format!("reading {}", path.display())))?;
    let mut v: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(json(format!("parsing {}", path.display())))?;
    legacy_settings(&mut v);
    serde_json::from_value(v).map_err(json(format!("parsing {}", path.display())))
}

/// Fills in, on a stored `state.json`, the settings its run trained with before they existed.
pub(super) fn legacy_settings(state: &mut serde_json::Value) {
    if let Some(sac) = state
        .pointer_mut("/cfg/sac")
        .and_then(serde_json::Value::as_object_mut)
    {
        sac.entry("unit_actions")
            .or_insert(serde_json::Value::Bool(false));
    }
}
