//! Extrinsic reward settings: what an episode pays, and when.

use serde::{Deserialize, Serialize};

/// What the environment pays. All zero but one is the paper's sparse setting; [`RewardSpec::shaped`]
/// is the hand-shaped baseline that curiosity is compared against.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardSpec {
    /// Paid for each workpiece that reaches its sink.
    pub per_part: f64,
    /// Paid for each process step started (a workpiece placed on a machine of its route).
    pub per_step: f64,
    /// Paid once when every type's target is complete.
    pub on_target: f64,
    /// Paid once when the episode ends in deadlock (usually negative).
    pub on_deadlock: f64,
    /// Paid per second of simulated time (usually negative: a makespan penalty).
    pub per_second: f64,
}

impl Default for RewardSpec {
    /// The sparse setting: 1 on reaching the target, nothing else.
    fn default() -> Self {
        RewardSpec { per_part: 0.0, per_step: 0.0, on_target: 1.0, on_deadlock: 0.0, per_second: 0.0 }
    }
}

impl RewardSpec {
    /// A hand-shaped reward in the style of reward-engineered scheduling RL: progress per step
    /// and part, a bonus on the target, a penalty on deadlock and on elapsed time.
    pub fn shaped() -> Self {
        RewardSpec { per_part: 1.0, per_step: 0.25, on_target: 10.0, on_deadlock: -10.0, per_second: -0.01 }
    }

    /// Nothing at all (for purely intrinsic learning).
    pub fn none() -> Self {
        RewardSpec { per_part: 0.0, per_step: 0.0, on_target: 0.0, on_deadlock: 0.0, per_second: 0.0 }
    }

    /// Fields that are not finite numbers, by name.
    pub fn non_finite_fields(&self) -> Vec<&'static str> {
        [
            ("per_part", self.per_part),
            ("per_step", self.per_step),
            ("on_target", self.on_target),
            ("on_deadlock", self.on_deadlock),
            ("per_second", self.per_second),
        ]
        .into_iter()
        .filter(|(_, v)| !v.is_finite())
        .map(|(n, _)| n)
        .collect()
    }
}
