//! Scenarios: where the mission happens in the wind, which wind, which limits. TOML through serde,
//! with the paper's defaults in code (see `config/scenario.paper.toml`).

use std::path::Path;

use anyhow::{Context, Result};
use gustpilot_sim::{FieldSource, RandomGustConfig, SimConfig};
use serde::{Deserialize, Serialize};

use crate::control::ControlLimits;
use crate::task::TaskConfig;

/// A scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Name, for reports.
    pub name: String,
    /// The mission origin in the simulator's ENU world, m (on flat ground: z = 0). Episodes start
    /// `task.start_altitude_m` above it; targets are relative to it.
    pub origin_enu: [f64; 3],
    /// The simulator: airframe, physics, wind field, gusts.
    pub sim: SimConfig,
    /// The controllers' vehicle model and action limits.
    pub limits: ControlLimits,
    /// The task: protocol lengths, reward, target areas.
    pub task: TaskConfig,
    /// Seed of the evaluation episode set (the same episodes for every controller).
    pub eval_seed: u64,
    /// Episodes in the evaluation protocol.
    pub eval_episodes: usize,
}

/// The gust ranges of the "paper" scenario (see docs/scenario.md for how they were chosen).
pub fn paper_gusts() -> RandomGustConfig {
    RandomGustConfig {
        first_start_s: [2.0, 10.0],
        gap_s: [3.0, 10.0],
        duration_s: [1.0, 3.0],
        force_n: [2.0, 6.0],
        azimuth_deg: [0.0, 360.0],
        ..Default::default()
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Self::paper()
    }
}

impl Scenario {
    /// The default: origin on flat ground in the hemicyl ridge's lee at x = 250 m (the training area,
    /// 5-20 m around it, lies in x = 230..270; the evaluation area reaches x = 200..300, from the
    /// downdraft behind the ridge to the steadier flow further out); wind field and gusts on.
    pub fn paper() -> Self {
        let mut sim = SimConfig::default();
        sim.wind.field = Some(FieldSource::Hemicyl);
        sim.wind.random_gusts = Some(paper_gusts());
        Self {
            name: "paper".to_owned(),
            origin_enu: [250.0, 0.0, 0.0],
            sim,
            limits: ControlLimits::default(),
            task: TaskConfig::default(),
            eval_seed: 2022,
            eval_episodes: 500,
        }
    }

    /// The paper scenario without gusts (the wind field only).
    pub fn field_only() -> Self {
        let mut s = Self::paper();
        s.name = "field-only".to_owned();
        s.sim.wind.random_gusts = None;
        s
    }

    /// The paper scenario in calm air.
    pub fn calm() -> Self {
        let mut s = Self::paper();
        s.name = "calm".to_owned();
        s.sim.wind.random_gusts = None;
        s.sim.wind.field = None;
        s
    }

    /// A built-in scenario by name: "paper", "field-only", "calm".
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "field-only" => Some(Self::field_only()),
            "calm" => Some(Self::calm()),
            _ => None,
        }
    }

    /// A built-in name, or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if let Some(s) = Self::builtin(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).with_context(|| {
            format!("scenario `{name_or_path}` is neither a built-in (paper, field-only, calm) nor a readable file")
        })?;
        let s: Scenario = toml::from_str(&text)
            .with_context(|| format!("parsing scenario {}", path.display()))?;
        s.sim
            .validate()
            .with_context(|| format!("scenario {}: [sim]", path.display()))?;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_is_the_paper_scenario() {
        let text = include_str!("../config/scenario.paper.toml");
        let s: Scenario = toml::from_str(text).unwrap();
        assert_eq!(s, Scenario::paper());
    }

    #[test]
    fn the_training_area_file_differs_from_the_paper_only_in_its_evaluation_episodes() {
        let s = Scenario::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/scenario.training-area.toml"
        ))
        .unwrap();
        let paper = Scenario::paper();
        assert_eq!(s.task.evaluation_area, paper.task.training_area);
        assert_eq!(s.task.eval_max_steps, paper.task.train_max_steps);
        let mut same = s.clone();
        same.name = paper.name.clone();
        same.task.evaluation_area = paper.task.evaluation_area;
        same.task.eval_max_steps = paper.task.eval_max_steps;
        assert_eq!(same, paper);
    }

    #[test]
    fn built_ins_differ_only_in_the_wind() {
        let calm = Scenario::calm();
        assert!(calm.sim.wind.field.is_none() && calm.sim.wind.random_gusts.is_none());
        let f = Scenario::field_only();
        assert!(f.sim.wind.field.is_some() && f.sim.wind.random_gusts.is_none());
        assert!(Scenario::load("nonexistent-scenario").is_err());
    }
}
