//! Dispatching rules: one policy that ranks the feasible moves by a rule's key and takes the
//! first one that greedy's deadlock-safety check accepts.
//!
//! The rules are the ones a scheduler tries first on a job shop, read for a cell whose
//! decisions are transfers: a move serves the process step at its destination (a machine's
//! own step, or for a buffer the step the workpiece waits there for), and the work of a step is
//! the mean processing time of its quickest alternative machine. Every rule is deadlock-safe in
//! the same sense as `greedy` (see [`GreedyPolicy`](super::GreedyPolicy)): a move is taken only
//! if every workpiece in the cell can still finish afterwards; with no such move the robot
//! waits when it may and the cell is safe as it is, and otherwise takes the rule's first move.
//! A move from one buffer to another makes no progress, so every rule ranks those last.

use crate::cell::{StationKind, WpType};
use crate::rng::Dist;
use crate::scenario::Scenario;
use crate::sim::{Action, Candidate, DecisionPoint, Sim};
use crate::time::Tick;

use super::{Controller, SafetyCheck};

/// A dispatching rule: what it ranks first among the safe moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    /// The workpiece that has waited longest (`fifo`, with the safety check).
    FifoSafe,
    /// Shortest processing time of the step the move serves (a move into the sink serves none:
    /// 0).
    Spt,
    /// Longest processing time of the step the move serves.
    Lpt,
    /// Most work remaining on the workpiece's route, the step the move serves included.
    Mwkr,
    /// Least work remaining on the workpiece's route.
    Lwkr,
    /// Shortest transfer: the fewest ticks until the workpiece is placed (empty travel, pick,
    /// loaded travel, place).
    Stt,
}

impl Rule {
    pub const ALL: [Rule; 6] = [Rule::FifoSafe, Rule::Spt, Rule::Lpt, Rule::Mwkr, Rule::Lwkr, Rule::Stt];

    pub fn name(self) -> &'static str {
        match self {
            Rule::FifoSafe => "fifo-safe",
            Rule::Spt => "spt",
            Rule::Lpt => "lpt",
            Rule::Mwkr => "mwkr",
            Rule::Lwkr => "lwkr",
            Rule::Stt => "stt",
        }
    }

    /// The rule's key for move `c` (smaller first); ties go to the longest-waiting workpiece,
    /// then to the robot's action order.
    fn key(self, sim: &Sim, c: &Candidate) -> (bool, Tick, Tick, usize) {
        let sc = sim.scenario();
        let shuffle =
            sc.station(c.from).kind == StationKind::Buffer && sc.station(c.to).kind == StationKind::Buffer;
        let primary = match self {
            Rule::FifoSafe => 0,
            Rule::Spt => served_work(sc, c),
            Rule::Lpt => Tick::MAX - served_work(sc, c),
            Rule::Mwkr => Tick::MAX - work_from(sc, c.mv.ty, c.step as usize),
            Rule::Lwkr => work_from(sc, c.mv.ty, c.step as usize),
            Rule::Stt => sim.duration(c),
        };
        (shuffle, primary, c.ready, c.action)
    }
}

/// A dispatching rule on top of the deadlock-safety check.
#[derive(Debug)]
pub struct RulePolicy {
    rule: Rule,
    check: SafetyCheck,
}

impl RulePolicy {
    pub fn new(rule: Rule) -> RulePolicy {
        RulePolicy { rule, check: SafetyCheck::default() }
    }

    pub fn rule(&self) -> Rule {
        self.rule
    }
}

impl Controller for RulePolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let base = sim.cell_workpieces();
        let mut cands: Vec<Candidate> = sim.candidates().collect();
        cands.sort_by_cached_key(|c| self.rule.key(sim, c));
        for c in &cands {
            if self.check.is_safe_after(sim, &base, c) {
                return Action::Move(c.action);
            }
        }
        if point.wait_allowed && self.check.is_safe_now(sim, &base) {
            return Action::Wait;
        }
        cands.first().map_or(Action::Wait, |c| Action::Move(c.action))
    }
}

/// The mean of a processing time in ticks (a `Normal`'s untruncated mean: the shipped ones lie
/// far above 0, where truncation barely moves it).
fn mean(d: &Dist) -> Tick {
    let m = match *d {
        Dist::Fixed(t) => return t,
        Dist::Uniform(a, b) => (a + b) / 2.0,
        Dist::Triangular(a, m, b) => (a + m + b) / 3.0,
        Dist::Normal(m, _) | Dist::Exponential(m) => m,
    };
    m.max(0.0).round() as Tick
}

/// The work of route step `j` of `ty`: the mean processing time of its quickest alternative.
fn step_work(sc: &Scenario, ty: WpType, j: usize) -> Tick {
    sc.wp_type(ty).route[j].iter().filter_map(|&m| sc.process_time(m, ty)).map(mean).min().unwrap_or(0)
}

/// The work left on `ty`'s route from step `j` on.
fn work_from(sc: &Scenario, ty: WpType, j: usize) -> Tick {
    (j..sc.wp_type(ty).route.len()).map(|j| step_work(sc, ty, j)).fold(0, Tick::saturating_add)
}

/// The processing time of the step move `c` serves: the destination machine's own, or for a
/// buffer the next step's; none for the sink.
fn served_work(sc: &Scenario, c: &Candidate) -> Tick {
    let j = c.step as usize;
    match sc.station(c.to).kind {
        StationKind::Machine => sc.process_time(c.to, c.mv.ty).map_or(0, mean),
        StationKind::Buffer if j < sc.wp_type(c.mv.ty).route.len() => step_work(sc, c.mv.ty, j),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::sim::{SimConfig, Status};

    /// One robot choosing, at t = 0, between P (one 2 s step at a far machine) and Q (a 9 s
    /// step at a near machine, then a 1 s step): the rules disagree as their names say.
    const CELL: &str = r#"Scenario(
        name: "choice",
        stations: [
            (name: "IA", kind: Source, pos: (0.0, 0.0)),
            (name: "IB", kind: Source, pos: (0.0, 100.0)),
            (name: "MA", kind: Machine, pos: (1000.0, 0.0), process: {"P": Fixed(2.0)}),
            (name: "MB", kind: Machine, pos: (200.0, 100.0), process: {"Q": Fixed(9.0)}),
            (name: "MC", kind: Machine, pos: (400.0, 100.0), process: {"Q": Fixed(1.0)}),
            (name: "OUT", kind: Sink, pos: (1200.0, 0.0)),
        ],
        robots: [(name: "arm", home: "IA", speed: 1000.0, pick: 0.5, place: 0.5)],
        types: [
            (name: "P", source: "IA", quantity: 1, route: ["MA"], sink: "OUT"),
            (name: "Q", source: "IB", quantity: 1, route: ["MB", "MC"], sink: "OUT"),
        ],
        links: [
            (from: "IA", to: "MA", types: ["P"], robots: ["arm"]),
            (from: "IB", to: "MB", types: ["Q"], robots: ["arm"]),
            (from: "MB", to: "MC", types: ["Q"], robots: ["arm"]),
            (from: "MA", to: "OUT", types: ["P"], robots: ["arm"]),
            (from: "MC", to: "OUT", types: ["Q"], robots: ["arm"]),
        ],
    )"#;

    #[test]
    fn each_rule_takes_the_move_its_name_says() {
        let sc = Arc::new(Scenario::from_ron(CELL, "choice.ron").unwrap());
        let (p, q) = (Action::Move(0), Action::Move(1));
        for (rule, want) in [
            // Both waited since 0: the action order decides.
            (Rule::FifoSafe, p),
            (Rule::Spt, p),
            (Rule::Lpt, q),
            (Rule::Mwkr, q),
            (Rule::Lwkr, p),
            // P: pick 0.5 + 1 s loaded + place 0.5; Q: 0.1 s empty + 0.5 + 0.2 s + 0.5.
            (Rule::Stt, q),
        ] {
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            let Status::Decide(dp) = sim.reset(1).status else { panic!("no decision at t = 0") };
            assert_eq!(sim.candidates().count(), 2);
            assert_eq!(RulePolicy::new(rule).decide(&sim, &dp), want, "{}", rule.name());
        }
    }

    #[test]
    fn work_is_the_quickest_alternatives_mean() {
        assert_eq!(mean(&Dist::Uniform(2000.0, 4000.0)), 3000);
        assert_eq!(mean(&Dist::Triangular(1000.0, 2000.0, 6000.0)), 3000);
        assert_eq!(mean(&Dist::Fixed(7)), 7);
        let sc = Scenario::from_ron(CELL, "choice.ron").unwrap();
        let q = WpType(1);
        assert_eq!(work_from(&sc, q, 0), 10_000);
        assert_eq!(work_from(&sc, q, 1), 1_000);
        assert_eq!(work_from(&sc, q, 2), 0);
    }
}
