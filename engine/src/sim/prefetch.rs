//! Software prefetch, for a cell whose hot records outgrow the L2 cache: at each pop the event
//! loop asks for the records of the events it will handle next, so that their cache lines are
//! on their way while the current event is handled (in a 10,000-station cell every record an
//! event touches is a line no recent event touched, an L3 hit's latency each).
//!
//! Two events ahead, the records an event's own id names (its robot's line and its `RobotHot`,
//! a machine's state and its station's record); one event ahead, those the first ones name (the
//! move's stations, the workpiece, the robot's action records and flags), read from lines that
//! the previous pop asked for. Only hints: what an event does never depends on them, and a cell
//! whose records fit the L2 (`Sim::prefetch` off) never comes here.

use super::hot::Station;
use super::state::Event;
use super::Sim;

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

/// Both lines of station `s`'s record (its fill and kind, then its moves).
#[inline(always)]
fn fetch_station(st: &[Station], s: usize) {
    let p = st.as_ptr().wrapping_add(s).cast::<u8>();
    fetch_line(p);
    fetch_line(p.wrapping_add(64));
}

impl Sim {
    /// Whether a cell of these sizes prefetches (see [`PREFETCH_BYTES`]).
    pub(super) fn worth_prefetching(stations: usize, acts: usize, robots: usize) -> bool {
        let bytes = stations * (std::mem::size_of::<Station>() + 64) + acts * 32 + robots * 128;
        bytes > PREFETCH_BYTES
    }

    /// At a pop: the records of the next two events (see the module's header).
    #[inline(never)]
    pub(super) fn prefetch_ahead(&self) {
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
                let mut i = start;
                while i < end {
                    fetch(&self.acts, i);
                    i += 2;
                }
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
}
