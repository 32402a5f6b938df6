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
//! Behind it, the events in *epochs* of `2^shift` ticks, so that the cost of an event does not
//! grow with the number pending:
//!
//! - The *current* epoch's events sit in a list sorted latest first (`now`), popped from its
//!   end. A promotion makes the next epoch with events the current one: its unordered list
//!   becomes `now` and is sorted, a handful of events.
//! - The next `RING - 1` epochs ([`RING`] is 4,096) are a ring of unordered lists indexed by
//!   epoch number, with a bit per list that holds events, so scheduling into one is a shift, a
//!   push and a bit set, and finding the next is a scan of the bits.
//! - Epochs beyond the ring (a few per cent of the events in a large cell, a huge gap in
//!   general) are listed in an index ordered by the `priority-queue` crate, keyed by epoch
//!   number with a one-multiply hash.
//! - The epoch width adapts to the cell: every [`WINDOW`] promotions (sooner once they moved
//!   `WINDOW * MAX_MEAN` events), if they moved more than [`MAX_MEAN`] events on average the
//!   epochs are narrowed, below [`MIN_MEAN`] widened (down to one tick, up to 2^[`MAX_SHIFT`]),
//!   by refiling the ring's and the index's events, at most once a quarter of the pending
//!   count has been popped since the last change. At 10,000 stations (3,352 pending) the width
//!   settles at 8 ticks and `now` holds 11 events at a pop on average, against 536 in the
//!   binary heap of the fixed 2,048-tick epochs before.
//! - While `now` holds fewer than [`SMALL`] events and nothing else is pending, it takes later
//!   events directly and the current epoch moves up to theirs, so a small cell never touches
//!   the ring or the index.
//!
//! Every event in `now` belongs to an epoch at or before the current one, every other to a
//! later one, so the last of `now` is the levels' minimum. The width changes only where events
//! are filed, never the order. The array, the lists and the ring keep their allocations between
//! epochs and episodes (the ring is allocated the first time a cell needs it): a steady-state
//! step allocates nothing.

use std::cmp::{Ordering, Reverse};
use std::hash::{BuildHasherDefault, Hash, Hasher};

use priority_queue::PriorityQueue;

use crate::time::Tick;

/// The widest epoch, and a queue's first: 2^11 ticks, about two seconds.
const MAX_SHIFT: u32 = 11;

/// Epochs in the ring: the current one and the next `RING - 1`.
const RING: usize = 1 << 12;

/// Up to this many events, the current list takes later events while nothing else is pending.
const SMALL: usize = 64;

/// Promotions per judgement of the epoch width.
const WINDOW: u32 = 64;

/// The mean events a promotion moves that the epoch width keeps between.
const MAX_MEAN: usize = 8;
const MIN_MEAN: usize = 2;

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
        if t >= self.back.head {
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
    #[inline]
    pub fn clear(&mut self) {
        self.n = 0;
        self.back.clear();
        self.seq = 0;
    }
}

/// The events behind the front array: the current epoch's events, the ring of the epochs
/// after it, and the index of the epochs beyond the ring.
#[derive(Clone, Debug)]
struct Levels<E> {
    /// The current epoch's events (and any scheduled before it), latest first.
    now: Vec<Entry<E>>,
    /// The time of `now`'s last entry, the earliest event here; `Tick::MAX` when there is none
    /// (an event at `Tick::MAX` then goes behind the front array, where it stays in order).
    head: Tick,
    /// The current epoch: every event in `now` is in it or earlier.
    current: u64,
    /// An epoch is `2^shift` ticks.
    shift: u32,
    /// The epochs `current + 1 ..= current + RING - 1`, the one numbered `n` at `n % RING`:
    /// unordered lists. Empty until a queue first needs them.
    ring: Vec<Vec<Entry<E>>>,
    /// Which of `ring`'s lists hold events, a bit each.
    bits: Vec<u64>,
    /// The events in `ring`.
    ring_len: usize,
    /// Epochs beyond the ring with events, earliest first.
    epochs: PriorityQueue<Epoch, Reverse<u64>, BuildHasherDefault<SeqHasher>>,
    /// The event lists of `epochs`, and lists not in use (`free`).
    lists: Vec<Vec<Entry<E>>>,
    free: Vec<u32>,
    /// The events a change of the epoch width moves, between uses.
    spare: Vec<Entry<E>>,
    len: usize,
    /// Promotions and the events they moved since the width was last judged, and the events
    /// popped since it last changed.
    promotions: u32,
    promoted: usize,
    popped: usize,
}

impl<E> Default for Levels<E> {
    fn default() -> Self {
        Levels {
            now: Vec::new(),
            head: Tick::MAX,
            current: 0,
            shift: MAX_SHIFT,
            ring: Vec::new(),
            bits: Vec::new(),
            ring_len: 0,
            epochs: PriorityQueue::with_default_hasher(),
            lists: Vec::new(),
            free: Vec::new(),
            spare: Vec::new(),
            len: 0,
            promotions: 0,
            promoted: 0,
            popped: 0,
        }
    }
}

impl<E: Copy> Levels<E> {
    /// Out of line, so that the front array's push stays small where it is inlined.
    #[inline(never)]
    fn push(&mut self, entry: Entry<E>) {
        let n = entry.t >> self.shift;
        if self.len == 0 {
            self.current = n;
        }
        self.len += 1;
        // A short current list takes later events too while nothing else is pending: a cell
        // with few events pending never touches the ring or the index.
        if n > self.current && self.now.len() < SMALL && self.ring_len == 0 && self.epochs.is_empty() {
            self.current = n;
        }
        self.place(entry);
    }

    /// Files an event by its epoch (its `len` already counted).
    #[inline]
    fn place(&mut self, entry: Entry<E>) {
        let n = entry.t >> self.shift;
        if n <= self.current {
            // Not necessarily the latest `seq`: the front array hands back its latest entry.
            let key = (entry.t, entry.seq);
            let i = self.now.partition_point(|e| (e.t, e.seq) > key);
            self.now.insert(i, entry);
            self.head = self.head.min(entry.t);
        } else if n - self.current < RING as u64 {
            if self.ring.is_empty() {
                self.ring.resize_with(RING, Vec::new);
                self.bits.resize(RING / 64, 0);
            }
            let i = n as usize % RING;
            self.bits[i / 64] |= 1 << (i % 64);
            self.ring[i].push(entry);
            self.ring_len += 1;
        } else {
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
    }

    #[inline]
    fn peek_time(&self) -> Option<Tick> {
        self.now.last().map(|e| e.t)
    }

    /// Out of line, as `push`.
    #[inline(never)]
    fn pop(&mut self) -> Option<Entry<E>> {
        let e = self.now.pop()?;
        self.len -= 1;
        self.popped += 1;
        match self.now.last() {
            Some(next) => self.head = next.t,
            None if self.len > 0 => self.promote(),
            None => self.head = Tick::MAX,
        }
        Some(e)
    }

    /// The first epoch after the current one with events in the ring (which holds some).
    fn ring_next(&self) -> u64 {
        let s = (self.current + 1) as usize % RING;
        let mut w = s / 64;
        let mut word = self.bits[w] & (!0u64 << (s % 64));
        while word == 0 {
            w = (w + 1) % (RING / 64);
            word = self.bits[w];
        }
        let i = w * 64 + word.trailing_zeros() as usize;
        self.current + 1 + ((i + RING - s) % RING) as u64
    }

    /// Makes the next epoch with events the current one (`now` is empty, `len` is not 0), and
    /// now and then judges the epoch width.
    fn promote(&mut self) {
        let ring = if self.ring_len > 0 { self.ring_next() } else { u64::MAX };
        let far = self.epochs.peek().map_or(u64::MAX, |(e, _)| e.n);
        let next = ring.min(far);
        self.current = next;
        if ring == next {
            let i = next as usize % RING;
            self.bits[i / 64] &= !(1 << (i % 64));
            // The ring's list becomes the current one and the empty one takes its place.
            std::mem::swap(&mut self.now, &mut self.ring[i]);
            self.ring_len -= self.now.len();
        }
        if far == next {
            let (epoch, _) = self.epochs.pop().expect("the index's first epoch");
            self.now.append(&mut self.lists[epoch.list as usize]);
            self.free.push(epoch.list);
        }
        self.now.sort_unstable_by(|a, b| b.cmp(a));
        self.head = self.now.last().expect("an epoch with events").t;
        self.promotions += 1;
        self.promoted += self.now.len();
        if self.promotions == WINDOW || self.promoted > WINDOW as usize * MAX_MEAN {
            self.judge();
        }
    }

    /// Narrows the epochs while the last promotions moved more than `MAX_MEAN` events on
    /// average, widens them while fewer than `MIN_MEAN`, each step halving or doubling the
    /// expected count; only once a quarter of `len` events have been popped since the last
    /// change, so that refiling costs each popped event at most four moves.
    fn judge(&mut self) {
        let mut mean = self.promoted / self.promotions as usize;
        self.promotions = 0;
        self.promoted = 0;
        if 4 * self.popped < self.len {
            return;
        }
        let mut shift = self.shift;
        while mean > MAX_MEAN && shift > 0 {
            shift -= 1;
            mean /= 2;
        }
        while mean < MIN_MEAN && shift < MAX_SHIFT {
            shift += 1;
            mean = 2 * mean.max(1);
        }
        if shift != self.shift {
            self.reshape(shift);
        }
    }

    /// Refiles the ring's and the index's events in epochs of `2^shift` ticks.
    fn reshape(&mut self, shift: u32) {
        let mut moved = std::mem::take(&mut self.spare);
        for (w, word) in self.bits.iter_mut().enumerate() {
            while *word != 0 {
                moved.append(&mut self.ring[w * 64 + word.trailing_zeros() as usize]);
                *word &= *word - 1;
            }
        }
        self.ring_len = 0;
        while let Some((epoch, _)) = self.epochs.pop() {
            moved.append(&mut self.lists[epoch.list as usize]);
            self.free.push(epoch.list);
        }
        // The new current epoch is the last that the old one covers, so that every event in
        // `now` is in it or earlier.
        // Narrower: the last new epoch that the old current one covers; wider: the one that
        // covers it. Either way every event in `now` is in the new current epoch or earlier.
        self.current = if shift < self.shift {
            // `current + 1 << k` wraps to 0 only for the last epoch of time, whose last new
            // epoch is then `u64::MAX`.
            ((self.current + 1) << (self.shift - shift)).wrapping_sub(1)
        } else {
            self.current >> (shift - self.shift)
        };
        self.shift = shift;
        for e in moved.drain(..) {
            self.place(e);
        }
        self.spare = moved;
        self.popped = 0;
    }

    #[inline]
    fn clear(&mut self) {
        // `current` is set by the next push, and the width's counters carry over: the next
        // episode is of the same cell.
        self.now.clear();
        self.head = Tick::MAX;
        self.len = 0;
        // A queue that never used the ring or the index (a small cell's) has nothing more to
        // empty.
        if !self.ring.is_empty() || !self.lists.is_empty() {
            self.clear_lists();
        }
    }

    fn clear_lists(&mut self) {
        for (w, word) in self.bits.iter_mut().enumerate() {
            while *word != 0 {
                self.ring[w * 64 + word.trailing_zeros() as usize].clear();
                *word &= *word - 1;
            }
        }
        self.ring_len = 0;
        self.epochs.clear();
        for list in &mut self.lists {
            list.clear();
        }
        self.free.clear();
        self.free.extend((0..self.lists.len() as u32).rev());
    }
}

#[cfg(test)]
mod tests;
