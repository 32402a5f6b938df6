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

/// A busy robot's moves are timed from where it stands (`Sim::duration_by`): before its pick
/// the station it decided at, after it its move's `from`, which its travel table's row (of the
/// station it last stood idle at) is not. At every decision of gRMC and sRMC episodes (every
/// robot with a table) under the first feasible move, each busy robot's timing of each of its
/// moves is its empty travel from there, computed apart from the engine, its pick, the loaded
/// travel and its place.
#[test]
fn a_busy_robots_moves_are_timed_from_where_it_stands() {
    use rmc_engine::{Action, Sim, SimConfig, Status};

    use crate::physics::loaded_travel;

    let (mut loaded, mut empty) = (0, 0);
    for file in ["scenarios/grmc.ron", "scenarios/srmc.ron"] {
        let sc = crate::scenario(file);
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        // Where each robot last stood idle, and the move it is making.
        let mut stood: Vec<_> = sc.robot_ids().map(|r| sc.robot(r).home).collect();
        let mut making = vec![None; stood.len()];
        let mut status = sim.reset(1).status;
        while let Status::Decide(dp) = status {
            for r in sc.robot_ids() {
                let (at, carried, rem) = sim.robot_state(r);
                let Some((from, to)) = making[r.index()] else { continue };
                if rem.is_none() {
                    // Placed since: it stands at the move's end.
                    (stood[r.index()], making[r.index()]) = (to, None);
                    continue;
                }
                let pos = if carried.is_some() { from } else { stood[r.index()] };
                if carried.is_some() {
                    assert_eq!(at, to);
                    loaded += 1;
                } else {
                    empty += 1;
                }
                for (i, mv) in sc.robot(r).actions.iter().enumerate() {
                    let (l, c) = (sc.link(mv.link), crate::candidate(&sc, r, i));
                    let def = sc.robot(r);
                    let want =
                        travel(&sc, r, pos, l.from) + def.pick + loaded_travel(&sc, r, mv.link) + def.place;
                    assert_eq!(
                        sim.duration_by(r, &c),
                        want,
                        "{file}: robot {} at t = {}, move {i}",
                        r.index(),
                        sim.now()
                    );
                }
            }
            let action = sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move);
            if let Action::Move(i) = action {
                let l = sc.link(sc.robot(dp.robot).actions[i].link);
                making[dp.robot.index()] = Some((l.from, l.to));
            }
            status = sim.step(action).expect("a feasible action").status;
        }
    }
    assert!(loaded > 0 && empty > 0, "{loaded} loaded and {empty} empty busy robots seen");
}
