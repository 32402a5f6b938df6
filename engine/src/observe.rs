//! Observations (CELL-MODEL.md §5): a fixed-length `f32` vector with every feature named, and a
//! graph form (node features, typed edges, robot features) for message-passing learners.
//!
//! All features lie in `[0, 1]`. The layout depends only on the scenario, so sizes come from
//! the environment, never from a learner's config.

use crate::cell::{RobotId, StationId, StationKind, WpType};
use crate::scenario::Scenario;
use crate::sim::Sim;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Feature {
    /// Released workpieces of the type waiting at their source, over the target.
    SourceWaiting(StationId, WpType),
    /// A machine processes a workpiece of the type.
    InProcess(StationId, WpType),
    /// A machine holds a finished workpiece of the type.
    Finished(StationId, WpType),
    /// Workpieces of the type in a buffer, over its capacity.
    BufferCount(StationId, WpType),
    /// Fraction of the current processing left.
    Remaining(StationId),
    /// Reserved incoming capacity, over the capacity.
    Reserved(StationId),
    /// The robot is at (or heading to) the station.
    RobotAt(RobotId, StationId),
    RobotBusy(RobotId),
    RobotCarries(RobotId, WpType),
    /// Fraction of the robot's current task left.
    RobotRemaining(RobotId),
    /// Completed over target.
    Completed(WpType),
    /// Not yet taken from the source, over target.
    AtSource(WpType),
}

/// How `write` fills the vector: the features grouped by kind, each with its position, so that
/// each kind is one tight loop; a robot's state is read once for all its features, and its
/// position one-hot over every station (stations in index order) is written as a block.
#[derive(Clone, Debug, Default, PartialEq)]
struct Plan {
    waiting: Vec<(usize, WpType)>,
    content: Vec<(usize, StationId, WpType, bool)>,
    buffer: Vec<(usize, StationId, WpType)>,
    remaining: Vec<(usize, StationId)>,
    reserved: Vec<(usize, StationId)>,
    robots: Vec<RobotPlan>,
    completed: Vec<(usize, WpType)>,
    at_source: Vec<(usize, WpType)>,
}

/// One robot's features: `at_block` is `(first position, stations)` of a full one-hot run.
#[derive(Clone, Debug, PartialEq)]
struct RobotPlan {
    robot: RobotId,
    at_block: Option<(usize, usize)>,
    at: Vec<(usize, StationId)>,
    busy: Vec<usize>,
    carries: Vec<(usize, WpType)>,
    remaining: Vec<usize>,
}

/// The observation vector's layout for one scenario.
#[derive(Clone, Debug)]
pub struct ObsLayout {
    features: Vec<Feature>,
    names: Vec<String>,
    plan: Plan,
}

impl ObsLayout {
    pub fn new(sc: &Scenario) -> ObsLayout {
        let mut features = Vec::new();
        let mut names = Vec::new();
        let mut push = |f: Feature, name: String| {
            features.push(f);
            names.push(name);
        };
        let st_name = |s: StationId| sc.station(s).name.as_str();
        let ty_name = |t: WpType| sc.wp_type(t).name.as_str();
        for s in sc.cell.station_ids() {
            let st = sc.station(s);
            for t in sc.type_ids() {
                let def = sc.wp_type(t);
                match st.kind {
                    StationKind::Source if def.source == s => push(
                        Feature::SourceWaiting(s, t),
                        format!("station.{}.{}.waiting", st_name(s), ty_name(t)),
                    ),
                    StationKind::Machine if def.route.iter().any(|alts| alts.contains(&s)) => {
                        push(
                            Feature::InProcess(s, t),
                            format!("station.{}.{}.in_process", st_name(s), ty_name(t)),
                        );
                        push(
                            Feature::Finished(s, t),
                            format!("station.{}.{}.finished", st_name(s), ty_name(t)),
                        );
                    }
                    StationKind::Buffer if sc.cell.links().any(|l| l.to == s && l.types.contains(&t)) => {
                        push(
                            Feature::BufferCount(s, t),
                            format!("station.{}.{}.waiting", st_name(s), ty_name(t)),
                        )
                    }
                    _ => {}
                }
            }
            if st.kind == StationKind::Machine {
                push(Feature::Remaining(s), format!("station.{}.remaining", st_name(s)));
            }
            if st.is_bounded() {
                push(Feature::Reserved(s), format!("station.{}.reserved", st_name(s)));
            }
        }
        for r in sc.robot_ids() {
            let rn = &sc.robot(r).name;
            for s in sc.cell.station_ids() {
                push(Feature::RobotAt(r, s), format!("robot.{rn}.at.{}", st_name(s)));
            }
            push(Feature::RobotBusy(r), format!("robot.{rn}.busy"));
            for t in sc.type_ids() {
                push(Feature::RobotCarries(r, t), format!("robot.{rn}.carries.{}", ty_name(t)));
            }
            push(Feature::RobotRemaining(r), format!("robot.{rn}.remaining"));
        }
        for t in sc.type_ids() {
            push(Feature::Completed(t), format!("type.{}.completed", ty_name(t)));
            push(Feature::AtSource(t), format!("type.{}.at_source", ty_name(t)));
        }
        let plan = plan(&features);
        ObsLayout { features, names, plan }
    }

    pub fn len(&self) -> usize {
        self.features.len()
    }

    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// The name of each feature, in vector order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Writes the observation of `sim` into `out` (`out.len() == self.len()`).
    pub fn write(&self, sim: &Sim, out: &mut [f32]) {
        let out = &mut out[..self.features.len()];
        let sc = sim.scenario();
        let p = &self.plan;
        let frac = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f32 / b as f32 };
        for &(i, t) in &p.waiting {
            out[i] = frac(sim.waiting_at_source(t), sc.wp_type(t).quantity);
        }
        for &(i, s, t, finished) in &p.content {
            out[i] = f32::from(sim.machine_content(s) == Some((t, finished)));
        }
        for &(i, s, t) in &p.buffer {
            out[i] = frac(sim.buffer_count(s, t) as u64, u64::from(sc.station(s).capacity));
        }
        for &(i, s) in &p.remaining {
            out[i] = sim.machine_remaining(s);
        }
        for &(i, s) in &p.reserved {
            out[i] = frac(u64::from(sim.reserved_in(s)), u64::from(sc.station(s).capacity));
        }
        for rp in &p.robots {
            let (at, carried, task) = sim.robot_state(rp.robot);
            if let Some((i, n)) = rp.at_block {
                let block = &mut out[i..i + n];
                block.fill(0.0);
                if let Some(o) = block.get_mut(at.index()) {
                    *o = 1.0;
                }
            }
            for &(i, s) in &rp.at {
                out[i] = f32::from(at == s);
            }
            for &i in &rp.busy {
                out[i] = f32::from(task.is_some());
            }
            for &(i, t) in &rp.carries {
                out[i] = f32::from(carried == Some(t));
            }
            for &i in &rp.remaining {
                out[i] = task.unwrap_or(0.0);
            }
        }
        for &(i, t) in &p.completed {
            out[i] = frac(sim.completed()[t.index()], sc.wp_type(t).quantity);
        }
        for &(i, t) in &p.at_source {
            out[i] = frac(sim.left_at_source(t), sc.wp_type(t).quantity);
        }
    }

    /// The observation of `sim` as a new vector.
    pub fn observe(&self, sim: &Sim) -> Vec<f32> {
        let mut v = vec![0.0; self.len()];
        self.write(sim, &mut v);
        v
    }
}

/// The write plan of a layout's features.
fn plan(features: &[Feature]) -> Plan {
    let mut p = Plan::default();
    fn robot(p: &mut Plan, r: RobotId) -> usize {
        match p.robots.iter().position(|rp| rp.robot == r) {
            Some(k) => k,
            None => {
                p.robots.push(RobotPlan {
                    robot: r,
                    at_block: None,
                    at: Vec::new(),
                    busy: Vec::new(),
                    carries: Vec::new(),
                    remaining: Vec::new(),
                });
                p.robots.len() - 1
            }
        }
    }
    let mut k = 0;
    while k < features.len() {
        let i = k;
        k += 1;
        match features[i] {
            Feature::SourceWaiting(_, t) => p.waiting.push((i, t)),
            Feature::InProcess(s, t) => p.content.push((i, s, t, false)),
            Feature::Finished(s, t) => p.content.push((i, s, t, true)),
            Feature::BufferCount(s, t) => p.buffer.push((i, s, t)),
            Feature::Remaining(s) => p.remaining.push((i, s)),
            Feature::Reserved(s) => p.reserved.push((i, s)),
            Feature::RobotAt(r, s) => {
                let rp = robot(&mut p, r);
                // A run RobotAt(r, 0), RobotAt(r, 1), … is written as one block.
                let run = features[i..]
                    .iter()
                    .enumerate()
                    .take_while(|&(j, f)| matches!(*f, Feature::RobotAt(q, st) if q == r && st.index() == j))
                    .count();
                if s.index() == 0 && run > 1 && p.robots[rp].at_block.is_none() {
                    p.robots[rp].at_block = Some((i, run));
                    k = i + run;
                } else {
                    p.robots[rp].at.push((i, s));
                }
            }
            Feature::RobotBusy(r) => {
                let rp = robot(&mut p, r);
                p.robots[rp].busy.push(i);
            }
            Feature::RobotCarries(r, t) => {
                let rp = robot(&mut p, r);
                p.robots[rp].carries.push((i, t));
            }
            Feature::RobotRemaining(r) => {
                let rp = robot(&mut p, r);
                p.robots[rp].remaining.push(i);
            }
            Feature::Completed(t) => p.completed.push((i, t)),
            Feature::AtSource(t) => p.at_source.push((i, t)),
        }
    }
    p
}

/// Names of the per-node features of [`GraphObs`], before the per-type counts.
pub const NODE_FEATURES: [&str; 8] =
    ["is_source", "is_machine", "is_buffer", "is_sink", "fill", "reserved", "remaining", "finished"];

/// The cell as a graph: node features, typed edges and robot features.
#[derive(Clone, Debug, PartialEq)]
pub struct GraphObs {
    /// `nodes × node_width`, row-major: [`NODE_FEATURES`], then one count per type (over the target).
    pub nodes: Vec<f32>,
    pub node_width: usize,
    /// One entry per (link, allowed type): `(from, to, type, link)`.
    pub edges: Vec<(u32, u32, u32, u32)>,
    /// `robots × robot_width`: busy, remaining, one carried-type flag per type, then the station
    /// index it is at or heading to (as a number, for gathers).
    pub robots: Vec<f32>,
    pub robot_width: usize,
}

impl GraphObs {
    pub fn new(sim: &Sim) -> GraphObs {
        let sc = sim.scenario();
        let nt = sc.types.len();
        let node_width = NODE_FEATURES.len() + nt;
        let mut nodes = Vec::with_capacity(sc.cell.station_count() * node_width);
        for s in sc.cell.station_ids() {
            let st = sc.station(s);
            let kind = [StationKind::Source, StationKind::Machine, StationKind::Buffer, StationKind::Sink];
            nodes.extend(kind.iter().map(|&k| f32::from(st.kind == k)));
            let cap = if st.is_bounded() { st.capacity as f32 } else { 1.0 };
            nodes.push(if st.is_bounded() { sim.occupancy(s) as f32 / cap } else { 0.0 });
            nodes.push(if st.is_bounded() { sim.reserved_in(s) as f32 / cap } else { 0.0 });
            nodes.push(if st.kind == StationKind::Machine { sim.machine_remaining(s) } else { 0.0 });
            nodes.push(f32::from(
                sim.machine_content(s).is_some_and(|(_, f)| f) && st.kind == StationKind::Machine,
            ));
            for t in sc.type_ids() {
                let q = sc.wp_type(t).quantity.max(1) as f32;
                let n = match st.kind {
                    StationKind::Source if sc.wp_type(t).source == s => sim.waiting_at_source(t) as f32,
                    StationKind::Machine => f32::from(sim.machine_content(s).is_some_and(|(ty, _)| ty == t)),
                    StationKind::Buffer => sim.buffer_count(s, t) as f32,
                    StationKind::Sink if sc.wp_type(t).sink == s => sim.completed()[t.index()] as f32,
                    _ => 0.0,
                };
                nodes.push(n / q);
            }
        }
        let mut edges = Vec::new();
        for lid in sc.cell.link_ids() {
            let l = sc.link(lid);
            for t in &l.types {
                edges.push((l.from.0, l.to.0, t.0, lid.0));
            }
        }
        let robot_width = 3 + nt;
        let mut robots = Vec::with_capacity(sc.robots.len() * robot_width);
        for r in sc.robot_ids() {
            let (at, carried, rem) = sim.robot_state(r);
            robots.push(f32::from(rem.is_some()));
            robots.push(rem.unwrap_or(0.0));
            robots.extend(sc.type_ids().map(|t| f32::from(carried == Some(t))));
            robots.push(at.0 as f32);
        }
        GraphObs { nodes, node_width, edges, robots, robot_width }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::{Action, SimConfig};

    /// One feature's value, read on its own: what `write` must give, feature by feature.
    fn value(f: Feature, sim: &Sim) -> f32 {
        let sc = sim.scenario();
        let frac = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f32 / b as f32 };
        match f {
            Feature::SourceWaiting(_, t) => frac(sim.waiting_at_source(t), sc.wp_type(t).quantity),
            Feature::InProcess(s, t) => f32::from(sim.machine_content(s) == Some((t, false))),
            Feature::Finished(s, t) => f32::from(sim.machine_content(s) == Some((t, true))),
            Feature::BufferCount(s, t) => {
                frac(sim.buffer_count(s, t) as u64, u64::from(sc.station(s).capacity))
            }
            Feature::Remaining(s) => sim.machine_remaining(s),
            Feature::Reserved(s) => frac(u64::from(sim.reserved_in(s)), u64::from(sc.station(s).capacity)),
            Feature::RobotAt(r, s) => f32::from(sim.robot_state(r).0 == s),
            Feature::RobotBusy(r) => f32::from(sim.robot_state(r).2.is_some()),
            Feature::RobotCarries(r, t) => f32::from(sim.robot_state(r).1 == Some(t)),
            Feature::RobotRemaining(r) => sim.robot_state(r).2.unwrap_or(0.0),
            Feature::Completed(t) => frac(sim.completed()[t.index()], sc.wp_type(t).quantity),
            Feature::AtSource(t) => frac(sim.left_at_source(t), sc.wp_type(t).quantity),
        }
    }

    /// `write` (features grouped by kind, robot states read once, position one-hots as blocks)
    /// gives every feature's own value, at every decision of twenty episodes whose k-th
    /// decision takes the `(7k + episode)`-th of its feasible moves and wait (modulo their
    /// number).
    #[test]
    fn write_equals_each_features_own_value() {
        for (name, src) in [
            ("srmc.ron", include_str!("../../scenarios/srmc.ron")),
            ("grmc.ron", include_str!("../../scenarios/grmc.ron")),
            ("flex.ron", include_str!("../../scenarios/flex.ron")),
        ] {
            let sc = Arc::new(Scenario::from_ron(src, name).unwrap());
            let layout = ObsLayout::new(&sc);
            assert!(layout.plan.robots.iter().all(|rp| rp.at_block.is_some()), "{name}: no one-hot block");
            let mut out = vec![f32::NAN; layout.len()];
            let mut checked = 0;
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            for episode in 0..20 {
                sim.reset(episode);
                let mut k = 0;
                while sim.decision().is_some() {
                    layout.write(&sim, &mut out);
                    for (i, (&got, &f)) in out.iter().zip(&layout.features).enumerate() {
                        assert_eq!(
                            got.to_bits(),
                            value(f, &sim).to_bits(),
                            "{name}: feature {}",
                            layout.names[i]
                        );
                    }
                    checked += 1;
                    let wait = sim.decision().is_some_and(|dp| dp.wait_allowed);
                    let mut options: Vec<Action> = sim
                        .mask()
                        .iter()
                        .enumerate()
                        .filter(|&(_, &f)| f)
                        .map(|(i, _)| Action::Move(i))
                        .collect();
                    if wait {
                        options.push(Action::Wait);
                    }
                    let act = options[(7 * k + episode as usize) % options.len()];
                    sim.step(act).unwrap();
                    k += 1;
                }
            }
            assert!(checked > 50, "{name}: only {checked} decisions checked");
        }
    }
}
