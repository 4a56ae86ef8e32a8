//! An agent's checkpoint: every network, every Adam state and the temperature in one safetensors
//! file, written atomically; and the error of a checkpoint (or replay file) that cannot be used.

use std::collections::HashMap;
use std::path::Path;

use tch::{Kind, Tensor};

use super::sac::{Critic, Sac};

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// libtorch refused the file.
    #[error("{path}: {source}")]
    Torch {
        /// The file.
        path: String,
        /// The cause.
        source: tch::TchError,
    },
    /// The file does not fit this agent.
    #[error("{path}: {what}")]
    Mismatch {
        /// The file.
        path: String,
        /// What does not fit.
        what: String,
    },
}

impl From<crate::util::fs::WriteError> for CheckpointError {
    fn from(e: crate::util::fs::WriteError) -> Self {
        CheckpointError::Io {
            path: e.path.display().to_string(),
            source: e.source,
        }
    }
}

impl Sac {
    /// Every tensor of the agent by name: the networks' variables (`net/var`), each Adam's moments
    /// (`adam.net.m.var`, `adam.net.v.var`) and step count (`adam_t`, one per optimiser), and in v2
    /// `log_alpha`.
    pub(super) fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (net, vs) in self.stores() {
            let mut vars: Vec<_> = vs.variables().into_iter().collect();
            vars.sort_by(|a, b| a.0.cmp(&b.0));
            for (name, t) in vars {
                out.push((format!("{net}/{name}"), t.detach()));
            }
        }
        let mut steps = Vec::new();
        for (name, opt) in self.optimizers() {
            out.extend(opt.state(&format!("adam.{name}")));
            steps.push(opt.t as i64);
        }
        out.push(("adam_t".into(), Tensor::from_slice(&steps)));
        if let Critic::V2 { log_alpha, .. } = &self.critic {
            out.push(("log_alpha".into(), log_alpha.detach()));
        }
        out
    }

    /// Writes networks and optimiser states to `path` atomically ([`crate::util::fs::write_atomic`]):
    /// a safetensors file of `Sac::named_tensors` (f32, and the i64 step counts).
    ///
    /// # Errors
    /// [`CheckpointError`] naming the file.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let mismatch = |what: String| CheckpointError::Mismatch {
            path: path.display().to_string(),
            what,
        };
        let mut data = Vec::new();
        for (name, t) in self.named_tensors() {
            let t = t.contiguous();
            let (dtype, bytes): (safetensors::Dtype, Vec<u8>) = match t.kind() {
                Kind::Float => {
                    let v = Vec::<f32>::try_from(t.flatten(0, -1))
                        .map_err(|e| mismatch(format!("{name}: {e}")))?;
                    (
                        safetensors::Dtype::F32,
                        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    )
                }
                Kind::Int64 => {
                    let v = Vec::<i64>::try_from(t.flatten(0, -1))
                        .map_err(|e| mismatch(format!("{name}: {e}")))?;
                    (
                        safetensors::Dtype::I64,
                        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    )
                }
                k => return Err(mismatch(format!("{name}: tensors of {k:?} are not saved"))),
            };
            let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
            data.push((name, dtype, shape, bytes));
        }
        let views = data
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes.as_slice())
                    .map(|v| (name.clone(), v))
                    .map_err(|e| mismatch(format!("{name}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let bytes = safetensors::serialize(views, None).map_err(|e| mismatch(e.to_string()))?;
        crate::util::fs::write_atomic(path, &bytes).map_err(CheckpointError::from)
    }

    /// Loads what [`Sac::save`] wrote into this agent (built with the same sizes and variant).
    ///
    /// # Errors
    /// [`CheckpointError`]: an unreadable file, or a tensor that is missing or has another shape.
    pub fn load(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let p = path.display().to_string();
        let src: HashMap<String, Tensor> = Tensor::read_safetensors(path)
            .map_err(|source| CheckpointError::Torch {
                path: p.clone(),
                source,
            })?
            .into_iter()
            .collect();
        let mismatch = |what: String| CheckpointError::Mismatch {
            path: p.clone(),
            what,
        };
        let ours = self.named_tensors();
        for (name, t) in &ours {
            if name == "adam_t" || name.starts_with("adam.") {
                continue;
            }
            let s = src
                .get(name)
                .ok_or_else(|| mismatch(format!("no tensor {name}")))?;
            if s.size() != t.size() {
                return Err(mismatch(format!(
                    "{name}: shape {:?}, expected {:?}",
                    s.size(),
                    t.size()
                )));
            }
        }
        let steps = src
            .get("adam_t")
            .ok_or_else(|| mismatch("no tensor adam_t".into()))?;
        let steps: Vec<i64> = Vec::<i64>::try_from(steps).map_err(|e| mismatch(e.to_string()))?;
        if steps.len() != 4 || steps.iter().any(|&t| t < 0) {
            return Err(mismatch(format!("adam_t = {steps:?}: four counts >= 0")));
        }
        tch::no_grad(|| {
            for (net, vs) in self.stores() {
                for (name, mut t) in vs.variables() {
                    if let Some(s) = src.get(&format!("{net}/{name}")) {
                        t.copy_(s);
                    }
                }
            }
            if let Critic::V2 { log_alpha, .. } = &mut self.critic
                && let Some(s) = src.get("log_alpha")
            {
                log_alpha.copy_(s);
            }
        });
        self.opt_pi
            .load("adam.pi", steps[0] as u64, &src)
            .map_err(&mismatch)?;
        let [q1, q2] = &mut self.opt_q;
        q1.load("adam.q1", steps[1] as u64, &src)
            .map_err(&mismatch)?;
        q2.load("adam.q2", steps[2] as u64, &src)
            .map_err(&mismatch)?;
        match &mut self.critic {
            Critic::Original { opt_v, .. } => opt_v.load("adam.v", steps[3] as u64, &src),
            Critic::V2 { opt_alpha, .. } => opt_alpha.load("adam.alpha", steps[3] as u64, &src),
        }
        .map_err(mismatch)?;
        Ok(())
    }
}
