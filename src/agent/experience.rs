//! The replay buffer (with Combined Experience Replay's newest-transition batches), its batches as
//! tensors, and its file format (`replay.bin` of a checkpoint).

use std::path::Path;

use tch::{Device, Kind, Tensor};

use super::checkpoint::CheckpointError;
use super::params::f32s_mut;
use super::standardize::Standardizer;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
