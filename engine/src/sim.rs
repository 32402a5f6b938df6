//! The simulation: state, events, feasibility, decision points, and the stepping API.
//!
//! One code path serves both faces: [`Sim::reset`] and [`Sim::step`] advance the event loop to
//! the next decision point, and [`crate::policy::run`] drives them with a `Controller`.
//!
//! Feasibility is maintained incrementally: an event marks the robots that serve a link at the
//! stations it touched as *dirty*, and only dirty robots are checked at the next decision round,
//! so a decision never scans the whole cell.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::cell::{Move, RobotId, StationId, StationKind, WpType};
use crate::metrics::{EpisodeMetrics, MachineMetrics, RobotMetrics, TypeMetrics};
use crate::queue::EventQueue;
use crate::reward::RewardSpec;
use crate::rng::{self, Dist};
use crate::scenario::Scenario;
use crate::time::Tick;
use crate::trace::{TraceEvent, TraceKind, WpRef};

mod invariants;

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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Event {
    Release(WpType),
    Pick(RobotId),
    Place(RobotId),
    ProcessEnd(StationId),
}

/// A workpiece in the cell (sources hold theirs as counts until a robot reserves one); 32
/// bytes, two to a cache line. Its release time follows from `ty` and `k`
/// ([`Sim::release_time`]).
#[derive(Clone, Copy, Debug)]
#[repr(align(32))]
struct Wp {
    ty: WpType,
    k: u64,
    /// Index of the next route step.
    step: u32,
    /// Since when it has been waiting where it is (FIFO order).
    ready: Tick,
    /// The station it was last moved from (`NOWHERE` until its first place): with `ready`, how
    /// it got where it is.
    came_from: u32,
    reserved: bool,
}

const _: () = assert!(std::mem::size_of::<Wp>() == 32);

/// `Wp::came_from` for a workpiece not yet placed anywhere.
const NOWHERE: u32 = u32::MAX;

impl Wp {
    /// The station it was last moved from, if it has been placed.
    #[inline]
    fn came_from(&self) -> Option<StationId> {
        (self.came_from != NOWHERE).then_some(StationId(self.came_from))
    }
}

#[derive(Clone, Copy, Debug)]
struct Task {
    wp: u32,
    /// The move, as an index into `Hot::acts`.
    act: u32,
    start: Tick,
    end: Tick,
    picked: bool,
}

/// A station's contents and reservations against its capacity (`u32::MAX` for sources and
/// sinks).
#[derive(Clone, Copy, Debug)]
struct Fill {
    occ: u32,
    reserved: u32,
    cap: u32,
}

/// What a feasible move would take: the workpiece's slot (`None` for one still counted at its
/// source), its route step and since when it has waited.
type Found = (Option<u32>, u32, Tick);

/// `Act::slot` for a workpiece still counted at its source.
const SLOT_SOURCE: u32 = u32::MAX;

/// `Act::step` when the machine `to` is in no step of the route: never feasible.
const STEP_NEVER: u32 = u32::MAX;
/// `Act::step` when the machine `to` is in several steps of the route: ask the scenario.
const STEP_SEVERAL: u32 = u32::MAX - 1;

/// One entry of a robot's action list: what the feasibility check reads, and the workpiece it
/// last found, in one 32-byte record (two to a cache line), so that re-checking a robot's
/// moves reads one short run of memory.
#[derive(Clone, Copy, Debug)]
#[repr(align(32))]
struct Act {
    mv: Move,
    from: StationId,
    to: StationId,
    /// For a machine `to`: the one route step of `mv.ty` it is in, or `STEP_NEVER` or
    /// `STEP_SEVERAL`.
    step: u32,
    /// `from` is a source. Such a move is checked afresh each time (an O(1) check): a source
    /// feeds every line of a large cell, so invalidating all its moves on each take would cost
    /// as much as the cell is wide.
    from_source: bool,
    /// Where the move is feasible (`Sim::feasible`), the workpiece it would take, as
    /// [`Sim::available`] says (`SLOT_SOURCE` for one not yet created); its step and ready
    /// time are read from it when needed ([`Sim::found`]).
    slot: u32,
}

const _: () = assert!(std::mem::size_of::<Act>() == 32);

impl Act {
    /// The workpiece slot its last check found; `None` for one still counted at the source.
    #[inline]
    fn slot(&self) -> Option<u32> {
        (self.slot != SLOT_SOURCE).then_some(self.slot)
    }
}

/// A station's runs of `Hot::st_robots` and `Hot::st_acts`.
#[derive(Clone, Copy, Debug)]
struct StRanges {
    robots: u32,
    robots_end: u32,
    acts: u32,
    acts_end: u32,
}

/// The scenario's data that the event loop reads on every event and decision, flattened into
/// a few small arrays. The petgraph nodes and edges hold names and lists and lie scattered;
/// in a cell of thousands of stations each touch of one is a cache miss.
#[derive(Clone, Debug)]
struct Hot {
    kind: Vec<StationKind>,
    pos: Vec<(f64, f64)>,
    /// Where each robot's actions lie in `Sim::acts`: robot `r`'s are `act_at[r]..act_at[r + 1]`.
    act_at: Vec<u32>,
    /// Loaded travel ticks of each action's robot along its link (`Sim::acts` order; read when
    /// a move starts).
    loaded: Vec<Tick>,
    /// Where station `s`'s robots and actions lie in `st_robots` and `st_acts` (both ranges in
    /// one record: an event reads them together).
    st_at: Vec<StRanges>,
    /// The robots serving a link at each station, ascending.
    st_robots: Vec<RobotId>,
    /// The actions from or to each station.
    st_acts: Vec<u32>,
    speed: Vec<f64>,
    pick: Vec<Tick>,
    place: Vec<Tick>,
}

impl Hot {
    /// The flat data, and every robot's action list, concatenated in robot order.
    fn new(sc: &Scenario) -> (Hot, Vec<Act>) {
        let stations = || sc.cell.station_ids().map(|s| sc.station(s));
        let mut acts = Vec::new();
        let mut loaded = Vec::new();
        let mut act_at = vec![0];
        for r in sc.robot_ids() {
            for &mv in &sc.robot(r).actions {
                let link = sc.link(mv.link);
                let steps: Vec<usize> = (0..sc.wp_type(mv.ty).route.len())
                    .filter(|&j| sc.is_route_step(link.to, mv.ty, j))
                    .collect();
                let step = match steps.as_slice() {
                    [] => STEP_NEVER,
                    [j] => *j as u32,
                    _ => STEP_SEVERAL,
                };
                acts.push(Act {
                    mv,
                    from: link.from,
                    to: link.to,
                    step,
                    from_source: sc.station(link.from).kind == StationKind::Source,
                    slot: SLOT_SOURCE,
                });
                loaded.push(sc.link_travel(r, mv.link));
            }
            act_at.push(acts.len() as u32);
        }
        let mut by_station = vec![Vec::new(); sc.cell.station_count()];
        for (i, a) in acts.iter().enumerate() {
            by_station[a.from.index()].push(i as u32);
            if a.to != a.from {
                by_station[a.to.index()].push(i as u32);
            }
        }
        let mut st_robots = Vec::new();
        let mut st_acts = Vec::new();
        let mut st_at = Vec::new();
        for (s, v) in sc.cell.station_ids().zip(&by_station) {
            let (robots, acts) = (st_robots.len() as u32, st_acts.len() as u32);
            st_robots.extend_from_slice(sc.robots_at(s));
            st_acts.extend_from_slice(v);
            st_at.push(StRanges {
                robots,
                robots_end: st_robots.len() as u32,
                acts,
                acts_end: st_acts.len() as u32,
            });
        }
        let hot = Hot {
            kind: stations().map(|st| st.kind).collect(),
            pos: stations().map(|st| st.pos).collect(),
            act_at,
            loaded,
            st_at,
            st_robots,
            st_acts,
            speed: sc.robots.iter().map(|r| r.speed).collect(),
            pick: sc.robots.iter().map(|r| r.pick).collect(),
            place: sc.robots.iter().map(|r| r.place).collect(),
        };
        (hot, acts)
    }

    /// Robot `r`'s actions as a range of `acts`.
    #[inline]
    fn range(&self, r: RobotId) -> std::ops::Range<usize> {
        self.act_at[r.index()] as usize..self.act_at[r.index() + 1] as usize
    }

    /// Whether the station limits its contents (a machine or a buffer).
    #[inline]
    fn bounded(&self, s: StationId) -> bool {
        matches!(self.kind[s.index()], StationKind::Machine | StationKind::Buffer)
    }

    #[inline]
    fn acts_at(&self, s: StationId) -> &[u32] {
        let r = &self.st_at[s.index()];
        &self.st_acts[r.acts as usize..r.acts_end as usize]
    }

    #[inline]
    fn robots_at(&self, s: StationId) -> &[RobotId] {
        let r = &self.st_at[s.index()];
        &self.st_robots[r.robots as usize..r.robots_end as usize]
    }

    /// Empty travel ticks, exactly as [`Scenario::travel`].
    #[inline]
    fn travel(&self, r: RobotId, a: StationId, b: StationId) -> Tick {
        if a == b {
            return 0;
        }
        crate::scenario::travel_ticks(self.pos[a.index()], self.pos[b.index()], self.speed[r.index()])
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RobotPhase {
    Loaded,
    Empty,
    Idle,
}

/// A robot's state, its task flattened in (an `Option<Task>` would keep its padding), so that
/// it fits one cache line.
#[derive(Clone, Debug)]
#[repr(align(64))]
struct RobotState {
    pos: StationId,
    phase: RobotPhase,
    busy: bool,
    /// The task's fields, meaningful while `busy`.
    picked: bool,
    wp: u32,
    act: u32,
    start: Tick,
    end: Tick,
    since: Tick,
    totals: [Tick; 3],
}

const _: () = assert!(std::mem::size_of::<RobotState>() == 64);

impl RobotState {
    fn new(home: StationId) -> RobotState {
        RobotState {
            pos: home,
            phase: RobotPhase::Idle,
            busy: false,
            picked: false,
            wp: 0,
            act: 0,
            start: 0,
            end: 0,
            since: 0,
            totals: [0; 3],
        }
    }

    #[inline]
    fn task(&self) -> Option<Task> {
        self.busy.then_some(Task {
            wp: self.wp,
            act: self.act,
            start: self.start,
            end: self.end,
            picked: self.picked,
        })
    }

    #[inline]
    fn set_task(&mut self, task: Option<Task>) {
        self.busy = task.is_some();
        if let Some(t) = task {
            (self.wp, self.act, self.start, self.end, self.picked) = (t.wp, t.act, t.start, t.end, t.picked);
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum MachinePhase {
    Starved,
    Busy,
    Blocked,
}

/// 64 bytes, aligned to a cache line: one line per machine.
#[derive(Clone, Debug)]
#[repr(align(64))]
struct MachineState {
    wp: Option<u32>,
    started: Tick,
    until: Tick,
    phase: MachinePhase,
    since: Tick,
    totals: [Tick; 3],
    /// The machine's random stream in `Sim::rngs` (`NO_RNG` when its times are fixed): read
    /// with the state it is read with, and the streams packed, in a large cell.
    rng: u32,
}

const _: () = assert!(std::mem::size_of::<MachineState>() == 64);

/// `MachineState::rng` of a station without a random stream.
const NO_RNG: u32 = u32::MAX;

impl MachineState {
    fn new(rng: u32) -> MachineState {
        MachineState {
            wp: None,
            started: 0,
            until: 0,
            phase: MachinePhase::Starved,
            since: 0,
            totals: [0; 3],
            rng,
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct SourceState {
    released: u64,
    reserved: u64,
}

/// A feasible move, as a policy sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Candidate {
    pub action: usize,
    pub mv: Move,
    pub from: StationId,
    pub to: StationId,
    /// Since when the workpiece has waited at `from`.
    pub ready: Tick,
    /// The workpiece's next route step before the move.
    pub step: u32,
    /// The station the workpiece was last moved from to reach `from` (a buffer it was passed
    /// on from, a machine, a source); `None` for one still at its source.
    pub came_from: Option<StationId>,
}

/// A workpiece in the cell as the deadlock check sees it: where it is or is going, and the
/// route step it will need next once there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellWp {
    pub ty: WpType,
    pub at: StationId,
    pub next_step: u32,
    /// When it arrived, or will arrive, at `at`: a buffer's FIFO order.
    pub since: Tick,
}

/// Whether `Sim` re-checks its incremental feasibility against a full check at every decision
/// (and panics on a difference): in debug builds and with the `recheck` feature, which the
/// test suite turns on so that `cargo test --release` keeps the check.
pub const RECHECK: bool = cfg!(any(debug_assertions, feature = "recheck"));

/// One simulation of a scenario.
///
/// A clone is the same simulation at the same instant, to be run on apart (a lookahead policy
/// simulates the rest of the episode on one); it records no trace, even after a reset.
#[derive(Clone, Debug)]
pub struct Sim {
    sc: Arc<Scenario>,
    hot: Hot,
    reward_spec: RewardSpec,
    seed: u64,
    n_types: usize,

    now: Tick,
    queue: EventQueue<Event>,
    /// Per station: contents, reserved incoming capacity and capacity, side by side for the
    /// capacity check.
    fill: Vec<Fill>,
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
    current: Option<DecisionPoint>,
    /// Every robot's action list (see `Hot::act_at`), with what was last found feasible.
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
}

/// Whether a `Sim` records its trace, and what it recorded. A clone records nothing.
#[derive(Debug, Default)]
struct Recording {
    on: bool,
    events: Option<Vec<TraceEvent>>,
}

impl Clone for Recording {
    fn clone(&self) -> Recording {
        Recording::default()
    }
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
            reward_spec,
            seed: 0,
            n_types,
            now: 0,
            queue: EventQueue::default(),
            fill: scenario
                .cell
                .stations()
                .map(|st| Fill {
                    occ: 0,
                    reserved: 0,
                    cap: if st.is_bounded() { st.capacity } else { u32::MAX },
                })
                .collect(),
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
            sc: scenario,
        }
    }

    /// Starts a new episode seeded with `seed` and runs to the first decision point.
    pub fn reset(&mut self, seed: u64) -> Step {
        let sc = Arc::clone(&self.sc);
        self.seed = seed;
        self.now = 0;
        self.queue.clear();
        for f in &mut self.fill {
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
        self.current = None;
        self.decisions = 0;
        self.events = 0;
        self.reward_acc = 0.0;
        self.return_acc = 0.0;
        self.outcome = None;
        self.makespan = 0;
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
        self.advance(&sc)
    }

    /// Applies the pending decision and runs to the next decision point or the episode end.
    pub fn step(&mut self, action: Action) -> Result<Step, ActionError> {
        let dp = match (self.current, self.outcome) {
            (_, Some(_)) => return Err(ActionError::EpisodeOver),
            (None, None) => return Err(ActionError::NotStarted),
            (Some(dp), None) => dp,
        };
        let r = dp.robot;
        // One reference count for the whole step instead of one per event.
        let sc = Arc::clone(&self.sc);
        let robot_name = || sc.robot(r).name.clone();
        match action {
            Action::Wait => {
                if !dp.wait_allowed {
                    return Err(ActionError::WaitNotAllowed { robot: robot_name() });
                }
                self.record(TraceKind::Decide { robot: r, action: None });
                // Asked again after the next event.
                self.mark_dirty(r);
            }
            Action::Move(i) => {
                let len = self.hot.range(r).len();
                if i >= len {
                    return Err(ActionError::OutOfRange { robot: robot_name(), index: i, len });
                }
                if !self.feasible[self.hot.range(r).start + i] {
                    return Err(ActionError::Infeasible { robot: robot_name(), index: i });
                }
                self.start_move(r, self.hot.range(r).start + i);
            }
        }
        self.decisions += 1;
        self.current = None;
        self.round_pos += 1;
        Ok(self.advance(&sc))
    }

    fn take_reward(&mut self) -> f64 {
        std::mem::take(&mut self.reward_acc)
    }

    fn pay(&mut self, r: f64) {
        self.reward_acc += r;
        self.return_acc += r;
    }

    fn record(&mut self, kind: TraceKind) {
        if let Some(t) = &mut self.trace.events {
            t.push(TraceEvent { t: self.now, kind });
        }
    }

    #[inline]
    fn mark_dirty(&mut self, r: RobotId) {
        if !self.dirty[r.index()] {
            self.dirty[r.index()] = true;
            self.dirty_list.push(r);
        }
    }

    #[inline]
    fn mark_station(&mut self, s: StationId) {
        // Field by field, so that the scenario and the dirty set borrow apart.
        let (dirty, list) = (&mut self.dirty, &mut self.dirty_list);
        for &r in self.hot.robots_at(s) {
            if !dirty[r.index()] {
                dirty[r.index()] = true;
                list.push(r);
            }
        }
    }

    /// The event loop: finish the current decision round, then process instants until a robot
    /// must decide or the episode ends.
    fn advance(&mut self, sc: &Scenario) -> Step {
        loop {
            while self.round_pos < self.round.len() {
                let r = self.round[self.round_pos];
                if self.robots[r.index()].task().is_none() && self.refresh(r) {
                    if self.decisions >= sc.limits.decisions {
                        return self.finish(EndReason::DecisionLimit);
                    }
                    let mut wait_allowed = !self.queue.is_empty();
                    for j in self.round_pos + 1..self.round.len() {
                        if wait_allowed {
                            break;
                        }
                        let o = self.round[j];
                        wait_allowed = self.robots[o.index()].task().is_none() && self.refresh(o);
                    }
                    let dp = DecisionPoint { time: self.now, robot: r, wait_allowed };
                    self.current = Some(dp);
                    return Step { status: Status::Decide(dp), reward: self.take_reward() };
                }
                self.round_pos += 1;
            }
            // Robots that a decision of this round gave a feasible move are asked now, not
            // after some later event; robots that waited are asked after the next event.
            if !self.exposed.is_empty() {
                std::mem::swap(&mut self.round, &mut self.exposed);
                self.exposed.clear();
                self.round.sort_unstable();
                self.round.dedup();
                let (dirty, robots) = (&self.dirty, &self.robots);
                self.round.retain(|&o| !dirty[o.index()] && robots[o.index()].task().is_none());
                self.round_pos = 0;
                continue;
            }
            let Some(t) = self.queue.peek_time() else {
                return self.finish(EndReason::Deadlock);
            };
            if t > sc.limits.time {
                self.accrue_time(sc.limits.time);
                return self.finish(EndReason::TimeLimit);
            }
            self.accrue_time(t);
            while let Some(ev) = self.queue.pop_at(t) {
                self.events += 1;
                self.apply(sc, ev);
            }
            if self.types_short == 0 {
                return self.finish(EndReason::TargetReached);
            }
            std::mem::swap(&mut self.round, &mut self.dirty_list);
            self.dirty_list.clear();
            self.round.sort_unstable();
            for &r in &self.round {
                self.dirty[r.index()] = false;
            }
            self.round_pos = 0;
        }
    }

    fn accrue_time(&mut self, t: Tick) {
        if self.reward_spec.per_second != 0.0 && t > self.now {
            self.pay(self.reward_spec.per_second * (t - self.now) as f64 / 1000.0);
        }
        self.now = t;
    }

    fn finish(&mut self, reason: EndReason) -> Step {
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
            m.totals[m.phase as usize] += now - m.since;
            m.since = now;
        }
        for r in &mut self.robots {
            r.totals[r.phase as usize] += now - r.since;
            r.since = now;
        }
        self.record(TraceKind::EpisodeEnd { reason, makespan: now });
        Step { status: Status::Done(reason), reward: self.take_reward() }
    }

    fn wp_ref(&self, w: u32) -> WpRef {
        let wp = &self.wps[w as usize];
        WpRef { ty: wp.ty, k: wp.k }
    }

    fn set_machine_phase(&mut self, s: StationId, phase: MachinePhase) {
        let now = self.now;
        let m = &mut self.machines[s.index()];
        m.totals[m.phase as usize] += now - m.since;
        m.phase = phase;
        m.since = now;
    }

    fn set_robot_phase(&mut self, r: RobotId, phase: RobotPhase) {
        let now = self.now;
        let st = &mut self.robots[r.index()];
        st.totals[st.phase as usize] += now - st.since;
        st.phase = phase;
        st.since = now;
    }

    fn apply(&mut self, sc: &Scenario, ev: Event) {
        match ev {
            Event::Release(ty) => {
                let def = sc.wp_type(ty);
                let src = &mut self.sources[ty.index()];
                let first = src.released;
                src.released = match def.interval {
                    Some(_) => first + 1,
                    None => def.quantity,
                };
                let last = src.released;
                if let (Some(dt), true) = (def.interval, last < def.quantity) {
                    self.queue.push(self.now.saturating_add(dt), Event::Release(ty));
                }
                if self.trace.events.is_some() {
                    for k in first..last {
                        self.record(TraceKind::Release { wp: WpRef { ty, k }, station: def.source });
                    }
                }
                self.touch(def.source);
                self.mark_station(def.source);
            }
            Event::Pick(r) => {
                let st = &mut self.robots[r.index()];
                let Some(task) = st.task() else {
                    return;
                };
                st.picked = true;
                let act = self.acts[task.act as usize];
                let a = act.from;
                match self.hot.kind[a.index()] {
                    StationKind::Machine => {
                        self.machines[a.index()].wp = None;
                        self.fill[a.index()].occ -= 1;
                        self.set_machine_phase(a, MachinePhase::Starved);
                    }
                    StationKind::Buffer => {
                        let q = &mut self.items[a.index()];
                        if let Some(i) = q.iter().position(|&(w, _)| w == task.wp) {
                            q.remove(i);
                        }
                        self.fill[a.index()].occ -= 1;
                    }
                    StationKind::Source | StationKind::Sink => {}
                }
                self.robots[r.index()].pos = a;
                self.set_robot_phase(r, RobotPhase::Loaded);
                // Picked when planned, so placed when planned.
                self.queue.push(task.end, Event::Place(r));
                if self.trace.events.is_some() {
                    // Only when recording: the workpiece is not otherwise read here.
                    self.record(TraceKind::Pick { robot: r, wp: self.wp_ref(task.wp), station: a });
                }
                self.touch(a);
                if self.hot.bounded(a) {
                    self.mark_station(a);
                }
            }
            Event::Place(r) => {
                let st = &mut self.robots[r.index()];
                let Some(task) = st.task() else {
                    return;
                };
                st.set_task(None);
                let (a, b) = (self.acts[task.act as usize].from, self.acts[task.act as usize].to);
                let w = task.wp;
                self.robots[r.index()].pos = b;
                self.set_robot_phase(r, RobotPhase::Idle);
                self.mark_dirty(r);
                let wref = self.wp_ref(w);
                self.record(TraceKind::Place { robot: r, wp: wref, station: b });
                match self.hot.kind[b.index()] {
                    StationKind::Machine => {
                        self.fill[b.index()].reserved -= 1;
                        self.fill[b.index()].occ += 1;
                        let wp = &mut self.wps[w as usize];
                        wp.reserved = false;
                        wp.came_from = a.0;
                        let stream = self.machines[b.index()].rng as usize;
                        let d = match (sc.process_time(b, wp.ty), self.rngs.get_mut(stream)) {
                            (Some(Dist::Fixed(t)), _) => *t,
                            (Some(dist), Some(rng)) => dist.sample(&mut self.draws[stream].with(rng)),
                            _ => 0,
                        };
                        let until = self.now.saturating_add(d);
                        let m = &mut self.machines[b.index()];
                        m.wp = Some(w);
                        m.started = self.now;
                        m.until = until;
                        self.set_machine_phase(b, MachinePhase::Busy);
                        self.queue.push(until, Event::ProcessEnd(b));
                        self.record(TraceKind::ProcessStart { station: b, wp: wref, until });
                        self.pay(self.reward_spec.per_step);
                    }
                    StationKind::Buffer => {
                        self.fill[b.index()].reserved -= 1;
                        self.fill[b.index()].occ += 1;
                        let wp = &mut self.wps[w as usize];
                        wp.reserved = false;
                        wp.ready = self.now;
                        wp.came_from = a.0;
                        let ty = wp.ty;
                        self.items[b.index()].push((w, ty));
                    }
                    StationKind::Sink => {
                        let wp = self.wps[w as usize];
                        self.completed[wp.ty.index()] += 1;
                        if self.completed[wp.ty.index()] == sc.wp_type(wp.ty).quantity {
                            self.types_short -= 1;
                        }
                        self.flow_sum[wp.ty.index()] += u128::from(self.now - self.release_time(wp.ty, wp.k));
                        self.free_wps.push(w);
                        self.record(TraceKind::Complete { wp: wref });
                        self.pay(self.reward_spec.per_part);
                    }
                    StationKind::Source => {}
                }
                self.touch(b);
                if self.hot.kind[b.index()] != StationKind::Sink {
                    self.mark_station(b);
                }
            }
            Event::ProcessEnd(s) => {
                let Some(w) = self.machines[s.index()].wp else {
                    return;
                };
                let wp = &mut self.wps[w as usize];
                wp.step += 1;
                wp.ready = self.now;
                self.set_machine_phase(s, MachinePhase::Blocked);
                self.record(TraceKind::ProcessEnd { station: s, wp: self.wp_ref(w) });
                self.touch(s);
                self.mark_station(s);
            }
        }
    }

    /// When workpiece `k` of type `ty` is released at its source.
    #[inline]
    fn release_time(&self, ty: WpType, k: u64) -> Tick {
        self.sc.wp_type(ty).interval.map_or(0, |dt| dt.saturating_mul(k))
    }

    /// The workpiece a move would take from `a` for type `ty`, as `(slot or None for a source
    /// workpiece not yet created, step, ready)`.
    #[inline]
    fn available(&self, a: StationId, ty: WpType) -> Option<(Option<u32>, u32, Tick)> {
        match self.hot.kind[a.index()] {
            StationKind::Source => {
                let def = self.sc.wp_type(ty);
                let src = &self.sources[ty.index()];
                (def.source == a && src.released > src.reserved)
                    .then(|| (None, 0, self.release_time(ty, src.reserved)))
            }
            StationKind::Machine => {
                let m = &self.machines[a.index()];
                let w = m.wp?;
                let wp = &self.wps[w as usize];
                (wp.ty == ty && m.phase == MachinePhase::Blocked && !wp.reserved).then_some((
                    Some(w),
                    wp.step,
                    wp.ready,
                ))
            }
            StationKind::Buffer => self.items[a.index()]
                .iter()
                .filter(|&&(_, t)| t == ty)
                .map(|&(w, _)| (w, &self.wps[w as usize]))
                .find(|(_, wp)| !wp.reserved)
                .map(|(w, wp)| (Some(w), wp.step, wp.ready)),
            StationKind::Sink => None,
        }
    }

    /// What feasible move `act` would take (as `check_move` found it): the workpiece's slot,
    /// step and ready time.
    #[inline]
    fn found(&self, act: &Act) -> Found {
        let Some(w) = act.slot() else {
            let ty = act.mv.ty;
            return (None, 0, self.release_time(ty, self.sources[ty.index()].reserved));
        };
        let wp = &self.wps[w as usize];
        (Some(w), wp.step, wp.ready)
    }

    /// Whether move `act` is feasible for an idle robot now; returns the workpiece's step and
    /// ready time.
    #[inline]
    fn check_move(&self, act: &Act) -> Option<(Option<u32>, u32, Tick)> {
        let b = act.to.index();
        let f = &self.fill[b];
        if f.occ + f.reserved >= f.cap {
            return None;
        }
        let found = self.available(act.from, act.mv.ty)?;
        let step = found.1;
        let ok = match self.hot.kind[b] {
            StationKind::Machine => match act.step {
                STEP_NEVER => false,
                STEP_SEVERAL => self.sc.is_route_step(act.to, act.mv.ty, step as usize),
                j => j == step,
            },
            StationKind::Buffer => true,
            StationKind::Sink => {
                let def = self.sc.wp_type(act.mv.ty);
                step as usize >= def.route.len() && act.to == def.sink
            }
            StationKind::Source => false,
        };
        ok.then_some(found)
    }

    /// Brings robot `r`'s feasibility up to date, re-checking only its stale actions, and
    /// returns whether any of its moves is feasible.
    fn refresh(&mut self, r: RobotId) -> bool {
        let mut any = false;
        for i in self.hot.range(r) {
            if self.stale[i] {
                let act = &self.acts[i];
                let f = self.check_move(act);
                // Moves from a source never leave the stale set (see `Act::from_source`).
                self.stale[i] = act.from_source;
                if let Some((slot, _, _)) = f {
                    self.acts[i].slot = slot.unwrap_or(SLOT_SOURCE);
                }
                self.feasible[i] = f.is_some();
            }
            any |= self.feasible[i];
        }
        // The full re-check of the incremental feasibility: in debug builds, and in the optimised
        // test build through the `recheck` feature (see `RECHECK`).
        #[cfg(any(debug_assertions, feature = "recheck"))]
        for i in self.hot.range(r) {
            let fresh = self.check_move(&self.acts[i]);
            assert_eq!(self.feasible[i], fresh.is_some(), "stale feasibility of action {i}");
            assert!(fresh.is_none_or(|f| f == self.found(&self.acts[i])), "stale workpiece of action {i}");
        }
        any
    }

    /// Station `s` changed: every action from or to it must be checked again. Moves from a
    /// source are checked every time anyway, and nothing feasible depends on a sink's state
    /// (unbounded, and no link leaves it), so those two are skipped.
    #[inline]
    fn touch(&mut self, s: StationId) {
        if !self.hot.bounded(s) {
            return;
        }
        for &i in self.hot.acts_at(s) {
            self.stale[i as usize] = true;
        }
    }

    fn start_move(&mut self, r: RobotId, act_index: usize) {
        let act = self.acts[act_index];
        let (m, a, b) = (act.mv, act.from, act.to);
        // Feasible (the caller checked), so the slot its check found is current.
        let w = match act.slot() {
            Some(w) => w,
            None => {
                let src = &mut self.sources[m.ty.index()];
                let k = src.reserved;
                src.reserved += 1;
                let ready = self.release_time(m.ty, k);
                let wp = Wp { ty: m.ty, k, step: 0, ready, came_from: NOWHERE, reserved: false };
                match self.free_wps.pop() {
                    Some(w) => {
                        self.wps[w as usize] = wp;
                        w
                    }
                    None => {
                        self.wps.push(wp);
                        (self.wps.len() - 1) as u32
                    }
                }
            }
        };
        self.wps[w as usize].reserved = true;
        // Reserving the oldest workpiece of a type in a buffer exposes the next one, which
        // may need another move: the only way a decision adds a feasible move.
        if self.hot.kind[a.index()] == StationKind::Buffer {
            self.exposed.extend(self.hot.robots_at(a).iter().copied().filter(|&o| o != r));
        }
        if self.hot.bounded(b) {
            self.fill[b.index()].reserved += 1;
        }
        self.touch(a);
        self.touch(b);
        let (pick_at, end) = self.plan(r, act_index);
        self.robots[r.index()].set_task(Some(Task {
            wp: w,
            act: act_index as u32,
            start: self.now,
            end,
            picked: false,
        }));
        self.set_robot_phase(r, RobotPhase::Empty);
        self.queue.push(pick_at, Event::Pick(r));
        let wref = self.wp_ref(w);
        self.record(TraceKind::Decide { robot: r, action: Some(m) });
        self.record(TraceKind::MoveStart { robot: r, wp: wref, from: a, to: b });
    }

    // ---- Read-only views for controllers, observers and tests ----

    pub fn scenario(&self) -> &Arc<Scenario> {
        &self.sc
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Draws the processing times still to come from the streams `process/<machine>` of `seed`
    /// instead of the episode's: a lookahead on a clone must not see the episode's own future
    /// draws. The episode's seed (`Sim::seed`) is unchanged.
    pub fn reseed_processing(&mut self, seed: u64) {
        for (rng, name) in self.rngs.iter_mut().zip(&self.rng_names) {
            *rng = rng::stream(seed, name);
        }
        self.draws.fill(rng::Draws::default());
    }

    pub fn now(&self) -> Tick {
        self.now
    }

    /// The pending decision, if any.
    pub fn decision(&self) -> Option<DecisionPoint> {
        self.current
    }

    /// The feasibility of each action of the deciding robot (its action list's length).
    pub fn mask(&self) -> &[bool] {
        let n = self.current.map_or(0, |dp| self.hot.range(dp.robot).len());
        let start = self.current.map_or(0, |dp| self.hot.range(dp.robot).start);
        &self.feasible[start..start + n]
    }

    /// The feasible moves of the deciding robot, with what a policy needs to rank them.
    pub fn candidates(&self) -> impl Iterator<Item = Candidate> + '_ {
        let range = self.current.map_or(0..0, |dp| self.hot.range(dp.robot));
        let start = range.start;
        self.acts[range].iter().enumerate().filter(move |(i, _)| self.feasible[start + i]).map(|(i, act)| {
            let (w, step, ready) = self.found(act);
            let came_from = w.and_then(|w| self.wps[w as usize].came_from());
            Candidate { action: i, mv: act.mv, from: act.from, to: act.to, ready, step, came_from }
        })
    }

    /// Ticks from now until the deciding robot, making move `c`, would place the workpiece
    /// (empty travel, pick, loaded travel, place); 0 when no decision is pending.
    pub fn duration(&self, c: &Candidate) -> Tick {
        let Some(dp) = self.current else { return 0 };
        let (_, end) = self.plan(dp.robot, self.hot.range(dp.robot).start + c.action);
        end - self.now
    }

    /// When idle robot `r`, starting action `act_index` now, would pick and place: empty
    /// travel and pick, then loaded travel and place.
    #[inline]
    fn plan(&self, r: RobotId, act_index: usize) -> (Tick, Tick) {
        let (from, pos) = (self.acts[act_index].from, self.robots[r.index()].pos);
        let pick_at =
            self.now.saturating_add(self.hot.travel(r, pos, from)).saturating_add(self.hot.pick[r.index()]);
        let end =
            pick_at.saturating_add(self.hot.loaded[act_index]).saturating_add(self.hot.place[r.index()]);
        (pick_at, end)
    }

    /// Every workpiece in the cell (not at its source, not bound for the sink), where it is or
    /// is going, the route step it needs next once there, and since when it is (or from when it
    /// will be) there, which orders a buffer's workpieces of one type (FIFO).
    pub fn cell_workpieces(&self) -> Vec<CellWp> {
        let mut out = Vec::new();
        for m in self.sc.cell.station_ids() {
            let st = &self.machines[m.index()];
            let Some(w) = st.wp else { continue };
            let wp = &self.wps[w as usize];
            if !wp.reserved {
                let next = if st.phase == MachinePhase::Busy { wp.step + 1 } else { wp.step };
                out.push(CellWp { ty: wp.ty, at: m, next_step: next, since: st.started });
            }
        }
        for (i, q) in self.items.iter().enumerate() {
            let s = StationId(i as u32);
            for &(w, _) in q {
                let wp = &self.wps[w as usize];
                if !wp.reserved {
                    out.push(CellWp { ty: wp.ty, at: s, next_step: wp.step, since: wp.ready });
                }
            }
        }
        for r in &self.robots {
            if let Some(t) = r.task() {
                let b = self.acts[t.act as usize].to;
                let wp = &self.wps[t.wp as usize];
                let since = t.end;
                match self.sc.station(b).kind {
                    StationKind::Machine => {
                        out.push(CellWp { ty: wp.ty, at: b, next_step: wp.step + 1, since })
                    }
                    StationKind::Buffer => out.push(CellWp { ty: wp.ty, at: b, next_step: wp.step, since }),
                    _ => {}
                }
            }
        }
        out
    }

    /// Workpieces physically at a station (machines and buffers).
    pub fn occupancy(&self, s: StationId) -> u32 {
        self.fill[s.index()].occ
    }

    /// Capacity reserved by robots on their way to a station.
    pub fn reserved_in(&self, s: StationId) -> u32 {
        self.fill[s.index()].reserved
    }

    /// Completed workpieces per type.
    pub fn completed(&self) -> &[u64] {
        &self.completed
    }

    /// Workpieces of `ty` not yet taken from their source (released or not).
    pub fn left_at_source(&self, ty: WpType) -> u64 {
        self.sc.wp_type(ty).quantity - self.sources[ty.index()].reserved
    }

    /// Workpieces of `ty` released and waiting at their source.
    pub fn waiting_at_source(&self, ty: WpType) -> u64 {
        let s = &self.sources[ty.index()];
        s.released - s.reserved
    }

    /// A machine's content: `(type, finished)`, or `None` when empty.
    pub fn machine_content(&self, s: StationId) -> Option<(WpType, bool)> {
        let m = &self.machines[s.index()];
        m.wp.map(|w| (self.wps[w as usize].ty, m.phase == MachinePhase::Blocked))
    }

    /// Fraction of the current processing left on a machine (0 when not processing).
    pub fn machine_remaining(&self, s: StationId) -> f32 {
        let m = &self.machines[s.index()];
        if m.phase != MachinePhase::Busy || m.until <= m.started {
            return 0.0;
        }
        (m.until.saturating_sub(self.now)) as f32 / (m.until - m.started) as f32
    }

    /// Workpieces of `ty` in a buffer.
    pub fn buffer_count(&self, s: StationId, ty: WpType) -> usize {
        self.items[s.index()].iter().filter(|&&(_, t)| t == ty).count()
    }

    /// A robot's state: `(station it is at or heading to, carried type, remaining fraction of its
    /// task)`; `None` for the last two when idle.
    pub fn robot_state(&self, r: RobotId) -> (StationId, Option<WpType>, Option<f32>) {
        let st = &self.robots[r.index()];
        match st.task() {
            None => (st.pos, None, None),
            Some(t) => {
                let act = &self.acts[t.act as usize];
                let at = if t.picked { act.to } else { act.from };
                let carried = t.picked.then(|| self.wps[t.wp as usize].ty);
                let rem = if t.end > t.start {
                    t.end.saturating_sub(self.now) as f32 / (t.end - t.start) as f32
                } else {
                    0.0
                };
                (at, carried, Some(rem))
            }
        }
    }

    /// Events scheduled and not yet processed.
    pub fn pending(&self) -> usize {
        self.queue.len()
    }

    /// Decisions taken so far.
    pub fn decisions(&self) -> u64 {
        self.decisions
    }

    /// How the episode ended, once it has.
    pub fn outcome(&self) -> Option<EndReason> {
        self.outcome
    }

    /// Extrinsic reward paid so far this episode.
    pub fn extrinsic_return(&self) -> f64 {
        self.return_acc
    }

    /// The recorded trace (empty when recording is off).
    pub fn trace(&self) -> &[TraceEvent] {
        self.trace.events.as_deref().unwrap_or(&[])
    }

    /// The episode's metrics so far (final once the episode is over).
    pub fn metrics(&self) -> EpisodeMetrics {
        let sc = &self.sc;
        let now = self.now;
        EpisodeMetrics {
            outcome: self.outcome.unwrap_or(EndReason::TimeLimit),
            makespan: if self.outcome.is_some() { self.makespan } else { now },
            types: sc
                .types
                .iter()
                .enumerate()
                .map(|(i, t)| TypeMetrics {
                    name: t.name.clone(),
                    target: t.quantity,
                    parts_out: self.completed[i],
                    mean_flow_s: (self.completed[i] > 0)
                        .then(|| self.flow_sum[i] as f64 / self.completed[i] as f64 / 1000.0),
                })
                .collect(),
            machines: sc
                .cell
                .station_ids()
                .filter(|&s| sc.station(s).kind == StationKind::Machine)
                .map(|s| {
                    let m = &self.machines[s.index()];
                    let mut t = m.totals;
                    t[m.phase as usize] += now - m.since;
                    MachineMetrics {
                        name: sc.station(s).name.clone(),
                        starved: t[0],
                        busy: t[1],
                        blocked: t[2],
                    }
                })
                .collect(),
            robots: sc
                .robot_ids()
                .map(|r| {
                    let st = &self.robots[r.index()];
                    let mut t = st.totals;
                    t[st.phase as usize] += now - st.since;
                    RobotMetrics { name: sc.robot(r).name.clone(), loaded: t[0], empty: t[1], idle: t[2] }
                })
                .collect(),
            decisions: self.decisions,
            events: self.events,
            extrinsic_return: self.return_acc,
        }
    }
}
