//! `gustpilot._core`: the Python package's extension module. It wraps the crate's
//! [`gustpilot::gym`] envs (one vehicle, or a batch stepped in Rust with the GIL released), the
//! scenario's episode sets, the policy file's forward pass and the trajectory plot. The Gymnasium
//! classes around them are Python (`python/gustpilot/`); nothing here decides an episode rule.
//!
//! Errors: the crate's error text, as `ValueError` (bad input: a wrong shape, a non-finite action, an
//! unknown name, a broken scenario file), `gustpilot.ResetNeeded` (a step with no episode running) or
//! `RuntimeError` (the vehicle or its link). A Rust panic becomes `pyo3_runtime.PanicException`; none
//! aborts the interpreter.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Mutex;

use gustpilot::gym::{
    Area, AutoReset, GymError, GymOptions, GymTask, TaskEnv, VecTaskEnv, Vehicle,
};
use gustpilot::policy::net::PolicyNet;
use gustpilot::scenario::{Preset, Scenario};
use gustpilot::task::{
    Outcome, TargetArea, direct_field_names, episode_set as task_episode_set, lb_field_names,
    mf_field_names,
};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(
    _core,
    ResetNeeded,
    PyRuntimeError,
    "A step with no episode running: before the first reset, or after the episode ended."
);

fn to_py(e: GymError) -> PyErr {
    let text = e.to_string();
    match e {
        GymError::NeedsReset(_) => ResetNeeded::new_err(text),
        GymError::Env(_) => PyRuntimeError::new_err(text),
        _ => PyValueError::new_err(text),
    }
}

fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn load_scenario(scenario: &str) -> PyResult<Scenario> {
    Scenario::load(scenario).map_err(value_err)
}

fn options(
    task: &str,
    area: &str,
    d_reached: Option<f64>,
    max_steps: Option<u32>,
) -> PyResult<GymOptions> {
    Ok(GymOptions {
        task: task.parse().map_err(to_py)?,
        area: area.parse().map_err(to_py)?,
        d_reached_m: d_reached,
        max_steps,
    })
}

/// The outcome's code in the vector env's arrays (0 running, 1 success, 2 failure, 3 truncated).
fn outcome_code(o: Outcome) -> i8 {
    match o {
        Outcome::Running => 0,
        Outcome::Success => 1,
        Outcome::Failure => 2,
        Outcome::Truncated => 3,
    }
}

/// A poisoned lock means a panic in an earlier call: say so instead of panicking again.
fn lock<T>(m: &Mutex<T>) -> PyResult<std::sync::MutexGuard<'_, T>> {
    m.lock().map_err(|_| {
        PyRuntimeError::new_err("this env panicked in an earlier call and cannot be used again")
    })
}

fn episode_dict<'py>(py: Python<'py>, env: &TaskEnv) -> PyResult<Bound<'py, PyDict>> {
    let ep = env.episode();
    let d = PyDict::new(py);
    d.set_item("target", ep.target.to_vec())?;
    d.set_item("steps", ep.steps)?;
    d.set_item("total_reward", ep.total_reward)?;
    d.set_item("positive_steps", ep.positive_steps)?;
    d.set_item("distance", ep.distance_m)?;
    d.set_item("closest", ep.closest_m)?;
    d.set_item("outcome", ep.outcome.as_str())?;
    let v = env.vehicle();
    d.set_item("position", v.pos.to_vec())?;
    d.set_item("velocity", v.vel.to_vec())?;
    d.set_item("wind", env.wind().map(|w| w.to_vec()))?;
    Ok(d)
}

/// A step's (observation, reward, terminated, truncated, outcome, distance).
type StepTuple<'py> = (
    Bound<'py, PyArray1<f64>>,
    f64,
    bool,
    bool,
    &'static str,
    f64,
);

/// One vehicle on the waypoint task (`gustpilot.WaypointEnv` wraps it).
#[pyclass(module = "gustpilot._core")]
struct Env {
    inner: Mutex<TaskEnv>,
    obs_dim: usize,
}

#[pymethods]
impl Env {
    /// `backend`: "inprocess", or "mavlink" with `sim_bin` (the `gustpilot` binary to start in
    /// lockstep) or `address` (where a running lockstep vehicle sends its offboard link).
    #[new]
    #[pyo3(signature = (scenario, task, area, d_reached=None, max_steps=None, backend="inprocess", sim_bin=None, address=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: &str,
        task: &str,
        area: &str,
        d_reached: Option<f64>,
        max_steps: Option<u32>,
        backend: &str,
        sim_bin: Option<PathBuf>,
        address: Option<&str>,
    ) -> PyResult<Self> {
        let sc = load_scenario(scenario)?;
        let opts = options(task, area, d_reached, max_steps)?;
        let vehicle = match (backend, sim_bin, address) {
            ("inprocess", None, None) => None,
            ("inprocess", _, _) => {
                return Err(PyValueError::new_err(
                    "sim_bin and address are for backend=\"mavlink\"",
                ));
            }
            ("mavlink", _, Some(a)) => {
                Some(Vehicle::Connect(a.parse::<SocketAddr>().map_err(|e| {
                    PyValueError::new_err(format!("address `{a}`: {e} (expected IP:PORT)"))
                })?))
            }
            ("mavlink", Some(exe), None) => Some(Vehicle::Spawn { exe }),
            ("mavlink", None, None) => {
                return Err(PyValueError::new_err(
                    "backend=\"mavlink\" needs sim_bin (the gustpilot binary) or address",
                ));
            }
            (other, _, _) => {
                return Err(PyValueError::new_err(format!(
                    "unknown backend `{other}`; expected one of inprocess, mavlink"
                )));
            }
        };
        let env = py
            .detach(|| match &vehicle {
                None => TaskEnv::in_process(&sc, &opts),
                Some(v) => TaskEnv::over_mavlink(&sc, &opts, v),
            })
            .map_err(to_py)?;
        Ok(Self {
            obs_dim: env.obs_dim(),
            inner: Mutex::new(env),
        })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The action box: (low, high).
    #[getter]
    fn action_bounds(&self) -> PyResult<(Vec<f64>, Vec<f64>)> {
        let g = lock(&self.inner)?;
        let (lo, hi) = g.action_bounds();
        Ok((lo.to_vec(), hi.to_vec()))
    }

    /// The episode rules: (d_reached, max_steps).
    #[getter]
    fn rules(&self) -> PyResult<(f64, u32)> {
        let g = lock(&self.inner)?;
        Ok((g.rules().d_reached, g.rules().max_steps))
    }

    /// Restarts the episode stream from `seed`.
    fn seed(&self, seed: u64) -> PyResult<()> {
        lock(&self.inner)?.seed(seed);
        Ok(())
    }

    /// Starts the next episode of the stream, or the one named by `target` and `gust_seed`.
    #[pyo3(signature = (target=None, gust_seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        target: Option<[f64; 3]>,
        gust_seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let episode = match (target, gust_seed) {
            (Some(t), Some(g)) => Some((t, g)),
            (None, None) => None,
            _ => {
                return Err(PyValueError::new_err(
                    "an episode is named by both target and gust_seed",
                ));
            }
        };
        let mut obs = vec![0.0; self.obs_dim];
        py.detach(|| lock(&self.inner)?.reset(episode, &mut obs).map_err(to_py))?;
        Ok(PyArray1::from_vec(py, obs))
    }

    /// One step: (observation, reward, terminated, truncated, outcome, distance).
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<StepTuple<'py>> {
        let action = action.as_slice().map_err(value_err)?.to_vec();
        let mut obs = vec![0.0; self.obs_dim];
        let s = py.detach(|| lock(&self.inner)?.step(&action, &mut obs).map_err(to_py))?;
        Ok((
            PyArray1::from_vec(py, obs),
            s.reward,
            s.terminated(),
            s.truncated(),
            s.outcome.as_str(),
            s.distance_m,
        ))
    }

    /// The episode so far: target, steps, total_reward, positive_steps, distance, closest, outcome,
    /// and the vehicle's position, velocity and the wind at it (None over MAVLink).
    fn episode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        episode_dict(py, &*lock(&self.inner)?)
    }
}

/// Many vehicles stepped as one batch in Rust, the GIL released (`gustpilot.WaypointVectorEnv`
/// wraps it).
#[pyclass(module = "gustpilot._core")]
struct VecEnv {
    inner: Mutex<VecTaskEnv>,
    num_envs: usize,
    obs_dim: usize,
    act_dim: usize,
}

type BatchArrays<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<i8>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<bool>>,
);

fn batch_arrays<'py>(
    py: Python<'py>,
    b: &gustpilot::gym::BatchStep,
    n: usize,
    d: usize,
) -> PyResult<BatchArrays<'py>> {
    let obs = PyArray1::from_slice(py, &b.obs).reshape([n, d])?;
    let final_obs = PyArray1::from_slice(py, &b.final_obs).reshape([n, d])?;
    let codes: Vec<i8> = b.outcome.iter().map(|&o| outcome_code(o)).collect();
    Ok((
        obs,
        PyArray1::from_slice(py, &b.reward),
        PyArray1::from_slice(py, &b.terminated),
        PyArray1::from_slice(py, &b.truncated),
        PyArray1::from_vec(py, codes),
        PyArray1::from_slice(py, &b.distance_m),
        final_obs,
        PyArray1::from_slice(py, &b.was_reset),
    ))
}

#[pymethods]
impl VecEnv {
    /// `autoreset`: "next_step" or "same_step"; `threads`: worker threads (0: one per core).
    #[new]
    #[pyo3(signature = (scenario, task, area, num_envs, d_reached=None, max_steps=None, autoreset="next_step", threads=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: &str,
        task: &str,
        area: &str,
        num_envs: usize,
        d_reached: Option<f64>,
        max_steps: Option<u32>,
        autoreset: &str,
        threads: usize,
    ) -> PyResult<Self> {
        let sc = load_scenario(scenario)?;
        let opts = options(task, area, d_reached, max_steps)?;
        let mode: AutoReset = autoreset.parse().map_err(to_py)?;
        let v = py
            .detach(|| VecTaskEnv::in_process(&sc, &opts, num_envs, mode, threads))
            .map_err(to_py)?;
        Ok(Self {
            num_envs: v.num_envs(),
            obs_dim: v.obs_dim(),
            act_dim: v.act_dim(),
            inner: Mutex::new(v),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.act_dim
    }

    #[getter]
    fn threads(&self) -> PyResult<usize> {
        Ok(lock(&self.inner)?.threads())
    }

    /// The action box of one env: (low, high).
    #[getter]
    fn action_bounds(&self) -> PyResult<(Vec<f64>, Vec<f64>)> {
        let g = lock(&self.inner)?;
        let (lo, hi) = g.envs()[0].action_bounds();
        Ok((lo.to_vec(), hi.to_vec()))
    }

    /// The episode rules: (d_reached, max_steps).
    #[getter]
    fn rules(&self) -> PyResult<(f64, u32)> {
        let g = lock(&self.inner)?;
        let r = g.envs()[0].rules();
        Ok((r.d_reached, r.max_steps))
    }

    /// Sets every env's reach radius from the next step on (a curriculum's stage), m.
    fn set_d_reached(&self, d_reached: f64) -> PyResult<()> {
        lock(&self.inner)?.set_d_reached(d_reached).map_err(to_py)
    }

    /// Reseeds (`seeds[i]` for env i, None keeps its stream) and resets the envs where `mask` is
    /// true (all by default). Returns the batch arrays (see `step`).
    #[pyo3(signature = (seeds=None, mask=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<BatchArrays<'py>> {
        let (n, d) = (self.num_envs, self.obs_dim);
        let b = py.detach(|| {
            let mut g = lock(&self.inner)?;
            g.reset(seeds.as_deref(), mask.as_deref())
                .cloned()
                .map_err(to_py)
        })?;
        batch_arrays(py, &b, n, d)
    }

    /// One batch step with `actions` (num_envs x act_dim, float64): (observations, rewards,
    /// terminated, truncated, outcome codes (0 running, 1 success, 2 failure, 3 truncated),
    /// distances, final observations (same_step: the rows of the episodes that ended), was_reset
    /// (next_step: the rows reset instead of stepped)).
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<BatchArrays<'py>> {
        let (n, d, a) = (self.num_envs, self.obs_dim, self.act_dim);
        if actions.shape() != [n, a] {
            return Err(PyValueError::new_err(format!(
                "actions have shape {:?}; expected ({n}, {a})",
                actions.shape()
            )));
        }
        let acts = actions.as_slice().map_err(value_err)?.to_vec();
        let b = py.detach(|| {
            let mut g = lock(&self.inner)?;
            g.step(&acts).cloned().map_err(to_py)
        })?;
        batch_arrays(py, &b, n, d)
    }

    /// Env `i`'s episode so far (as `Env.episode`).
    fn episode<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let g = lock(&self.inner)?;
        let env = g
            .envs()
            .get(i)
            .ok_or_else(|| PyValueError::new_err(format!("env {i} of {}", self.num_envs)))?;
        episode_dict(py, env)
    }
}

/// A policy file (`gustpilot train`'s `policy.safetensors`): its network's deterministic action on
/// raw observations (the file standardises them as in training).
#[pyclass(module = "gustpilot._core")]
struct Policy {
    net: PolicyNet,
}

#[pymethods]
impl Policy {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        let net = PolicyNet::load(&path).map_err(value_err)?;
        Ok(Self { net })
    }

    /// `mf` or `lb`.
    #[getter]
    fn controller(&self) -> &'static str {
        self.net.kind.name()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.net.obs_dim()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.net.act_dim()
    }

    /// The file's metadata (seed, steps, scenario, decision_steps, ...).
    #[getter]
    fn metadata(&self) -> std::collections::BTreeMap<String, String> {
        self.net.metadata.clone()
    }

    /// The action for one observation.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = obs.as_slice().map_err(value_err)?;
        if x.len() != self.net.obs_dim() {
            return Err(PyValueError::new_err(format!(
                "observation has {} values; the policy takes {}",
                x.len(),
                self.net.obs_dim()
            )));
        }
        Ok(PyArray1::from_vec(py, self.net.act(x)))
    }

    /// The actions for a batch of observations (rows).
    fn act_batch<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, d) = (obs.shape()[0], obs.shape()[1]);
        if d != self.net.obs_dim() {
            return Err(PyValueError::new_err(format!(
                "observations have {d} columns; the policy takes {}",
                self.net.obs_dim()
            )));
        }
        let x = obs.as_slice().map_err(value_err)?;
        let a = self.net.act_dim();
        let mut out = vec![0.0; n * a];
        let mut scratch = self.net.scratch();
        for (row, o) in x.chunks(d).zip(out.chunks_mut(a)) {
            self.net.act_into(row, &mut scratch, o);
        }
        PyArray1::from_vec(py, out).reshape([n, a])
    }
}

fn area_dict<'py>(py: Python<'py>, a: &TargetArea) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("lo", a.lo)?;
    d.set_item("hi", a.hi)?;
    d.set_item("z_lo", a.z_lo)?;
    d.set_item("z_hi", a.z_hi)?;
    Ok(d)
}

/// What a scenario (a preset name or a TOML path) says: name, eval_seed, eval_episodes, search_seed,
/// train/eval areas and step limits, d_reached, agent_dt_s, start.
#[pyfunction]
fn scenario_info<'py>(py: Python<'py>, scenario: &str) -> PyResult<Bound<'py, PyDict>> {
    let s = load_scenario(scenario)?;
    let d = PyDict::new(py);
    d.set_item("name", &s.name)?;
    d.set_item("eval_seed", s.eval_seed)?;
    d.set_item("eval_episodes", s.eval_episodes)?;
    d.set_item("search_seed", s.baselines.search_seed)?;
    d.set_item("training_area", area_dict(py, &s.task.training_area)?)?;
    d.set_item("evaluation_area", area_dict(py, &s.task.evaluation_area)?)?;
    d.set_item("train_max_steps", s.task.train_max_steps)?;
    d.set_item("eval_max_steps", s.task.eval_max_steps)?;
    d.set_item("d_reached", s.task.eval_d_reached_m)?;
    d.set_item("agent_dt_s", s.task.agent_dt_s)?;
    d.set_item("start", s.task.start().to_vec())?;
    Ok(d)
}

/// The preset names, the default first.
#[pyfunction]
fn presets() -> Vec<&'static str> {
    Preset::ALL.map(Preset::name).to_vec()
}

/// The `n` episodes (index, target, gust seed) of `seed` on the area: those `gustpilot eval`
/// flies for that seed (default: the scenario's eval_seed and eval_episodes, on the evaluation area).
#[pyfunction]
#[pyo3(signature = (scenario, seed=None, n=None, area="eval"))]
fn episode_set(
    scenario: &str,
    seed: Option<u64>,
    n: Option<usize>,
    area: &str,
) -> PyResult<Vec<(usize, [f64; 3], u64)>> {
    let s = load_scenario(scenario)?;
    let area: Area = area.parse().map_err(to_py)?;
    Ok(task_episode_set(
        seed.unwrap_or(s.eval_seed),
        n.unwrap_or(s.eval_episodes),
        &area.targets(&s),
    )
    .into_iter()
    .map(|e| (e.index, e.target, e.gust_seed))
    .collect())
}

/// Draws trajectories (positions in the mission frame, target, reached) in the side view over the
/// scenario's wind field, as `gustpilot eval` does, into an SVG at `path`.
#[pyfunction]
fn plot_trajectories(
    path: PathBuf,
    scenario: &str,
    trajectories: Vec<(Vec<[f64; 3]>, [f64; 3], bool)>,
    caption: &str,
) -> PyResult<()> {
    let s = load_scenario(scenario)?;
    gustpilot::plot::trajectories_over_wind_svg(
        &path,
        s.plot_field().as_ref(),
        s.origin_enu,
        &trajectories,
        caption,
    )
    .map_err(|e| PyRuntimeError::new_err(format!("writing {}: {e}", path.display())))
}

/// The names of one block of `task`'s observation, in order (the state is six such blocks).
#[pyfunction]
fn observation_fields(task: &str) -> PyResult<Vec<&'static str>> {
    Ok(match task.parse::<GymTask>().map_err(to_py)? {
        GymTask::Mf => mf_field_names().to_vec(),
        GymTask::Lb => lb_field_names().to_vec(),
        GymTask::Direct => direct_field_names().to_vec(),
    })
}

/// The training curriculum's reach radius at `step` of `total_steps` (m): `gustpilot train`'s default
/// (3 m, 2 m from 25 % of the steps, 1 m from 50 %).
#[pyfunction]
fn curriculum_d_reached(step: u64, total_steps: u64) -> f64 {
    gustpilot::task::Curriculum::default().d_reached(step, total_steps)
}

/// The step rate without Python (env steps/s), the benchmark's reference for the Python boundary's
/// cost: `actions` (rows x num_envs x act_dim) cycled for `steps` steps, on the training area, from
/// Rust alone, by the same code the envs call: the batch ([`VecTaskEnv`], `threads` workers) when
/// `batch`, else one [`TaskEnv`] (num_envs = 1) reset when its episode ends.
#[pyfunction]
#[pyo3(signature = (scenario, task, actions, steps, batch=true, threads=0))]
fn rust_steps_per_s(
    py: Python<'_>,
    scenario: &str,
    task: &str,
    actions: numpy::PyReadonlyArray3<'_, f64>,
    steps: usize,
    batch: bool,
    threads: usize,
) -> PyResult<f64> {
    let sc = load_scenario(scenario)?;
    let opts = options(task, "train", None, None)?;
    let [rows, n, a] = [actions.shape()[0], actions.shape()[1], actions.shape()[2]];
    if rows == 0 || (!batch && n != 1) {
        return Err(PyValueError::new_err(
            "actions: at least one row, and one env unless batch",
        ));
    }
    let table = actions.as_slice().map_err(value_err)?.to_vec();
    py.detach(|| {
        let started;
        if batch {
            let mut v = VecTaskEnv::in_process(&sc, &opts, n, AutoReset::NextStep, threads)?;
            v.reset(Some(&vec![Some(0); n]), None)?;
            started = std::time::Instant::now();
            for k in 0..steps {
                let r = (k % rows) * n * a;
                v.step(&table[r..r + n * a])?;
            }
        } else {
            let mut env = TaskEnv::in_process(&sc, &opts)?;
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset(None, &mut obs)?;
            started = std::time::Instant::now();
            for k in 0..steps {
                let r = (k % rows) * a;
                if env.step(&table[r..r + a], &mut obs)?.outcome.is_done() {
                    env.reset(None, &mut obs)?;
                }
            }
        }
        Ok::<f64, GymError>((steps * n) as f64 / started.elapsed().as_secs_f64().max(1e-9))
    })
    .map_err(to_py)
}

/// The task names the env speaks.
#[pyfunction]
fn tasks() -> Vec<&'static str> {
    GymTask::ALL.map(GymTask::name).to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(scenario_info, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(episode_set, m)?)?;
    m.add_function(wrap_pyfunction!(plot_trajectories, m)?)?;
    m.add_function(wrap_pyfunction!(tasks, m)?)?;
    m.add_function(wrap_pyfunction!(rust_steps_per_s, m)?)?;
    m.add_function(wrap_pyfunction!(curriculum_d_reached, m)?)?;
    m.add_function(wrap_pyfunction!(observation_fields, m)?)?;
    m.add("ResetNeeded", m.py().get_type::<ResetNeeded>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
