//! Training configurations: RON files beside the cells (`scenarios/train/*.ron`), parsed into
//! [`TrainConfig`] and checked with the same quality of errors as scenarios.

use serde::{Deserialize, Serialize};

use rmc_engine::scenario::{locate, syntax, text, Seg};
use rmc_engine::RewardSpec;

use crate::gm::GmConfig;
use crate::imitate::ImitateConfig;
use crate::nn::OptimizerSpec;

/// Who decides.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum AgentsMode {
    /// One agent per robot, each with its own networks (the paper's setting).
    #[default]
    Distributed,
    /// One agent for every robot; the acting robot is part of its input.
    Central,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct A2cConfig {
    pub lr: f32,
    pub optimizer: OptimizerSpec,
    /// Decisions per agent per environment between updates.
    pub n_steps: usize,
    /// Discount per decision, or per simulated second when `per_second` is set.
    pub gamma: f32,
    /// Semi-MDP discounting: a transition lasting Δt seconds is discounted by `gamma^Δt`.
    pub per_second: bool,
    pub gae_lambda: f32,
    pub ent_coef: f32,
    pub vf_coef: f32,
    pub max_grad_norm: f32,
    /// Hidden layer sizes of the actor and of the critic.
    pub hidden: Vec<usize>,
}

impl Default for A2cConfig {
    /// stable-baselines3's A2C defaults, with GAE λ 0.95 and entropy 0.01.
    fn default() -> Self {
        A2cConfig {
            lr: 7e-4,
            optimizer: OptimizerSpec::RmsProp { alpha: 0.99, eps: 1e-5 },
            n_steps: 5,
            gamma: 0.99,
            per_second: false,
            gae_lambda: 0.95,
            ent_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            hidden: vec![64, 64],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcmConfig {
    /// Size of φ(s).
    pub features: usize,
    pub hidden: usize,
    /// Forward against inverse loss.
    pub beta: f32,
    /// Policy loss against the ICM loss.
    pub lambda: f32,
    /// Intrinsic reward scale: `r_i = η/2 ‖φ̂(s') − φ(s')‖²`.
    pub eta: f32,
    pub lr: f32,
    pub optimizer: OptimizerSpec,
    /// Divide `r_i` by the running std of the discounted intrinsic return.
    pub normalize: bool,
    pub ext_coef: f32,
    pub int_coef: f32,
}

impl Default for IcmConfig {
    fn default() -> Self {
        IcmConfig {
            features: 32,
            hidden: 64,
            beta: 0.2,
            lambda: 0.1,
            eta: 0.5,
            lr: 1e-3,
            optimizer: OptimizerSpec::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 },
            normalize: true,
            ext_coef: 1.0,
            int_coef: 1.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurriculumConfig {
    /// Targets per type, in order.
    pub targets: Vec<u64>,
    /// Episodes over which the success rate is measured.
    #[serde(default = "default_window")]
    pub window: usize,
    /// Success rate that promotes to the next target.
    #[serde(default = "default_threshold")]
    pub threshold: f64,
}

fn default_window() -> usize {
    20
}
fn default_threshold() -> f64 {
    0.8
}

/// When an agent may choose `Wait`. `Always` is what a policy file without the field was
/// trained with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WaitRule {
    /// Whenever the engine allows it (the cell model's action space).
    #[default]
    Always,
    /// Only when its robot has no feasible move: the agents build non-delay schedules.
    WhenIdle,
    /// Only when no move passes the deadlock-safety check (`greedy`'s banker's test), which
    /// also masks the unsafe moves while a safe one exists: non-delay and deadlock-free.
    Safe,
}

/// A time cost in the extrinsic reward, so that agents learn to finish soon, not only to finish.
///
/// Every agent pays `cost / T` per simulated second between its decisions, `T` being a reference
/// time measured once when the run starts: `greedy`'s makespan on the cell (or, if `greedy` does
/// not finish, the cell's work content). An agent's time cost over an episode is thus about
/// `cost · makespan / T`, the same scale on cells of any length. Time beyond `cap · T` is free,
/// and an episode that ends without reaching its target is charged the whole `cost · cap`, so
/// an early deadlock never pays better than finishing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeConfig {
    /// Cost of one reference time `T`.
    pub cost: f32,
    /// Time charged at most, in multiples of `T`.
    pub cap: f32,
}

impl Default for TimeConfig {
    fn default() -> Self {
        TimeConfig { cost: 1.0, cap: 3.0 }
    }
}

/// Keeping the best policy seen: every `every` episodes the current policy is run greedily
/// (most probable action) on the final target, apart from training (its own simulations, no
/// draw from the training streams), and the best one is the run's policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeepBestConfig {
    /// Episodes between evaluations.
    pub every: u64,
    /// Evaluation seeds `1..=seeds` on a stochastic cell (a deterministic cell uses one).
    pub seeds: u64,
    /// The first evaluation seed on a stochastic cell: the seeds are then
    /// `first_seed..first_seed + seeds`, so a policy can be selected on seeds apart from the
    /// ones it is reported on.
    pub first_seed: u64,
}

impl Default for KeepBestConfig {
    fn default() -> Self {
        KeepBestConfig { every: 10, seeds: 3, first_seed: 1 }
    }
}

fn default_keep_best() -> Option<KeepBestConfig> {
    Some(KeepBestConfig::default())
}

/// A training run: the cell, the learner, the seed and the budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Train", deny_unknown_fields)]
pub struct TrainConfig {
    /// The scenario file, relative to this file.
    pub scenario: String,
    #[serde(default)]
    pub seed: u64,
    /// Episode budget.
    pub episodes: u64,
    #[serde(default = "default_envs")]
    pub n_envs: usize,
    /// Threads that step the environments (results do not depend on it).
    #[serde(default = "default_threads")]
    pub threads: usize,
    #[serde(default)]
    pub agents: AgentsMode,
    /// Extrinsic reward; absent: the scenario's.
    #[serde(default)]
    pub reward: Option<RewardSpec>,
    #[serde(default)]
    pub a2c: A2cConfig,
    #[serde(default)]
    pub icm: Option<IcmConfig>,
    #[serde(default)]
    pub gm: Option<GmConfig>,
    #[serde(default)]
    pub curriculum: Option<CurriculumConfig>,
    /// Time cost in the extrinsic reward; absent: none (the paper's sparse setting).
    #[serde(default)]
    pub time: Option<TimeConfig>,
    /// When agents may choose `Wait` (and, with `Safe`, which moves). A config that does not
    /// say gets `Safe`; the paper's experiments say `Always`.
    #[serde(default = "default_wait")]
    pub wait: WaitRule,
    /// Warm start: fit the actors to an expert's decisions first (behaviour cloning, then
    /// DAgger rounds). A config that does not say gets `imitate: ()` (the `rollout` baseline
    /// as the expert); the paper's experiments say `imitate: None`.
    #[serde(default = "default_imitate")]
    pub imitate: Option<ImitateConfig>,
    /// Keep the best policy seen (on unless `keep_best: None`).
    #[serde(default = "default_keep_best")]
    pub keep_best: Option<KeepBestConfig>,
    /// Stop early once this many consecutive episodes at the final target succeed.
    #[serde(default)]
    pub stop_after_successes: Option<u64>,
    /// Write a checkpoint every this many episodes (0: only at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
}

fn default_imitate() -> Option<ImitateConfig> {
    Some(ImitateConfig::default())
}
fn default_wait() -> WaitRule {
    WaitRule::Safe
}
fn default_envs() -> usize {
    8
}
fn default_threads() -> usize {
    1
}
fn default_checkpoint_every() -> u64 {
    100
}

/// The config's types as its messages name them (see `rmc_engine::scenario::syntax`).
const CONFIG_WORDS: &syntax::Words = &[
    ("Train", "the training config"),
    ("TrainConfig", "the training config"),
    ("A2cConfig", "`a2c`"),
    ("IcmConfig", "`icm`"),
    ("GmConfig", "`gm`"),
    ("CurriculumConfig", "`curriculum`"),
    ("ImitateConfig", "`imitate`"),
    ("Expert", "imitate expert"),
    ("IterateConfig", "`imitate.iterate`"),
    ("AgentsMode", "agents mode"),
    ("OptimizerSpec", "optimizer"),
    ("GmVariant", "gm variant"),
    ("GmDecision", "gm decision"),
    ("GmStart", "gm start"),
];

/// One problem in a config file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}{}: {message}", .pos.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: String,
    pub pos: Option<(usize, usize)>,
    pub message: String,
}

/// Every problem found in a config file, one per line (without an `error: ` prefix, which is
/// the program's to add).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}", .0.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n"))]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl TrainConfig {
    /// The built-in default run: the sRMC with ICM and gradient monitoring.
    pub fn default_srmc() -> TrainConfig {
        TrainConfig {
            scenario: "scenarios/srmc.ron".into(),
            seed: 1,
            episodes: 1000,
            n_envs: default_envs(),
            threads: 1,
            agents: AgentsMode::Distributed,
            reward: Some(RewardSpec::default()),
            a2c: A2cConfig::default(),
            icm: Some(IcmConfig::default()),
            gm: Some(GmConfig::default()),
            curriculum: None,
            time: None,
            wait: WaitRule::Always,
            imitate: None,
            keep_best: default_keep_best(),
            stop_after_successes: None,
            checkpoint_every: default_checkpoint_every(),
        }
    }

    /// Parses and checks RON text; `file` names it in errors.
    pub fn from_ron(src: &str, file: &str) -> Result<TrainConfig, ConfigErrors> {
        let opts = ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
        let cfg: TrainConfig = opts.from_str(src).map_err(|e| {
            ConfigErrors(vec![ConfigError {
                file: file.into(),
                pos: Some((e.span.start.line, e.span.start.col)),
                message: format!("syntax error: {}", syntax::describe(&e, src, CONFIG_WORDS)),
            }])
        })?;
        let errs: Vec<ConfigError> = cfg
            .problems()
            .into_iter()
            .map(|(path, message)| ConfigError {
                file: file.into(),
                pos: locate(src, &path).map(|p| (p.line, p.col)),
                message,
            })
            .collect();
        if errs.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigErrors(errs))
        }
    }

    /// Checks the config against its cell: no curriculum target may exceed a type's quantity
    /// (a stage sets every type's target to its value). `src` and `file` are the config's text
    /// and name, for positions.
    pub fn check_cell(&self, src: &str, file: &str, cell: &rmc_engine::Scenario) -> Result<(), ConfigErrors> {
        let Some(c) = &self.curriculum else { return Ok(()) };
        let Some(smallest) = cell.types().iter().min_by_key(|t| t.quantity) else { return Ok(()) };
        let errs: Vec<ConfigError> = c
            .targets
            .iter()
            .enumerate()
            .filter(|(_, &t)| t > smallest.quantity)
            .map(|(i, &t)| ConfigError {
                file: file.into(),
                pos: locate(src, &[Seg::Field("curriculum"), Seg::Field("targets"), Seg::Index(i)])
                    .map(|p| (p.line, p.col)),
                message: format!(
                    "curriculum target {t} exceeds the quantity of type {} ({}) in \"{}\"",
                    smallest.name,
                    smallest.quantity,
                    cell.name()
                ),
            })
            .collect();
        if errs.is_empty() {
            Ok(())
        } else {
            Err(ConfigErrors(errs))
        }
    }

    /// Where `field` (a top-level field, such as `scenario`) is written in `src`: line and
    /// column of its value.
    pub fn position(src: &str, field: &'static str) -> Option<(usize, usize)> {
        locate(src, &[Seg::Field(field)]).map(|p| (p.line, p.col))
    }

    /// Every out-of-range value, with its path.
    pub fn problems(&self) -> Vec<(Vec<Seg>, String)> {
        use Seg::Field as F;
        let mut out = Vec::new();
        let mut need = |ok: bool, path: Vec<Seg>, msg: String| {
            if !ok {
                out.push((path, msg));
            }
        };
        let pos = |x: f32| x.is_finite() && x > 0.0;
        let unit = |x: f32| x.is_finite() && (0.0..=1.0).contains(&x);
        need(!self.scenario.trim().is_empty(), vec![F("scenario")], "scenario must name a file".into());
        if let Some(c) = self.scenario.chars().find(|&c| text::is_unprintable(c)) {
            need(
                false,
                vec![F("scenario")],
                format!(
                    "the scenario path \"{}\" contains U+{:04X}, {}; a path must be printable text",
                    text::escaped(&self.scenario),
                    c as u32,
                    text::kind_of(c)
                ),
            );
        }
        need(self.episodes > 0, vec![F("episodes")], "episodes must be > 0".into());
        need(
            (1..=4096).contains(&self.n_envs),
            vec![F("n_envs")],
            format!("n_envs is {}; it must be in 1..=4096", self.n_envs),
        );
        need(
            (1..=256).contains(&self.threads),
            vec![F("threads")],
            format!("threads is {}; it must be in 1..=256", self.threads),
        );
        let a = &self.a2c;
        need(
            pos(a.lr),
            vec![F("a2c"), F("lr")],
            format!("a2c.lr is {}; it must be a finite number > 0", a.lr),
        );
        need(
            a.n_steps > 0 && a.n_steps <= 100_000,
            vec![F("a2c"), F("n_steps")],
            "a2c.n_steps must be in 1..=100000".into(),
        );
        need(
            unit(a.gamma),
            vec![F("a2c"), F("gamma")],
            format!("a2c.gamma is {}; it must lie in [0, 1]", a.gamma),
        );
        need(
            unit(a.gae_lambda),
            vec![F("a2c"), F("gae_lambda")],
            format!("a2c.gae_lambda is {}; it must lie in [0, 1]", a.gae_lambda),
        );
        need(
            a.ent_coef.is_finite() && a.ent_coef >= 0.0,
            vec![F("a2c"), F("ent_coef")],
            "a2c.ent_coef must be ≥ 0".into(),
        );
        need(
            a.vf_coef.is_finite() && a.vf_coef >= 0.0,
            vec![F("a2c"), F("vf_coef")],
            "a2c.vf_coef must be ≥ 0".into(),
        );
        need(
            a.max_grad_norm.is_finite() && a.max_grad_norm >= 0.0,
            vec![F("a2c"), F("max_grad_norm")],
            "a2c.max_grad_norm must be ≥ 0 (0: no clipping)".into(),
        );
        need(
            !a.hidden.is_empty() && a.hidden.iter().all(|&h| (1..=4096).contains(&h)),
            vec![F("a2c"), F("hidden")],
            "a2c.hidden must list layer sizes in 1..=4096".into(),
        );
        optimizer_problems(&a.optimizer, vec![F("a2c"), F("optimizer")], &mut need);
        if let Some(i) = &self.icm {
            need(
                (1..=4096).contains(&i.features),
                vec![F("icm"), F("features")],
                "icm.features must be in 1..=4096".into(),
            );
            need(
                (1..=4096).contains(&i.hidden),
                vec![F("icm"), F("hidden")],
                "icm.hidden must be in 1..=4096".into(),
            );
            need(
                unit(i.beta),
                vec![F("icm"), F("beta")],
                format!("icm.beta is {}; it must lie in [0, 1]", i.beta),
            );
            need(pos(i.lambda), vec![F("icm"), F("lambda")], "icm.lambda must be > 0".into());
            need(i.eta.is_finite() && i.eta >= 0.0, vec![F("icm"), F("eta")], "icm.eta must be ≥ 0".into());
            need(pos(i.lr), vec![F("icm"), F("lr")], "icm.lr must be > 0".into());
            need(
                i.ext_coef.is_finite() && i.int_coef.is_finite(),
                vec![F("icm")],
                "icm.ext_coef and icm.int_coef must be finite".into(),
            );
            optimizer_problems(&i.optimizer, vec![F("icm"), F("optimizer")], &mut need);
        }
        if let Some(g) = &self.gm {
            need(
                unit(g.beta),
                vec![F("gm"), F("beta")],
                format!("gm.beta is {}; it must lie in [0, 1]", g.beta),
            );
            need(
                unit(g.lf_min)
                    && unit(g.lf_max)
                    && g.lf_min <= g.lf_max
                    && (g.lf_min..=g.lf_max).contains(&g.lf),
                vec![F("gm"), F("lf")],
                format!("gm needs 0 <= lf_min <= lf ({}) <= lf_max <= 1", g.lf),
            );
            need(
                g.alpha.is_finite() && g.alpha >= 0.0,
                vec![F("gm"), F("alpha")],
                "gm.alpha must be ≥ 0".into(),
            );
            need(g.repeat_k > 0, vec![F("gm"), F("repeat_k")], "gm.repeat_k must be > 0".into());
        }
        if let Some(c) = &self.curriculum {
            need(
                !c.targets.is_empty(),
                vec![F("curriculum"), F("targets")],
                "curriculum.targets must not be empty".into(),
            );
            need(
                c.targets.iter().all(|&t| t > 0),
                vec![F("curriculum"), F("targets")],
                "curriculum targets must be > 0".into(),
            );
            if let Some(i) = (1..c.targets.len()).find(|&i| c.targets[i] < c.targets[i - 1]) {
                need(
                    false,
                    vec![F("curriculum"), F("targets"), Seg::Index(i)],
                    format!(
                        "curriculum target {} comes after {}; the targets must not decrease",
                        c.targets[i],
                        c.targets[i - 1]
                    ),
                );
            }
            need(c.window > 0, vec![F("curriculum"), F("window")], "curriculum.window must be > 0".into());
            need(
                c.threshold.is_finite() && c.threshold > 0.0 && c.threshold <= 1.0,
                vec![F("curriculum"), F("threshold")],
                "curriculum.threshold must lie in (0, 1]".into(),
            );
        }
        if let Some(t) = &self.time {
            need(
                t.cost.is_finite() && t.cost >= 0.0,
                vec![F("time"), F("cost")],
                format!("time.cost is {}; it must be a finite number ≥ 0", t.cost),
            );
            need(
                t.cap.is_finite() && t.cap >= 1.0,
                vec![F("time"), F("cap")],
                format!("time.cap is {}; it must be a finite number ≥ 1", t.cap),
            );
        }
        if let Some(im) = &self.imitate {
            need(
                (1..=1000).contains(&im.episodes),
                vec![F("imitate"), F("episodes")],
                format!("imitate.episodes is {}; it must be in 1..=1000", im.episodes),
            );
            need(
                im.rounds <= 100,
                vec![F("imitate"), F("rounds")],
                format!("imitate.rounds is {}; it must be at most 100", im.rounds),
            );
            need(
                im.epochs <= 100_000,
                vec![F("imitate"), F("epochs")],
                format!("imitate.epochs is {}; it must be at most 100000", im.epochs),
            );
            need(
                pos(im.lr),
                vec![F("imitate"), F("lr")],
                format!("imitate.lr is {}; it must be a finite number > 0", im.lr),
            );
            if let Some(r) = im.rollouts {
                need(
                    (1..=256).contains(&r),
                    vec![F("imitate"), F("rollouts")],
                    format!("imitate.rollouts is {r}; it must be in 1..=256"),
                );
            }
            if let Some(it) = &im.iterate {
                let at = |f: &'static str| vec![F("imitate"), F("iterate"), F(f)];
                need(
                    it.iterations <= 100,
                    at("iterations"),
                    format!("imitate.iterate.iterations is {}; it must be at most 100", it.iterations),
                );
                need(
                    (1..=10_000_000).contains(&it.budget),
                    at("budget"),
                    format!("imitate.iterate.budget is {}; it must be in 1..=10000000", it.budget),
                );
                need(
                    it.width != Some(0),
                    at("width"),
                    "imitate.iterate.width is 0; it must be at least 1".into(),
                );
                need(
                    it.fits <= 1000,
                    at("fits"),
                    format!("imitate.iterate.fits is {}; it must be at most 1000", it.fits),
                );
            }
        }
        if let Some(b) = &self.keep_best {
            need(b.every > 0, vec![F("keep_best"), F("every")], "keep_best.every must be > 0".into());
            need(
                (1..=1000).contains(&b.seeds),
                vec![F("keep_best"), F("seeds")],
                format!("keep_best.seeds is {}; it must be in 1..=1000", b.seeds),
            );
            need(
                (1..=1_000_000_000).contains(&b.first_seed),
                vec![F("keep_best"), F("first_seed")],
                format!("keep_best.first_seed is {}; it must be in 1..=1000000000", b.first_seed),
            );
        }
        out
    }
}

fn optimizer_problems(o: &OptimizerSpec, path: Vec<Seg>, need: &mut impl FnMut(bool, Vec<Seg>, String)) {
    let ok = match *o {
        OptimizerSpec::RmsProp { alpha, eps } => (0.0..1.0).contains(&alpha) && eps.is_finite() && eps > 0.0,
        OptimizerSpec::Adam { beta1, beta2, eps } => {
            (0.0..1.0).contains(&beta1) && (0.0..1.0).contains(&beta2) && eps.is_finite() && eps > 0.0
        }
    };
    need(ok, path, "optimizer needs alpha/beta in [0, 1) and eps > 0".into());
}
