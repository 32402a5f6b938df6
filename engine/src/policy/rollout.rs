//! The rollout baseline: at each decision, simulate every option to the end under `greedy`
//! on a copy of the simulation and take the one that finishes soonest.
//!
//! The options are greedy's own choice, every other feasible move, and (with
//! [`RolloutConfig::wait`], where allowed) `Wait`. Each is scored by the outcome of finishing
//! the episode under `greedy` from a [`Sim`] clone: a rollout that deadlocks or is truncated
//! counts as a failure, and options compare by their number of failures, then by the mean
//! makespan of their rollouts that reached the target. Ties go to greedy's own choice, then to
//! the earlier option, so on a deterministic cell the episode never ends later than greedy's
//! own: greedy's choice scores what greedy would reach from here, and each decision keeps or
//! improves it.
//!
//! On a stochastic cell the copies must not see the episode's future processing times, so each
//! rollout draws its own: rollout `j` of decision `d` reseeds the copy's processing-time
//! streams ([`Sim::reseed_processing`]) with the `(d · K + j)`-th draw of the stream
//! `policy/rollout` of the episode seed. Every option of a decision sees the same K futures
//! (common random numbers), so they differ by the option, not by luck. Times already drawn for
//! processing under way are part of the state (the observation shows them too).

use rand_core::RngCore;

use crate::rng;
use crate::sim::{Action, DecisionPoint, EndReason, Sim, Status};
use crate::time::Tick;

use super::{Controller, GreedyPolicy};

/// How the rollout baseline looks ahead.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RolloutConfig {
    /// Rollouts per option on a stochastic cell (a deterministic cell needs one, and gets one).
    pub rollouts: u32,
    /// Also try `Wait` where it is allowed.
    pub wait: bool,
}

impl Default for RolloutConfig {
    /// Four rollouts per option, and `Wait` tried too (see RESULTS.md, "Baselines", for what
    /// each bought).
    fn default() -> Self {
        RolloutConfig { rollouts: 4, wait: true }
    }
}

/// Greedy with one step of lookahead over every option (see the module documentation).
#[derive(Debug, Default)]
pub struct RolloutPolicy {
    pub config: RolloutConfig,
    /// Rollouts simulated so far (the cost: each is an episode's rest under `greedy`).
    rollouts: u64,
}

/// An option's score over its rollouts: failures, then the mean makespan of the successes.
type Score = (u32, Tick);

impl RolloutPolicy {
    pub fn new(config: RolloutConfig) -> RolloutPolicy {
        RolloutPolicy { config, ..RolloutPolicy::default() }
    }

    /// The best of `options` at `sim`'s pending decision, each scored as [`Controller::decide`]
    /// scores its own; ties go to the earlier option (`None` if there is none). A caller that
    /// may take only some of the feasible actions (a learner under a mask) passes those, its
    /// preferred one first.
    pub fn best_of(&mut self, sim: &Sim, options: &[Action]) -> Option<Action> {
        let (&first, rest) = options.split_first()?;
        if rest.is_empty() {
            return Some(first);
        }
        let mut best = (first, self.score(sim, first));
        for &a in rest {
            let s = self.score(sim, a);
            if s < best.1 {
                best = (a, s);
            }
        }
        Some(best.0)
    }

    /// Rollouts simulated since the policy was made.
    pub fn rollouts(&self) -> u64 {
        self.rollouts
    }

    fn score(&mut self, sim: &Sim, action: Action) -> Score {
        let stochastic = sim.scenario().is_stochastic();
        let k = if stochastic { self.config.rollouts.max(1) } else { 1 };
        let (mut failures, mut sum, mut ok) = (0u32, 0u128, 0u128);
        for j in 0..k {
            let mut copy = sim.clone();
            if stochastic {
                copy.reseed_processing(self.rollout_seed(sim, j));
            }
            self.rollouts += 1;
            match finish_under_greedy(&mut copy, action) {
                Some(makespan) => {
                    sum += u128::from(makespan);
                    ok += 1;
                }
                None => failures += 1,
            }
        }
        (failures, sum.checked_div(ok).map_or(0, |m| m as Tick))
    }

    /// The seed of rollout `j` at decision `d`: the `(d · K + j)`-th draw of `policy/rollout`.
    fn rollout_seed(&self, sim: &Sim, j: u32) -> u64 {
        let d = sim.decisions();
        let mut r = rng::stream(sim.seed(), "policy/rollout");
        let index = u128::from(d) * u128::from(self.config.rollouts.max(1)) + u128::from(j);
        // A `u64` draw is two 32-bit words of the stream.
        r.set_word_pos(index * 2);
        r.next_u64()
    }
}

/// Takes `action` on `sim`, then lets `greedy` finish the episode: the makespan if the target
/// was reached, `None` on deadlock, truncation, or an action the engine refused.
fn finish_under_greedy(sim: &mut Sim, action: Action) -> Option<Tick> {
    // A fresh greedy: it sees the copy only from here on, as it would the real episode.
    let mut greedy = GreedyPolicy::default();
    let mut step = sim.step(action).ok()?;
    loop {
        match step.status {
            Status::Done(EndReason::TargetReached) => return Some(sim.now()),
            Status::Done(_) => return None,
            Status::Decide(dp) => {
                let a = greedy.decide(sim, &dp);
                step = sim.step(a).ok()?;
            }
        }
    }
}

impl Controller for RolloutPolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let own = GreedyPolicy::default().decide(sim, point);
        let mut options = vec![own];
        options.extend(sim.candidates().map(|c| Action::Move(c.action)).filter(|&a| a != own));
        if self.config.wait && point.wait_allowed && own != Action::Wait {
            options.push(Action::Wait);
        }
        self.best_of(sim, &options).unwrap_or(own)
    }
}
