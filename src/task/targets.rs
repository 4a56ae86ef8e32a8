//! The target sets: the areas targets are drawn from (training, evaluation) and the seeded episode
//! sets (a target and a gust seed per episode) that training, evaluation and the baselines share.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::{TaskError, invalid};

/// A target area relative to the mission origin (m): x and y each in `[-hi, -lo) U (lo, hi]`, z in
/// `[z_lo, z_hi]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetArea {
    /// Inner bound of |x| and |y| (excluded), m.
    pub lo: f64,
    /// Outer bound of |x| and |y| (included), m.
    pub hi: f64,
    /// Lowest target altitude, m.
    pub z_lo: f64,
    /// Highest target altitude, m.
    pub z_hi: f64,
}

impl TargetArea {
    /// The paper's training area: |x|, |y| in (5, 20] m, z in [2, 20] m.
    pub const TRAINING: TargetArea = TargetArea {
        lo: 5.0,
        hi: 20.0,
        z_lo: 2.0,
        z_hi: 20.0,
    };
    /// The paper's evaluation area (never seen in training): |x|, |y| in (20, 50] m, z in [2, 20] m.
    pub const EVALUATION: TargetArea = TargetArea {
        lo: 20.0,
        hi: 50.0,
        z_lo: 2.0,
        z_hi: 20.0,
    };

    /// Checks: all finite, `0 <= lo < hi`, `z_lo <= z_hi`.
    ///
    /// # Errors
    /// [`TaskError::InvalidField`] naming the first bad field.
    pub fn validate(&self) -> Result<(), TaskError> {
        for (field, value) in [
            ("area.lo", self.lo),
            ("area.hi", self.hi),
            ("area.z_lo", self.z_lo),
            ("area.z_hi", self.z_hi),
        ] {
            if !value.is_finite() {
                return Err(invalid(field, value, "finite"));
            }
        }
        if self.lo < 0.0 {
            return Err(invalid("area.lo", self.lo, ">= 0"));
        }
        if self.hi <= self.lo {
            return Err(invalid("area.hi", self.hi, "> area.lo"));
        }
        if self.z_hi < self.z_lo {
            return Err(invalid("area.z_hi", self.z_hi, ">= area.z_lo"));
        }
        Ok(())
    }

    /// Whether `p` (mission frame, m) lies in the area.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let ring = |c: f64| c.abs() > self.lo && c.abs() <= self.hi;
        ring(p[0]) && ring(p[1]) && (self.z_lo..=self.z_hi).contains(&p[2])
    }
}

/// A uniform f64 in `[0, 1)` from the top 53 bits of one draw.
pub(super) fn unit_open(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform f64 in `[0, 1]` (both ends included) from the top 53 bits of one draw.
fn unit_closed(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / ((1u64 << 53) - 1) as f64)
}

/// One coordinate in `[-hi, -lo) U (lo, hi]`: the sign from the top bit of one draw, the
/// magnitude `hi - u (hi - lo)` with `u` uniform in `[0, 1)` from another, so in `(lo, hi]` (a
/// rounding onto `lo` is moved to the next float above it).
pub(super) fn ring_coordinate(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    let negative = rng.next_u64() >> 63 == 1;
    let mut mag = hi - unit_open(rng) * (hi - lo);
    if mag <= lo {
        mag = lo.next_up();
    }
    let mag = mag.min(hi);
    if negative { -mag } else { mag }
}

/// A target, mission frame (m), uniform in `area` ([`TargetArea::validate`] it first; this
/// function does not check). Five draws, in order: sign of x, |x|, sign of y, |y|, z; each sign
/// from the top bit of its draw, each magnitude uniform in `(lo, hi]`, z uniform in `[z_lo, z_hi]`.
pub fn sample_target(rng: &mut ChaCha8Rng, area: &TargetArea) -> [f64; 3] {
    let x = ring_coordinate(rng, area.lo, area.hi);
    let y = ring_coordinate(rng, area.lo, area.hi);
    let z = (area.z_lo + unit_closed(rng) * (area.z_hi - area.z_lo)).clamp(area.z_lo, area.z_hi);
    [x, y, z]
}

/// One episode of a fixed set: its index, the target and the seed of its gusts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    /// Position in the set, from 0.
    pub index: usize,
    /// Target, mission frame, m.
    pub target: [f64; 3],
    /// Seed of the simulator's random gusts for this episode.
    pub gust_seed: u64,
}

/// The same `n` episodes for every controller, fixed by `seed` alone: ChaCha8 seeded with
/// `seed_from_u64(seed)`; per episode, in order, the target ([`sample_target`], five draws) then
/// its gust seed (one draw). Episode `i` does not depend on `n` (a longer set extends a shorter).
pub fn episode_set(seed: u64, n: usize, area: &TargetArea) -> Vec<EpisodeSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|index| {
            let target = sample_target(&mut rng, area);
            let gust_seed = rng.next_u64();
            EpisodeSpec {
                index,
                target,
                gust_seed,
            }
        })
        .collect()
}
