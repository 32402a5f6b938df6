//! What the event loop does at a decision point ([`Sim::advance`]): return it to the stepping
//! API's caller, or ask `policy::run`'s controller and go on, without leaving the loop.

use std::ops::ControlFlow;

use super::{ActionError, DecisionPoint, EndReason, Sim, Status, Step};
use crate::policy::Controller;

/// What the event loop does at a decision point ([`Sim::advance`]).
pub(super) trait Decider {
    type Out;
    /// At the pending decision `dp`: `Break` returns from the loop, `Continue` goes on once the
    /// decision is taken.
    fn decide(&mut self, sim: &mut Sim, dp: DecisionPoint) -> ControlFlow<Self::Out>;
    /// The episode ended.
    fn done(&mut self, sim: &mut Sim, reason: EndReason) -> Self::Out;
}

/// The stepping API: each decision point returns to the caller.
pub(super) struct Return;

impl Decider for Return {
    type Out = Step;

    #[inline(always)]
    fn decide(&mut self, sim: &mut Sim, dp: DecisionPoint) -> ControlFlow<Step> {
        ControlFlow::Break(Step { status: Status::Decide(dp), reward: sim.take_reward() })
    }

    #[inline(always)]
    fn done(&mut self, sim: &mut Sim, reason: EndReason) -> Step {
        Step { status: Status::Done(reason), reward: sim.take_reward() }
    }
}

/// The callback face: a controller decides inside the loop; its failure, or an action the
/// engine refuses, ends the loop as `policy::run`'s error would.
pub(super) struct Drive<'c>(pub(super) &'c mut dyn Controller);

impl Decider for Drive<'_> {
    type Out = Result<EndReason, ActionError>;

    #[inline(always)]
    fn decide(&mut self, sim: &mut Sim, dp: DecisionPoint) -> ControlFlow<Self::Out> {
        // Paid out as at a stepping API's decision point (no one reads it here).
        sim.take_reward();
        // The controller reads the decision where the simulation keeps it (no copy of its own).
        let action = match &sim.current {
            Some(point) => self.0.decide(sim, point),
            None => unreachable!("a decision is pending"),
        };
        if let Some(m) = self.0.failure() {
            return ControlFlow::Break(Err(ActionError::Controller(m)));
        }
        match sim.take(dp, action) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => ControlFlow::Break(Err(e)),
        }
    }

    #[inline(always)]
    fn done(&mut self, sim: &mut Sim, reason: EndReason) -> Self::Out {
        sim.take_reward();
        Ok(reason)
    }
}
