//! The cell model (CELL-MODEL.md) as nexosim models exchanging events: robots, machines and
//! sources own their timed events on nexosim's scheduler; the `Cell` model holds the state
//! that feasibility reads and runs the decision round after every instant.
//!
//! How the engine's rules map onto nexosim:
//!
//! - **Time.** Tick `t` is simulation time `EPOCH + (t + 1) ms` (nexosim only schedules into
//!   the future, and the first releases are at tick 0). The decision round of an instant is a
//!   self-scheduled event of the `Cell` 1 ns later, so it runs after every event of the
//!   instant.
//! - **Event order.** The engine orders events of one instant by `(time, seq)`, `seq` being the
//!   order in which they were scheduled. nexosim guarantees the order of messages between two
//!   models, not across models, so the `Cell` numbers every event it causes as the engine
//!   would (a pick at the decision, a place at the pick, a process end at the place, the next
//!   release at a release) and applies the notifications of an instant sorted by that number.
//! - **Events** are counted as the engine counts them: one per release, pick, place and
//!   process end that the `Cell` applies.
//! - **Rounds.** The robots a round asks are those idle with a feasible move once the instant's
//!   events are applied, before any decision; a move out of a buffer that exposes the next
//!   workpiece of its type starts another pass over the robots of that buffer, idle, not
//!   waiting, with a feasible move when it starts. The robots the events mark (`mark_station`)
//!   are only where the round looks.
//! - **Processing times** are drawn by each machine from the engine's stream
//!   `process/NAME` of the episode seed, when a workpiece is placed into it.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use nexosim::model::{schedulable, Context, Model};
use nexosim::ports::{event_slot, EventSinkReader, Output, SinkState};
use nexosim::simulation::{Mailbox, SimInit};
use nexosim::time::MonotonicTime;
use nexosim::Message;
use rand_chacha::ChaCha8Rng;
use rmc_engine::rng;
use rmc_engine::sim::CellWp;
use rmc_engine::StationKind;
use serde::{Deserialize, Serialize};

use crate::policy::Policy;
use crate::tables::Tables;

/// Simulation time of tick `t`.
fn at(t: u64) -> MonotonicTime {
    MonotonicTime::EPOCH + Duration::from_millis(t + 1)
}

/// The tick of a simulation time (the decision round's extra nanosecond is dropped).
fn tick(time: MonotonicTime) -> u64 {
    time.duration_since(MonotonicTime::EPOCH).as_millis() as u64 - 1
}

fn shared() -> Arc<Tables> {
    Arc::new(Tables::default())
}

/// An engine event, as the model that owns its timer reports it to the `Cell`.
#[derive(Clone, Copy, Debug, Message, Serialize, Deserialize)]
pub enum Note {
    Release(usize),
    Pick(usize),
    Place(usize),
    ProcessEnd(usize),
    /// A model could not schedule an event (a zero duration: not modelled).
    Unsupported,
}

/// A transfer for a robot: pick at `pick_at`, place at `end` (ticks).
#[derive(Clone, Copy, Debug, Message, Serialize, Deserialize)]
pub struct Order {
    pub pick_at: u64,
    pub end: u64,
}

/// How an episode ended, with its counters.
#[derive(Clone, Debug, Message, Serialize, Deserialize, PartialEq, Eq)]
pub struct End {
    /// `target_reached`, `deadlock`, `time_limit`, `decision_limit`, or `unsupported`.
    pub outcome: String,
    pub makespan: u64,
    pub events: u64,
    pub decisions: u64,
    pub completed: Vec<u64>,
}

/// A transport robot: carries out one transfer at a time, reporting its pick and its place.
#[derive(Serialize, Deserialize)]
pub struct Robot {
    pub notify: Output<Note>,
    r: usize,
}

#[Model]
impl Robot {
    pub fn new(r: usize) -> Self {
        Robot { notify: Output::default(), r }
    }

    pub async fn order(&mut self, o: Order, cx: &Context<Self>) {
        if cx.schedule_event(at(o.pick_at), schedulable!(Self::pick), o.end).is_err() {
            self.notify.send(Note::Unsupported).await;
        }
    }

    #[nexosim(schedulable)]
    async fn pick(&mut self, end: u64, cx: &Context<Self>) {
        if cx.schedule_event(at(end), schedulable!(Self::place), ()).is_err() {
            self.notify.send(Note::Unsupported).await;
        }
        self.notify.send(Note::Pick(self.r)).await;
    }

    #[nexosim(schedulable)]
    async fn place(&mut self) {
        self.notify.send(Note::Place(self.r)).await;
    }
}

/// A machine: processes the workpiece placed into it for a time drawn from its own stream.
#[derive(Serialize, Deserialize)]
pub struct Machine {
    pub notify: Output<Note>,
    m: usize,
    #[serde(skip)]
    rng: Option<ChaCha8Rng>,
    #[serde(skip, default = "shared")]
    t: Arc<Tables>,
}

#[Model]
impl Machine {
    pub fn new(t: Arc<Tables>, m: usize, seed: u64) -> Self {
        let rng = t.random[m].then(|| rng::stream(seed, &format!("process/{}", t.names[m])));
        Machine { notify: Output::default(), m, rng, t }
    }

    /// A workpiece of type `ty` was placed in the machine: process it.
    pub async fn start(&mut self, ty: usize, cx: &Context<Self>) {
        let d = match (&self.t.process[self.m][ty], &mut self.rng) {
            (Some(rng::Dist::Fixed(d)), _) => *d,
            (Some(dist), Some(rng)) => dist.sample(rng),
            _ => 0,
        };
        let until = tick(cx.time()) + d;
        if cx.schedule_event(at(until), schedulable!(Self::end), ()).is_err() {
            self.notify.send(Note::Unsupported).await;
        }
    }

    #[nexosim(schedulable)]
    async fn end(&mut self) {
        self.notify.send(Note::ProcessEnd(self.m)).await;
    }
}

/// A source of one type: its release at tick 0, then one every interval if it has one.
#[derive(Serialize, Deserialize)]
pub struct Source {
    pub notify: Output<Note>,
    ty: usize,
    left: u64,
    interval: Option<u64>,
}

#[Model]
impl Source {
    pub fn new(t: &Tables, ty: usize) -> Self {
        Source { notify: Output::default(), ty, left: t.quantity[ty], interval: t.interval[ty] }
    }

    #[nexosim(init)]
    async fn init(&mut self, cx: &Context<Self>) {
        if cx.schedule_event(at(0), schedulable!(Self::release), ()).is_err() {
            self.notify.send(Note::Unsupported).await;
        }
    }

    #[nexosim(schedulable)]
    async fn release(&mut self, _: (), cx: &Context<Self>) {
        if let Some(iv) = self.interval {
            self.left = self.left.saturating_sub(1);
            if self.left > 0
                && cx.schedule_event(Duration::from_millis(iv), schedulable!(Self::release), ()).is_err()
            {
                self.notify.send(Note::Unsupported).await;
            }
        }
        self.notify.send(Note::Release(self.ty)).await;
    }
}

/// A workpiece once it has left its source.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Wp {
    pub ty: usize,
    pub step: u32,
    /// Since when it has waited where it is.
    pub ready: u64,
    pub reserved: bool,
    /// The station it was last moved from (`None` until it is first placed).
    pub came_from: Option<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    Starved,
    Busy,
    Blocked,
}

/// A machine's state as the `Cell` sees it.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct MachineState {
    pub wp: Option<u32>,
    pub phase: Phase,
    pub started: u64,
}

/// A robot's transfer in progress.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Task {
    pub wp: u32,
    pub act: usize,
    pub end: u64,
}

/// A feasible move of the deciding robot.
#[derive(Clone, Copy, Debug)]
pub struct Candidate {
    pub action: usize,
    /// The workpiece, `None` for one still counted at its source.
    pub wp: Option<u32>,
    pub ready: u64,
    pub step: u32,
    /// The station the workpiece was last moved from to reach the move's `from` (`None` for
    /// one still at its source): a buffer hop back there is a return.
    pub came_from: Option<usize>,
}

/// The cell's state, its decision rounds and its policy.
#[derive(Serialize, Deserialize)]
pub struct Cell {
    /// One order port per robot, one start port per machine (unconnected elsewhere).
    pub orders: Vec<Output<Order>>,
    pub starts: Vec<Output<usize>>,
    pub end: Output<End>,
    #[serde(skip, default = "shared")]
    pub t: Arc<Tables>,
    #[serde(skip)]
    policy: Policy,
    pub now: u64,
    pub wps: Vec<Wp>,
    free_wps: Vec<u32>,
    pub machines: Vec<MachineState>,
    /// Each buffer's workpieces, oldest first.
    pub items: Vec<VecDeque<u32>>,
    pub occ: Vec<u32>,
    pub reserved_in: Vec<u32>,
    pub released: Vec<u64>,
    pub taken: Vec<u64>,
    pub completed: Vec<u64>,
    types_short: usize,
    pub pos: Vec<usize>,
    pub task: Vec<Option<Task>>,
    dirty: Vec<bool>,
    dirty_list: Vec<usize>,
    round_buf: Vec<usize>,
    exposed: Vec<usize>,
    /// The engine's sequence number of each pending event, by its owner.
    seq: u64,
    release_seq: Vec<u64>,
    pick_seq: Vec<u64>,
    place_seq: Vec<u64>,
    end_seq: Vec<u64>,
    pub pending: u64,
    batch: Vec<(u64, Note)>,
    round_scheduled: bool,
    events: u64,
    decisions: u64,
    ended: bool,
    /// Orders and machine starts of the current round, sent when it ends.
    out_orders: Vec<(usize, Order)>,
    out_starts: Vec<(usize, usize)>,
}

#[Model]
impl Cell {
    pub fn new(t: Arc<Tables>, policy: Policy) -> Self {
        let (n, nt, nr) = (t.names.len(), t.type_ids.len(), t.robot_ids.len());
        let mut seq = 0;
        let release_seq = (0..nt)
            .map(|_| {
                seq += 1;
                seq - 1
            })
            .collect();
        Cell {
            orders: (0..nr).map(|_| Output::default()).collect(),
            starts: (0..n).map(|_| Output::default()).collect(),
            end: Output::default(),
            policy,
            now: 0,
            wps: Vec::new(),
            free_wps: Vec::new(),
            machines: vec![MachineState { wp: None, phase: Phase::Starved, started: 0 }; n],
            items: vec![VecDeque::new(); n],
            occ: vec![0; n],
            reserved_in: vec![0; n],
            released: vec![0; nt],
            taken: vec![0; nt],
            completed: vec![0; nt],
            types_short: t.quantity.iter().filter(|&&q| q > 0).count(),
            pos: t.home.clone(),
            task: vec![None; nr],
            dirty: vec![true; nr],
            dirty_list: (0..nr).collect(),
            round_buf: Vec::new(),
            exposed: Vec::new(),
            seq,
            release_seq,
            pick_seq: vec![0; nr],
            place_seq: vec![0; nr],
            end_seq: vec![0; n],
            pending: nt as u64,
            batch: Vec::new(),
            round_scheduled: false,
            events: 0,
            decisions: 0,
            ended: false,
            out_orders: Vec::new(),
            out_starts: Vec::new(),
            t,
        }
    }

    /// An engine event happened: keep it for this instant's round, numbered as the engine
    /// numbers it.
    pub async fn note(&mut self, n: Note, cx: &Context<Self>) {
        if self.ended {
            return;
        }
        let seq = match n {
            Note::Release(ty) => self.release_seq[ty],
            Note::Pick(r) => self.pick_seq[r],
            Note::Place(r) => self.place_seq[r],
            Note::ProcessEnd(m) => self.end_seq[m],
            Note::Unsupported => 0,
        };
        self.batch.push((seq, n));
        if !self.round_scheduled {
            self.round_scheduled = true;
            if cx.schedule_event(Duration::from_nanos(1), schedulable!(Self::round), ()).is_err() {
                self.finish("unsupported").await;
            }
        }
    }

    /// After every event of an instant: apply them in the engine's order, then ask the robots.
    #[nexosim(schedulable)]
    async fn round(&mut self, _: (), cx: &Context<Self>) {
        self.round_scheduled = false;
        let now = tick(cx.time());
        if now > self.t.limit_time {
            self.now = self.t.limit_time;
            return self.finish("time_limit").await;
        }
        self.now = now;
        let mut batch = std::mem::take(&mut self.batch);
        batch.sort_unstable_by_key(|&(seq, _)| seq);
        for &(_, n) in &batch {
            if matches!(n, Note::Unsupported) {
                return self.finish("unsupported").await;
            }
            self.events += 1;
            self.pending -= 1;
            self.apply(n);
        }
        batch.clear();
        self.batch = batch;
        if self.types_short == 0 {
            return self.finish("target_reached").await;
        }
        let mut round = std::mem::take(&mut self.round_buf);
        std::mem::swap(&mut round, &mut self.dirty_list);
        round.sort_unstable();
        for &r in &round {
            self.dirty[r] = false;
        }
        // The round's robots are the idle ones with a feasible move now, after the instant's
        // events and before any decision of the round (CELL-MODEL.md §4): one that a decision
        // of the round gives a move is asked in the pass that the decision's exposure starts,
        // whichever robots the events marked.
        round.retain(|&o| self.task[o].is_none() && self.any_feasible(o));
        let mut pos = 0;
        loop {
            while pos < round.len() {
                let r = round[pos];
                if self.task[r].is_none() && self.any_feasible(r) {
                    if self.decisions >= self.t.limit_decisions {
                        return self.finish("decision_limit").await;
                    }
                    let wait_allowed = self.pending > 0
                        || round[pos + 1..].iter().any(|&o| self.task[o].is_none() && self.any_feasible(o));
                    let mut policy = std::mem::take(&mut self.policy);
                    let choice = policy.decide(self, r, wait_allowed);
                    self.policy = policy;
                    if crate::policy::DECISIONS.load(std::sync::atomic::Ordering::Relaxed) {
                        let choice = choice.map_or("wait".to_string(), |c| format!("move {}", c.action));
                        eprintln!("nexosim {now} robot {r} wait_allowed {wait_allowed}: {choice}");
                    }
                    match choice {
                        Some(c) => self.start_move(r, c),
                        None => self.mark(r),
                    }
                    self.decisions += 1;
                }
                pos += 1;
            }
            if self.exposed.is_empty() {
                break;
            }
            round.clear();
            round.append(&mut self.exposed);
            round.sort_unstable();
            round.dedup();
            // The robots a reservation at a buffer concerned (§9), idle, not waiting for the
            // next event, with a feasible move now, before any decision of this pass.
            round.retain(|&o| !self.dirty[o] && self.task[o].is_none() && self.any_feasible(o));
            pos = 0;
        }
        round.clear();
        self.round_buf = round;
        if self.pending == 0 {
            return self.finish("deadlock").await;
        }
        let mut orders = std::mem::take(&mut self.out_orders);
        for &(r, o) in &orders {
            self.orders[r].send(o).await;
        }
        orders.clear();
        self.out_orders = orders;
        let mut starts = std::mem::take(&mut self.out_starts);
        for &(m, ty) in &starts {
            self.starts[m].send(ty).await;
        }
        starts.clear();
        self.out_starts = starts;
    }

    async fn finish(&mut self, outcome: &str) {
        self.ended = true;
        let end = End {
            outcome: outcome.to_string(),
            makespan: self.now,
            events: self.events,
            decisions: self.decisions,
            completed: self.completed.clone(),
        };
        self.end.send(end).await;
    }
}

impl Cell {
    fn next_seq(&mut self) -> u64 {
        self.seq += 1;
        self.pending += 1;
        self.seq - 1
    }

    fn mark(&mut self, r: usize) {
        if !self.dirty[r] {
            self.dirty[r] = true;
            self.dirty_list.push(r);
        }
    }

    fn mark_station(&mut self, s: usize) {
        let t = Arc::clone(&self.t);
        for &r in &t.robots_at[s] {
            self.mark(r);
        }
    }

    /// One engine event, as the engine's handlers apply it.
    fn apply(&mut self, n: Note) {
        let t = Arc::clone(&self.t);
        match n {
            Note::Release(ty) => {
                self.released[ty] =
                    if t.interval[ty].is_some() { self.released[ty] + 1 } else { t.quantity[ty] };
                if t.interval[ty].is_some() && self.released[ty] < t.quantity[ty] {
                    self.release_seq[ty] = self.next_seq();
                }
                self.mark_station(t.source[ty]);
            }
            Note::Pick(r) => {
                let task = self.task[r].expect("a pick of a robot without a task");
                let act = t.acts[r][task.act];
                let a = act.from;
                match t.kind[a] {
                    StationKind::Machine => {
                        self.machines[a].wp = None;
                        self.machines[a].phase = Phase::Starved;
                        self.occ[a] -= 1;
                    }
                    StationKind::Buffer => {
                        let q = &mut self.items[a];
                        if let Some(i) = q.iter().position(|&w| w == task.wp) {
                            q.remove(i);
                        }
                        self.occ[a] -= 1;
                    }
                    _ => {}
                }
                self.pos[r] = a;
                self.place_seq[r] = self.next_seq();
                if t.bounded[a] {
                    self.mark_station(a);
                }
            }
            Note::Place(r) => {
                let task = self.task[r].take().expect("a place of a robot without a task");
                let b = t.acts[r][task.act].to;
                self.pos[r] = b;
                self.mark(r);
                let w = task.wp;
                match t.kind[b] {
                    StationKind::Machine => {
                        self.reserved_in[b] -= 1;
                        self.occ[b] += 1;
                        self.wps[w as usize].reserved = false;
                        self.wps[w as usize].came_from = Some(t.acts[r][task.act].from);
                        self.machines[b] =
                            MachineState { wp: Some(w), phase: Phase::Busy, started: self.now };
                        self.end_seq[b] = self.next_seq();
                        self.out_starts.push((b, self.wps[w as usize].ty));
                        self.mark_station(b);
                    }
                    StationKind::Buffer => {
                        self.reserved_in[b] -= 1;
                        self.occ[b] += 1;
                        let wp = &mut self.wps[w as usize];
                        wp.reserved = false;
                        wp.ready = self.now;
                        wp.came_from = Some(t.acts[r][task.act].from);
                        self.items[b].push_back(w);
                        self.mark_station(b);
                    }
                    StationKind::Sink => {
                        let ty = self.wps[w as usize].ty;
                        self.completed[ty] += 1;
                        if self.completed[ty] == t.quantity[ty] {
                            self.types_short -= 1;
                        }
                        self.free_wps.push(w);
                    }
                    StationKind::Source => self.mark_station(b),
                }
            }
            Note::ProcessEnd(m) => {
                let w = self.machines[m].wp.expect("a process end on an empty machine");
                let wp = &mut self.wps[w as usize];
                wp.step += 1;
                wp.ready = self.now;
                self.machines[m].phase = Phase::Blocked;
                self.mark_station(m);
            }
            Note::Unsupported => {}
        }
    }

    /// The workpiece action `i` of robot `r` would move, if the move is feasible now.
    #[inline]
    pub fn check(&self, r: usize, i: usize) -> Option<Candidate> {
        let t = &self.t;
        let act = t.acts[r][i];
        let (a, b, ty) = (act.from, act.to, act.ty);
        if t.bounded[b] && self.occ[b] + self.reserved_in[b] >= t.cap[b] {
            return None;
        }
        let (wp, step, ready, came_from) = match t.kind[a] {
            StationKind::Source => {
                if t.source[ty] != a || self.released[ty] <= self.taken[ty] {
                    return None;
                }
                (None, 0, t.interval[ty].map_or(0, |iv| iv * self.taken[ty]), None)
            }
            StationKind::Machine => {
                let m = &self.machines[a];
                let w = m.wp?;
                let wp = &self.wps[w as usize];
                if wp.ty != ty || m.phase != Phase::Blocked || wp.reserved {
                    return None;
                }
                (Some(w), wp.step, wp.ready, wp.came_from)
            }
            StationKind::Buffer => {
                let w = *self.items[a].iter().find(|&&w| {
                    let wp = &self.wps[w as usize];
                    wp.ty == ty && !wp.reserved
                })?;
                let wp = &self.wps[w as usize];
                (Some(w), wp.step, wp.ready, wp.came_from)
            }
            StationKind::Sink => return None,
        };
        let route = &t.route[ty];
        let ok = match t.kind[b] {
            StationKind::Machine => route.get(step as usize).is_some_and(|alts| alts.contains(&b)),
            StationKind::Buffer => true,
            StationKind::Sink => b == t.sink[ty] && step as usize >= route.len(),
            StationKind::Source => false,
        };
        ok.then_some(Candidate { action: i, wp, ready, step, came_from })
    }

    pub fn any_feasible(&self, r: usize) -> bool {
        (0..self.t.acts[r].len()).any(|i| self.check(r, i).is_some())
    }

    /// Ticks from now until robot `r`, taking action `i` now, has placed.
    #[inline]
    pub fn duration(&self, r: usize, i: usize) -> u64 {
        let act = self.t.acts[r][i];
        self.t.empty(r, self.pos[r], i) + self.t.pick[r] + act.loaded + self.t.place[r]
    }

    fn start_move(&mut self, r: usize, c: Candidate) {
        let t = Arc::clone(&self.t);
        let act = t.acts[r][c.action];
        let (a, b, ty) = (act.from, act.to, act.ty);
        let w = match c.wp {
            Some(w) => w,
            None => {
                let k = self.taken[ty];
                self.taken[ty] += 1;
                let ready = t.interval[ty].map_or(0, |iv| iv * k);
                let wp = Wp { ty, step: 0, ready, reserved: false, came_from: None };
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
        if t.kind[a] == StationKind::Buffer {
            self.exposed.extend(t.robots_at[a].iter().copied().filter(|&o| o != r));
        }
        if t.bounded[b] {
            self.reserved_in[b] += 1;
        }
        let pick_at = self.now + t.empty(r, self.pos[r], c.action) + t.pick[r];
        let end = pick_at + act.loaded + t.place[r];
        self.task[r] = Some(Task { wp: w, act: c.action, end });
        self.pick_seq[r] = self.next_seq();
        self.out_orders.push((r, Order { pick_at, end }));
    }

    /// Every workpiece in the cell, as the engine's `Sim::cell_workpieces` lists them (the
    /// order matters to the safety check's FIFO rule), into `out` (cleared first).
    pub fn cell_workpieces_into(&self, out: &mut Vec<CellWp>) {
        let t = &self.t;
        out.clear();
        for (m, st) in self.machines.iter().enumerate() {
            let Some(w) = st.wp else { continue };
            let wp = &self.wps[w as usize];
            if !wp.reserved {
                let next = if st.phase == Phase::Busy { wp.step + 1 } else { wp.step };
                out.push(CellWp {
                    ty: t.type_ids[wp.ty],
                    at: t.station_ids[m],
                    next_step: next,
                    since: st.started,
                });
            }
        }
        for (s, q) in self.items.iter().enumerate() {
            for &w in q {
                let wp = &self.wps[w as usize];
                if !wp.reserved {
                    out.push(CellWp {
                        ty: t.type_ids[wp.ty],
                        at: t.station_ids[s],
                        next_step: wp.step,
                        since: wp.ready,
                    });
                }
            }
        }
        for (r, task) in self.task.iter().enumerate() {
            let Some(task) = task else { continue };
            let b = t.acts[r][task.act].to;
            let wp = &self.wps[task.wp as usize];
            let (ty, at) = (t.type_ids[wp.ty], t.station_ids[b]);
            match t.kind[b] {
                StationKind::Machine => out.push(CellWp { ty, at, next_step: wp.step + 1, since: task.end }),
                StationKind::Buffer => out.push(CellWp { ty, at, next_step: wp.step, since: task.end }),
                _ => {}
            }
        }
    }
}

/// Assembles the bench of one episode (a `Cell`, a model per robot, machine and source) and
/// runs it to its end.
pub fn episode(t: &Arc<Tables>, policy: Policy, seed: u64) -> anyhow::Result<End> {
    Ok(timed_episode(t, policy, seed)?.0)
}

/// [`episode`], with the time spent assembling and initialising the bench, and running it.
pub fn timed_episode(
    t: &Arc<Tables>,
    policy: Policy,
    seed: u64,
) -> anyhow::Result<(End, Duration, Duration)> {
    let start = std::time::Instant::now();
    let mut bench = SimInit::with_num_threads(1);
    let cell_mbox: Mailbox<Cell> = Mailbox::new();
    let mut cell = Cell::new(Arc::clone(t), policy);
    let (sink, mut end) = event_slot(SinkState::Enabled);
    cell.end.connect_sink(sink);
    for r in 0..t.robot_ids.len() {
        let mbox = Mailbox::new();
        cell.orders[r].connect(Robot::order, &mbox);
        let mut robot = Robot::new(r);
        robot.notify.connect(Cell::note, &cell_mbox);
        bench = bench.add_model(robot, mbox, &format!("robot{r}"));
    }
    for m in (0..t.names.len()).filter(|&m| t.kind[m] == StationKind::Machine) {
        let mbox = Mailbox::new();
        cell.starts[m].connect(Machine::start, &mbox);
        let mut machine = Machine::new(Arc::clone(t), m, seed);
        machine.notify.connect(Cell::note, &cell_mbox);
        bench = bench.add_model(machine, mbox, &format!("machine{m}"));
    }
    for ty in 0..t.type_ids.len() {
        let mbox = Mailbox::new();
        let mut source = Source::new(t, ty);
        source.notify.connect(Cell::note, &cell_mbox);
        bench = bench.add_model(source, mbox, &format!("source{ty}"));
    }
    bench = bench.add_model(cell, cell_mbox, "cell");
    let mut simu = bench.init(MonotonicTime::EPOCH).map_err(|e| anyhow::anyhow!("nexosim: {e}"))?;
    let assembled = start.elapsed();
    loop {
        let before = simu.time();
        simu.step().map_err(|e| anyhow::anyhow!("nexosim: {e}"))?;
        if let Some(e) = end.try_read() {
            return Ok((e, assembled, start.elapsed() - assembled));
        }
        anyhow::ensure!(simu.time() > before, "the simulation stopped without an outcome");
    }
}
