//! Assembly of a valid scenario: links into the graph, each robot's action list in scenario
//! order, the station → robots index, the route index and each link's loaded travel ticks.

use crate::cell::{Cell, Link, Move, Robot, RobotId, WpTypeDef};
use crate::rng::Dist;
use crate::scenario::spec::ScenarioSpec;
use crate::scenario::{Limits, Scenario};
use crate::time::Tick;

/// The parts, checked, made one `Scenario`.
pub(super) fn assemble(
    spec: &ScenarioSpec,
    mut cell: Cell,
    links: Vec<(bool, Link)>,
    mut robot_defs: Vec<Robot>,
    type_defs: Vec<WpTypeDef>,
    limits: Limits,
    process: Vec<Option<Dist>>,
) -> Scenario {
    let mut link_ticks = Vec::new();
    for (_, l) in links {
        cell.add_link(l);
    }
    for lid in cell.link_ids() {
        let l = cell.link(lid);
        for &r in &l.robots {
            for &ty in &l.types {
                robot_defs[r.index()].actions.push(Move { link: lid, ty });
            }
        }
    }
    let mut station_robots = vec![Vec::new(); cell.station_count()];
    for (r, def) in robot_defs.iter().enumerate() {
        for m in &def.actions {
            let l = cell.link(m.link);
            for s in [l.from, l.to] {
                let v: &mut Vec<RobotId> = &mut station_robots[s.index()];
                if v.last() != Some(&RobotId(r as u32)) && !v.contains(&RobotId(r as u32)) {
                    v.push(RobotId(r as u32));
                }
            }
        }
    }
    for v in &mut station_robots {
        v.sort_unstable();
    }
    let mut scenario = Scenario {
        name: spec.name.clone(),
        description: spec.description.clone(),
        cell,
        robots: robot_defs,
        types: type_defs,
        limits,
        reward: spec.reward.clone(),
        process,
        station_robots,
        link_ticks: Vec::new(),
        route_steps: Vec::new(),
    };
    scenario.index_routes();
    for lid in scenario.cell.link_ids() {
        let l = scenario.link(lid);
        let ticks: Vec<(RobotId, Tick)> = l
            .robots
            .iter()
            .map(|&r| {
                let t = l
                    .robot_durations
                    .iter()
                    .find(|(rr, _)| *rr == r)
                    .map(|&(_, t)| t)
                    .or(l.duration)
                    .unwrap_or_else(|| scenario.travel(r, l.from, l.to));
                (r, t)
            })
            .collect();
        link_ticks.push(ticks);
    }
    scenario.link_ticks = link_ticks;
    scenario
}
