//! Extreme sizes: a trillion workpieces, thousands of stations, times at the cap. Memory stays
//! bounded with the trace off, nothing overflows, and values out of range are refused by
//! validation with a position, not wrapped or saturated in silence.

use std::fmt::Write as _;
use std::sync::Arc;
use std::time::Instant;

use rmc_engine::policy::{run, Baseline};
use rmc_engine::scenario::{Limits, MAX_QUANTITY};
use rmc_engine::{EndReason, Scenario, Sim, SimConfig};

use crate::physics::check_trace;
use crate::random_cells::Checked;
use crate::{scenario, traced};

/// Peak resident memory of this process, kB (Linux; 0 elsewhere).
fn peak_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

#[test]
fn a_trillion_workpieces_cost_no_memory() {
    let srmc = scenario("scenarios/srmc.ron");
    let sc = srmc.with_target(1_000_000_000_000);
    let sc = Arc::new(sc.with_limits(Limits { decisions: 20_000, ..sc.limits() }).unwrap());
    let before = peak_rss_kb();
    for policy in [Baseline::Random, Baseline::Fifo, Baseline::Greedy] {
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        let end = run(&mut sim, 3, &mut Checked(policy.controller())).unwrap();
        assert!(end.is_truncation() || end == EndReason::Deadlock, "{end:?}");
        sim.check_invariants().unwrap();
        for t in sc.type_ids() {
            assert_eq!(
                sim.waiting_at_source(t) + (1_000_000_000_000 - sim.left_at_source(t)),
                1_000_000_000_000
            );
        }
        let m = sim.metrics();
        assert_eq!(m.types[0].target, 1_000_000_000_000);
    }
    // A workpiece object exists only once a robot takes it: the runs above hold a handful.
    // (Other tests share the process, so the bound is loose; a workpiece object per part
    // would need terabytes.)
    let grown = peak_rss_kb().saturating_sub(before);
    assert!(grown < 1_000_000, "peak memory grew by {grown} kB");
}

#[test]
fn largest_quantity_with_interval_releases_runs() {
    // MAX_QUANTITY parts, one released per millisecond for as long as the limit allows.
    let src = std::fs::read_to_string(crate::root().join("scenarios/srmc.ron")).unwrap();
    let src = src
        .replace(
            "quantity: 20, route: [\"M1\"",
            &format!("quantity: {MAX_QUANTITY}, interval: 0.001, route: [\"M1\""),
        )
        .replace("limits: (time: 7200.0, decisions: 100000)", "limits: (time: 30.0, decisions: 100000)");
    let sc = Arc::new(Scenario::from_ron(&src, "srmc-flood.ron").unwrap());
    assert_eq!(sc.types()[0].quantity, MAX_QUANTITY);
    for policy in Baseline::ALL {
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        let end = run(&mut sim, 1, &mut Checked(policy.controller())).unwrap();
        assert_eq!(end, EndReason::TimeLimit);
        sim.check_invariants().unwrap();
        // Releases at 0, 1, …, 30000 ms.
        let t0 = sc.type_ids().next().unwrap();
        assert_eq!(sim.waiting_at_source(t0) + (MAX_QUANTITY - sim.left_at_source(t0)), 30_001);
    }
    // The largest total: a trace would hold MAX_QUANTITY lines, so only sizes are checked.
    assert_eq!(sc.total_quantity(), MAX_QUANTITY + 20);
}

/// A chain of `n` machines, each a step of one route, with a buffer between each pair.
fn chain(n: usize, types: usize) -> String {
    let mut o = String::from(
        "Scenario(name: \"chain\", stations: [\n(name: \"IN\", kind: Source, pos: (0.0, 0.0)),\n",
    );
    let procs: Vec<String> = (0..types).map(|t| format!("\"T{t}\": Fixed(0.5)")).collect();
    for i in 0..n {
        let _ = writeln!(
            o,
            "(name: \"M{i}\", kind: Machine, pos: ({}.0, 0.0), process: {{{}}}),",
            100 * (i + 1),
            procs.join(", ")
        );
        let _ = writeln!(
            o,
            "(name: \"B{i}\", kind: Buffer(capacity: 2), pos: ({}.0, 50.0)),",
            100 * (i + 1) + 50
        );
    }
    let _ = writeln!(o, "(name: \"OUT\", kind: Sink, pos: ({}.0, 0.0)),\n],", 100 * (n + 1));
    o.push_str("robots: [");
    for r in 0..4 {
        let _ = write!(o, "(name: \"r{r}\", home: \"IN\", speed: 1000.0, pick: 0.5, place: 0.5),");
    }
    o.push_str("],\ntypes: [");
    let route: Vec<String> = (0..n).map(|i| format!("\"M{i}\"")).collect();
    let route = route.join(", ");
    for t in 0..types {
        let _ = write!(o, "(name: \"T{t}\", source: \"IN\", quantity: 3, route: [{route}], sink: \"OUT\"),");
    }
    o.push_str("],\nlinks: [\n");
    let all: Vec<String> = (0..types).map(|t| format!("\"T{t}\"")).collect();
    let all = all.join(", ");
    let robots = "[\"r0\", \"r1\", \"r2\", \"r3\"]";
    let _ = writeln!(o, "(from: \"IN\", to: \"M0\", types: [{all}], robots: {robots}),");
    for i in 0..n {
        let next = if i + 1 < n { format!("M{}", i + 1) } else { "OUT".to_owned() };
        let _ = writeln!(o, "(from: \"M{i}\", to: \"B{i}\", types: [{all}], robots: {robots}),");
        let _ = writeln!(o, "(from: \"B{i}\", to: \"{next}\", types: [{all}], robots: {robots}),");
    }
    o.push_str("],\nlimits: (decisions: 1000))\n");
    o
}

#[test]
fn thousands_of_stations_validate_and_run_quickly() {
    let src = chain(1000, 2);
    let t = Instant::now();
    let sc = Arc::new(Scenario::from_ron(&src, "chain.ron").unwrap_or_else(|e| panic!("{e}")));
    let validate = t.elapsed();
    assert_eq!(sc.cell().station_count(), 2002);
    let t = Instant::now();
    for policy in [Baseline::Random, Baseline::Fifo] {
        let (jsonl, sim) = traced(&sc, policy, 1);
        assert_eq!(sim.outcome(), Some(EndReason::DecisionLimit));
        sim.check_invariants().unwrap();
        check_trace(&sc, &jsonl).unwrap();
    }
    // Generous bounds for an unoptimised build on a slow machine; quadratic work would not fit.
    assert!(validate.as_secs() < 10, "validation took {validate:?}");
    assert!(t.elapsed().as_secs() < 30, "simulation took {:?}", t.elapsed());
}

#[test]
fn many_types_validate_quickly() {
    let src = chain(200, 100);
    let t = Instant::now();
    let sc = Scenario::from_ron(&src, "chain.ron").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sc.types().len(), 100);
    assert!(t.elapsed().as_secs() < 10, "validation took {:?}", t.elapsed());
}

#[test]
fn durations_and_limits_at_the_cap_do_not_overflow() {
    let src = r#"Scenario(
        name: "cap",
        stations: [
            (name: "IN", kind: Source, pos: (-1e9, -1e9)),
            (name: "M", kind: Machine, pos: (1e9, 1e9), process: {"P": Exponential(1e9), "Q": Fixed(1e9)}),
            (name: "B", kind: Buffer(capacity: 4294967295), pos: (1e9, -1e9)),
            (name: "OUT", kind: Sink, pos: (-1e9, 1e9)),
        ],
        robots: [(name: "slow", home: "OUT", speed: 2.9, pick: 1e9, place: 1e9)],
        types: [
            (name: "P", source: "IN", quantity: 1000000000000000, interval: 1e9, route: ["M"], sink: "OUT"),
            (name: "Q", source: "IN", quantity: 2, route: ["M"], sink: "OUT"),
        ],
        links: [
            (from: "IN", to: "M", types: ["P", "Q"], robots: ["slow"], duration: 1e9),
            (from: "M", to: "B", types: ["P", "Q"], robots: ["slow"]),
            (from: "B", to: "OUT", types: ["P", "Q"], robots: ["slow"], durations: {"slow": 1e9}),
        ],
        limits: (time: 1e9, decisions: 18446744073709551615),
    )"#;
    let sc = Arc::new(Scenario::from_ron(src, "cap.ron").unwrap_or_else(|e| panic!("{e}")));
    assert_eq!(sc.limits().time, 1_000_000_000_000);
    for policy in Baseline::ALL {
        let (jsonl, sim) = traced(&sc, policy, 9);
        sim.check_invariants().unwrap();
        assert_eq!(sim.outcome(), Some(EndReason::TimeLimit));
        assert_eq!(sim.metrics().makespan, 1_000_000_000_000);
        check_trace(&sc, &jsonl).unwrap();
    }
}

/// `(what the file says, what the error must say)`.
const OUT_OF_RANGE: &[(&str, &str, &str)] = &[
    (
        "quantity: 20, route: [\"M1\"",
        "quantity: 1000000000000001, route: [\"M1\"",
        "quantity 1000000000000001",
    ),
    ("quantity: 20, route: [\"M1\"", "quantity: 18446744073709551616, route: [\"M1\"", "syntax error"),
    ("quantity: 20, route: [\"M1\"", "quantity: -1, route: [\"M1\"", "syntax error"),
    ("time: 7200.0", "time: 1000000001.0", "larger than the 1e9 s"),
    ("time: 7200.0", "time: 1e308", "larger than the 1e9 s"),
    ("decisions: 100000", "decisions: 18446744073709551616", "syntax error"),
    ("pos: (150.0, 650.0)", "pos: (1e10, 650.0)", "within ±1e9"),
    ("pos: (150.0, 650.0)", "pos: (150.0, NaN)", "within ±1e9"),
    ("speed: 800.0", "speed: 1e-300", "would take longer than the 1e9 s"),
    ("speed: 800.0", "speed: 0.0000001", "would take longer than the 1e9 s"),
    ("pick: 0.8", "pick: 1e9000", "pick time is inf: not finite"),
    ("Fixed(12.0)", "Fixed(1e10)", "larger than the 1e9 s"),
];

#[test]
fn values_out_of_range_are_refused_with_a_position() {
    let src = std::fs::read_to_string(crate::root().join("scenarios/srmc.ron")).unwrap();
    for (from, to, says) in OUT_OF_RANGE {
        assert!(src.contains(from), "srmc.ron no longer contains {from:?}");
        let text = src.replacen(from, to, 1);
        let errs = Scenario::from_ron(&text, "srmc.ron").expect_err(to);
        let msg = errs.to_string();
        assert!(msg.contains(says), "{to:?}: expected {says:?} in {msg}");
        assert!(errs.0.iter().all(|e| e.pos.is_some()), "{to:?}: an error without a position: {msg}");
    }
}
