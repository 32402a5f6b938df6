//! The curriculum: the run's stages (one cell per target), and promotion from one stage to the
//! next on the success rate of its episodes.

use std::sync::Arc;

use rmc_engine::Scenario;

use super::{RunState, Trainer};
use crate::config::{CurriculumConfig, TrainConfig};

/// The run's stages: the cell with each curriculum target, or the cell as it is.
pub(super) fn stages(cfg: &TrainConfig, scenario: Arc<Scenario>) -> Vec<Arc<Scenario>> {
    match &cfg.curriculum {
        Some(c) => c.targets.iter().map(|&t| Arc::new(scenario.with_target(t))).collect(),
        None => vec![scenario],
    }
}

impl RunState {
    /// Notes an episode of stage `env_stage` that ended (reaching its target or not); with a
    /// curriculum, moves to the next stage when the current one's recent success rate is met.
    pub(super) fn promote(
        &mut self,
        curriculum: Option<&CurriculumConfig>,
        env_stage: usize,
        success: bool,
        final_stage: usize,
    ) {
        if env_stage == self.stage {
            self.recent.push_back(success);
            if let Some(c) = curriculum {
                while self.recent.len() > c.window {
                    self.recent.pop_front();
                }
                let rate = self.recent.iter().filter(|&&s| s).count() as f64 / c.window as f64;
                if self.recent.len() >= c.window && rate >= c.threshold && self.stage < final_stage {
                    self.stage += 1;
                    self.recent.clear();
                }
            }
        }
    }
}

impl Trainer {
    pub fn stage(&self) -> usize {
        self.run.stage
    }

    /// Each type's target in the current stage, in the cell's order.
    pub fn stage_targets(&self) -> Vec<u64> {
        self.stages[self.run.stage].types().iter().map(|t| t.quantity).collect()
    }

    pub fn stage_target(&self) -> u64 {
        self.stages[self.run.stage].types().iter().map(|t| t.quantity).max().unwrap_or(0)
    }
}
