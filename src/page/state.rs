//! The cell's state at an instant, computed from a trace by a plain forward scan: the
//! reference the replay page's indexed reconstruction is tested against, and the deadlock
//! cycle the page highlights.

use std::collections::{BTreeSet, HashMap};

use rmc_engine::trace::{TraceEvent, TraceKind, WpRef};
use rmc_engine::{EndReason, Scenario, StationId, StationKind, Tick};
use serde_json::{json, Value};

/// What a robot is doing at an instant (CELL-MODEL.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RobotPhase {
    Idle,
    Empty,
    Picking,
    Loaded,
    Placing,
}

impl RobotPhase {
    fn as_str(self) -> &'static str {
        match self {
            RobotPhase::Idle => "idle",
            RobotPhase::Empty => "empty",
            RobotPhase::Picking => "picking",
            RobotPhase::Loaded => "loaded",
            RobotPhase::Placing => "placing",
        }
    }
}

/// The workpieces at every station after every event at or before an instant.
struct Places {
    /// Per station, the workpieces there in arrival order.
    at: Vec<Vec<WpRef>>,
    /// Per machine, whether its workpiece's processing is finished.
    done: Vec<bool>,
    /// Per workpiece, its route steps finished.
    steps: HashMap<WpRef, usize>,
}

fn places(sc: &Scenario, events: &[TraceEvent], t: Tick) -> Places {
    let n = sc.cell().station_count();
    let mut p = Places { at: vec![Vec::new(); n], done: vec![false; n], steps: HashMap::new() };
    for e in events.iter().take_while(|e| e.t <= t) {
        match e.kind {
            TraceKind::Release { wp, station } => p.at[station.index()].push(wp),
            TraceKind::Pick { wp, station, .. } => {
                p.at[station.index()].retain(|w| *w != wp);
                p.done[station.index()] = false;
            }
            TraceKind::Place { wp, station, .. } if sc.station(station).kind != StationKind::Sink => {
                p.at[station.index()].push(wp);
            }
            TraceKind::ProcessEnd { station, wp } => {
                p.done[station.index()] = true;
                *p.steps.entry(wp).or_default() += 1;
            }
            _ => {}
        }
    }
    p
}

fn wp_name(sc: &Scenario, w: WpRef) -> String {
    format!("{}#{}", sc.wp_type(w.ty).name, w.k)
}

/// The state after every event at or before `t`, as JSON: the clock, each machine's phase and
/// workpiece, each buffer's workpieces, each robot's phase, position and load, the parts out and
/// the workpieces left at the sources per type.
pub fn state_at(sc: &Scenario, events: &[TraceEvent], t: Tick) -> Value {
    let p = places(sc, events, t);
    let ids: Vec<StationId> = sc.cell().station_ids().collect();
    let of_kind = |k: StationKind| ids.iter().copied().filter(move |&s| sc.station(s).kind == k);
    let machines: Vec<Value> = of_kind(StationKind::Machine)
        .map(|s| {
            let wp = p.at[s.index()].first();
            let phase = match (wp, p.done[s.index()]) {
                (None, _) => "starved",
                (Some(_), false) => "processing",
                (Some(_), true) => "blocked",
            };
            json!({"name": sc.station(s).name, "phase": phase, "wp": wp.map(|w| wp_name(sc, *w))})
        })
        .collect();
    let buffers: Vec<Value> = of_kind(StationKind::Buffer)
        .map(|s| {
            let wps: Vec<String> = p.at[s.index()].iter().map(|w| wp_name(sc, *w)).collect();
            json!({"name": sc.station(s).name, "wps": wps})
        })
        .collect();
    let mut completed = vec![0u64; sc.types().len()];
    let mut picked_at_source = vec![0u64; sc.types().len()];
    // Per robot: (phase, station it is at or last left, the transfer's two ends, load).
    type Ends = Option<(StationId, StationId)>;
    let mut robots: Vec<(RobotPhase, StationId, Ends, Option<WpRef>)> =
        sc.robots().iter().map(|r| (RobotPhase::Idle, r.home, None, None)).collect();
    for e in events.iter().take_while(|e| e.t <= t) {
        match e.kind {
            TraceKind::Complete { wp } => completed[wp.ty.index()] += 1,
            TraceKind::MoveStart { robot, wp, from, to } => {
                let r = &mut robots[robot.index()];
                *r = (RobotPhase::Empty, r.1, Some((from, to)), Some(wp));
            }
            TraceKind::Pick { robot, wp, station } => {
                if sc.station(station).kind == StationKind::Source {
                    picked_at_source[wp.ty.index()] += 1;
                }
                robots[robot.index()].1 = station;
                robots[robot.index()].0 = RobotPhase::Loaded;
            }
            TraceKind::Place { robot, station, .. } => {
                robots[robot.index()] = (RobotPhase::Idle, station, None, None)
            }
            _ => {}
        }
    }
    // The sub-phases the trace leaves implicit: arriving empty ends `pick` ticks before the pick
    // event, arriving loaded `place` ticks before the place event.
    let robots: Vec<Value> = robots
        .iter()
        .enumerate()
        .map(|(i, &(mut phase, at, ends, wp))| {
            let spec = &sc.robots()[i];
            let next = |want: fn(&TraceKind, usize) -> bool| {
                events.iter().find(|e| e.t > t && want(&e.kind, i)).map(|e| e.t)
            };
            if phase == RobotPhase::Empty {
                let pick_t = next(|k, i| matches!(k, TraceKind::Pick { robot, .. } if robot.index() == i));
                if pick_t.is_some_and(|p| t >= p.saturating_sub(spec.pick)) {
                    phase = RobotPhase::Picking;
                }
            } else if phase == RobotPhase::Loaded {
                let place_t = next(|k, i| matches!(k, TraceKind::Place { robot, .. } if robot.index() == i));
                if place_t.is_some_and(|p| t >= p.saturating_sub(spec.place)) {
                    phase = RobotPhase::Placing;
                }
            }
            let to = ends
                .map(|(a, b)| if matches!(phase, RobotPhase::Empty | RobotPhase::Picking) { a } else { b });
            json!({
                "name": spec.name,
                "phase": phase.as_str(),
                "at": sc.station(at).name,
                "to": to.map(|s| sc.station(s).name.clone()),
                "wp": wp.map(|w| wp_name(sc, w)),
            })
        })
        .collect();
    json!({
        "t": t,
        "machines": machines,
        "buffers": buffers,
        "robots": robots,
        "parts_out": sc.types().iter().zip(&completed).map(|(ty, n)| json!({"type": ty.name, "out": n, "target": ty.quantity})).collect::<Vec<_>>(),
        "at_source": sc.types().iter().zip(&picked_at_source).map(|(ty, n)| json!({"type": ty.name, "left": ty.quantity - n.min(&ty.quantity)})).collect::<Vec<_>>(),
    })
}

/// Where a deadlocked episode is stuck: the stations on a cycle of "the workpiece here waits
/// for room there", and the workpieces that wait. Empty unless the trace ends in a deadlock.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct DeadlockCycle {
    pub stations: Vec<StationId>,
    pub wps: Vec<WpRef>,
}

/// The deadlock cycle at the end of `events`, if they end in a deadlock.
pub fn deadlock_cycle(sc: &Scenario, events: &[TraceEvent]) -> DeadlockCycle {
    let Some(TraceEvent { t, kind: TraceKind::EpisodeEnd { reason: EndReason::Deadlock, .. } }) =
        events.last()
    else {
        return DeadlockCycle::default();
    };
    let p = places(sc, events, *t);
    let full = |s: StationId| {
        let st = sc.station(s);
        st.is_bounded() && p.at[s.index()].len() as u64 >= u64::from(st.capacity)
    };
    // The workpieces that could leave a station next: a finished machine's, a buffer's oldest per type.
    let heads = |s: StationId| -> Vec<WpRef> {
        let here = &p.at[s.index()];
        match sc.station(s).kind {
            StationKind::Machine if p.done[s.index()] => here.clone(),
            StationKind::Buffer => {
                let mut seen = BTreeSet::new();
                here.iter().copied().filter(|w| seen.insert(w.ty.index())).collect()
            }
            _ => Vec::new(),
        }
    };
    let n = sc.cell().station_count();
    let mut waits: Vec<Vec<(StationId, WpRef)>> = vec![Vec::new(); n];
    for s in sc.cell().station_ids() {
        for w in heads(s) {
            let step = p.steps.get(&w).copied().unwrap_or(0);
            let route = &sc.wp_type(w.ty).route;
            for l in
                sc.cell().link_ids().map(|l| sc.link(l)).filter(|l| l.from == s && l.types.contains(&w.ty))
            {
                let d = l.to;
                let useful = match sc.station(d).kind {
                    StationKind::Machine => route.get(step).is_some_and(|alts| alts.contains(&d)),
                    StationKind::Buffer => true,
                    _ => false,
                };
                if useful && full(d) {
                    waits[s.index()].push((d, w));
                }
            }
        }
    }
    // A station is on a cycle when it can reach itself along the waits.
    let reaches_itself = |s0: usize| {
        let mut seen = vec![false; n];
        let mut stack: Vec<usize> = waits[s0].iter().map(|(d, _)| d.index()).collect();
        while let Some(s) = stack.pop() {
            if s == s0 {
                return true;
            }
            if !std::mem::replace(&mut seen[s], true) {
                stack.extend(waits[s].iter().map(|(d, _)| d.index()));
            }
        }
        false
    };
    let on_cycle: Vec<bool> = (0..n).map(reaches_itself).collect();
    let mut cycle = DeadlockCycle::default();
    for s in sc.cell().station_ids().filter(|s| on_cycle[s.index()]) {
        cycle.stations.push(s);
        for &(d, w) in &waits[s.index()] {
            if on_cycle[d.index()] && !cycle.wps.contains(&w) {
                cycle.wps.push(w);
            }
        }
    }
    cycle
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use rmc_engine::policy::Baseline;
    use rmc_engine::{Sim, SimConfig, Status};

    use super::*;

    fn shipped(name: &str) -> Arc<Scenario> {
        let path = format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
        Arc::new(Scenario::from_ron(&std::fs::read_to_string(&path).unwrap(), name).unwrap())
    }

    /// Steps an episode and, at the first decision point of every instant (all its events
    /// applied, nothing decided yet), checks the state computed from the trace so far against
    /// the engine's own views.
    fn check_against_engine(name: &str, policy: Baseline, seed: u64) -> usize {
        let sc = shipped(name);
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
        let mut ctl = policy.controller();
        ctl.begin(&sim, seed);
        let mut step = sim.reset(seed);
        let mut last_t = None;
        let mut checked = 0;
        while let Status::Decide(dp) = step.status {
            if last_t != Some(dp.time) {
                last_t = Some(dp.time);
                checked += 1;
                let v = state_at(&sc, sim.trace(), dp.time);
                let machines =
                    sc.cell().station_ids().filter(|&s| sc.station(s).kind == StationKind::Machine);
                for (m, s) in v["machines"].as_array().unwrap().iter().zip(machines) {
                    let want = match sim.machine_content(s) {
                        None => "starved",
                        Some((_, false)) => "processing",
                        Some((_, true)) => "blocked",
                    };
                    assert_eq!(m["phase"], want, "{name} t={} {}", dp.time, m["name"]);
                    let ty = sim.machine_content(s).map(|(t, _)| sc.wp_type(t).name.clone());
                    let got = m["wp"].as_str().map(|w| w.rsplit_once('#').unwrap().0.to_owned());
                    assert_eq!(got, ty, "{name} t={} {}", dp.time, m["name"]);
                }
                let buffers = sc.cell().station_ids().filter(|&s| sc.station(s).kind == StationKind::Buffer);
                for (b, s) in v["buffers"].as_array().unwrap().iter().zip(buffers) {
                    for t in sc.type_ids() {
                        let prefix = format!("{}#", sc.wp_type(t).name);
                        let n = b["wps"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .filter(|w| w.as_str().unwrap().starts_with(&prefix))
                            .count();
                        assert_eq!(n, sim.buffer_count(s, t), "{name} t={} {}", dp.time, b["name"]);
                    }
                }
                for (p, n) in v["parts_out"].as_array().unwrap().iter().zip(sim.completed()) {
                    assert_eq!(p["out"], *n);
                }
                for (r, rv) in sc.robot_ids().zip(v["robots"].as_array().unwrap()) {
                    let (pos, carried, _) = sim.robot_state(r);
                    let phase = rv["phase"].as_str().unwrap();
                    assert_eq!(
                        carried.is_some(),
                        matches!(phase, "loaded" | "placing"),
                        "{name} t={} {rv}",
                        dp.time
                    );
                    let shown = if phase == "idle" { &rv["at"] } else { &rv["to"] };
                    assert_eq!(shown, &sc.station(pos).name, "{name} t={} {rv}", dp.time);
                }
            }
            let a = ctl.decide(&sim, &dp);
            step = sim.step(a).unwrap();
        }
        checked
    }

    #[test]
    fn the_state_from_the_trace_is_the_engines_state() {
        let mut total = 0;
        for name in ["srmc.ron", "srmc-shared.ron", "grmc.ron", "flex.ron"] {
            for policy in Baseline::ALL {
                let n = check_against_engine(name, policy, 3);
                assert!(n > 0, "{name} {}: no instant checked", policy.name());
                total += n;
            }
        }
        // Greedy alone finishes every shipped cell, at hundreds of instants each.
        assert!(total > 1000, "only {total} instants checked");
    }

    #[test]
    fn robots_pass_through_every_phase_of_a_transfer() {
        let sc = shipped("srmc.ron");
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
        rmc_engine::policy::run(&mut sim, 1, Baseline::Greedy.controller().as_mut()).unwrap();
        let ev = sim.trace();
        // The first transfer of robot 0: move_start t0, pick t2, place t4.
        let r0 = |k: &TraceKind| match k {
            TraceKind::MoveStart { robot, .. }
            | TraceKind::Pick { robot, .. }
            | TraceKind::Place { robot, .. } => robot.index() == 0,
            _ => false,
        };
        let mine = ev.iter().filter(|e| r0(&e.kind));
        // The first transfer of robot 0 that starts with an empty leg.
        let spec = &sc.robots()[0];
        let times: Vec<Tick> = mine.map(|e| e.t).collect();
        let (t0, t2, t4) =
            times.chunks(3).map(|c| (c[0], c[1], c[2])).find(|&(t0, t2, _)| t2 - spec.pick > t0).unwrap();
        let phase = |t: Tick| state_at(&sc, ev, t)["robots"][0]["phase"].as_str().unwrap().to_owned();
        assert_eq!(phase(t0), "empty");
        assert_eq!(phase(t2 - spec.pick), "picking");
        assert_eq!(phase(t2 - 1), "picking");
        assert_eq!(phase(t2), "loaded");
        assert_eq!(phase(t4 - spec.place), "placing");
        assert_eq!(phase(t4), "idle");
        assert_eq!(state_at(&sc, ev, t2)["robots"][0]["wp"], state_at(&sc, ev, t0)["robots"][0]["wp"]);
    }

    #[test]
    fn a_deadlock_cycle_names_the_stations_that_wait_on_each_other() {
        let sc = shipped("grmc.ron");
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
        let end = rmc_engine::policy::run(&mut sim, 1, Baseline::Fifo.controller().as_mut()).unwrap();
        assert_eq!(end, EndReason::Deadlock);
        let cycle = deadlock_cycle(&sc, sim.trace());
        let names: Vec<&str> = cycle.stations.iter().map(|s| sc.station(*s).name.as_str()).collect();
        // Seen in the page of this run (fifo, seed 1): M1 and MB1 full of WP1, M2 blocked, MB2
        // full of WP2 that need M1.
        assert_eq!(names, ["M1", "M2", "MB1", "MB2"]);
        assert!(!cycle.wps.is_empty());
        let finished = {
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
            rmc_engine::policy::run(&mut sim, 1, Baseline::Greedy.controller().as_mut()).unwrap();
            deadlock_cycle(&sc, sim.trace())
        };
        assert_eq!(finished, DeadlockCycle::default());
    }
}
