//! The exported SAC policy: its file format and a pure-Rust forward pass (no libtorch).
//!
//! Training (with tch, behind a cargo feature) exports the deterministic part of SAC's tanh-squashed
//! Gaussian actor to one `.safetensors` file; the controller process loads it with [`PolicyNet::load`]
//! and runs [`PolicyNet::act`] / [`PolicyNet::act_into`].
//!
//! # The network
//! `state -> standardise -> [Linear -> LeakyReLU(negative_slope)] x hidden layers -> Linear = mean`,
//! then `action = low + (tanh(mean) + 1) / 2 * (high - low)` per dimension. Standardisation is
//! `x' = clip((x - obs.mean) / sqrt(obs.var + 1e-8), -10, 10)`, computed in `f64`; the layers run in
//! `f32`. The log-std head of the training actor is not exported.
//!
//! # File format `gustpilot-policy/1`
//! A single safetensors file. Tensors, all `F32`, row-major like PyTorch's `nn.Linear`
//! (weight `[out, in]`, bias `[out]`), with `h_i` the width of hidden layer `i` (`h_{-1}` = `obs_dim`)
//! and `n` the number of hidden layers (0 or more):
//!
//! | tensor                 | shape                      |
//! |------------------------|----------------------------|
//! | `actor.l{i}.weight`    | `[h_i, h_{i-1}]`, i < n    |
//! | `actor.l{i}.bias`      | `[h_i]`                    |
//! | `actor.mean.weight`    | `[act_dim, h_{n-1}]`       |
//! | `actor.mean.bias`      | `[act_dim]`                |
//! | `obs.mean`             | `[obs_dim]`                |
//! | `obs.var`              | `[obs_dim]` (all `>= 0`)   |
//! | `action.low`           | `[act_dim]`                |
//! | `action.high`          | `[act_dim]` (`>= low`)     |
//!
//! No other tensor is allowed, and every value must be finite. The safetensors `__metadata__` string
//! map holds the reserved keys `format` = `"gustpilot-policy/1"`, `controller` = `"lb"` | `"mf"`,
//! `obs_dim`, `act_dim` (decimal integers `> 0`), `hidden` (the hidden widths, comma separated, e.g.
//! `"256,256"`; empty for none) and `negative_slope` (e.g. `"0.01"`), plus any free-form provenance
//! keys (e.g. `steps`, `seed`, `scenario`, `git`), which are kept as given in
//! [`PolicyNet::metadata`]. [`PolicyNet::to_bytes`] writes deterministic bytes (keys and tensors in
//! name order); [`PolicyNet::from_bytes`] reads any valid safetensors layout (e.g. from Python's
//! `safetensors.torch.save_file`).

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensorError, SafeTensors};

use super::ControllerChoice;

/// The value of the `format` metadata key this module reads and writes.
pub const FORMAT: &str = "gustpilot-policy/1";
/// Added to `obs.var` before the square root in the standardisation.
pub const OBS_VAR_EPS: f64 = 1e-8;
/// Standardised states are clipped to `[-OBS_CLIP, OBS_CLIP]`.
pub const OBS_CLIP: f64 = 10.0;
/// The metadata keys this module owns; [`PolicyNet::metadata`] holds only the others.
pub const RESERVED_KEYS: [&str; 6] = [
    "format",
    "controller",
    "obs_dim",
    "act_dim",
    "hidden",
    "negative_slope",
];

/// What can go wrong reading or writing a policy file.
#[derive(Debug, thiserror::Error)]
pub enum PolicyFileError {
    /// Reading or writing `path` failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The bytes are not a valid safetensors container (e.g. a truncated file).
    #[error("not a valid safetensors file (truncated or corrupt?): {0}")]
    Safetensors(#[from] SafeTensorError),
    /// The container is fine but its content is not a valid policy; the message names the tensor or
    /// metadata key and what is wrong. Also returned when saving an invalid [`PolicyNet`].
    #[error("invalid policy: {0}")]
    Format(String),
}

fn format_err(msg: impl Into<String>) -> PolicyFileError {
    PolicyFileError::Format(msg.into())
}

/// A fully connected layer, `y = W x + b`, with `W` row-major `[out_dim, in_dim]` like PyTorch's.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    pub out_dim: usize,
    pub in_dim: usize,
    /// `out_dim * in_dim` values, row `o` at `weight[o * in_dim..(o + 1) * in_dim]`.
    pub weight: Vec<f32>,
    /// `out_dim` values.
    pub bias: Vec<f32>,
}

impl Linear {
    /// `y = W x + b` into the caller's buffer; allocates nothing.
    ///
    /// # Panics
    /// If `x.len() != in_dim`, `y.len() != out_dim` or the weight/bias lengths are inconsistent.
    pub fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.in_dim, "Linear::forward: input length");
        assert_eq!(y.len(), self.out_dim, "Linear::forward: output length");
        assert_eq!(
            self.weight.len(),
            self.out_dim * self.in_dim,
            "Linear weight length"
        );
        assert_eq!(self.bias.len(), self.out_dim, "Linear bias length");
        if self.in_dim == 0 {
            y.copy_from_slice(&self.bias);
            return;
        }
        for ((y, row), b) in y
            .iter_mut()
            .zip(self.weight.chunks_exact(self.in_dim))
            .zip(&self.bias)
        {
            *y = dot(row, x) + b;
        }
    }

    /// PyTorch's default `nn.Linear` init: weight and bias uniform in `±1/sqrt(in_dim)`, weights first
    /// (row-major), then the bias.
    fn random(out_dim: usize, in_dim: usize, rng: &mut SplitMix64) -> Self {
        let bound = if in_dim == 0 {
            0.0
        } else {
            1.0 / (in_dim as f32).sqrt()
        };
        let weight = (0..out_dim * in_dim).map(|_| rng.uniform(bound)).collect();
        let bias = (0..out_dim).map(|_| rng.uniform(bound)).collect();
        Linear {
            out_dim,
            in_dim,
            weight,
            bias,
        }
    }
}

/// Number of independent accumulators in [`dot`]: fixed-size chunks of this many lanes let LLVM keep
/// them in SIMD registers (the sum is reassociated by hand, which it may not do itself).
const LANES: usize = 8;

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let (a_chunks, a_rest) = a.as_chunks::<LANES>();
    let (b_chunks, b_rest) = b.as_chunks::<LANES>();
    let mut acc = [0.0f32; LANES];
    for (ca, cb) in a_chunks.iter().zip(b_chunks) {
        for ((s, &x), &y) in acc.iter_mut().zip(ca).zip(cb) {
            *s += x * y;
        }
    }
    let mut rest = 0.0f32;
    for (&x, &y) in a_rest.iter().zip(b_rest) {
        rest += x * y;
    }
    // A fixed-length sum keeps `acc` in registers (a loop with computed indices spills it).
    acc.iter().sum::<f32>() + rest
}

#[inline]
fn leaky_relu_in_place(v: &mut [f32], negative_slope: f32) {
    for x in v {
        if *x < 0.0 {
            *x *= negative_slope;
        }
    }
}

/// Reusable buffers for [`PolicyNet::act_into`], so the forward pass allocates nothing. One per
/// thread; it grows on first use if made for a smaller net (or with `Default`).
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Scratch {
    /// Buffers sized for `net`.
    pub fn new(net: &PolicyNet) -> Self {
        let mut s = Scratch::default();
        s.ensure(net.max_width());
        s
    }

    fn ensure(&mut self, width: usize) {
        if self.a.len() < width {
            self.a.resize(width, 0.0);
        }
        if self.b.len() < width {
            self.b.resize(width, 0.0);
        }
    }
}

/// The exported actor (see the module docs for the network and the file format).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyNet {
    pub kind: ControllerChoice,
    /// The hidden layers `actor.l0`, `actor.l1`, ...; each is followed by a LeakyReLU.
    pub layers: Vec<Linear>,
    /// `actor.mean`: the pre-tanh mean of the Gaussian.
    pub mean_head: Linear,
    pub negative_slope: f32,
    pub obs_mean: Vec<f32>,
    pub obs_var: Vec<f32>,
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
    /// Free-form provenance (`steps`, `seed`, `scenario`, `git`, ...), written to and read from the
    /// file's `__metadata__` as given. Never holds the [`RESERVED_KEYS`]: those are derived from the
    /// net when saving, and saving a net whose metadata uses one is an error.
    pub metadata: BTreeMap<String, String>,
}

const T_OBS_MEAN: &str = "obs.mean";
const T_OBS_VAR: &str = "obs.var";
const T_ACTION_LOW: &str = "action.low";
const T_ACTION_HIGH: &str = "action.high";
const T_MEAN_WEIGHT: &str = "actor.mean.weight";
const T_MEAN_BIAS: &str = "actor.mean.bias";

fn layer_weight_name(i: usize) -> String {
    format!("actor.l{i}.weight")
}

fn layer_bias_name(i: usize) -> String {
    format!("actor.l{i}.bias")
}

fn hidden_string(hidden: &[usize]) -> String {
    hidden
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

impl PolicyNet {
    /// Length of the (raw) state.
    pub fn obs_dim(&self) -> usize {
        self.obs_mean.len()
    }

    /// Length of the action.
    pub fn act_dim(&self) -> usize {
        self.mean_head.out_dim
    }

    /// The hidden widths, e.g. `[256, 256]`.
    pub fn hidden(&self) -> Vec<usize> {
        self.layers.iter().map(|l| l.out_dim).collect()
    }

    fn max_width(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.out_dim)
            .chain([self.obs_dim(), self.act_dim()])
            .max()
            .unwrap_or(0)
    }

    /// Buffers for [`PolicyNet::act_into`].
    pub fn scratch(&self) -> Scratch {
        Scratch::new(self)
    }

    /// Raw state (not yet standardised) -> deterministic action, each component within
    /// `[action_low, action_high]`. Allocates the result and a [`Scratch`]; use
    /// [`PolicyNet::act_into`] in loops.
    ///
    /// NaN handling: a NaN state component is treated as equal to its mean (0 after
    /// standardisation); `±inf` is clipped like any large value. The result is never NaN: should the
    /// net itself produce a NaN mean (only possible through `f32` overflow with absurd weights), that
    /// component gets the middle of its range.
    ///
    /// # Panics
    /// If `state.len() != self.obs_dim()`.
    pub fn act(&self, state: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.act_dim()];
        self.act_into(state, &mut self.scratch(), &mut out);
        out
    }

    /// [`PolicyNet::act`] into `out`, with caller-kept buffers: no allocation once `scratch` has
    /// grown to this net's size.
    ///
    /// # Panics
    /// If `state.len() != self.obs_dim()` or `out.len() != self.act_dim()`.
    pub fn act_into(&self, state: &[f64], scratch: &mut Scratch, out: &mut [f64]) {
        let obs_dim = self.obs_dim();
        assert_eq!(state.len(), obs_dim, "PolicyNet::act: state length");
        assert_eq!(out.len(), self.act_dim(), "PolicyNet::act: action length");
        scratch.ensure(self.max_width());
        self.standardize_into(state, &mut scratch.a[..obs_dim]);
        let mean = self.forward_scratch(scratch);
        for (((o, &m), &lo), &hi) in out
            .iter_mut()
            .zip(mean)
            .zip(&self.action_low)
            .zip(&self.action_high)
        {
            let t = f64::from(m).tanh();
            let t = if t.is_nan() { 0.0 } else { t };
            let (lo, hi) = (f64::from(lo), f64::from(hi));
            *o = (lo + (t + 1.0) * 0.5 * (hi - lo)).clamp(lo, hi);
        }
    }

    /// The standardised state, `clip((x - mean) / sqrt(var + 1e-8), -10, 10)` (in `f64`, stored as
    /// `f32`), NaN components mapped to 0.
    ///
    /// # Panics
    /// If `state.len()` or `out.len()` differs from `self.obs_dim()`.
    pub fn standardize_into(&self, state: &[f64], out: &mut [f32]) {
        assert_eq!(
            state.len(),
            self.obs_dim(),
            "PolicyNet::standardize: state length"
        );
        assert_eq!(
            out.len(),
            self.obs_dim(),
            "PolicyNet::standardize: output length"
        );
        for (((o, &x), &m), &v) in out
            .iter_mut()
            .zip(state)
            .zip(&self.obs_mean)
            .zip(&self.obs_var)
        {
            *o = if x.is_nan() {
                0.0
            } else {
                ((x - f64::from(m)) / (f64::from(v) + OBS_VAR_EPS).sqrt())
                    .clamp(-OBS_CLIP, OBS_CLIP) as f32
            };
        }
    }

    /// The pre-tanh mean for an already standardised input (no clipping, no NaN handling), for
    /// comparison with the training-side forward.
    ///
    /// # Panics
    /// If `x.len() != self.obs_dim()`.
    pub fn mean_standardized(&self, x: &[f32]) -> Vec<f32> {
        assert_eq!(
            x.len(),
            self.obs_dim(),
            "PolicyNet::mean_standardized: input length"
        );
        let mut scratch = self.scratch();
        scratch.a[..x.len()].copy_from_slice(x);
        self.forward_scratch(&mut scratch).to_vec()
    }

    /// Runs the layers on `scratch.a[..obs_dim]`; returns the mean (a slice of the scratch).
    fn forward_scratch<'s>(&self, scratch: &'s mut Scratch) -> &'s [f32] {
        let mut width = self.obs_dim();
        for layer in &self.layers {
            let y = &mut scratch.b[..layer.out_dim];
            layer.forward(&scratch.a[..width], y);
            leaky_relu_in_place(y, self.negative_slope);
            std::mem::swap(&mut scratch.a, &mut scratch.b);
            width = layer.out_dim;
        }
        let act_dim = self.act_dim();
        self.mean_head
            .forward(&scratch.a[..width], &mut scratch.b[..act_dim]);
        &scratch.b[..act_dim]
    }

    /// A randomly initialised net: PyTorch's default `nn.Linear` init (weights and biases uniform in
    /// `±1/sqrt(in)`), drawn from a splitmix64 stream seeded with `seed`, layer by layer (`l0`, `l1`,
    /// ..., `mean`), weights before biases. `obs.mean` = 0, `obs.var` = 1, negative slope 0.01, and
    /// metadata `init` = `"uniform-fan-in"`, `seed` = `seed`. Deterministic for a given seed.
    ///
    /// # Panics
    /// If the arguments do not make a valid net (a zero dimension, bounds of the wrong length,
    /// non-finite or `low > high` bounds).
    pub fn random(
        kind: ControllerChoice,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
        action_low: Vec<f32>,
        action_high: Vec<f32>,
    ) -> Self {
        let mut rng = SplitMix64(seed);
        let mut layers = Vec::with_capacity(hidden.len());
        let mut in_dim = obs_dim;
        for &h in hidden {
            layers.push(Linear::random(h, in_dim, &mut rng));
            in_dim = h;
        }
        let mean_head = Linear::random(act_dim, in_dim, &mut rng);
        let net = PolicyNet {
            kind,
            layers,
            mean_head,
            negative_slope: 0.01,
            obs_mean: vec![0.0; obs_dim],
            obs_var: vec![1.0; obs_dim],
            action_low,
            action_high,
            metadata: BTreeMap::from([
                ("init".to_owned(), "uniform-fan-in".to_owned()),
                ("seed".to_owned(), seed.to_string()),
            ]),
        };
        if let Err(e) = net.validate() {
            panic!("PolicyNet::random: {e}");
        }
        net
    }

    /// Checks every shape and value rule of the file format (see the module docs) on this net; the
    /// error names the tensor or metadata key the problem would have in the file.
    pub fn validate(&self) -> Result<(), PolicyFileError> {
        let obs_dim = self.obs_dim();
        let act_dim = self.act_dim();
        if obs_dim == 0 {
            return Err(format_err(format!("tensor `{T_OBS_MEAN}`: obs_dim is 0")));
        }
        if act_dim == 0 {
            return Err(format_err(format!("tensor `{T_MEAN_BIAS}`: act_dim is 0")));
        }
        if !self.negative_slope.is_finite() {
            return Err(format_err(format!(
                "metadata `negative_slope`: {} is not finite",
                self.negative_slope
            )));
        }
        let mut in_dim = obs_dim;
        for (i, layer) in self.layers.iter().enumerate() {
            if layer.out_dim == 0 {
                return Err(format_err(format!(
                    "tensor `{}`: hidden layer {i} has width 0",
                    layer_weight_name(i)
                )));
            }
            check_linear(layer, in_dim, &layer_weight_name(i), &layer_bias_name(i))?;
            in_dim = layer.out_dim;
        }
        check_linear(&self.mean_head, in_dim, T_MEAN_WEIGHT, T_MEAN_BIAS)?;
        check_vec(T_OBS_VAR, &self.obs_var, obs_dim)?;
        if let Some((i, v)) = self.obs_var.iter().enumerate().find(|(_, v)| **v < 0.0) {
            return Err(format_err(format!(
                "tensor `{T_OBS_VAR}`: element {i} is negative ({v})"
            )));
        }
        check_vec(T_OBS_MEAN, &self.obs_mean, obs_dim)?;
        check_vec(T_ACTION_LOW, &self.action_low, act_dim)?;
        check_vec(T_ACTION_HIGH, &self.action_high, act_dim)?;
        for (i, (lo, hi)) in self.action_low.iter().zip(&self.action_high).enumerate() {
            if lo > hi {
                return Err(format_err(format!(
                    "tensor `{T_ACTION_HIGH}`: element {i} ({hi}) is below `{T_ACTION_LOW}` ({lo})"
                )));
            }
        }
        if let Some(key) = self
            .metadata
            .keys()
            .find(|k| RESERVED_KEYS.contains(&k.as_str()))
        {
            return Err(format_err(format!(
                "metadata `{key}`: reserved key (derived from the net), not allowed in `metadata`"
            )));
        }
        Ok(())
    }

    /// The `__metadata__` map of the file: the reserved keys plus [`PolicyNet::metadata`].
    fn file_metadata(&self) -> BTreeMap<String, String> {
        let mut meta = self.metadata.clone();
        meta.insert("format".into(), FORMAT.into());
        meta.insert("controller".into(), self.kind.to_string());
        meta.insert("obs_dim".into(), self.obs_dim().to_string());
        meta.insert("act_dim".into(), self.act_dim().to_string());
        meta.insert("hidden".into(), hidden_string(&self.hidden()));
        meta.insert("negative_slope".into(), self.negative_slope.to_string());
        meta
    }

    /// The tensors of the file, by name: (shape, values).
    fn file_tensors(&self) -> BTreeMap<String, (Vec<usize>, &[f32])> {
        let mut t: BTreeMap<String, (Vec<usize>, &[f32])> = BTreeMap::new();
        for (i, l) in self.layers.iter().enumerate() {
            t.insert(layer_weight_name(i), (vec![l.out_dim, l.in_dim], &l.weight));
            t.insert(layer_bias_name(i), (vec![l.out_dim], &l.bias));
        }
        let m = &self.mean_head;
        t.insert(T_MEAN_WEIGHT.into(), (vec![m.out_dim, m.in_dim], &m.weight));
        t.insert(T_MEAN_BIAS.into(), (vec![m.out_dim], &m.bias));
        t.insert(T_OBS_MEAN.into(), (vec![self.obs_dim()], &self.obs_mean));
        t.insert(T_OBS_VAR.into(), (vec![self.obs_dim()], &self.obs_var));
        t.insert(
            T_ACTION_LOW.into(),
            (vec![self.act_dim()], &self.action_low),
        );
        t.insert(
            T_ACTION_HIGH.into(),
            (vec![self.act_dim()], &self.action_high),
        );
        t
    }

    /// The file's bytes (after [`PolicyNet::validate`]). Deterministic: metadata keys and tensors are
    /// written in name order, so the same net always gives the same bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyFileError> {
        self.validate()?;
        let tensors = self.file_tensors();
        let mut header = serde_json::Map::new();
        header.insert(
            "__metadata__".into(),
            serde_json::to_value(self.file_metadata()).expect("a string map is valid JSON"),
        );
        let mut offset = 0usize;
        for (name, (shape, values)) in &tensors {
            let end = offset + values.len() * 4;
            header.insert(
                name.clone(),
                serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [offset, end]}),
            );
            offset = end;
        }
        let mut header = serde_json::to_vec(&serde_json::Value::Object(header))
            .expect("a JSON value serialises");
        // Pad with spaces so that the data starts 8-byte aligned, as the safetensors crate does.
        header.resize(header.len().next_multiple_of(8), b' ');
        let mut bytes = Vec::with_capacity(8 + header.len() + offset);
        bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&header);
        for (_, values) in tensors.values() {
            for v in *values {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(bytes)
    }

    /// Parses a policy file's bytes, checking every shape against `obs_dim`, `act_dim`, `hidden` and
    /// each other, and every value (see the module docs).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PolicyFileError> {
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let st = SafeTensors::deserialize(bytes)?;
        let empty = HashMap::new();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let get = |key: &str| {
            meta.get(key)
                .ok_or_else(|| format_err(format!("metadata `{key}`: missing from `__metadata__`")))
        };

        let format = get("format")?;
        if format != FORMAT {
            return Err(format_err(format!(
                "metadata `format`: {format:?}, expected {FORMAT:?}"
            )));
        }
        let kind: ControllerChoice = get("controller")?
            .parse()
            .map_err(|e| format_err(format!("metadata `controller`: {e}")))?;
        if !kind.learned() {
            return Err(format_err(format!(
                "metadata `controller`: {kind} is scripted; a policy file is for lb or mf"
            )));
        }
        let parse_dim = |key: &str| -> Result<usize, PolicyFileError> {
            let s = get(key)?;
            match s.trim().parse::<usize>() {
                Ok(d) if d > 0 => Ok(d),
                _ => Err(format_err(format!(
                    "metadata `{key}`: {s:?} is not a positive integer"
                ))),
            }
        };
        let obs_dim = parse_dim("obs_dim")?;
        let act_dim = parse_dim("act_dim")?;
        let hidden_s = get("hidden")?;
        let hidden: Vec<usize> = if hidden_s.trim().is_empty() {
            Vec::new()
        } else {
            hidden_s
                .split(',')
                .map(|w| match w.trim().parse::<usize>() {
                    Ok(d) if d > 0 => Ok(d),
                    _ => Err(format_err(format!(
                        "metadata `hidden`: {hidden_s:?} is not a comma-separated list of positive integers"
                    ))),
                })
                .collect::<Result<_, _>>()?
        };
        let slope_s = get("negative_slope")?;
        let negative_slope = match slope_s.trim().parse::<f32>() {
            Ok(v) if v.is_finite() => v,
            _ => {
                return Err(format_err(format!(
                    "metadata `negative_slope`: {slope_s:?} is not a finite number"
                )));
            }
        };

        let hidden_desc = format!("obs_dim {obs_dim}, hidden {hidden_s:?}, act_dim {act_dim}");
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, PolicyFileError> {
            let view = st.tensor(name).map_err(|_| {
                format_err(format!(
                    "tensor `{name}`: missing (expected shape {shape:?})"
                ))
            })?;
            if view.dtype() != Dtype::F32 {
                return Err(format_err(format!(
                    "tensor `{name}`: dtype {}, expected F32",
                    view.dtype()
                )));
            }
            if view.shape() != shape {
                return Err(format_err(format!(
                    "tensor `{name}`: shape {:?}, expected {shape:?} ({hidden_desc})",
                    view.shape()
                )));
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            Ok(values)
        };
        let read_linear = |wname: &str,
                           bname: &str,
                           out_dim: usize,
                           in_dim: usize|
         -> Result<Linear, PolicyFileError> {
            Ok(Linear {
                out_dim,
                in_dim,
                weight: read(wname, &[out_dim, in_dim])?,
                bias: read(bname, &[out_dim])?,
            })
        };

        let mut expected: Vec<String> = Vec::new();
        let mut layers = Vec::with_capacity(hidden.len());
        let mut in_dim = obs_dim;
        for (i, &h) in hidden.iter().enumerate() {
            let (w, b) = (layer_weight_name(i), layer_bias_name(i));
            layers.push(read_linear(&w, &b, h, in_dim)?);
            expected.extend([w, b]);
            in_dim = h;
        }
        let mean_head = read_linear(T_MEAN_WEIGHT, T_MEAN_BIAS, act_dim, in_dim)?;
        let obs_mean = read(T_OBS_MEAN, &[obs_dim])?;
        let obs_var = read(T_OBS_VAR, &[obs_dim])?;
        let action_low = read(T_ACTION_LOW, &[act_dim])?;
        let action_high = read(T_ACTION_HIGH, &[act_dim])?;
        expected.extend(
            [
                T_MEAN_WEIGHT,
                T_MEAN_BIAS,
                T_OBS_MEAN,
                T_OBS_VAR,
                T_ACTION_LOW,
                T_ACTION_HIGH,
            ]
            .map(String::from),
        );
        let mut unexpected: Vec<&str> = st
            .names()
            .into_iter()
            .filter(|n| !expected.iter().any(|e| e == n))
            .collect();
        unexpected.sort_unstable();
        if let Some(name) = unexpected.first() {
            return Err(format_err(format!(
                "tensor `{name}`: unexpected in a policy with {hidden_desc}"
            )));
        }

        let metadata = meta
            .iter()
            .filter(|(k, _)| !RESERVED_KEYS.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let net = PolicyNet {
            kind,
            layers,
            mean_head,
            negative_slope,
            obs_mean,
            obs_var,
            action_low,
            action_high,
            metadata,
        };
        net.validate()?;
        Ok(net)
    }

    /// Reads and parses a policy file.
    pub fn load(path: &Path) -> Result<Self, PolicyFileError> {
        let bytes = fs::read(path).map_err(|source| PolicyFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    /// Writes the policy file atomically: the bytes go to a new temporary file in the destination's
    /// folder, which is fsynced and then renamed over `path` (then the folder is fsynced, best
    /// effort). Readers see either the old file or the new one, whole; on error the temporary file
    /// is removed and `path` is untouched.
    pub fn save(&self, path: &Path) -> Result<(), PolicyFileError> {
        let bytes = self.to_bytes()?;
        write_atomic(path, &bytes)
    }
}

fn check_vec(name: &str, v: &[f32], len: usize) -> Result<(), PolicyFileError> {
    if v.len() != len {
        return Err(format_err(format!(
            "tensor `{name}`: length {}, expected {len}",
            v.len()
        )));
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(format_err(format!(
            "tensor `{name}`: element {i} is not finite ({x})"
        )));
    }
    Ok(())
}

fn check_linear(
    l: &Linear,
    in_dim: usize,
    wname: &str,
    bname: &str,
) -> Result<(), PolicyFileError> {
    if l.in_dim != in_dim {
        return Err(format_err(format!(
            "tensor `{wname}`: in_dim {}, expected {in_dim} (the previous layer's width)",
            l.in_dim
        )));
    }
    check_vec(wname, &l.weight, l.out_dim * l.in_dim)?;
    check_vec(bname, &l.bias, l.out_dim)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyFileError> {
    crate::util::fs::write_atomic(path, bytes).map_err(|e| PolicyFileError::Io {
        path: e.path,
        source: e.source,
    })
}

/// splitmix64 (Steele, Lea, Flood 2014): tiny, deterministic, good enough for initialisation.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[-bound, bound)`.
    fn uniform(&mut self, bound: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32);
        (2.0 * u - 1.0) * bound
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh folder under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            use std::sync::atomic::{AtomicU64, Ordering};
            static N: AtomicU64 = AtomicU64::new(0);
            let dir = std::env::temp_dir().join(format!(
                "gustpilot-nn-{tag}-{}-{}",
                std::process::id(),
                N.fetch_add(1, Ordering::Relaxed)
            ));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }

        fn entries(&self) -> Vec<String> {
            let mut v: Vec<String> = fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    /// 2 -> 2 hidden -> 1, weights chosen by hand (see `tiny_forward_by_hand`).
    fn tiny() -> PolicyNet {
        PolicyNet {
            kind: ControllerChoice::Mf,
            layers: vec![Linear {
                out_dim: 2,
                in_dim: 2,
                weight: vec![1.0, 2.0, -1.0, 0.5],
                bias: vec![0.5, -0.25],
            }],
            mean_head: Linear {
                out_dim: 1,
                in_dim: 2,
                weight: vec![0.8, -2.0],
                bias: vec![0.1],
            },
            negative_slope: 0.01,
            obs_mean: vec![1.0, -2.0],
            obs_var: vec![4.0, 0.25],
            action_low: vec![-2.0],
            action_high: vec![4.0],
            metadata: BTreeMap::from([("steps".into(), "0".into())]),
        }
    }

    fn medium(seed: u64) -> PolicyNet {
        let mut net = PolicyNet::random(
            ControllerChoice::Lb,
            7,
            3,
            &[5, 4, 6],
            seed,
            vec![-0.01, 0.1, -1.0],
            vec![0.01, 0.3, 2.5],
        );
        // Non-trivial statistics, so that the round trip checks them.
        net.obs_mean = (0..7).map(|i| i as f32 * 0.5 - 1.0).collect();
        net.obs_var = (0..7).map(|i| 0.1 + i as f32).collect();
        net.negative_slope = 0.02;
        net.metadata.extend([
            ("steps".to_owned(), "1000000".to_owned()),
            ("scenario".to_owned(), "hemicyl gust, 2 m/s".to_owned()),
            ("git".to_owned(), "8cccdf1".to_owned()),
        ]);
        net
    }

    /// A file's tensors by name: (shape, values).
    type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

    /// The file's tensors and metadata as editable maps.
    fn parts(net: &PolicyNet) -> (Tensors, HashMap<String, String>) {
        let t = net
            .file_tensors()
            .into_iter()
            .map(|(k, (s, v))| (k, (s, v.to_vec())))
            .collect();
        (t, net.file_metadata().into_iter().collect())
    }

    /// Writes a file with the safetensors crate's own serializer (as Python's exporter would).
    fn serialize_with_crate(tensors: &Tensors, meta: HashMap<String, String>) -> Vec<u8> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
            .iter()
            .map(|(k, (s, v))| {
                (
                    k.clone(),
                    s.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect();
        let views = bytes.iter().map(|(k, s, b)| {
            (
                k.clone(),
                safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
            )
        });
        safetensors::serialize(views, Some(meta)).unwrap()
    }

    fn format_msg(r: Result<PolicyNet, PolicyFileError>) -> String {
        match r {
            Err(PolicyFileError::Format(m)) => m,
            other => panic!("expected PolicyFileError::Format, got {other:?}"),
        }
    }

    #[test]
    fn controller_kind_display_and_parse() {
        for k in [ControllerChoice::Lb, ControllerChoice::Mf] {
            assert_eq!(k.to_string().parse::<ControllerChoice>(), Ok(k));
        }
        assert_eq!(ControllerChoice::Lb.to_string(), "lb");
        assert_eq!(ControllerChoice::Mf.to_string(), "mf");
        assert!("LB".parse::<ControllerChoice>().is_err());
        assert!(
            "pid"
                .parse::<ControllerChoice>()
                .is_ok_and(|c| !c.learned())
        );
    }

    #[test]
    fn tiny_forward_by_hand() {
        let net = tiny();
        // Standardise: std = sqrt(var + 1e-8) = [2, 0.5] (to ~1e-8).
        //   x = [(5 - 1) / 2, (-2.5 + 2) / 0.5] = [2, -1]
        // l0: [1*2 + 2*(-1) + 0.5, -1*2 + 0.5*(-1) - 0.25] = [0.5, -2.75]
        // LeakyReLU(0.01): [0.5, -0.0275]
        // mean: 0.8*0.5 - 2*(-0.0275) + 0.1 = 0.4 + 0.055 + 0.1 = 0.555
        // tanh(0.555) = 0.5042582228791403
        // action = -2 + (t + 1)/2 * (4 - (-2)) = 1 + 3t = 2.5127746686374213
        let mut x = [0.0f32; 2];
        net.standardize_into(&[5.0, -2.5], &mut x);
        assert!(
            (x[0] - 2.0).abs() < 1e-6 && (x[1] + 1.0).abs() < 1e-6,
            "{x:?}"
        );
        net.standardize_into(&[1e6, f64::NAN], &mut x);
        assert_eq!(x, [10.0, 0.0]);
        net.standardize_into(&[-1e6, f64::INFINITY], &mut x);
        assert_eq!(x, [-10.0, 10.0]);
        let m = net.mean_standardized(&[2.0, -1.0]);
        assert_eq!(m.len(), 1);
        assert!((m[0] - 0.555).abs() < 1e-6, "{m:?}");
        let a = net.act(&[5.0, -2.5]);
        assert!((a[0] - 2.5127746686374213).abs() < 1e-6, "{a:?}");

        // Clipping and NaN: state [1e6, NaN] -> x = [clip(499999.5) = 10, 0 (NaN = the mean)]
        // l0: [10 + 0 + 0.5, -10 + 0 - 0.25] = [10.5, -10.25] -> [10.5, -0.1025]
        // mean: 8.4 + 0.205 + 0.1 = 8.705; tanh = 0.9999999450505874; action = 3.9999998351517623
        let a = net.act(&[1e6, f64::NAN]);
        assert!((a[0] - 3.9999998351517623).abs() < 1e-6, "{a:?}");
        let m = net.mean_standardized(&[10.0, 0.0]);
        assert!((m[0] - 8.705).abs() < 1e-5, "{m:?}");
    }

    #[test]
    fn act_into_reuses_scratch_across_nets() {
        let small = tiny();
        let big = medium(3);
        let mut scratch = Scratch::default();
        let mut out1 = [0.0; 1];
        let mut out3 = [0.0; 3];
        for k in 0..20 {
            let s1 = [k as f64 * 0.3 - 2.0, 1.0 - k as f64];
            small.act_into(&s1, &mut scratch, &mut out1);
            assert_eq!(out1.to_vec(), small.act(&s1));
            let s7: Vec<f64> = (0..7).map(|i| (i * k) as f64 * 0.1 - 1.0).collect();
            big.act_into(&s7, &mut scratch, &mut out3);
            assert_eq!(out3.to_vec(), big.act(&s7));
        }
    }

    #[test]
    fn dot_matches_naive_sum_for_all_lengths() {
        let mut rng = SplitMix64(9);
        for n in 0..70 {
            let a: Vec<f32> = (0..n).map(|_| rng.uniform(1.0)).collect();
            let b: Vec<f32> = (0..n).map(|_| rng.uniform(1.0)).collect();
            let naive: f64 = a
                .iter()
                .zip(&b)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum();
            assert!((f64::from(dot(&a, &b)) - naive).abs() < 1e-5, "n = {n}");
        }
    }

    #[test]
    fn output_within_bounds_for_large_inputs() {
        let mut net = medium(11);
        // Large weights saturate tanh, where rounding in the affine scaling could overshoot.
        for l in net.layers.iter_mut().chain([&mut net.mean_head]) {
            l.weight.iter_mut().for_each(|w| *w *= 50.0);
        }
        let mut rng = SplitMix64(5);
        let mut scratch = net.scratch();
        let mut out = [0.0; 3];
        let mut saturated = 0;
        for k in 0..2000 {
            let scale = 10f64.powi(k % 31);
            let state: Vec<f64> = (0..7)
                .map(|i| match (k + i) % 53 {
                    0 => f64::INFINITY,
                    1 => f64::NEG_INFINITY,
                    _ => f64::from(rng.uniform(1.0)) * scale,
                })
                .collect();
            net.act_into(&state, &mut scratch, &mut out);
            for (i, a) in out.iter().enumerate() {
                let (lo, hi) = (f64::from(net.action_low[i]), f64::from(net.action_high[i]));
                assert!(
                    a.is_finite() && *a >= lo && *a <= hi,
                    "{a} outside [{lo}, {hi}]"
                );
                if *a == lo || *a == hi {
                    saturated += 1;
                }
            }
        }
        assert!(saturated > 0, "the test should reach the bounds");
    }

    #[test]
    fn nan_input_gives_finite_action() {
        let net = medium(2);
        let a = net.act(&[f64::NAN; 7]);
        assert!(a.iter().all(|v| v.is_finite()), "{a:?}");
        // NaN is treated as the mean.
        let mean: Vec<f64> = net.obs_mean.iter().map(|&m| f64::from(m)).collect();
        assert_eq!(a, net.act(&mean));
        let mut partly = mean.clone();
        partly[3] = f64::NAN;
        assert_eq!(net.act(&partly), net.act(&mean));

        // Even a net whose f32 arithmetic overflows (inf - inf = NaN) gives a finite action.
        let mut net = tiny();
        net.layers[0].weight = vec![3e38, -3e38, 3e38, -3e38];
        let a = net.act(&[1e9, -1e9]);
        assert!(net.mean_standardized(&[10.0, -10.0])[0].is_nan());
        assert_eq!(a, vec![1.0], "the middle of [-2, 4]");
    }

    #[test]
    fn random_is_deterministic_and_uses_fan_in_bounds() {
        let a = PolicyNet::random(
            ControllerChoice::Mf,
            114,
            3,
            &[256, 256],
            42,
            vec![-1.0; 3],
            vec![1.0; 3],
        );
        let b = PolicyNet::random(
            ControllerChoice::Mf,
            114,
            3,
            &[256, 256],
            42,
            vec![-1.0; 3],
            vec![1.0; 3],
        );
        let c = PolicyNet::random(
            ControllerChoice::Mf,
            114,
            3,
            &[256, 256],
            43,
            vec![-1.0; 3],
            vec![1.0; 3],
        );
        assert_eq!(a, b);
        assert_ne!(a.layers[0].weight, c.layers[0].weight);
        assert_eq!(a.hidden(), vec![256, 256]);
        assert_eq!((a.obs_dim(), a.act_dim()), (114, 3));
        for l in a.layers.iter().chain([&a.mean_head]) {
            let bound = 1.0 / (l.in_dim as f32).sqrt();
            let max = l
                .weight
                .iter()
                .chain(&l.bias)
                .fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(max <= bound && max > 0.9 * bound, "{max} vs {bound}");
            let mean = l.weight.iter().sum::<f32>() / l.weight.len() as f32;
            assert!(mean.abs() < 0.1 * bound, "{mean}");
        }
        assert_eq!(a.metadata.get("seed").map(String::as_str), Some("42"));
    }

    #[test]
    fn save_load_round_trip() {
        let dir = TempDir::new("roundtrip");
        let path = dir.0.join("policy.safetensors");
        for net in [medium(1), tiny(), {
            let mut n = medium(4);
            n.layers.clear();
            n.mean_head = Linear::random(3, 7, &mut SplitMix64(1));
            n
        }] {
            net.save(&path).unwrap();
            let loaded = PolicyNet::load(&path).unwrap();
            assert_eq!(loaded, net);
            assert_eq!(loaded.metadata, net.metadata);
            assert_eq!(loaded.to_bytes().unwrap(), net.to_bytes().unwrap());
        }
        // The reserved keys as the docs describe them.
        let net = medium(1);
        let bytes = net.to_bytes().unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        for (k, v) in [
            ("format", "gustpilot-policy/1"),
            ("controller", "lb"),
            ("obs_dim", "7"),
            ("act_dim", "3"),
            ("hidden", "5,4,6"),
            ("negative_slope", "0.02"),
            ("steps", "1000000"),
            ("git", "8cccdf1"),
        ] {
            assert_eq!(meta.get(k).map(String::as_str), Some(v), "{k}");
        }
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(st.tensor("actor.l1.weight").unwrap().shape(), &[4, 5]);
        assert_eq!(st.len(), 2 * 3 + 6);
    }

    #[test]
    fn loads_files_from_the_safetensors_serializer() {
        let net = medium(8);
        let (t, m) = parts(&net);
        let bytes = serialize_with_crate(&t, m);
        assert_eq!(PolicyNet::from_bytes(&bytes).unwrap(), net);
    }

    #[test]
    fn to_bytes_is_deterministic() {
        let net = medium(6);
        let first = net.to_bytes().unwrap();
        for _ in 0..5 {
            assert_eq!(net.clone().to_bytes().unwrap(), first);
        }
    }

    #[test]
    fn truncated_file_is_an_error() {
        let bytes = tiny().to_bytes().unwrap();
        for len in [0, 5, 8, 20, bytes.len() - 4, bytes.len() - 1] {
            match PolicyNet::from_bytes(&bytes[..len]) {
                Err(e @ PolicyFileError::Safetensors(_)) => {
                    assert!(
                        e.to_string().contains("not a valid safetensors file"),
                        "{e}"
                    )
                }
                other => panic!("len {len}: {other:?}"),
            }
        }
        let dir = TempDir::new("trunc");
        let path = dir.0.join("p.safetensors");
        fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        assert!(matches!(
            PolicyNet::load(&path),
            Err(PolicyFileError::Safetensors(_))
        ));
    }

    #[test]
    fn missing_tensor_is_named() {
        for name in [
            "actor.l0.bias",
            "actor.mean.weight",
            "obs.var",
            "action.high",
        ] {
            let (mut t, m) = parts(&tiny());
            t.remove(name);
            let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t, m)));
            assert!(
                msg.contains(&format!("`{name}`")) && msg.contains("missing"),
                "{msg}"
            );
        }
    }

    #[test]
    fn wrong_shape_is_named() {
        let cases: [(&str, Vec<usize>, Vec<f32>); 4] = [
            ("obs.var", vec![3], vec![1.0; 3]),
            ("actor.l0.weight", vec![2, 2, 1], vec![1.0; 4]),
            ("actor.mean.weight", vec![2, 1], vec![1.0; 2]),
            ("action.low", vec![2], vec![-1.0; 2]),
        ];
        for (name, shape, values) in cases {
            let (mut t, m) = parts(&tiny());
            t.insert(name.to_owned(), (shape, values));
            let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t, m)));
            assert!(
                msg.contains(&format!("`{name}`")) && msg.contains("shape"),
                "{msg}"
            );
        }
        // Metadata that disagrees with the tensors: the first tensor that does not fit is named.
        let (t, mut m) = parts(&tiny());
        m.insert("hidden".into(), "3".into());
        let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t, m)));
        assert!(
            msg.contains("`actor.l0.weight`") && msg.contains("[3, 2]"),
            "{msg}"
        );
        let (t, mut m) = parts(&tiny());
        m.insert("obs_dim".into(), "3".into());
        let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t, m)));
        assert!(msg.contains("`actor.l0.weight`"), "{msg}");
    }

    #[test]
    fn wrong_dtype_extra_tensor_and_bad_values_are_named() {
        let net = tiny();
        let (t, m) = parts(&net);
        // obs.mean as F64.
        let f64_bytes: Vec<u8> = [1.0f64, -2.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = t
            .iter()
            .filter(|(k, _)| k.as_str() != "obs.mean")
            .map(|(k, (s, v))| {
                (
                    k.clone(),
                    Dtype::F32,
                    s.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect();
        owned.push(("obs.mean".into(), Dtype::F64, vec![2], f64_bytes));
        let views = owned.iter().map(|(k, d, s, b)| {
            (
                k.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        });
        let bytes = safetensors::serialize(views, Some(m.clone())).unwrap();
        let msg = format_msg(PolicyNet::from_bytes(&bytes));
        assert!(msg.contains("`obs.mean`") && msg.contains("F32"), "{msg}");

        // A tensor the metadata does not account for (e.g. an exported log-std head).
        let mut t2 = t.clone();
        t2.insert("actor.log_std.weight".into(), (vec![1, 2], vec![0.0; 2]));
        let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t2, m.clone())));
        assert!(
            msg.contains("`actor.log_std.weight`") && msg.contains("unexpected"),
            "{msg}"
        );

        // Non-finite weights, negative variance, low > high.
        for (name, values) in [
            ("actor.l0.weight", vec![1.0, f32::NAN, 0.0, 0.0]),
            ("obs.var", vec![1.0, -0.5]),
            ("action.high", vec![-3.0]),
        ] {
            let mut t3 = t.clone();
            t3.get_mut(name).unwrap().1 = values;
            let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t3, m.clone())));
            assert!(msg.contains(&format!("`{name}`")), "{msg}");
        }
    }

    #[test]
    fn bad_metadata_is_named() {
        let cases: [(&str, Option<&str>); 9] = [
            ("format", Some("gustpilot-policy/2")),
            ("format", None),
            ("controller", Some("pid")),
            ("controller", None),
            ("obs_dim", Some("two")),
            ("act_dim", Some("0")),
            ("hidden", Some("2,x")),
            ("negative_slope", Some("NaN")),
            ("negative_slope", None),
        ];
        for (key, value) in cases {
            let (t, mut m) = parts(&tiny());
            match value {
                Some(v) => m.insert(key.to_owned(), v.to_owned()),
                None => m.remove(key),
            };
            let msg = format_msg(PolicyNet::from_bytes(&serialize_with_crate(&t, m)));
            assert!(
                msg.contains(&format!("metadata `{key}`")),
                "{key}={value:?}: {msg}"
            );
        }
        // No `__metadata__` at all.
        let (t, _) = parts(&tiny());
        let views: Vec<(String, Vec<usize>, Vec<u8>)> = t
            .iter()
            .map(|(k, (s, v))| {
                (
                    k.clone(),
                    s.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect();
        let bytes = safetensors::serialize(
            views.iter().map(|(k, s, b)| {
                (
                    k.clone(),
                    safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
                )
            }),
            None,
        )
        .unwrap();
        let msg = format_msg(PolicyNet::from_bytes(&bytes));
        assert!(msg.contains("metadata `format`"), "{msg}");
    }

    #[test]
    fn invalid_net_is_not_saved() {
        let mut net = tiny();
        net.metadata.insert("hidden".into(), "9".into());
        let msg = match net.to_bytes() {
            Err(PolicyFileError::Format(m)) => m,
            other => panic!("{other:?}"),
        };
        assert!(
            msg.contains("metadata `hidden`") && msg.contains("reserved"),
            "{msg}"
        );

        let mut net = tiny();
        net.action_low.push(0.0);
        let msg = match net.to_bytes() {
            Err(PolicyFileError::Format(m)) => m,
            other => panic!("{other:?}"),
        };
        assert!(msg.contains("`action.low`"), "{msg}");
    }

    #[test]
    fn save_is_atomic() {
        let dir = TempDir::new("atomic");
        let path = dir.0.join("lb.safetensors");
        let big = medium(1);
        big.save(&path).unwrap();
        assert_eq!(dir.entries(), vec!["lb.safetensors".to_owned()]);
        let big_len = fs::metadata(&path).unwrap().len();

        // Replacing with a smaller file: the destination is replaced whole (no stale tail).
        let small = tiny();
        small.save(&path).unwrap();
        assert!(fs::metadata(&path).unwrap().len() < big_len);
        assert_eq!(PolicyNet::load(&path).unwrap(), small);
        assert_eq!(dir.entries(), vec!["lb.safetensors".to_owned()]);

        // A failed save leaves the old file intact and no temporary file behind.
        let mut bad = medium(2);
        bad.obs_var[0] = -1.0;
        assert!(bad.save(&path).is_err());
        assert_eq!(PolicyNet::load(&path).unwrap(), small);
        assert_eq!(dir.entries(), vec!["lb.safetensors".to_owned()]);

        // Renaming onto a folder fails: the temporary file is cleaned up.
        let sub = dir.0.join("sub.safetensors");
        fs::create_dir(&sub).unwrap();
        fs::write(sub.join("keep"), b"x").unwrap();
        match small.save(&sub) {
            Err(PolicyFileError::Io { path, .. }) => assert_eq!(path, sub),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            dir.entries(),
            vec!["lb.safetensors".to_owned(), "sub.safetensors".to_owned()]
        );

        // Saving into a missing folder names the path it could not create.
        let missing = dir.0.join("nope").join("p.safetensors");
        match small.save(&missing) {
            Err(e @ PolicyFileError::Io { .. }) => {
                let PolicyFileError::Io { path, .. } = &e else {
                    unreachable!()
                };
                assert_eq!(path.parent(), missing.parent());
                assert!(e.to_string().contains("nope"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        match PolicyNet::load(&missing) {
            Err(PolicyFileError::Io { path, .. }) => assert_eq!(path, missing),
            other => panic!("{other:?}"),
        }
    }
}
