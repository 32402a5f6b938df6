//! Schedule quality while training: a cell's reference time, greedy evaluations of the current
//! policy on their own simulations, and the best policy kept.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::rng::Dist;
use rmc_engine::{policy, Baseline, EndReason, Scenario, Sim, SimConfig};

use crate::agent::AgentState;
use crate::policy::LearnedPolicy;
use crate::train::PolicyFile;
use crate::LearnError;

/// The seeds an evaluation runs: `1..=seeds` on a stochastic cell, seed 1 on a deterministic one
/// (where every seed gives the same episode).
pub fn eval_seeds(sc: &Scenario, seeds: u64) -> u64 {
    if sc.is_stochastic() {
        seeds.max(1)
    } else {
        1
    }
}

/// The reference time of a cell, in seconds: `greedy`'s mean makespan over the evaluation
/// seeds when it finishes on every one, else the cell's work content.
pub fn reference_seconds(sc: &Arc<Scenario>, seeds: u64) -> f64 {
    let mut ctl = Baseline::Greedy.controller();
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut total = 0.0;
    let n = eval_seeds(sc, seeds);
    for seed in 1..=n {
        match policy::run(&mut sim, seed, ctl.as_mut()) {
            Ok(EndReason::TargetReached) => {
                total += rmc_engine::time::ticks_to_seconds(sim.metrics().makespan)
            }
            _ => return work_content_seconds(sc),
        }
    }
    if total > 0.0 {
        total / n as f64
    } else {
        work_content_seconds(sc)
    }
}

fn mean_ticks(d: &Dist) -> f64 {
    match *d {
        Dist::Fixed(t) => t as f64,
        Dist::Uniform(a, b) => (a + b) / 2.0,
        Dist::Triangular(a, m, b) => (a + m + b) / 3.0,
        Dist::Normal(m, _) | Dist::Exponential(m) => m,
    }
}

/// Processing work per machine, seconds: every workpiece's route at its fastest alternative,
/// spread over the machines (at least 1 s).
pub fn work_content_seconds(sc: &Scenario) -> f64 {
    let mut work = 0.0;
    let mut machines = std::collections::BTreeSet::new();
    for (ty, t) in sc.type_ids().zip(sc.types()) {
        let mut per_piece = 0.0;
        for step in &t.route {
            machines.extend(step.iter().copied());
            let fastest = step
                .iter()
                .filter_map(|&m| sc.process_time(m, ty).map(mean_ticks))
                .fold(f64::INFINITY, f64::min);
            if fastest.is_finite() {
                per_piece += fastest;
            }
        }
        work += per_piece * t.quantity as f64;
    }
    (work / 1000.0 / machines.len().max(1) as f64).max(1.0)
}

/// One greedy evaluation of a policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Training episodes ended when it was taken.
    pub episode: u64,
    /// Seeds run, and how many of them reached the target.
    pub seeds: u64,
    pub reached: u64,
    pub mean_parts_out: f64,
    /// Mean makespan over the seeds that reached the target, seconds.
    pub mean_makespan_s: Option<f64>,
}

impl Evaluation {
    /// Strictly better: more seeds finished, then a shorter mean makespan, then more parts out.
    pub fn better_than(&self, other: &Evaluation) -> bool {
        if self.reached != other.reached {
            return self.reached > other.reached;
        }
        match (self.mean_makespan_s, other.mean_makespan_s) {
            (Some(a), Some(b)) if a != b => a < b,
            _ => self.mean_parts_out > other.mean_parts_out,
        }
    }
}

/// Runs `policy` greedily (most probable action) on `sc` for the evaluation seeds.
pub fn evaluate(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    seeds: u64,
    episode: u64,
) -> Result<Evaluation, LearnError> {
    evaluate_from(policy, sc, 1, seeds, episode)
}

/// [`evaluate`] on the seeds `first..first + seeds` of a stochastic cell (a deterministic cell
/// runs seed 1 alone, every seed giving the same episode).
pub fn evaluate_from(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    first: u64,
    seeds: u64,
    episode: u64,
) -> Result<Evaluation, LearnError> {
    let first = if sc.is_stochastic() { first.max(1) } else { 1 };
    let mut ctl = LearnedPolicy::new(policy, sc)?;
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let n = eval_seeds(sc, seeds);
    let (mut reached, mut parts, mut makespan) = (0, 0.0, 0.0);
    for seed in first..first + n {
        let end = policy::run(&mut sim, seed, &mut ctl)?;
        let m = sim.metrics();
        parts += m.parts_out() as f64;
        if end == EndReason::TargetReached {
            reached += 1;
            makespan += rmc_engine::time::ticks_to_seconds(m.makespan);
        }
    }
    Ok(Evaluation {
        episode,
        seeds: n,
        reached,
        mean_parts_out: parts / n as f64,
        mean_makespan_s: (reached > 0).then(|| makespan / reached as f64),
    })
}

/// The best policy seen so far and its evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Best {
    pub eval: Evaluation,
    pub agents: Vec<AgentState>,
}
