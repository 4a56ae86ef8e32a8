//! The random draws of training, from a ChaCha8 stream the caller owns (so a checkpoint holds every
//! draw's state and a resumed run continues bit for bit).

use rand_chacha::ChaCha8Rng;
use rand_core::Rng;
use tch::Tensor;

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
