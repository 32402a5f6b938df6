//! The engine checking itself: [`Sim::check_invariants`] recomputes from scratch what the event
//! handlers maintain incrementally, and compares.
//!
//! It is a test and debugging aid, `O(cell)` per call, never called by the engine itself.
//! Property tests call it after every step, so a handler that forgets a counter, a reservation
//! or a workpiece is caught at the event that broke it, not at the end of the episode.

use std::fmt::Write as _;

use super::EndReason;
use super::{MachinePhase, RobotPhase, Sim};
use crate::cell::{StationId, StationKind};

impl Sim {
    /// Checks the state against the cell model (CELL-MODEL.md §1–§4): every workpiece in exactly
    /// one place, capacities and reservations, one transfer per robot, route order, the
    /// source counters, the decision point's mask, and what the episode's end claims.
    ///
    /// Returns every violation found, one per line.
    pub fn check_invariants(&self) -> Result<(), String> {
        let mut errs = String::new();
        let mut bad = |msg: String| {
            let _ = writeln!(errs, "t={}: {msg}", self.now);
        };
        let sc = &self.sc;
        let name = |s: StationId| sc.station(s).name.as_str();

        // Where each live workpiece slot is: machine, buffer, robot (carried), or at its source
        // reserved by a robot that has not picked it yet.
        let n = self.wps.len();
        let mut free = vec![false; n];
        for &w in &self.free_wps {
            match free.get_mut(w as usize) {
                Some(f) if !*f => *f = true,
                Some(_) => bad(format!("slot {w} is on the free list twice")),
                None => bad(format!("free slot {w} out of range ({n} slots)")),
            }
        }
        let mut places = vec![0u32; n];
        let mut refs = vec![0u32; n];
        let mut live_of_type = vec![0u64; self.n_types];

        for s in sc.cell.station_ids() {
            let st = sc.station(s);
            let m = &self.machines[s.index()];
            let held = match st.kind {
                StationKind::Machine => {
                    if let Some(w) = m.wp {
                        places[w as usize] += 1;
                    }
                    u32::from(m.wp.is_some())
                }
                StationKind::Buffer => {
                    let mut k = 0u32;
                    for &(w, ty) in &self.items[s.index()] {
                        places[w as usize] += 1;
                        k += 1;
                        if self.wps[w as usize].ty != ty {
                            bad(format!("buffer {} keeps a workpiece under another type", name(s)));
                        }
                    }
                    k
                }
                _ => {
                    if self.hot.st[s.index()].occ != 0 || self.hot.st[s.index()].reserved != 0 {
                        bad(format!("unbounded station {} counts occupancy or reservations", name(s)));
                    }
                    continue;
                }
            };
            if held != self.hot.st[s.index()].occ {
                bad(format!("{} holds {held} workpieces but counts {}", name(s), self.hot.st[s.index()].occ));
            }
            if u64::from(self.hot.st[s.index()].occ) + u64::from(self.hot.st[s.index()].reserved)
                > u64::from(st.capacity)
            {
                bad(format!(
                    "{} over capacity: {} held + {} reserved > {}",
                    name(s),
                    self.hot.st[s.index()].occ,
                    self.hot.st[s.index()].reserved,
                    st.capacity
                ));
            }
            // Machines: phase against content, and route order.
            if st.kind == StationKind::Machine {
                match (m.phase, m.wp) {
                    (MachinePhase::Starved, None) => {}
                    (MachinePhase::Busy, Some(w)) | (MachinePhase::Blocked, Some(w)) => {
                        let wp = &self.wps[w as usize];
                        let def = sc.wp_type(wp.ty);
                        let step =
                            if m.phase == MachinePhase::Busy { wp.step } else { wp.step.wrapping_sub(1) };
                        if !def.route.get(step as usize).is_some_and(|alts| alts.contains(&s)) {
                            bad(format!("{} holds a {} out of route order", name(s), def.name));
                        }
                        if m.phase == MachinePhase::Busy && m.until < self.now {
                            bad(format!("{} still busy after its processing ended", name(s)));
                        }
                    }
                    (phase, wp) => bad(format!("{} is {phase:?} holding {wp:?}", name(s))),
                }
            } else if m.wp.is_some() || m.phase != MachinePhase::Starved {
                bad(format!("{} is not a machine but has machine state", name(s)));
            }
        }

        // Idle robots: where they are in their travel tables (a move's planned pick, read from
        // the table, against the scenario's travel time from where the robot is).
        for r in sc.robot_ids().filter(|r| !self.robots[r.index()].busy) {
            let st = &self.robots[r.index()];
            for i in self.hot.range(r) {
                let travel = sc.travel(r, st.pos, self.acts[i].from);
                let want = self.now.saturating_add(travel).saturating_add(sc.robot(r).pick);
                if self.plan(r, i).0 != want {
                    bad(format!(
                        "robot {} at {} plans action {i} from elsewhere",
                        sc.robot(r).name,
                        name(st.pos)
                    ));
                }
            }
        }

        // Robots: one task at most, phase against task, reservations.
        let mut reserved_in = vec![0u32; sc.cell.station_count()];
        for r in sc.robot_ids() {
            let st = &self.robots[r.index()];
            let rn = &sc.robot(r).name;
            match (st.task(), st.phase) {
                (None, RobotPhase::Idle) => {}
                (Some(t), phase) => {
                    let want = if t.picked { RobotPhase::Loaded } else { RobotPhase::Empty };
                    if phase != want {
                        bad(format!("robot {rn} is {phase:?} on a task (picked: {})", t.picked));
                    }
                    let Some(wp) = self.wps.get(t.wp as usize) else {
                        bad(format!("robot {rn} works on slot {} out of range", t.wp));
                        continue;
                    };
                    refs[t.wp as usize] += 1;
                    let act = &self.acts[t.act as usize];
                    // The task's ends and row, which the pick and the place read from the robot's
                    // line, are its action's.
                    if (st.from, st.to, st.locs >> 4) != (act.from, act.to, act.to_loc) {
                        bad(format!("robot {rn} holds other ends than its task's action {}", t.act));
                    }
                    let link = sc.link(act.mv.link);
                    if !link.robots.contains(&r) || !link.types.contains(&wp.ty) {
                        bad(format!("robot {rn} performs a link it does not serve for this type"));
                    }
                    if !wp.reserved {
                        bad(format!("robot {rn} moves an unreserved workpiece"));
                    }
                    if t.picked {
                        places[t.wp as usize] += 1;
                    } else if sc.station(link.from).kind == StationKind::Source {
                        // Created when reserved; it has no container until picked.
                        places[t.wp as usize] += 1;
                    }
                    if sc.station(link.to).is_bounded() {
                        reserved_in[link.to.index()] += 1;
                    }
                    let def = sc.wp_type(wp.ty);
                    let to = sc.station(link.to);
                    let ok = match to.kind {
                        StationKind::Machine => {
                            def.route.get(wp.step as usize).is_some_and(|alts| alts.contains(&link.to))
                        }
                        StationKind::Buffer => true,
                        StationKind::Sink => wp.step as usize == def.route.len() && link.to == def.sink,
                        StationKind::Source => false,
                    };
                    if !ok {
                        bad(format!("robot {rn} takes a {} to {} out of route order", def.name, to.name));
                    }
                    if t.end < self.now || t.start > self.now {
                        bad(format!("robot {rn}'s task [{}, {}] does not cover now", t.start, t.end));
                    }
                }
                (None, phase) => bad(format!("robot {rn} has no task but is {phase:?}")),
            }
        }
        for s in sc.cell.station_ids() {
            if sc.station(s).is_bounded() && reserved_in[s.index()] != self.hot.st[s.index()].reserved {
                bad(format!(
                    "{} counts {} reservations, robots hold {}",
                    name(s),
                    self.hot.st[s.index()].reserved,
                    reserved_in[s.index()]
                ));
            }
        }

        // Every live slot in exactly one place, reserved exactly when a robot holds it.
        for w in 0..n {
            let wp = &self.wps[w];
            if free[w] {
                if places[w] != 0 || refs[w] != 0 {
                    bad(format!("freed slot {w} is still in the cell"));
                }
                continue;
            }
            live_of_type[wp.ty.index()] += 1;
            if places[w] != 1 {
                bad(format!("{}#{} is in {} places", sc.wp_type(wp.ty).name, wp.k, places[w]));
            }
            if refs[w] > 1 {
                bad(format!("{}#{} is moved by {} robots", sc.wp_type(wp.ty).name, wp.k, refs[w]));
            }
            if wp.reserved != (refs[w] == 1) {
                bad(format!("{}#{} reserved flag is {}", sc.wp_type(wp.ty).name, wp.k, wp.reserved));
            }
            if wp.step as usize > sc.wp_type(wp.ty).route.len() {
                bad(format!("{}#{} is past the end of its route", sc.wp_type(wp.ty).name, wp.k));
            }
        }

        // Sources and conservation: taken from the source = completed + in the cell.
        for ty in sc.type_ids() {
            let def = sc.wp_type(ty);
            let src = self.sources[ty.index()];
            if !(src.reserved <= src.released && src.released <= def.quantity) {
                bad(format!(
                    "type {}: reserved {} / released {} / quantity {}",
                    def.name, src.reserved, src.released, def.quantity
                ));
            }
            let taken = self.completed[ty.index()].saturating_add(live_of_type[ty.index()]);
            if taken != src.reserved {
                bad(format!(
                    "type {}: {} taken from the source but {} completed + {} in the cell",
                    def.name,
                    src.reserved,
                    self.completed[ty.index()],
                    live_of_type[ty.index()]
                ));
            }
            // After the events of `now`, the source has released everything due by then.
            if self.events > 0 {
                let due = match def.interval {
                    None => def.quantity,
                    Some(dt) => (self.now / dt).saturating_add(1).min(def.quantity),
                };
                if src.released != due {
                    bad(format!("type {}: {} released by now, {due} due", def.name, src.released));
                }
            }
        }

        if self.now > sc.limits.time {
            bad(format!("the clock passed the time limit {}", sc.limits.time));
        }
        if self.decisions > sc.limits.decisions {
            bad(format!("{} decisions exceed the limit {}", self.decisions, sc.limits.decisions));
        }

        // The status: a decision point's mask is exactly the feasible moves; an end is what it
        // says it is.
        match (self.outcome, self.current) {
            (None, None) => {}
            (None, Some(dp)) => {
                let r = dp.robot;
                if self.robots[r.index()].task().is_some() {
                    bad(format!("busy robot {} is asked to decide", sc.robot(r).name));
                }
                let range = self.hot.range(r);
                let mask = self.mask();
                let mut any = false;
                for (i, k) in range.enumerate() {
                    let f = self.check_move(&self.acts[k]).is_some();
                    any |= f;
                    if mask.get(i) != Some(&f) {
                        bad(format!(
                            "robot {}: mask[{i}] is {:?} but feasibility {f}",
                            sc.robot(r).name,
                            mask.get(i)
                        ));
                    }
                }
                if !any {
                    bad(format!("robot {} is asked with no feasible move", sc.robot(r).name));
                }
                let later = self.round.get(self.round_pos + 1..).unwrap_or(&[]).iter().any(|&o| {
                    self.robots[o.index()].task().is_none()
                        && self.hot.range(o).any(|k| self.check_move(&self.acts[k]).is_some())
                });
                if dp.wait_allowed != (!self.queue.is_empty() || later) {
                    bad(format!(
                        "wait_allowed is {} with {} events pending and a later robot able to move: {later}",
                        dp.wait_allowed,
                        self.queue.len()
                    ));
                }
                if self.round.get(self.round_pos) != Some(&r) {
                    bad(format!("robot {} is asked out of its round", sc.robot(r).name));
                }
            }
            (Some(reason), _) => {
                if reason == EndReason::TargetReached && !self.recount_target_reached() {
                    bad("target_reached before the target".into());
                }
                if reason == EndReason::Deadlock {
                    if !self.queue.is_empty() {
                        bad("deadlock with events pending".into());
                    }
                    if self.recount_target_reached() {
                        bad("deadlock although the target is reached".into());
                    }
                    for r in sc.robot_ids() {
                        if self.robots[r.index()].task().is_some() {
                            bad(format!("deadlock while robot {} is busy", sc.robot(r).name));
                        } else if self.recheck_feasible(r) {
                            bad(format!("deadlock while robot {} has a feasible move", sc.robot(r).name));
                        }
                    }
                }
            }
        }

        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs.trim_end().to_owned())
        }
    }
}

impl Sim {
    /// Whether every type's target is complete, counted afresh.
    fn recount_target_reached(&self) -> bool {
        self.sc.types.iter().zip(&self.completed).all(|(t, &c)| c >= t.quantity)
    }

    /// Whether robot `r` has a feasible move, checked afresh for every action.
    fn recheck_feasible(&self, r: crate::RobotId) -> bool {
        self.hot.range(r).any(|k| self.check_move(&self.acts[k]).is_some())
    }
}
