//! The trained policy as a `gustpilot-policy/1` file ([`crate::policy::net::PolicyNet`]).

use tch::{Kind, Tensor};

use super::sac::Sac;

impl Sac {
    /// The policy as a `gustpilot-policy/1` file for the pure-Rust forward pass: the actor's layers
    /// (their tch names are the file's tensor names), the observation statistics it was trained with
    /// and the action bounds.
    pub fn export(
        &self,
        kind: crate::policy::ControllerChoice,
        obs_mean: &[f32],
        obs_var: &[f32],
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Result<crate::policy::net::PolicyNet, crate::policy::net::PolicyFileError> {
        let vars = self.pi_vs.variables();
        let linear = |name: &str| -> Result<
            crate::policy::net::Linear,
            crate::policy::net::PolicyFileError,
        > {
            let get = |suffix: &str| {
                vars.get(&format!("{name}.{suffix}")).ok_or_else(|| {
                    crate::policy::net::PolicyFileError::Format(format!(
                        "no variable {name}.{suffix}"
                    ))
                })
            };
            let w = get("weight")?;
            let size = w.size();
            let to_vec = |t: &Tensor| -> Result<Vec<f32>, crate::policy::net::PolicyFileError> {
                Vec::<f32>::try_from(t.to_kind(Kind::Float).flatten(0, -1))
                    .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))
            };
            Ok(crate::policy::net::Linear {
                out_dim: size[0] as usize,
                in_dim: size[1] as usize,
                weight: to_vec(w)?,
                bias: to_vec(get("bias")?)?,
            })
        };
        let mut layers = Vec::new();
        for i in 0..self.cfg.hidden.len() {
            layers.push(linear(&format!("actor.l{i}"))?);
        }
        let low: Vec<f32> = Vec::<f32>::try_from(&self.actor.low)
            .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))?;
        let high: Vec<f32> = Vec::<f32>::try_from(&self.actor.low + &self.actor.scale * 2.0)
            .map_err(|e| crate::policy::net::PolicyFileError::Format(e.to_string()))?;
        let net = crate::policy::net::PolicyNet {
            kind,
            layers,
            mean_head: linear("actor.mean")?,
            negative_slope: 0.01,
            obs_mean: obs_mean.to_vec(),
            obs_var: obs_var.to_vec(),
            action_low: low,
            action_high: high,
            metadata,
        };
        net.validate()?;
        Ok(net)
    }
}
