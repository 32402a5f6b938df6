//! Controllers: the decision-point callback, the loop that drives it, and the baseline policies
//! (`random`, `fifo`, `greedy`, the dispatching rules of [`rules`] and the lookahead of
//! [`rollout`]) that learners must beat.

use std::collections::VecDeque;

use rand_chacha::ChaCha8Rng;

use crate::cell::{RobotId, StationId, StationKind, WpType};
use crate::rng;
use crate::scenario::Scenario;
use crate::sim::{next_step, Action, ActionError, Candidate, CellWp, DecisionPoint, EndReason, Sim};
use crate::time::Tick;

mod parts;
pub mod rollout;
pub mod rules;
mod safety;

pub use parts::{cell_parts, PartedSafety};
pub use rollout::{RolloutConfig, RolloutPolicy};
pub use rules::{Rule, RulePolicy};
pub use safety::{after_move, after_move_by_into, after_move_into, SafetyCheck};

/// Decides for a robot at a decision point. It reads the simulation and returns an action as
/// data; it cannot change the simulation.
pub trait Controller {
    /// Called before each episode, with the episode's seed.
    fn begin(&mut self, _sim: &Sim, _seed: u64) {}
    /// The action for the robot at `point`. `sim.mask()` tells which moves are feasible.
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action;
    /// Called when the episode is over.
    fn end(&mut self, _sim: &Sim) {}
    /// Why this controller cannot go on (a plan that cannot be followed), if it cannot;
    /// [`run`] stops with it as [`ActionError::Controller`].
    fn failure(&self) -> Option<String> {
        None
    }
}

/// Runs one episode of `sim` seeded with `seed` under `ctl`.
pub fn run(sim: &mut Sim, seed: u64, ctl: &mut dyn Controller) -> Result<EndReason, ActionError> {
    ctl.begin(sim, seed);
    // Each decision is taken inside the event loop (`Sim::drive`), as `reset` and `step` would.
    let reason = sim.drive(seed, ctl)?;
    ctl.end(sim);
    ctl.failure().map_or(Ok(reason), |m| Err(ActionError::Controller(m)))
}

/// The baseline policies by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    Random,
    Fifo,
    Greedy,
    /// A dispatching rule on top of greedy's safety check.
    Rule(Rule),
    /// Greedy with a rollout of every option at each decision (it simulates the rest of the
    /// episode per option: far slower than the others).
    Rollout,
}

impl Baseline {
    /// The baselines that decide from the state at hand, a decision costing at most a safety
    /// check per move: what "every policy" means where the engine is tested on large or extreme
    /// cells.
    pub const ALL: [Baseline; 9] = [
        Baseline::Random,
        Baseline::Fifo,
        Baseline::Greedy,
        Baseline::Rule(Rule::FifoSafe),
        Baseline::Rule(Rule::Spt),
        Baseline::Rule(Rule::Lpt),
        Baseline::Rule(Rule::Mwkr),
        Baseline::Rule(Rule::Lwkr),
        Baseline::Rule(Rule::Stt),
    ];

    /// Every baseline there is by name: [`Baseline::ALL`] and `rollout`, which simulates the
    /// rest of the episode for every option at every decision (a few hundred to a few thousand
    /// decisions per second on the shipped cells, where the others make hundreds of thousands).
    pub const EVERY: [Baseline; 10] = {
        let mut every = [Baseline::Rollout; 10];
        let mut i = 0;
        while i < Baseline::ALL.len() {
            every[i] = Baseline::ALL[i];
            i += 1;
        }
        every
    };

    pub fn name(self) -> &'static str {
        match self {
            Baseline::Random => "random",
            Baseline::Fifo => "fifo",
            Baseline::Greedy => "greedy",
            Baseline::Rule(rule) => rule.name(),
            Baseline::Rollout => "rollout",
        }
    }

    pub fn from_name(name: &str) -> Option<Baseline> {
        Baseline::EVERY.into_iter().find(|b| b.name() == name)
    }

    pub fn controller(self) -> Box<dyn Controller + Send> {
        match self {
            Baseline::Random => Box::new(RandomPolicy::default()),
            Baseline::Fifo => Box::new(FifoPolicy),
            Baseline::Greedy => Box::new(GreedyPolicy::default()),
            Baseline::Rule(rule) => Box::new(RulePolicy::new(rule)),
            Baseline::Rollout => Box::new(RolloutPolicy::default()),
        }
    }
}

/// A feasible move chosen uniformly at random from the stream `policy/random` of the episode seed.
#[derive(Debug, Default)]
pub struct RandomPolicy {
    rng: Option<ChaCha8Rng>,
}

impl Controller for RandomPolicy {
    fn begin(&mut self, _sim: &Sim, seed: u64) {
        self.rng = Some(rng::stream(seed, "policy/random"));
    }

    fn decide(&mut self, sim: &Sim, _point: &DecisionPoint) -> Action {
        let rng = self.rng.get_or_insert_with(|| rng::stream(sim.seed(), "policy/random"));
        let feasible = sim.mask().iter().filter(|&&f| f).count() as u64;
        let pick = rng::below(rng, feasible.max(1)) as usize;
        match sim.mask().iter().enumerate().filter(|(_, &f)| f).nth(pick) {
            Some((i, _)) => Action::Move(i),
            None => Action::Wait,
        }
    }
}

/// The workpiece that has waited longest goes first; ties by the robot's action order (link
/// order, then type order). Robots are asked in index order, which breaks ties between robots.
///
/// A naive baseline: it checks nothing ahead and may deadlock. What it does guarantee: while
/// it may wait, it does not move a workpiece from a buffer into another buffer at the instant
/// the workpiece arrived there (it takes another move, or waits, so that the robot that takes
/// the workpiece onward is asked). So a workpiece does not bounce between two linked buffers
/// at one instant unless the cell offers nothing else at all (nothing pending, no other robot
/// able to move). It can still cycle between them over time, if no robot takes it onward
/// between two of its hops.
#[derive(Debug, Default, Clone, Copy)]
pub struct FifoPolicy;

impl Controller for FifoPolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let now = sim.now();
        // Over the feasible moves in action order (so the first of equal waits is the lowest
        // action): the longest waiting but for a buffer hop of a workpiece that has just
        // arrived.
        let mut best: Option<(Tick, usize)> = None;
        for m in sim.waiting() {
            let just_arrived = m.ready == now && m.buffer_hop;
            if !just_arrived && best.is_none_or(|(ready, _)| m.ready < ready) {
                best = Some((m.ready, m.action));
            }
        }
        match best {
            Some((_, i)) => Action::Move(i),
            None if point.wait_allowed => Action::Wait,
            // Only such hops (or nothing): the longest waiting of them, in a second pass.
            None => {
                let mut any: Option<(Tick, usize)> = None;
                for m in sim.waiting() {
                    if any.is_none_or(|(ready, _)| m.ready < ready) {
                        any = Some((m.ready, m.action));
                    }
                }
                any.map_or(Action::Wait, |(_, i)| Action::Move(i))
            }
        }
    }
}

/// Whether `c` moves a workpiece from one buffer into another.
fn is_buffer_hop(sc: &Scenario, c: &Candidate) -> bool {
    sc.station(c.from).kind == StationKind::Buffer && sc.station(c.to).kind == StationKind::Buffer
}

/// A deadlock-avoiding heuristic.
///
/// Safety is checked with a banker's-algorithm test: a state is *safe* when the workpieces in
/// the cell can be finished one at a time, each moving alone along its remaining route through
/// free capacity while the others stay put. Among safe moves it prefers unblocking finished
/// machines, then the workpiece closest to completion, direct moves into machines over buffer
/// moves, the longest-waiting workpiece, and the shortest transfer.
///
/// **Progress.** A move from one buffer into another is taken only when it strictly shortens
/// the workpiece's link distance (links allowed for its type, through buffers) to a machine of
/// its next route step, or to its sink when the route is done. Every other move enters the
/// cell from a source, leaves a machine, or enters a machine or the sink. So between two route
/// steps a workpiece makes one move out of a machine and then fewer buffer hops than there are
/// buffers, and the number of moves of a run is bounded: two buffers linked both ways cannot
/// pass a workpiece back and forth.
///
/// **No returns.** A buffer hop back to the station the workpiece was last moved from
/// ([`Candidate::came_from`], a *return*) is never taken as a progress move, even where it
/// shortens the distance: it is held back to the very end of the fallback below.
///
/// **Fallback.** When no safe move passes those rules, the robot waits if it may and the cell
/// is safe as it is, so that another robot can take the workpiece on. It takes a safe buffer
/// hop that does not shorten the distance (a *detour*) instead only when it may not wait
/// (nothing is pending and no later robot of the round can move), or when nothing is pending
/// and no robot after it in the round has a safe move (waiting would leave the last one with
/// unsafe moves only). In those two cases, with no safe detour, it takes a safe return. With no
/// safe move at all it takes the best move even though it is unsafe.
///
/// **What is guaranteed.** A workpiece is moved back to the buffer it came from only when the
/// deciding robot has no other move that keeps the cell safe and may not wait safely (the two
/// cases above). If the fallback is never needed, every move keeps the cell safe and the moves
/// are bounded, so the episode ends with the target reached (within the time and decision
/// limits). A detour or a return keeps the cell safe but escapes the bound: a workpiece can
/// still cycle through three or more buffers by detours, and between two buffers when every
/// return is forced as above; an unsafe move can deadlock. Both happen only at a quiescent
/// instant (every robot idle, nothing pending) where the deciding robot has no safe move that
/// makes progress: a detour or return when a buffer on the shortest path is full; an unsafe
/// move only where robots serve different links, when a robot waited for a later one's safe
/// move and a robot in between took a move that made it infeasible or unsafe. With one robot
/// serving every link no unsafe move is ever taken: from a safe, quiescent cell the first move
/// of the banker's order is one of its candidates. The property tests run random cells (some
/// with buffers linked both ways) and check that greedy never deadlocks and, with generous
/// limits, reaches the target.
#[derive(Debug, Default)]
pub struct GreedyPolicy {
    check: SafetyCheck,
    /// The test part by part, with what is known of each part between decisions.
    parts: PartedSafety,
    dist: Distances,
    /// The candidates of a decision, and those held back: kept to reuse their buffers.
    cands: Vec<Candidate>,
    detours: Vec<Candidate>,
    returns: Vec<Candidate>,
}

impl Controller for GreedyPolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let sc = sim.scenario();
        let GreedyPolicy { check, parts, dist, cands, detours, returns } = self;
        cands.clear();
        cands.extend(sim.candidates());
        cands.sort_by_key(|c| greedy_key(sim, c));
        // Held back: buffer hops that do not shorten the distance (detours), and buffer hops
        // back to the station the workpiece was just moved from (returns), tried after them.
        detours.clear();
        returns.clear();
        for c in cands.iter() {
            if is_buffer_hop(sc, c) && c.came_from == Some(c.to) {
                returns.push(*c);
            } else if is_buffer_hop(sc, c) && !dist.shortens(sc, c) {
                detours.push(*c);
            } else if parts.is_safe_after(sim, check, c) {
                return Action::Move(c.action);
            }
        }
        // No safe move makes progress. If the cell is safe as it is, waiting keeps it so;
        // otherwise (or when waiting is not allowed) a safe detour, else a safe return, else
        // the best move anyway.
        if point.wait_allowed && parts.is_safe_now(sim, check) {
            // Waiting lets another robot take the workpiece on. But when nothing is pending,
            // wait is allowed only because a later robot can move: if none of them has a safe
            // move, the last would be left with unsafe ones, so take a safe detour (or return)
            // now.
            if sim.pending() == 0
                && !(detours.is_empty() && returns.is_empty())
                && !later_robot_has_safe_move(sim, point.robot, parts, check)
            {
                for c in detours.iter().chain(returns.iter()) {
                    if parts.is_safe_after(sim, check, c) {
                        return Action::Move(c.action);
                    }
                }
            }
            return Action::Wait;
        }
        for c in detours.iter().chain(returns.iter()) {
            if parts.is_safe_after(sim, check, c) {
                return Action::Move(c.action);
            }
        }
        cands.first().map_or(Action::Wait, |c| Action::Move(c.action))
    }
}

/// At a quiescent instant (nothing pending, so every robot idle and every workpiece in the
/// cell at rest, unreserved and done with its processing), whether a robot after `r` in the
/// round has a move that keeps the cell safe: if none has, a robot that waits now leaves the
/// last one to move with unsafe moves only.
fn later_robot_has_safe_move(
    sim: &Sim,
    r: RobotId,
    parts: &mut PartedSafety,
    check: &mut SafetyCheck,
) -> bool {
    let sc = sim.scenario();
    let base = sim.cell_workpieces();
    for o in sc.robot_ids().filter(|&o| o > r) {
        for (i, mv) in sc.robot(o).actions.iter().enumerate() {
            let l = sc.link(mv.link);
            let def = sc.wp_type(mv.ty);
            let st = sc.station(l.to);
            if st.is_bounded() && sim.occupancy(l.to) + sim.reserved_in(l.to) >= st.capacity {
                continue;
            }
            // The workpiece the move would take: the oldest of its type at a buffer.
            let w = if sc.station(l.from).is_bounded() {
                match base.iter().filter(|w| w.ty == mv.ty && w.at == l.from).min_by_key(|w| w.since) {
                    Some(w) => *w,
                    None => continue,
                }
            } else if l.from == def.source && sim.waiting_at_source(mv.ty) > 0 {
                CellWp { ty: mv.ty, at: l.from, next_step: 0, since: 0 }
            } else {
                continue;
            };
            if next_step(sc, l.to, mv.ty, w.next_step).is_none() {
                continue;
            }
            let c = Candidate {
                action: i,
                mv: *mv,
                from: l.from,
                to: l.to,
                ready: w.since,
                step: w.next_step,
                came_from: None,
            };
            if parts.is_safe_after_by(sim, check, o, &c) {
                return true;
            }
        }
    }
    false
}

/// Link distances to a route step, recomputed for each buffer hop considered (a search over
/// the links, cheap beside the safety test each candidate gets; nothing is cached, so nothing
/// can go stale when a policy is handed another scenario).
///
/// `hops[s]` is the number of links (allowed for the type and served by a robot) from station
/// `s` to a machine of the step, or to the type's sink for the step after the last, moving
/// through buffers only; `u32::MAX` where none leads there.
#[derive(Debug, Default)]
struct Distances {
    hops: Vec<u32>,
    queue: VecDeque<StationId>,
}

impl Distances {
    /// Whether move `c` (a buffer hop) brings its workpiece strictly closer to its next step.
    fn shortens(&mut self, sc: &Scenario, c: &Candidate) -> bool {
        self.search(sc, c.mv.ty, c.step);
        self.hops[c.to.index()] < self.hops[c.from.index()]
    }

    /// Breadth-first search backwards from the targets of route step `step` of `ty`.
    fn search(&mut self, sc: &Scenario, ty: WpType, step: u32) {
        use petgraph::graph::NodeIndex;
        use petgraph::Direction;
        let def = sc.wp_type(ty);
        let (hops, queue) = (&mut self.hops, &mut self.queue);
        hops.clear();
        hops.resize(sc.cell.station_count(), u32::MAX);
        queue.clear();
        match def.route.get(step as usize) {
            Some(alts) => queue.extend(alts.iter().copied()),
            None => queue.push_back(def.sink),
        }
        for s in queue.iter() {
            hops[s.index()] = 0;
        }
        let graph = sc.cell.graph();
        while let Some(s) = queue.pop_front() {
            for e in graph.edges_directed(NodeIndex::new(s.index()), Direction::Incoming) {
                let link = e.weight();
                let a = link.from;
                if !link.types.contains(&ty) || link.robots.is_empty() || hops[a.index()] != u32::MAX {
                    continue;
                }
                hops[a.index()] = hops[s.index()] + 1;
                // Only buffers are passed through on the way to a step.
                if sc.station(a).kind == StationKind::Buffer {
                    queue.push_back(a);
                }
            }
        }
    }
}

fn greedy_key(sim: &Sim, c: &Candidate) -> (u8, usize, u8, u64, u64, usize) {
    let sc = sim.scenario();
    let from_kind = match sc.station(c.from).kind {
        StationKind::Machine => 0,
        StationKind::Buffer => 1,
        _ => 2,
    };
    let to_kind = sc.station(c.to).kind;
    let steps_left = sc.wp_type(c.mv.ty).route.len().saturating_sub(c.step as usize);
    let into = match to_kind {
        StationKind::Sink | StationKind::Machine => 0,
        _ => 1,
    };
    // A buffer-to-buffer move makes no progress: last resort.
    let class = if from_kind == 1 && to_kind == StationKind::Buffer { 3 } else { from_kind };
    (class, steps_left, into, c.ready, sim.duration(c), c.action)
}
