//! A plan's JSON form (CELL-MODEL.md §10): the file as written (`PlanSpec`), read and resolved
//! against a scenario with errors that name the file and the place in it, and written back one
//! move per line.

use serde::{Deserialize, Serialize};

use super::{Plan, PlanError, PlannedMove, Timing};
use crate::cell::{Move, RobotId, StationId};
use crate::scenario::Scenario;
use crate::time::Tick;

/// The value of a plan file's `format` field.
pub const PLAN_FORMAT: &str = "rmc-plan";
/// The plan format version this engine reads and writes.
pub const PLAN_VERSION: u32 = 1;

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
