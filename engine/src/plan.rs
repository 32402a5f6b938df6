//! Plans (CELL-MODEL.md §10): a schedule as the engine replays it, its JSON form, the
//! controller that follows one, and the plan of a recorded run.
//!
//! A plan gives, per robot, the instants at which it decides and the move it takes; the robot
//! waits in between. With [`Timing::Exact`] every move must be taken at its instant: at a
//! decision point of robot `r` at `now` whose next planned move is at `t`, `now < t` waits,
//! `now == t` takes the move, and `now > t` is an error (the robot was not asked at `t`).
//! With [`Timing::Earliest`] (a solver's raw schedule, whose instants need not fall on engine
//! events) the moves keep their global order `(t, robot index)`: a robot takes its next move at
//! its first decision point where the move is feasible and every earlier move of the plan that
//! shares a station with it has been started. Replaying an `earliest` plan and recording the run
//! gives the equivalent `exact` plan.

use serde::{Deserialize, Serialize};

use crate::cell::{Move, RobotId, StationId};
use crate::policy::Controller;
use crate::scenario::Scenario;
use crate::sim::{Action, DecisionPoint, Sim};
use crate::time::Tick;
use crate::trace::{TraceEvent, TraceKind};

/// The value of a plan file's `format` field.
pub const PLAN_FORMAT: &str = "rmc-plan";
/// The plan format version this engine reads and writes.
pub const PLAN_VERSION: u32 = 1;

/// How a plan's instants are followed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Timing {
    /// Every move at its instant, exactly.
    Exact,
    /// Every move as early as it is feasible, in the plan's order.
    Earliest,
}

/// A plan file as written (JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    pub format: String,
    pub version: u32,
    pub scenario: String,
    pub seed: u64,
    pub timing: Timing,
    /// The engine-replayed makespan; `None` until replayed.
    #[serde(default)]
    pub makespan: Option<Tick>,
    /// A proven lower bound on the makespan, if known.
    #[serde(default)]
    pub lower_bound: Option<Tick>,
    /// What made the plan (`"cp-sat 600 s"`, `"greedy seed 1"`).
    #[serde(default)]
    pub source: Option<String>,
    pub robots: Vec<RobotPlanSpec>,
}

/// One robot's planned moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotPlanSpec {
    pub robot: String,
    pub moves: Vec<MoveSpec>,
}

/// A planned move: the decision instant and the move by its link and type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveSpec {
    pub t: Tick,
    pub link: [String; 2],
    #[serde(rename = "type")]
    pub ty: String,
}

/// A plan file the engine refused: the file, where in it, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}{at}: {msg}")]
pub struct PlanError {
    pub file: String,
    /// `:line:col` for a syntax error, ` robots[1].moves[3]` for a name or an order.
    pub at: String,
    pub msg: String,
}

/// A planned move, resolved against the scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannedMove {
    pub t: Tick,
    /// Index into the robot's action list.
    pub action: usize,
}

/// A plan resolved against a scenario: per robot (in robot index order) its moves in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub seed: u64,
    pub timing: Timing,
    pub makespan: Option<Tick>,
    pub lower_bound: Option<Tick>,
    pub source: Option<String>,
    pub robots: Vec<Vec<PlannedMove>>,
}

impl Plan {
    /// Parses and resolves a plan file against `sc`; errors name `file`.
    pub fn from_json(text: &str, file: &str, sc: &Scenario) -> Result<Plan, PlanError> {
        let err = |at: String, msg: String| PlanError { file: file.to_owned(), at, msg };
        let spec: PlanSpec = serde_json::from_str(text).map_err(|e| {
            let msg = e.to_string();
            // serde_json appends " at line L column C"; the position goes in front instead.
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_owned();
            err(format!(":{}:{}", e.line(), e.column()), msg)
        })?;
        Plan::from_spec(&spec, file, sc)
    }

    /// Resolves a parsed plan against `sc`.
    pub fn from_spec(spec: &PlanSpec, file: &str, sc: &Scenario) -> Result<Plan, PlanError> {
        let err = |at: String, msg: String| PlanError { file: file.to_owned(), at, msg };
        if spec.format != PLAN_FORMAT {
            return Err(err(String::new(), format!("format is \"{}\", not \"{PLAN_FORMAT}\"", spec.format)));
        }
        if spec.version != PLAN_VERSION {
            return Err(err(
                String::new(),
                format!("plan version {} is not supported (this is version {PLAN_VERSION})", spec.version),
            ));
        }
        if spec.scenario != sc.name {
            return Err(err(
                String::new(),
                format!("the plan is for scenario \"{}\", not \"{}\"", spec.scenario, sc.name),
            ));
        }
        let mut robots: Vec<Option<Vec<PlannedMove>>> = vec![None; sc.robots.len()];
        let names: Vec<&str> = sc.robots.iter().map(|r| r.name.as_str()).collect();
        for (i, rp) in spec.robots.iter().enumerate() {
            let at = format!(" robots[{i}]");
            let Some(r) = names.iter().position(|n| *n == rp.robot) else {
                return Err(err(
                    at,
                    format!("unknown robot \"{}\"; robots are: {}", rp.robot, names.join(", ")),
                ));
            };
            if robots[r].is_some() {
                return Err(err(at, format!("robot \"{}\" is listed twice", rp.robot)));
            }
            let mut moves = Vec::with_capacity(rp.moves.len());
            for (j, m) in rp.moves.iter().enumerate() {
                let at = format!(" robots[{i}].moves[{j}]");
                let action = resolve_move(sc, RobotId(r as u32), m).map_err(|msg| err(at.clone(), msg))?;
                if let Some(prev) = moves.last().map(|p: &PlannedMove| p.t) {
                    if m.t < prev {
                        return Err(err(at, format!("instants out of order: {} after {prev}", m.t)));
                    }
                }
                moves.push(PlannedMove { t: m.t, action });
            }
            robots[r] = Some(moves);
        }
        Ok(Plan {
            seed: spec.seed,
            timing: spec.timing,
            makespan: spec.makespan,
            lower_bound: spec.lower_bound,
            source: spec.source.clone(),
            robots: robots.into_iter().map(Option::unwrap_or_default).collect(),
        })
    }

    /// The `exact` plan of a recorded run: its `decide` records that took a move.
    pub fn from_trace(sc: &Scenario, seed: u64, trace: &[TraceEvent]) -> Plan {
        let mut robots = vec![Vec::new(); sc.robots.len()];
        let mut makespan = None;
        for e in trace {
            match e.kind {
                TraceKind::Decide { robot, action: Some(mv) } => {
                    let actions = &sc.robot(robot).actions;
                    // A recorded move is always one of the robot's actions.
                    if let Some(action) = actions.iter().position(|a| *a == mv) {
                        robots[robot.index()].push(PlannedMove { t: e.t, action });
                    }
                }
                TraceKind::EpisodeEnd { makespan: m, .. } => makespan = Some(m),
                _ => {}
            }
        }
        Plan { seed, timing: Timing::Exact, makespan, lower_bound: None, source: None, robots }
    }

    /// The plan as written, with names.
    pub fn to_spec(&self, sc: &Scenario) -> PlanSpec {
        let name = |s: StationId| sc.station(s).name.clone();
        PlanSpec {
            format: PLAN_FORMAT.to_owned(),
            version: PLAN_VERSION,
            scenario: sc.name.clone(),
            seed: self.seed,
            timing: self.timing,
            makespan: self.makespan,
            lower_bound: self.lower_bound,
            source: self.source.clone(),
            robots: sc
                .robot_ids()
                .map(|r| RobotPlanSpec {
                    robot: sc.robot(r).name.clone(),
                    moves: self.robots[r.index()]
                        .iter()
                        .map(|m| {
                            let mv = sc.robot(r).actions[m.action];
                            let l = sc.link(mv.link);
                            MoveSpec {
                                t: m.t,
                                link: [name(l.from), name(l.to)],
                                ty: sc.wp_type(mv.ty).name.clone(),
                            }
                        })
                        .collect(),
                })
                .collect(),
        }
    }

    /// The plan as JSON, one move per line.
    pub fn to_json(&self, sc: &Scenario) -> String {
        let spec = self.to_spec(sc);
        let s = |x: &str| serde_json::to_string(x).unwrap_or_else(|_| "\"?\"".to_owned());
        let opt = |x: Option<Tick>| x.map_or("null".to_owned(), |v| v.to_string());
        let mut out = String::new();
        out.push_str("{\n");
        out.push_str(&format!("  \"format\": {},\n  \"version\": {},\n", s(&spec.format), spec.version));
        out.push_str(&format!("  \"scenario\": {},\n  \"seed\": {},\n", s(&spec.scenario), spec.seed));
        let timing = match spec.timing {
            Timing::Exact => "exact",
            Timing::Earliest => "earliest",
        };
        out.push_str(&format!("  \"timing\": \"{timing}\",\n"));
        out.push_str(&format!(
            "  \"makespan\": {},\n  \"lower_bound\": {},\n",
            opt(spec.makespan),
            opt(spec.lower_bound)
        ));
        out.push_str(&format!("  \"source\": {},\n", spec.source.as_deref().map_or("null".to_owned(), s)));
        out.push_str("  \"robots\": [");
        for (i, rp) in spec.robots.iter().enumerate() {
            out.push_str(if i == 0 { "\n" } else { ",\n" });
            out.push_str(&format!("    {{\"robot\": {}, \"moves\": [", s(&rp.robot)));
            for (j, m) in rp.moves.iter().enumerate() {
                out.push_str(if j == 0 { "\n" } else { ",\n" });
                out.push_str(&format!(
                    "      {{\"t\": {}, \"link\": [{}, {}], \"type\": {}}}",
                    m.t,
                    s(&m.link[0]),
                    s(&m.link[1]),
                    s(&m.ty)
                ));
            }
            out.push_str(if rp.moves.is_empty() { "]}" } else { "\n    ]}" });
        }
        out.push_str("\n  ]\n}\n");
        out
    }

    /// Every planned move, in the plan's global order `(t, robot index)`.
    fn global_order(&self) -> Vec<(RobotId, usize)> {
        let mut all: Vec<(Tick, usize, usize)> = Vec::new();
        for (r, moves) in self.robots.iter().enumerate() {
            all.extend(moves.iter().enumerate().map(|(j, m)| (m.t, r, j)));
        }
        all.sort_unstable();
        all.into_iter().map(|(_, r, j)| (RobotId(r as u32), j)).collect()
    }
}

fn resolve_move(sc: &Scenario, r: RobotId, m: &MoveSpec) -> Result<usize, String> {
    let station = |n: &str| sc.cell.station_by_name(n).ok_or_else(|| format!("unknown station \"{n}\""));
    let (a, b) = (station(&m.link[0])?, station(&m.link[1])?);
    let ty = sc
        .type_ids()
        .find(|&t| sc.wp_type(t).name == m.ty)
        .ok_or_else(|| format!("unknown workpiece type \"{}\"", m.ty))?;
    let robot = sc.robot(r);
    robot
        .actions
        .iter()
        .position(|mv: &Move| {
            let l = sc.link(mv.link);
            l.from == a && l.to == b && mv.ty == ty
        })
        .ok_or_else(|| {
            format!("robot {} has no action {} -> {} for {}", robot.name, m.link[0], m.link[1], m.ty)
        })
}

fn describe(sc: &Scenario, r: RobotId, m: PlannedMove) -> String {
    let mv = sc.robot(r).actions[m.action];
    let l = sc.link(mv.link);
    format!(
        "{} -> {} for {} at t={}",
        sc.station(l.from).name,
        sc.station(l.to).name,
        sc.wp_type(mv.ty).name,
        m.t
    )
}

/// Follows a [`Plan`] as a [`Controller`]. A plan that cannot be followed stops
/// [`crate::policy::run`] with an error naming the robot, the instant and the move
/// ([`Controller::failure`]).
#[derive(Debug)]
pub struct PlanPolicy {
    plan: Plan,
    /// Per robot, the index of its next planned move.
    next: Vec<usize>,
    /// Per robot, the instant at which its next move was found infeasible (exact timing).
    refused: Vec<Option<Tick>>,
    failure: Option<String>,
    /// Earliest timing: per robot and move, its position in the lists of its two stations.
    slots: Vec<Vec<[(usize, usize); 2]>>,
    /// Earliest timing: per station, how many of its moves have started.
    started: Vec<usize>,
}

impl PlanPolicy {
    /// A controller following `plan` on `sc` (the scenario the plan was resolved against).
    pub fn new(plan: Plan, sc: &Scenario) -> PlanPolicy {
        let n = sc.robots.len();
        let mut slots: Vec<Vec<[(usize, usize); 2]>> =
            plan.robots.iter().map(|m| vec![[(0, 0); 2]; m.len()]).collect();
        let mut per_station = vec![0usize; sc.cell.station_count()];
        for (r, j) in plan.global_order() {
            let mv = sc.robot(r).actions[plan.robots[r.index()][j].action];
            let l = sc.link(mv.link);
            for (k, s) in [l.from, l.to].into_iter().enumerate() {
                slots[r.index()][j][k] = (s.index(), per_station[s.index()]);
                per_station[s.index()] += 1;
            }
        }
        PlanPolicy {
            plan,
            next: vec![0; n],
            refused: vec![None; n],
            failure: None,
            slots,
            started: per_station,
        }
    }

    /// The plan being followed.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Records why the plan cannot be followed; a planned move found infeasible earlier is the
    /// cause of whatever went wrong after it, so it is named instead.
    fn fail(&mut self, sc: &Scenario, msg: String) -> Action {
        let refusal = sc.robot_ids().find_map(|r| {
            let m = *self.plan.robots[r.index()].get(self.next[r.index()])?;
            (self.refused[r.index()] == Some(m.t)).then(|| {
                format!("robot {}: planned move {} is not feasible", sc.robot(r).name, describe(sc, r, m))
            })
        });
        self.failure.get_or_insert(refusal.unwrap_or(msg));
        Action::Wait
    }

    /// The earliest next planned move of any robot, `(t, robot)`.
    fn earliest_next(&self) -> Option<(PlannedMove, RobotId)> {
        (0..self.plan.robots.len())
            .filter_map(|r| Some((*self.plan.robots[r].get(self.next[r])?, RobotId(r as u32))))
            .min_by_key(|(m, r)| (m.t, *r))
    }

    fn decide_exact(&mut self, sim: &Sim, dp: &DecisionPoint, m: PlannedMove) -> Action {
        let (r, now) = (dp.robot, dp.time);
        let sc = sim.scenario();
        let name = &sc.robot(r).name;
        if now < m.t {
            if dp.wait_allowed {
                return Action::Wait;
            }
            // Nothing will happen after `now`: the plan's next instant falls on no event.
            let (first, who) = self.earliest_next().unwrap_or((m, r));
            let msg = format!(
                "robot {} was not asked at t={} for its planned move {} (no event comes after t={now})",
                sc.robot(who).name,
                first.t,
                describe(sc, who, first)
            );
            return self.fail(sc, msg);
        }
        if now == m.t {
            if sim.mask()[m.action] {
                self.next[r.index()] += 1;
                self.refused[r.index()] = None;
                return Action::Move(m.action);
            }
            // Asked again at this instant only if an event of this instant is still to come.
            self.refused[r.index()] = Some(now);
            if dp.wait_allowed {
                return Action::Wait;
            }
            return self
                .fail(sc, format!("robot {name}: planned move {} is not feasible", describe(sc, r, m)));
        }
        let msg = format!(
            "robot {name} was not asked at t={} for its planned move {} (next asked at t={now})",
            m.t,
            describe(sc, r, m)
        );
        self.fail(sc, msg)
    }

    fn decide_earliest(&mut self, sim: &Sim, dp: &DecisionPoint, m: PlannedMove) -> Action {
        let r = dp.robot;
        let j = self.next[r.index()];
        let slots = self.slots[r.index()][j];
        let ready = slots.iter().all(|&(s, k)| self.started[s] == k);
        if ready && sim.mask()[m.action] {
            for (s, _) in slots {
                self.started[s] += 1;
            }
            self.next[r.index()] += 1;
            return Action::Move(m.action);
        }
        if dp.wait_allowed {
            return Action::Wait;
        }
        let sc = sim.scenario();
        let why = if ready {
            "it is not feasible"
        } else {
            "an earlier planned move at one of its stations has not started"
        };
        let msg = format!(
            "robot {} must move at t={}, but its next planned move {} cannot be taken: {why}",
            sc.robot(r).name,
            dp.time,
            describe(sc, r, m)
        );
        self.fail(sc, msg)
    }
}

impl Controller for PlanPolicy {
    fn begin(&mut self, _sim: &Sim, _seed: u64) {
        self.next.fill(0);
        self.refused.fill(None);
        self.failure = None;
        self.started.fill(0);
    }

    fn decide(&mut self, sim: &Sim, dp: &DecisionPoint) -> Action {
        if self.failure.is_some() {
            return Action::Wait;
        }
        let r = dp.robot;
        let Some(&m) = self.plan.robots[r.index()].get(self.next[r.index()]) else {
            if dp.wait_allowed {
                return Action::Wait;
            }
            let sc = sim.scenario();
            let msg = format!(
                "robot {} must move at t={}, but it has no planned move left",
                sc.robot(r).name,
                dp.time
            );
            return self.fail(sc, msg);
        };
        match self.plan.timing {
            Timing::Exact => self.decide_exact(sim, dp, m),
            Timing::Earliest => self.decide_earliest(sim, dp, m),
        }
    }

    fn end(&mut self, sim: &Sim) {
        if self.failure.is_some() {
            return;
        }
        let sc = sim.scenario();
        for r in sc.robot_ids() {
            let left = &self.plan.robots[r.index()][self.next[r.index()]..];
            if let Some(&m) = left.first() {
                let name = &sc.robot(r).name;
                let msg = if self.refused[r.index()] == Some(m.t) {
                    format!("robot {name}: planned move {} is not feasible", describe(sc, r, m))
                } else {
                    format!(
                        "robot {name} has {} planned move{} left at the episode's end (t={}); the next is {}",
                        left.len(),
                        if left.len() == 1 { "" } else { "s" },
                        sim.now(),
                        describe(sc, r, m)
                    )
                };
                self.failure = Some(msg);
                return;
            }
        }
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }
}
