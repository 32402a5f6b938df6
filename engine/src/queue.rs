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

/// A scheduled event in the front array: its place there keeps the order of ties, so it
/// carries no `seq` (16 bytes for the engine's 8-byte events, against 24 with one).
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Slot<E> {
    t: Tick,
    ev: E,
}

/// A scheduled event behind the front array, ordered by `(t, seq)` alone. Laid out as a
/// [`Slot`] first (`repr(C)`), so that reading the next event from either is one address.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Entry<E> {
    t: Tick,
    ev: E,
    seq: u64,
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
