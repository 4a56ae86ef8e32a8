//! The observation standardisation a batch is made with (the policy file applies the same).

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
