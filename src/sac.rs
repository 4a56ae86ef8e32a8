//! Soft Actor-Critic as the paper used it: the original algorithm (Haarnoja et al. 2018) with a state
//! value network V and its Polyak-averaged target, clipped double Q, a tanh-squashed Gaussian policy,
//! a fixed temperature, and Combined Experience Replay (each batch holds the newest transition).
//!
//! One method per loss, each quoting the loss it implements (CleanRL style). Only with the `train`
//! feature (libtorch through tch).

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// SAC hyper-parameters (the paper's and the SAC reference code's values as defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden layer widths of every network.
    pub hidden: Vec<i64>,
    /// Adam learning rate of every network.
    pub lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak factor of the target V.
    pub tau: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Fixed temperature alpha (the reference code's 1 / reward scale). 0.2: SAC's usual value; the
    /// task's rewards are O(20) per step, so entropy stays a minor term.
    pub alpha: f64,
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
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 5e-3,
            batch: 256,
            replay_capacity: 1_000_000,
            alpha: 0.2,
            initial_random_steps: 1000,
            policy_reg: 1e-3,
            log_std_min: -20.0,
            log_std_max: 2.0,
            cer: true,
        }
    }
}

fn mlp(p: &nn::Path, input: i64, hidden: &[i64]) -> nn::Sequential {
    let mut s = nn::seq();
    let mut d = input;
    for (i, &h) in hidden.iter().enumerate() {
        s = s
            .add(nn::linear(p / format!("l{i}"), d, h, Default::default()))
            .add_fn(|x| x.leaky_relu());
        d = h;
    }
    s
}

/// The tanh-squashed Gaussian policy.
pub struct Actor {
    trunk: nn::Sequential,
    mean: nn::Linear,
    log_std: nn::Linear,
    low: Tensor,
    scale: Tensor,
    log_std_range: (f64, f64),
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
            trunk: mlp(&(p / "actor"), obs, hidden),
            mean: nn::linear(p / "actor" / "mean", last, act, Default::default()),
            log_std: nn::linear(p / "actor" / "log_std", last, act, Default::default()),
            scale: (&high_t - &low_t) * 0.5,
            low: low_t,
            log_std_range: (cfg.log_std_min, cfg.log_std_max),
        }
    }

    fn log_scale_sum(&self) -> f64 {
        self.scale.log().sum(Kind::Float).double_value(&[])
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

    /// From [-1, 1] to the action bounds.
    pub fn scale_action(&self, squashed: &Tensor) -> Tensor {
        &self.low + (squashed + 1.0) * &self.scale
    }

    /// A reparameterised sample: (action within bounds, its log-probability, mean, log-std).
    pub fn sample(&self, s: &Tensor) -> (Tensor, Tensor, Tensor, Tensor) {
        let (mean, log_std) = self.dist(s);
        let u = &mean + log_std.exp() * mean.randn_like();
        let logp = squashed_log_prob(&u, &mean, &log_std, self.log_scale_sum());
        (self.scale_action(&u.tanh()), logp, mean, log_std)
    }

    /// The deterministic action (tanh of the mean), within bounds.
    pub fn deterministic(&self, s: &Tensor) -> Tensor {
        let (mean, _) = self.dist(s);
        self.scale_action(&mean.tanh())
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

    /// The batch as tensors (s, a, r, s', terminated).
    pub fn batch(&self, idx: &[usize]) -> Batch {
        let gather = |src: &[f32], d: usize| {
            let mut v = Vec::with_capacity(idx.len() * d);
            for &i in idx {
                v.extend_from_slice(&src[i * d..(i + 1) * d]);
            }
            Tensor::from_slice(&v).view([idx.len() as i64, d as i64])
        };
        Batch {
            s: gather(&self.obs, self.obs_dim),
            a: gather(&self.act, self.act_dim),
            r: gather(&self.rew, 1),
            s2: gather(&self.next_obs, self.obs_dim),
            terminated: gather(&self.terminated, 1),
        }
    }
}

/// A training batch.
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

/// The losses of one update (before the step).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    /// J_V.
    pub v: f64,
    /// J_Q of Q1.
    pub q1: f64,
    /// J_Q of Q2.
    pub q2: f64,
    /// J_pi.
    pub pi: f64,
}

/// The agent: policy, two soft Q networks, V and its target, one Adam optimiser each.
pub struct Sac {
    /// Settings.
    pub cfg: SacConfig,
    /// Policy variables.
    pub pi_vs: nn::VarStore,
    /// The policy.
    pub actor: Actor,
    q_vs: [nn::VarStore; 2],
    q: [nn::Sequential; 2],
    v_vs: nn::VarStore,
    v: nn::Sequential,
    v_target_vs: nn::VarStore,
    v_target: nn::Sequential,
    opt_pi: nn::Optimizer,
    opt_q: [nn::Optimizer; 2],
    opt_v: nn::Optimizer,
}

fn value_net(vs: &nn::VarStore, input: i64, hidden: &[i64]) -> nn::Sequential {
    let p = vs.root();
    let last = *hidden.last().unwrap_or(&input);
    mlp(&p, input, hidden).add(nn::linear(&p / "out", last, 1, Default::default()))
}

impl Sac {
    /// A fresh agent for `obs_dim` states and actions within [low, high].
    pub fn new(
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        cfg: SacConfig,
    ) -> Result<Self, tch::TchError> {
        let (o, a) = (obs_dim as i64, low.len() as i64);
        let dev = Device::Cpu;
        let pi_vs = nn::VarStore::new(dev);
        let actor = Actor::new(&pi_vs.root(), o, a, &cfg.hidden, low, high, &cfg);
        let q_vs = [nn::VarStore::new(dev), nn::VarStore::new(dev)];
        let q = [
            value_net(&q_vs[0], o + a, &cfg.hidden),
            value_net(&q_vs[1], o + a, &cfg.hidden),
        ];
        let v_vs = nn::VarStore::new(dev);
        let v = value_net(&v_vs, o, &cfg.hidden);
        let mut v_target_vs = nn::VarStore::new(dev);
        let v_target = value_net(&v_target_vs, o, &cfg.hidden);
        v_target_vs.copy(&v_vs)?;
        let adam = || nn::Adam::default();
        Ok(Self {
            opt_pi: adam().build(&pi_vs, cfg.lr)?,
            opt_q: [
                adam().build(&q_vs[0], cfg.lr)?,
                adam().build(&q_vs[1], cfg.lr)?,
            ],
            opt_v: adam().build(&v_vs, cfg.lr)?,
            cfg,
            pi_vs,
            actor,
            q_vs,
            q,
            v_vs,
            v,
            v_target_vs,
            v_target,
        })
    }

    fn q_of(&self, i: usize, s: &Tensor, a: &Tensor) -> Tensor {
        self.q[i].forward(&Tensor::cat(&[s, a], 1))
    }

    /// J_Q = E[0.5 (Q(s, a) - (r + gamma (1 - terminated) V_bar(s')))^2], for Q1 or Q2.
    pub fn q_loss(&self, i: usize, b: &Batch) -> Tensor {
        let target: Tensor = tch::no_grad(|| {
            &b.r + (1.0 - &b.terminated) * self.cfg.gamma * self.v_target.forward(&b.s2)
        });
        (self.q_of(i, &b.s, &b.a) - target)
            .pow_tensor_scalar(2)
            .mean(Kind::Float)
            * 0.5
    }

    /// J_V = E[0.5 (V(s) - (min_i Q_i(s, a~pi) - alpha log pi(a|s)))^2], the target without gradient.
    pub fn v_loss(&self, b: &Batch) -> Tensor {
        let target: Tensor = tch::no_grad(|| {
            let (a, logp, _, _) = self.actor.sample(&b.s);
            let q = self.q_of(0, &b.s, &a).minimum(&self.q_of(1, &b.s, &a));
            q - logp.unsqueeze(1) * self.cfg.alpha
        });
        (self.v.forward(&b.s) - target)
            .pow_tensor_scalar(2)
            .mean(Kind::Float)
            * 0.5
    }

    /// J_pi = E[alpha log pi(a|s) - min_i Q_i(s, a)], a reparameterised, plus the reference code's
    /// mean and log-std regularisation.
    pub fn pi_loss(&self, b: &Batch) -> Tensor {
        let (a, logp, mean, log_std) = self.actor.sample(&b.s);
        let q = self.q_of(0, &b.s, &a).minimum(&self.q_of(1, &b.s, &a));
        let reg = (mean.pow_tensor_scalar(2).mean(Kind::Float)
            + log_std.pow_tensor_scalar(2).mean(Kind::Float))
            * self.cfg.policy_reg;
        (logp.unsqueeze(1) * self.cfg.alpha - q).mean(Kind::Float) + reg
    }

    /// One gradient step of every network on `b`, then the Polyak update of V_bar. Returns the losses
    /// before the step.
    pub fn update(&mut self, b: &Batch) -> Losses {
        // The policy first: its loss reads the Q networks, which must not change before its backward.
        let pi = self.pi_loss(b);
        self.opt_pi.backward_step(&pi);
        let q1 = self.q_loss(0, b);
        self.opt_q[0].backward_step(&q1);
        let q2 = self.q_loss(1, b);
        self.opt_q[1].backward_step(&q2);
        let v = self.v_loss(b);
        self.opt_v.backward_step(&v);
        self.polyak();
        Losses {
            v: v.double_value(&[]),
            q1: q1.double_value(&[]),
            q2: q2.double_value(&[]),
            pi: pi.double_value(&[]),
        }
    }

    /// V_bar <- tau V + (1 - tau) V_bar.
    fn polyak(&mut self) {
        let tau = self.cfg.tau;
        let src = self.v_vs.variables();
        tch::no_grad(|| {
            for (name, mut t) in self.v_target_vs.variables() {
                if let Some(s) = src.get(&name) {
                    t.copy_(&(&t * (1.0 - tau) + s * tau));
                }
            }
        });
    }

    /// The policy as a `gustpilot-policy/1` file for the pure-Rust forward pass: the actor's layers
    /// (their tch names are the file's tensor names), the observation statistics it was trained with
    /// and the action bounds.
    pub fn export(
        &self,
        kind: crate::nn::ControllerKind,
        obs_mean: &[f32],
        obs_var: &[f32],
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Result<crate::nn::PolicyNet, crate::nn::PolicyFileError> {
        let vars = self.pi_vs.variables();
        let linear = |name: &str| -> Result<crate::nn::Linear, crate::nn::PolicyFileError> {
            let get = |suffix: &str| {
                vars.get(&format!("{name}.{suffix}")).ok_or_else(|| {
                    crate::nn::PolicyFileError::Format(format!("no variable {name}.{suffix}"))
                })
            };
            let w = get("weight")?;
            let size = w.size();
            let to_vec = |t: &Tensor| -> Result<Vec<f32>, crate::nn::PolicyFileError> {
                Vec::<f32>::try_from(t.to_kind(Kind::Float).flatten(0, -1))
                    .map_err(|e| crate::nn::PolicyFileError::Format(e.to_string()))
            };
            Ok(crate::nn::Linear {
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
            .map_err(|e| crate::nn::PolicyFileError::Format(e.to_string()))?;
        let high: Vec<f32> = Vec::<f32>::try_from(&self.actor.low + &self.actor.scale * 2.0)
            .map_err(|e| crate::nn::PolicyFileError::Format(e.to_string()))?;
        let net = crate::nn::PolicyNet {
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

    /// Every variable of every network, by network (for tests and checkpoints).
    pub fn stores(&self) -> [(&'static str, &nn::VarStore); 5] {
        [
            ("pi", &self.pi_vs),
            ("q1", &self.q_vs[0]),
            ("q2", &self.q_vs[1]),
            ("v", &self.v_vs),
            ("v_target", &self.v_target_vs),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        rb.batch(&idx)
    }

    fn snapshot(vs: &nn::VarStore) -> Vec<(String, Tensor)> {
        let mut v: Vec<_> = vs
            .variables()
            .into_iter()
            .map(|(n, t)| (n, t.copy()))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    #[test]
    fn one_update_changes_every_network_and_lowers_its_loss() {
        tch::manual_seed(0);
        let cfg = SacConfig {
            hidden: vec![32, 32],
            lr: 1e-3,
            ..Default::default()
        };
        let mut sac = Sac::new(5, &[-1.0, -2.0], &[1.0, 2.0], cfg).unwrap();
        let b = fixed_batch(5, 2);
        let before: Vec<_> = sac
            .stores()
            .iter()
            .map(|(n, vs)| (*n, snapshot(vs)))
            .collect();
        let eval = |sac: &Sac| {
            tch::manual_seed(42);
            let pi = sac.pi_loss(&b).double_value(&[]);
            tch::manual_seed(42);
            (
                sac.q_loss(0, &b).double_value(&[]),
                sac.q_loss(1, &b).double_value(&[]),
                sac.v_loss(&b).double_value(&[]),
                pi,
            )
        };
        let l0 = eval(&sac);
        sac.update(&b);
        let l1 = eval(&sac);
        for ((name, old), (_, vs)) in before.iter().zip(sac.stores().iter()) {
            let now = snapshot(vs);
            let changed = old
                .iter()
                .zip(&now)
                .any(|((_, a), (_, b))| (a - b).abs().max().double_value(&[]) > 0.0);
            assert!(changed, "{name} did not change");
        }
        assert!(l1.0 < l0.0, "Q1 {l0:?} -> {l1:?}");
        assert!(l1.1 < l0.1, "Q2 {l0:?} -> {l1:?}");
        assert!(l1.2 < l0.2, "V {l0:?} -> {l1:?}");
        assert!(l1.3 < l0.3, "pi {l0:?} -> {l1:?}");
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
            rb.push(&[k as f32], &[0.0], 0.0, &[0.0], false);
            let idx = rb.sample_indices(8, true, &mut uniform);
            assert_eq!(idx.len(), 8);
            let b = rb.batch(&idx);
            let newest = b.s.double_value(&[7, 0]);
            assert_eq!(newest, k as f64, "the last row is the newest transition");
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
                crate::nn::ControllerKind::Lb,
                &mean,
                &var,
                Default::default(),
            )
            .unwrap();
        // Round trip through the file format too.
        let net = crate::nn::PolicyNet::from_bytes(&net.to_bytes().unwrap()).unwrap();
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
