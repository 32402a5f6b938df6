//! One environment as Python sees it: a `Sim`, its observation layout, the flat action
//! encoding (`0..n-1` the robot's moves, `n_actions - 1` = wait) and seeding across resets.
//!
//! The Gymnasium env, the vector env and PettingZoo all go through this, so they share one
//! meaning of an action, a mask, an observation and a reset without a seed.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use rmc_engine::{Action, EndReason, ObsLayout, RewardSpec, Scenario, Sim, SimConfig};

/// Distinct per episode of any `Core`, so a policy knows when to call `Controller::begin`.
static EPISODES: AtomicU64 = AtomicU64::new(1);

/// splitmix64 of the reset seed and the episode counter; `k = 0` is the seed itself.
pub fn episode_seed(base: u64, k: u64) -> u64 {
    if k == 0 {
        return base;
    }
    let mut z = base ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The reward a Python user names at `make`.
pub fn reward_named(name: &str) -> Option<RewardSpec> {
    match name {
        "sparse" => Some(RewardSpec::default()),
        "shaped" => Some(RewardSpec::shaped()),
        // Minus the elapsed simulated time in seconds: the return is minus the makespan.
        "time" => Some(RewardSpec { on_target: 0.0, per_second: -1.0, ..RewardSpec::none() }),
        "none" => Some(RewardSpec::none()),
        _ => None,
    }
}

#[derive(Debug)]
pub struct Core {
    pub sim: Sim,
    pub layout: ObsLayout,
    /// The largest action list plus one for wait: the flat action space's size.
    pub n_actions: usize,
    /// Seed of the last seeded reset and resets since, for resets without a seed.
    pub base: u64,
    pub k: u64,
    /// Unique id of the current episode (0 before the first reset).
    pub episode: u64,
    /// Whether the `Sim` records its trace.
    pub trace: bool,
}

impl Core {
    pub fn new(sc: Arc<Scenario>, trace: bool, reward: Option<RewardSpec>) -> Core {
        let layout = ObsLayout::new(&sc);
        let n_actions = sc.max_actions() + 1;
        Core {
            sim: Sim::new(sc, SimConfig { trace, reward }),
            layout,
            n_actions,
            base: 0,
            k: 0,
            episode: 0,
            trace,
        }
    }

    pub fn scenario(&self) -> &Arc<Scenario> {
        self.sim.scenario()
    }

    /// A seeded reset (`Some`) restarts the seed sequence; `None` takes its next seed.
    pub fn reset(&mut self, seed: Option<u64>) -> f64 {
        match seed {
            Some(s) => (self.base, self.k) = (s, 0),
            None => self.k += 1,
        }
        self.episode = EPISODES.fetch_add(1, Ordering::Relaxed);
        self.sim.reset(episode_seed(self.base, self.k)).reward
    }

    pub fn robot(&self) -> Option<usize> {
        self.sim.decision().map(|dp| dp.robot.index())
    }

    pub fn robot_name(&self, r: usize) -> &str {
        &self.scenario().robots()[r].name
    }

    /// The engine action for flat action `a`, or why it is refused now; checks everything
    /// `Sim::step` would, so a refused action leaves the env as it was.
    pub fn check(&self, a: i64) -> Result<Action, String> {
        let Some(dp) = self.sim.decision() else {
            return Err(if self.sim.outcome().is_some() {
                "the episode is over: call reset".to_owned()
            } else {
                "no decision is pending: call reset first".to_owned()
            });
        };
        let name = self.robot_name(dp.robot.index());
        let n = self.n_actions as i64;
        if !(0..n).contains(&a) {
            return Err(format!("action {a} of robot {name} is out of range 0..{n}"));
        }
        if a == n - 1 {
            if !dp.wait_allowed {
                return Err(format!("action {a} (wait) of robot {name} is masked: nothing is pending"));
            }
            return Ok(Action::Wait);
        }
        let i = a as usize;
        let own = self.scenario().robots()[dp.robot.index()].actions.len();
        if i >= own {
            return Err(format!("action {a} of robot {name} is masked: the robot has {own} moves"));
        }
        if !self.sim.mask()[i] {
            return Err(format!("action {a} of robot {name} is masked: not feasible now"));
        }
        Ok(Action::Move(i))
    }

    /// Applies a checked action; the reward paid until the next decision point.
    pub fn apply(&mut self, a: Action) -> Result<f64, String> {
        self.sim.step(a).map(|s| s.reward).map_err(|e| e.to_string())
    }

    pub fn done(&self) -> Option<EndReason> {
        match self.sim.decision() {
            Some(_) => None,
            None => self.sim.outcome(),
        }
    }

    /// The observation: the layout's features, then (when `one_hot`) the deciding robot's
    /// one-hot over the robots. `out.len()` is the layout's length plus the robots if `one_hot`.
    pub fn write_obs(&self, out: &mut [f32], one_hot: bool) {
        let n = self.layout.len();
        self.layout.write(&self.sim, &mut out[..n]);
        if one_hot {
            let hot = &mut out[n..];
            hot.fill(0.0);
            if let Some(r) = self.robot() {
                hot[r] = 1.0;
            }
        }
    }

    /// The flat mask (`n_actions` long, wait last) of the deciding robot; all false when no
    /// decision is pending.
    pub fn write_mask<T: Copy>(&self, out: &mut [T], yes: T, no: T) {
        out.fill(no);
        if let Some(dp) = self.sim.decision() {
            for (o, &f) in out.iter_mut().zip(self.sim.mask()) {
                if f {
                    *o = yes;
                }
            }
            if dp.wait_allowed {
                out[self.n_actions - 1] = yes;
            }
        }
    }

    pub fn obs_len(&self, one_hot: bool) -> usize {
        self.layout.len() + if one_hot { self.scenario().robots().len() } else { 0 }
    }
}
