//! The learning agent: Soft Actor-Critic on tch (feature `train`) in the pieces its paper names, and
//! the pendulum it is tested on ([`pendulum`], no feature needed). The training run that drives the
//! agent through the task (episodes, checkpoints, logs) is [`crate::train`].
//!
//! - [`sac`]: the agent and its update, one method per loss, each quoting its equation;
//! - [`nets`]: the policy ([`nets::Actor`], a tanh-squashed Gaussian) and the value networks;
//! - [`adam`]: Adam with its state as plain tensors; [`params`]: a network's parameters in one buffer;
//! - [`experience`]: the replay buffer with Combined Experience Replay, its batches and its file
//!   format;
//! - [`standardize`]: the observation standardisation of a batch;
//! - [`config`]: the variant and the hyper-parameters; [`random`]: the random draws;
//! - [`checkpoint`], [`export`]: the agent to a checkpoint file, the policy to a policy file;
//! - [`matmul`]: the matrix products of an update, counted; [`memory`]: the allocator setting.

pub mod pendulum;

#[cfg(feature = "train")]
pub mod adam;
#[cfg(feature = "train")]
pub mod checkpoint;
#[cfg(feature = "train")]
pub mod config;
#[cfg(feature = "train")]
pub mod experience;
#[cfg(feature = "train")]
pub mod export;
#[cfg(feature = "train")]
pub mod matmul;
#[cfg(feature = "train")]
pub mod memory;
#[cfg(feature = "train")]
pub mod nets;
#[cfg(feature = "train")]
pub mod params;
#[cfg(feature = "train")]
pub mod random;
#[cfg(feature = "train")]
pub mod sac;
#[cfg(feature = "train")]
pub mod standardize;

#[cfg(feature = "train")]
pub use checkpoint::CheckpointError;
#[cfg(feature = "train")]
pub use config::{SacConfig, Variant};
#[cfg(feature = "train")]
pub use experience::{Batch, Replay};
#[cfg(feature = "train")]
pub use sac::{Losses, Noise, Sac, UpdateForm};
#[cfg(feature = "train")]
pub use standardize::Standardizer;
