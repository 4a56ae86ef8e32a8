//! Why a training run (or an export) stopped: [`TrainError`].

use std::path::PathBuf;

/// Why a training run or an export stopped. Each message carries its cause.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file or folder.
    #[error("{what}: {error}")]
    Io {
        /// What was being done, naming the file.
        what: String,
        /// Why it failed.
        error: std::io::Error,
    },
    /// A JSON file (`checkpoint.json`, `state.json`, `config.json`).
    #[error("{what}: {error}")]
    Json {
        /// What was being done, naming the file.
        what: String,
        /// Why it failed.
        error: serde_json::Error,
    },
    /// A settings file that is not valid TOML for [`super::TrainConfig`].
    #[error("parsing {}: {error}", path.display())]
    Toml {
        /// The file.
        path: PathBuf,
        /// Why.
        error: toml::de::Error,
    },
    /// A settings file with a bad value.
    #[error("checking {}: {error}", path.display())]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// The bad value.
        error: Box<TrainError>,
    },
    /// A setting out of range, named.
    #[error("{0}")]
    Config(String),
    /// A run folder or a controller that this run cannot use (the message says why and what to do).
    #[error("{0}")]
    Refused(String),
    /// The simulator settings of a lockstep vehicle could not be written.
    #[error("encoding the sim config: {0}")]
    SimConfig(toml::ser::Error),
    /// Restoring the LB taus carried over by a checkpoint.
    #[error("restoring the taus carried over by the checkpoint: {0}")]
    Carried(crate::policy::PolicyError),
    /// A policy file.
    #[error("{what} {}: {error}", path.display())]
    PolicyFile {
        /// Loading or writing.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        error: crate::policy::net::PolicyFileError,
    },
    /// Exporting the actor (a bug: the shapes are the trainer's own).
    #[error(transparent)]
    Export(crate::policy::net::PolicyFileError),
    /// A checkpoint's networks or replay.
    #[error(transparent)]
    Checkpoint(#[from] crate::agent::CheckpointError),
    /// libtorch.
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    /// A saved normaliser that does not fit.
    #[error(transparent)]
    Task(#[from] crate::task::TaskError),
    /// The environment.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    /// The batch of vehicles refused something.
    #[error(transparent)]
    Gym(#[from] crate::gym::GymError),
    /// The periodic evaluation.
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    /// The evaluation's controller.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// A result file.
    #[error(transparent)]
    Write(#[from] crate::util::fs::WriteError),
    /// The training curve.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// A `map_err` for an I/O error while doing `what`.
pub(super) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> TrainError {
    let what = what.into();
    move |error| TrainError::Io { what, error }
}

/// A `map_err` for a JSON error while doing `what`.
pub(super) fn json(what: impl Into<String>) -> impl FnOnce(serde_json::Error) -> TrainError {
    let what = what.into();
    move |error| TrainError::Json { what, error }
}

/// The result of the training code.
pub(super) type Result<T, E = TrainError> = std::result::Result<T, E>;
