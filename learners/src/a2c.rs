//! A2C pieces that need no tensors: generalised advantage estimation and running statistics.

use serde::{Deserialize, Serialize};

/// GAE(λ) over one environment's contiguous transitions: `δ = r + γ(1−d)V(s') − V(s)`,
/// `A = δ + γλ(1−d)A'`. Returns `(advantages, returns = A + V)`. With `λ = 1` this is the
/// classic n-step A2C target bootstrapped from the last `V(s')`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    dones: &[bool],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    gae_with(rewards, values, next_values, dones, |_| gamma, lambda)
}

/// GAE with a discount per transition (`gamma_of(t)`), for semi-MDP discounting `γ^Δt`.
pub fn gae_with(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    dones: &[bool],
    gamma_of: impl Fn(usize) -> f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut next_adv = 0.0;
    for t in (0..n).rev() {
        let gamma = gamma_of(t);
        let not_done = if dones[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * not_done * next_values[t] - values[t];
        next_adv = delta + gamma * lambda * not_done * next_adv;
        adv[t] = next_adv;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// Running mean and variance (Chan et al.'s parallel update), in `f64`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunningStats {
    pub count: f64,
    pub mean: f64,
    pub m2: f64,
}

impl RunningStats {
    pub fn push_batch(&mut self, xs: &[f64]) {
        if xs.is_empty() {
            return;
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let m2 = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>();
        let delta = mean - self.mean;
        let total = self.count + n;
        self.mean += delta * n / total;
        self.m2 += m2 + delta * delta * self.count * n / total;
        self.count = total;
    }

    pub fn std(&self) -> f64 {
        if self.count < 2.0 {
            1.0
        } else {
            (self.m2 / self.count).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_worked_example() {
        // Three steps, the last terminal; γ = 0.9, λ = 0.8. By hand:
        // δ2 = 1 − 0.5 = 0.5                       A2 = 0.5
        // δ1 = 0 + 0.9·0.5 − 0.4 = 0.05            A1 = 0.05 + 0.72·0.5 = 0.41
        // δ0 = 0 + 0.9·0.4 − 0.3 = 0.06            A0 = 0.06 + 0.72·0.41 = 0.3552
        let (adv, ret) =
            gae(&[0.0, 0.0, 1.0], &[0.3, 0.4, 0.5], &[0.4, 0.5, 9.0], &[false, false, true], 0.9, 0.8);
        let want = [0.3552, 0.41, 0.5];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{adv:?}");
        }
        assert!((ret[0] - 0.6552).abs() < 1e-6);
    }

    #[test]
    fn gae_lambda_one_is_the_n_step_return() {
        // λ = 1, no terminal: A0 + V0 = r0 + γ r1 + γ² V(s2).
        let (_, ret) = gae(&[1.0, 2.0], &[0.0, 0.0], &[0.0, 10.0], &[false, false], 0.5, 1.0);
        assert!((ret[0] - (1.0 + 0.5 * 2.0 + 0.25 * 10.0)).abs() < 1e-6);
    }

    #[test]
    fn semi_mdp_discount_per_transition() {
        // One step of 3 s at γ = 0.9 per second: the bootstrap is discounted by 0.9³ = 0.729.
        let dt = [3.0f32];
        let (_, ret) = gae_with(&[0.0], &[0.0], &[1.0], &[false], |t| 0.9f32.powf(dt[t]), 1.0);
        assert!((ret[0] - 0.729).abs() < 1e-6);
    }

    #[test]
    fn running_stats_match_two_pass() {
        let xs: Vec<f64> = (0..100).map(|i| ((i * 37) % 17) as f64 * 0.5).collect();
        let mut s = RunningStats::default();
        s.push_batch(&xs[..30]);
        s.push_batch(&xs[30..]);
        let mean = xs.iter().sum::<f64>() / 100.0;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 100.0;
        assert!((s.mean - mean).abs() < 1e-9);
        assert!((s.std() - var.sqrt()).abs() < 1e-9);
    }
}
