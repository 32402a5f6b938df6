//! The queue's tests: its order against a plain `BinaryHeap<Reverse<(t, seq)>>`, and its
//! invariants (`EventQueue::check`).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::levels::{COARSE, FINE, RING, SMALL, SORTED};
use super::*;

/// The widest epoch's ticks.
const EPOCH_TICKS: Tick = 1 << COARSE;

impl<E: Copy> EventQueue<E> {
    /// The time of the next event.
    fn peek_time(&self) -> Option<Tick> {
        match self.n {
            0 => self.back.now.last().map(|e| e.t),
            n => Some(self.front[n].t),
        }
    }

    /// Panics unless the front and the levels hold their invariants.
    fn check(&self) {
        let key = |e: &Entry<E>| (e.t, e.seq);
        // The front's ties are in their order by place (the earlier pushed, the later placed).
        let front = &self.front[1..=self.n];
        assert!(front.windows(2).all(|w| w[0].t >= w[1].t), "front not latest first");
        let b = &self.back;
        let mut all: Vec<(Tick, u64)> = b.now.iter().map(key).collect();
        all.extend(b.over.iter().map(|Reverse(e)| key(e)));
        assert!(b.over.iter().all(|Reverse(e)| e.t >> b.shift <= b.current), "over past its epoch");
        let current = all.len();
        assert!(b.now.windows(2).all(|w| key(&w[0]) > key(&w[1])), "now not latest first");
        let over_min = b.over.peek().map(|Reverse(e)| key(e));
        assert!(b.now.first().map(key) < over_min || over_min.is_none(), "over not after now");
        assert!(b.over.is_empty() || !b.now.is_empty(), "over without now");
        assert!(b.now.iter().all(|e| e.t >> b.shift <= b.current), "now past its epoch");
        let first = b.now.iter().chain(b.over.iter().map(|Reverse(e)| e)).map(|e| e.t).min();
        assert_eq!(b.head, first.unwrap_or(Tick::MAX), "head");
        assert_eq!(self.front[0].t, b.head, "the sentinel");
        let coarse = b.current >> (COARSE - b.shift);
        assert_eq!(b.coarse, coarse, "the current coarse epoch");
        let mask = (FINE >> b.shift) - 1;
        let mut fine_len = 0;
        for (i, list) in b.fine.iter().enumerate() {
            assert_eq!(b.bits[i / 64] >> (i % 64) & 1 == 1, !list.is_empty(), "bit {i}");
            for e in list {
                let n = e.t >> b.shift;
                assert!(e.t >> COARSE == coarse && n > b.current && n as usize & mask == i);
                all.push(key(e));
            }
            in_push_order(list);
            fine_len += list.len();
        }
        assert_eq!(fine_len, b.fine_len, "fine_len");
        for (s, list) in b.ring.iter().enumerate() {
            assert_eq!(b.ring_bits >> s & 1 == 1, !list.is_empty(), "ring bit {s}");
            for e in list {
                let c = e.t >> COARSE;
                assert!(c > coarse && c - coarse <= RING as u64 && c as usize % RING == s, "ring slot {s}");
                all.push(key(e));
            }
            in_push_order(list);
        }
        for (e, _) in b.epochs.iter() {
            assert!(e.n > coarse + RING as u64, "an indexed epoch the ring reaches");
            let list = &b.lists[e.list as usize];
            assert!(!list.is_empty() && list.iter().all(|x| x.t >> COARSE == e.n));
            in_push_order(list);
            all.extend(list.iter().map(key));
        }
        assert_eq!(all.len(), b.len, "len");
        // The current epoch's events (`now` and `over`) before the rest.
        let current_max = all[..current].iter().max();
        if let (Some(c), Some(m)) = (current_max, all[current..].iter().min()) {
            assert!(c < m, "the current epoch not before the rest");
        }
        // A tie of the front and the levels pops from the front first.
        if let (Some(f), Some(m)) = (front.first(), all.iter().min()) {
            assert!(f.t <= m.0, "front not before the levels");
        }
        assert!(self.down < UP && UP <= self.seq, "the counters crossed");
    }
}

/// A fine or coarse list holds events pushed behind the front array only, in the order pushed
/// (`seq` counting up), which the promotion's sort by time alone relies on for ties.
fn in_push_order<E>(list: &[Entry<E>]) {
    assert!(list.iter().all(|e| e.seq >= UP), "an entry handed back by the front in a list");
    assert!(list.windows(2).all(|w| w[0].seq < w[1].seq), "a list not in push order");
}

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
        assert_eq!(order, [(0, 6), (e - 1, 1), (e - 1, 5), (e, 3), (2 * e + 7, 4), (3 * e, 0), (3 * e, 2)]);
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

/// Against a reference heap on `(time, seq)` over long seeded runs with monotone times: many
/// ties, huge gaps (up to the end of time), bursts of thousands pending and their drain,
/// and clears; the invariants checked as it goes.
#[test]
fn matches_a_plain_heap_over_seeded_runs() {
    for seed in 1..=6u64 {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut q = EventQueue::default();
        let mut reference = BinaryHeap::new();
        let (mut seq, mut now, mut target, mut checked) = (0u64, 0u64, 4usize, 0usize);
        let mut spread = 50_000;
        // Events at the end of time stay pending until the final drain: `live` counts the
        // others, which set the phase's pending count.
        let end = |t: Tick| t >= 1 << 62;
        let mut live = 0usize;
        for i in 0..200_000u32 {
            if i % 10_000 == 0 {
                // A new phase: a few pending, a burst, thousands, or back to few.
                target = [1, 4, 40, 600, 3_000, 8_000][(next() % 6) as usize];
                // Dense (epochs of a tick or two) or sparse (the widest epochs).
                spread = [2_000, 50_000, 1 << 22][(next() % 3) as usize];
            }
            if next() % 50_000 == 0 {
                q.clear();
                reference.clear();
                (seq, live) = (0, 0);
                now = next() % 1_000;
            }
            let pushes = if live < target { 1 + next() % 3 } else { next() % 2 };
            for _ in 0..pushes {
                let dt = match next() % 64 {
                    0..=19 => 0,
                    20..=39 => next() % 64,
                    40..=58 => next() % spread,
                    59..=61 => next() % (1 << 24),
                    62 => next() % (1 << 40),
                    _ => Tick::MAX,
                };
                let t = now.saturating_add(dt);
                q.push(t, i);
                reference.push(Reverse((t, seq, i)));
                seq += 1;
                live += usize::from(!end(t));
            }
            let pops = if live > target { 2 } else { 1 };
            for _ in 0..pops.min(live) {
                let Reverse((t, _, v)) = reference.pop().expect("live events");
                assert_eq!(q.peek_time(), Some(t), "seed {seed}, step {i}");
                assert_eq!(q.pop(), Some((t, v)), "seed {seed}, step {i}");
                now = t;
                live -= 1;
            }
            assert_eq!(q.len(), reference.len());
            // The checks cost as much as the queue holds: spread them out.
            checked += 1;
            if checked * 64 > q.len() {
                q.check();
                checked = 0;
            }
        }
        while let Some(Reverse((t, _, v))) = reference.pop() {
            assert_eq!(q.pop(), Some((t, v)), "seed {seed}, drain");
        }
        assert!(q.is_empty());
        q.check();
    }
}

/// A burst of events at one instant, behind an earlier and a later one: they pop in insertion
/// order (and go to the current epoch's heap once its sorted list is full).
#[test]
fn a_burst_at_one_instant_keeps_insertion_order() {
    let mut q = EventQueue::default();
    q.push(5_000, u32::MAX);
    for v in 0..20_000 {
        q.push(7, v);
    }
    q.push(6, u32::MAX - 1);
    q.check();
    assert!(q.back.over.len() > 10_000);
    assert_eq!(q.pop(), Some((6, u32::MAX - 1)));
    for v in 0..20_000 {
        assert_eq!(q.pop(), Some((7, v)));
    }
    assert_eq!(q.pop(), Some((5_000, u32::MAX)));
    assert!(q.is_empty());
}

/// A queue and a plain heap on `(time, seq)` fed the same events: each pop is checked against
/// the heap's.
#[derive(Default)]
struct Paired {
    q: EventQueue<u64>,
    reference: BinaryHeap<Reverse<(Tick, u64)>>,
    seq: u64,
}

impl Paired {
    fn push(&mut self, t: Tick) {
        self.q.push(t, self.seq);
        self.reference.push(Reverse((t, self.seq)));
        self.seq += 1;
    }

    /// The next event's time, after checking that the queue and the heap agree on the event.
    fn pop(&mut self) -> Option<Tick> {
        let got = self.q.pop();
        assert_eq!(got.map(Reverse), self.reference.pop());
        got.map(|(t, _)| t)
    }
}

/// A cluster of events inside one fine epoch of a later coarse epoch: when its list becomes
/// the current one, all but its earliest `SORTED` events go behind it into the heap, and
/// events pushed into the cluster while it is popped keep the order.
#[test]
fn a_promoted_cluster_keeps_its_order() {
    let mut p = Paired::default();
    // Enough pending before it that the cluster's epoch goes to the ring, not taken directly.
    for i in 0..200 {
        p.push(10 + i);
    }
    let at = 5 * EPOCH_TICKS;
    for i in 0..8_000 {
        p.push(at + i % 2);
    }
    p.q.check();
    let mut popped = 0;
    let mut first = true;
    while let Some(t) = p.pop() {
        if t >= at && first {
            // The cluster's first pop: its list was promoted whole, its later part is behind.
            first = false;
            assert!(p.q.back.now.len() < SORTED && p.q.back.over.len() >= 8_000 - SORTED, "not spilled");
        }
        popped += 1;
        // Into the cluster while it is popped: at its second tick, and at the tick popped.
        if t >= at && popped % 3 == 0 && popped < 9_000 {
            p.push(at + 1);
            p.push(t);
        }
        if popped % 500 == 0 {
            p.q.check();
        }
    }
    assert!(p.reference.is_empty() && !first);
}

/// Events in a coarse epoch past the ring's reach (in the index), and ties pushed into the
/// same epoch once the ring reaches it: the earlier pushed pop first, through the move from the
/// index into the ring, an empty ring (the index's epoch taken directly) and a clear.
#[test]
fn an_indexed_epoch_keeps_its_order_when_the_ring_reaches_it() {
    let mut p = Paired::default();
    for round in 0..2 {
        let base = round * 1_000 * EPOCH_TICKS;
        // Enough pending that later events go to the ring and the index, not the current list.
        for i in 0..2 * SMALL as u64 {
            p.push(base + i);
        }
        // Two far epochs: one that the ring reaches while events run up to it, one after a gap
        // that only the index holds (the ring empty when it comes).
        let (near, far) = (base + (RING as u64 + 40) * EPOCH_TICKS + 5, base + 700 * EPOCH_TICKS + 3);
        for t in [near, far, near + 1, far, near] {
            p.push(t);
        }
        p.q.check();
        assert_eq!(p.q.back.epochs.len(), 2, "both far epochs indexed");
        let mut moved = false;
        while let Some(t) = p.pop() {
            // A chain of events an epoch apart up to `near`, each pushing ties of the far
            // events once the ring reaches `near`'s epoch.
            if t < near - EPOCH_TICKS && t + EPOCH_TICKS < near {
                p.push(t + EPOCH_TICKS);
            }
            if t + (RING as u64 - 8) * EPOCH_TICKS >= near && !moved {
                // The ring reaches `near`'s epoch: it moved there from the index.
                moved = true;
                assert_eq!(p.q.back.epochs.len(), 1, "round {round}");
                for t in [near, near + 1, far, near] {
                    p.push(t);
                }
            }
            p.q.check();
        }
        assert!(moved && p.reference.is_empty(), "round {round}");
        p.push(base + 9 * EPOCH_TICKS);
        p.q.clear();
        p.reference.clear();
    }
}

/// An instant's loop as the engine runs it: `pop_until` the time limit, then `pop_at` until
/// the next event is later, in the front array, behind it (past its size), and at the end of
/// time; then a limit that stops before the next event, and an empty queue.
#[test]
fn an_instant_is_popped_until_the_limit_then_at_its_time() {
    let mut q = EventQueue::default();
    for v in 0..2 * FRONT as u32 {
        q.push(4, v);
    }
    q.push(9, 100);
    q.push(Tick::MAX, 200);
    q.push(Tick::MAX, 201);
    let mut instants = Vec::new();
    while let Next::Event(t, first) = q.pop_until(Tick::MAX) {
        let mut evs = vec![first];
        while let Some(v) = q.pop_at(t) {
            evs.push(v);
        }
        q.check();
        instants.push((t, evs));
    }
    let want = vec![(4, (0..2 * FRONT as u32).collect()), (9, vec![100]), (Tick::MAX, vec![200, 201])];
    assert_eq!(instants, want);
    assert!(q.is_empty() && q.pop_at(Tick::MAX).is_none() && q.pop_at(4).is_none());
    assert_eq!(q.pop_until(Tick::MAX), Next::Empty);
    assert_eq!(q.pop_until(0), Next::Empty);
    // Later than the limit, in the front array and behind it: it stays.
    for v in 0..2 * FRONT as u32 {
        q.push(10, v);
    }
    assert_eq!(q.pop_until(9), Next::Later);
    assert_eq!(q.len(), 2 * FRONT);
    for v in 0..2 * FRONT as u32 {
        assert_eq!(q.pop_until(10), Next::Event(10, v));
        assert_eq!(q.pop_until(9), if q.is_empty() { Next::Empty } else { Next::Later });
    }
}

/// `peek_nth` names the next events in the order they pop, as far as it sees (the front array
/// and the current list), through few and many pending, epochs promoted and bursts.
#[test]
fn peek_nth_sees_the_next_events_in_pop_order() {
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut q = EventQueue::default();
    let (mut now, mut seen) = (0u64, 0usize);
    for i in 0..40_000u32 {
        let target = [2usize, 30, 3_000][(i / 5_000 % 3) as usize];
        let pushes = if q.len() < target { 1 + next() % 3 } else { next() % 2 };
        for _ in 0..pushes {
            let dt = match next() % 8 {
                0 => 0,
                1..=5 => next() % 4_096,
                _ => next() % 100_000,
            };
            q.push(now + dt, i);
        }
        let ahead: Vec<u32> = (0..).map_while(|k| q.peek_nth(k).copied()).collect();
        assert!(q.is_empty() || !ahead.is_empty(), "step {i}: the next event is always seen");
        seen = seen.max(ahead.len());
        // A copy costs as much as the queue holds: every 16th step.
        if i % 16 == 0 {
            let mut copy = q.clone();
            for (k, &ev) in ahead.iter().enumerate() {
                assert_eq!(copy.pop().map(|(_, e)| e), Some(ev), "step {i}, {k} ahead");
            }
        }
        if let Some((t, ev)) = q.pop() {
            assert_eq!(Some(ev), ahead.first().copied(), "step {i}");
            now = t;
        }
    }
    assert!(seen > FRONT, "the current list is seen past the front array ({seen})");
}
