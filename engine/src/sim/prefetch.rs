//! Software prefetch, for a cell whose hot records outgrow the L2 cache: the event loop asks
//! for the records that it will read next, so that their cache lines are on their way while it
//! works on something else (in a 10,000-station cell nearly every record an event or a
//! decision touches is a line that no recent event touched, an L3 hit's latency each, or
//! memory's where the machine's other tenants evicted it).
//!
//! At each instant, once its first event is taken, for the second event after it: the
//! records the event's own id names (its robot's state, a machine's state and its station's
//! record); for the first after it: those that these name, by kind (a pick: the station it
//! picks from, its machine state and buffer list; a place: the workpiece, the station it
//! places at, its machine state and stamp, and the robot's action records and flags, which
//! the round re-checks; a process end: the workpiece), read from the lines the previous
//! instant asked for. At a decision point: what starting one of the robot's feasible moves
//! reads (both stations, their stamps, the move's loaded ticks), while the policy decides.
//! Only hints:
//! nothing that the simulation does depends on them, and a cell whose records fit the L2
//! (`Sim::prefetch` off) never comes here. Deeper pipelines (three events ahead, the robots
//! that an event's marking dirties and their stale moves' stations) cost more instructions
//! than they saved (BENCHMARKS.md, "scaling").

use std::mem::size_of;

use super::hot::{Act, RobotHot, Station};
use super::state::{Event, MachineState, RobotState};
use super::Sim;
use crate::cell::RobotId;

/// A cell whose flat records (stations, actions, machine and robot states) take more than this
/// many bytes prefetches: the L2 of the machines measured (512 KiB per core).
pub(super) const PREFETCH_BYTES: usize = 1 << 19;

/// Asks for the cache line that holds the byte at `p`.
#[inline(always)]
fn fetch_line(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing that the program sees and cannot fault: the processor
    // drops a hint whose address is not mapped, so any address, in bounds or not, is sound.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p.cast::<i8>())
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Asks for the cache line that holds `slice[i]` (`i` need not be in bounds: nothing is read).
#[inline(always)]
fn fetch<T>(slice: &[T], i: usize) {
    fetch_line(slice.as_ptr().wrapping_add(i).cast::<u8>());
}

/// Asks for every line of `slice[start..end]` (nothing is read).
#[inline(always)]
fn fetch_run<T>(slice: &[T], start: usize, end: usize) {
    let size = size_of::<T>();
    // From the line of the first byte to the line of the last, by address: the slice need not
    // start on a line.
    let first = slice.as_ptr().cast::<u8>().wrapping_add(start * size);
    let (mut at, last) = (first.wrapping_sub(first as usize & 63), first.wrapping_add((end - start) * size));
    while at < last {
        fetch_line(at);
        at = at.wrapping_add(64);
    }
}

/// Both lines of station `s`'s record (its fill and kind, then its moves).
#[inline(always)]
fn fetch_station(st: &[Station], s: usize) {
    let p = st.as_ptr().wrapping_add(s).cast::<u8>();
    fetch_line(p);
    fetch_line(p.wrapping_add(64));
}

/// The second line of station `s`'s record (its moves, which a decision marks).
#[inline(always)]
fn fetch_station_moves(st: &[Station], s: usize) {
    fetch_line(st.as_ptr().wrapping_add(s).cast::<u8>().wrapping_add(64));
}

impl Sim {
    /// Whether a cell of these sizes prefetches (see [`PREFETCH_BYTES`]): its station records
    /// and machine states, its action records, its robots' states and hot records.
    pub(super) fn worth_prefetching(stations: usize, acts: usize, robots: usize) -> bool {
        let bytes = stations * (size_of::<Station>() + size_of::<MachineState>())
            + acts * size_of::<Act>()
            + robots * (size_of::<RobotState>() + size_of::<RobotHot>());
        bytes > PREFETCH_BYTES
    }

    /// Turns the prefetching on or off, which `Sim::new` decided from the cell's size: for
    /// measuring what it buys. It changes no result, only the time.
    pub fn set_prefetch(&mut self, on: bool) {
        self.prefetch = on;
    }

    /// Whether this simulation prefetches (see [`Sim::set_prefetch`]).
    pub fn prefetches(&self) -> bool {
        self.prefetch
    }

    /// At an instant, once its first event is taken: the records of the two events after it
    /// (see the module's header).
    // Cold: the branch to it is laid out off the event loop's path, which a small cell runs.
    #[cold]
    #[inline(never)]
    pub(super) fn prefetch_events(&self) {
        if let Some(&ev) = self.queue.peek_nth(1) {
            self.fetch_named(ev);
        }
        if let Some(&ev) = self.queue.peek_nth(0) {
            self.fetch_reached(ev);
        }
    }

    /// What event `ev`'s id names.
    #[inline(always)]
    fn fetch_named(&self, ev: Event) {
        match ev {
            Event::Pick(r) | Event::Place(r) => {
                fetch(&self.robots, r.index());
                fetch(&self.hot.robot, r.index());
            }
            Event::ProcessEnd(s) => {
                fetch(&self.machines, s.index());
                fetch_station(&self.hot.st, s.index());
            }
            Event::Release(_) => {}
        }
    }

    /// What the records that event `ev`'s id names name in turn.
    #[inline(always)]
    fn fetch_reached(&self, ev: Event) {
        match ev {
            Event::Pick(r) => {
                let Some(st) = self.robots.get(r.index()) else { return };
                let a = st.from.index();
                fetch_station(&self.hot.st, a);
                fetch(&self.machines, a);
                fetch(&self.items, a);
            }
            Event::Place(r) => {
                let Some(st) = self.robots.get(r.index()) else { return };
                let b = st.to.index();
                fetch(&self.wps, st.wp as usize);
                fetch_station(&self.hot.st, b);
                fetch(&self.machines, b);
                fetch(self.stamps.stations(), b);
                // The robot is asked again: its actions are re-checked.
                let [start, end] = self.hot.robot[r.index()].acts;
                let (start, end) = (start as usize, end as usize);
                fetch_run(&self.acts, start, end);
                fetch(&self.stale, start);
                fetch(&self.feasible, start);
            }
            Event::ProcessEnd(s) => {
                if let Some(w) = self.machines.get(s.index()).and_then(|m| m.wp) {
                    fetch(&self.wps, w as usize);
                }
            }
            Event::Release(_) => {}
        }
    }

    /// At robot `r`'s decision point: what starting one of its feasible moves reads besides
    /// what its check read (`Sim::start_move` and `Sim::plan`).
    #[cold]
    #[inline(never)]
    pub(super) fn prefetch_decision(&self, r: RobotId) {
        let range = self.hot.range(r);
        let (Some(acts), Some(feasible)) = (self.acts.get(range.clone()), self.feasible.get(range.clone()))
        else {
            return;
        };
        fetch(&self.robots, r.index());
        let stamps = self.stamps.stations();
        for (i, (a, &f)) in acts.iter().zip(feasible).enumerate() {
            if f {
                let (from, to) = (a.from.index(), a.to.index());
                fetch_station(&self.hot.st, from);
                fetch_station_moves(&self.hot.st, to);
                fetch(stamps, from);
                fetch(stamps, to);
                fetch(&self.hot.loaded, range.start + i);
            }
        }
    }
}
