//! Episode metrics (CELL-MODEL.md §5): outcome, makespan, parts out, utilisation, flow times.

use serde::Serialize;

use crate::sim::stepping::EndReason;
use crate::time::Tick;

/// How a machine spent the episode, in ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MachineMetrics {
    pub name: String,
    /// Processing.
    pub busy: Tick,
    /// Holding a finished workpiece that no robot has picked yet.
    pub blocked: Tick,
    /// Empty (including while a workpiece is on its way).
    pub starved: Tick,
}

/// How a robot spent the episode, in ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RobotMetrics {
    pub name: String,
    /// From pick to the end of place.
    pub loaded: Tick,
    /// From the decision to the end of pick.
    pub empty: Tick,
    pub idle: Tick,
}

/// Per workpiece type.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TypeMetrics {
    pub name: String,
    pub target: u64,
    pub parts_out: u64,
    /// Mean time from release to completion, seconds; `None` if none completed.
    pub mean_flow_s: Option<f64>,
}

/// Everything measured over one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeMetrics {
    pub outcome: EndReason,
    pub makespan: Tick,
    pub types: Vec<TypeMetrics>,
    pub machines: Vec<MachineMetrics>,
    pub robots: Vec<RobotMetrics>,
    pub decisions: u64,
    /// Events popped from the queue.
    pub events: u64,
    /// Extrinsic reward paid over the episode.
    pub extrinsic_return: f64,
}

impl EpisodeMetrics {
    /// Workpieces completed, all types together.
    pub fn parts_out(&self) -> u64 {
        self.types.iter().map(|t| t.parts_out).sum()
    }
}
