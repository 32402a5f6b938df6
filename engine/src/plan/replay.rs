//! The controller that follows a plan: `exact` timing (every move at its instant) and
//! `earliest` timing (every move as soon as it is feasible, in the plan's order), and the
//! errors that name the robot, the instant and the move when a plan cannot be followed.

use super::{Plan, PlannedMove, Timing};
use crate::cell::RobotId;
use crate::policy::Controller;
use crate::scenario::Scenario;
use crate::sim::{Action, DecisionPoint, Sim};
use crate::time::Tick;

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
