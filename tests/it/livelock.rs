//! Buffers linked to each other (issue 9): `greedy` makes progress and reaches the target, and
//! neither `greedy` nor `fifo` passes a workpiece back from the buffer it arrived in at the
//! instant it arrived, so the robot that takes it onward is asked.

use std::collections::HashMap;

use rmc_engine::policy::{run, Baseline, Controller, FifoPolicy};
use rmc_engine::{Action, DecisionPoint, Sim, SimConfig, StationKind};
use serde_json::Value;

use crate::{scenario, traced};

const CELL: &str = "tests/data/regressions/buffer-swap.ron";

/// Buffer-to-buffer moves in `jsonl`: (all of them, those that take a workpiece back to the
/// buffer it came from at the instant it arrived, those that go back at any time).
fn buffer_hops(jsonl: &str, buffers: &[&str]) -> (usize, usize, usize) {
    let mut placed: HashMap<String, (u64, String)> = HashMap::new();
    let mut came_from: HashMap<String, String> = HashMap::new();
    let (mut hops, mut same_instant, mut back) = (0, 0, 0);
    for line in jsonl.lines().skip(1) {
        let v: Value = serde_json::from_str(line).unwrap();
        let t = v["t"].as_u64().unwrap();
        let s = |k: &str| v[k].as_str().unwrap_or_default().to_owned();
        match v["ev"].as_str().unwrap() {
            "place" => {
                placed.insert(s("wp"), (t, s("station")));
            }
            "move_start" => {
                let (wp, from, to) = (s("wp"), s("from"), s("to"));
                if buffers.contains(&from.as_str()) && buffers.contains(&to.as_str()) {
                    hops += 1;
                    let is_back = came_from.get(&wp) == Some(&to);
                    same_instant += usize::from(is_back && placed.get(&wp) == Some(&(t, from.clone())));
                    back += usize::from(is_back);
                }
                came_from.insert(wp, from);
            }
            _ => {}
        }
    }
    (hops, same_instant, back)
}

#[test]
fn greedy_reaches_the_target_between_linked_buffers() {
    let sc = scenario(CELL);
    let parts: u64 = sc.types().iter().map(|t| t.quantity).sum();
    for seed in 0..20 {
        let (jsonl, sim) = traced(&sc, Baseline::Greedy, seed);
        assert_eq!(sim.outcome().unwrap().to_string(), "target_reached", "seed {seed}");
        let (hops, same_instant, back) = buffer_hops(&jsonl, &["BUF_IN", "BUF_OUT"]);
        // Each part goes IN -> BUF_IN -> BUF_OUT -> M -> OUT: one hop, never back.
        assert_eq!((hops as u64, same_instant, back), (parts, 0, 0), "seed {seed}");
        crate::physics::check_trace(&sc, &jsonl).unwrap();
    }
}

/// `fifo`, watched: how many buffer hops it takes out of a buffer the workpiece reached at this
/// very instant, and how many of those while it could have waited.
struct WatchedFifo {
    fifo: FifoPolicy,
    fresh_hops: usize,
    while_wait_allowed: usize,
}

impl Controller for WatchedFifo {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let a = self.fifo.decide(sim, point);
        if let Action::Move(i) = a {
            let sc = sim.scenario();
            let c = sim.candidates().find(|c| c.action == i).unwrap();
            let buffer = |s| sc.station(s).kind == StationKind::Buffer;
            if buffer(c.from) && buffer(c.to) && c.ready == sim.now() {
                self.fresh_hops += 1;
                self.while_wait_allowed += usize::from(point.wait_allowed);
            }
        }
        a
    }
}

#[test]
fn fifo_does_not_bounce_a_workpiece_at_one_instant() {
    let sc = scenario(CELL);
    let mut forced = 0;
    for seed in 0..20 {
        let (jsonl, sim) = traced(&sc, Baseline::Fifo, seed);
        let (hops, _, _) = buffer_hops(&jsonl, &["BUF_IN", "BUF_OUT"]);
        assert!(hops > 0, "seed {seed}: the cell did not exercise the buffer link");
        // On this cell that is enough: the feeder is asked before the shuttle comes back.
        assert_eq!(sim.outcome().unwrap().to_string(), "target_reached", "seed {seed}");
        let mut watched = WatchedFifo { fifo: FifoPolicy, fresh_hops: 0, while_wait_allowed: 0 };
        let mut sim = Sim::new(sc.clone(), SimConfig::default());
        run(&mut sim, seed, &mut watched).unwrap();
        assert_eq!(watched.while_wait_allowed, 0, "seed {seed}");
        forced += watched.fresh_hops;
    }
    // The hops it is forced to take (nothing pending, the feeder idle with nothing to do).
    assert!(forced > 0);
}
