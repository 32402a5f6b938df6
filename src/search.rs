//! `rmc eval RUN --search N|pilot`: the search modes on top of a learned policy, reported apart
//! from the online policy, and the best schedule written as a plan.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use rmc_engine::Scenario;
use rmc_learners::search::{pilot, search, PilotConfig, PilotResult, SearchResult};
use rmc_learners::PolicyFile;
use serde_json::{json, Value};

use crate::output::write_atomic;

/// The episode the search schedules (the evaluation's first seed).
pub const SEARCH_EPISODE_SEED: u64 = 1;
/// The seed of the search's own sampling streams.
pub const SEARCH_SEED: u64 = 0;

/// Which search `--search` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SearchMode {
    /// The best of N sampled rollouts of the stochastic policy.
    Sample(u64),
    /// The pilot method with the policy as base policy.
    Pilot,
}

/// `--search`: a number of samples (1 to 1,000,000) or `pilot`.
pub fn parse_mode(s: &str) -> std::result::Result<SearchMode, String> {
    if s == "pilot" {
        return Ok(SearchMode::Pilot);
    }
    match s.parse::<u64>() {
        Ok(n) if (1..=1_000_000).contains(&n) => Ok(SearchMode::Sample(n)),
        _ => Err(format!("\"{s}\" is neither a number of samples (1 to 1000000) nor \"pilot\"")),
    }
}

/// Runs the pilot search and writes its best plan to `plan` if one was found.
pub fn run_pilot(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    config: PilotConfig,
    plan: Option<&Path>,
) -> Result<PilotResult> {
    let found =
        pilot(policy, sc, SEARCH_EPISODE_SEED, config).map_err(|e| anyhow::anyhow!("search failed: {e}"))?;
    if let Some(p) = plan {
        let Some((_, best)) = &found.best else {
            anyhow::bail!(
                "no schedule of the pilot search reached the target; no plan written to {}",
                p.display()
            );
        };
        write_atomic(p, format!("{}\n", serde_json::to_string_pretty(best)?).as_bytes())?;
    }
    Ok(found)
}

/// The pilot search's result as JSON.
pub fn pilot_json(r: &PilotResult, config: PilotConfig) -> Value {
    let secs = rmc_engine::time::ticks_to_seconds;
    json!({
        "mode": "search: pilot method, the learned policy as base policy",
        "episode_seed": SEARCH_EPISODE_SEED,
        "budget": config.budget,
        "width": config.width,
        "wait": config.wait,
        "rollouts": r.rollouts,
        "passes": r.passes,
        "policy_makespan_s": (r.base.0 == rmc_engine::EndReason::TargetReached).then(|| secs(r.base.1)),
        "best_makespan_s": r.best.as_ref().map(|b| secs(b.0)),
        "improvements": r.improvements.iter().map(|&(k, m)| json!({"rollouts": k, "makespan_s": secs(m)})).collect::<Vec<_>>(),
    })
}

/// The pilot search's result as text, apart from the policies' table.
pub fn pilot_text(r: &PilotResult) -> String {
    let secs = rmc_engine::time::ticks_to_seconds;
    let base = if r.base.0 == rmc_engine::EndReason::TargetReached {
        format!("{:.3} s", secs(r.base.1))
    } else {
        r.base.0.to_string()
    };
    match &r.best {
        Some((m, _)) => format!(
            "search (not the online policy): pilot method on seed {SEARCH_EPISODE_SEED}, the learned policy \
             completing every option: {:.3} s after {} rollouts in {} passes (the policy alone: {base})",
            secs(*m),
            r.rollouts,
            r.passes
        ),
        None => format!(
            "search (not the online policy): no schedule of the pilot method on seed {SEARCH_EPISODE_SEED} reached \
             the target in {} rollouts (the policy alone: {base})",
            r.rollouts
        ),
    }
}

/// Runs the sampling search and writes its best plan to `plan` if one was found.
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
