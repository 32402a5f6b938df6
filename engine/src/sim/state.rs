//! The simulation's mutable state records: events, workpieces, robot tasks, robot, machine and
//! source states, and the trace recording (a station's fill lies in its record in `hot`). Each
//! record is laid out for the event loop (sizes asserted), and means nothing on its own: the
//! handlers in `events` keep them consistent, `invariants` checks that they do.

use super::hot::Act;
use super::RECHECK;
use crate::cell::{RobotId, StationId, WpType};
use crate::time::Tick;
use crate::trace::TraceEvent;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Event {
    Release(WpType),
    Pick(RobotId),
    Place(RobotId),
    ProcessEnd(StationId),
}

impl Default for Event {
    /// What fills the event queue's unused front entries (never popped).
    fn default() -> Event {
        Event::Release(WpType(0))
    }
}

/// A workpiece in the cell (sources hold theirs as counts until a robot reserves one); 32
/// bytes, two to a cache line. Its release time follows from `ty` and `k`
/// ([`Sim::release_time`]).
#[derive(Clone, Copy, Debug)]
#[repr(align(32))]
pub(super) struct Wp {
    pub(super) ty: WpType,
    pub(super) k: u64,
    /// Index of the next route step.
    pub(super) step: u32,
    /// Since when it has been waiting where it is (FIFO order).
    pub(super) ready: Tick,
    /// The station it was last moved from (`NOWHERE` until its first place): with `ready`, how
    /// it got where it is.
    pub(super) came_from: u32,
    pub(super) reserved: bool,
}

const _: () = assert!(std::mem::size_of::<Wp>() == 32);

/// `Wp::came_from` for a workpiece not yet placed anywhere.
pub(super) const NOWHERE: u32 = u32::MAX;

impl Wp {
    /// The station it was last moved from, if it has been placed.
    #[inline]
    pub(super) fn came_from(&self) -> Option<StationId> {
        (self.came_from != NOWHERE).then_some(StationId(self.came_from))
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Task {
    pub(super) wp: u32,
    /// The move, as an index into `Hot::acts`.
    pub(super) act: u32,
    pub(super) start: Tick,
    pub(super) end: Tick,
    pub(super) picked: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum RobotPhase {
    Loaded,
    Empty,
    Idle,
}

/// The ticks a robot has spent loaded and empty, by name (so that reordering `RobotPhase`
/// cannot swap two metrics). Its idle ticks are the rest: every tick from 0 to
/// `RobotState::since` is counted in one phase, so they are `since - loaded - empty`
/// ([`RobotTimes::idle`]), and need no field of their own in the robot's line.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct RobotTimes {
    pub(super) loaded: Tick,
    pub(super) empty: Tick,
}

impl RobotTimes {
    /// Counts `dt` ticks spent in `phase` (idle ticks are what the others leave).
    #[inline]
    pub(super) fn add(&mut self, phase: RobotPhase, dt: Tick) {
        match phase {
            RobotPhase::Loaded => self.loaded += dt,
            RobotPhase::Empty => self.empty += dt,
            RobotPhase::Idle => {}
        }
    }

    /// The idle ticks of a robot whose time is counted up to `until`.
    #[inline]
    pub(super) fn idle(&self, until: Tick) -> Tick {
        until - self.loaded - self.empty
    }
}

/// A robot's state, its task flattened in (an `Option<Task>` would keep its padding), so that
/// it fits one cache line; with its move's ends, so that the pick and the place read this line
/// and not the action's record.
#[derive(Clone, Debug)]
#[repr(align(64))]
pub(super) struct RobotState {
    pub(super) pos: StationId,
    pub(super) phase: RobotPhase,
    /// In the low four bits, while idle, `pos`'s row in the robot's travel table
    /// (`RobotHot::table`, at most `TABLE_STATIONS` rows): `Act::to_loc` of the move that took
    /// it there, 0 (its home) before any; in the high four, while busy, the task's `Act::to_loc`.
    pub(super) locs: u8,
    pub(super) busy: bool,
    /// The task's fields, meaningful while `busy`.
    pub(super) picked: bool,
    pub(super) wp: u32,
    pub(super) act: u32,
    /// The task's move's `Act::from` and `Act::to`.
    pub(super) from: StationId,
    pub(super) to: StationId,
    pub(super) start: Tick,
    pub(super) end: Tick,
    pub(super) since: Tick,
    pub(super) totals: RobotTimes,
}

const _: () = assert!(std::mem::size_of::<RobotState>() == 64);
const _: () = assert!(super::hot::TABLE_STATIONS <= 16);

impl RobotState {
    pub(super) fn new(home: StationId) -> RobotState {
        RobotState {
            pos: home,
            phase: RobotPhase::Idle,
            locs: 0,
            busy: false,
            picked: false,
            wp: 0,
            act: 0,
            from: home,
            to: home,
            start: 0,
            end: 0,
            since: 0,
            totals: Default::default(),
        }
    }

    /// Enters `phase` at `now` from `from`, the phase the caller knows it is in, counting the
    /// time spent in `from` (a constant where inlined: no match on the stored phase).
    #[inline]
    pub(super) fn set_phase(&mut self, from: RobotPhase, phase: RobotPhase, now: Tick) {
        assert!(!RECHECK || self.phase == from, "robot in {:?}, not {from:?}", self.phase);
        self.totals.add(from, now - self.since);
        self.phase = phase;
        self.since = now;
    }

    #[inline]
    pub(super) fn task(&self) -> Option<Task> {
        self.busy.then_some(Task {
            wp: self.wp,
            act: self.act,
            start: self.start,
            end: self.end,
            picked: self.picked,
        })
    }

    /// Takes on task `t`, a move of `act`.
    #[inline]
    pub(super) fn begin(&mut self, t: Task, act: &Act) {
        self.busy = true;
        (self.wp, self.act, self.start, self.end, self.picked) = (t.wp, t.act, t.start, t.end, t.picked);
        (self.from, self.to) = (act.from, act.to);
        self.locs = (self.locs & 0xf) | (act.to_loc << 4);
    }

    /// While idle, the row of `pos` in the robot's travel table.
    #[inline]
    pub(super) fn loc(&self) -> u8 {
        self.locs & 0xf
    }

    /// The task's move has placed its workpiece: the robot stands at its `to`.
    #[inline]
    pub(super) fn arrive(&mut self) {
        self.busy = false;
        self.pos = self.to;
        self.locs >>= 4;
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum MachinePhase {
    Starved,
    Busy,
    Blocked,
}

/// The ticks a machine has spent in each phase, by name.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct MachineTimes {
    pub(super) starved: Tick,
    pub(super) busy: Tick,
    pub(super) blocked: Tick,
}

impl MachineTimes {
    /// Counts `dt` ticks spent in `phase`.
    #[inline]
    pub(super) fn add(&mut self, phase: MachinePhase, dt: Tick) {
        *match phase {
            MachinePhase::Starved => &mut self.starved,
            MachinePhase::Busy => &mut self.busy,
            MachinePhase::Blocked => &mut self.blocked,
        } += dt;
    }
}

/// 64 bytes, aligned to a cache line: one line per machine.
#[derive(Clone, Debug)]
#[repr(align(64))]
pub(super) struct MachineState {
    pub(super) wp: Option<u32>,
    pub(super) started: Tick,
    pub(super) until: Tick,
    pub(super) phase: MachinePhase,
    pub(super) since: Tick,
    pub(super) totals: MachineTimes,
    /// The machine's random stream in `Sim::rngs` (`NO_RNG` when its times are fixed): read
    /// with the state it is read with, and the streams packed, in a large cell.
    pub(super) rng: u32,
}

const _: () = assert!(std::mem::size_of::<MachineState>() == 64);

/// `MachineState::rng` of a station without a random stream.
pub(super) const NO_RNG: u32 = u32::MAX;

impl MachineState {
    /// Enters `phase` at `now` from `from`, as `RobotState::set_phase`.
    #[inline]
    pub(super) fn set_phase(&mut self, from: MachinePhase, phase: MachinePhase, now: Tick) {
        assert!(!RECHECK || self.phase == from, "machine in {:?}, not {from:?}", self.phase);
        self.totals.add(from, now - self.since);
        self.phase = phase;
        self.since = now;
    }

    pub(super) fn new(rng: u32) -> MachineState {
        MachineState {
            wp: None,
            started: 0,
            until: 0,
            phase: MachinePhase::Starved,
            since: 0,
            totals: Default::default(),
            rng,
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct SourceState {
    pub(super) released: u64,
    pub(super) reserved: u64,
}

/// Whether a `Sim` records its trace, and what it recorded. A clone records nothing.
#[derive(Debug, Default)]
pub(super) struct Recording {
    pub(super) on: bool,
    pub(super) events: Option<Vec<TraceEvent>>,
}

impl Clone for Recording {
    fn clone(&self) -> Recording {
        Recording::default()
    }
}
