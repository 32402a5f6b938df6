//! Shared by the benches: the shipped scenarios, the generated scaling cells, the trivial
//! first-feasible policy, episode profiles, and the bare-heap hold loop that is the limit.

#![allow(dead_code)]

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rmc_engine::policy::{run, Controller};
use rmc_engine::{Action, EndReason, ObsLayout, Scenario, Sim, SimConfig, Status};

/// The seed of every measured episode: every iteration does the same work.
pub const SEED: u64 = 1;

/// The criterion settings of the `engine` and `step` benches: 30 samples of 2 s each.
#[allow(dead_code)] // not every bench that includes this module uses it
pub fn quick() -> criterion::Criterion {
    criterion::Criterion::default()
        .sample_size(30)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2))
}

/// Every scenario in `scenarios/`, by file stem, in file-name order.
pub fn shipped() -> Vec<(String, Arc<Scenario>)> {
    // The root package's benches and the engine's profiling example share this module.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .map(|d| d.join("scenarios"))
        .find(|d| d.is_dir())
        .expect("scenarios/ beside the package or its workspace");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("scenarios/ is readable")
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            let src = std::fs::read_to_string(&p).unwrap();
            let sc =
                Scenario::from_ron(&src, &format!("scenarios/{name}.ron")).unwrap_or_else(|e| panic!("{e}"));
            (name, Arc::new(sc))
        })
        .collect()
}

/// The first feasible action of the deciding robot, as the simplest learner stand-in would pick.
#[inline]
pub fn first_feasible(sim: &Sim) -> Action {
    sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move)
}

/// The first-feasible policy as a `Controller`.
#[derive(Debug, Default, Clone, Copy)]
pub struct FirstFeasible;

impl Controller for FirstFeasible {
    fn decide(&mut self, sim: &Sim, _point: &rmc_engine::DecisionPoint) -> Action {
        first_feasible(sim)
    }
}

/// What one episode does, measured once outside the timed loop.
#[derive(Clone, Copy, Debug)]
pub struct Profile {
    /// Events popped from the queue (`EpisodeMetrics::events`).
    pub events: u64,
    pub decisions: u64,
    /// Mean number of pending events over the episode's decision points (at least 1).
    pub pending: usize,
}

/// Runs one episode of `sc` under `ctl` through the stepping API and profiles it.
pub fn profile(sc: &Arc<Scenario>, ctl: &mut dyn Controller, seed: u64) -> Profile {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    ctl.begin(&sim, seed);
    let mut step = sim.reset(seed);
    let (mut sum, mut n) = (0usize, 0usize);
    while let Status::Decide(dp) = step.status {
        sum += sim.pending();
        n += 1;
        let a = ctl.decide(&sim, &dp);
        step = sim.step(a).expect("the policy chose a feasible action");
    }
    let m = sim.metrics();
    Profile { events: m.events, decisions: m.decisions, pending: (sum / n.max(1)).max(1) }
}

/// Runs one episode with `run` (the timed body of `engine` and `scaling`).
#[inline]
pub fn episode(sim: &mut Sim, ctl: &mut dyn Controller, seed: u64) -> EndReason {
    run(sim, seed, ctl).expect("baseline policies choose feasible actions")
}

/// Runs one episode through the stepping API under the first-feasible policy; with `obs`, the
/// observation is written each step as a learner would (the timed body of `step`).
#[inline]
pub fn stepped(sim: &mut Sim, seed: u64, obs: Option<(&ObsLayout, &mut [f32])>) -> u64 {
    let mut step = sim.reset(seed);
    let mut n = 0;
    match obs {
        Some((layout, buf)) => {
            while let Status::Decide(_) = step.status {
                layout.write(sim, buf);
                std::hint::black_box(&buf);
                step = sim.step(first_feasible(sim)).expect("first feasible is feasible");
                n += 1;
            }
        }
        None => {
            while let Status::Decide(_) = step.status {
                step = sim.step(first_feasible(sim)).expect("first feasible is feasible");
                n += 1;
            }
        }
    }
    n
}

/// The limit: a bare `BinaryHeap` hold loop keyed like the engine's queue, `(time, seq)`.
///
/// One run pushes `pending` events, then pops `events` times; each of the first
/// `events - pending` pops pushes a new event a pseudo-random increment later, so the heap holds
/// `pending` events throughout and every run does exactly `events` pushes and pops.
#[derive(Debug)]
pub struct Hold {
    heap: BinaryHeap<Reverse<(u64, u64, u32)>>,
    incs: Vec<u64>,
}

impl Hold {
    pub fn new(seed: u64) -> Hold {
        // splitmix64: a fixed table of increments in 1..=20_000 ticks (up to 20 s).
        let mut x = seed;
        let incs = (0..1024)
            .map(|_| {
                x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = x;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                1 + (z ^ (z >> 31)) % 20_000
            })
            .collect();
        Hold { heap: BinaryHeap::new(), incs }
    }

    /// One hold run; returns a checksum so the work cannot be optimised away.
    pub fn run(&mut self, pending: usize, events: u64) -> u64 {
        let pending = (pending as u64).clamp(1, events.max(1));
        self.heap.clear();
        let mut seq = 0u64;
        for i in 0..pending {
            self.heap.push(Reverse((self.incs[i as usize & 1023], seq, i as u32)));
            seq += 1;
        }
        let mut pushes_left = events - pending;
        let mut sum = 0u64;
        while let Some(Reverse((t, _, ev))) = self.heap.pop() {
            sum = sum.wrapping_add(u64::from(ev));
            if pushes_left > 0 {
                pushes_left -= 1;
                let inc = self.incs[seq as usize & 1023];
                self.heap.push(Reverse((t + inc, seq, ev)));
                seq += 1;
            }
        }
        sum
    }
}

/// A generated cell of about `stations` stations: parallel flow lines fed by shared sources.
///
/// Each line is `M1 B1 M2 B2 M3 B3 M4` (four machines, three buffers of capacity 2) with two
/// robots: `a` serves the sources, `M1`, `B1` and `M2`, `b` serves `B2` to the sink. Three
/// workpiece types share every line; each route step lists the step's machine of every line as
/// alternatives (a flexible flow shop), and the links keep a workpiece on the line it entered.
/// Moves only go forward, so no policy can deadlock it: the episode runs until every type has
/// sent ten workpieces per line to the sink. Stations: `7 * lines + 4` (three sources, one sink).
pub fn line_cell_ron(stations: usize) -> String {
    let lines = ((stations.saturating_sub(4) + 3) / 7).max(1);
    let types = ["A", "B", "C"];
    // Processing seconds per stage, and a per-type offset, each drawn uniform +-1 s.
    let stage_s = [6.0, 9.0, 8.0, 7.0];
    let type_s = [0.0, 1.5, -1.0];
    let cols = (lines as f64).sqrt().ceil() as usize;
    let mut s = String::new();
    let _ = writeln!(s, "Scenario(\n    name: \"lines-{lines}\",\n    stations: [");
    let mid = ((cols as f64) * 1000.0, (lines.div_ceil(cols) as f64) * 250.0);
    for (i, t) in types.iter().enumerate() {
        let _ = writeln!(
            s,
            "        (name: \"S{t}\", kind: Source, pos: ({:.1}, {:.1})),",
            mid.0 - 100.0,
            mid.1 + 100.0 * i as f64
        );
    }
    let _ = writeln!(s, "        (name: \"OUT\", kind: Sink, pos: ({:.1}, {:.1})),", mid.0 + 100.0, mid.1);
    for l in 0..lines {
        let (ox, oy) = ((l % cols) as f64 * 2000.0, (l / cols) as f64 * 500.0);
        for k in 0..7 {
            let (x, y) = (ox + 200.0 * k as f64, oy);
            if k % 2 == 0 {
                let stage = k / 2;
                let _ = write!(
                    s,
                    "        (name: \"L{l}.M{}\", kind: Machine, pos: ({x:.1}, {y:.1}), process: {{",
                    stage + 1
                );
                for (ti, t) in types.iter().enumerate() {
                    let m = stage_s[stage] + type_s[ti];
                    let _ = write!(s, "\"{t}\": Uniform({:.1}, {:.1}), ", m - 1.0, m + 1.0);
                }
                let _ = writeln!(s, "}}),");
            } else {
                let _ = writeln!(
                    s,
                    "        (name: \"L{l}.B{}\", kind: Buffer(capacity: 2), pos: ({x:.1}, {:.1})),",
                    k / 2 + 1,
                    y + 150.0
                );
            }
        }
    }
    let _ = writeln!(s, "    ],\n    robots: [");
    for l in 0..lines {
        let _ = writeln!(
            s,
            "        (name: \"L{l}.a\", home: \"L{l}.M1\", speed: 1000.0, pick: 0.5, place: 0.5),"
        );
        let _ = writeln!(
            s,
            "        (name: \"L{l}.b\", home: \"L{l}.M4\", speed: 1000.0, pick: 0.5, place: 0.5),"
        );
    }
    let _ = writeln!(s, "    ],\n    types: [");
    for t in types {
        let _ = write!(s, "        (name: \"{t}\", source: \"S{t}\", quantity: {}, route: [", 10 * lines);
        for stage in 1..=4 {
            let _ = write!(s, "[");
            for l in 0..lines {
                let _ = write!(s, "\"L{l}.M{stage}\", ");
            }
            let _ = write!(s, "], ");
        }
        let _ = writeln!(s, "], sink: \"OUT\"),");
    }
    let _ = writeln!(s, "    ],\n    links: [");
    let all = "[\"A\", \"B\", \"C\"]";
    for l in 0..lines {
        for t in types {
            let _ = writeln!(
                s,
                "        (from: \"S{t}\", to: \"L{l}.M1\", types: [\"{t}\"], robots: [\"L{l}.a\"]),"
            );
        }
        let hops = [
            ("M1", "B1", 'a'),
            ("B1", "M2", 'a'),
            ("M2", "B2", 'a'),
            ("B2", "M3", 'b'),
            ("M3", "B3", 'b'),
            ("B3", "M4", 'b'),
        ];
        for (a, b, r) in hops {
            let _ = writeln!(
                s,
                "        (from: \"L{l}.{a}\", to: \"L{l}.{b}\", types: {all}, robots: [\"L{l}.{r}\"]),"
            );
        }
        let _ = writeln!(s, "        (from: \"L{l}.M4\", to: \"OUT\", types: {all}, robots: [\"L{l}.b\"]),");
    }
    let _ = writeln!(s, "    ],\n    limits: (time: 100000000.0, decisions: 1000000000000),\n)");
    s
}

/// The generated cell of about `stations` stations, validated.
pub fn line_cell(stations: usize) -> Arc<Scenario> {
    let src = line_cell_ron(stations);
    Arc::new(Scenario::from_ron(&src, "generated.ron").unwrap_or_else(|e| panic!("{e}")))
}
