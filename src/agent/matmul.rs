//! The matrix products of one update, counted (the floor the `sac_update` benchmark times alone).

use super::config::Variant;
use super::sac::Sac;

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

impl Sac {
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
}
