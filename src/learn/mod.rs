//! Learning: Soft Actor-Critic on tch ([`sac`], feature `train`: actor, critics, one function per
//! loss, replay with CER, checkpoints) and the pendulum it is tested on ([`pendulum`]).

pub mod pendulum;
#[cfg(feature = "train")]
pub mod sac;
