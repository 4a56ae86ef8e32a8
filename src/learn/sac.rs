//! Soft Actor-Critic as the paper used it: the original algorithm (Haarnoja et al. 2018) with a state
//! value network V and its Polyak-averaged target, clipped double Q, a tanh-squashed Gaussian policy,
//! a fixed temperature, and Combined Experience Replay (each batch holds the newest transition).
//! SAC v2 (Haarnoja et al. 2018b: no V, twin target Q networks, automatic temperature) is an option.
//!
//! One method per loss, each quoting the loss it implements (CleanRL style): `Sac::q_losses`,
//! `Sac::policy_loss`, and J_V or J_alpha in `temperature_or_value_loss`; `Sac::fused_graph`
//! composes them so that one backward pass serves every network. As in the reference
//! implementation, every loss of an update is computed with the parameters from before the update,
//! then every network takes its Adam step. The Adam state and every random draw (the policy's noise
//! comes from a ChaCha8 stream the caller owns) are plain data, so a checkpoint holds all of it and a
//! resumed run continues bit for bit. Only with the `train` feature (libtorch through tch).

use std::collections::HashMap;
use std::path::Path;

use rand_chacha::ChaCha8Rng;
use rand_core::Rng;
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// Which SAC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The paper's: V and its Polyak target, fixed alpha.
    Original,
    /// SAC v2: no V, Polyak targets of both Q networks, alpha tuned towards a target entropy.
    V2,
}

/// SAC hyper-parameters (the paper's and the SAC reference code's values as defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// The algorithm.
    pub variant: Variant,
    /// Hidden layer widths of every network.
    pub hidden: Vec<i64>,
    /// Adam learning rate of every network.
    pub lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak factor of the target networks.
    pub tau: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Temperature alpha: fixed in the original variant, the initial value in v2. The reference code
    /// expresses it as a reward scale (alpha = 1 / scale). Default 0.2, SAC's usual value: the task's
    /// rewards are O(20) per step and O(1000) at the end, so the entropy bonus stays a minor term.
    pub alpha: f64,
    /// v2: the target entropy (default: minus the number of actions).
    pub target_entropy: Option<f64>,
    /// Uniformly random actions before learning starts.
    pub initial_random_steps: u64,
    /// Policy mean and log-std regularisation (reference code: 1e-3).
    pub policy_reg: f64,
    /// Log-std clamp.
    pub log_std_min: f64,
    /// Log-std clamp.
    pub log_std_max: f64,
    /// Combined Experience Replay: the newest transition in every batch.
    pub cer: bool,
    /// The critics and the entropy see the action in the unit box [-1, 1]^n, whatever the action
    /// bounds, as in the original SAC (rllab's normalised environments) and Stable-Baselines3. Off,
    /// the Q networks take the action in its own units and log pi is the density of the scaled
    /// action: with fixed alpha the entropy term then shifts every reward by -alpha sum log scale
    /// (for LB's +-0.01 increments, 9 ln 100 = 41.4 nats: about -8.3 per step at alpha 0.2, which
    /// makes ending an episode early pay). Default on; runs saved before this setting existed
    /// resume with it off (issue 6: the seed-0 MF run and the first LB run).
    pub unit_actions: bool,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            variant: Variant::Original,
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 5e-3,
            batch: 256,
            replay_capacity: 1_000_000,
            alpha: 0.2,
            target_entropy: None,
            initial_random_steps: 1000,
            policy_reg: 1e-3,
            log_std_min: -20.0,
            log_std_max: 2.0,
            cer: true,
            unit_actions: true,
        }
    }
}

impl SacConfig {
    /// Checks the values a run cannot work without.
    ///
    /// # Errors
    /// A message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [("lr", self.lr), ("alpha", self.alpha), ("tau", self.tau)];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("sac.{name} = {v}: must be finite and > 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return Err("sac.gamma and sac.tau must lie in [0, 1]".into());
        }
        if self.batch < 2 || self.replay_capacity < self.batch {
            return Err(format!(
                "sac.batch = {} must be >= 2 and at most sac.replay_capacity = {}",
                self.batch, self.replay_capacity
            ));
        }
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h < 1) {
            return Err(format!(
                "sac.hidden = {:?}: widths >= 1, at least one",
                self.hidden
            ));
        }
        if self.log_std_min.partial_cmp(&self.log_std_max) != Some(std::cmp::Ordering::Less) {
            return Err("sac.log_std_min must be below sac.log_std_max".into());
        }
        Ok(())
    }
}

/// Sets glibc's allocator to keep freed memory for reuse instead of handing it back to the kernel
/// (`M_MMAP_THRESHOLD` 32 MiB, glibc's maximum, and `M_TRIM_THRESHOLD` 1 GiB). An update allocates
/// and frees the same few hundred tensors every time; with glibc's defaults the larger ones (over
/// 128 KiB, such as a batch's 256 x 256 activations) are fresh mmap'd pages that the kernel zeroes
/// on every update: about 0.7 ms of system time per LB update on the benchmark machine (BENCHMARKS.md).
/// Process-wide and once per process ([`Sac::new`] calls it); a no-op where the C library is not
/// glibc. Returns whether the allocator took both settings.
pub fn keep_freed_memory() -> bool {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *DONE.get_or_init(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        {
            // SAFETY: mallopt only changes the allocator's thresholds; any value is valid input.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
                    && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
            }
        }
        #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
        {
            false
        }
    })
}

/// A standard normal draw (Box-Muller on the 53-bit uniforms of `rng`).
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let unit = |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let u1 = 1.0 - unit(rng); // (0, 1]
    let u2 = unit(rng);
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// A [rows, cols] tensor of standard normal draws.
pub fn normal_tensor(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> Tensor {
    let v: Vec<f32> = (0..rows * cols).map(|_| standard_normal(rng)).collect();
    Tensor::from_slice(&v).view([rows as i64, cols as i64])
}

/// A uniform index below `n` (`n > 0`).
pub fn uniform_index(rng: &mut ChaCha8Rng, n: usize) -> usize {
    // Lemire's multiply-shift; the bias is below 2^-32 for the sizes here.
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Hidden layers, each followed by a Leaky ReLU (slope 0.01), as plain linear layers so that the
/// fused update can reach their weights.
struct Mlp {
    layers: Vec<nn::Linear>,
}

impl Mlp {
    fn new(p: &nn::Path, input: i64, hidden: &[i64]) -> Self {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut d = input;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(nn::linear(p / format!("l{i}"), d, h, Default::default()));
            d = h;
        }
        Self { layers }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = x.shallow_clone();
        for l in &self.layers {
            h = l.forward(&h);
            let _ = h.leaky_relu_();
        }
        h
    }
}

/// A weight as the graph sees it: itself, or (where only the input's gradient may flow) detached.
fn weight(t: &Tensor, detach: bool) -> Tensor {
    if detach {
        t.detach()
    } else {
        t.shallow_clone()
    }
}

/// `x W^T + b` with the layer's weights, detached or not.
fn linear_with(x: &Tensor, l: &nn::Linear, detach: bool) -> Tensor {
    let b = l.bs.as_ref().map(|b| weight(b, detach));
    x.linear(&weight(&l.ws, detach), b.as_ref())
}

/// The tanh-squashed Gaussian policy.
pub struct Actor {
    trunk: Mlp,
    mean: nn::Linear,
    log_std: nn::Linear,
    low: Tensor,
    scale: Tensor,
    log_std_range: (f64, f64),
    unit_actions: bool,
}

/// log N(u; mean, std) summed over the last dimension, minus the tanh correction
/// sum log(1 - tanh(u)^2), minus sum log(scale) of the affine map to the action bounds: the
/// log-density of the squashed, scaled action.
pub fn squashed_log_prob(
    u: &Tensor,
    mean: &Tensor,
    log_std: &Tensor,
    log_scale_sum: f64,
) -> Tensor {
    let z = (u - mean) / log_std.exp();
    let gauss = (z.pow_tensor_scalar(2) * -0.5) - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
    // log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)): exact and stable.
    let correction = (u.neg() * 2.0).softplus() + u - std::f64::consts::LN_2;
    let correction = correction * -2.0;
    (gauss - correction).sum_dim_intlist(-1, false, Kind::Float) - log_scale_sum
}

impl Actor {
    fn new(
        p: &nn::Path,
        obs: i64,
        act: i64,
        hidden: &[i64],
        low: &[f32],
        high: &[f32],
        cfg: &SacConfig,
    ) -> Self {
        let last = *hidden.last().unwrap_or(&obs);
        let low_t = Tensor::from_slice(low);
        let high_t = Tensor::from_slice(high);
        Self {
            trunk: Mlp::new(&(p / "actor"), obs, hidden),
            mean: nn::linear(p / "actor" / "mean", last, act, Default::default()),
            log_std: nn::linear(p / "actor" / "log_std", last, act, Default::default()),
            scale: (&high_t - &low_t) * 0.5,
            low: low_t,
            log_std_range: (cfg.log_std_min, cfg.log_std_max),
            unit_actions: cfg.unit_actions,
        }
    }

    fn log_scale_sum(&self) -> f64 {
        self.scale.log().sum(Kind::Float).double_value(&[])
    }

    /// What the log-probabilities subtract for the affine map to the bounds: sum log scale, or 0
    /// when they are densities of the unit-box action (`unit_actions`).
    fn logp_offset(&self) -> f64 {
        if self.unit_actions {
            0.0
        } else {
            self.log_scale_sum()
        }
    }

    /// From the action bounds to [-1, 1] (the inverse of [`Actor::scale_action`]).
    pub fn unscale_action(&self, a: &Tensor) -> Tensor {
        (a - &self.low) / &self.scale - 1.0
    }

    /// Number of actions.
    pub fn act_dim(&self) -> usize {
        self.low.size()[0] as usize
    }

    /// Mean and clamped log-std of the pre-tanh Gaussian.
    pub fn dist(&self, s: &Tensor) -> (Tensor, Tensor) {
        let h = self.trunk.forward(s);
        let mean = self.mean.forward(&h);
        let log_std = self
            .log_std
            .forward(&h)
            .clamp(self.log_std_range.0, self.log_std_range.1);
        (mean, log_std)
    }

    /// [`Actor::dist`] with the mean and log-std heads as one matrix product.
    fn dist_fused(&self, s: &Tensor) -> (Tensor, Tensor) {
        let h = self.trunk.forward(s);
        let ws = Tensor::cat(&[&self.mean.ws, &self.log_std.ws], 0);
        let bs = match (&self.mean.bs, &self.log_std.bs) {
            (Some(m), Some(l)) => Some(Tensor::cat(&[m, l], 0)),
            _ => None,
        };
        let out = h.linear(&ws, bs.as_ref());
        let act = self.mean.ws.size()[0];
        let mean = out.narrow(1, 0, act);
        let log_std = out
            .narrow(1, act, act)
            .clamp(self.log_std_range.0, self.log_std_range.1);
        (mean, log_std)
    }

    /// [`Actor::sample_with`] through [`Actor::dist_fused`].
    fn sample_fused(&self, s: &Tensor, noise: &Tensor) -> (Tensor, Tensor, Tensor, Tensor) {
        let (mean, log_std) = self.dist_fused(s);
        let u = &mean + log_std.exp() * noise;
        let logp = squashed_log_prob(&u, &mean, &log_std, self.logp_offset());
        (self.scale_action(&u.tanh()), logp, mean, log_std)
    }

    /// From [-1, 1] to the action bounds.
    pub fn scale_action(&self, squashed: &Tensor) -> Tensor {
        &self.low + (squashed + 1.0) * &self.scale
    }

    /// A reparameterised sample with standard normal `noise` of the batch's shape: (action within
    /// bounds, its log-probability, mean, log-std).
    pub fn sample_with(&self, s: &Tensor, noise: &Tensor) -> (Tensor, Tensor, Tensor, Tensor) {
        let (mean, log_std) = self.dist(s);
        let u = &mean + log_std.exp() * noise;
        let logp = squashed_log_prob(&u, &mean, &log_std, self.logp_offset());
        (self.scale_action(&u.tanh()), logp, mean, log_std)
    }

    /// A reparameterised sample with torch's generator (tests, ad-hoc use).
    pub fn sample(&self, s: &Tensor) -> (Tensor, Tensor, Tensor, Tensor) {
        let (mean, _) = self.dist(s);
        self.sample_with(s, &mean.randn_like())
    }

    /// The deterministic action (tanh of the mean), within bounds.
    pub fn deterministic(&self, s: &Tensor) -> Tensor {
        let (mean, _) = self.dist(s);
        self.scale_action(&mean.tanh())
    }
}

/// The start and length of `t`'s elements, after checking that it is a contiguous f32 CPU tensor.
fn f32_data(t: &Tensor) -> (*mut f32, usize) {
    assert!(
        t.kind() == Kind::Float && t.device() == Device::Cpu && t.is_contiguous(),
        "a contiguous f32 CPU tensor"
    );
    (t.data_ptr().cast::<f32>(), t.numel())
}

/// The elements of `t`, a contiguous f32 CPU tensor, to read.
///
/// # Safety
/// Nothing may write `t`'s storage while the slice lives (tensors share storage: no other handle
/// or view of it may be written).
unsafe fn f32s(t: &Tensor) -> &[f32] {
    let (p, n) = f32_data(t);
    if n == 0 {
        return &[];
    }
    // SAFETY: a contiguous f32 tensor of n elements starts at p (checked); no writer (caller).
    unsafe { std::slice::from_raw_parts(p, n) }
}

/// The elements of `t`, a contiguous f32 CPU tensor, to write.
///
/// # Safety
/// Nothing else may read or write `t`'s storage while the slice lives (tensors share storage:
/// this covers every other handle and view of it).
unsafe fn f32s_mut(t: &mut Tensor) -> &mut [f32] {
    let (p, n) = f32_data(t);
    if n == 0 {
        return &mut [];
    }
    // SAFETY: a contiguous f32 tensor of n elements starts at p (checked); exclusive (caller).
    unsafe { std::slice::from_raw_parts_mut(p, n) }
}

/// A network's parameters, in name order, stored in one contiguous buffer: each variable's data is
/// a view of `flat`, so that Adam and the Polyak average are a few operations on one buffer
/// instead of a few per variable. The variables stay the same tensors (leaves of autograd, the
/// layers' weights, what checkpoints name); only where their numbers live changes.
pub struct Params {
    named: Vec<(String, Tensor)>,
    flat: Tensor,
    /// (offset, number of elements, shape) of each variable in `flat`.
    spans: Vec<(i64, i64, Vec<i64>)>,
}

impl Params {
    /// Moves `vars` (sorted by name here) into one buffer; their values are unchanged.
    pub fn adopt(mut vars: Vec<(String, Tensor)>) -> Self {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let mut spans = Vec::with_capacity(vars.len());
        let mut off = 0;
        for (_, t) in &vars {
            let n = t.numel() as i64;
            spans.push((off, n, t.size()));
            off += n;
        }
        let flat = Tensor::zeros([off], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            for ((_, t), (o, n, shape)) in vars.iter_mut().zip(&spans) {
                let view = flat.narrow(0, *o, *n).view(shape.as_slice());
                view.shallow_clone().copy_(t);
                t.set_data(&view);
            }
        });
        Self {
            named: vars,
            flat,
            spans,
        }
    }

    /// Of a variable store.
    fn of_store(vs: &nn::VarStore) -> Self {
        Self::adopt(vs.variables().into_iter().collect())
    }

    /// The same parameters (shallow: the same tensors).
    fn share(&self) -> Self {
        Self {
            named: self
                .named
                .iter()
                .map(|(n, t)| (n.clone(), t.shallow_clone()))
                .collect(),
            flat: self.flat.shallow_clone(),
            spans: self.spans.clone(),
        }
    }

    /// A buffer of `flat`'s layout, viewed as variable `i`.
    fn view(&self, buf: &Tensor, i: usize) -> Tensor {
        let (o, n, shape) = &self.spans[i];
        buf.narrow(0, *o, *n).view(shape.as_slice())
    }

    /// `target <- tau self + (1 - tau) target`, over the whole buffer (same layout).
    fn polyak_into(&self, target: &mut Params, tau: f64) {
        assert_eq!(
            self.spans, target.spans,
            "Polyak average of different networks"
        );
        let tau = tau as f32;
        // SAFETY: two distinct buffers owned by two networks; no graph uses them during the step.
        let (src, dst) = unsafe { (f32s(&self.flat), f32s_mut(&mut target.flat)) };
        for (d, &s) in dst.iter_mut().zip(src.iter()) {
            *d += tau * (s - *d);
        }
    }
}

/// Adam (Kingma and Ba; PyTorch's defaults: betas 0.9, 0.999, eps 1e-8) whose moments and step count
/// are plain tensors, so a checkpoint holds them. The moments are buffers of the parameters'
/// layout ([`Params`]): one step is six operations on the whole network.
pub struct Adam {
    lr: f64,
    /// Steps taken.
    pub t: u64,
    params: Params,
    m: Tensor,
    v: Tensor,
}

impl Adam {
    const BETA1: f64 = 0.9;
    const BETA2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    /// Over the named parameters (taken in name order; moved into one buffer, [`Params::adopt`]).
    pub fn new(params: Vec<(String, Tensor)>, lr: f64) -> Self {
        Self::over(Params::adopt(params), lr)
    }

    /// Over parameters already in one buffer.
    fn over(params: Params, lr: f64) -> Self {
        Self {
            lr,
            t: 0,
            m: params.flat.zeros_like(),
            v: params.flat.zeros_like(),
            params,
        }
    }

    /// Back to a fresh optimiser: moments zero, step count 0 (the parameters stay).
    pub fn reset(&mut self) {
        self.t = 0;
        let _ = self.m.zero_();
        let _ = self.v.zero_();
    }

    /// One step along `grads`, one per parameter in name order (an undefined one: that parameter
    /// and its moments stay).
    pub fn step_with(&mut self, grads: &[Tensor]) {
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - Self::BETA1.powi(t);
        let bc2 = 1.0 - Self::BETA2.powi(t);
        // p -= lr m_hat / (sqrt(v_hat) + eps), with the bias corrections folded into the scalars.
        let step = self.lr * bc2.sqrt() / bc1;
        let eps = Self::EPS * bc2.sqrt();
        let (b1, b2) = ((1.0 - Self::BETA1) as f32, (1.0 - Self::BETA2) as f32);
        let (step, eps) = (step as f32, eps as f32);
        // SAFETY: the parameter buffer and the moments are this optimiser's own; the update's
        // graph, the only other user of the parameters, is gone when `Sac` steps.
        let (p, m, v) = unsafe {
            (
                f32s_mut(&mut self.params.flat),
                f32s_mut(&mut self.m),
                f32s_mut(&mut self.v),
            )
        };
        for ((o, n, _), g) in self.params.spans.iter().zip(grads) {
            if !g.defined() {
                continue;
            }
            let g = g.to_kind(Kind::Float).contiguous();
            // SAFETY: a fresh contiguous tensor read only here.
            let g = unsafe { f32s(&g) };
            let r = *o as usize..(*o + *n) as usize;
            assert_eq!(g.len(), r.len(), "a gradient of its parameter's size");
            for (((p, m), v), &g) in p[r.clone()]
                .iter_mut()
                .zip(&mut m[r.clone()])
                .zip(&mut v[r])
                .zip(g.iter())
            {
                *m += b1 * (g - *m);
                *v += b2 * (g * g - *v);
                *p -= step * *m / (v.sqrt() + eps);
            }
        }
    }

    /// The parameters, in name order.
    fn tensors(&self) -> Vec<Tensor> {
        self.params
            .named
            .iter()
            .map(|(_, p)| p.shallow_clone())
            .collect()
    }

    fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (i, (name, _)) in self.params.named.iter().enumerate() {
            out.push((format!("{prefix}.m.{name}"), self.params.view(&self.m, i)));
            out.push((format!("{prefix}.v.{name}"), self.params.view(&self.v, i)));
        }
        out
    }

    fn load(&mut self, prefix: &str, t: u64, src: &HashMap<String, Tensor>) -> Result<(), String> {
        tch::no_grad(|| {
            for i in 0..self.params.named.len() {
                let name = &self.params.named[i].0;
                for (kind, buf) in [("m", &self.m), ("v", &self.v)] {
                    let key = format!("{prefix}.{kind}.{name}");
                    let s = src.get(&key).ok_or_else(|| format!("no tensor {key}"))?;
                    let mut dst = self.params.view(buf, i);
                    if s.size() != dst.size() {
                        return Err(format!(
                            "{key}: shape {:?}, expected {:?}",
                            s.size(),
                            dst.size()
                        ));
                    }
                    dst.copy_(s);
                }
            }
            Ok(())
        })?;
        self.t = t;
        Ok(())
    }
}

/// A preallocated f32 replay buffer of (s, a, r, s', terminated).
pub struct Replay {
    obs_dim: usize,
    act_dim: usize,
    cap: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

impl Replay {
    /// An empty buffer of `cap` transitions (allocated now).
    pub fn new(cap: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            cap,
            len: 0,
            next: 0,
            obs: vec![0.0; cap * obs_dim],
            act: vec![0.0; cap * act_dim],
            rew: vec![0.0; cap],
            next_obs: vec![0.0; cap * obs_dim],
            terminated: vec![0.0; cap],
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Index of the newest transition.
    pub fn newest(&self) -> Option<usize> {
        (self.len > 0).then(|| (self.next + self.cap - 1) % self.cap)
    }

    /// Stores a transition (the oldest is overwritten when full). `terminated`: success or failure
    /// (not a time-limit truncation, which bootstraps).
    pub fn push(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], terminated: bool) {
        let i = self.next;
        self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(s);
        self.act[i * self.act_dim..(i + 1) * self.act_dim].copy_from_slice(a);
        self.rew[i] = r;
        self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(s2);
        self.terminated[i] = f32::from(u8::from(terminated));
        self.next = (i + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }

    /// Batch indices: with CER, `batch - 1` uniform ones plus the newest; without, `batch` uniform.
    pub fn sample_indices(
        &self,
        batch: usize,
        cer: bool,
        mut uniform: impl FnMut(usize) -> usize,
    ) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..batch.saturating_sub(usize::from(cer)))
            .map(|_| uniform(self.len))
            .collect();
        if cer && let Some(n) = self.newest() {
            idx.push(n);
        }
        idx
    }

    /// The batch as tensors (s, a, r, s', terminated), the states standardised by `norm`.
    pub fn batch(&self, idx: &[usize], norm: &Standardizer) -> Batch {
        let mut out = Batch::zeros(idx.len(), self.obs_dim, self.act_dim);
        self.batch_into(idx, norm, &mut out);
        out
    }

    /// [`Replay::batch`] into the tensors of `out` (made by [`Batch::zeros`] for `idx.len()`
    /// transitions of this buffer's sizes), without allocating: training reuses one batch.
    ///
    /// # Panics
    /// If `out` has other sizes.
    pub fn batch_into(&self, idx: &[usize], norm: &Standardizer, out: &mut Batch) {
        let rows = idx.len();
        let gather = |src: &[f32], d: usize, norm: Option<&Standardizer>, dst: &mut Tensor| {
            assert_eq!(
                dst.size(),
                [rows as i64, d as i64],
                "a batch of this buffer's sizes"
            );
            // SAFETY: `out` is borrowed mutably, and its tensors are only read by an update's
            // graph, which is gone when the update returns.
            let dst = unsafe { f32s_mut(dst) };
            for (&i, row_out) in idx.iter().zip(dst.chunks_exact_mut(d)) {
                let row = &src[i * d..(i + 1) * d];
                match norm {
                    Some(n) => n.write(row, row_out),
                    None => row_out.copy_from_slice(row),
                }
            }
        };
        gather(&self.obs, self.obs_dim, Some(norm), &mut out.s);
        gather(&self.act, self.act_dim, None, &mut out.a);
        gather(&self.rew, 1, None, &mut out.r);
        gather(&self.next_obs, self.obs_dim, Some(norm), &mut out.s2);
        gather(&self.terminated, 1, None, &mut out.terminated);
    }

    /// Writes the stored transitions to `path` atomically: a magic line, six little-endian u64
    /// (capacity, obs, act, len, next, 0) and the f32 arrays up to `len`.
    ///
    /// # Errors
    /// [`CheckpointError::Io`].
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        use std::io::Write;
        crate::util::fs::write_atomic_with(path, |f| {
            let mut w = std::io::BufWriter::new(f);
            w.write_all(REPLAY_MAGIC)?;
            for n in [self.cap, self.obs_dim, self.act_dim, self.len, self.next, 0] {
                w.write_all(&(n as u64).to_le_bytes())?;
            }
            let n = self.len;
            for (arr, d) in [
                (&self.obs, self.obs_dim),
                (&self.act, self.act_dim),
                (&self.rew, 1),
                (&self.next_obs, self.obs_dim),
                (&self.terminated, 1),
            ] {
                for x in &arr[..n * d] {
                    w.write_all(&x.to_le_bytes())?;
                }
            }
            w.flush()
        })
        .map_err(CheckpointError::from)
    }

    /// Reads what [`Replay::save`] wrote into this buffer (same capacity and sizes).
    ///
    /// # Errors
    /// [`CheckpointError`]: unreadable, truncated, or made for other sizes.
    pub fn load(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: p.clone(),
            source,
        })?;
        let bad = |what: String| CheckpointError::Mismatch {
            path: p.clone(),
            what,
        };
        let rest = bytes
            .strip_prefix(REPLAY_MAGIC)
            .ok_or_else(|| bad("not a gustpilot replay file".into()))?;
        if rest.len() < 48 {
            return Err(bad("truncated header".into()));
        }
        let word = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&rest[i * 8..i * 8 + 8]);
            u64::from_le_bytes(b) as usize
        };
        let (cap, obs, act, len, next) = (word(0), word(1), word(2), word(3), word(4));
        if (cap, obs, act) != (self.cap, self.obs_dim, self.act_dim) {
            return Err(bad(format!(
                "made for capacity {cap}, obs {obs}, act {act}; this run has {}, {}, {}",
                self.cap, self.obs_dim, self.act_dim
            )));
        }
        if len > cap || next >= cap.max(1) || (len < cap && next != len) {
            return Err(bad(format!("len {len}, next {next} inconsistent")));
        }
        let floats = len * (2 * obs + act + 2);
        let data = &rest[48..];
        if data.len() != floats * 4 {
            return Err(bad(format!(
                "{} data bytes, expected {}",
                data.len(),
                floats * 4
            )));
        }
        let mut vals = data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        for (arr, d) in [
            (&mut self.obs, obs),
            (&mut self.act, act),
            (&mut self.rew, 1),
            (&mut self.next_obs, obs),
            (&mut self.terminated, 1),
        ] {
            for x in &mut arr[..len * d] {
                *x = vals.next().unwrap_or(0.0);
            }
        }
        self.len = len;
        self.next = next;
        Ok(())
    }
}

const REPLAY_MAGIC: &[u8] = b"gustpilot-replay/1\n";

/// The observation standardisation of a batch: `(x - mean) / sqrt(var + 1e-8)` clipped to
/// [-10, 10], as [`crate::task::RunningNorm::normalize_into`] and the policy file apply it.
#[derive(Debug, Clone)]
pub struct Standardizer {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
}

impl Standardizer {
    /// No change (mean 0, variance 1).
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            inv_std: vec![1.0; dim],
        }
    }

    /// From running statistics (the identity while they are empty).
    pub fn from_norm(n: &crate::task::RunningNorm) -> Self {
        if n.count <= 0.0 {
            return Self::identity(n.dim());
        }
        Self {
            mean: n.mean.iter().map(|&m| m as f32).collect(),
            inv_std: n
                .var
                .iter()
                .map(|&v| (1.0 / (v + crate::task::NORM_EPS).sqrt()) as f32)
                .collect(),
        }
    }

    /// Appends the standardised `x` to `out`.
    pub fn extend(&self, x: &[f32], out: &mut Vec<f32>) {
        let start = out.len();
        out.resize(start + x.len(), 0.0);
        self.write(x, &mut out[start..]);
    }

    /// Writes the standardised `x` into `out` (of `x`'s length).
    pub fn write(&self, x: &[f32], out: &mut [f32]) {
        let clip = crate::task::NORM_CLIP as f32;
        for (((o, &x), &m), &k) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.inv_std) {
            *o = ((x - m) * k).clamp(-clip, clip);
        }
    }
}

/// A training batch (states standardised).
pub struct Batch {
    /// States [B, obs].
    pub s: Tensor,
    /// Actions [B, act].
    pub a: Tensor,
    /// Rewards [B, 1].
    pub r: Tensor,
    /// Next states [B, obs].
    pub s2: Tensor,
    /// 1 where the episode terminated (success/failure), 0 otherwise (also on truncation) [B, 1].
    pub terminated: Tensor,
}

impl Batch {
    /// A batch of `rows` zero transitions, to fill with [`Replay::batch_into`].
    pub fn zeros(rows: usize, obs: usize, act: usize) -> Self {
        let z = |d: usize| Tensor::zeros([rows as i64, d as i64], (Kind::Float, Device::Cpu));
        Self {
            s: z(obs),
            a: z(act),
            r: z(1),
            s2: z(obs),
            terminated: z(1),
        }
    }
}

/// The standard normal draws of one update: for the policy's actions at s, and (v2) at s'.
pub struct Noise {
    /// [B, act] for a ~ pi(.|s).
    pub pi: Tensor,
    /// [B, act] for a' ~ pi(.|s') (used by v2 only).
    pub next: Tensor,
}

impl Noise {
    /// Fresh draws from `rng` for a batch of `batch` and `act` actions.
    pub fn draw(rng: &mut ChaCha8Rng, batch: usize, act: usize, variant: Variant) -> Self {
        let pi = normal_tensor(rng, batch, act);
        let next = match variant {
            Variant::V2 => normal_tensor(rng, batch, act),
            Variant::Original => {
                Tensor::zeros([batch as i64, act as i64], (Kind::Float, Device::Cpu))
            }
        };
        Self { pi, next }
    }
}

/// The losses of one update (before the step), and the temperature used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    /// J_V (0 in v2).
    pub v: f64,
    /// J_Q of Q1.
    pub q1: f64,
    /// J_Q of Q2.
    pub q2: f64,
    /// J_pi.
    pub pi: f64,
    /// J_alpha (0 in the original variant).
    pub alpha_loss: f64,
    /// alpha.
    pub alpha: f64,
    /// Mean log pi(a|s) of the batch's fresh actions, of the action in its bounds (minus the
    /// entropy estimate; the [-1, 1]^n one is this plus the sum of log half-ranges).
    pub log_pi: f64,
}

impl Losses {
    /// The fields' names, in the order of [`Losses::to_array`] (the columns of `losses.csv`).
    pub const NAMES: [&'static str; 7] = ["q1", "q2", "v", "pi", "alpha_loss", "alpha", "log_pi"];

    /// The values in [`Losses::NAMES`] order.
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.q1,
            self.q2,
            self.v,
            self.pi,
            self.alpha_loss,
            self.alpha,
            self.log_pi,
        ]
    }

    /// From values in [`Losses::NAMES`] order.
    pub fn from_array(a: [f64; 7]) -> Self {
        let [q1, q2, v, pi, alpha_loss, alpha, log_pi] = a;
        Self {
            v,
            q1,
            q2,
            pi,
            alpha_loss,
            alpha,
            log_pi,
        }
    }
}

/// A network and its variables.
pub struct Net {
    /// Its variables.
    pub vs: nn::VarStore,
    params: Params,
    trunk: Mlp,
    out: nn::Linear,
}

impl Net {
    fn new(input: i64, hidden: &[i64]) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let p = vs.root();
        let last = *hidden.last().unwrap_or(&input);
        let trunk = Mlp::new(&p, input, hidden);
        let out = nn::linear(&p / "out", last, 1, Default::default());
        let params = Params::of_store(&vs);
        Self {
            vs,
            params,
            trunk,
            out,
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.out.forward(&self.trunk.forward(x))
    }

    /// For a network of `[s, a]`: its first layer's pre-activation `[s, a] W^T + b` (one product
    /// with the whole, contiguous weight).
    fn first_layer(&self, s: &Tensor, a: &Tensor) -> Tensor {
        self.trunk.layers[0].forward(&Tensor::cat(&[s, a], 1))
    }

    /// The same network at `[s, a2]` from the pre-activation `pre` at `[s, a]`
    /// ([`Net::first_layer`]), with its weights as constants (the gradient reaches `a2` only):
    /// `pre + (a2 - a) W_a^T`, where W_a is the first layer's action columns (a small product).
    fn first_layer_moved(&self, pre: &Tensor, a: &Tensor, a2: &Tensor) -> Tensor {
        let w = &self.trunk.layers[0].ws;
        let (in_dim, act) = (w.size()[1], a.size()[1]);
        let wa = w.narrow(1, in_dim - act, act).detach();
        pre.detach() + (a2 - a).linear::<Tensor>(&wa, None)
    }

    /// The rest of the network from its first layer's pre-activation; with `detach`, the weights
    /// are constants.
    fn after_first(&self, pre: &Tensor, detach: bool) -> Tensor {
        let mut h = pre.leaky_relu();
        for l in &self.trunk.layers[1..] {
            h = linear_with(&h, l, detach);
            let _ = h.leaky_relu_();
        }
        linear_with(&h, &self.out, detach)
    }

    fn copy_from(&mut self, other: &Net) -> Result<(), tch::TchError> {
        self.vs.copy(&other.vs)
    }

    /// target <- tau self + (1 - tau) target.
    fn polyak_into(&self, target: &mut Net, tau: f64) {
        self.params.polyak_into(&mut target.params, tau);
    }
}

/// The critic side of each variant (one per agent, so the variants' sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum Critic {
    Original {
        v: Net,
        v_target: Net,
        opt_v: Adam,
    },
    V2 {
        q_target: Box<[Net; 2]>,
        log_alpha: Tensor,
        opt_alpha: Adam,
        target_entropy: f64,
    },
}

/// How an update computes its losses and gradients: the same mathematics either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateForm {
    /// Shared products, one backward pass ([`Sac::fused_graph`]): what training uses.
    Fused,
    /// Each loss on its own, one backward pass each ([`Sac::reference_graph`]).
    Reference,
}

/// J_pi and what the value and temperature losses take from it.
struct PolicyLoss {
    /// J_pi.
    loss: Tensor,
    /// log pi(a~|s) of the batch's fresh actions, [B, 1].
    logp: Tensor,
    /// min_i Q_i(s, a~), [B, 1] (the Q networks as constants).
    min_q: Tensor,
}

/// How a matrix product of an update lays out its operands (weights are stored [out, in]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operands {
    /// A layer's forward: x [m, k] times W^T (W is [n, k]).
    Forward,
    /// A weight's gradient: g^T (g is [k, m]) times x [k, n].
    WeightGrad,
    /// An input's gradient: g [m, k] times W [k, n].
    InputGrad,
}

/// One matrix product of an update: [m, k] x [k, n].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatMul {
    /// Rows of the result.
    pub m: i64,
    /// The contracted dimension.
    pub k: i64,
    /// Columns of the result.
    pub n: i64,
    /// The operands' layout.
    pub operands: Operands,
}

impl MatMul {
    /// Floating-point operations (2 m k n).
    pub fn flop(&self) -> f64 {
        2.0 * (self.m * self.k * self.n) as f64
    }
}

/// The loss tensors of one update, before any step.
struct Graph {
    pi: Tensor,
    q: [Tensor; 2],
    v: Option<Tensor>,
    alpha: Option<Tensor>,
    alpha_value: f64,
    log_pi: f64,
}

/// The agent: policy, two soft Q networks, V and its target (or, in v2, two target Q networks and
/// a learned temperature), one Adam optimiser each.
pub struct Sac {
    /// Settings.
    pub cfg: SacConfig,
    /// Policy variables.
    pub pi_vs: nn::VarStore,
    /// The policy.
    pub actor: Actor,
    q: [Net; 2],
    critic: Critic,
    opt_pi: Adam,
    opt_q: [Adam; 2],
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// libtorch refused the file.
    #[error("{path}: {source}")]
    Torch {
        /// The file.
        path: String,
        /// The cause.
        source: tch::TchError,
    },
    /// The file does not fit this agent.
    #[error("{path}: {what}")]
    Mismatch {
        /// The file.
        path: String,
        /// What does not fit.
        what: String,
    },
}

impl From<crate::util::fs::WriteError> for CheckpointError {
    fn from(e: crate::util::fs::WriteError) -> Self {
        CheckpointError::Io {
            path: e.path.display().to_string(),
            source: e.source,
        }
    }
}

impl Sac {
    /// A fresh agent for `obs_dim` states and actions within [low, high]. Sets the process's
    /// allocator for the update loop first ([`keep_freed_memory`]).
    ///
    /// # Errors
    /// If libtorch fails to set the networks up.
    pub fn new(
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        cfg: SacConfig,
    ) -> Result<Self, tch::TchError> {
        keep_freed_memory();
        let (o, a) = (obs_dim as i64, low.len() as i64);
        let pi_vs = nn::VarStore::new(Device::Cpu);
        let actor = Actor::new(&pi_vs.root(), o, a, &cfg.hidden, low, high, &cfg);
        let q = [Net::new(o + a, &cfg.hidden), Net::new(o + a, &cfg.hidden)];
        let critic = match cfg.variant {
            Variant::Original => {
                let v = Net::new(o, &cfg.hidden);
                let mut v_target = Net::new(o, &cfg.hidden);
                v_target.copy_from(&v)?;
                Critic::Original {
                    opt_v: Adam::over(v.params.share(), cfg.lr),
                    v,
                    v_target,
                }
            }
            Variant::V2 => {
                let mut q_target =
                    Box::new([Net::new(o + a, &cfg.hidden), Net::new(o + a, &cfg.hidden)]);
                q_target[0].copy_from(&q[0])?;
                q_target[1].copy_from(&q[1])?;
                let log_alpha =
                    Tensor::from_slice(&[cfg.alpha.ln() as f32]).set_requires_grad(true);
                Critic::V2 {
                    q_target,
                    opt_alpha: Adam::new(
                        vec![("log_alpha".into(), log_alpha.shallow_clone())],
                        cfg.lr,
                    ),
                    log_alpha,
                    target_entropy: cfg.target_entropy.unwrap_or(-(a as f64)),
                }
            }
        };
        Ok(Self {
            opt_pi: Adam::over(Params::of_store(&pi_vs), cfg.lr),
            opt_q: [
                Adam::over(q[0].params.share(), cfg.lr),
                Adam::over(q[1].params.share(), cfg.lr),
            ],
            cfg,
            pi_vs,
            actor,
            q,
            critic,
        })
    }

    /// The temperature now.
    pub fn alpha(&self) -> f64 {
        match &self.critic {
            Critic::Original { .. } => self.cfg.alpha,
            Critic::V2 { log_alpha, .. } => log_alpha.double_value(&[0]).exp(),
        }
    }

    /// The critics' input for an action in its own units: itself, or its unit-box image.
    fn critic_action(&self, a: &Tensor) -> Tensor {
        if self.cfg.unit_actions {
            self.actor.unscale_action(a)
        } else {
            a.shallow_clone()
        }
    }

    fn q_of(&self, i: usize, s: &Tensor, a: &Tensor) -> Tensor {
        self.q[i].forward(&Tensor::cat(&[s, &self.critic_action(a)], 1))
    }

    /// The soft value of s' the Q networks regress towards: V_bar(s') in the original variant,
    /// min_i Q_bar_i(s', a') - alpha log pi(a'|s') with a' ~ pi(.|s') in v2.
    fn next_value(&self, b: &Batch, noise: &Noise, alpha: f64) -> Tensor {
        match &self.critic {
            Critic::Original { v_target, .. } => v_target.forward(&b.s2),
            Critic::V2 { q_target, .. } => {
                let (a2, logp2, _, _) = self.actor.sample_with(&b.s2, &noise.next);
                let sa = Tensor::cat(&[&b.s2, &self.critic_action(&a2)], 1);
                q_target[0].forward(&sa).minimum(&q_target[1].forward(&sa))
                    - logp2.unsqueeze(1) * alpha
            }
        }
    }

    /// Every loss of an update on `b`, each with the parameters as they are now, in the
    /// straightforward form (each network on its own input, the policy's two heads apart). Kept as
    /// the reference that [`Sac::fused_graph`] is tested against (`tests` and the `sac_update`
    /// benchmark).
    fn reference_graph(&self, b: &Batch, noise: &Noise) -> Graph {
        let alpha = self.alpha();
        // J_Q = E[0.5 (Q(s, a) - (r + gamma (1 - terminated) next_value(s')))^2], for Q1 and Q2.
        let y = tch::no_grad(|| {
            &b.r + (1.0 - &b.terminated) * self.cfg.gamma * self.next_value(b, noise, alpha)
        });
        let q_loss = |i: usize| {
            (self.q_of(i, &b.s, &b.a) - &y)
                .pow_tensor_scalar(2)
                .mean(Kind::Float)
                * 0.5
        };
        let q = [q_loss(0), q_loss(1)];
        // J_pi = E[alpha log pi(a|s) - min_i Q_i(s, a)], a reparameterised, plus the reference
        // code's mean and log-std regularisation.
        let (a, logp, mean, log_std) = self.actor.sample_with(&b.s, &noise.pi);
        let min_q = self.q_of(0, &b.s, &a).minimum(&self.q_of(1, &b.s, &a));
        let logp = logp.unsqueeze(1);
        let reg = (mean.pow_tensor_scalar(2).mean(Kind::Float)
            + log_std.pow_tensor_scalar(2).mean(Kind::Float))
            * self.cfg.policy_reg;
        let pi = (&logp * alpha - &min_q).mean(Kind::Float) + reg;
        let log_pi = logp.mean(Kind::Float).double_value(&[]);
        let (v, alpha_loss) = self.temperature_or_value_loss(b, &min_q, &logp, alpha);
        Graph {
            pi,
            q,
            v,
            alpha: alpha_loss,
            alpha_value: alpha,
            log_pi,
        }
    }

    /// The losses of [`Sac::reference_graph`], computed with less work and built so that one
    /// backward pass of their sum gives every network its own loss's gradient:
    /// - each Q network's first layer is one product at the batch's `[s, a]`; at `[s, a~pi]` it is
    ///   that plus the small product `(a~pi - a) W_a^T` of the action columns alone;
    /// - Q(s, a~pi) in J_pi and the V target sees the Q weights as constants (detached), so J_pi's
    ///   gradient reaches the policy only, through the action, as `run_backward` on the policy's
    ///   parameters gives it in the reference form (which also skips the Q weights);
    /// - the policy's mean and log-std heads are one matrix product.
    ///
    /// The same mathematics: the losses and gradients equal the reference's to float rounding
    /// (`fused_update_matches_the_reference`).
    fn fused_graph(&self, b: &Batch, noise: &Noise) -> Graph {
        let alpha = self.alpha();
        let y = self.q_target(b, noise, alpha);
        let a = self.critic_action(&b.a);
        let pre = [
            self.q[0].first_layer(&b.s, &a),
            self.q[1].first_layer(&b.s, &a),
        ];
        let q = self.q_losses(&pre, &y);
        let p = self.policy_loss(b, noise, &a, &pre, alpha);
        let (v, alpha_loss) = self.temperature_or_value_loss(b, &p.min_q, &p.logp, alpha);
        Graph {
            log_pi: p.logp.mean(Kind::Float).double_value(&[]),
            pi: p.loss,
            q,
            v,
            alpha: alpha_loss,
            alpha_value: alpha,
        }
    }

    /// The Q networks' regression target, without gradient:
    /// y = r + gamma (1 - terminated) next_value(s').
    fn q_target(&self, b: &Batch, noise: &Noise, alpha: f64) -> Tensor {
        tch::no_grad(|| {
            &b.r + (1.0 - &b.terminated) * self.cfg.gamma * self.next_value(b, noise, alpha)
        })
    }

    /// J_Q(theta_i) = E[0.5 (Q_i(s, a) - y)^2] for Q1 and Q2, from their first layers' `pre` at
    /// the batch's `[s, a]`.
    fn q_losses(&self, pre: &[Tensor; 2], y: &Tensor) -> [Tensor; 2] {
        let j = |i: usize| {
            (self.q[i].after_first(&pre[i], false) - y)
                .pow_tensor_scalar(2)
                .mean(Kind::Float)
                * 0.5
        };
        [j(0), j(1)]
    }

    /// J_pi(phi) = E[alpha log pi(a~|s) - min_i Q_i(s, a~)], a~ reparameterised, plus the reference
    /// code's mean and log-std regularisation; the Q networks are constants here (from their first
    /// layers' `pre` at the batch's `[s, a]`), so the gradient reaches the policy only.
    fn policy_loss(
        &self,
        b: &Batch,
        noise: &Noise,
        a_data: &Tensor,
        pre: &[Tensor; 2],
        alpha: f64,
    ) -> PolicyLoss {
        let (a, logp, mean, log_std) = self.actor.sample_fused(&b.s, &noise.pi);
        let a = self.critic_action(&a);
        let q = |i: usize| {
            let moved = self.q[i].first_layer_moved(&pre[i], a_data, &a);
            self.q[i].after_first(&moved, true)
        };
        let min_q = q(0).minimum(&q(1));
        let logp = logp.unsqueeze(1);
        let reg = (mean.pow_tensor_scalar(2).mean(Kind::Float)
            + log_std.pow_tensor_scalar(2).mean(Kind::Float))
            * self.cfg.policy_reg;
        PolicyLoss {
            loss: (&logp * alpha - &min_q).mean(Kind::Float) + reg,
            logp,
            min_q,
        }
    }

    /// J_V (original) or J_alpha (v2) from the batch's fresh actions: the same in both forms.
    fn temperature_or_value_loss(
        &self,
        b: &Batch,
        min_q: &Tensor,
        logp: &Tensor,
        alpha: f64,
    ) -> (Option<Tensor>, Option<Tensor>) {
        match &self.critic {
            // J_V = E[0.5 (V(s) - (min_i Q_i(s, a~pi) - alpha log pi(a|s)))^2], the target
            // without gradient (the same fresh action as J_pi, as the reference code does).
            Critic::Original { v, .. } => {
                let target = (min_q - logp * alpha).detach();
                let j = (v.forward(&b.s) - target)
                    .pow_tensor_scalar(2)
                    .mean(Kind::Float)
                    * 0.5;
                (Some(j), None)
            }
            // J_alpha = E[-log alpha (log pi(a|s) + target_entropy)], with the entropy of the
            // [-1, 1]^n action (as SB3 measures it), so the target means the same for every
            // action scale: log pi_[-1,1] = log pi + sum log scale.
            Critic::V2 {
                log_alpha,
                target_entropy,
                ..
            } => {
                let squashed = logp.detach() + self.actor.logp_offset();
                let j = -(log_alpha * (squashed + *target_entropy)).mean(Kind::Float);
                (None, Some(j))
            }
        }
    }

    fn values(g: &Graph) -> Losses {
        let val = |t: &Option<Tensor>| t.as_ref().map_or(0.0, |t| t.double_value(&[]));
        Losses {
            v: val(&g.v),
            q1: g.q[0].double_value(&[]),
            q2: g.q[1].double_value(&[]),
            pi: g.pi.double_value(&[]),
            alpha_loss: val(&g.alpha),
            alpha: g.alpha_value,
            log_pi: g.log_pi,
        }
    }

    /// The graph of `form`.
    fn graph(&self, b: &Batch, noise: &Noise, form: UpdateForm) -> Graph {
        match form {
            UpdateForm::Fused => self.fused_graph(b, noise),
            UpdateForm::Reference => self.reference_graph(b, noise),
        }
    }

    /// Each optimiser's gradients (in its parameters' order, [`Sac::optimizers`]' order): one
    /// backward pass of the losses' sum (fused), or one per loss (reference).
    fn gradients_of(&self, g: &Graph, form: UpdateForm) -> Vec<Vec<Tensor>> {
        let params: Vec<Vec<Tensor>> = self.optimizers().iter().map(|(_, o)| o.tensors()).collect();
        let last = g.v.as_ref().or(g.alpha.as_ref());
        match form {
            UpdateForm::Fused => {
                let mut total = &g.pi + &g.q[0] + &g.q[1];
                if let Some(j) = last {
                    total += j;
                }
                let all: Vec<&Tensor> = params.iter().flatten().collect();
                let mut grads = Tensor::run_backward(&[&total], &all, false, false).into_iter();
                params
                    .iter()
                    .map(|p| grads.by_ref().take(p.len()).collect())
                    .collect()
            }
            UpdateForm::Reference => {
                let losses = [Some(&g.pi), Some(&g.q[0]), Some(&g.q[1]), last];
                losses
                    .iter()
                    .zip(&params)
                    .map(|(j, p)| match j {
                        Some(j) => Tensor::run_backward(&[*j], p, false, false),
                        None => p.iter().map(|_| Tensor::new()).collect(),
                    })
                    .collect()
            }
        }
    }

    /// The losses on `b` with `noise`, changing nothing.
    pub fn losses(&self, b: &Batch, noise: &Noise) -> Losses {
        Self::values(&self.fused_graph(b, noise))
    }

    /// The losses and every network's gradient (by `net/variable` name, as in checkpoints) of an
    /// update on `b` with `noise` in `form`, changing nothing.
    pub fn gradients(
        &self,
        b: &Batch,
        noise: &Noise,
        form: UpdateForm,
    ) -> (Losses, Vec<(String, Tensor)>) {
        let g = self.graph(b, noise, form);
        let losses = Self::values(&g);
        let grads = self.gradients_of(&g, form);
        let mut named = Vec::new();
        for ((net, opt), gs) in self.optimizers().iter().zip(grads) {
            for ((name, _), t) in opt.params.named.iter().zip(gs) {
                named.push((format!("{net}/{name}"), t));
            }
        }
        (losses, named)
    }

    /// One update on `b`: every loss with the current parameters, one Adam step of every network,
    /// then the Polyak update of the targets. Draws the policy's noise from `rng`. Returns the
    /// losses before the step.
    pub fn update(&mut self, b: &Batch, rng: &mut ChaCha8Rng) -> Losses {
        let batch = b.s.size()[0] as usize;
        let noise = Noise::draw(rng, batch, self.actor.act_dim(), self.cfg.variant);
        self.update_with(b, &noise)
    }

    /// [`Sac::update`] with given noise.
    pub fn update_with(&mut self, b: &Batch, noise: &Noise) -> Losses {
        self.update_in(b, noise, UpdateForm::Fused)
    }

    /// [`Sac::update_with`] in `form` (the benchmark compares the two).
    pub fn update_in(&mut self, b: &Batch, noise: &Noise, form: UpdateForm) -> Losses {
        let g = self.graph(b, noise, form);
        let out = Self::values(&g);
        let grads = self.gradients_of(&g, form);
        drop(g);
        self.step(&grads);
        out
    }

    /// One update of the critics alone on `b`: the Q networks and V (or, in v2, the Q networks and
    /// the temperature) take their Adam step and the targets their Polyak step; the policy stays as
    /// it is (policy evaluation of the actor of the moment; a warm start fits the critics to the
    /// policy it has cloned). Returns the losses before the step.
    pub fn update_critics(&mut self, b: &Batch, rng: &mut ChaCha8Rng) -> Losses {
        let batch = b.s.size()[0] as usize;
        let noise = Noise::draw(rng, batch, self.actor.act_dim(), self.cfg.variant);
        let g = self.graph(b, &noise, UpdateForm::Fused);
        let out = Self::values(&g);
        let mut grads = self.gradients_of(&g, UpdateForm::Fused);
        drop(g);
        for t in &mut grads[0] {
            *t = Tensor::new();
        }
        self.step(&grads);
        out
    }

    /// One step of behaviour cloning: the policy's deterministic action `tanh(mean)` regressed onto
    /// `teacher` (actions in their own units, as the replay holds them) on the standardised states
    /// `s`, by the mean squared error on the [-1, 1] box, with the policy's own Adam. The log-std head
    /// is left as it is (SAC's entropy term owns it). Returns the loss before the step.
    pub fn clone_step(&mut self, s: &Tensor, teacher: &Tensor) -> f64 {
        let want = self.actor.unscale_action(teacher).clamp(-1.0, 1.0);
        let (mean, _) = self.actor.dist(s);
        let loss = (mean.tanh() - want).pow_tensor_scalar(2).mean(Kind::Float);
        let params = self.opt_pi.tensors();
        let grads = Tensor::run_backward(&[&loss], &params, false, false);
        let value = loss.double_value(&[]);
        drop(loss);
        self.opt_pi.step_with(&grads);
        value
    }

    /// Gives the policy a fresh Adam (moments zero, step count 0), keeping its parameters: after
    /// behaviour cloning the moments are the cloning loss's, and SAC's policy steps then start
    /// from those of its own gradients instead.
    pub fn reset_policy_optimizer(&mut self) {
        self.opt_pi.reset();
    }

    /// Every optimiser's Adam step along `grads` ([`Sac::gradients_of`]), then the Polyak update of
    /// the targets. An optimiser whose gradients are all undefined does not step (its step count
    /// stays).
    fn step(&mut self, grads: &[Vec<Tensor>]) {
        if grads[0].iter().any(Tensor::defined) {
            self.opt_pi.step_with(&grads[0]);
        }
        self.opt_q[0].step_with(&grads[1]);
        self.opt_q[1].step_with(&grads[2]);
        let tau = self.cfg.tau;
        match &mut self.critic {
            Critic::Original { v, v_target, opt_v } => {
                opt_v.step_with(&grads[3]);
                v.polyak_into(v_target, tau);
            }
            Critic::V2 {
                q_target,
                opt_alpha,
                ..
            } => {
                opt_alpha.step_with(&grads[3]);
                let [t0, t1] = &mut **q_target;
                self.q[0].polyak_into(t0, tau);
                self.q[1].polyak_into(t1, tau);
            }
        }
    }

    /// Every matrix product of one [`Sac::update_with`] on a batch of `batch` (forward and
    /// backward, as autograd runs them): the floor that the `sac_update` benchmark times alone.
    pub fn update_matmuls(&self, batch: usize) -> Vec<MatMul> {
        let b = batch as i64;
        let hidden = &self.cfg.hidden;
        let obs = self.actor.trunk.layers[0].ws.size()[1];
        let act = self.actor.act_dim() as i64;
        let mut out = Vec::new();
        let mut mm = |m, k, n, operands| out.push(MatMul { m, k, n, operands });
        let (first, last) = (hidden[0], hidden[hidden.len() - 1]);
        let pairs: Vec<(i64, i64)> = hidden.windows(2).map(|w| (w[0], w[1])).collect();
        // Forward through the hidden layers after the first, then the head of width `head`.
        let trunk_forward = |mm: &mut dyn FnMut(i64, i64, i64, Operands), head: i64| {
            for &(i, o) in &pairs {
                mm(b, i, o, Operands::Forward);
            }
            mm(b, last, head, Operands::Forward);
        };
        // The targets.
        match self.cfg.variant {
            Variant::Original => {
                mm(b, obs, first, Operands::Forward);
                trunk_forward(&mut mm, 1);
            }
            Variant::V2 => {
                // a' ~ pi(.|s'): the trunk and the two heads; then both target Q networks.
                mm(b, obs, first, Operands::Forward);
                for &(i, o) in &pairs {
                    mm(b, i, o, Operands::Forward);
                }
                mm(b, last, act, Operands::Forward);
                mm(b, last, act, Operands::Forward);
                for _ in 0..2 {
                    mm(b, obs + act, first, Operands::Forward);
                    trunk_forward(&mut mm, 1);
                }
            }
        }
        // Q(s, a) (its first layer at [s, a]) and Q(s, a~pi) (that plus the action columns' product
        // with a~pi - a), and J_Q's backward.
        for _ in 0..2 {
            mm(b, obs + act, first, Operands::Forward);
            trunk_forward(&mut mm, 1);
            mm(b, act, first, Operands::Forward);
            trunk_forward(&mut mm, 1);
            // J_Q: every weight's gradient, the inputs' gradients above the first layer.
            mm(first, b, obs + act, Operands::WeightGrad);
            for &(i, o) in &pairs {
                mm(o, b, i, Operands::WeightGrad);
            }
            mm(1, b, last, Operands::WeightGrad);
            mm(b, 1, last, Operands::InputGrad);
            for &(i, o) in pairs.iter().rev() {
                mm(b, o, i, Operands::InputGrad);
            }
            // J_pi through the constant Q network, down to the action.
            mm(b, 1, last, Operands::InputGrad);
            for &(i, o) in pairs.iter().rev() {
                mm(b, o, i, Operands::InputGrad);
            }
            mm(b, first, act, Operands::InputGrad);
        }
        // The policy at s (the two heads as one) and J_pi's backward into it.
        mm(b, obs, first, Operands::Forward);
        trunk_forward(&mut mm, 2 * act);
        mm(2 * act, b, last, Operands::WeightGrad);
        mm(b, 2 * act, last, Operands::InputGrad);
        for &(i, o) in pairs.iter().rev() {
            mm(o, b, i, Operands::WeightGrad);
            mm(b, o, i, Operands::InputGrad);
        }
        mm(first, b, obs, Operands::WeightGrad);
        // V(s) and J_V's backward.
        if self.cfg.variant == Variant::Original {
            mm(b, obs, first, Operands::Forward);
            trunk_forward(&mut mm, 1);
            mm(1, b, last, Operands::WeightGrad);
            mm(b, 1, last, Operands::InputGrad);
            for &(i, o) in pairs.iter().rev() {
                mm(o, b, i, Operands::WeightGrad);
                mm(b, o, i, Operands::InputGrad);
            }
            mm(first, b, obs, Operands::WeightGrad);
        }
        out
    }

    /// A stochastic action for one standardised state, noise from `rng`.
    pub fn act(&self, s: &[f32], rng: &mut ChaCha8Rng) -> Vec<f32> {
        let act = self.actor.act_dim();
        let noise = normal_tensor(rng, 1, act);
        let st = Tensor::from_slice(s).view([1, s.len() as i64]);
        let (a, _, _, _) = tch::no_grad(|| self.actor.sample_with(&st, &noise));
        Vec::<f32>::try_from(a.flatten(0, -1)).unwrap_or_else(|_| vec![0.0; act])
    }

    /// The deterministic action (tanh of the mean) for one standardised state.
    pub fn act_deterministic(&self, s: &[f32]) -> Vec<f32> {
        let act = self.actor.act_dim();
        let st = Tensor::from_slice(s).view([1, s.len() as i64]);
        let a = tch::no_grad(|| self.actor.deterministic(&st));
        Vec::<f32>::try_from(a.flatten(0, -1)).unwrap_or_else(|_| vec![0.0; act])
    }

    /// The policy as a `gustpilot-policy/1` file for the pure-Rust forward pass: the actor's layers
    /// (their tch names are the file's tensor names), the observation statistics it was trained with
    /// and the action bounds.
    pub fn export(
        &self,
        kind: crate::policy::ControllerChoice,
        obs_mean: &[f32],
        obs_var: &[f32],
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Result<crate::policy::net::PolicyNet, crate::policy::net::PolicyFileError> {
        let vars = self.pi_vs.variables();
        let linear = |name: &str| -> Result<
            crate::policy::net::Linear,
            crate::policy::net::PolicyFileError,
        > {
            let get = |suffix: &str| {
                vars.get(&format!("{name}.{suffix}")).ok_or_else(|| {
                    crate::policy::net::PolicyFileError::Format(format!(
                        "no variable {name}.{suffix}"
                    ))
                })
            };
            let w = get("weight")?;
            let size = w.size();
            let to_vec = |t: &Tensor| -> Result<Vec<f32>, crate::policy::net::PolicyFileError> {
                Vec::<f32>::try_from(t.to_kind(Kind::Float).flatten(0, -1))
                    .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))
            };
            Ok(crate::policy::net::Linear {
                out_dim: size[0] as usize,
                in_dim: size[1] as usize,
                weight: to_vec(w)?,
                bias: to_vec(get("bias")?)?,
            })
        };
        let mut layers = Vec::new();
        for i in 0..self.cfg.hidden.len() {
            layers.push(linear(&format!("actor.l{i}"))?);
        }
        let low: Vec<f32> = Vec::<f32>::try_from(&self.actor.low)
            .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))?;
        let high: Vec<f32> = Vec::<f32>::try_from(&self.actor.low + &self.actor.scale * 2.0)
            .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))?;
        let net = crate::policy::net::PolicyNet {
            kind,
            layers,
            mean_head: linear("actor.mean")?,
            negative_slope: 0.01,
            obs_mean: obs_mean.to_vec(),
            obs_var: obs_var.to_vec(),
            action_low: low,
            action_high: high,
            metadata,
        };
        net.validate()?;
        Ok(net)
    }

    /// Every variable store, by network name (for tests and checkpoints).
    pub fn stores(&self) -> Vec<(&'static str, &nn::VarStore)> {
        let mut v = vec![
            ("pi", &self.pi_vs),
            ("q1", &self.q[0].vs),
            ("q2", &self.q[1].vs),
        ];
        match &self.critic {
            Critic::Original {
                v: vn, v_target, ..
            } => {
                v.push(("v", &vn.vs));
                v.push(("v_target", &v_target.vs));
            }
            Critic::V2 { q_target, .. } => {
                v.push(("q1_target", &q_target[0].vs));
                v.push(("q2_target", &q_target[1].vs));
            }
        }
        v
    }

    fn optimizers(&self) -> Vec<(&'static str, &Adam)> {
        let mut v = vec![
            ("pi", &self.opt_pi),
            ("q1", &self.opt_q[0]),
            ("q2", &self.opt_q[1]),
        ];
        match &self.critic {
            Critic::Original { opt_v, .. } => v.push(("v", opt_v)),
            Critic::V2 { opt_alpha, .. } => v.push(("alpha", opt_alpha)),
        }
        v
    }

    /// Every tensor of the agent by name: the networks' variables (`net/var`), each Adam's moments
    /// (`adam.net.m.var`, `adam.net.v.var`) and step count (`adam_t`, one per optimiser), and in v2
    /// `log_alpha`.
    fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (net, vs) in self.stores() {
            let mut vars: Vec<_> = vs.variables().into_iter().collect();
            vars.sort_by(|a, b| a.0.cmp(&b.0));
            for (name, t) in vars {
                out.push((format!("{net}/{name}"), t.detach()));
            }
        }
        let mut steps = Vec::new();
        for (name, opt) in self.optimizers() {
            out.extend(opt.state(&format!("adam.{name}")));
            steps.push(opt.t as i64);
        }
        out.push(("adam_t".into(), Tensor::from_slice(&steps)));
        if let Critic::V2 { log_alpha, .. } = &self.critic {
            out.push(("log_alpha".into(), log_alpha.detach()));
        }
        out
    }

    /// Writes networks and optimiser states to `path` atomically ([`crate::util::fs::write_atomic`]):
    /// a safetensors file of `Sac::named_tensors` (f32, and the i64 step counts).
    ///
    /// # Errors
    /// [`CheckpointError`] naming the file.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let mismatch = |what: String| CheckpointError::Mismatch {
            path: path.display().to_string(),
            what,
        };
        let mut data = Vec::new();
        for (name, t) in self.named_tensors() {
            let t = t.contiguous();
            let (dtype, bytes): (safetensors::Dtype, Vec<u8>) = match t.kind() {
                Kind::Float => {
                    let v = Vec::<f32>::try_from(t.flatten(0, -1))
                        .map_err(|e| mismatch(format!("{name}: {e}")))?;
                    (
                        safetensors::Dtype::F32,
                        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    )
                }
                Kind::Int64 => {
                    let v = Vec::<i64>::try_from(t.flatten(0, -1))
                        .map_err(|e| mismatch(format!("{name}: {e}")))?;
                    (
                        safetensors::Dtype::I64,
                        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    )
                }
                k => return Err(mismatch(format!("{name}: tensors of {k:?} are not saved"))),
            };
            let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
            data.push((name, dtype, shape, bytes));
        }
        let views = data
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes.as_slice())
                    .map(|v| (name.clone(), v))
                    .map_err(|e| mismatch(format!("{name}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let bytes = safetensors::serialize(views, None).map_err(|e| mismatch(e.to_string()))?;
        crate::util::fs::write_atomic(path, &bytes).map_err(CheckpointError::from)
    }

    /// Loads what [`Sac::save`] wrote into this agent (built with the same sizes and variant).
    ///
    /// # Errors
    /// [`CheckpointError`]: an unreadable file, or a tensor that is missing or has another shape.
    pub fn load(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let p = path.display().to_string();
        let src: HashMap<String, Tensor> = Tensor::read_safetensors(path)
            .map_err(|source| CheckpointError::Torch {
                path: p.clone(),
                source,
            })?
            .into_iter()
            .collect();
        let mismatch = |what: String| CheckpointError::Mismatch {
            path: p.clone(),
            what,
        };
        let ours = self.named_tensors();
        for (name, t) in &ours {
            if name == "adam_t" || name.starts_with("adam.") {
                continue;
            }
            let s = src
                .get(name)
                .ok_or_else(|| mismatch(format!("no tensor {name}")))?;
            if s.size() != t.size() {
                return Err(mismatch(format!(
                    "{name}: shape {:?}, expected {:?}",
                    s.size(),
                    t.size()
                )));
            }
        }
        let steps = src
            .get("adam_t")
            .ok_or_else(|| mismatch("no tensor adam_t".into()))?;
        let steps: Vec<i64> = Vec::<i64>::try_from(steps).map_err(|e| mismatch(e.to_string()))?;
        if steps.len() != 4 || steps.iter().any(|&t| t < 0) {
            return Err(mismatch(format!("adam_t = {steps:?}: four counts >= 0")));
        }
        tch::no_grad(|| {
            for (net, vs) in self.stores() {
                for (name, mut t) in vs.variables() {
                    if let Some(s) = src.get(&format!("{net}/{name}")) {
                        t.copy_(s);
                    }
                }
            }
            if let Critic::V2 { log_alpha, .. } = &mut self.critic
                && let Some(s) = src.get("log_alpha")
            {
                log_alpha.copy_(s);
            }
        });
        self.opt_pi
            .load("adam.pi", steps[0] as u64, &src)
            .map_err(&mismatch)?;
        let [q1, q2] = &mut self.opt_q;
        q1.load("adam.q1", steps[1] as u64, &src)
            .map_err(&mismatch)?;
        q2.load("adam.q2", steps[2] as u64, &src)
            .map_err(&mismatch)?;
        match &mut self.critic {
            Critic::Original { opt_v, .. } => opt_v.load("adam.v", steps[3] as u64, &src),
            Critic::V2 { opt_alpha, .. } => opt_alpha.load("adam.alpha", steps[3] as u64, &src),
        }
        .map_err(mismatch)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

    #[test]
    fn squashed_log_prob_matches_the_closed_form() {
        let u = [0.3f64, -1.2, 2.0];
        let mean = [0.1f64, -0.5, 1.0];
        let log_std = [-0.7f64, 0.2, 0.5];
        let scale = [0.01f64, 0.5, 2.0];
        let mut expected = 0.0;
        for i in 0..3 {
            let s = log_std[i].exp();
            let z = (u[i] - mean[i]) / s;
            // Gaussian, with the -log(sigma) term that ports often drop.
            expected += -0.5 * z * z - log_std[i] - 0.5 * (2.0 * std::f64::consts::PI).ln();
            expected -= (1.0 - u[i].tanh().powi(2)).ln();
            expected -= scale[i].ln();
        }
        let t = |v: &[f64; 3]| Tensor::from_slice(&v.map(|x| x as f32)).view([1, 3]);
        let log_scale_sum: f64 = scale.iter().map(|s| s.ln()).sum();
        let got =
            squashed_log_prob(&t(&u), &t(&mean), &t(&log_std), log_scale_sum).double_value(&[0]);
        assert!((got - expected).abs() < 1e-4, "{got} vs {expected}");
    }

    fn fixed_batch(obs: usize, act: usize) -> Batch {
        let mut rb = Replay::new(64, obs, act);
        for k in 0..64 {
            let s: Vec<f32> = (0..obs)
                .map(|i| ((k * 7 + i) as f32 * 0.13).sin())
                .collect();
            let a: Vec<f32> = (0..act)
                .map(|i| ((k + i) as f32 * 0.31).cos() * 0.9)
                .collect();
            let s2: Vec<f32> = s.iter().map(|x| x * 0.9).collect();
            rb.push(&s, &a, (k as f32 * 0.1).sin(), &s2, k % 10 == 0);
        }
        let idx: Vec<usize> = (0..64).collect();
        rb.batch(&idx, &Standardizer::identity(obs))
    }

    fn agent(variant: Variant, seed: i64) -> Sac {
        tch::manual_seed(seed);
        let cfg = SacConfig {
            variant,
            hidden: vec![32, 32],
            lr: 1e-3,
            ..Default::default()
        };
        Sac::new(5, &[-1.0, -2.0], &[1.0, 2.0], cfg).unwrap()
    }

    /// Two agents with the same weights, one for actions in [-1, 1]^2 and one for `low..high`, and
    /// the losses of each on the same transitions (the actions given in each agent's units), before
    /// and after one update.
    fn losses_at_two_scales(variant: Variant, unit_actions: bool) -> [(Losses, Losses); 2] {
        let cfg = SacConfig {
            variant,
            hidden: vec![16, 16],
            lr: 1e-3,
            unit_actions,
            ..Default::default()
        };
        tch::manual_seed(3);
        let mut unit = Sac::new(5, &[-1.0, -1.0], &[1.0, 1.0], cfg.clone()).unwrap();
        let (low, high) = ([-0.01f32, 9.81], [0.01f32, 14.4]);
        let mut scaled = Sac::new(5, &low, &high, cfg).unwrap();
        copy_all(&mut scaled, &unit);
        let b_unit = fixed_batch(5, 2);
        let to_scaled = |a: &Tensor| scaled.actor.scale_action(a);
        let b_scaled = Batch {
            s: b_unit.s.shallow_clone(),
            a: to_scaled(&b_unit.a),
            r: b_unit.r.shallow_clone(),
            s2: b_unit.s2.shallow_clone(),
            terminated: b_unit.terminated.shallow_clone(),
        };
        let noise = Noise::draw(&mut ChaCha8Rng::seed_from_u64(8), 64, 2, variant);
        let mut out = Vec::new();
        for (sac, b) in [(&mut unit, &b_unit), (&mut scaled, &b_scaled)] {
            let before = sac.losses(b, &noise);
            sac.update_with(b, &noise);
            out.push((before, sac.losses(b, &noise)));
        }
        [out[0], out[1]]
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-3 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn with_unit_actions_learning_does_not_depend_on_the_action_bounds() {
        for variant in [Variant::Original, Variant::V2] {
            let [(u0, u1), (s0, s1)] = losses_at_two_scales(variant, true);
            for (u, s) in [(&u0, &s0), (&u1, &s1)] {
                for (name, a, b) in [
                    ("q1", u.q1, s.q1),
                    ("q2", u.q2, s.q2),
                    ("v", u.v, s.v),
                    ("pi", u.pi, s.pi),
                    ("log_pi", u.log_pi, s.log_pi),
                    ("alpha_loss", u.alpha_loss, s.alpha_loss),
                ] {
                    assert!(close(a, b), "{variant:?} {name}: {a} vs {b}");
                }
            }
            // Without it, log pi carries -sum log scale of the bounds (ln 0.01 + ln 2.3 here).
            let [(u0, _), (s0, _)] = losses_at_two_scales(variant, false);
            let shift = -(0.01f64.ln() + ((14.4f64 - 9.81) / 2.0).ln());
            assert!(
                close(s0.log_pi - u0.log_pi, shift),
                "{variant:?}: {} vs {}",
                s0.log_pi - u0.log_pi,
                shift
            );
        }
    }

    fn snapshot(sac: &Sac) -> Vec<(String, Tensor)> {
        sac.named_tensors()
            .into_iter()
            .map(|(n, t)| (n, t.copy()))
            .collect()
    }

    fn copy_all(dst: &mut Sac, src: &Sac) {
        let map: HashMap<String, Tensor> = src.named_tensors().into_iter().collect();
        tch::no_grad(|| {
            for (net, vs) in dst.stores() {
                for (name, mut t) in vs.variables() {
                    t.copy_(&map[&format!("{net}/{name}")]);
                }
            }
        });
    }

    fn copy_net(dst: &mut Sac, src: &Sac, which: &str) {
        let from = src
            .stores()
            .into_iter()
            .find(|(n, _)| *n == which)
            .unwrap()
            .1;
        let map = from.variables();
        tch::no_grad(|| {
            for (n, vs) in dst.stores() {
                if n == which {
                    for (name, mut t) in vs.variables() {
                        t.copy_(&map[&name]);
                    }
                }
            }
        });
    }

    /// Each network's own loss, with every other network held at its value before the update,
    /// falls when that network alone takes its step (the losses of one update are computed
    /// together, so evaluating all after all steps would mix the effects).
    fn check_one_update(variant: Variant) {
        let mut sac = agent(variant, 0);
        // A copy (torch's global generator is shared with tests running alongside, so a second
        // agent from the same seed need not be equal).
        let mut before_agent = agent(variant, 0);
        copy_all(&mut before_agent, &sac);
        let b = fixed_batch(5, 2);
        let noise = Noise::draw(&mut ChaCha8Rng::seed_from_u64(5), 64, 2, variant);
        let before = snapshot(&sac);
        let l0 = sac.losses(&b, &noise);
        sac.update_with(&b, &noise);
        let after = snapshot(&sac);
        for (net, _) in sac.stores() {
            let changed = before.iter().zip(&after).any(|((n, a), (_, b))| {
                n.starts_with(&format!("{net}/")) && (a - b).abs().max().double_value(&[]) > 0.0
            });
            assert!(changed, "{net} did not change");
        }
        let own = |which: &str| {
            let mut probe = agent(variant, 1);
            copy_all(&mut probe, &before_agent);
            copy_net(&mut probe, &sac, which);
            probe.losses(&b, &noise)
        };
        assert!(own("q1").q1 < l0.q1, "Q1 {l0:?} -> {:?}", own("q1"));
        assert!(own("q2").q2 < l0.q2, "Q2 {l0:?} -> {:?}", own("q2"));
        assert!(own("pi").pi < l0.pi, "pi {l0:?} -> {:?}", own("pi"));
        match variant {
            Variant::Original => assert!(own("v").v < l0.v, "V {l0:?} -> {:?}", own("v")),
            Variant::V2 => {
                // d log alpha ~ (log pi_[-1,1] + target entropy): alpha grows while the entropy
                // is below the target (-2 here), shrinks while above. Half-ranges 1 and 2.
                let dir = (l0.log_pi + 2f64.ln() - 2.0).signum();
                assert!(
                    (sac.alpha() - l0.alpha) * dir > 0.0,
                    "alpha {} -> {}",
                    l0.alpha,
                    sac.alpha()
                );
            }
        }
    }

    #[test]
    fn one_update_changes_every_network_and_lowers_its_loss() {
        check_one_update(Variant::Original);
    }

    #[test]
    fn v2_update_changes_every_network_lowers_its_losses_and_moves_alpha() {
        check_one_update(Variant::V2);
    }

    /// The fused update against the straightforward one on the same agent and inputs: every loss,
    /// then every network's gradient, then the parameters after one step of each.
    fn assert_fused_matches_reference(variant: Variant, unit_actions: bool) {
        let cfg = SacConfig {
            variant,
            hidden: vec![32, 32],
            lr: 1e-3,
            unit_actions,
            ..Default::default()
        };
        tch::manual_seed(11);
        let mut fused = Sac::new(5, &[-0.5, 9.0], &[0.5, 14.0], cfg.clone()).unwrap();
        let mut reference = Sac::new(5, &[-0.5, 9.0], &[0.5, 14.0], cfg).unwrap();
        copy_all(&mut reference, &fused);
        let mut rb = Replay::new(64, 5, 2);
        for k in 0..64 {
            let s: Vec<f32> = (0..5).map(|i| ((k * 7 + i) as f32 * 0.13).sin()).collect();
            let a = [
                ((k as f32) * 0.31).cos() * 0.4,
                11.5 + ((k as f32) * 0.7).sin() * 2.0,
            ];
            let s2: Vec<f32> = s.iter().map(|x| x * 0.9).collect();
            rb.push(&s, &a, (k as f32 * 0.1).sin() * 20.0, &s2, k % 10 == 0);
        }
        let idx: Vec<usize> = (0..64).collect();
        let b = rb.batch(&idx, &Standardizer::identity(5));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noise = Noise::draw(&mut rng, 64, 2, variant);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-5 * (1.0 + x.abs().max(y.abs()));
        let (lf, gf) = fused.gradients(&b, &noise, UpdateForm::Fused);
        let (lr, gr) = reference.gradients(&b, &noise, UpdateForm::Reference);
        for (name, x, y) in [
            ("v", lf.v, lr.v),
            ("q1", lf.q1, lr.q1),
            ("q2", lf.q2, lr.q2),
            ("pi", lf.pi, lr.pi),
            ("alpha_loss", lf.alpha_loss, lr.alpha_loss),
            ("alpha", lf.alpha, lr.alpha),
            ("log_pi", lf.log_pi, lr.log_pi),
        ] {
            assert!(
                close(x, y),
                "{variant:?}: loss {name}: fused {x}, reference {y}"
            );
        }
        assert_eq!(gf.len(), gr.len());
        let mut nonzero = 0;
        for ((nf, tf), (nr, tr)) in gf.iter().zip(&gr) {
            assert_eq!(nf, nr);
            assert!(tf.defined() && tr.defined(), "{nf}: no gradient");
            let scale = tr.abs().max().double_value(&[]);
            let diff = (tf - tr).abs().max().double_value(&[]);
            assert!(
                diff <= 1e-5 * (1.0 + scale),
                "{variant:?}: gradient of {nf} differs by {diff} (its scale {scale})"
            );
            nonzero += usize::from(scale > 0.0);
        }
        assert!(
            nonzero + 2 >= gf.len(),
            "only {nonzero} of {} gradients non-zero",
            gf.len()
        );
        fused.update_in(&b, &noise, UpdateForm::Fused);
        reference.update_in(&b, &noise, UpdateForm::Reference);
        for ((net, a), (_, r)) in fused.stores().iter().zip(reference.stores()) {
            let rv = r.variables();
            for (name, t) in a.variables() {
                let diff = (&t - &rv[&name]).abs().max().double_value(&[]);
                assert!(
                    diff < 1e-5,
                    "{variant:?}: {net}/{name} differs by {diff} after a step"
                );
            }
        }
    }

    #[test]
    fn fused_update_matches_the_reference() {
        for variant in [Variant::Original, Variant::V2] {
            for unit_actions in [true, false] {
                assert_fused_matches_reference(variant, unit_actions);
            }
        }
    }

    #[test]
    fn a_reused_batch_holds_exactly_what_a_fresh_one_does() {
        let mut rb = Replay::new(32, 3, 2);
        for k in 0..32 {
            let s = [k as f32, (k * k) as f32, -(k as f32)];
            rb.push(
                &s,
                &[k as f32 * 0.1, 1.0],
                k as f32,
                &s.map(|x| x + 1.0),
                k % 3 == 0,
            );
        }
        let mut n = crate::task::RunningNorm::new(3);
        n.update(&[1.0, 4.0, -2.0]);
        n.update(&[3.0, 0.0, 5.0]);
        let norm = Standardizer::from_norm(&n);
        let mut reused = Batch::zeros(4, 3, 2);
        for idx in [[0usize, 5, 9, 31], [7, 7, 2, 30]] {
            rb.batch_into(&idx, &norm, &mut reused);
            let fresh = rb.batch(&idx, &norm);
            for (a, b) in [
                (&reused.s, &fresh.s),
                (&reused.a, &fresh.a),
                (&reused.r, &fresh.r),
                (&reused.s2, &fresh.s2),
                (&reused.terminated, &fresh.terminated),
            ] {
                assert!(a.equal(b), "{a:?} vs {b:?}");
            }
            let r: Vec<f32> = Vec::try_from(reused.r.flatten(0, -1)).unwrap();
            assert_eq!(r, idx.map(|i| i as f32).to_vec());
        }
        let wrong = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            rb.batch_into(&[0, 1], &norm, &mut Batch::zeros(2, 4, 2))
        }));
        assert!(wrong.is_err(), "a batch of other sizes is refused");
    }

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_the_allocator_settings() {
        assert!(keep_freed_memory(), "mallopt refused a threshold");
    }

    /// Every network variable of the agent, by `net/name`, copied.
    fn variables_of(sac: &Sac) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (net, vs) in sac.stores() {
            let mut vars: Vec<_> = vs.variables().into_iter().collect();
            vars.sort_by(|a, b| a.0.cmp(&b.0));
            for (name, t) in vars {
                out.push((format!("{net}/{name}"), t.detach().copy()));
            }
        }
        out
    }

    #[test]
    fn cloning_fits_the_teachers_actions_and_critic_updates_leave_the_policy() {
        for variant in [Variant::Original, Variant::V2] {
            let mut sac = agent(variant, 11);
            let b = fixed_batch(5, 2);
            // The teacher: each action at its limit, the sign of one state element (as the script
            // is at the limit until it reaches its poles), in the agent's units [-1, 1] x [-2, 2].
            let sign = b.s.narrow(1, 0, 2).sign();
            let teacher = &sign * Tensor::from_slice(&[1.0f32, 2.0]).view([1, 2]);
            let first = sac.clone_step(&b.s, &teacher);
            let mut last = first;
            for _ in 0..400 {
                last = sac.clone_step(&b.s, &teacher);
            }
            assert!(last < 0.1 * first, "{variant:?}: {first} -> {last}");
            let got = sac.actor.deterministic(&b.s);
            let agree = got
                .sign()
                .eq_tensor(&sign)
                .to_kind(Kind::Float)
                .mean(Kind::Float);
            assert!(agree.double_value(&[]) > 0.95, "{variant:?}");

            // Critic-only updates: every policy variable stays, the critics move.
            let before = variables_of(&sac);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            for _ in 0..3 {
                sac.update_critics(&b, &mut rng);
            }
            let after = variables_of(&sac);
            for ((name, x), (_, y)) in before.iter().zip(&after) {
                let same = x.equal(y);
                if name.starts_with("pi/") {
                    assert!(same, "{variant:?}: {name} moved");
                } else if !name.contains("target") {
                    assert!(!same, "{variant:?}: {name} did not move");
                }
            }
            assert_eq!(
                sac.opt_pi.t, 401,
                "{variant:?}: only the cloning stepped the policy"
            );
            sac.reset_policy_optimizer();
            assert_eq!(sac.opt_pi.t, 0);
            assert_eq!(sac.opt_pi.m.abs().sum(Kind::Float).double_value(&[]), 0.0);
            assert_eq!(sac.opt_pi.v.abs().sum(Kind::Float).double_value(&[]), 0.0);
            assert!(
                variables_of(&sac)[0].1.equal(&after[0].1),
                "the parameters stay"
            );
        }
    }

    #[test]
    fn adam_follows_kingma_and_ba_and_skips_a_parameter_without_gradient() {
        let p = Tensor::from_slice(&[0.5f32, -1.0, 2.0]).set_requires_grad(true);
        let q = Tensor::from_slice(&[3.0f32]).set_requires_grad(true);
        let mut opt = Adam::new(
            vec![
                ("p".into(), p.shallow_clone()),
                ("q".into(), q.shallow_clone()),
            ],
            0.1,
        );
        let grads = [[0.3f64, -2.0, 0.0], [1.0, 0.5, -4.0], [-0.7, 0.1, 2.5]];
        let (mut x, mut m, mut v) = ([0.5f64, -1.0, 2.0], [0.0f64; 3], [0.0f64; 3]);
        for (t, g) in grads.iter().enumerate() {
            let gt = Tensor::from_slice(&g.map(|x| x as f32));
            opt.step_with(&[gt, Tensor::new()]);
            let t = t as i32 + 1;
            for i in 0..3 {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let (mh, vh) = (
                    m[i] / (1.0 - 0.9f64.powi(t)),
                    v[i] / (1.0 - 0.999f64.powi(t)),
                );
                x[i] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
            let got: Vec<f32> = Vec::try_from(&p).unwrap();
            for i in 0..3 {
                assert!(
                    (f64::from(got[i]) - x[i]).abs() < 1e-5,
                    "step {t}: {got:?} vs {x:?}"
                );
            }
        }
        assert_eq!(q.double_value(&[0]), 3.0, "no gradient, no step");
        assert_eq!(opt.t, 3);
    }

    #[test]
    fn a_checkpoint_restores_the_agent_exactly() {
        for variant in [Variant::Original, Variant::V2] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("agent.safetensors");
            let mut a = agent(variant, 0);
            let b = fixed_batch(5, 2);
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            for _ in 0..3 {
                a.update(&b, &mut rng);
            }
            a.save(&path).unwrap();
            let mut c = agent(variant, 9);
            c.load(&path).unwrap();
            let mut rng_c = rng.clone();
            let la = a.update(&b, &mut rng);
            let lc = c.update(&b, &mut rng_c);
            assert_eq!(la, lc, "{variant:?}: the same next update");
            for ((n, x), (_, y)) in snapshot(&a).iter().zip(&snapshot(&c)) {
                assert!(x.equal(y), "{variant:?}: {n} differs after the next update");
            }
        }
        // A checkpoint of the other variant is refused with the missing tensor named.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("agent.safetensors");
        agent(Variant::V2, 0).save(&path).unwrap();
        let err = agent(Variant::Original, 0)
            .load(&path)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no tensor v/"), "{err}");
    }

    #[test]
    fn replay_round_trips_and_refuses_other_sizes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        let mut rb = Replay::new(8, 2, 1);
        for k in 0..11 {
            let x = k as f32;
            rb.push(&[x, -x], &[0.5 * x], x * 0.1, &[x + 1.0, 0.0], k % 3 == 0);
        }
        rb.save(&path).unwrap();
        let mut back = Replay::new(8, 2, 1);
        back.load(&path).unwrap();
        assert_eq!((back.len(), back.newest()), (rb.len(), rb.newest()));
        let idx: Vec<usize> = (0..8).collect();
        let id = Standardizer::identity(2);
        let (x, y) = (rb.batch(&idx, &id), back.batch(&idx, &id));
        for (p, q) in [
            (&x.s, &y.s),
            (&x.a, &y.a),
            (&x.r, &y.r),
            (&x.s2, &y.s2),
            (&x.terminated, &y.terminated),
        ] {
            assert!(p.equal(q));
        }
        let err = Replay::new(8, 3, 1).load(&path).unwrap_err().to_string();
        assert!(err.contains("obs 2"), "{err}");
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        let err = back.load(&path).unwrap_err().to_string();
        assert!(err.contains("data bytes"), "{err}");
    }

    #[test]
    fn standardizer_matches_running_norm() {
        let mut n = crate::task::RunningNorm::new(3);
        for k in 0..50 {
            let k = f64::from(k);
            n.update(&[k, (k * 0.3).sin() * 1e3, 7.0]);
        }
        let x = [12.5f64, -400.0, 7.0];
        let want = n.normalize(&x);
        let mut got = Vec::new();
        Standardizer::from_norm(&n).extend(&x.map(|v| v as f32), &mut got);
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-4, "{want:?} vs {got:?}");
        }
    }

    #[test]
    fn every_cer_batch_holds_the_newest_transition() {
        let mut rb = Replay::new(10, 1, 1);
        let mut state = 12345u64;
        let mut uniform = |n: usize| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as usize % n
        };
        for k in 0..25 {
            rb.push(&[k as f32 * 0.25], &[0.0], 0.0, &[0.0], false);
            let idx = rb.sample_indices(8, true, &mut uniform);
            assert_eq!(idx.len(), 8);
            let b = rb.batch(&idx, &Standardizer::identity(1));
            let newest = b.s.double_value(&[7, 0]);
            assert_eq!(
                newest,
                k as f64 * 0.25,
                "the last row is the newest transition"
            );
            assert!(idx.iter().all(|&i| i < rb.len()));
        }
        assert_eq!(rb.len(), 10, "capacity bounds the buffer");
        let plain = rb.sample_indices(8, false, &mut uniform);
        assert_eq!(plain.len(), 8);
    }

    #[test]
    fn the_exported_pure_rust_forward_equals_the_tch_forward() {
        tch::manual_seed(3);
        let (obs, act) = (276usize, 9usize);
        let low = vec![-0.01f32; act];
        let high = vec![0.01f32; act];
        let sac = Sac::new(obs, &low, &high, SacConfig::default()).unwrap();
        let mean: Vec<f32> = (0..obs).map(|i| (i as f32 * 0.1).sin()).collect();
        let var: Vec<f32> = (0..obs).map(|i| 0.5 + (i % 7) as f32).collect();
        let net = sac
            .export(
                crate::policy::ControllerChoice::Lb,
                &mean,
                &var,
                Default::default(),
            )
            .unwrap();
        // Round trip through the file format too.
        let net = crate::policy::net::PolicyNet::from_bytes(&net.to_bytes().unwrap()).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..20 {
            let raw: Vec<f64> = (0..obs)
                .map(|i| ((i * 13 + k * 7) as f64 * 0.37).sin() * 3.0)
                .collect();
            let mut x = vec![0f32; obs];
            net.standardize_into(&raw, &mut x);
            let tch_action = tch::no_grad(|| {
                sac.actor
                    .deterministic(&Tensor::from_slice(&x).view([1, obs as i64]))
            });
            let rust_action = net.act(&raw);
            for (j, r) in rust_action.iter().enumerate() {
                let t = tch_action.double_value(&[0, j as i64]);
                worst = worst.max((t - r).abs() / f64::from(high[j] - low[j]));
            }
        }
        assert!(
            worst < 1e-5,
            "largest difference, relative to the action range: {worst:e}"
        );
    }

    #[test]
    fn actions_stay_within_bounds() {
        tch::manual_seed(1);
        let sac = Sac::new(
            3,
            &[-0.01, 15.0],
            &[0.01, 19.8],
            SacConfig {
                hidden: vec![16],
                ..Default::default()
            },
        )
        .unwrap();
        let s = Tensor::randn([200, 3], (Kind::Float, Device::Cpu)) * 100.0;
        let (a, logp, _, _) = sac.actor.sample(&s);
        let lo = Tensor::from_slice(&[-0.01f32, 15.0]);
        let hi = Tensor::from_slice(&[0.01f32, 19.8]);
        assert_eq!((a.lt_tensor(&lo).sum(Kind::Int64)).int64_value(&[]), 0);
        assert_eq!((a.gt_tensor(&hi).sum(Kind::Int64)).int64_value(&[]), 0);
        assert_eq!(
            logp.isfinite()
                .logical_not()
                .sum(Kind::Int64)
                .int64_value(&[]),
            0
        );
    }
}
