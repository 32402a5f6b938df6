//! Who a decision round asks after a reservation exposes a workpiece (CELL-MODEL.md §4, §9).
//!
//! Two cells where the same situation arises at one instant: buffer `B` holds `T#0` (needs
//! `M1`, which only `r1` serves from `B`) ahead of `T#1` (needs `M2`, which `r0` and `r2` serve
//! from `B`); `r0`, `r1` and `r2` are idle and only `r1` has a feasible move. `r1` reserves
//! `T#0`, which exposes `T#1`, a move for both `r0` and `r2`. The cells differ only in the event
//! that made the instant: in [`BUFFER_PLACE`], `T#1`'s place into `B`; in [`MACHINE_PLACE`],
//! `r1`'s place of a `U` into `M3`.

use std::sync::Arc;

use rmc_engine::policy::Baseline;
use rmc_engine::Scenario;
use serde_json::Value;

use crate::traced;

/// `r1` brings `T#1` from `M1` into `B` (1642 ms), where `T#0` waits since 300 ms, and takes
/// `T#0` on to `M1` at that instant.
const BUFFER_PLACE: &str = r#"Scenario(
    name: "expose-after-buffer-place",
    stations: [
        (name: "S", kind: Source, pos: (0.0, 0.0)),
        (name: "M1", kind: Machine, pos: (0.0, 100.0), process: {"T": Fixed(1.0)}),
        (name: "M2", kind: Machine, pos: (100.0, 100.0), process: {"T": Fixed(1.0)}),
        (name: "B", kind: Buffer(capacity: 3), pos: (100.0, 0.0)),
        (name: "Z", kind: Sink, pos: (200.0, 100.0)),
    ],
    robots: [
        (name: "r0", home: "M2", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r1", home: "M1", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r2", home: "M2", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r3", home: "S", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r4", home: "S", speed: 1000.0, pick: 0.1, place: 0.1),
    ],
    types: [
        (name: "T", source: "S", quantity: 2, route: ["M1", "M2"], sink: "Z"),
    ],
    links: [
        (from: "S", to: "B", types: ["T"], robots: ["r3"]),
        (from: "S", to: "M1", types: ["T"], robots: ["r4"]),
        (from: "M1", to: "B", types: ["T"], robots: ["r1"]),
        (from: "B", to: "M1", types: ["T"], robots: ["r1"]),
        (from: "B", to: "M2", types: ["T"], robots: ["r0", "r2"]),
        (from: "M2", to: "Z", types: ["T"], robots: ["r0", "r2"]),
    ],
    limits: (time: 1000.0, decisions: 100),
)"#;

/// `r5` brings `T#1` into `B` (1642 ms); `r1` places a `U` into `M3` (2900 ms) and takes `T#0`
/// on to `M1` at that instant.
const MACHINE_PLACE: &str = r#"Scenario(
    name: "expose-after-machine-place",
    stations: [
        (name: "S", kind: Source, pos: (0.0, 0.0)),
        (name: "M1", kind: Machine, pos: (0.0, 100.0), process: {"T": Fixed(1.0)}),
        (name: "M2", kind: Machine, pos: (100.0, 100.0), process: {"T": Fixed(1.0)}),
        (name: "M3", kind: Machine, pos: (0.0, 200.0), process: {"U": Fixed(1.0)}),
        (name: "B", kind: Buffer(capacity: 3), pos: (100.0, 0.0)),
        (name: "Z", kind: Sink, pos: (200.0, 100.0)),
    ],
    robots: [
        (name: "r0", home: "M2", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r1", home: "S", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r2", home: "M2", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r3", home: "S", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r4", home: "S", speed: 1000.0, pick: 0.1, place: 0.1),
        (name: "r5", home: "M1", speed: 1000.0, pick: 0.1, place: 0.1),
    ],
    types: [
        (name: "T", source: "S", quantity: 2, route: ["M1", "M2"], sink: "Z"),
        (name: "U", source: "S", quantity: 1, route: ["M3"], sink: "Z"),
    ],
    links: [
        (from: "S", to: "B", types: ["T"], robots: ["r3"]),
        (from: "S", to: "M1", types: ["T"], robots: ["r4"]),
        (from: "S", to: "M3", types: ["U"], robots: ["r1"], duration: 2.7),
        (from: "M1", to: "B", types: ["T"], robots: ["r5"]),
        (from: "B", to: "M1", types: ["T"], robots: ["r1"]),
        (from: "B", to: "M2", types: ["T"], robots: ["r0", "r2"]),
        (from: "M2", to: "Z", types: ["T"], robots: ["r0", "r2"]),
        (from: "M3", to: "Z", types: ["U"], robots: ["r4"]),
    ],
    limits: (time: 1000.0, decisions: 100),
)"#;

/// Under `fifo`, seed 1: the instant at which `r1` takes `T#0` from `B` to `M1`, the station of
/// the place that made that instant, and the robot asked next at it.
fn after_the_exposure(name: &str, ron: &str) -> (u64, String, String) {
    let sc = Arc::new(Scenario::from_ron(ron, name).unwrap_or_else(|e| panic!("{e}")));
    let (jsonl, _) = traced(&sc, Baseline::Fifo, 1);
    let lines: Vec<Value> = jsonl.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let is_r1_b_m1 = |v: &Value| {
        v["ev"] == "decide" && v["robot"] == "r1" && v["action"]["link"] == serde_json::json!(["B", "M1"])
    };
    let i = lines.iter().position(is_r1_b_m1).unwrap_or_else(|| panic!("{name}: r1 never takes B -> M1"));
    let t = lines[i]["t"].as_u64().unwrap();
    let place = lines[..i]
        .iter()
        .rev()
        .find(|v| v["ev"] == "place" && v["t"] == t)
        .unwrap_or_else(|| panic!("{name}: no place at {t}"));
    let next = lines[i + 1..]
        .iter()
        .take_while(|v| v["t"] == t)
        .find(|v| v["ev"] == "decide")
        .unwrap_or_else(|| panic!("{name}: nobody asked after r1 at {t}"));
    (t, place["station"].as_str().unwrap().to_string(), next["robot"].as_str().unwrap().to_string())
}

/// The round of an instant is its idle robots with a feasible move once its events are applied
/// (§4); `r2` has none then. The exposure asks the robots concerned again, in index order (§9):
/// `r0` before `r2`, whatever event made the instant.
#[test]
fn an_exposure_asks_the_robots_concerned_in_index_order_whatever_the_event() {
    let (t, station, next) = after_the_exposure("expose-after-machine-place", MACHINE_PLACE);
    assert_eq!((t, station.as_str(), next.as_str()), (2900, "M3", "r0"));
    let (t, station, next) = after_the_exposure("expose-after-buffer-place", BUFFER_PLACE);
    assert_eq!((t, station.as_str()), (1642, "B"));
    assert_eq!(next, "r0", "after the place into B at {t}, {next} was asked before r0");
}
