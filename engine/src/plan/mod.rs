//! Plans (CELL-MODEL.md §10): a schedule as the engine replays it, its JSON form, the
//! controller that follows one, and the plan of a recorded run.
//!
//! A plan gives, per robot, the instants at which it decides and the move it takes; the robot
//! waits in between. With [`Timing::Exact`] every move must be taken at its instant: at a
//! decision point of robot `r` at `now` whose next planned move is at `t`, `now < t` waits,
//! `now == t` takes the move, and `now > t` is an error (the robot was not asked at `t`).
//! With [`Timing::Earliest`] (a solver's raw schedule, whose instants need not fall on engine
//! events) the moves keep their global order `(t, robot index)`: a robot takes its next move at
//! its first decision point where the move is feasible and every earlier move of the plan that
//! shares a station with it has been started. Replaying an `earliest` plan and recording the run
//! gives the equivalent `exact` plan.
//!
//! By concern: this file holds the resolved plan (`Plan`, its moves and errors) and the plan of
//! a recorded run; `format` the JSON form (`PlanSpec`, reading and writing a plan file);
//! `replay` the controller that follows a plan (`PlanPolicy`).

use crate::cell::RobotId;
use crate::scenario::Scenario;
use crate::time::Tick;
use crate::trace::{TraceEvent, TraceKind};

mod format;
mod replay;

pub use format::{MoveSpec, PlanSpec, RobotPlanSpec, PLAN_FORMAT, PLAN_VERSION};
pub use replay::PlanPolicy;

/// How a plan's instants are followed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Timing {
    /// Every move at its instant, exactly.
    Exact,
    /// Every move as early as it is feasible, in the plan's order.
    Earliest,
}

/// A plan file the engine refused: the file, where in it, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}{at}: {msg}")]
pub struct PlanError {
    pub file: String,
    /// `:line:col` for a syntax error, ` robots[1].moves[3]` for a name or an order.
    pub at: String,
    pub msg: String,
}

/// A planned move, resolved against the scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannedMove {
    pub t: Tick,
    /// Index into the robot's action list.
    pub action: usize,
}

/// A plan resolved against a scenario: per robot (in robot index order) its moves in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub seed: u64,
    pub timing: Timing,
    pub makespan: Option<Tick>,
    pub lower_bound: Option<Tick>,
    pub source: Option<String>,
    pub robots: Vec<Vec<PlannedMove>>,
}

impl Plan {
    /// The `exact` plan of a recorded run: its `decide` records that took a move.
    pub fn from_trace(sc: &Scenario, seed: u64, trace: &[TraceEvent]) -> Plan {
        let mut robots = vec![Vec::new(); sc.robots.len()];
        let mut makespan = None;
        for e in trace {
            match e.kind {
                TraceKind::Decide { robot, action: Some(mv) } => {
                    let actions = &sc.robot(robot).actions;
                    // A recorded move is always one of the robot's actions.
                    if let Some(action) = actions.iter().position(|a| *a == mv) {
                        robots[robot.index()].push(PlannedMove { t: e.t, action });
                    }
                }
                TraceKind::EpisodeEnd { makespan: m, .. } => makespan = Some(m),
                _ => {}
            }
        }
        Plan { seed, timing: Timing::Exact, makespan, lower_bound: None, source: None, robots }
    }

    /// Every planned move, in the plan's global order `(t, robot index)`.
    fn global_order(&self) -> Vec<(RobotId, usize)> {
        let mut all: Vec<(Tick, usize, usize)> = Vec::new();
        for (r, moves) in self.robots.iter().enumerate() {
            all.extend(moves.iter().enumerate().map(|(j, m)| (m.t, r, j)));
        }
        all.sort_unstable();
        all.into_iter().map(|(_, r, j)| (RobotId(r as u32), j)).collect()
    }
}
