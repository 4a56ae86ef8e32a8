//! Adam, with its state as plain tensors so that a checkpoint holds it.

use std::collections::HashMap;

use tch::{Kind, Tensor};

use super::params::{Params, f32s, f32s_mut};

/// Adam (Kingma and Ba; PyTorch's defaults: betas 0.9, 0.999, eps 1e-8) whose moments and step count
/// are plain tensors, so a checkpoint holds them. The moments are buffers of the parameters'
/// layout ([`Params`]): one step is six operations on the whole network.
pub struct Adam {
    lr: f64,
    /// Steps taken.
    pub t: u64,
    pub(super) params: Params,
    pub(super) m: Tensor,
    pub(super) v: Tensor,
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
    pub(super) fn over(params: Params, lr: f64) -> Self {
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
    pub(super) fn tensors(&self) -> Vec<Tensor> {
        self.params
            .named
            .iter()
            .map(|(_, p)| p.shallow_clone())
            .collect()
    }

    pub(super) fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (i, (name, _)) in self.params.named.iter().enumerate() {
            out.push((format!("{prefix}.m.{name}"), self.params.view(&self.m, i)));
            out.push((format!("{prefix}.v.{name}"), self.params.view(&self.v, i)));
        }
        out
    }

    pub(super) fn load(
        &mut self,
        prefix: &str,
        t: u64,
        src: &HashMap<String, Tensor>,
    ) -> Result<(), String> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
