//! The networks: a Leaky-ReLU MLP trunk, the tanh-squashed Gaussian policy ([`Actor`]) and the
//! scalar value and Q networks ([`Net`]), with the pieces the fused update needs (a first layer
//! moved along the action, weights as constants).

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::config::SacConfig;
use super::params::Params;

/// Hidden layers, each followed by a Leaky ReLU (slope 0.01), as plain linear layers so that the
/// fused update can reach their weights.
pub(super) struct Mlp {
    pub(super) layers: Vec<nn::Linear>,
}

impl Mlp {
    pub(super) fn new(p: &nn::Path, input: i64, hidden: &[i64]) -> Self {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut d = input;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(nn::linear(p / format!("l{i}"), d, h, Default::default()));
            d = h;
        }
        Self { layers }
    }

    pub(super) fn forward(&self, x: &Tensor) -> Tensor {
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
    pub(super) trunk: Mlp,
    mean: nn::Linear,
    log_std: nn::Linear,
    pub(super) low: Tensor,
    pub(super) scale: Tensor,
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
    pub(super) fn new(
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

    pub(super) fn log_scale_sum(&self) -> f64 {
        self.scale.log().sum(Kind::Float).double_value(&[])
    }

    /// What the log-probabilities subtract for the affine map to the bounds: sum log scale, or 0
    /// when they are densities of the unit-box action (`unit_actions`).
    pub(super) fn logp_offset(&self) -> f64 {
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
    pub(super) fn dist_fused(&self, s: &Tensor) -> (Tensor, Tensor) {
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
    pub(super) fn sample_fused(
        &self,
        s: &Tensor,
        noise: &Tensor,
    ) -> (Tensor, Tensor, Tensor, Tensor) {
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

/// A network and its variables.
pub struct Net {
    /// Its variables.
    pub vs: nn::VarStore,
    pub(super) params: Params,
    pub(super) trunk: Mlp,
    pub(super) out: nn::Linear,
}

impl Net {
    pub(super) fn new(input: i64, hidden: &[i64]) -> Self {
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

    pub(super) fn forward(&self, x: &Tensor) -> Tensor {
        self.out.forward(&self.trunk.forward(x))
    }

    /// For a network of `[s, a]`: its first layer's pre-activation `[s, a] W^T + b` (one product
    /// with the whole, contiguous weight).
    pub(super) fn first_layer(&self, s: &Tensor, a: &Tensor) -> Tensor {
        self.trunk.layers[0].forward(&Tensor::cat(&[s, a], 1))
    }

    /// The same network at `[s, a2]` from the pre-activation `pre` at `[s, a]`
    /// ([`Net::first_layer`]), with its weights as constants (the gradient reaches `a2` only):
    /// `pre + (a2 - a) W_a^T`, where W_a is the first layer's action columns (a small product).
    pub(super) fn first_layer_moved(&self, pre: &Tensor, a: &Tensor, a2: &Tensor) -> Tensor {
        let w = &self.trunk.layers[0].ws;
        let (in_dim, act) = (w.size()[1], a.size()[1]);
        let wa = w.narrow(1, in_dim - act, act).detach();
        pre.detach() + (a2 - a).linear::<Tensor>(&wa, None)
    }

    /// The rest of the network from its first layer's pre-activation; with `detach`, the weights
    /// are constants.
    pub(super) fn after_first(&self, pre: &Tensor, detach: bool) -> Tensor {
        let mut h = pre.leaky_relu();
        for l in &self.trunk.layers[1..] {
            h = linear_with(&h, l, detach);
            let _ = h.leaky_relu_();
        }
        linear_with(&h, &self.out, detach)
    }

    pub(super) fn copy_from(&mut self, other: &Net) -> Result<(), tch::TchError> {
        self.vs.copy(&other.vs)
    }

    /// target <- tau self + (1 - tau) target.
    pub(super) fn polyak_into(&self, target: &mut Net, tau: f64) {
        self.params.polyak_into(&mut target.params, tau);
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
}
