//! One learning agent: actor-critic, optional ICM, optimizers, gradient monitoring, and the
//! intrinsic-reward normaliser. Everything it holds can be saved and restored exactly.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::a2c::{gae, gae_with, RunningStats};
use crate::config::{A2cConfig, IcmConfig};
use crate::gm::{GmConfig, GmState};
use crate::nn::{
    self, clip_grad_norm, Batch, Group, IcmNets, LossCoefs, Mlp, MlpParams, Optimizer, Result, RowActs,
};

/// The logit added to masked actions: `exp` of it underflows to exactly 0 in `f32`, so a masked
/// action has probability 0 while the entropy stays finite.
pub const MASKED: f32 = -1.0e9;

/// One agent's networks and learning state.
#[derive(Debug)]
pub struct Agent {
    pub actor: Mlp,
    pub critic: Mlp,
    pub icm: Option<IcmNets>,
    pub ac_opt: Optimizer,
    pub icm_opt: Option<Optimizer>,
    pub gm: Option<GmState>,
    pub int_stats: RunningStats,
    pub obs_dim: usize,
    pub n_actions: usize,
    pub updates: u64,
}

/// An agent as plain numbers (checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    pub actor: MlpParams,
    pub critic: MlpParams,
    pub icm: Option<[MlpParams; 3]>,
    pub ac_opt: Optimizer,
    pub icm_opt: Option<Optimizer>,
    pub gm: Option<GmState>,
    pub int_stats: RunningStats,
    pub obs_dim: usize,
    pub n_actions: usize,
    pub updates: u64,
}

/// One finished transition of an agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub obs: Vec<f32>,
    pub mask_add: Vec<f32>,
    pub action: u32,
    pub value: f32,
    pub ext_reward: f32,
    pub next_obs: Vec<f32>,
    pub next_value: f32,
    pub done: bool,
    /// Simulated seconds from this decision to the next one.
    pub dt: f32,
    /// Which episode it belongs to: `(env, episode of that env)`.
    pub episode: (usize, u64),
    /// The acting forward's layer outputs for `obs`, for the update's forward pass.
    #[serde(skip)]
    pub kept: Kept,
}

/// The acting forward's layer outputs for a decision's observation ([`RowActs`]), carried with
/// it to the update: a cache, which checkpoints do not save and comparisons ignore (the update
/// computes what is missing, to the same numbers).
#[derive(Clone, Debug, Default)]
pub struct Kept(pub Option<RowActs>);

impl PartialEq for Kept {
    fn eq(&self, _: &Kept) -> bool {
        true
    }
}

/// What one update measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    pub transitions: usize,
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub inverse_loss: f32,
    pub forward_loss: f32,
    pub int_reward_mean: f32,
    pub grad_norm: f32,
    pub utilization: f32,
    pub lf: f32,
}

impl Agent {
    pub fn new(
        obs_dim: usize,
        n_actions: usize,
        a2c: &A2cConfig,
        icm: Option<&IcmConfig>,
        gm: Option<&GmConfig>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Agent> {
        let mut sizes = vec![obs_dim];
        sizes.extend(&a2c.hidden);
        let mut actor_sizes = sizes.clone();
        actor_sizes.push(n_actions);
        let mut critic_sizes = sizes;
        critic_sizes.push(1);
        let actor = Mlp::new(&actor_sizes, 0.01, rng)?;
        let critic = Mlp::new(&critic_sizes, 1.0, rng)?;
        let icm_nets = match icm {
            Some(c) => Some(IcmNets {
                encoder: Mlp::new(&[obs_dim, c.hidden, c.features], 1.0, rng)?,
                inverse: Mlp::new(&[2 * c.features, c.hidden, n_actions], 1.0, rng)?,
                forward: Mlp::new(&[c.features + n_actions, c.hidden, c.features], 1.0, rng)?,
            }),
            None => None,
        };
        Ok(Agent {
            actor,
            critic,
            icm: icm_nets,
            ac_opt: Optimizer::new(a2c.optimizer, a2c.lr),
            icm_opt: icm.map(|c| Optimizer::new(c.optimizer, c.lr)),
            gm: gm.map(|g| GmState::new(g.clone())),
            int_stats: RunningStats::default(),
            obs_dim,
            n_actions,
            updates: 0,
        })
    }

    pub fn state(&self) -> Result<AgentState> {
        Ok(AgentState {
            actor: self.actor.params()?,
            critic: self.critic.params()?,
            icm: match &self.icm {
                Some(i) => Some([i.encoder.params()?, i.inverse.params()?, i.forward.params()?]),
                None => None,
            },
            ac_opt: self.ac_opt.clone(),
            icm_opt: self.icm_opt.clone(),
            gm: self.gm.clone(),
            int_stats: self.int_stats.clone(),
            obs_dim: self.obs_dim,
            n_actions: self.n_actions,
            updates: self.updates,
        })
    }

    pub fn from_state(s: &AgentState) -> Result<Agent> {
        Ok(Agent {
            actor: Mlp::from_params(&s.actor)?,
            critic: Mlp::from_params(&s.critic)?,
            icm: match &s.icm {
                Some([e, i, f]) => Some(IcmNets {
                    encoder: Mlp::from_params(e)?,
                    inverse: Mlp::from_params(i)?,
                    forward: Mlp::from_params(f)?,
                }),
                None => None,
            },
            ac_opt: s.ac_opt.clone(),
            icm_opt: s.icm_opt.clone(),
            gm: s.gm.clone(),
            int_stats: s.int_stats.clone(),
            obs_dim: s.obs_dim,
            n_actions: s.n_actions,
            updates: s.updates,
        })
    }

    /// Log-probabilities (row-major, `n × n_actions`) and values for `n` observations.
    pub fn act(&self, obs: &[f32], mask_add: &[f32], n: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        nn::policy_forward(&self.actor, &self.critic, obs, n, mask_add)
    }

    /// [`Agent::act`], keeping each row's layer outputs for the update ([`Kept`]).
    pub fn act_kept(
        &self,
        obs: &[f32],
        mask_add: &[f32],
        n: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<RowActs>)> {
        nn::policy_forward_kept(&self.actor, &self.critic, obs, n, mask_add)
    }

    /// One A2C (+ ICM) update on transitions grouped by environment, each group in time order.
    /// `rewems` holds each environment's running discounted intrinsic return. Returns the
    /// statistics and the intrinsic reward given to each transition, in input order.
    pub fn update(
        &mut self,
        groups: &[Vec<Transition>],
        rewems: &mut [f64],
        a2c: &A2cConfig,
        icm_cfg: Option<&IcmConfig>,
        recent_return: Option<f64>,
    ) -> Result<(UpdateStats, Vec<Vec<f32>>)> {
        let all: Vec<&Transition> = groups.iter().flatten().collect();
        let n = all.len();
        let (d, na) = (self.obs_dim, self.n_actions);
        let mut obs = Vec::with_capacity(n * d);
        let mut next_obs = Vec::with_capacity(n * d);
        let mut mask_add = Vec::with_capacity(n * na);
        let mut actions = Vec::with_capacity(n);
        for t in &all {
            obs.extend_from_slice(&t.obs);
            next_obs.extend_from_slice(&t.next_obs);
            mask_add.extend_from_slice(&t.mask_add);
            actions.push(t.action);
        }
        let mut batch = Batch {
            n,
            obs_dim: d,
            n_actions: na,
            obs: &obs,
            next_obs: &next_obs,
            actions: &actions,
            mask_add: &mask_add,
            advantages: &[],
            returns: &[],
        };

        // Intrinsic rewards from the current ICM, normalised by the running std of the
        // discounted intrinsic return.
        let mut int_rewards = vec![0.0f32; n];
        if let (Some(icm), Some(c)) = (&self.icm, icm_cfg) {
            let errs = nn::icm_errors(icm, &batch)?;
            for (r, e) in int_rewards.iter_mut().zip(&errs) {
                *r = 0.5 * c.eta * e;
            }
            if c.normalize {
                let mut disc = Vec::with_capacity(n);
                let mut i = 0;
                for (g, rew) in groups.iter().zip(rewems.iter_mut()) {
                    for t in g {
                        *rew = *rew * f64::from(a2c.gamma) + f64::from(int_rewards[i]);
                        disc.push(*rew);
                        if t.done {
                            *rew = 0.0;
                        }
                        i += 1;
                    }
                }
                self.int_stats.push_batch(&disc);
                let std = self.int_stats.std().max(1e-8) as f32;
                for r in &mut int_rewards {
                    *r /= std;
                }
            }
        }
        let (ext_coef, int_coef) = icm_cfg.map_or((1.0, 0.0), |c| (c.ext_coef, c.int_coef));

        let mut advantages = Vec::with_capacity(n);
        let mut returns = Vec::with_capacity(n);
        let mut per_group = Vec::with_capacity(groups.len());
        let mut i = 0;
        for g in groups {
            let m = g.len();
            let r: Vec<f32> = g
                .iter()
                .zip(&int_rewards[i..i + m])
                .map(|(t, ri)| ext_coef * t.ext_reward + int_coef * ri)
                .collect();
            let v: Vec<f32> = g.iter().map(|t| t.value).collect();
            let nv: Vec<f32> = g.iter().map(|t| t.next_value).collect();
            let dn: Vec<bool> = g.iter().map(|t| t.done).collect();
            let (a, ret) = if a2c.per_second {
                gae_with(&r, &v, &nv, &dn, |k| a2c.gamma.powf(g[k].dt), a2c.gae_lambda)
            } else {
                gae(&r, &v, &nv, &dn, a2c.gamma, a2c.gae_lambda)
            };
            advantages.extend(a);
            returns.extend(ret);
            per_group.push(int_rewards[i..i + m].to_vec());
            i += m;
        }
        batch.advantages = &advantages;
        batch.returns = &returns;

        let coefs = LossCoefs {
            ent_coef: a2c.ent_coef,
            vf_coef: a2c.vf_coef,
            lambda: icm_cfg.map_or(1.0, |c| c.lambda),
            beta: icm_cfg.map_or(0.2, |c| c.beta),
        };
        let kept: Vec<Option<&RowActs>> = all.iter().map(|t| t.kept.0.as_ref()).collect();
        let out = nn::losses_kept(&self.actor, &self.critic, self.icm.as_ref(), &batch, coefs, &kept)?;
        // The joint objective λ·L_AC + L_ICM (Pathak et al.): the actor-critic gradient arrives
        // scaled by λ, and is clipped and stepped as it is.
        let mut grads = out.ac_grads;
        let grad_norm = clip_grad_norm(&mut grads, a2c.max_grad_norm);
        let ac = Group { nets: vec![&self.actor, &self.critic] };
        let mut values = ac.values()?;
        if let Some(gm) = &mut self.gm {
            gm.apply(&mut grads, &values, recent_return);
        }
        self.ac_opt.step(&mut values, &grads);
        ac.set_owned(values)?;
        if let (Some(icm), Some(opt), Some(g)) = (&self.icm, &mut self.icm_opt, out.icm_grads) {
            let group = Group { nets: vec![&icm.encoder, &icm.inverse, &icm.forward] };
            let mut v = group.values()?;
            opt.step(&mut v, &g);
            group.set_owned(v)?;
        }
        self.updates += 1;
        let stats = UpdateStats {
            transitions: n,
            policy_loss: out.policy,
            value_loss: out.value,
            entropy: out.entropy,
            inverse_loss: out.inverse,
            forward_loss: out.forward,
            int_reward_mean: if n == 0 { 0.0 } else { int_rewards.iter().sum::<f32>() / n as f32 },
            grad_norm,
            utilization: self.gm.as_ref().map_or(1.0, GmState::utilization),
            lf: self.gm.as_ref().map_or(0.0, |g| g.lf),
        };
        Ok((stats, per_group))
    }
}
