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

/// How `write` fills the vector: one feature, or a robot's position one-hot over every
/// station (the `RobotAt` features of one robot, stations in index order) at once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    One(Feature),
    RobotAt(RobotId, usize),
}

/// The observation vector's layout for one scenario.
#[derive(Clone, Debug)]
pub struct ObsLayout {
    features: Vec<Feature>,
    names: Vec<String>,
    ops: Vec<Op>,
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
        let ops = ops(&features);
        ObsLayout { features, names, ops }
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
        // Each robot's state, read once for its run of features (they are contiguous).
        let mut robot: Option<(RobotId, RobotView)> = None;
        let mut state = |r: RobotId| match robot {
            Some((id, st)) if id == r => st,
            _ => {
                let st = sim.robot_state(r);
                robot = Some((r, st));
                st
            }
        };
        let mut i = 0;
        for op in &self.ops {
            match *op {
                Op::RobotAt(r, n) => {
                    let block = &mut out[i..i + n];
                    block.fill(0.0);
                    if let Some(o) = block.get_mut(state(r).0.index()) {
                        *o = 1.0;
                    }
                    i += n;
                }
                Op::One(f) => {
                    out[i] = match f {
                        Feature::RobotAt(r, s) => f32::from(state(r).0 == s),
                        Feature::RobotBusy(r) => f32::from(state(r).2.is_some()),
                        Feature::RobotCarries(r, t) => f32::from(state(r).1 == Some(t)),
                        Feature::RobotRemaining(r) => state(r).2.unwrap_or(0.0),
                        f => value(f, sim),
                    };
                    i += 1;
                }
            }
        }
    }

    /// The observation of `sim` as a new vector.
    pub fn observe(&self, sim: &Sim) -> Vec<f32> {
        let mut v = vec![0.0; self.len()];
        self.write(sim, &mut v);
        v
    }
}

/// What `Sim::robot_state` returns.
type RobotView = (StationId, Option<WpType>, Option<f32>);

/// The ops of a layout: each robot's `RobotAt` run over every station (0, 1, …) as one op.
fn ops(features: &[Feature]) -> Vec<Op> {
    let mut ops = Vec::new();
    let mut k = 0;
    while k < features.len() {
        let run = match features[k] {
            Feature::RobotAt(r, s) if s.index() == 0 => features[k..]
                .iter()
                .enumerate()
                .take_while(|&(j, f)| matches!(*f, Feature::RobotAt(q, s) if q == r && s.index() == j))
                .count(),
            _ => 0,
        };
        if run > 1 {
            if let Feature::RobotAt(r, _) = features[k] {
                ops.push(Op::RobotAt(r, run));
            }
            k += run;
        } else {
            ops.push(Op::One(features[k]));
            k += 1;
        }
    }
    ops
}

/// One feature's value, read on its own.
fn value(f: Feature, sim: &Sim) -> f32 {
    let sc = sim.scenario();
    let frac = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f32 / b as f32 };
    match f {
        Feature::SourceWaiting(_, t) => frac(sim.waiting_at_source(t), sc.wp_type(t).quantity),
        Feature::InProcess(s, t) => f32::from(sim.machine_content(s) == Some((t, false))),
        Feature::Finished(s, t) => f32::from(sim.machine_content(s) == Some((t, true))),
        Feature::BufferCount(s, t) => frac(sim.buffer_count(s, t) as u64, u64::from(sc.station(s).capacity)),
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

    /// `write` (robot states read once, position one-hots as blocks) gives every feature's own
    /// value, at every decision of twenty episodes whose k-th decision takes the
    /// `(7k + episode)`-th of its feasible moves and wait (modulo their number).
    #[test]
    fn write_equals_each_features_own_value() {
        for (name, src) in [
            ("srmc.ron", include_str!("../../scenarios/srmc.ron")),
            ("grmc.ron", include_str!("../../scenarios/grmc.ron")),
            ("flex.ron", include_str!("../../scenarios/flex.ron")),
        ] {
            let sc = Arc::new(Scenario::from_ron(src, name).unwrap());
            let layout = ObsLayout::new(&sc);
            assert!(layout.ops.iter().any(|op| matches!(op, Op::RobotAt(..))), "{name}: no one-hot block");
            let mut out = vec![f32::NAN; layout.len()];
            let mut checked = 0;
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            for episode in 0..20 {
                sim.reset(episode);
                let mut k = 0;
                while sim.decision().is_some() {
                    layout.write(&sim, &mut out);
                    for (i, (&got, &f)) in out.iter().zip(&layout.features).enumerate() {
                        assert_eq!(got.to_bits(), value(f, &sim).to_bits(), "{name}: feature {}", layout.names[i]);
                    }
                    checked += 1;
                    let wait = sim.decision().is_some_and(|dp| dp.wait_allowed);
                    let mut options: Vec<Action> =
                        sim.mask().iter().enumerate().filter(|&(_, &f)| f).map(|(i, _)| Action::Move(i)).collect();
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
