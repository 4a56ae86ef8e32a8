//! Typed errors of the simulator crate.

use std::path::PathBuf;

use crate::faults::FaultConfigError;

/// A configuration value is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A field has a value outside its domain.
    #[error("invalid config field `{field}`: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `airframe.mass_kg`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The TOML text does not parse or does not match the schema.
    #[error("invalid simulator config TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// The wind field file named by the config could not be loaded.
    #[error(transparent)]
    WindField(#[from] WindFieldError),
    /// The motor fault schedule (`faults`) is unusable.
    #[error("invalid config: {0}")]
    Fault(#[from] FaultConfigError),
}

impl ConfigError {
    pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> Self {
        ConfigError::Invalid {
            field: field.to_owned(),
            reason: reason.into(),
        }
    }
}

/// Why a wind field file could not be read. Every variant except [`WindFieldError::Io`] names
/// the offending key (without its trailing `:`).
#[derive(Debug, thiserror::Error)]
pub enum WindFieldError {
    /// The file could not be read (missing, unreadable or not UTF-8).
    #[error("cannot read wind field file {path}: {source}")]
    Io {
        /// The file that was asked for.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A required key does not occur in the file.
    #[error("wind field: missing key `{key}`")]
    MissingKey {
        /// The missing key.
        key: &'static str,
    },
    /// A value is not a number, or is infinite or NaN.
    #[error("wind field: key `{key}`: value #{index} `{token}` is not a finite number")]
    BadNumber {
        /// The key whose value is bad.
        key: String,
        /// Position of the value among the key's values, counted from 0.
        index: usize,
        /// The offending token.
        token: String,
    },
    /// A key has the wrong number of values.
    #[error("wind field: key `{key}`: expected {expected} values, found {found}")]
    WrongLength {
        /// The key.
        key: String,
        /// How many values the key must have.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// A key occurs more than once.
    #[error("wind field: key `{key}` occurs more than once")]
    DuplicateKey {
        /// The repeated key.
        key: String,
    },
    /// A value is well-formed but not acceptable (for example `n_x < 2`, `res_x <= 0`,
    /// non-increasing `vertical_spacing_factors`, `top_z <= bottom_z`).
    #[error("wind field: key `{key}`: {reason}")]
    Invalid {
        /// The key.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A stepping call was refused; the simulation state is unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A command field is NaN or infinite.
    #[error("command field `{field}` is not finite ({value})")]
    NonFiniteCommand {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A rotor-speed command has the wrong number of rotors.
    #[error("rotor-speed command has {got} values, the airframe has {expected} rotors")]
    RotorCount {
        /// Rotors on the airframe.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A duration is not a positive whole number of controller ticks.
    #[error(
        "duration {duration_s} s is not a positive multiple of the controller period {period_s} s"
    )]
    Duration {
        /// Requested duration, s.
        duration_s: f64,
        /// Controller period, s.
        period_s: f64,
    },
    /// An initial state has a non-finite value.
    #[error("initial state field `{field}` is not finite")]
    NonFiniteInitialState {
        /// Which field.
        field: &'static str,
    },
    /// A motor index names no rotor of the airframe.
    #[error("motor index {rotor} (from 0): the airframe has {rotors} rotors")]
    Motor {
        /// The index asked for, from 0.
        rotor: usize,
        /// Rotors on the airframe.
        rotors: usize,
    },
    /// A motor efficiency is outside [0, 1] or not finite.
    #[error("motor efficiency {0} is not a thrust fraction in [0, 1]")]
    Efficiency(f64),
}
