//! The event queue's levels behind its front array (see the parent module's header): the
//! current fine epoch's sorted list and the heap behind it, the current coarse epoch's fine
//! lists, the ring of the next coarse epochs and the index of the later ones; and the entry
//! they hold, with its `seq`.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use priority_queue::PriorityQueue;

use crate::time::Tick;

/// A coarse epoch is 2^11 ticks, about two seconds.
pub(super) const COARSE: u32 = 11;

/// The most fine lists: fine epochs of one tick.
pub(super) const FINE: usize = 1 << COARSE;

/// The events a fine epoch is cut to hold, about.
pub(super) const PER_FINE: usize = 4;

/// The coarse epochs after the current one that the ring holds (at 10,000 stations events go
/// at most 20 ahead); later ones go to the index.
pub(super) const RING: usize = 64;

/// While it holds fewer than this many events and nothing else is pending, the current list
/// takes later events directly. Few: a longer current list costs each push a binary search and
/// a shift of half the list, where the ring costs an index (the 102-station line cell, 45
/// events pending, all of them in the current list with 64 here: 892 instructions per event,
/// 806 with 8; see BENCHMARKS.md).
pub(super) const SMALL: usize = 8;

/// The most events the current list keeps sorted; more (pushed, or promoted with a list) go to
/// its heap (`Levels::over`).
pub(super) const SORTED: usize = 128;

/// A multiplicative hash of an epoch number.
#[derive(Default, Clone, Copy, Debug)]
pub(super) struct SeqHasher(u64);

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

/// A scheduled event behind the front array, ordered by `(t, seq)` alone. Laid out as a
/// [`Slot`] first (`repr(C)`), so that reading the next event from either is one address.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub(super) struct Entry<E> {
    pub(super) t: Tick,
    pub(super) ev: E,
    pub(super) seq: u64,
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
pub(super) struct Epoch {
    pub(super) n: u64,
    pub(super) list: u32,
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

/// The events behind the front array: the current fine epoch's events, the later fine epochs
/// of the current coarse epoch, the ring of the next coarse epochs and the index of the later
/// ones.
#[derive(Clone, Debug)]
pub(super) struct Levels<E> {
    /// The current fine epoch's events (and any scheduled before it), latest first.
    pub(super) now: Vec<Entry<E>>,
    /// More of them, each later than all of `now`, once `now` holds [`SORTED`] (a burst at one
    /// instant): a binary heap, so that a burst costs each event a logarithm, not a shift of a
    /// long sorted list. `now` is refilled from it when it runs empty.
    pub(super) over: BinaryHeap<Reverse<Entry<E>>>,
    /// The time of `now`'s last entry, the earliest event here; `Tick::MAX` when there is none
    /// (an event at `Tick::MAX` then goes behind the front array, where it stays in order).
    pub(super) head: Tick,
    /// The current fine epoch, `t >> shift`: every event in `now` is in it or earlier.
    pub(super) current: u64,
    /// The current coarse epoch's fine epochs are `2^shift` ticks, `2^(COARSE - shift)` of them.
    pub(super) shift: u32,
    /// The current coarse epoch, `current >> (COARSE - shift)`.
    pub(super) coarse: u64,
    /// The current coarse epoch's fine epochs after the current one, the one numbered `n` at
    /// `n % 2^(COARSE - shift)`: unordered lists. Empty until a queue first needs them.
    pub(super) fine: Vec<Vec<Entry<E>>>,
    /// Which of `fine`'s lists hold events, a bit each.
    pub(super) bits: [u64; FINE / 64],
    /// The events in `fine`.
    pub(super) fine_len: usize,
    /// The next [`RING`] coarse epochs after the current one, the one numbered `c` at
    /// `c % RING`: unordered lists.
    pub(super) ring: [Vec<Entry<E>>; RING],
    /// Which of `ring`'s lists hold events, a bit each.
    pub(super) ring_bits: u64,
    /// Later coarse epochs with events (past the ring's), earliest first.
    pub(super) epochs: PriorityQueue<Epoch, Reverse<u64>, BuildHasherDefault<SeqHasher>>,
    /// The event lists of `epochs`, and lists not in use (`free`).
    pub(super) lists: Vec<Vec<Entry<E>>>,
    pub(super) free: Vec<u32>,
    pub(super) len: usize,
}

impl<E> Default for Levels<E> {
    fn default() -> Self {
        Levels {
            now: Vec::new(),
            over: BinaryHeap::new(),
            head: Tick::MAX,
            current: 0,
            shift: COARSE,
            coarse: 0,
            fine: Vec::new(),
            bits: [0; FINE / 64],
            fine_len: 0,
            ring: std::array::from_fn(|_| Vec::new()),
            ring_bits: 0,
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
    pub(super) fn push(&mut self, entry: Entry<E>) {
        let c = entry.t >> COARSE;
        let coarse = self.coarse;
        self.len += 1;
        if c > coarse {
            // A short current list takes later events too while nothing else is pending: a
            // cell with few events pending never touches the fine lists, the ring or the index.
            if self.now.len() < SMALL && self.fine_len == 0 && self.ring_bits == 0 && self.epochs.is_empty() {
                (self.shift, self.current, self.coarse) = (COARSE, c, c);
                self.push_now(entry);
            } else if c - coarse <= RING as u64 {
                let s = c as usize % RING;
                self.ring_bits |= 1 << s;
                self.ring[s].push(entry);
            } else {
                self.push_far(c, entry);
            }
        } else if self.len == 1 {
            // The levels were empty: the current epoch becomes this one's.
            (self.shift, self.current, self.coarse) = (COARSE, c, c);
            self.push_now(entry);
        } else if entry.t >> self.shift > self.current {
            // Into the current coarse epoch, after the current fine epoch.
            let i = (entry.t >> self.shift) as usize & ((FINE >> self.shift) - 1);
            self.bits[i / 64] |= 1 << (i % 64);
            self.fine[i].push(entry);
            self.fine_len += 1;
        } else {
            self.push_now(entry);
        }
    }

    /// Into the current fine epoch (or before it): its sorted list, or the heap behind it.
    #[inline(never)]
    fn push_now(&mut self, entry: Entry<E>) {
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
    }

    /// Into coarse epoch `c`, past the ring: its list in the index.
    #[inline(never)]
    fn push_far(&mut self, c: u64, entry: Entry<E>) {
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

    /// Out of line, as `push`.
    #[inline(never)]
    pub(super) fn pop(&mut self) -> Option<Entry<E>> {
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
    /// events are first spread over fine lists of about `PER_FINE` events each. Out of line:
    /// one pop in some ten promotes, and the others need none of its registers.
    #[inline(never)]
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
        } else if self.next_coarse() {
            // Few events: sorted into `now` whole.
            return;
        } else {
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
        // The fine list's events become the current ones (copied: every list keeps its own
        // buffer, so that an episode run again finds each as large as it grew the first time).
        sort_into(&mut self.now, &mut self.fine[i]);
        self.fine_len -= self.now.len();
        self.spill();
    }

    /// Makes the next coarse epoch the current one (the fine lists are empty): the ring's
    /// first, or the index's when the ring is empty (every indexed epoch is past the ring's).
    /// Its events are spread over `2^k` fine lists, or, if `k` is 0, sorted into `now` (which
    /// it says).
    fn next_coarse(&mut self) -> bool {
        // The epoch, and its index list (`None`: its ring slot).
        let (c, indexed) = if self.ring_bits != 0 {
            let next = self.coarse + 1;
            let c =
                next + u64::from(self.ring_bits.rotate_right((next % RING as u64) as u32).trailing_zeros());
            let s = c as usize % RING;
            self.ring_bits &= !(1 << s);
            (c, None)
        } else {
            let (epoch, _) = self.epochs.pop().expect("pending events beyond the fine lists");
            self.free.push(epoch.list);
            (epoch.n, Some(epoch.list as usize))
        };
        // Taken out and put back emptied: every list keeps its own buffer, so that an episode
        // run again finds each as large as it grew the first time (no allocation).
        let mut list = std::mem::take(self.coarse_list(c, indexed));
        let k = list.len();
        let lists = (k / PER_FINE).max(1).ilog2().min(COARSE);
        self.shift = COARSE - lists;
        (self.current, self.coarse) = (c << lists, c);
        if lists == 0 {
            sort_into(&mut self.now, &mut list);
        } else {
            if self.fine.is_empty() {
                self.fine.resize_with(FINE, Vec::new);
            }
            let mask = (1usize << lists) - 1;
            for e in list.drain(..) {
                let i = (e.t >> self.shift) as usize & mask;
                self.bits[i / 64] |= 1 << (i % 64);
                self.fine[i].push(e);
            }
            self.fine_len = k;
        }
        *self.coarse_list(c, indexed) = list;
        // The indexed epochs that the ring now reaches move into it before any push can go
        // there: their slots are those of the epochs after the previous current one up to `c`,
        // all empty.
        while let Some((e, _)) = self.epochs.peek() {
            if e.n > c + RING as u64 {
                break;
            }
            let (e, _) = self.epochs.pop().expect("peeked");
            self.free.push(e.list);
            let s = e.n as usize % RING;
            self.ring_bits |= 1 << s;
            self.ring[s].append(&mut self.lists[e.list as usize]);
        }
        if lists == 0 {
            self.spill();
        }
        lists == 0
    }

    /// Coarse epoch `c`'s list: index list `indexed`, or else its ring slot.
    fn coarse_list(&mut self, c: u64, indexed: Option<usize>) -> &mut Vec<Entry<E>> {
        match indexed {
            Some(l) => &mut self.lists[l],
            None => &mut self.ring[c as usize % RING],
        }
    }

    /// Of a promoted list sorted into `now`, a list of more than [`SORTED`] events (a cluster
    /// inside one fine epoch) keeps its earliest `SORTED` there and puts the rest in `over`
    /// (empty at a promotion), as a burst pushed one by one would be, so that a push into the
    /// cluster does not shift a long list.
    fn spill(&mut self) {
        if self.now.len() > SORTED {
            let rest = self.now.len() - SORTED;
            self.over.extend(self.now.drain(..rest).map(Reverse));
        }
        self.head = self.now.last().expect("an epoch with events").t;
    }

    #[inline]
    pub(super) fn clear(&mut self) {
        self.now.clear();
        self.over.clear();
        self.head = Tick::MAX;
        self.len = 0;
        // A queue that never used the fine lists or the index (a small cell's) has nothing
        // more to empty.
        if self.fine_len > 0 || self.ring_bits != 0 || !self.lists.is_empty() {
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
        while self.ring_bits != 0 {
            self.ring[self.ring_bits.trailing_zeros() as usize].clear();
            self.ring_bits &= self.ring_bits - 1;
        }
        self.epochs.clear();
        for list in &mut self.lists {
            list.clear();
        }
        self.free.clear();
        self.free.extend((0..self.lists.len() as u32).rev());
    }
}

/// The longest list sorted by the insertion of [`sort_into`]; longer ones by the generic sort.
const INSERTED: usize = 32;

/// Moves a fine or coarse list's events into `now` (empty), latest first, and empties the list.
///
/// A list holds its events in `seq` order: only events pushed behind the front array with the
/// counter that counts up reach the lists (an entry the front hands back is not later than the
/// levels' head, so it goes to `now`), each appended in the order pushed, and a coarse list is
/// spread over empty fine lists in its order. So ties need no look at `seq`: the list is copied
/// as it is and sorted by time alone, from its end, by an insertion that puts each event after
/// the ties already placed (all of a later `seq`), as `now` wants. The lists are short (about
/// 11 events at 10,000 stations, at most 29), where an insertion on one key beats the generic
/// sort; past [`INSERTED`] events the generic sort on `(t, seq)` keeps the cost `n log n`.
#[inline]
fn sort_into<E: Copy>(now: &mut Vec<Entry<E>>, list: &mut Vec<Entry<E>>) {
    if list.len() > INSERTED {
        sort_long(now, list);
        return;
    }
    now.append(list);
    let a = now.as_mut_slice();
    let n = a.len();
    for i in (0..n.saturating_sub(1)).rev() {
        let x = a[i];
        let mut j = i;
        while j + 1 < n && a[j + 1].t >= x.t {
            a[j] = a[j + 1];
            j += 1;
        }
        a[j] = x;
    }
}

/// A long list (a burst at one instant scheduled ahead, say), where the insertion would shift
/// past every tie, quadratic in its length: the generic sort on `(t, seq)`, out of line.
#[cold]
#[inline(never)]
fn sort_long<E: Copy>(now: &mut Vec<Entry<E>>, list: &mut Vec<Entry<E>>) {
    now.append(list);
    now.sort_unstable_by(|a, b| b.cmp(a));
}
