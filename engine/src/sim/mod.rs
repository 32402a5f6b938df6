//! The simulation: state, events, feasibility, decision points, and the stepping API.
//!
//! One event loop serves both faces: [`Sim::reset`] and [`Sim::step`] run it to the next
//! decision point and return that to their caller; [`crate::policy::run`] runs it with a
//! `Controller` that is asked inside it (`Sim::drive`), without a return per decision.
//!
//! Feasibility is maintained incrementally: an event marks the idle robots whose moves it may
//! have changed as *dirty* (a busy robot is dirtied by the place that ends its task), and only
//! dirty robots are checked at the next decision round, so a decision never scans the whole
//! cell.
//!
//! The code by concern: `stepping` (the API's types, a leaf), `drive` (what the loop does at a
//! decision point, for each face), `hot` (the scenario's flat records), `state` (the mutable
//! records), `events` (handlers and transfer planning), `feasible` (feasibility and the stale
//! marking), `view` (read-only views), `metrics` (`Sim::metrics`), `invariants`
//! (`Sim::check_invariants`), `prefetch` (a large cell's software prefetch). This file holds
//! `Sim` and its lifecycle: `new`, `reset`, `step`, `drive`, and the event loop.

use std::ops::ControlFlow;
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;

use crate::cell::{RobotId, StationKind, WpType};
use crate::policy::Controller;
use crate::queue::{EventQueue, Next};
use crate::reward::RewardSpec;
use crate::rng;
use crate::scenario::Scenario;
use crate::time::Tick;
use crate::trace::TraceKind;

mod drive;
mod events;
mod feasible;
mod hot;
mod invariants;
mod metrics;
mod prefetch;
mod residual;
mod stamps;
mod state;
pub(crate) mod stepping;
mod view;

use drive::{Decider, Drive, Return};
pub use feasible::{next_step, RECHECK};
use hot::{Act, Hot};
pub use residual::{Residual, ResidualAt, ResidualWp};
use state::{Event, MachinePhase, MachineState, Recording, RobotPhase, RobotState, SourceState, Wp, NO_RNG};
pub use stepping::{Action, ActionError, DecisionPoint, EndReason, SimConfig, Status, Step};
pub use view::{Candidate, CellWp, Waiting};

/// One simulation of a scenario.
///
/// A clone is the same simulation at the same instant, to be run on apart (a lookahead policy
/// simulates the rest of the episode on one); it records no trace, even after a reset.
#[derive(Clone, Debug)]
pub struct Sim {
    sc: Arc<Scenario>,
    hot: Hot,
    reward_spec: RewardSpec,
    /// `reward_spec.per_second` is not 0: time passing pays (read at every instant).
    pays_time: bool,
    /// The cell's records outgrow the L2 cache: each instant prefetches the next events'
    /// records, each decision point what starting a move reads (`prefetch`).
    prefetch: bool,
    seed: u64,
    n_types: usize,

    now: Tick,
    queue: EventQueue<Event>,
    /// Buffer contents per station with each workpiece's type, in arrival order: FIFO per type
    /// is this order filtered by type. One small list per buffer keeps a large cell compact.
    items: Vec<Vec<(u32, WpType)>>,
    machines: Vec<MachineState>,
    sources: Vec<SourceState>,
    /// The stream of each machine with a random processing time, and its name (built once, so
    /// that `reset` does not allocate).
    rngs: Vec<ChaCha8Rng>,
    /// The next draws of each of `rngs`: the one line a sample reads.
    draws: Vec<rng::Draws>,
    rng_names: Vec<String>,
    wps: Vec<Wp>,
    free_wps: Vec<u32>,
    robots: Vec<RobotState>,
    completed: Vec<u64>,
    /// Types whose target is not complete yet (the episode ends when it reaches 0).
    types_short: usize,
    flow_sum: Vec<u128>,

    dirty: Vec<bool>,
    dirty_list: Vec<RobotId>,
    round: Vec<RobotId>,
    round_pos: usize,
    /// Robots to ask again at this instant: a reservation at a buffer exposed its next workpiece.
    exposed: Vec<RobotId>,
    /// Whether a robot of the current pass has started a move: until one has, every robot that
    /// `start_round` (or `keep_feasible`, for an exposure's pass) kept in it is still idle with
    /// the feasible moves it found.
    moved_in_pass: bool,
    current: Option<DecisionPoint>,
    /// Every robot's action list (see `RobotHot::acts`), with what was last found feasible.
    acts: Vec<Act>,
    /// Feasibility of every action (`acts` order), valid where the action is not stale; the
    /// deciding robot's run of it is the mask.
    feasible: Vec<bool>,
    /// Actions whose `from` or `to` changed since they were last checked (apart from `acts`:
    /// an event marks a few actions of a robot, which share one line here).
    stale: Vec<bool>,

    decisions: u64,
    events: u64,
    reward_acc: f64,
    return_acc: f64,
    outcome: Option<EndReason>,
    makespan: Tick,
    trace: Recording,
    /// Where the cell's workpieces last changed (`Sim::workpiece_stamps`).
    stamps: stamps::Stamps,
}

impl Sim {
    /// A simulation of `scenario`; call [`Sim::reset`] to start an episode.
    pub fn new(scenario: Arc<Scenario>, config: SimConfig) -> Sim {
        let n_st = scenario.cell.station_count();
        let n_types = scenario.types.len();
        let n_robots = scenario.robots.len();
        let reward_spec = config.reward.unwrap_or_else(|| scenario.reward.clone());
        let (hot, acts) = Hot::new(&scenario);
        let mut rng_names = Vec::new();
        let rng_of: Vec<u32> = scenario
            .cell
            .station_ids()
            .map(|id| {
                let st = scenario.station(id);
                let random = st.kind == StationKind::Machine
                    && scenario
                        .type_ids()
                        .any(|t| scenario.process_time(id, t).is_some_and(|d| d.is_random()));
                if !random {
                    return NO_RNG;
                }
                rng_names.push(format!("process/{}", st.name));
                (rng_names.len() - 1) as u32
            })
            .collect();
        let n_acts = acts.len();
        Sim {
            hot,
            pays_time: reward_spec.per_second != 0.0,
            prefetch: Sim::worth_prefetching(n_st, n_acts, n_robots),
            reward_spec,
            seed: 0,
            n_types,
            now: 0,
            queue: EventQueue::default(),
            items: vec![Vec::new(); n_st],
            machines: rng_of.into_iter().map(MachineState::new).collect(),
            sources: vec![SourceState::default(); n_types],
            rngs: rng_names.iter().map(|n| rng::stream(0, n)).collect(),
            draws: vec![rng::Draws::default(); rng_names.len()],
            rng_names,
            wps: Vec::new(),
            free_wps: Vec::new(),
            robots: scenario.robots.iter().map(|r| RobotState::new(r.home)).collect(),
            completed: vec![0; n_types],
            types_short: n_types,
            flow_sum: vec![0; n_types],
            dirty: vec![false; n_robots],
            dirty_list: Vec::with_capacity(n_robots),
            round: Vec::with_capacity(n_robots),
            round_pos: 0,
            exposed: Vec::with_capacity(n_robots),
            moved_in_pass: false,
            current: None,
            acts,
            feasible: vec![false; n_acts],
            stale: vec![true; n_acts],
            decisions: 0,
            events: 0,
            reward_acc: 0.0,
            return_acc: 0.0,
            outcome: None,
            makespan: 0,
            trace: Recording { on: config.trace, events: None },
            stamps: stamps::Stamps::new(n_st),
            sc: scenario,
        }
    }

    /// Starts a new episode seeded with `seed` and runs to the first decision point.
    pub fn reset(&mut self, seed: u64) -> Step {
        self.restart(seed);
        self.advance(&mut Return)
    }

    /// Runs an episode seeded with `seed` to its end under `ctl`, each decision taken inside the
    /// event loop: what [`crate::policy::run`] does between `begin` and `end`. The same loop as
    /// [`Sim::reset`] and [`Sim::step`], without a return to the caller per decision.
    pub(crate) fn drive(&mut self, seed: u64, ctl: &mut dyn Controller) -> Result<EndReason, ActionError> {
        self.restart(seed);
        self.advance(&mut Drive(ctl))
    }

    /// The state at the start of an episode seeded with `seed`, before its first instant.
    fn restart(&mut self, seed: u64) {
        let sc = Arc::clone(&self.sc);
        self.seed = seed;
        self.now = 0;
        self.queue.clear();
        for f in &mut self.hot.st {
            (f.occ, f.reserved) = (0, 0);
        }
        for q in &mut self.items {
            q.clear();
        }
        for m in &mut self.machines {
            *m = MachineState::new(m.rng);
        }
        for (rng, name) in self.rngs.iter_mut().zip(&self.rng_names) {
            *rng = rng::stream(seed, name);
        }
        self.draws.fill(rng::Draws::default());
        self.sources.fill(SourceState::default());
        self.wps.clear();
        self.free_wps.clear();
        for (r, def) in self.robots.iter_mut().zip(&sc.robots) {
            *r = RobotState::new(def.home);
        }
        self.completed.fill(0);
        self.types_short = self.n_types;
        self.flow_sum.fill(0);
        self.dirty.fill(false);
        self.dirty_list.clear();
        self.feasible.fill(false);
        self.stale.fill(true);
        self.round.clear();
        self.round_pos = 0;
        self.exposed.clear();
        self.moved_in_pass = false;
        self.current = None;
        self.decisions = 0;
        self.events = 0;
        self.reward_acc = 0.0;
        self.return_acc = 0.0;
        self.outcome = None;
        self.makespan = 0;
        self.stamps.renew_all();
        let t = &mut self.trace;
        t.events = if t.on { Some(t.events.take().unwrap_or_default()) } else { None };
        if let Some(t) = &mut t.events {
            t.clear();
        }
        for ty in sc.type_ids() {
            self.queue.push(0, Event::Release(ty));
        }
        for r in sc.robot_ids() {
            self.mark_dirty(r);
        }
    }

    /// Applies the pending decision and runs to the next decision point or the episode end.
    pub fn step(&mut self, action: Action) -> Result<Step, ActionError> {
        let dp = match (self.current, self.outcome) {
            (_, Some(_)) => return Err(ActionError::EpisodeOver),
            (None, None) => return Err(ActionError::NotStarted),
            (Some(dp), None) => dp,
        };
        self.take(dp, action)?;
        Ok(self.advance(&mut Return))
    }

    /// Applies `action` at the pending decision `dp`, or refuses it with the state unchanged.
    #[inline(always)]
    fn take(&mut self, dp: DecisionPoint, action: Action) -> Result<(), ActionError> {
        let r = dp.robot;
        match action {
            Action::Wait => {
                if !dp.wait_allowed {
                    return Err(ActionError::WaitNotAllowed { robot: self.robot_name(r) });
                }
                self.record(TraceKind::Decide { robot: r, action: None });
                // Asked again after the next event.
                self.mark_dirty(r);
            }
            Action::Move(i) => {
                let len = self.hot.range(r).len();
                if i >= len {
                    return Err(ActionError::OutOfRange { robot: self.robot_name(r), index: i, len });
                }
                if !self.feasible[self.hot.range(r).start + i] {
                    return Err(ActionError::Infeasible { robot: self.robot_name(r), index: i });
                }
                self.moved_in_pass = true;
                self.start_move(r, self.hot.range(r).start + i);
            }
        }
        self.decisions += 1;
        self.current = None;
        self.round_pos += 1;
        Ok(())
    }

    /// Robot `r`'s name, for an error.
    fn robot_name(&self, r: RobotId) -> String {
        self.sc.robot(r).name.clone()
    }

    /// The event loop: finish the current decision round, then process instants until a robot
    /// must decide or the episode ends; at a decision point, `d` returns it to the caller or
    /// takes the decision and goes on. There are four copies of the loop, one per `Decider` with
    /// and without the prefetch (`run_loop`): what it calls once per event or decision is
    /// `#[inline(always)]` (the handlers, `start_move`, the marking), since the compiler would
    /// otherwise make a call of a large function that has several callers.
    fn advance<D: Decider>(&mut self, d: &mut D) -> D::Out {
        // A cell that does not prefetch runs a copy of the loop without it.
        if self.prefetch {
            self.run_loop::<D, true>(d)
        } else {
            self.run_loop::<D, false>(d)
        }
    }

    /// [`Sim::advance`]'s loop, prefetching where `PREFETCH` (`Sim::prefetch`).
    #[inline(always)]
    fn run_loop<D: Decider, const PREFETCH: bool>(&mut self, d: &mut D) -> D::Out {
        // The scenario is read through `self.sc` field by field (no reference count per step).
        let limits = self.sc.limits;
        loop {
            while self.round_pos < self.round.len() {
                let r = self.round[self.round_pos];
                // Until a robot of the pass moves, its robots are as the pass's start found them.
                if !self.moved_in_pass || (self.robots[r.index()].task().is_none() && self.refresh(r)) {
                    if self.decisions >= limits.decisions {
                        return self.finish(d, EndReason::DecisionLimit);
                    }
                    let mut wait_allowed = !self.queue.is_empty();
                    for j in self.round_pos + 1..self.round.len() {
                        if wait_allowed {
                            break;
                        }
                        let o = self.round[j];
                        wait_allowed = !self.moved_in_pass
                            || (self.robots[o.index()].task().is_none() && self.refresh(o));
                    }
                    if PREFETCH {
                        self.prefetch_decision(r);
                    }
                    let dp = DecisionPoint { time: self.now, robot: r, wait_allowed };
                    self.current = Some(dp);
                    match d.decide(self, dp) {
                        ControlFlow::Break(out) => return out,
                        ControlFlow::Continue(()) => continue,
                    }
                }
                self.round_pos += 1;
            }
            // Robots that a decision of this round gave a feasible move (a reservation's
            // exposure) are asked now, in a pass of their own, not after some later event;
            // robots that waited are asked after the next event.
            if !self.exposed.is_empty() {
                self.exposure_pass();
                continue;
            }
            let (t, mut ev) = match self.queue.pop_until(limits.time) {
                Next::Event(t, ev) => (t, ev),
                Next::Later => {
                    self.accrue_time(limits.time);
                    return self.finish(d, EndReason::TimeLimit);
                }
                Next::Empty => return self.finish(d, EndReason::Deadlock),
            };
            self.accrue_time(t);
            if PREFETCH {
                self.prefetch_events();
            }
            // The instant's events: the first is the one taken above; after each, one look at the
            // next, which takes it when it is at `t`.
            loop {
                self.events += 1;
                self.apply(ev);
                match self.queue.pop_at(t) {
                    Some(next) => ev = next,
                    None => break,
                }
            }
            if self.types_short == 0 {
                return self.finish(d, EndReason::TargetReached);
            }
            self.start_round();
        }
    }

    /// Starts the pass of the robots that this round's reservations exposed a workpiece to, in
    /// index order, those of them idle with a feasible move (and not waiting for the next
    /// event). Out of line: it is rare, and its tables would load at every entry to the loop.
    #[inline(never)]
    fn exposure_pass(&mut self) {
        // Copied, not swapped: each list keeps its own buffer, so that an episode run again
        // finds each as large as it grew the first time (no allocation).
        self.round.clear();
        self.round.extend_from_slice(&self.exposed);
        self.exposed.clear();
        self.round.sort_unstable();
        self.round.dedup();
        self.keep_feasible();
        self.round_pos = 0;
    }

    /// The instant's round (CELL-MODEL.md §4: who is asked is decided once the instant's events
    /// are applied): its dirty robots, no longer dirty, that have a feasible move, in index
    /// order. Which robots an event marked is bookkeeping: it must not change who is asked
    /// when.
    #[inline(always)]
    fn start_round(&mut self) {
        self.round.clear();
        for j in 0..self.dirty_list.len() {
            let r = self.dirty_list[j];
            self.dirty[r.index()] = false;
            // Only idle robots are dirtied (checked where `RECHECK` is on).
            assert!(!RECHECK || self.robots[r.index()].task().is_none(), "busy robot {r:?} dirty");
            if self.refresh(r) {
                self.round.push(r);
            }
        }
        self.dirty_list.clear();
        self.round.sort_unstable();
        self.round_pos = 0;
        self.moved_in_pass = false;
    }

    /// Keeps in the round only its idle robots with a feasible move that are not dirty (at the
    /// start of a pass that a reservation's exposure adds, CELL-MODEL.md §9; a dirty robot, one
    /// that waited, is asked after the next event), so that a robot whose move an earlier
    /// decision of the pass exposes is asked in the exposure's pass, in index order with the
    /// other robots it concerns, and not at its own turn in this one. One loop tests all three.
    #[inline(always)]
    fn keep_feasible(&mut self) {
        let mut kept = 0;
        for j in 0..self.round.len() {
            let r = self.round[j];
            if !self.dirty[r.index()] && self.robots[r.index()].task().is_none() && self.refresh(r) {
                self.round[kept] = r;
                kept += 1;
            }
        }
        self.round.truncate(kept);
        self.moved_in_pass = false;
    }

    fn finish<D: Decider>(&mut self, d: &mut D, reason: EndReason) -> D::Out {
        match reason {
            EndReason::TargetReached => self.pay(self.reward_spec.on_target),
            EndReason::Deadlock => self.pay(self.reward_spec.on_deadlock),
            _ => {}
        }
        self.outcome = Some(reason);
        self.makespan = self.now;
        self.current = None;
        let now = self.now;
        for m in &mut self.machines {
            m.totals.add(m.phase, now - m.since);
            m.since = now;
        }
        for r in &mut self.robots {
            r.totals.add(r.phase, now - r.since);
            r.since = now;
        }
        self.record(TraceKind::EpisodeEnd { reason, makespan: now });
        d.done(self, reason)
    }
}
