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

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Device, Kind, Tensor};

use super::adam::Adam;
use super::config::{SacConfig, Variant};
use super::experience::Batch;
use super::memory::keep_freed_memory;
use super::nets::{Actor, Net};
use super::params::Params;
use super::random::normal_tensor;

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

/// The critic side of each variant (one per agent, so the variants' sizes do not matter).
#[allow(clippy::large_enum_variant)]
pub(super) enum Critic {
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

/// The loss tensors of one update, before any step.
struct Graph {
    pi: Tensor,
    pub(super) q: [Tensor; 2],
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
    pub(super) q: [Net; 2],
    pub(super) critic: Critic,
    pub(super) opt_pi: Adam,
    pub(super) opt_q: [Adam; 2],
    /// An asymmetric agent's actor input: the first `actor_dim` columns of a state; the critics
    /// see all of it. `None`: actor and critics see the same state (LB, MF).
    actor_dim: Option<i64>,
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
        Self::build(obs_dim, 0, low, high, cfg)
    }

    /// An asymmetric agent: the actor sees an `actor_dim` observation, the critics that and
    /// `privileged` more values after it (a state is `[observation, privileged]`; the actor takes
    /// its first `actor_dim` columns). [`Sac::act`] and the exported policy take the observation
    /// alone.
    ///
    /// # Errors
    /// If libtorch fails to set the networks up.
    pub fn asymmetric(
        actor_dim: usize,
        privileged: usize,
        low: &[f32],
        high: &[f32],
        cfg: SacConfig,
    ) -> Result<Self, tch::TchError> {
        Self::build(actor_dim, privileged, low, high, cfg)
    }

    fn build(
        obs_dim: usize,
        privileged: usize,
        low: &[f32],
        high: &[f32],
        cfg: SacConfig,
    ) -> Result<Self, tch::TchError> {
        keep_freed_memory();
        let (a, actor_o) = (low.len() as i64, obs_dim as i64);
        let o = (obs_dim + privileged) as i64;
        let pi_vs = nn::VarStore::new(Device::Cpu);
        let actor = Actor::new(&pi_vs.root(), actor_o, a, &cfg.hidden, low, high, &cfg);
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
            actor_dim: (privileged > 0).then_some(actor_o),
        })
    }

    /// The actor's part of a batch of states: all of it, or an asymmetric agent's first columns.
    fn actor_input(&self, s: &Tensor) -> Tensor {
        match self.actor_dim {
            Some(d) => s.narrow(1, 0, d),
            None => s.shallow_clone(),
        }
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
                let (a2, logp2, _, _) = self
                    .actor
                    .sample_with(&self.actor_input(&b.s2), &noise.next);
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
        let (a, logp, mean, log_std) = self.actor.sample_with(&self.actor_input(&b.s), &noise.pi);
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
        let (a, logp, mean, log_std) = self.actor.sample_fused(&self.actor_input(&b.s), &noise.pi);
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

    /// A stochastic action for one standardised state, noise from `rng`.
    pub fn act(&self, s: &[f32], rng: &mut ChaCha8Rng) -> Vec<f32> {
        let act = self.actor.act_dim();
        let noise = normal_tensor(rng, 1, act);
        let st = Tensor::from_slice(s).view([1, s.len() as i64]);
        let (a, _, _, _) = tch::no_grad(|| self.actor.sample_with(&st, &noise));
        Vec::<f32>::try_from(a.flatten(0, -1)).unwrap_or_else(|_| vec![0.0; act])
    }

    /// Stochastic actions for `rows` standardised observations (row-major, the actor's input
    /// alone), noise from `rng`: one forward pass for a batch of vehicles.
    pub fn act_batch(&self, s: &[f32], rows: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let act = self.actor.act_dim();
        let noise = normal_tensor(rng, rows, act);
        let st = Tensor::from_slice(s).view([rows as i64, (s.len() / rows.max(1)) as i64]);
        let (a, _, _, _) = tch::no_grad(|| self.actor.sample_with(&st, &noise));
        Vec::<f32>::try_from(a.flatten(0, -1)).unwrap_or_else(|_| vec![0.0; rows * act])
    }

    /// The deterministic action (tanh of the mean) for one standardised state.
    pub fn act_deterministic(&self, s: &[f32]) -> Vec<f32> {
        let act = self.actor.act_dim();
        let st = Tensor::from_slice(s).view([1, s.len() as i64]);
        let a = tch::no_grad(|| self.actor.deterministic(&st));
        Vec::<f32>::try_from(a.flatten(0, -1)).unwrap_or_else(|_| vec![0.0; act])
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

    pub(super) fn optimizers(&self) -> Vec<(&'static str, &Adam)> {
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
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;
    use crate::agent::experience::Replay;
    use crate::agent::standardize::Standardizer;
    use rand_core::SeedableRng;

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

    /// An asymmetric agent: the actor sees the first columns only (its actions do not move with the
    /// privileged ones, its export takes the observation alone), the critics see every column (their
    /// loss does), and an update trains every network.
    #[test]
    fn an_asymmetric_actor_ignores_the_privileged_columns_and_its_critics_use_them() {
        tch::manual_seed(4);
        let cfg = SacConfig {
            variant: Variant::V2,
            hidden: vec![16, 16],
            ..Default::default()
        };
        let mut sac = Sac::asymmetric(3, 2, &[-1.0, -2.0], &[1.0, 2.0], cfg).unwrap();
        let b = fixed_batch(5, 2);
        let noise = Noise::draw(&mut ChaCha8Rng::seed_from_u64(2), 64, 2, Variant::V2);
        let changed = fixed_batch(5, 2);
        tch::no_grad(|| {
            let _ = changed.s.narrow(1, 3, 2).fill_(7.0);
            let _ = changed.s2.narrow(1, 3, 2).fill_(-7.0);
        });
        let (l, lc) = (sac.losses(&b, &noise), sac.losses(&changed, &noise));
        assert!(
            (l.q1 - lc.q1).abs() > 1e-6,
            "the critics see the privileged columns"
        );
        let obs = [0.1f32, -0.2, 0.3];
        let a = sac.act_deterministic(&obs);
        assert_eq!(a.len(), 2);
        let rows = sac.act_batch(&[obs, obs].concat(), 2, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(rows.len(), 4);
        let before = snapshot(&sac);
        sac.update_with(&b, &noise);
        let after = snapshot(&sac);
        for (net, _) in sac.stores() {
            let moved = before.iter().zip(&after).any(|((n, x), (_, y))| {
                n.starts_with(&format!("{net}/")) && (x - y).abs().max().double_value(&[]) > 0.0
            });
            assert!(moved, "{net} did not change");
        }
        let net = sac
            .export(
                crate::policy::ControllerChoice::Direct,
                &[0.0; 3],
                &[1.0; 3],
                Default::default(),
            )
            .unwrap();
        assert_eq!((net.obs_dim(), net.act_dim()), (3, 2));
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
