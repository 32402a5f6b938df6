//! The trainer: `n_envs` environments in lock-step, one batched forward per agent per tick,
//! per-agent rollouts and updates. Its environments' glue is in `env`, the curriculum in
//! `curriculum`, checkpoints (which resume bit for bit) and policy files in `checkpoint`.
//!
//! The learner sees the engine only through the stepping API, the observation layout and the
//! action mask.

mod checkpoint;
mod curriculum;
mod env;

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::policy::SafetyCheck;
use rmc_engine::{EndReason, ObsLayout, Scenario, Sim, SimConfig, Status};

pub use checkpoint::{
    action_lists, action_mismatch, Checkpoint, MoveName, PolicyFile, RobotActions, CHECKPOINT_VERSION,
    POLICY_VERSION,
};
pub(crate) use env::{agent_of, agent_shape, sample};
pub use env::{episode_seed, observe, restrict_wait, to_action};

use crate::agent::{Agent, Kept, Transition, UpdateStats};
use crate::best::{self, Best, Evaluation};
use crate::config::TrainConfig;
use crate::imitate::Imitation;
use crate::nn::Result;
use crate::LearnError;
use curriculum::stages;
use env::{refresh, Env, EnvState};

/// One finished episode, as logged. `ext_return` is what the environment paid, plus the time
/// cost (`time` in the config) averaged over the agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub episode: u64,
    pub env: usize,
    pub stage: usize,
    /// The largest of the per-type targets (all equal under a curriculum).
    pub target: u64,
    /// Each type's target (its source quantity in the episode's stage), in the cell's order.
    #[serde(default)]
    pub targets: Vec<u64>,
    pub outcome: String,
    pub parts: Vec<u64>,
    pub makespan_s: f64,
    pub ext_return: f64,
    pub int_return: f64,
    pub combined_return: f64,
    pub decisions: u64,
}

/// One update, as logged.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UpdateRecord {
    pub update: u64,
    pub agent: usize,
    pub episodes: u64,
    pub stats: UpdateStats,
}

/// Where records go as they are made.
pub trait Recorder {
    fn episode(&mut self, rec: &EpisodeRecord) -> std::result::Result<(), LearnError>;
    fn update(&mut self, rec: &UpdateRecord) -> std::result::Result<(), LearnError>;
}

/// The agent's decision still waiting for its outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Pending {
    obs: Vec<f32>,
    mask_add: Vec<f32>,
    action: u32,
    value: f32,
    reward: f32,
    /// Simulated time of the decision, ticks.
    at: u64,
    /// The acting forward's layer outputs for `obs`.
    #[serde(skip)]
    kept: Kept,
}

impl Pending {
    /// The transition this decision makes, ending at `next_obs` at time `now` (ticks).
    fn finish(
        self,
        next_obs: Vec<f32>,
        next_value: f32,
        done: bool,
        now: u64,
        episode: (usize, u64),
    ) -> Transition {
        Transition {
            obs: self.obs,
            mask_add: self.mask_add,
            action: self.action,
            value: self.value,
            ext_reward: self.reward,
            next_obs,
            next_value,
            done,
            dt: now.saturating_sub(self.at) as f32 / 1000.0,
            episode,
            kept: self.kept,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct EpisodeLog {
    record: Option<EpisodeRecord>,
    int_return: f64,
    pending: usize,
}

/// What a run has done beyond its networks and environments: the state that a checkpoint
/// saves as it is (its fields inline in the checkpoint's JSON) and a resume takes back whole.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunState {
    buffers: Vec<Vec<Vec<Transition>>>,
    rewems: Vec<Vec<f64>>,
    #[serde(with = "pairs")]
    logs: BTreeMap<(usize, u64), EpisodeLog>,
    ready: BTreeMap<u64, EpisodeRecord>,
    stage: usize,
    recent: VecDeque<bool>,
    returns: VecDeque<f64>,
    episodes_ended: u64,
    next_emit: u64,
    updates: u64,
    ticks: u64,
    first_success: Option<u64>,
    streak: u64,
    /// The best policy of the periodic evaluations, the latest evaluation, the evaluation of
    /// the networks at the end of the run, and when the next periodic one is due.
    #[serde(default)]
    best: Option<Best>,
    #[serde(default)]
    last_eval: Option<Evaluation>,
    #[serde(default)]
    end_eval: Option<Evaluation>,
    #[serde(default)]
    next_eval: u64,
    /// What the warm start by imitation did, if there was one.
    #[serde(default)]
    imitation: Option<Imitation>,
}

/// A map saved as a list of `(key, value)` pairs (JSON keys must be strings).
mod pairs {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<K: Serialize, V: Serialize, S: Serializer>(
        m: &BTreeMap<K, V>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.collect_seq(m)
    }

    pub fn deserialize<'de, K, V, D>(d: D) -> Result<BTreeMap<K, V>, D::Error>
    where
        K: Deserialize<'de> + Ord,
        V: Deserialize<'de>,
        D: Deserializer<'de>,
    {
        Ok(Vec::<(K, V)>::deserialize(d)?.into_iter().collect())
    }
}

/// The time cost of `TimeConfig`, resolved for a run.
#[derive(Clone, Debug)]
struct TimeCost {
    cost: f64,
    cap: f64,
    /// The discount per second, when discounting is per second.
    gamma: Option<f64>,
    /// Reference time of each stage, seconds.
    refs: Vec<f64>,
}

impl TimeCost {
    /// The time cost (a negative reward) of an agent's transition from `at` to `now` (ticks)
    /// in `stage`: `cost / T` per second up to `cap · T`. With per-second discounting the
    /// cost paid `s` seconds into the transition is worth `gamma^s`: `∫₀^Δt gamma^s ds`.
    fn transition(&self, stage: usize, at: u64, now: u64) -> f32 {
        let Some(&t_ref) = self.refs.get(stage) else { return 0.0 };
        let cap = self.cap * t_ref;
        let dt = (now as f64 / 1000.0).min(cap) - (at as f64 / 1000.0).min(cap);
        let charged = match self.gamma {
            Some(g) if g > 0.0 && g < 1.0 => (1.0 - g.powf(dt)) / -g.ln(),
            _ => dt,
        };
        -(self.cost * charged / t_ref) as f32
    }

    /// What an episode that ends at `now` without its target costs on top: the rest of the
    /// time up to the cap, as if it had run on until then, so that no unfinished episode pays
    /// better than a finished one. Paid at the end of the transition that started at `at`;
    /// with per-second discounting, the rest is discounted as the time cost it stands for.
    fn unfinished(&self, stage: usize, at: u64, now: u64) -> f32 {
        let Some(&t_ref) = self.refs.get(stage) else { return 0.0 };
        let rest_s = (self.cap * t_ref - now as f64 / 1000.0).max(0.0);
        let charged = match self.gamma {
            Some(g) if g > 0.0 && g < 1.0 => {
                g.powf(now.saturating_sub(at) as f64 / 1000.0) * (1.0 - g.powf(rest_s)) / -g.ln()
            }
            _ => rest_s,
        };
        -(self.cost * charged / t_ref) as f32
    }
}

/// The trainer.
pub struct Trainer {
    pub cfg: TrainConfig,
    stages: Vec<Arc<Scenario>>,
    layout: ObsLayout,
    agents: Vec<Agent>,
    envs: Vec<Env>,
    run: RunState,
    /// The time cost, with the reference time of each stage.
    time: Option<TimeCost>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("episodes_ended", &self.run.episodes_ended)
            .field("stage", &self.run.stage)
            .finish()
    }
}

/// The results of scoped worker threads, chunk after chunk in the order they were spawned. A
/// worker that panicked panics the caller with the same payload: its chunk is never dropped,
/// which would shift every later result onto the wrong environment.
fn join_in_order<T>(handles: Vec<std::thread::ScopedJoinHandle<'_, Vec<T>>>) -> Vec<T> {
    handles
        .into_iter()
        .flat_map(|h| h.join().unwrap_or_else(|payload| std::panic::resume_unwind(payload)))
        .collect()
}

impl Trainer {
    /// A new run. `scenario` is the cell (its target is the final stage unless a curriculum
    /// gives one).
    pub fn new(cfg: TrainConfig, scenario: Arc<Scenario>) -> Result<Trainer> {
        let problems = cfg.problems();
        if let Some((_, msg)) = problems.first() {
            return Err(LearnError::Config(msg.clone()));
        }
        let stages = stages(&cfg, scenario);
        let layout = ObsLayout::new(&stages[0]);
        let eval_seeds = cfg.keep_best.as_ref().map_or(1, |b| b.seeds);
        let time = cfg.time.as_ref().map(|tc| TimeCost {
            cost: f64::from(tc.cost),
            cap: f64::from(tc.cap),
            gamma: cfg.a2c.per_second.then_some(f64::from(cfg.a2c.gamma)),
            refs: stages.iter().map(|s| best::reference_seconds(s, eval_seeds)).collect(),
        });
        let next_eval = cfg.keep_best.as_ref().map_or(u64::MAX, |b| b.every);
        let (obs_dim, actions) = agent_shape(&stages[0], &layout, cfg.agents);
        let mut init = rmc_engine::rng::stream(cfg.seed, "learner/init");
        let mut agents = actions
            .iter()
            .map(|&n| Agent::new(obs_dim, n, &cfg.a2c, cfg.icm.as_ref(), cfg.gm.as_ref(), &mut init))
            .collect::<Result<Vec<_>>>()?;
        let imitation = match &cfg.imitate {
            Some(im) => {
                let sc = &stages[stages.len() - 1];
                Some(crate::imitate::imitate(
                    &mut agents,
                    sc,
                    cfg.agents,
                    cfg.wait,
                    im,
                    cfg.seed,
                    eval_seeds,
                )?)
            }
            None => None,
        };
        let n_agents = agents.len();
        let envs = (0..cfg.n_envs)
            .map(|i| EnvState {
                stage: 0,
                episode: 0,
                seed: episode_seed(cfg.seed, i, 0),
                actions: Vec::new(),
                pending: vec![None; n_agents],
                rng: rmc_engine::rng::stream(cfg.seed, &format!("learner/env{i}")),
                ext_return: 0.0,
            })
            .collect();
        let mut t = Trainer {
            run: RunState {
                buffers: vec![vec![Vec::new(); cfg.n_envs]; n_agents],
                rewems: vec![vec![0.0; cfg.n_envs]; n_agents],
                logs: BTreeMap::new(),
                ready: BTreeMap::new(),
                stage: 0,
                recent: VecDeque::new(),
                returns: VecDeque::new(),
                episodes_ended: 0,
                next_emit: 0,
                updates: 0,
                ticks: 0,
                first_success: None,
                streak: 0,
                best: None,
                last_eval: None,
                end_eval: None,
                next_eval,
                imitation,
            },
            cfg,
            stages,
            layout,
            agents,
            envs: Vec::new(),
            time,
        };
        t.envs = t.build_envs(envs)?;
        if t.cfg.imitate.is_some() {
            // The imitated policy is the first candidate for the best.
            t.evaluate(true)?;
        }
        Ok(t)
    }

    /// The evaluation of the run's policy ([`Trainer::policy`]), if it was evaluated.
    pub fn best_eval(&self) -> Option<&Evaluation> {
        if self.best_is_kept() {
            self.run.best.as_ref().map(|b| &b.eval)
        } else {
            self.run.end_eval.as_ref()
        }
    }

    /// What the warm start by imitation did (expert, rounds, losses), if there was one.
    pub fn imitation(&self) -> Option<&Imitation> {
        self.run.imitation.as_ref()
    }

    /// The latest evaluation of the current policy, if any.
    pub fn last_eval(&self) -> Option<&Evaluation> {
        self.run.last_eval.as_ref()
    }

    /// Reference time of the final target, seconds, when a time cost is configured.
    pub fn reference_seconds(&self) -> Option<f64> {
        self.time.as_ref().and_then(|t| t.refs.last().copied())
    }

    /// Evaluates the current policy greedily on the final target; a periodic evaluation keeps
    /// it if it is the best so far, the one at the end only notes it. Uses its own
    /// simulations: no training stream is drawn from.
    fn evaluate(&mut self, periodic: bool) -> Result<()> {
        let Some(kb) = &self.cfg.keep_best else { return Ok(()) };
        let (first, seeds) = (kb.first_seed, kb.seeds);
        let file = self.last_policy()?;
        let sc = Arc::clone(&self.stages[self.stages.len() - 1]);
        let e = best::evaluate_from(&file, &sc, first, seeds, self.run.episodes_ended)?;
        if !periodic {
            self.run.end_eval = Some(e.clone());
        } else if self.run.best.as_ref().is_none_or(|b| e.better_than(&b.eval)) {
            self.run.best = Some(Best { eval: e.clone(), agents: file.agents });
        }
        self.run.last_eval = Some(e);
        Ok(())
    }

    pub fn episodes_ended(&self) -> u64 {
        self.run.episodes_ended
    }

    pub fn updates(&self) -> u64 {
        self.run.updates
    }

    /// The first episode (0-based) that reached the final target, if any.
    pub fn first_success(&self) -> Option<u64> {
        self.run.first_success
    }

    /// Whether the run is over: budget spent, or the stop rule met.
    pub fn finished(&self) -> bool {
        self.run.episodes_ended >= self.cfg.episodes
            || self.cfg.stop_after_successes.is_some_and(|n| n > 0 && self.run.streak >= n)
    }

    /// One lock-step tick: every environment takes one decision.
    pub fn tick(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        // The networks change in this tick: an evaluation of the run's end no longer holds.
        self.run.end_eval = None;
        let mode = self.cfg.agents;
        let n_agents = self.agents.len();
        let time = &self.time;
        // Which agent each environment waits on, fixed at the start of the tick.
        let waiting: Vec<Option<usize>> =
            self.envs.iter().map(|e| e.dp.map(|dp| agent_of(mode, dp.robot))).collect();
        let mut chosen: Vec<Option<u32>> = vec![None; self.envs.len()];
        for a in 0..self.agents.len() {
            let idx: Vec<usize> = (0..self.envs.len()).filter(|&i| waiting[i] == Some(a)).collect();
            if idx.is_empty() {
                continue;
            }
            let na = self.agents[a].n_actions;
            let mut obs = Vec::with_capacity(idx.len() * self.agents[a].obs_dim);
            let mut masks = Vec::with_capacity(idx.len() * na);
            for &i in &idx {
                obs.extend_from_slice(&self.envs[i].obs);
                masks.extend_from_slice(&self.envs[i].mask_add);
            }
            let (logp, values, kept) = self.agents[a].act_kept(&obs, &masks, idx.len())?;
            for ((k, &i), kept) in idx.iter().enumerate().zip(kept) {
                let env = &mut self.envs[i];
                let row = &logp[k * na..(k + 1) * na];
                let action = sample(row, &mut env.st.rng);
                // The previous decision of this agent in this env ends here.
                if let Some(p) = env.st.pending[a].take() {
                    let cost =
                        time.as_ref().map_or(0.0, |tc| tc.transition(env.st.stage, p.at, env.sim.now()));
                    env.st.ext_return += f64::from(cost) / n_agents as f64;
                    let mut t =
                        p.finish(env.obs.clone(), values[k], false, env.sim.now(), (i, env.st.episode));
                    t.ext_reward += cost;
                    self.run.logs.entry((i, env.st.episode)).or_default().pending += 1;
                    self.run.buffers[a][i].push(t);
                }
                env.st.pending[a] = Some(Pending {
                    obs: env.obs.clone(),
                    mask_add: env.mask_add.clone(),
                    action,
                    value: values[k],
                    reward: 0.0,
                    at: env.sim.now(),
                    kept: Kept(Some(kept)),
                });
                chosen[i] = Some(action);
            }
        }
        // Step the environments (optionally on several threads; each env is independent).
        let agents_n: Vec<usize> = self.agents.iter().map(|a| a.n_actions).collect();
        let threads = self.cfg.threads.clamp(1, self.envs.len().max(1));
        let step_env =
            |env: &mut Env, action: Option<u32>| -> std::result::Result<Option<(f32, Status)>, LearnError> {
                let (Some(a), Some(dp)) = (action, env.dp) else { return Ok(None) };
                let n = agents_n[agent_of(mode, dp.robot)];
                let st = env.sim.step(to_action(a, n))?;
                env.st.actions.push(a);
                Ok(Some((st.reward as f32, st.status)))
            };
        let results: Vec<std::result::Result<Option<(f32, Status)>, LearnError>> = if threads <= 1 {
            self.envs.iter_mut().zip(&chosen).map(|(e, &a)| step_env(e, a)).collect()
        } else {
            let chunk = self.envs.len().div_ceil(threads);
            std::thread::scope(|s| {
                let handles: Vec<_> = self
                    .envs
                    .chunks_mut(chunk)
                    .zip(chosen.chunks(chunk))
                    .map(|(es, cs)| {
                        let step_env = &step_env;
                        s.spawn(move || {
                            es.iter_mut().zip(cs).map(|(e, &a)| step_env(e, a)).collect::<Vec<_>>()
                        })
                    })
                    .collect();
                join_in_order(handles)
            })
        };
        for (i, r) in results.into_iter().enumerate() {
            let Some((reward, status)) = r? else { continue };
            let env = &mut self.envs[i];
            env.st.ext_return += f64::from(reward);
            for p in env.st.pending.iter_mut().flatten() {
                p.reward += reward;
            }
            match status {
                Status::Decide(_) => refresh(&mut self.envs[i], &self.layout, mode, self.cfg.wait, &agents_n),
                Status::Done(reason) => self.end_episode(i, reason)?,
            }
        }
        self.run.ticks += 1;
        // Updates: an agent learns once it holds n_steps transitions per environment.
        for a in 0..self.agents.len() {
            let n: usize = self.run.buffers[a].iter().map(Vec::len).sum();
            if n >= self.cfg.a2c.n_steps * self.cfg.n_envs {
                self.update(a, rec)?;
            }
        }
        if let Some(kb) = &self.cfg.keep_best {
            let every = kb.every;
            if self.run.episodes_ended >= self.run.next_eval {
                self.evaluate(true)?;
                while self.run.next_eval <= self.run.episodes_ended {
                    self.run.next_eval = self.run.next_eval.saturating_add(every);
                }
            } else if self.finished() {
                self.evaluate(false)?;
            }
        }
        self.emit(rec)
    }

    fn end_episode(&mut self, i: usize, reason: EndReason) -> Result<()> {
        let mode = self.cfg.agents;
        let n_agents = self.agents.len();
        let env = &mut self.envs[i];
        // Terminal observation (no decision pending: mask all but nothing matters).
        let mut final_obs = Vec::new();
        let mut scratch = Vec::new();
        observe(&env.sim, &self.layout, mode, 1, &mut final_obs, &mut scratch);
        let key = (i, env.st.episode);
        let unfinished = reason != EndReason::TargetReached;
        for a in 0..n_agents {
            if let Some(p) = env.st.pending[a].take() {
                let (stage, at, now) = (env.st.stage, p.at, env.sim.now());
                let cost = self.time.as_ref().map_or(0.0, |tc| {
                    tc.transition(stage, at, now)
                        + if unfinished { tc.unfinished(stage, at, now) } else { 0.0 }
                });
                env.st.ext_return += f64::from(cost) / n_agents as f64;
                let mut t = p.finish(final_obs.clone(), 0.0, true, now, key);
                t.ext_reward += cost;
                self.run.logs.entry(key).or_default().pending += 1;
                self.run.buffers[a][i].push(t);
            }
        }
        let m = env.sim.metrics();
        let sc = env.sim.scenario();
        let targets: Vec<u64> = sc.types().iter().map(|t| t.quantity).collect();
        let target = targets.iter().copied().max().unwrap_or(0);
        let final_stage = self.stages.len() - 1;
        let success = reason == EndReason::TargetReached;
        let rec = EpisodeRecord {
            episode: self.run.episodes_ended,
            env: i,
            stage: env.st.stage,
            target,
            targets,
            outcome: reason.to_string(),
            parts: m.types.iter().map(|t| t.parts_out).collect(),
            makespan_s: m.makespan as f64 / 1000.0,
            ext_return: env.st.ext_return,
            int_return: 0.0,
            combined_return: 0.0,
            decisions: m.decisions,
        };
        if env.st.stage == final_stage && success {
            self.run.first_success.get_or_insert(self.run.episodes_ended);
            self.run.streak += 1;
        } else if env.st.stage == final_stage {
            self.run.streak = 0;
        }
        self.run.logs.entry(key).or_default().record = Some(rec);
        self.run.episodes_ended += 1;

        // Curriculum: promote on the success rate of the current stage's episodes.
        self.run.promote(self.cfg.curriculum.as_ref(), env.st.stage, success, final_stage);

        // Next episode of this environment.
        let next_ep = env.st.episode + 1;
        let st = EnvState {
            stage: self.run.stage,
            episode: next_ep,
            seed: episode_seed(self.cfg.seed, i, next_ep),
            actions: Vec::new(),
            pending: vec![None; n_agents],
            rng: env.st.rng.clone(),
            ext_return: 0.0,
        };
        let sc = Arc::clone(&self.stages[self.run.stage]);
        let mut sim = Sim::new(sc, SimConfig { trace: false, reward: self.cfg.reward.clone() });
        sim.reset(st.seed);
        let mut e =
            Env { sim, check: SafetyCheck::default(), st, dp: None, obs: Vec::new(), mask_add: Vec::new() };
        self.refresh(&mut e);
        if e.dp.is_none() {
            return Err(LearnError::NoDecision);
        }
        self.envs[i] = e;
        Ok(())
    }

    fn update(&mut self, a: usize, rec: &mut dyn Recorder) -> Result<()> {
        let groups: Vec<Vec<Transition>> = self.run.buffers[a].iter_mut().map(std::mem::take).collect();
        let recent = if self.run.returns.is_empty() {
            None
        } else {
            Some(self.run.returns.iter().sum::<f64>() / self.run.returns.len() as f64)
        };
        let (stats, int_rewards) = self.agents[a].update(
            &groups,
            &mut self.run.rewems[a],
            &self.cfg.a2c,
            self.cfg.icm.as_ref(),
            recent,
        )?;
        for (g, ri) in groups.iter().zip(&int_rewards) {
            for (t, r) in g.iter().zip(ri) {
                if let Some(log) = self.run.logs.get_mut(&t.episode) {
                    log.int_return += f64::from(*r);
                    log.pending = log.pending.saturating_sub(1);
                }
            }
        }
        self.run.updates += 1;
        rec.update(&UpdateRecord {
            update: self.run.updates - 1,
            agent: a,
            episodes: self.run.episodes_ended,
            stats,
        })?;
        // Episodes whose every transition is scored are final.
        let done: Vec<(usize, u64)> = self
            .run
            .logs
            .iter()
            .filter(|(_, l)| l.pending == 0 && l.record.is_some())
            .map(|(k, _)| *k)
            .collect();
        for k in done {
            if let Some(log) = self.run.logs.remove(&k) {
                if let Some(r) = self.complete(log) {
                    self.run.returns.push_back(r.combined_return);
                    while self.run.returns.len() > 20 {
                        self.run.returns.pop_front();
                    }
                    self.run.ready.insert(r.episode, r);
                }
            }
        }
        Ok(())
    }

    /// An ended episode's record with its intrinsic and combined returns filled in.
    fn complete(&self, log: EpisodeLog) -> Option<EpisodeRecord> {
        let (ext_coef, int_coef) =
            self.cfg.icm.as_ref().map_or((1.0, 0.0), |c| (f64::from(c.ext_coef), f64::from(c.int_coef)));
        let mut r = log.record?;
        r.int_return = log.int_return;
        r.combined_return = ext_coef * r.ext_return + int_coef * r.int_return;
        Some(r)
    }

    /// Writes finished episodes in episode order.
    fn emit(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        while let Some(r) = self.run.ready.remove(&self.run.next_emit) {
            rec.episode(&r)?;
            self.run.next_emit += 1;
        }
        Ok(())
    }

    /// At the end of a run: logs every ended episode still waiting for its last intrinsic
    /// rewards (those transitions were never scored), in order.
    pub fn flush(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        for (_, log) in std::mem::take(&mut self.run.logs) {
            if let Some(r) = self.complete(log) {
                self.run.ready.insert(r.episode, r);
            }
        }
        while let Some((&k, _)) = self.run.ready.iter().next() {
            if let Some(r) = self.run.ready.remove(&k) {
                rec.episode(&r)?;
                self.run.next_emit = k + 1;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_worker_panics_the_tick_instead_of_losing_its_chunk() {
        let run = |fail: bool| {
            std::panic::catch_unwind(|| {
                std::thread::scope(|s| {
                    let handles: Vec<_> = (0..3)
                        .map(|k| {
                            s.spawn(move || {
                                assert!(!(fail && k == 1), "worker {k} failed");
                                vec![k * 10, k * 10 + 1]
                            })
                        })
                        .collect();
                    join_in_order(handles)
                })
            })
        };
        assert_eq!(run(false).unwrap(), [0, 1, 10, 11, 20, 21]);
        let payload = run(true).unwrap_err();
        let msg = payload.downcast_ref::<String>().cloned().unwrap_or_default();
        assert_eq!(msg, "worker 1 failed");
    }

    fn cost(gamma: Option<f64>) -> TimeCost {
        TimeCost { cost: 1.0, cap: 3.0, gamma, refs: vec![100.0] }
    }

    /// What one agent deciding every `step` ticks pays over an episode ending at `end`: its
    /// return from the start, discounted per second when the cost is.
    fn episode(tc: &TimeCost, step: u64, end: u64, finished: bool) -> f64 {
        let mut total = 0.0;
        let mut at = 0;
        while at < end {
            let now = (at + step).min(end);
            let mut r = f64::from(tc.transition(0, at, now));
            if now == end && !finished {
                r += f64::from(tc.unfinished(0, at, now));
            }
            total += r * tc.gamma.map_or(1.0, |g| g.powf(at as f64 / 1000.0));
            at = now;
        }
        total
    }

    #[test]
    fn time_costs_scale_with_the_reference_and_stop_at_the_cap() {
        let tc = cost(None);
        // 50 s against a reference of 100 s: half a cost, however the decisions fall.
        assert!((episode(&tc, 1_000, 50_000, true) + 0.5).abs() < 1e-4);
        assert!((episode(&tc, 7_300, 50_000, true) + 0.5).abs() < 1e-4);
        // Time beyond 3 reference times is free.
        assert!((episode(&tc, 10_000, 900_000, true) + 3.0).abs() < 1e-4);
    }

    #[test]
    fn an_unfinished_episode_never_pays_better_than_a_finished_one() {
        for tc in [cost(None), cost(Some(0.999))] {
            let worst_finish = episode(&tc, 5_000, 2_000_000, true);
            for end in [1_000, 20_000, 299_000, 300_000, 2_000_000] {
                let stuck = episode(&tc, 5_000, end, false);
                assert!(stuck <= worst_finish + 1e-4, "stuck at {end}: {stuck} > {worst_finish}");
                assert!(stuck < episode(&tc, 5_000, end, true) + 1e-6);
            }
        }
        // Undiscounted, every unfinished episode pays the whole cap.
        assert!((episode(&cost(None), 5_000, 20_000, false) + 3.0).abs() < 1e-4);
    }
}
