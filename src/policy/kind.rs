//! The controller kinds and their names.

use crate::control::ControlLimits;
use crate::scenario::Scenario;

/// Which controller: the one enum of controller kinds (command line, reports, run folders, the policy
/// file's `controller` key). Its one name table is [`ControllerChoice::name`]; clap and serde derive the
/// same kebab-case names (a test holds them equal).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerChoice {
    /// The fixed-pole PID (the paper's nominal poles).
    Pid,
    /// The PID with the scenario's best constant poles (`[baselines] best_taus`, found by
    /// `gustpilot pole-search`).
    PidBest,
    /// The scripted tau schedule: from the nominal poles towards the best constant ones at the LB
    /// action's limit, every episode.
    LbScript,
    /// Learning-based: SAC tunes the PID's poles.
    Lb,
    /// Model-free: SAC flies roll, pitch and thrust.
    Mf,
    /// A learned policy that flies roll, pitch and thrust within the model-based `[limits]` (the
    /// PID's authority), from an observation that does not depend on where the mission is; its own
    /// training recipe (`docs/training.md`).
    Direct,
}

impl ControllerChoice {
    /// The name used in reports, file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerChoice::Pid => "pid",
            ControllerChoice::PidBest => "pid-best",
            ControllerChoice::LbScript => "lb-script",
            ControllerChoice::Lb => "lb",
            ControllerChoice::Mf => "mf",
            ControllerChoice::Direct => "direct",
        }
    }

    /// Whether it is trained (LB, MF, direct); the others are scripted.
    pub fn learned(self) -> bool {
        matches!(
            self,
            ControllerChoice::Lb | ControllerChoice::Mf | ControllerChoice::Direct
        )
    }

    /// The limits it flies with: the scenario's model-free box for MF, its model-based limits for
    /// the rest.
    pub fn limits(self, scenario: &Scenario) -> &ControlLimits {
        scenario.limits_for(self == ControllerChoice::Mf)
    }

    /// The shipped policy file of a learned controller.
    pub fn default_policy_path(self) -> Option<&'static str> {
        match self {
            ControllerChoice::Lb => Some("policies/lb.safetensors"),
            ControllerChoice::Mf => Some("policies/mf.safetensors"),
            ControllerChoice::Direct => Some("policies/direct.safetensors"),
            _ => None,
        }
    }
}

impl std::fmt::Display for ControllerChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is none of [`ControllerChoice::name`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller {0:?} (expected pid, pid-best, lb-script, lb, mf or direct)")]
pub struct UnknownController(pub String);

impl std::str::FromStr for ControllerChoice {
    type Err = UnknownController;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| UnknownController(s.to_owned()))
    }
}

impl ControllerChoice {
    /// Every controller.
    pub const ALL: [ControllerChoice; 6] = [
        ControllerChoice::Pid,
        ControllerChoice::PidBest,
        ControllerChoice::LbScript,
        ControllerChoice::Lb,
        ControllerChoice::Mf,
        ControllerChoice::Direct,
    ];
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn one_name_table_for_text_clap_and_serde() {
        for c in ControllerChoice::ALL {
            assert_eq!(c.to_string().parse::<ControllerChoice>(), Ok(c));
            assert_eq!(c.to_possible_value().unwrap().get_name(), c.name());
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{c}\""));
        }
        assert!("LB".parse::<ControllerChoice>().is_err());
    }
}
