//! Scenarios: where the mission happens in the wind, which wind, which limits, which baselines. TOML
//! through serde, with the presets in code (`config/scenario.lee-gust.toml` and
//! `config/scenario.paper-literal.toml` write them out). docs/scenario.md sets every choice the paper
//! leaves open beside the paper's words.

use std::path::Path;

use gustpilot_sim::{ConfigError, DrydenConfig, FieldSource, RandomGustConfig, SimConfig};
use serde::{Deserialize, Serialize};

use crate::control::{ControlError, ControlLimits, NOMINAL_TAUS};
use crate::task::TaskConfig;

/// Why a scenario was refused. Each message carries its cause, so `{}` alone names the bad field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The simulator settings.
    #[error("[sim]: {0}")]
    Sim(ConfigError),
    /// A table of controller limits (`limits` or `mf_limits`).
    #[error("[{table}]: {error}")]
    Limits {
        /// The table.
        table: &'static str,
        /// What is wrong.
        error: ControlError,
    },
    /// The task settings.
    #[error("[task]: {0}")]
    Task(crate::task::TaskError),
    /// The baseline poles.
    #[error("[baselines] best_taus: {0}")]
    BestTaus(ControlError),
    /// No search episodes.
    #[error("[baselines] search_episodes must be at least 1")]
    NoSearchEpisodes,
    /// The search would tune on the evaluation's episodes.
    #[error(
        "[baselines] search_seed {0} is the evaluation's own seed: the pole search must not tune on \
         the episodes it is judged on"
    )]
    SearchSeed(u64),
    /// Not TOML.
    #[error("not valid TOML: {0}")]
    Toml(toml::de::Error),
    /// `base` names no preset.
    #[error("base = \"{name}\" is not a preset ({presets})")]
    UnknownBase {
        /// The name given.
        name: String,
        /// The presets there are.
        presets: String,
    },
    /// `base` is not a string.
    #[error("base must be a preset name, not {0}")]
    BaseNotAName(String),
    /// The base preset could not be written as TOML (a bug).
    #[error("encoding the base preset: {0}")]
    EncodeBase(toml::ser::Error),
    /// A key or value the scenario does not take.
    #[error("{0}")]
    Invalid(toml::de::Error),
    /// Neither a preset nor a readable file.
    #[error("scenario `{name}` is neither a preset ({presets}) nor a readable file: {error}")]
    Unreadable {
        /// What was given.
        name: String,
        /// The presets there are.
        presets: String,
        /// Why the file could not be read.
        error: std::io::Error,
    },
    /// A scenario file with an error.
    #[error("scenario {}: {error}", path.display())]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong in it.
        error: Box<ScenarioError>,
    },
}

/// The scripted baselines every evaluation can show beside a learned controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Baselines {
    /// The best constant poles (`[roll tau1..3, pitch tau1..3, thrust tau1..3]`, s) that
    /// `gustpilot pole-search` found on the search episodes: `pid-best` flies them, `lb-script` moves
    /// the nominal poles towards them.
    pub best_taus: [f64; 9],
    /// Seed of the search's episode set (drawn like the evaluation's, never Table 1's own seed).
    pub search_seed: u64,
    /// Episodes in the search's set.
    pub search_episodes: usize,
}

impl Default for Baselines {
    fn default() -> Self {
        Self {
            best_taus: [
                NOMINAL_TAUS[0],
                NOMINAL_TAUS[1],
                NOMINAL_TAUS[2],
                NOMINAL_TAUS[0],
                NOMINAL_TAUS[1],
                NOMINAL_TAUS[2],
                NOMINAL_TAUS[0],
                NOMINAL_TAUS[1],
                NOMINAL_TAUS[2],
            ],
            search_seed: 2023,
            search_episodes: 200,
        }
    }
}

/// A scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Name, for reports.
    pub name: String,
    /// The mission origin in the simulator's ENU world, m (on flat ground: z = 0). Episodes start
    /// `task.start_altitude_m` above it; targets are relative to it.
    pub origin_enu: [f64; 3],
    /// The simulator: airframe, physics, wind field, gusts, turbulence.
    pub sim: SimConfig,
    /// The model-based controllers' (PID and LB) vehicle model and limits: tilt, thrust box,
    /// integrator. The paper states none of these for them.
    pub limits: ControlLimits,
    /// The model-free controller's action box: roll, pitch in `+-max_tilt_rad`, thrust in
    /// `[m (g - max_descent), m (g + max_extra)]` (the paper's `[m g, m (g + 3)]`, +-pi/6 in every
    /// preset). `anti_windup` means nothing here.
    pub mf_limits: ControlLimits,
    /// The task: protocol lengths, reward, target areas.
    pub task: TaskConfig,
    /// The scripted baselines' poles and the search that found them.
    pub baselines: Baselines,
    /// Seed of the evaluation episode set (the same episodes for every controller).
    pub eval_seed: u64,
    /// Episodes in the evaluation protocol.
    pub eval_episodes: usize,
}

/// The built-in scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// The default: a vertical loop that works in calm air (thrust down to `m (g - 3)`, conditional
    /// integration), and wind that defeats the fixed-pole PID: the hemicyl field, Dryden turbulence
    /// and RotorS-style gusts in 3-D.
    #[default]
    LeeGust,
    /// The paper's words taken literally where they are given and the project's first guesses where
    /// they are not (thrust floor `T >= m g` for every controller, plain integral, horizontal step
    /// gusts of 2-6 N): the scenario of the results measured before the presets existed.
    PaperLiteral,
}

impl Preset {
    /// Every preset, the default first.
    pub const ALL: [Preset; 2] = [Preset::LeeGust, Preset::PaperLiteral];

    /// The name `--scenario` takes.
    pub fn name(self) -> &'static str {
        match self {
            Preset::LeeGust => "lee-gust",
            Preset::PaperLiteral => "paper-literal",
        }
    }

    /// One line for `--help`.
    pub fn about(self) -> &'static str {
        match self {
            Preset::LeeGust => {
                "default: sane vertical loop; hemicyl field, Dryden turbulence, 3-D gusts"
            }
            Preset::PaperLiteral => {
                "the first reading: T >= m g, no anti-windup, horizontal 2-6 N gusts"
            }
        }
    }

    /// A preset by name; `paper`, the name `paper-literal` had before the presets, is accepted too (run
    /// folders written then record it).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "lee-gust" => Some(Preset::LeeGust),
            "paper-literal" | "paper" => Some(Preset::PaperLiteral),
            _ => None,
        }
    }

    /// The scenario.
    pub fn scenario(self) -> Scenario {
        match self {
            Preset::LeeGust => Scenario::lee_gust(),
            Preset::PaperLiteral => Scenario::paper_literal(),
        }
    }
}

/// `--help` text of a `--scenario` option: the presets, the default, files.
pub fn scenario_help() -> String {
    let mut s = String::from("Scenario: a preset or a TOML file (docs/scenario.md). Presets:");
    for p in Preset::ALL {
        s.push_str(&format!(" `{}` ({})", p.name(), p.about()));
        s.push(if p == Preset::PaperLiteral { '.' } else { ';' });
    }
    s
}

/// The gust ranges of the `paper-literal` scenario (see docs/scenario.md for how they were chosen).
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

/// The 3-D gusts of the `lee-gust` scenario: RotorS's gust (a force along a 3-D direction for a
/// duration) as a seeded schedule; the ranges are calibrated in docs/scenario.md.
pub fn lee_gusts() -> RandomGustConfig {
    RandomGustConfig {
        first_start_s: [4.0, 12.0],
        gap_s: [1.0, 4.0],
        duration_s: [1.0, 4.0],
        force_n: [5.0, 12.0],
        azimuth_deg: [0.0, 360.0],
        elevation_deg: Some([-90.0, 90.0]),
        ..Default::default()
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Preset::default().scenario()
    }
}

impl Scenario {
    /// `paper-literal`: origin on flat ground in the hemicyl ridge's lee at x = 250 m (the training
    /// area, 5-20 m around it, lies in x = 230..270; the evaluation area reaches x = 200..300, from the
    /// downdraft behind the ridge to the steadier flow further out); wind field and horizontal step
    /// gusts on; every controller within the paper's `[m g, m (g + 3)]` and +-pi/6, no anti-windup.
    pub fn paper_literal() -> Self {
        let mut sim = SimConfig::default();
        sim.wind.field = Some(FieldSource::Hemicyl);
        sim.wind.random_gusts = Some(paper_gusts());
        Self {
            name: Preset::PaperLiteral.name().to_owned(),
            origin_enu: [250.0, 0.0, 0.0],
            sim,
            limits: ControlLimits::default(),
            mf_limits: ControlLimits::default(),
            task: TaskConfig::default(),
            baselines: Baselines {
                best_taus: [3.0, 3.0, 0.1, 3.0, 3.0, 0.1, 3.0, 3.0, 0.875],
                ..Baselines::default()
            },
            eval_seed: 2022,
            eval_episodes: 500,
        }
    }

    /// `lee-gust`, the default: the same mission, field and task as `paper-literal`; the model-based
    /// controllers may command thrust down to `m (g - 3)` (as far below hover as the paper's box
    /// reaches above it) and integrate conditionally; Dryden turbulence and the 3-D gusts of
    /// [`lee_gusts`] on top of the field. The model-free action box stays the paper's.
    pub fn lee_gust() -> Self {
        let mut s = Self::paper_literal();
        s.name = Preset::LeeGust.name().to_owned();
        s.limits.max_descent_accel_m_s2 = 3.0;
        s.limits.anti_windup = true;
        s.sim.wind.random_gusts = Some(lee_gusts());
        s.sim.wind.dryden = Some(DrydenConfig::default());
        s.baselines = Baselines {
            best_taus: [1.0, 1.0, 0.5, 1.0, 1.0, 0.5, 1.5, 1.5, 0.1],
            ..Baselines::default()
        };
        s
    }

    /// The same scenario with every wind source off (no field, no constant wind, no gusts, no
    /// turbulence): `eval --calm`. The name gets ` (calm)`.
    pub fn calm_twin(&self) -> Self {
        let mut s = self.clone();
        s.name = format!("{} (calm)", self.name);
        s.sim.wind = self.sim.wind.calm();
        s
    }

    /// The limits a controller flies with: the model-free box when `model_free`, the model-based
    /// limits otherwise (`policy::ControllerChoice::limits` picks by controller).
    pub fn limits_for(&self, model_free: bool) -> &ControlLimits {
        if model_free {
            &self.mf_limits
        } else {
            &self.limits
        }
    }

    /// The wind field to draw behind plots: the hemicyl field where the scenario has one.
    pub fn plot_field(&self) -> Option<gustpilot_sim::WindField> {
        self.sim
            .wind
            .field
            .as_ref()
            .map(|_| gustpilot_sim::WindField::hemicyl())
    }

    /// Checks the parts that have their own validation.
    ///
    /// # Errors
    /// Naming the first bad field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.sim.validate().map_err(ScenarioError::Sim)?;
        self.task.validate().map_err(ScenarioError::Task)?;
        for (table, limits) in [("limits", &self.limits), ("mf_limits", &self.mf_limits)] {
            limits
                .validate()
                .map_err(|error| ScenarioError::Limits { table, error })?;
        }
        crate::control::PolePlacementPid::with_taus(&self.baselines.best_taus)
            .map_err(ScenarioError::BestTaus)?;
        if self.baselines.search_episodes == 0 {
            return Err(ScenarioError::NoSearchEpisodes);
        }
        if self.baselines.search_seed == self.eval_seed {
            return Err(ScenarioError::SearchSeed(self.eval_seed));
        }
        Ok(())
    }

    /// Parses a scenario file: `base = "PRESET"` (default: the default preset) and the tables that
    /// change it, merged key by key over the preset (a file can change or add settings; it cannot
    /// remove a wind source the base has: use `--calm` or another base for that).
    ///
    /// # Errors
    /// On TOML errors, unknown keys, an unknown base and invalid values.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let mut file: toml::Table = toml::from_str(text).map_err(ScenarioError::Toml)?;
        let base = match file.remove("base") {
            None => Preset::default(),
            Some(toml::Value::String(name)) => {
                Preset::from_name(&name).ok_or_else(|| ScenarioError::UnknownBase {
                    name,
                    presets: preset_names().join(", "),
                })?
            }
            Some(v) => return Err(ScenarioError::BaseNotAName(v.to_string())),
        };
        let mut merged =
            toml::Table::try_from(base.scenario()).map_err(ScenarioError::EncodeBase)?;
        merge(&mut merged, file);
        let s: Scenario = merged.try_into().map_err(ScenarioError::Invalid)?;
        s.validate()?;
        Ok(s)
    }

    /// A preset name, or a TOML file (see [`Scenario::from_toml`]).
    ///
    /// # Errors
    /// If it is neither, or the file is broken.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(p) = Preset::from_name(name_or_path) {
            return Ok(p.scenario());
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Unreadable {
            name: name_or_path.to_owned(),
            presets: preset_names().join(", "),
            error,
        })?;
        Self::from_toml(&text).map_err(|error| ScenarioError::File {
            path: path.to_owned(),
            error: Box::new(error),
        })
    }
}

fn preset_names() -> Vec<&'static str> {
    Preset::ALL.iter().map(|p| p.name()).collect()
}

/// Merges `over` into `into`: tables recursively, every other value replaced.
fn merge(into: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preset_files_write_out_the_presets() {
        let text = include_str!("../config/scenario.paper-literal.toml");
        assert_eq!(
            Scenario::from_toml(text).unwrap(),
            Scenario::paper_literal()
        );
        let text = include_str!("../config/scenario.lee-gust.toml");
        assert_eq!(Scenario::from_toml(text).unwrap(), Scenario::lee_gust());
    }

    #[test]
    fn paper_literal_is_the_scenario_of_the_earlier_results() {
        // Field, horizontal 2-6 N step gusts, T >= m g, plain integral, the paper's MF box.
        let s = Scenario::paper_literal();
        assert_eq!(s.sim.wind.field, Some(FieldSource::Hemicyl));
        assert_eq!(s.sim.wind.random_gusts, Some(paper_gusts()));
        assert!(s.sim.wind.dryden.is_none() && s.sim.wind.gust.is_none());
        assert_eq!(s.limits, ControlLimits::default());
        assert_eq!(s.mf_limits, ControlLimits::default());
        assert_eq!(Scenario::load("paper").unwrap(), s);
        assert_eq!(s.eval_seed, 2022);
    }

    #[test]
    fn lee_gust_differs_in_the_vertical_loop_and_the_wind_only() {
        let lee = Scenario::lee_gust();
        let paper = Scenario::paper_literal();
        assert_eq!(lee, Scenario::default());
        assert_eq!(
            lee.mf_limits, paper.mf_limits,
            "the MF box stays the paper's"
        );
        assert!(lee.limits.anti_windup && lee.limits.max_descent_accel_m_s2 > 0.0);
        let mut same = lee.clone();
        same.name = paper.name.clone();
        same.limits = paper.limits.clone();
        same.sim.wind = paper.sim.wind.clone();
        same.baselines = paper.baselines.clone();
        assert_eq!(same, paper);
        lee.validate().unwrap();
        paper.validate().unwrap();
        let bad = "base = \"lee-gust\"\n[task]\nagent_dt_s = -1.0\n";
        let err = Scenario::from_toml(bad).unwrap_err().to_string();
        assert!(
            err.contains("[task]") && err.contains("agent_dt_s"),
            "{err}"
        );
    }

    #[test]
    fn a_file_changes_its_base_and_nothing_else() {
        let s = Scenario::from_toml(
            "base = \"paper-literal\"\nname = \"x\"\n[task]\neval_max_steps = 300\n",
        )
        .unwrap();
        let mut want = Scenario::paper_literal();
        want.name = "x".into();
        want.task.eval_max_steps = 300;
        assert_eq!(s, want);
        // Without a base: the default preset.
        let s = Scenario::from_toml("[sim.wind]\nfield_scale = 0.5\n").unwrap();
        assert_eq!(s.sim.wind.field_scale, 0.5);
        assert_eq!(s.limits, Scenario::lee_gust().limits);
    }

    #[test]
    fn a_motor_fault_is_a_sim_faults_table() {
        let s =
            Scenario::from_toml("[sim.faults]\nmotor = 3\nefficiency = 0.5\nat_s = [2.0, 5.0]\n")
                .unwrap();
        let f = &s.sim.faults;
        assert_eq!((f.motor, f.efficiency, f.at_s), (Some(3), 0.5, [2.0, 5.0]));
        let mut want = Scenario::lee_gust();
        want.sim.faults = f.clone();
        assert_eq!(s, want);
        assert!(Scenario::lee_gust().sim.faults.is_none());
        // --calm keeps the fault: only the wind goes.
        assert_eq!(s.calm_twin().sim.faults, s.sim.faults);
    }

    #[test]
    fn broken_files_get_clear_errors() {
        let e = |t: &str| format!("{:#}", Scenario::from_toml(t).unwrap_err());
        assert!(e("base = \"nope\"").contains("not a preset"));
        assert!(e("[limits]\nmass_kg = -1.0\n").contains("mass_kg"));
        assert!(e("[task]\nbogus = 1\n").contains("bogus"));
        assert!(e("eval_seed = 2023\n").contains("search_seed"));
        assert!(e("[baselines]\nbest_taus = [9.0, 1, 1, 1, 1, 1, 1, 1, 1]\n").contains("tau"));
        assert!(e("[sim.wind.dryden]\nairspeed_m_s = 0.0\n").contains("airspeed"));
        assert!(e("[sim.faults]\nmotor = 9\n").contains("faults.motor = 9"));
        assert!(e("[sim.faults]\nmotor = 2\nefficiency = -1.0\n").contains("faults.efficiency"));
        assert!(e("[sim.faults]\nmotor = 2\nat_s = [5.0, 1.0]\n").contains("faults.at_s"));
        assert!(e("[sim.faults]\nmotr = 2\n").contains("motr"));
        assert!(Scenario::load("nonexistent-scenario").is_err());
    }

    #[test]
    fn the_training_area_file_differs_from_paper_literal_only_in_its_evaluation_episodes() {
        let s = Scenario::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/scenario.training-area.toml"
        ))
        .unwrap();
        let paper = Scenario::paper_literal();
        assert_eq!(s.task.evaluation_area, paper.task.training_area);
        assert_eq!(s.task.eval_max_steps, paper.task.train_max_steps);
        let mut same = s.clone();
        same.name = paper.name.clone();
        same.task.evaluation_area = paper.task.evaluation_area;
        same.task.eval_max_steps = paper.task.eval_max_steps;
        assert_eq!(same, paper);
    }

    #[test]
    fn the_lee_gust_training_area_files_change_only_the_evaluation_episodes() {
        for (file, radius) in [
            ("/config/scenario.lee-gust-training-area.toml", 3.0),
            ("/config/scenario.lee-gust-training-area-1m.toml", 1.0),
        ] {
            let s = Scenario::load(&format!("{}{file}", env!("CARGO_MANIFEST_DIR"))).unwrap();
            let lee = Scenario::lee_gust();
            assert_eq!(s.task.evaluation_area, lee.task.training_area, "{file}");
            assert_eq!(s.task.eval_max_steps, lee.task.train_max_steps, "{file}");
            assert_eq!(s.task.eval_d_reached_m, radius, "{file}");
            let mut same = s.clone();
            same.name = lee.name.clone();
            same.task = lee.task;
            assert_eq!(same, lee, "{file}");
        }
    }

    #[test]
    fn the_train_far_file_trains_where_table_1_evaluates_and_changes_nothing_else() {
        let s = Scenario::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/scenario.lee-gust-train-far.toml"
        ))
        .unwrap();
        let lee = Scenario::lee_gust();
        assert_eq!(s.task.training_area, lee.task.evaluation_area);
        assert_eq!(s.task.train_max_steps, lee.task.eval_max_steps);
        assert_ne!(s.task.training_area, lee.task.training_area);
        let mut same = s.clone();
        same.name = lee.name.clone();
        same.task.training_area = lee.task.training_area;
        same.task.train_max_steps = lee.task.train_max_steps;
        assert_eq!(same, lee);
    }

    #[test]
    fn the_calm_twin_has_no_wind_and_the_same_rest() {
        let lee = Scenario::lee_gust();
        let calm = lee.calm_twin();
        assert!(calm.sim.wind.is_calm());
        assert!(!lee.sim.wind.is_calm());
        let mut same = calm.clone();
        same.sim.wind = lee.sim.wind.clone();
        same.name = lee.name.clone();
        assert_eq!(same, lee);
    }

    #[test]
    fn the_help_lists_every_preset() {
        let h = scenario_help();
        for p in Preset::ALL {
            assert!(h.contains(p.name()), "{h}");
            assert_eq!(Preset::from_name(p.name()), Some(p));
        }
    }
}
