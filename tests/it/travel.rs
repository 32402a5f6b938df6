//! Travel times at exact boundaries (CELL-MODEL.md §9): a distance that is a whole number of
//! ticks at the robot's speed takes exactly that many, in the engine and in the trace checker.

use std::sync::Arc;

use rmc_engine::policy::Baseline;
use rmc_engine::Scenario;

use crate::physics::{check_trace, travel};
use crate::traced;

/// A cell whose distances are whole ticks between decimals with no binary form (issue 9): the
/// engine's trace and the checker's integer travel agree on 400 ticks, not 401.
#[test]
fn whole_tick_distances_take_exactly_that_many_ticks() {
    let src = r#"Scenario(
        name: "boundary",
        stations: [
            (name: "IN", kind: Source, pos: (250.7, 0.1)),
            (name: "M", kind: Machine, pos: (650.7, 0.1), process: {"A": Fixed(1.0)}),
            (name: "OUT", kind: Sink, pos: (650.7, 300.1)),
        ],
        robots: [(name: "r", home: "OUT", speed: 1000.0, pick: 0.0, place: 0.0)],
        types: [(name: "A", source: "IN", quantity: 2, route: ["M"], sink: "OUT")],
        links: [
            (from: "IN", to: "M", types: ["A"], robots: ["r"]),
            (from: "M", to: "OUT", types: ["A"], robots: ["r"]),
        ],
    )"#;
    let sc = Arc::new(Scenario::from_ron(src, "boundary.ron").unwrap());
    let r = sc.robot_id(0).unwrap();
    let [inp, m, out] = [0, 1, 2].map(|i| sc.cell().station_id(i).unwrap());
    assert_eq!(sc.travel(r, inp, m), 400);
    assert_eq!(sc.travel(r, m, out), 300);
    assert_eq!(sc.travel(r, out, inp), 500);
    assert_eq!(travel(&sc, r, inp, m), 400);
    let (jsonl, sim) = traced(&sc, Baseline::Greedy, 1);
    let replay = check_trace(&sc, &jsonl).unwrap();
    assert_eq!(replay.reason, "target_reached");
    // Per part: 500 empty to IN, 400 loaded to M, 1000 processing, 300 to OUT; the second
    // part is picked at IN after the first is placed in OUT (500 back), and so on.
    assert_eq!(sim.metrics().makespan, 2 * (500 + 400 + 1000 + 300));
}
