//! Heap allocations per steady-state step: a counting global allocator (it only counts, per
//! thread, and defers to the system allocator) shows that `Sim::step` with the trace off, the
//! mask, the candidates and the observation allocate nothing once an episode has warmed up.

#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

use rmc_engine::policy::{Controller, FifoPolicy};
use rmc_engine::{Action, ObsLayout, Scenario, Sim, SimConfig, Status};

use crate::{rel, scenario};

/// The system allocator, counting allocations made by the current thread (tests run on
/// several threads; only the measuring thread's count matters).
struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is passed unchanged to `System`, which upholds the `GlobalAlloc` contract;
// the counter is a const-initialised thread local without a destructor, so touching it neither
// allocates nor fails during thread teardown.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(Cell::get)
}

/// How a test policy picks: the first feasible action, or `fifo` through `Sim::candidates`.
#[derive(Clone, Copy, Debug)]
enum Pick {
    First,
    Fifo,
}

/// Allocations and steps over one episode after a warm-up episode with the same seed: every
/// step writes the observation and reads the mask, as a learner's loop does.
fn steady_state(sc: &Arc<Scenario>, pick: Pick, seed: u64) -> (u64, u64) {
    steady_state_observed(sc, pick, seed, true)
}

/// `steady_state`, writing the observation at every step or not (a large cell's flat
/// observation grows with the square of the cell).
fn steady_state_observed(sc: &Arc<Scenario>, pick: Pick, seed: u64, observe: bool) -> (u64, u64) {
    let layout = ObsLayout::new(sc);
    let mut obs = vec![0.0f32; if observe { layout.len() } else { 0 }];
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut fifo = FifoPolicy;
    let mut episode = |sim: &mut Sim, obs: &mut [f32]| {
        let mut st = sim.reset(seed);
        let before = allocs();
        let mut steps = 0;
        while let Status::Decide(dp) = st.status {
            if observe {
                layout.write(sim, obs);
            }
            let a = match pick {
                Pick::First => sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move),
                Pick::Fifo => fifo.decide(sim, &dp),
            };
            st = sim.step(a).unwrap();
            steps += 1;
        }
        (allocs() - before, steps)
    };
    episode(&mut sim, &mut obs);
    episode(&mut sim, &mut obs)
}

#[test]
fn steady_state_steps_do_not_allocate() {
    insta::glob!("../../scenarios", "*.ron", |file| {
        let sc = scenario(&rel(file));
        for pick in [Pick::First, Pick::Fifo] {
            for target in [None, Some(100)] {
                let sc = match target {
                    Some(n) => Arc::new(sc.with_target(n)),
                    None => Arc::clone(&sc),
                };
                let (n, steps) = steady_state(&sc, pick, 3);
                assert!(steps > 0);
                assert_eq!(
                    n,
                    0,
                    "{}, {pick:?}, target {target:?}: {n} allocations in {steps} steps",
                    rel(file)
                );
            }
        }
    });
}

/// The event queue's later tiers (the fine lists of the current coarse epoch, the index of the
/// later ones, the heap behind a long current list) hold events only in a cell with many
/// pending, as the generated line cells of about 1,000 and 10,000 stations (some 335 and 3,352
/// pending): each of their buffers, which events move between as epochs come and go, must be
/// as large after the first episode as the second needs (buffers swapped between the lists
/// broke this: 3 allocations in the 1,000-station cell's second episode).
#[test]
fn a_large_cells_steady_state_steps_do_not_allocate() {
    for stations in [1000, 10_000] {
        let sc = crate::generated::common::line_cell(stations);
        for pick in [Pick::First, Pick::Fifo] {
            let (n, steps) = steady_state_observed(&sc, pick, 3, false);
            assert!(steps > 1000);
            assert_eq!(n, 0, "{stations} stations, {pick:?}: {n} allocations in {steps} steps");
        }
    }
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocs();
    let v: Vec<u64> = std::hint::black_box(vec![1, 2, 3]);
    assert_eq!(allocs() - before, 1);
    drop(v);
}
