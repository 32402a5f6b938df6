//! `rmc eval RUN --search N`: the search mode on top of a learned policy, reported apart from
//! the online policy, and its best schedule written as a plan.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use rmc_engine::Scenario;
use rmc_learners::search::{search, SearchResult};
use rmc_learners::PolicyFile;
use serde_json::{json, Value};

use crate::output::write_atomic;

/// The episode the search schedules (the evaluation's first seed).
pub const SEARCH_EPISODE_SEED: u64 = 1;
/// The seed of the search's own sampling streams.
pub const SEARCH_SEED: u64 = 0;

/// Runs the search and writes its best plan to `plan` if one was found.
pub fn run(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    samples: u64,
    temperature: f32,
    plan: Option<&Path>,
) -> Result<SearchResult> {
    let found = search(policy, sc, SEARCH_EPISODE_SEED, samples, temperature, SEARCH_SEED)
        .map_err(|e| anyhow::anyhow!("search failed: {}", e.chain()))?;
    if let Some(p) = plan {
        let Some((_, _, best)) = &found.best else {
            anyhow::bail!("no sample of {samples} reached the target; no plan written to {}", p.display());
        };
        write_atomic(p, format!("{}\n", serde_json::to_string_pretty(best)?).as_bytes())?;
    }
    Ok(found)
}

/// The search's result as JSON.
pub fn to_json(r: &SearchResult, temperature: f32) -> Value {
    let secs = rmc_engine::time::ticks_to_seconds;
    let mean = (!r.makespans.is_empty())
        .then(|| r.makespans.iter().map(|&m| secs(m)).sum::<f64>() / r.makespans.len() as f64);
    json!({
        "mode": "search: best of sampled rollouts of the stochastic policy",
        "episode_seed": SEARCH_EPISODE_SEED,
        "samples": r.samples,
        "temperature": temperature,
        "reached": r.reached,
        "best_sample": r.best.as_ref().map(|b| b.0),
        "best_makespan_s": r.best.as_ref().map(|b| secs(b.1)),
        "mean_makespan_s": mean,
    })
}

/// The search's result as text, apart from the policies' table.
pub fn to_text(r: &SearchResult, temperature: f32) -> String {
    let secs = rmc_engine::time::ticks_to_seconds;
    match &r.best {
        Some((k, m, _)) => format!(
            "search (not the online policy): best of {} sampled rollouts at temperature {temperature} on seed \
             {SEARCH_EPISODE_SEED}: {:.3} s (sample {k}; {}/{} reached the target)",
            r.samples,
            secs(*m),
            r.reached,
            r.samples
        ),
        None => format!(
            "search (not the online policy): none of {} sampled rollouts on seed {SEARCH_EPISODE_SEED} reached the target",
            r.samples
        ),
    }
}
