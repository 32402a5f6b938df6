//! The event queue: events popped in ascending time, and events at the same tick in the order
//! they were scheduled, as a heap keyed `(time, insertion counter)` would pop them.
//!
//! The order is total (no two events tie on both), so the queue's internal layout can never
//! leak into the event order. Behind the front array it is kept by a unique `seq` per entry.
//!
//! In front, the earliest few pending events (at most [`FRONT`]) sit in a fixed array sorted
//! latest first, so that the next event is its last entry: a cell with a handful of events
//! pending (the usual one to four) pushes by shifting a few entries and pops by taking the
//! last, and never touches the levels behind. Every event in the array comes before every
//! event behind it; a push that would overfill it moves its latest entry back. The array's
//! entries carry no `seq`: a tie's place in it is its order. An event takes its `seq` when it
//! goes behind, from one of two counters that keep the order (see `EventQueue::push`). Before
//! the entries sits a sentinel holding the earliest time behind them (`Tick::MAX` when there
//! is none): the next event's time is one read whether the array is empty or not, and a push's
//! shift stops at the sentinel without a test of its index.
//!
//! Behind it, two tiers of epochs (`Levels`, in `queue/levels.rs`), so that the cost of an
//! event barely grows with the number pending:
//!
//! - Time is cut into *coarse epochs* of 2^`COARSE` ticks. Each of the next `RING` (64)
//!   coarse epochs after the current one holds its events unordered in a list of a ring (the
//!   one numbered `c` at `c % RING`), with a bit per list that holds events: scheduling into
//!   one is one push, and the next is found by one `trailing_zeros` (at 10,000 stations events
//!   go at most 20 coarse epochs ahead). Later coarse epochs go to an index, the
//!   `priority-queue` crate keyed by epoch number with a one-multiply hash, each with its list;
//!   when the ring comes to reach one, its list moves into the ring before any push can go
//!   there.
//! - When the current coarse epoch runs out, the next one's events are spread over *fine*
//!   lists, `PER_FINE` to twice as many events each on average: `2^k` lists of
//!   `2^(COARSE - k)` ticks, `k` from the epoch's event count, so the width adapts to the cell
//!   without refiling anything (at 10,000 stations, 3,352 pending, some 80 lists a coarse
//!   epoch on average). A bit per fine list that holds events finds the next; events
//!   scheduled into the current coarse epoch go straight to their fine list.
//! - The current fine epoch's events sit in a list sorted latest first (`now`), popped from its
//!   end: a promotion takes the next fine list and sorts its handful of events by time alone,
//!   since every list holds its events in the order pushed, which is `seq` order (a list of
//!   more than `INSERTED`, 32, a cluster at one instant, by the generic sort on `(t, seq)`; at
//!   10,000 stations `now` holds 14 events at a pop, against 536 in the binary heap of a whole
//!   coarse epoch that it replaces).
//! - Past `SORTED` events (a burst at one instant), the current epoch's later events go to a
//!   binary heap behind `now` (`over`), which refills `now` when it runs empty, so that a
//!   burst costs each event a logarithm, not a shift of a long sorted list.
//! - While `now` holds fewer than `SMALL` events and nothing else is pending, it takes later
//!   events directly and the current epoch moves up to theirs, so a small cell never touches
//!   the fine lists, the ring or the index. The price: a far event taken so (a release interval's next
//!   release, say) makes every event up to it current, and those run on `now` and its heap, as
//!   on one binary heap, until the clock reaches it.
//!
//! Every event in `now` belongs to a fine epoch at or before the current one, every fine-listed
//! event to a later fine epoch of the current coarse epoch, every event in the ring to one of
//! the next `RING` coarse epochs, and every indexed event to a coarse epoch past those, so the
//! last of `now` is the levels' minimum. The array and the lists keep
//! their allocations between epochs and episodes (the fine lists are allocated the first time
//! a cell needs them): a steady-state step allocates nothing.

use crate::time::Tick;

mod levels;

use levels::{Entry, Levels};

/// The most events the front array holds.
const FRONT: usize = 8;

/// A scheduled event in the front array: its place there keeps the order of ties, so it
/// carries no `seq` (16 bytes for the engine's 8-byte events, against 24 with one).
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Slot<E> {
    t: Tick,
    ev: E,
}

/// What [`EventQueue::pop_until`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Next<E> {
    /// The next event, at a time not later than the limit, and removed.
    Event(Tick, E),
    /// The next event is later than the limit (and stays).
    Later,
    /// No event is pending.
    Empty,
}

/// Pending events, popped in ascending time, ties in the order they were pushed.
#[derive(Clone, Debug)]
pub struct EventQueue<E> {
    /// The earliest pending events, latest first: `front[1..=n]`, the next one at `n`; each
    /// before every event of `back`. `front[0]` is a sentinel whose time is `back.head` (the
    /// earliest time behind, `Tick::MAX` when nothing is), kept so by every call into `back`:
    /// the next event's time is `front[n].t` whether the array is empty or not, and a push
    /// into the array (earlier than `back.head`) stops its shift there without testing the
    /// index. A fixed array rather than a `Vec`: no capacity check on a push, no call to shift
    /// the few entries, and indices masked into it (`% SLOTS`) need no bounds check.
    front: [Slot<E>; SLOTS],
    n: usize,
    /// The other pending events.
    back: Levels<E>,
    /// The `seq` of the next event pushed behind the front array, counting up from [`UP`].
    seq: u64,
    /// The `seq` of the next entry the front array hands back, counting down from `UP - 1`:
    /// below every `seq` given to a push, and each below the one handed back before it.
    down: u64,
}

/// The front array's length: the sentinel and [`FRONT`] entries, rounded up to a power of two.
const SLOTS: usize = (FRONT + 1).next_power_of_two();

/// Where the counters of `seq` start (see `EventQueue::push` for why the two keep the order).
const UP: u64 = 1 << 63;

impl<E: Copy + Default> Default for EventQueue<E> {
    /// An empty queue; `E::default()` only fills the front's sentinel and unused entries.
    fn default() -> Self {
        let filler = Slot { t: Tick::MAX, ev: E::default() };
        EventQueue { front: [filler; SLOTS], n: 0, back: Levels::default(), seq: UP, down: UP - 1 }
    }
}

impl<E: Copy> EventQueue<E> {
    /// Schedules `ev` at time `t`.
    ///
    /// The front array keeps ties in the order they were pushed by their places; an event
    /// behind it takes a `seq` when it goes there. An event pushed behind takes the next of
    /// the counter that counts up, so it comes after every tie pushed before it. An entry the
    /// front hands back takes the next of the counter that counts down, so it comes before
    /// every tie behind: each was pushed after it (while an event at `t` is behind, every push
    /// at `t` goes behind too, since it is not earlier than the levels' head), and each entry
    /// handed back later was pushed before it (the array hands back its latest entry).
    #[inline(always)]
    pub fn push(&mut self, t: Tick, ev: E) {
        if t >= self.back.head {
            self.push_back(t, ev);
            return;
        }
        let mut n = self.n;
        if n >= FRONT {
            if self.front[1].t <= t {
                // Not earlier than any entry: it is the one that goes back.
                self.push_back(t, ev);
                return;
            }
            // The front's latest entry goes back (it stays before everything there).
            let last = self.front[1];
            self.back.push(Entry { t: last.t, seq: self.down, ev: last.ev });
            self.down -= 1;
            self.front[0].t = self.back.head;
            self.front.copy_within(2..=FRONT, 1);
            n = FRONT - 1;
        }
        // Latest first: the entries not later than the new one (the tail) move up by one. The
        // sentinel's time, `back.head`, is later than `t`: the shift stops at it.
        let mut j = n + 1;
        while self.front[(j - 1) % SLOTS].t <= t {
            self.front[j % SLOTS] = self.front[(j - 1) % SLOTS];
            j -= 1;
        }
        self.front[j % SLOTS] = Slot { t, ev };
        self.n = n + 1;
    }

    /// Schedules `ev` at `t` behind the front array, after every tie pushed before it.
    #[inline]
    fn push_back(&mut self, t: Tick, ev: E) {
        self.back.push(Entry { t, seq: self.seq, ev });
        self.seq += 1;
        self.front[0].t = self.back.head;
    }

    /// Removes and returns the next event if it is not later than `limit`; else says whether
    /// the queue holds a later one. One read of the next event's time (the sentinel's when the
    /// front array is empty) decides, before anything is removed.
    #[inline]
    pub fn pop_until(&mut self, limit: Tick) -> Next<E> {
        let n = self.n;
        let e = self.front[n % SLOTS];
        if e.t > limit {
            return if self.is_empty() { Next::Empty } else { Next::Later };
        }
        if n > 0 {
            self.n = n - 1;
            return Next::Event(e.t, e.ev);
        }
        match self.pop() {
            Some((t, ev)) => Next::Event(t, ev),
            None => Next::Empty,
        }
    }

    /// Removes and returns the next event if it is at `t`: the loop over an instant's events
    /// reads the next one's time once (the sentinel's when the array is empty).
    #[inline]
    pub fn pop_at(&mut self, t: Tick) -> Option<E> {
        if self.front[self.n % SLOTS].t != t {
            return None;
        }
        self.pop().map(|(_, ev)| ev)
    }

    /// The event `k` places after the next one (`k = 0`: the next), where it lies among the
    /// earliest pending (the front array and the current fine epoch's sorted list), `None`
    /// past them: a hint of what is coming, for prefetching.
    #[inline]
    pub fn peek_nth(&self, k: usize) -> Option<&E> {
        match k.checked_sub(self.n) {
            // Entries at `front[1..=n]`, the next at `n`.
            None => Some(&self.front[(self.n - k) % SLOTS].ev),
            Some(j) => {
                let now = &self.back.now;
                now.len().checked_sub(j + 1).map(|i| &now[i].ev)
            }
        }
    }

    /// Removes and returns the next event.
    #[inline]
    pub fn pop(&mut self) -> Option<(Tick, E)> {
        match self.n {
            0 => {
                let e = self.back.pop()?;
                self.front[0].t = self.back.head;
                Some((e.t, e.ev))
            }
            n => {
                self.n = n - 1;
                let e = self.front[n % SLOTS];
                Some((e.t, e.ev))
            }
        }
    }

    pub fn len(&self) -> usize {
        self.n + self.back.len
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0 && self.back.len == 0
    }

    /// Empties the queue and restarts the sequence counter; keeps the allocations.
    #[inline]
    pub fn clear(&mut self) {
        self.n = 0;
        self.back.clear();
        self.front[0].t = Tick::MAX;
        (self.seq, self.down) = (UP, UP - 1);
    }
}

#[cfg(test)]
mod tests;
