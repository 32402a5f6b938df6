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
//! Behind it, two tiers of epochs, so that the cost of an event barely grows with the number
//! pending:
//!
//! - Time is cut into *coarse epochs* of 2^[`COARSE`] ticks. The `priority-queue` crate orders
//!   the later coarse epochs that hold pending events (a few dozen in a large cell), keyed by
//!   epoch number with a one-multiply hash; each holds its events unordered in a list, so
//!   scheduling into one is one lookup and one push.
//! - When the current coarse epoch runs out, the next one's events are spread over *fine*
//!   lists, [`PER_FINE`] to twice as many events each on average: `2^k` lists of
//!   `2^(COARSE - k)` ticks, `k` from the epoch's event count, so the width adapts to the cell
//!   without refiling anything (at 10,000 stations, 3,352 pending, some 80 lists a coarse
//!   epoch on average). A bit per fine list that holds events finds the next; events
//!   scheduled into the current coarse epoch go straight to their fine list.
//! - The current fine epoch's events sit in a list sorted latest first (`now`), popped from its
//!   end: a promotion takes the next fine list and sorts its handful of events (at 10,000
//!   stations `now` holds 14 events at a pop, against 536 in the binary heap of a whole coarse
//!   epoch that it replaces).
//! - Past [`SORTED`] events (a burst at one instant), the current epoch's later events go to a
//!   binary heap behind `now` (`over`), which refills `now` when it runs empty, so that a
//!   burst costs each event a logarithm, not a shift of a long sorted list.
//! - While `now` holds fewer than [`SMALL`] events and nothing else is pending, it takes later
//!   events directly and the current epoch moves up to theirs, so a small cell never touches
//!   the fine lists or the index. The price: a far event taken so (a release interval's next
//!   release, say) makes every event up to it current, and those run on `now` and its heap, as
//!   on one binary heap, until the clock reaches it.
//!
//! Every event in `now` belongs to a fine epoch at or before the current one, every fine-listed
//! event to a later fine epoch of the current coarse epoch, and every indexed event to a later
//! coarse epoch, so the last of `now` is the levels' minimum. The array and the lists keep
//! their allocations between epochs and episodes (the fine lists are allocated the first time
//! a cell needs them): a steady-state step allocates nothing.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use priority_queue::PriorityQueue;

use crate::time::Tick;

/// A coarse epoch is 2^11 ticks, about two seconds.
const COARSE: u32 = 11;

/// The most fine lists: fine epochs of one tick.
const FINE: usize = 1 << COARSE;

/// The events a fine epoch is cut to hold, about.
const PER_FINE: usize = 4;

/// Up to this many events, the current list takes later events while nothing else is pending.
const SMALL: usize = 64;

/// The most events the current list keeps sorted; more (pushed, or promoted with a list) go to
/// its heap (`Levels::over`).
const SORTED: usize = 128;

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

    /// The event `k` places after the next one (`k = 0`: the next), where it lies among the
    /// earliest pending (the front array and the current fine epoch's sorted list), `None`
    /// past them: a hint of what is coming, for prefetching.
    #[inline]
    pub fn peek_nth(&self, k: usize) -> Option<&E> {
        match k.checked_sub(self.n) {
            None => self.front.get(self.n - 1 - k).map(|e| &e.ev),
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

/// The events behind the front array: the current fine epoch's events, the later fine epochs
/// of the current coarse epoch, and the index of the later coarse epochs.
#[derive(Clone, Debug)]
struct Levels<E> {
    /// The current fine epoch's events (and any scheduled before it), latest first.
    now: Vec<Entry<E>>,
    /// More of them, each later than all of `now`, once `now` holds [`SORTED`] (a burst at one
    /// instant): a binary heap, so that a burst costs each event a logarithm, not a shift of a
    /// long sorted list. `now` is refilled from it when it runs empty.
    over: BinaryHeap<Reverse<Entry<E>>>,
    /// The time of `now`'s last entry, the earliest event here; `Tick::MAX` when there is none
    /// (an event at `Tick::MAX` then goes behind the front array, where it stays in order).
    head: Tick,
    /// The current fine epoch, `t >> shift`: every event in `now` is in it or earlier.
    current: u64,
    /// The current coarse epoch's fine epochs are `2^shift` ticks, `2^(COARSE - shift)` of them.
    shift: u32,
    /// The current coarse epoch's fine epochs after the current one, the one numbered `n` at
    /// `n % 2^(COARSE - shift)`: unordered lists. Empty until a queue first needs them.
    fine: Vec<Vec<Entry<E>>>,
    /// Which of `fine`'s lists hold events, a bit each.
    bits: [u64; FINE / 64],
    /// The events in `fine`.
    fine_len: usize,
    /// Later coarse epochs with events, earliest first.
    epochs: PriorityQueue<Epoch, Reverse<u64>, BuildHasherDefault<SeqHasher>>,
    /// The event lists of `epochs`, and lists not in use (`free`).
    lists: Vec<Vec<Entry<E>>>,
    free: Vec<u32>,
    len: usize,
}

impl<E> Default for Levels<E> {
    fn default() -> Self {
        Levels {
            now: Vec::new(),
            over: BinaryHeap::new(),
            head: Tick::MAX,
            current: 0,
            shift: COARSE,
            fine: Vec::new(),
            bits: [0; FINE / 64],
            fine_len: 0,
            epochs: PriorityQueue::with_default_hasher(),
            lists: Vec::new(),
            free: Vec::new(),
            len: 0,
        }
    }
}

impl<E: Copy> Levels<E> {
    /// Out of line, so that the front array's push stays small where it is inlined.
    #[inline(never)]
    fn push(&mut self, entry: Entry<E>) {
        let c = entry.t >> COARSE;
        if self.len == 0 {
            (self.shift, self.current) = (COARSE, c);
        }
        self.len += 1;
        // A short current list takes later events too while nothing else is pending: a cell
        // with few events pending never touches the fine lists or the index.
        if c > self.current >> (COARSE - self.shift)
            && self.now.len() < SMALL
            && self.fine_len == 0
            && self.epochs.is_empty()
        {
            (self.shift, self.current) = (COARSE, c);
        }
        let n = entry.t >> self.shift;
        if n <= self.current {
            // Not necessarily the latest `seq`: the front array hands back its latest entry.
            let key = (entry.t, entry.seq);
            let i = self.now.partition_point(|e| (e.t, e.seq) > key);
            if i == 0 && (self.now.len() >= SORTED || !self.over.is_empty()) {
                self.over.push(Reverse(entry));
            } else if self.now.len() < SORTED {
                self.now.insert(i, entry);
            } else {
                // Full: its latest entry makes room (it is before everything in `over`).
                self.over.push(Reverse(self.now[0]));
                self.now.copy_within(1..i, 0);
                self.now[i - 1] = entry;
            }
            self.head = self.head.min(entry.t);
        } else if c == self.current >> (COARSE - self.shift) {
            let i = (n as usize) & ((FINE >> self.shift) - 1);
            self.bits[i / 64] |= 1 << (i % 64);
            self.fine[i].push(entry);
            self.fine_len += 1;
        } else {
            let list = match self.epochs.get(&c) {
                Some((e, _)) => e.list,
                None => {
                    let list = self.free.pop().unwrap_or_else(|| {
                        self.lists.push(Vec::new());
                        (self.lists.len() - 1) as u32
                    });
                    self.epochs.push(Epoch { n: c, list }, Reverse(c));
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
        match self.now.last() {
            Some(next) => self.head = next.t,
            None if self.len > 0 => self.promote(),
            None => self.head = Tick::MAX,
        }
        Some(e)
    }

    /// Makes the next fine epoch with events the current one (`now` is empty, `len` is not 0):
    /// the current coarse epoch's next, or else the first of the next coarse epoch, whose
    /// events are first spread over fine lists of about `PER_FINE` events each.
    fn promote(&mut self) {
        if !self.over.is_empty() {
            // The rest of a burst: its earliest events, latest first.
            while self.now.len() < SORTED {
                let Some(Reverse(e)) = self.over.pop() else { break };
                self.now.push(e);
            }
            self.now.reverse();
            self.head = self.now.last().expect("a burst's events").t;
            return;
        }
        let from = if self.fine_len > 0 {
            (self.current as usize & ((FINE >> self.shift) - 1)) + 1
        } else {
            let (epoch, _) = self.epochs.pop().expect("pending events beyond the fine lists");
            let list = epoch.list as usize;
            let k = self.lists[list].len();
            let lists = (k / PER_FINE).max(1).ilog2().min(COARSE);
            self.shift = COARSE - lists;
            self.current = epoch.n << lists;
            self.free.push(epoch.list);
            if lists == 0 {
                // Moved over, not swapped: every list keeps its own buffer, so that an episode
                // run again finds each as large as it grew the first time (no allocation).
                self.now.append(&mut self.lists[list]);
                self.sort_now();
                return;
            }
            if self.fine.is_empty() {
                self.fine.resize_with(FINE, Vec::new);
            }
            let mask = (1usize << lists) - 1;
            for e in self.lists[list].drain(..) {
                let i = (e.t >> self.shift) as usize & mask;
                self.bits[i / 64] |= 1 << (i % 64);
                self.fine[i].push(e);
            }
            self.fine_len = k;
            0
        };
        let mut w = from / 64;
        let mut word = self.bits[w] & (!0u64 << (from % 64));
        while word == 0 {
            w += 1;
            word = self.bits[w];
        }
        let i = w * 64 + word.trailing_zeros() as usize;
        self.bits[w] &= !(1 << (i % 64));
        self.current = (self.current & !((FINE >> self.shift) as u64 - 1)) | i as u64;
        // The fine list's events become the current ones (moved over, as above).
        self.now.append(&mut self.fine[i]);
        self.fine_len -= self.now.len();
        self.sort_now();
    }

    /// Sorts a promoted list into `now`, latest first. A list of more than [`SORTED`] events
    /// (a cluster inside one fine epoch) keeps its earliest `SORTED` there and puts the rest in
    /// `over` (empty at a promotion), as a burst pushed one by one would be, so that a push
    /// into the cluster does not shift a long list.
    fn sort_now(&mut self) {
        self.now.sort_unstable_by(|a, b| b.cmp(a));
        if self.now.len() > SORTED {
            let rest = self.now.len() - SORTED;
            self.over.extend(self.now.drain(..rest).map(Reverse));
        }
        self.head = self.now.last().expect("an epoch with events").t;
    }

    #[inline]
    fn clear(&mut self) {
        self.now.clear();
        self.over.clear();
        self.head = Tick::MAX;
        self.len = 0;
        // A queue that never used the fine lists or the index (a small cell's) has nothing
        // more to empty.
        if self.fine_len > 0 || !self.lists.is_empty() {
            self.clear_lists();
        }
    }

    fn clear_lists(&mut self) {
        for (w, word) in self.bits.iter_mut().enumerate() {
            while *word != 0 {
                self.fine[w * 64 + word.trailing_zeros() as usize].clear();
                *word &= *word - 1;
            }
        }
        self.fine_len = 0;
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
