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
pub use policy::{load_policy, LearnedPolicy, LoadError, SavedPolicy};
pub use train::{Checkpoint, EpisodeRecord, PolicyFile, Recorder, Trainer, UpdateRecord};

/// What can go wrong while learning.
///
/// A variant caused by another error keeps it as its [`source`](std::error::Error::source)
/// and does not repeat it in its own message; [`LearnError::chain`] (or anyhow's `{:#}`) says
/// the whole story.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("tensor error")]
    Tensor(#[from] candle_core::Error),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// Replaying a checkpoint's episode, the engine refused a recorded action.
    #[error("checkpoint: replayed action refused")]
    Replay(#[source] rmc_engine::ActionError),
    #[error("engine refused an action")]
    Engine(#[from] rmc_engine::ActionError),
    /// A search's best schedule did not replay to what the search measured.
    #[error("search: {0}")]
    Search(String),
    /// An episode ended at its reset, before any robot was asked.
    #[error("engine refused an action: an episode ended before its first decision")]
    NoDecision,
    /// Writing a record failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

impl LearnError {
    /// The message and those of its sources (see [`chain`]).
    pub fn chain(&self) -> String {
        chain(self)
    }
}

/// An error's message and those of its sources, joined by `: ` (as anyhow's `{:#}` joins them).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        out.push_str(": ");
        out.push_str(&s.to_string());
        source = s.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use rmc_engine::ActionError;

    use super::LearnError;

    #[test]
    fn errors_keep_their_sources_and_say_them_once() {
        let e = LearnError::Replay(ActionError::EpisodeOver);
        assert_eq!(e.to_string(), "checkpoint: replayed action refused");
        assert_eq!(e.source().map(ToString::to_string).as_deref(), Some("the episode is over"));
        assert_eq!(e.chain(), "checkpoint: replayed action refused: the episode is over");
        let e = LearnError::from(ActionError::WaitNotAllowed { robot: "r".into() });
        assert!(matches!(
            e.source().and_then(|s| s.downcast_ref::<ActionError>()),
            Some(ActionError::WaitNotAllowed { .. })
        ));
        assert_eq!(e.chain(), "engine refused an action: robot r may not wait: nothing is pending");
        let e = LearnError::from(std::io::Error::other("disk full"));
        assert_eq!(e.chain(), "disk full", "an io error says itself once");
        assert_eq!(LearnError::Config("gamma".into()).chain(), "invalid configuration: gamma");
    }
}
