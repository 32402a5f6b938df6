//! Gradient monitoring (LEARNERS.md §3, a reconstruction): between backward and the optimizer
//! step, only the gradient entries whose monitored magnitude reaches the `lf`-quantile of their
//! tensor pass. Every choice the reconstruction had to make is a config option.

use serde::{Deserialize, Serialize};

use crate::nn::Slot;

/// Which GM.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmVariant {
    /// The mask is recomputed from the current decision value at `start_k` and every `repeat_k`.
    Vanilla,
    /// M-WGM: momentum of the decision value every update, mask every `repeat_k`.
    Momentum,
    /// AM-WGM: momentum, and `lf` adapted to the return every `repeat_k`.
    Adaptive,
}

/// What a weight's importance is measured by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmDecision {
    /// `|G|`.
    AbsGrad,
    /// `|G·W|`.
    AbsGradTimesWeight,
    /// `|G| / (|W| + eps)`.
    GradOverWeight,
}

/// How the momentum starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmStart {
    /// `Mom = 0`.
    Cold,
    /// `Mom = D` at the first update.
    Hot,
}

/// Gradient-monitoring settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GmConfig {
    pub variant: GmVariant,
    pub decision: GmDecision,
    pub start: GmStart,
    /// Momentum of the decision value.
    pub beta: f32,
    /// Quantile below which gradients are masked out (0: nothing masked).
    pub lf: f32,
    pub lf_min: f32,
    pub lf_max: f32,
    /// Step of the adaptive `lf`.
    pub alpha: f32,
    /// Update at which masking starts.
    pub start_k: u64,
    /// Updates between mask recomputations (and `lf` adaptations).
    pub repeat_k: u64,
    /// Also mask bias vectors (by default only weight matrices).
    pub include_biases: bool,
}

impl Default for GmConfig {
    fn default() -> Self {
        GmConfig {
            variant: GmVariant::Adaptive,
            decision: GmDecision::AbsGrad,
            start: GmStart::Cold,
            beta: 0.9,
            lf: 0.5,
            lf_min: 0.2,
            lf_max: 0.9,
            alpha: 0.05,
            start_k: 10,
            repeat_k: 10,
            include_biases: false,
        }
    }
}

/// GM state for one group of tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GmState {
    pub cfg: GmConfig,
    pub lf: f32,
    pub updates: u64,
    pub mom: Vec<Vec<f32>>,
    pub mask: Vec<Vec<bool>>,
    /// Mean return of the previous adaptation window.
    pub last_window_return: Option<f64>,
}

impl GmState {
    pub fn new(cfg: GmConfig) -> GmState {
        GmState { lf: cfg.lf, cfg, updates: 0, mom: Vec::new(), mask: Vec::new(), last_window_return: None }
    }

    fn monitored(&self, s: &Slot) -> bool {
        s.is_weight || self.cfg.include_biases
    }

    fn decision(&self, g: &[f32], w: &[f32]) -> Vec<f32> {
        match self.cfg.decision {
            GmDecision::AbsGrad => g.iter().map(|x| x.abs()).collect(),
            GmDecision::AbsGradTimesWeight => g.iter().zip(w).map(|(x, y)| (x * y).abs()).collect(),
            GmDecision::GradOverWeight => g.iter().zip(w).map(|(x, y)| x.abs() / (y.abs() + 1e-8)).collect(),
        }
    }

    /// Masks `grads` in place. `recent_return` is the mean episode return since the last
    /// adaptation (used by the adaptive variant).
    pub fn apply(&mut self, grads: &mut [Slot], weights: &[Slot], recent_return: Option<f64>) {
        let first = self.mom.is_empty();
        if first {
            self.mom = grads.iter().map(|g| vec![0.0; g.data.len()]).collect();
            self.mask = grads.iter().map(|g| vec![true; g.data.len()]).collect();
        }
        let k = self.updates;
        self.updates += 1;
        let recompute = k >= self.cfg.start_k && (k - self.cfg.start_k) % self.cfg.repeat_k.max(1) == 0;
        if recompute && self.cfg.variant == GmVariant::Adaptive {
            if let Some(r) = recent_return {
                if let Some(prev) = self.last_window_return {
                    if r > prev {
                        self.lf += self.cfg.alpha;
                    } else if r < prev {
                        self.lf -= self.cfg.alpha;
                    }
                    self.lf = self.lf.clamp(self.cfg.lf_min, self.cfg.lf_max);
                }
                self.last_window_return = Some(r);
            }
        }
        for i in 0..grads.len() {
            if !self.monitored(&grads[i]) {
                continue;
            }
            let d = self.decision(&grads[i].data, &weights[i].data);
            let source = match self.cfg.variant {
                GmVariant::Vanilla => d,
                GmVariant::Momentum | GmVariant::Adaptive => {
                    let beta = self.cfg.beta;
                    let mom = &mut self.mom[i];
                    if first && self.cfg.start == GmStart::Hot {
                        mom.copy_from_slice(&d);
                    } else {
                        for (m, x) in mom.iter_mut().zip(&d) {
                            *m = beta * *m + (1.0 - beta) * x;
                        }
                    }
                    mom.clone()
                }
            };
            if recompute {
                let t = quantile(&source, self.lf);
                for (mk, x) in self.mask[i].iter_mut().zip(&source) {
                    *mk = *x >= t;
                }
            }
            for (g, &keep) in grads[i].data.iter_mut().zip(&self.mask[i]) {
                if !keep {
                    *g = 0.0;
                }
            }
        }
    }

    /// Fraction of monitored weights whose gradient passes.
    pub fn utilization(&self) -> f32 {
        let (on, all) = self
            .mask
            .iter()
            .fold((0usize, 0usize), |(on, all), m| (on + m.iter().filter(|&&b| b).count(), all + m.len()));
        if all == 0 {
            1.0
        } else {
            on as f32 / all as f32
        }
    }
}

/// The `q`-quantile of `xs` (nearest rank, lower): the value below which a fraction `q` lies.
pub fn quantile(xs: &[f32], q: f32) -> f32 {
    if xs.is_empty() || q <= 0.0 {
        return f32::NEG_INFINITY;
    }
    let mut v = xs.to_vec();
    let k = ((q.min(1.0) * v.len() as f32).floor() as usize).min(v.len() - 1);
    let (_, x, _) = v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    *x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slot(data: &[f32]) -> Slot {
        Slot { data: data.to_vec(), is_weight: true }
    }

    #[test]
    fn quantile_by_hand() {
        let xs = [0.5, 0.1, 0.4, 0.2, 0.3];
        assert_eq!(quantile(&xs, 0.0), f32::NEG_INFINITY);
        assert_eq!(quantile(&xs, 0.4), 0.3); // floor(0.4·5) = 2 → third smallest
        assert_eq!(quantile(&xs, 0.5), 0.3);
        assert_eq!(quantile(&xs, 0.99), 0.5);
    }

    #[test]
    fn vanilla_masks_the_smallest_gradients() {
        let cfg =
            GmConfig { variant: GmVariant::Vanilla, lf: 0.5, start_k: 0, repeat_k: 1, ..Default::default() };
        let mut gm = GmState::new(cfg);
        let w = [slot(&[1.0; 4])];
        let mut g = [slot(&[0.1, -0.4, 0.3, -0.2])];
        gm.apply(&mut g, &w, None);
        // |G| sorted: 0.1 0.2 0.3 0.4; the 0.5-quantile is 0.3: keep 0.3 and 0.4.
        assert_eq!(g[0].data, vec![0.0, -0.4, 0.3, 0.0]);
        assert_eq!(gm.utilization(), 0.5);
    }

    #[test]
    fn momentum_remembers_past_gradients() {
        let cfg = GmConfig {
            variant: GmVariant::Momentum,
            beta: 0.5,
            lf: 0.5,
            start_k: 1,
            repeat_k: 1,
            ..Default::default()
        };
        let mut gm = GmState::new(cfg);
        let w = [slot(&[1.0; 2])];
        // Update 0: no mask yet; Mom = 0.5·[1, 0] = [0.5, 0].
        let mut g = [slot(&[1.0, 0.0])];
        gm.apply(&mut g, &w, None);
        assert_eq!(g[0].data, vec![1.0, 0.0]);
        assert_eq!(gm.mom[0], vec![0.5, 0.0]);
        // Update 1: Mom = 0.5·[0.5, 0] + 0.5·[0, 0.6] = [0.25, 0.3]; quantile(0.5) of two = 0.3:
        // only the second entry passes, though the first gradient... is 0 anyway; check the mask.
        let mut g = [slot(&[0.0, 0.6])];
        gm.apply(&mut g, &w, None);
        assert_eq!(gm.mom[0], vec![0.25, 0.3]);
        assert_eq!(gm.mask[0], vec![false, true]);
        // Update 2: a large first gradient is masked: the mask (momentum) lags.
        let mut g = [slot(&[0.9, 0.0])];
        gm.apply(&mut g, &w, None);
        // Mom = [0.125 + 0.45, 0.15] = [0.575, 0.15] → mask recomputed: [true, false].
        assert_eq!(gm.mask[0], vec![true, false]);
        assert_eq!(g[0].data, vec![0.9, 0.0]);
    }

    #[test]
    fn adaptive_lf_follows_the_return() {
        let cfg = GmConfig {
            variant: GmVariant::Adaptive,
            lf: 0.5,
            alpha: 0.1,
            lf_min: 0.2,
            lf_max: 0.7,
            start_k: 0,
            repeat_k: 2,
            ..Default::default()
        };
        let mut gm = GmState::new(cfg);
        let w = [slot(&[1.0; 4])];
        let step = |gm: &mut GmState, r: f64| {
            let mut g = [slot(&[0.1, 0.2, 0.3, 0.4])];
            gm.apply(&mut g, &w, Some(r));
        };
        step(&mut gm, 1.0); // k=0: first window recorded, lf unchanged
        assert!((gm.lf - 0.5).abs() < 1e-6);
        step(&mut gm, 5.0); // k=1: not a recompute step
        step(&mut gm, 2.0); // k=2: 2.0 > 1.0 → lf 0.6
        assert!((gm.lf - 0.6).abs() < 1e-6);
        step(&mut gm, 0.0);
        step(&mut gm, 3.0); // k=4: 3.0 > 2.0 → lf 0.7 (the max)
        step(&mut gm, 0.0);
        step(&mut gm, 9.0); // k=6: better again, clamped at 0.7
        assert!((gm.lf - 0.7).abs() < 1e-6);
        step(&mut gm, 0.0);
        step(&mut gm, 1.0); // k=8: worse → 0.6
        assert!((gm.lf - 0.6).abs() < 1e-6);
    }
}
