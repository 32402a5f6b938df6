//! The event queue: events popped in ascending `(time, seq)`, `seq` being the global insertion
//! counter, so events at the same tick run in the order they were scheduled.
//!
//! Keys are unique (no two events share a `seq`), so the order is total and the queue's
//! internal layout can never leak into the event order.
//!
//! In front, the earliest few pending events (at most [`FRONT`]) sit in a fixed array sorted
//! latest first, so that the next event is its last entry: a cell with a handful of events
//! pending (the usual one to four) pushes by shifting a few entries and pops by taking the
//! last, and never touches the levels behind. Every event in the array comes before every
//! event behind it; a push that would overfill it moves its latest entry back.
//!
//! Behind it, two levels, so that the cost of an event does not grow with the number pending:
//!
//! - Time is cut into *epochs* of [`EPOCH_TICKS`] ticks. The `priority-queue` crate orders the
//!   epochs that hold pending events (a few dozen in a large cell: the horizon of the pending
//!   events over the epoch length), keyed by epoch number with a one-multiply hash. Each holds
//!   its events unordered in a list, so scheduling into a future epoch is one lookup and one push.
//! - The *current* epoch's events sit in a binary heap on `(time, seq)`, which stays small and
//!   in cache. When it runs empty, the next epoch's list is moved into it. While it holds fewer
//!   than `SMALL_HEAP` events, it takes later events directly and the current epoch moves up
//!   to theirs (when no listed epoch lies before), so a small cell never touches the index.
//!
//! Every event in the heap belongs to an epoch at or before the current one, and every listed
//! event to a later one, so popping the heap's minimum pops the levels' minimum. The array and
//! the lists keep their allocations between epochs and episodes: a steady-state step allocates
//! nothing.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use priority_queue::PriorityQueue;

use crate::time::Tick;

/// Ticks per epoch: 2^11, about two seconds (a power of two, so the division is a shift).
const EPOCH_TICKS: Tick = 1 << 11;

/// Up to this many events, the heap takes events of any epoch before the first listed one.
const SMALL_HEAP: usize = 64;

/// The most events the front array holds.
const FRONT: usize = 8;

/// A multiplicative hash of an epoch number.
#[derive(Default, Clone, Copy, Debug)]
pub struct SeqHasher(u64);

impl Hasher for SeqHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    #[inline]
    fn write_u64(&mut self, n: u64) {
        self.0 = n.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// A scheduled event, ordered by `(t, seq)` alone.
#[derive(Clone, Copy, Debug)]
struct Entry<E> {
    t: Tick,
    seq: u64,
    ev: E,
}

impl<E> PartialEq for Entry<E> {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        (self.t, self.seq) == (other.t, other.seq)
    }
}
impl<E> Eq for Entry<E> {}
impl<E> PartialOrd for Entry<E> {
    #[inline]
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl<E> Ord for Entry<E> {
    #[inline]
    fn cmp(&self, other: &Self) -> Ordering {
        (self.t, self.seq).cmp(&(other.t, other.seq))
    }
}

/// A future epoch with pending events: its number, and the list that holds them.
#[derive(Clone, Copy, Debug)]
struct Epoch {
    n: u64,
    list: u32,
}

impl PartialEq for Epoch {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        self.n == other.n
    }
}
impl Eq for Epoch {}
impl Hash for Epoch {
    #[inline]
    fn hash<H: Hasher>(&self, h: &mut H) {
        // As `u64::hash`, so that an epoch is found by its number (`Borrow<u64>`).
        self.n.hash(h);
    }
}
impl std::borrow::Borrow<u64> for Epoch {
    #[inline]
    fn borrow(&self) -> &u64 {
        &self.n
    }
}

/// Pending events, popped in ascending `(time, seq)`.
#[derive(Clone, Debug)]
pub struct EventQueue<E> {
    /// The earliest pending events, latest first: `front[..n]`; each before every event of
    /// `back`. A fixed array rather than a `Vec`: no capacity check on a push, no call to
    /// shift the few entries, and the length known to be in bounds.
    front: [Entry<E>; FRONT],
    n: usize,
    /// The other pending events.
    back: Levels<E>,
    seq: u64,
}

impl<E: Copy + Default> Default for EventQueue<E> {
    /// An empty queue; `E::default()` only fills the front's unused entries.
    fn default() -> Self {
        let filler = Entry { t: 0, seq: 0, ev: E::default() };
        EventQueue { front: [filler; FRONT], n: 0, back: Levels::default(), seq: 0 }
    }
}

impl<E: Copy> EventQueue<E> {
    /// Schedules `ev` at time `t`.
    #[inline]
    pub fn push(&mut self, t: Tick, ev: E) {
        let entry = Entry { t, seq: self.seq, ev };
        self.seq += 1;
        // The new event has the largest `seq` so far: it comes before a pending one exactly
        // when its time is earlier.
        if self.back.peek_time().is_some_and(|b| b <= t) {
            self.back.push(entry);
            return;
        }
        let mut n = self.n;
        if n >= FRONT {
            if self.front[0].t <= t {
                // Not earlier than any entry: it is the one that goes back.
                self.back.push(entry);
                return;
            }
            // The front's latest entry goes back (it stays before everything there).
            self.back.push(self.front[0]);
            self.front.copy_within(1.., 0);
            n = FRONT - 1;
        }
        // Latest first: the entries not later than the new one (the tail) move up by one.
        let mut j = n;
        while j > 0 && self.front[j - 1].t <= t {
            self.front[j] = self.front[j - 1];
            j -= 1;
        }
        self.front[j] = entry;
        self.n = n + 1;
    }

    /// The time of the next event.
    #[inline]
    pub fn peek_time(&self) -> Option<Tick> {
        match self.n {
            0 => self.back.peek_time(),
            // `n` is at most `FRONT`, a power of two: the mask keeps the index and drops the
            // bounds check.
            n => Some(self.front[(n - 1) % FRONT].t),
        }
    }

    /// Removes and returns the next event.
    #[inline]
    pub fn pop(&mut self) -> Option<(Tick, E)> {
        match self.n {
            0 => self.back.pop().map(|e| (e.t, e.ev)),
            n => {
                self.n = n - 1;
                let e = self.front[(n - 1) % FRONT];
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
    pub fn clear(&mut self) {
        self.n = 0;
        self.back.clear();
        self.seq = 0;
    }
}

/// The events behind the front array: the current epoch's heap and the later epochs' lists.
#[derive(Clone, Debug)]
struct Levels<E> {
    /// The current epoch's events (and any scheduled before it).
    heap: BinaryHeap<Reverse<Entry<E>>>,
    /// The current epoch: every event in `heap` is in it or earlier.
    current: u64,
    /// Later epochs with events, earliest first.
    epochs: PriorityQueue<Epoch, Reverse<u64>, BuildHasherDefault<SeqHasher>>,
    /// The event lists of `epochs`, and lists not in use (`free`).
    lists: Vec<Vec<Entry<E>>>,
    free: Vec<u32>,
    len: usize,
}

impl<E> Default for Levels<E> {
    fn default() -> Self {
        Levels {
            heap: BinaryHeap::new(),
            current: 0,
            epochs: PriorityQueue::with_default_hasher(),
            lists: Vec::new(),
            free: Vec::new(),
            len: 0,
        }
    }
}

impl<E: Copy> Levels<E> {
    #[inline]
    fn push(&mut self, entry: Entry<E>) {
        let n = entry.t / EPOCH_TICKS;
        if self.len == 0 {
            self.current = n;
        }
        self.len += 1;
        if n <= self.current {
            self.heap.push(Reverse(entry));
            return;
        }
        // A small heap takes later events too, as long as no listed epoch comes first: a cell
        // with few events pending never touches the epoch index.
        if self.heap.len() < SMALL_HEAP && self.epochs.peek().is_none_or(|(e, _)| e.n > n) {
            self.current = n;
            self.heap.push(Reverse(entry));
            return;
        }
        let list = match self.epochs.get(&n) {
            Some((e, _)) => e.list,
            None => {
                let list = self.free.pop().unwrap_or_else(|| {
                    self.lists.push(Vec::new());
                    (self.lists.len() - 1) as u32
                });
                self.epochs.push(Epoch { n, list }, Reverse(n));
                list
            }
        };
        self.lists[list as usize].push(entry);
    }

    #[inline]
    fn peek_time(&self) -> Option<Tick> {
        self.heap.peek().map(|e| e.0.t)
    }

    #[inline]
    fn pop(&mut self) -> Option<Entry<E>> {
        let Reverse(e) = self.heap.pop()?;
        self.len -= 1;
        if self.heap.is_empty() {
            self.promote();
        }
        Some(e)
    }

    /// Makes the earliest listed epoch the current one (the heap is empty).
    fn promote(&mut self) {
        let Some((epoch, _)) = self.epochs.pop() else {
            return;
        };
        self.current = epoch.n;
        let list = &mut self.lists[epoch.list as usize];
        self.heap.extend(list.drain(..).map(Reverse));
        self.free.push(epoch.list);
    }

    fn clear(&mut self) {
        self.heap.clear();
        self.epochs.clear();
        for list in &mut self.lists {
            list.clear();
        }
        self.free.clear();
        self.free.extend((0..self.lists.len() as u32).rev());
        self.current = 0;
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pops_by_time_then_insertion_order() {
        let mut q = EventQueue::default();
        q.push(5, 'a');
        q.push(3, 'b');
        q.push(5, 'c');
        q.push(3, 'd');
        q.push(0, 'e');
        assert_eq!(q.peek_time(), Some(0));
        let order: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(order, vec![(0, 'e'), (3, 'b'), (3, 'd'), (5, 'a'), (5, 'c')]);
    }

    #[test]
    fn orders_across_epochs_and_after_clear() {
        let mut q = EventQueue::default();
        for round in 0..2 {
            let e = EPOCH_TICKS;
            // Pushed out of order over four epochs, with ties inside and across the boundary.
            for (t, v) in [(3 * e, 0), (e - 1, 1), (3 * e, 2), (e, 3), (2 * e + 7, 4), (e - 1, 5), (0, 6)] {
                q.push(t, v);
            }
            assert_eq!(q.len(), 7);
            let order: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
            assert_eq!(
                order,
                [(0, 6), (e - 1, 1), (e - 1, 5), (e, 3), (2 * e + 7, 4), (3 * e, 0), (3 * e, 2)]
            );
            assert!(q.is_empty(), "round {round}");
            q.push(9 * e, 0);
            q.clear();
            assert_eq!((q.len(), q.peek_time()), (0, None));
        }
    }

    #[test]
    fn ties_keep_insertion_order_when_the_front_overflows() {
        let mut q = EventQueue::default();
        // Twice the front's size at one tick, then earlier events that push the front's
        // latest entries back, then more at the first tick.
        let mut want = Vec::new();
        for v in 0..2 * FRONT as u32 {
            q.push(10, v);
        }
        for v in 100..100 + FRONT as u32 {
            q.push(5, v);
        }
        for v in 200..203 {
            q.push(10, v);
        }
        want.extend((100..100 + FRONT as u32).map(|v| (5, v)));
        want.extend((0..2 * FRONT as u32).chain(200..203).map(|v| (10, v)));
        assert_eq!(q.len(), want.len());
        let order: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(order, want);
    }

    /// Against a reference heap on `(time, seq)`, in the engine's pattern: pop the earliest,
    /// schedule at or after it (same tick, same epoch, or up to a few epochs later).
    #[test]
    fn matches_a_plain_heap_in_a_hold_pattern() {
        let mut q = EventQueue::default();
        let mut reference = BinaryHeap::new();
        let mut seq = 0u64;
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut now = 0;
        for i in 0..40_000u32 {
            // In turn a few, about the front's size, a small heap, and many pending: the front
            // alone, the front overflowing, the small-heap path and the epoch lists.
            let target = [3, FRONT + 1, 20, 600][(i / 5_000) as usize % 4];
            let pushes = if reference.len() < target { 2 } else { (next() % 2) as u32 };
            for _ in 0..pushes {
                let dt = match next() % 4 {
                    0 => 0,
                    1 => next() % EPOCH_TICKS,
                    _ => next() % (6 * EPOCH_TICKS),
                };
                q.push(now + dt, i);
                reference.push(Reverse((now + dt, seq, i)));
                seq += 1;
            }
            let Reverse((t, _, v)) = reference.pop().unwrap();
            assert_eq!(q.peek_time(), Some(t));
            assert_eq!(q.pop(), Some((t, v)));
            assert_eq!(q.len(), reference.len());
            now = t;
        }
    }
}
