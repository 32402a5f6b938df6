//! `rmc-engine`: a deterministic discrete-event simulator of robot manufacturing cells.
//!
//! A cell is a petgraph graph of stations (sources, machines, buffers, sinks) and links, served
//! by transport robots; workpiece types follow routes of process steps. Time is integer
//! milliseconds; events run in `(time, seq)` order; every random draw comes from a named
//! ChaCha stream of the run seed. The same scenario, seed and policy give the same trace, byte
//! for byte.
//!
//! ```
//! use std::sync::Arc;
//! use rmc_engine::{policy::{run, Baseline}, Scenario, Sim, SimConfig, EndReason};
//!
//! let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/srmc.ron")).unwrap();
//! let scenario = Arc::new(Scenario::from_ron(&src, "srmc.ron").unwrap());
//! let mut sim = Sim::new(scenario, SimConfig::default());
//! let end = run(&mut sim, 1, Baseline::Greedy.controller().as_mut()).unwrap();
//! assert_eq!(end, EndReason::TargetReached);
//! ```
//!
//! **Invariant:** the engine does no file or terminal I/O and knows no particular cell.

pub mod bounds;
pub mod cell;
pub mod exact;
pub mod metrics;
pub mod observe;
pub mod plan;
pub mod policy;
mod queue;
pub mod reward;
pub mod rng;
pub mod scenario;
pub mod sim;
pub mod time;
pub mod trace;

pub use cell::{
    Cell, Link, LinkId, Move, Robot, RobotId, Station, StationId, StationKind, WpType, WpTypeDef,
};
pub use metrics::EpisodeMetrics;
pub use observe::{GraphObs, ObsLayout};
pub use plan::{Plan, PlanError, PlanPolicy, Timing};
pub use policy::{Baseline, Controller};
pub use reward::RewardSpec;
pub use scenario::{ErrorKind, Scenario, ScenarioError, ScenarioErrors};
pub use sim::{Action, ActionError, DecisionPoint, EndReason, Sim, SimConfig, Status, Step};
pub use time::Tick;
