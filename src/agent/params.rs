//! A network's parameters in one contiguous buffer ([`Params`]), and the raw f32 views that Adam,
//! the Polyak average and the replay's batch gather work on.

use tch::nn;
use tch::{Device, Kind, Tensor};

/// The start and length of `t`'s elements, after checking that it is a contiguous f32 CPU tensor.
pub(super) fn f32_data(t: &Tensor) -> (*mut f32, usize) {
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
pub(super) unsafe fn f32s(t: &Tensor) -> &[f32] {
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
pub(super) unsafe fn f32s_mut(t: &mut Tensor) -> &mut [f32] {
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
    pub(super) named: Vec<(String, Tensor)>,
    pub(super) flat: Tensor,
    /// (offset, number of elements, shape) of each variable in `flat`.
    pub(super) spans: Vec<(i64, i64, Vec<i64>)>,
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
    pub(super) fn of_store(vs: &nn::VarStore) -> Self {
        Self::adopt(vs.variables().into_iter().collect())
    }

    /// The same parameters (shallow: the same tensors).
    pub(super) fn share(&self) -> Self {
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
    pub(super) fn view(&self, buf: &Tensor, i: usize) -> Tensor {
        let (o, n, shape) = &self.spans[i];
        buf.narrow(0, *o, *n).view(shape.as_slice())
    }

    /// `target <- tau self + (1 - tau) target`, over the whole buffer (same layout).
    pub(super) fn polyak_into(&self, target: &mut Params, tau: f64) {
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
