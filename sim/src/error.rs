//! Typed errors of the simulator crate.

use crate::wind::field::WindFieldError;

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
}

impl ConfigError {
    pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> Self {
        ConfigError::Invalid {
            field: field.to_owned(),
            reason: reason.into(),
        }
    }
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
}
