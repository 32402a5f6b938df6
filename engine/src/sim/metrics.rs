//! [`Sim::metrics`]: the episode's metrics (the records of [`crate::metrics`]) read from the
//! state, with the phase in progress counted up to now.

use super::Sim;
use crate::cell::StationKind;
use crate::metrics::{EpisodeMetrics, MachineMetrics, RobotMetrics, TypeMetrics};

impl Sim {
    /// The episode's metrics so far (final once the episode is over).
    pub fn metrics(&self) -> EpisodeMetrics {
        let sc = &self.sc;
        let now = self.now;
        EpisodeMetrics {
            outcome: self.outcome,
            makespan: if self.outcome.is_some() { self.makespan } else { now },
            types: sc
                .types
                .iter()
                .enumerate()
                .map(|(i, t)| TypeMetrics {
                    name: t.name.clone(),
                    target: t.quantity,
                    parts_out: self.completed[i],
                    mean_flow_s: (self.completed[i] > 0)
                        .then(|| self.flow_sum[i] as f64 / self.completed[i] as f64 / 1000.0),
                })
                .collect(),
            machines: sc
                .cell
                .station_ids()
                .filter(|&s| sc.station(s).kind == StationKind::Machine)
                .map(|s| {
                    let m = &self.machines[s.index()];
                    let mut t = m.totals;
                    t.add(m.phase, now - m.since);
                    MachineMetrics {
                        name: sc.station(s).name.clone(),
                        starved: t.starved,
                        busy: t.busy,
                        blocked: t.blocked,
                    }
                })
                .collect(),
            robots: sc
                .robot_ids()
                .map(|r| {
                    let st = &self.robots[r.index()];
                    let mut t = st.totals;
                    t.add(st.phase, now - st.since);
                    RobotMetrics {
                        name: sc.robot(r).name.clone(),
                        loaded: t.loaded,
                        empty: t.empty,
                        idle: t.idle(now),
                    }
                })
                .collect(),
            decisions: self.decisions,
            events: self.events,
            extrinsic_return: self.return_acc,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use crate::policy::{run, Baseline};
    use crate::scenario::Scenario;
    use crate::sim::{EndReason, Sim, SimConfig, Status};

    /// One workpiece through one machine: every phase's ticks follow by hand from the cell.
    const CELL: &str = r#"Scenario(
        name: "one",
        stations: [
            (name: "IN", kind: Source, pos: (0.0, 0.0)),
            (name: "M", kind: Machine, pos: (1000.0, 0.0), process: {"P": Fixed(2.0)}),
            (name: "OUT", kind: Sink, pos: (2000.0, 0.0)),
        ],
        robots: [(name: "arm", home: "IN", speed: 1000.0, pick: 0.5, place: 0.5)],
        types: [(name: "P", source: "IN", quantity: 1, route: ["M"], sink: "OUT")],
        links: [
            (from: "IN", to: "M", types: ["P"], robots: ["arm"]),
            (from: "M", to: "OUT", types: ["P"], robots: ["arm"]),
        ],
    )"#;

    #[test]
    fn metrics_say_when_the_episode_is_unfinished_and_name_each_phase() {
        let sc = Arc::new(Scenario::from_ron(CELL, "one.ron").unwrap());
        let mut sim = Sim::new(sc, SimConfig::default());
        assert!(matches!(sim.reset(1).status, Status::Decide(_)));
        let early = sim.metrics();
        assert_eq!((early.outcome, early.makespan), (None, 0));

        assert_eq!(run(&mut sim, 1, Baseline::Fifo.controller().as_mut()).unwrap(), EndReason::TargetReached);
        let m = sim.metrics();
        assert_eq!(m.outcome, Some(EndReason::TargetReached));
        // IN → M: pick at 0.5 s, 1 s loaded, place at 2 s; M busy until 4 s; M → OUT: pick at
        // 4.5 s, 1 s loaded, place at 6 s.
        assert_eq!(m.makespan, 6000);
        let mach = &m.machines[0];
        assert_eq!((mach.starved, mach.busy, mach.blocked), (2000 + 1500, 2000, 500));
        let arm = &m.robots[0];
        assert_eq!((arm.loaded, arm.empty, arm.idle), (1500 + 1500, 500 + 500, 2000));
    }
}
