//! The event queue: the `priority-queue` crate ordered by `(time, seq)`, `seq` being the global
//! insertion counter, so events at the same tick run in the order they were scheduled.
//!
//! Keys are unique (no two events share a `seq`), so the order is total and the queue's
//! internal layout can never leak into the event order. Items are keyed by `seq` with a
//! one-multiply hash: the keys are consecutive integers, so SipHash would only cost time.

use std::cmp::Reverse;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use priority_queue::PriorityQueue;

use crate::time::Tick;

/// A multiplicative hash of the sequence number.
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

#[derive(Clone, Copy, Debug)]
struct Entry<E> {
    seq: u64,
    ev: E,
}

impl<E> PartialEq for Entry<E> {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        self.seq == other.seq
    }
}
impl<E> Eq for Entry<E> {}
impl<E> Hash for Entry<E> {
    #[inline]
    fn hash<H: Hasher>(&self, h: &mut H) {
        h.write_u64(self.seq);
    }
}

/// Pending events, popped in ascending `(time, seq)`.
#[derive(Debug)]
pub struct EventQueue<E> {
    pq: PriorityQueue<Entry<E>, Reverse<(Tick, u64)>, BuildHasherDefault<SeqHasher>>,
    seq: u64,
}

impl<E> Default for EventQueue<E> {
    fn default() -> Self {
        EventQueue { pq: PriorityQueue::with_default_hasher(), seq: 0 }
    }
}

impl<E: Copy> EventQueue<E> {
    /// Schedules `ev` at time `t`.
    #[inline]
    pub fn push(&mut self, t: Tick, ev: E) {
        let seq = self.seq;
        self.seq += 1;
        self.pq.push(Entry { seq, ev }, Reverse((t, seq)));
    }

    /// The time of the next event.
    #[inline]
    pub fn peek_time(&self) -> Option<Tick> {
        self.pq.peek().map(|(_, p)| p.0 .0)
    }

    /// Removes and returns the next event.
    #[inline]
    pub fn pop(&mut self) -> Option<(Tick, E)> {
        self.pq.pop().map(|(e, p)| (p.0 .0, e.ev))
    }

    /// Removes and returns the next event if it is at time `t`.
    #[inline]
    pub fn pop_at(&mut self, t: Tick) -> Option<E> {
        if self.peek_time() == Some(t) {
            self.pop().map(|(_, e)| e)
        } else {
            None
        }
    }

    pub fn len(&self) -> usize {
        self.pq.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pq.is_empty()
    }

    /// Empties the queue and restarts the sequence counter; keeps the allocation.
    pub fn clear(&mut self) {
        self.pq.clear();
        self.seq = 0;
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
        assert_eq!(q.pop_at(1), None);
        let order: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(order, vec![(0, 'e'), (3, 'b'), (3, 'd'), (5, 'a'), (5, 'c')]);
    }
}
