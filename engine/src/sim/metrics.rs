//! [`Sim::metrics`]: the episode's metrics (the records of [`crate::metrics`]) read from the
//! state, with the phase in progress counted up to now.

use super::{EndReason, Sim};
use crate::cell::StationKind;
use crate::metrics::{EpisodeMetrics, MachineMetrics, RobotMetrics, TypeMetrics};

impl Sim {
    /// The episode's metrics so far (final once the episode is over).
    pub fn metrics(&self) -> EpisodeMetrics {
        let sc = &self.sc;
        let now = self.now;
        EpisodeMetrics {
            outcome: self.outcome.unwrap_or(EndReason::TimeLimit),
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
                    t[m.phase as usize] += now - m.since;
                    MachineMetrics {
                        name: sc.station(s).name.clone(),
                        starved: t[0],
                        busy: t[1],
                        blocked: t[2],
                    }
                })
                .collect(),
            robots: sc
                .robot_ids()
                .map(|r| {
                    let st = &self.robots[r.index()];
                    let mut t = st.totals;
                    t[st.phase as usize] += now - st.since;
                    RobotMetrics { name: sc.robot(r).name.clone(), loaded: t[0], empty: t[1], idle: t[2] }
                })
                .collect(),
            decisions: self.decisions,
            events: self.events,
            extrinsic_return: self.return_acc,
        }
    }
}
