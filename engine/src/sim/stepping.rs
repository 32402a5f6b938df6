//! The stepping API's types: what a controller is asked ([`DecisionPoint`]), what it answers
//! ([`Action`]), what comes back ([`Step`], [`Status`], [`EndReason`], [`ActionError`]), and how a
//! simulation runs ([`SimConfig`]). A leaf: it imports nothing of the simulation, so that
//! `metrics` and `trace` can name an [`EndReason`] without depending on `Sim`.

use serde::Serialize;

use crate::cell::RobotId;
use crate::reward::RewardSpec;
use crate::time::Tick;

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every type's target is complete.
    TargetReached,
    /// No robot has a feasible move, nothing is pending, and the target is not reached.
    Deadlock,
    /// The next event lies beyond the time limit (truncation).
    TimeLimit,
    /// The decision limit was reached (truncation).
    DecisionLimit,
}

impl EndReason {
    pub fn as_str(self) -> &'static str {
        match self {
            EndReason::TargetReached => "target_reached",
            EndReason::Deadlock => "deadlock",
            EndReason::TimeLimit => "time_limit",
            EndReason::DecisionLimit => "decision_limit",
        }
    }

    /// Whether the episode was cut short rather than finished.
    pub fn is_truncation(self) -> bool {
        matches!(self, EndReason::TimeLimit | EndReason::DecisionLimit)
    }
}

/// What a robot is told to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    /// Ask again after the next event.
    Wait,
    /// The move at this index of the robot's action list.
    Move(usize),
}

/// A robot must decide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecisionPoint {
    pub time: Tick,
    pub robot: RobotId,
    /// `Wait` is allowed (an event is pending, or a later robot of this round can move).
    pub wait_allowed: bool,
}

/// Where the episode stands after `reset` or `step`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Decide(DecisionPoint),
    Done(EndReason),
}

/// The result of `reset` or `step`: the next status and the extrinsic reward paid since the
/// previous decision point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub status: Status,
    pub reward: f64,
}

/// An action the engine refused; the state is unchanged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ActionError {
    #[error("no decision is pending: call reset first")]
    NotStarted,
    #[error("the episode is over")]
    EpisodeOver,
    #[error("robot {robot} has {len} actions; {index} is out of range")]
    OutOfRange { robot: String, index: usize, len: usize },
    #[error("action {index} of robot {robot} is not feasible now")]
    Infeasible { robot: String, index: usize },
    #[error("robot {robot} may not wait: nothing is pending")]
    WaitNotAllowed { robot: String },
    /// The controller cannot go on ([`crate::Controller::failure`]).
    #[error("{0}")]
    Controller(String),
}

/// How a simulation runs.
#[derive(Clone, Debug, Default)]
pub struct SimConfig {
    /// Record the event trace.
    pub trace: bool,
    /// Reward settings; `None` uses the scenario's.
    pub reward: Option<RewardSpec>,
}
