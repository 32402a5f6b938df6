//! `rmc-learners`: curiosity-driven reinforcement learning for rmc cells.
//!
//! A2C with one agent per robot (or one central agent), an intrinsic curiosity module (ICM) for
//! reward, gradient monitoring (GM) and a curriculum over targets (LEARNERS.md). The learners
//! reach the engine only through its stepping API, observation layout and action mask. Networks
//! run on candle, confined to [`nn`].
//!
//! Beyond the paper, for the makespan: a warm start by imitating a baseline ([`imitate`]:
//! behaviour cloning, then DAgger rounds; on unless a config says `imitate: None`), the
//! deadlock-safety mask ([`shield`]), and the best policy of periodic greedy evaluations kept
//! ([`best`]).

pub mod a2c;
pub mod agent;
pub mod best;
pub mod config;
pub mod gm;
pub mod imitate;
pub mod nn;
pub mod policy;
pub mod search;
pub mod shield;
pub mod train;

pub use best::Evaluation;
pub use config::{AgentsMode, TrainConfig};
pub use policy::LearnedPolicy;
pub use train::{Checkpoint, EpisodeRecord, PolicyFile, Recorder, Trainer, UpdateRecord};

/// What can go wrong while learning.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("tensor error: {0}")]
    Tensor(String),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("engine refused an action: {0}")]
    Engine(String),
    #[error("{0}")]
    Io(String),
}
