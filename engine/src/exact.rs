//! An exact search for the shortest makespan of a deterministic cell: best-first
//! branch-and-bound over the engine's own decision tree.
//!
//! The cell model's schedules are exactly the sequences of decisions at the engine's decision
//! points (CELL-MODEL.md §4, §10): a node is a [`Sim`] at a decision point, its children the
//! deciding robot's feasible moves and, where the model allows it, `Wait`. Every schedule the
//! engine can run is a path of this tree, so a search that cuts only what provably cannot beat
//! the incumbent finds the optimum when it runs out of nodes.
//!
//! Cuts, each sound:
//! - **bound**: a node whose state bound ([`StateBounds`], proved there), or the cell's own
//!   bound ([`bounds::lower_bounds`]), is at least the incumbent cannot lead to a shorter
//!   schedule;
//! - **dominance**: two nodes with the same [`Sim::state_key`] at instants `t1 ≤ t2` have the
//!   same futures, the second's `t2 − t1` later: the second is cut. The key counts identical
//!   workpieces by type and step, so orders of identical workpieces are one node. On cells with
//!   buffers the key misses one tie (see `state_key`), and dominance is off there.
//!
//! Nodes are expanded in ascending bound (deeper first among equals, which dives to complete
//! schedules), so the least bound of the open nodes is a proven lower bound on the optimum at
//! every moment, and it only rises; when no node is open, the incumbent is optimal.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::bounds::{self, StateBounds};
use crate::cell::StationKind;
use crate::scenario::Scenario;
use crate::sim::{Action, ActionError, EndReason, Sim, SimConfig, Status};
use crate::time::Tick;

/// When the search stops before it has closed every node.
///
/// Memory is limited by counts, not bytes: an open node is a whole simulation, whose size
/// grows with the cell (its stations, robots and workpieces), and a dominance entry is a
/// state key of a few dozen numbers. Counts are exact and the same on every machine; what
/// they cost in bytes is measured per cell (`docs/plans.md`).
#[derive(Clone, Debug)]
pub struct ExactLimits {
    /// Wall time.
    pub time: Duration,
    /// Open nodes held at once, at most: more stop the search (`stopped_by` `open nodes`).
    pub max_nodes: usize,
    /// Entries of the dominance table, at most: beyond them new states are not recorded (the
    /// search goes on, cutting less).
    pub max_table_entries: usize,
    /// Cut dominated states (on cells without buffers; see the module's documentation).
    pub dominance: bool,
}

impl Default for ExactLimits {
    fn default() -> Self {
        ExactLimits {
            time: Duration::from_secs(60),
            max_nodes: 200_000,
            max_table_entries: 4_000_000,
            dominance: true,
        }
    }
}

/// What the search found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExactOutcome {
    /// The shortest makespan found below the incumbent, with its decisions from the reset;
    /// `None` when nothing beat the incumbent.
    pub found: Option<(Tick, Vec<Action>)>,
    /// The best makespan known at the end: the found one, or else the incumbent.
    pub best: Option<Tick>,
    /// Proven: no schedule of the cell is shorter (the least bound of the open nodes, or
    /// `best` when none is open).
    pub lower_bound: Tick,
    /// The bound of the root.
    pub root_bound: Tick,
    /// Every node was closed: `best` is the optimum (or the cell cannot reach its target below
    /// the incumbent, when `best` is `None`).
    pub complete: bool,
    /// Why it stopped early: `time` or `open nodes`; or `episode limits` when an episode was
    /// cut short by the cell's time or decision limit while dominance was on (the decision
    /// count is not in the dominance key, so the cuts prove nothing then: the bound falls back
    /// to the root's).
    pub stopped_by: Option<&'static str>,
    pub expanded: u64,
    pub cut_by_bound: u64,
    pub cut_by_dominance: u64,
}

/// Why the search cannot run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ExactError {
    #[error("the cell has random processing times; the exact search needs a deterministic cell")]
    Stochastic,
    #[error("the engine refused a move of its own decision tree: {0}")]
    Engine(#[from] ActionError),
}

struct Node {
    sim: Sim,
    /// Index of the node's last decision in the path arena.
    path: u32,
    depth: u32,
}

/// Searches schedules of `sc` (reset with `seed`) shorter than `incumbent`.
pub fn search(
    sc: &Arc<Scenario>,
    seed: u64,
    incumbent: Option<Tick>,
    limits: &ExactLimits,
) -> Result<ExactOutcome, ExactError> {
    let state_bounds = StateBounds::new(sc).ok_or(ExactError::Stochastic)?;
    // The cell's own bounds hold for every schedule, so at every node: a floor under the
    // state bounds (which count no earliest decision into a machine).
    let floor = bounds::best(&bounds::lower_bounds(sc)).map_or(0, |b| b.ticks);
    let bound = |sim: &Sim| state_bounds.bound(&sim.residual()).max(floor);
    let dominance = limits.dominance && !sc.cell.stations().any(|s| s.kind == StationKind::Buffer);
    let started = Instant::now();
    let mut best = incumbent.unwrap_or(Tick::MAX);
    let mut found: Option<(Tick, u32)> = None;
    // The decisions of every generated node: (parent, action).
    let mut arena: Vec<(u32, Action)> = vec![(u32::MAX, Action::Wait)];
    let mut table: HashMap<Vec<u32>, Tick> = HashMap::new();
    let mut open: BinaryHeap<(Reverse<Tick>, u32, u64)> = BinaryHeap::new();
    let mut nodes: HashMap<u64, Node> = HashMap::new();
    let (mut expanded, mut cut_by_bound, mut cut_by_dominance) = (0u64, 0u64, 0u64);
    let mut next_id = 0u64;

    let mut root = Sim::new(Arc::clone(sc), SimConfig::default());
    let status = root.reset(seed).status;
    let root_bound = bound(&root);
    match status {
        Status::Done(EndReason::TargetReached) if root.now() < best => {
            best = root.now();
            found = Some((best, 0));
        }
        Status::Done(_) => {}
        Status::Decide(_) => {
            if root_bound < best {
                if dominance {
                    table.insert(root.state_key(), root.now());
                }
                nodes.insert(next_id, Node { sim: root, path: 0, depth: 0 });
                open.push((Reverse(root_bound), 0, next_id));
                next_id += 1;
            }
        }
    }
    let mut stopped_by = None;
    // An episode cut short by the cell's limits: the dominance key leaves the decision count
    // out, so with dominance on, a cut state's future may not have been the same.
    let mut truncated = false;
    while let Some(&(Reverse(b), _, id)) = open.peek() {
        if b >= best {
            // Every open node is cut by the incumbent.
            open.clear();
            nodes.clear();
            break;
        }
        if started.elapsed() >= limits.time {
            stopped_by = Some("time");
            break;
        }
        if nodes.len() > limits.max_nodes {
            stopped_by = Some("open nodes");
            break;
        }
        open.pop();
        let Some(node) = nodes.remove(&id) else { continue };
        if dominance {
            // Dominated since it was generated by a node reached earlier.
            if table.get(&node.sim.state_key()).is_some_and(|&t| t < node.sim.now()) {
                cut_by_dominance += 1;
                continue;
            }
        }
        expanded += 1;
        let Some(dp) = node.sim.decision() else { continue };
        let mut actions: Vec<Action> = node.sim.candidates().map(|c| Action::Move(c.action)).collect();
        if dp.wait_allowed {
            actions.push(Action::Wait);
        }
        for a in actions {
            let mut child = node.sim.clone();
            let status = child.step(a)?.status;
            arena.push((node.path, a));
            let path = (arena.len() - 1) as u32;
            match status {
                Status::Done(EndReason::TargetReached) => {
                    if child.now() < best {
                        best = child.now();
                        found = Some((best, path));
                    }
                    continue;
                }
                Status::Done(r) => {
                    truncated |= r.is_truncation();
                    continue;
                }
                Status::Decide(_) => {}
            }
            let cb = bound(&child).max(b);
            if cb >= best {
                cut_by_bound += 1;
                continue;
            }
            if dominance {
                let key = child.state_key();
                let room = table.len() < limits.max_table_entries;
                match table.get_mut(&key) {
                    Some(t) if *t <= child.now() => {
                        cut_by_dominance += 1;
                        continue;
                    }
                    Some(t) => *t = child.now(),
                    None if room => {
                        table.insert(key, child.now());
                    }
                    None => {}
                }
            }
            let depth = node.depth + 1;
            nodes.insert(next_id, Node { sim: child, path, depth });
            open.push((Reverse(cb), depth, next_id));
            next_id += 1;
        }
    }
    let voided = dominance && truncated;
    let lower = if voided {
        root_bound.min(best)
    } else {
        open.peek().map_or(best, |&(Reverse(b), _, _)| b.min(best))
    };
    let complete = open.is_empty() && !voided;
    if voided {
        stopped_by = Some("episode limits");
    }
    let best = (best != Tick::MAX).then_some(best);
    let found = found.map(|(t, mut at)| {
        let mut actions = Vec::new();
        while at != 0 {
            actions.push(arena[at as usize].1);
            at = arena[at as usize].0;
        }
        actions.reverse();
        (t, actions)
    });
    Ok(ExactOutcome {
        found,
        best,
        lower_bound: lower.min(best.unwrap_or(Tick::MAX)),
        root_bound,
        complete,
        stopped_by: if complete { None } else { stopped_by },
        expanded,
        cut_by_bound,
        cut_by_dominance,
    })
}
