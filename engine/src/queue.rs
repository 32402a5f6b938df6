//! The event queue: a binary heap ordered by `(time, seq)`, `seq` being the global insertion
//! counter, so events at the same tick run in the order they were scheduled.
//!
//! Keys are unique (no two events share a `seq`), so the order is total and the heap's
//! internal layout can never leak into the event order.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::time::Tick;

#[derive(Clone, Copy, Debug)]
struct Entry<E> {
    t: Tick,
    seq: u64,
    ev: E,
}

impl<E> Entry<E> {
    #[inline]
    fn key(&self) -> (Tick, u64) {
        (self.t, self.seq)
    }
}

impl<E> PartialEq for Entry<E> {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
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
    /// Reversed, so that `BinaryHeap` (a max-heap) pops the earliest `(time, seq)` first.
    #[inline]
    fn cmp(&self, other: &Self) -> Ordering {
        other.key().cmp(&self.key())
    }
}

/// Pending events, popped in ascending `(time, seq)`.
#[derive(Debug)]
pub struct EventQueue<E> {
    heap: BinaryHeap<Entry<E>>,
    seq: u64,
}

impl<E> Default for EventQueue<E> {
    fn default() -> Self {
        EventQueue { heap: BinaryHeap::new(), seq: 0 }
    }
}

impl<E: Copy> EventQueue<E> {
    /// Schedules `ev` at time `t`.
    #[inline]
    pub fn push(&mut self, t: Tick, ev: E) {
        let seq = self.seq;
        self.seq += 1;
        self.heap.push(Entry { t, seq, ev });
    }

    /// The time of the next event.
    #[inline]
    pub fn peek_time(&self) -> Option<Tick> {
        self.heap.peek().map(|e| e.t)
    }

    /// Removes and returns the next event.
    #[inline]
    pub fn pop(&mut self) -> Option<(Tick, E)> {
        self.heap.pop().map(|e| (e.t, e.ev))
    }

    /// Removes and returns the next event if it is due at `t`.
    #[inline]
    pub fn pop_at(&mut self, t: Tick) -> Option<E> {
        match self.heap.peek_mut() {
            Some(e) if e.t == t => Some(std::collections::binary_heap::PeekMut::pop(e).ev),
            _ => None,
        }
    }

    pub fn len(&self) -> usize {
        self.heap.len()
    }

    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }

    /// Empties the queue and restarts the sequence counter; keeps the allocation.
    pub fn clear(&mut self) {
        self.heap.clear();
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
        let order: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(order, vec![(0, 'e'), (3, 'b'), (3, 'd'), (5, 'a'), (5, 'c')]);
    }

    #[test]
    fn pop_at_takes_only_events_due_then() {
        let mut q = EventQueue::default();
        q.push(4, 'a');
        q.push(2, 'b');
        q.push(2, 'c');
        assert_eq!(q.pop_at(1), None);
        assert_eq!(q.pop_at(2), Some('b'));
        q.push(2, 'd');
        assert_eq!(q.pop_at(2), Some('c'));
        assert_eq!(q.pop_at(2), Some('d'));
        assert_eq!(q.pop_at(2), None);
        assert_eq!(q.len(), 1);
    }
}
