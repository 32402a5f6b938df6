//! Feasibility, kept incrementally: which workpiece a move would take, whether it may take it
//! now, and the marking that keeps the checks few. A move's check reads two things: what its
//! `from` holds (the workpiece it would take) and its `to`'s free capacity. An event marks as
//! *stale* the moves of a type from a station whose workpieces of that type it changed and the
//! moves to one whose contents plus reservations it changed, and the idle robots of those moves
//! as *dirty* (a busy robot is dirtied by the place that ends its task); a decision round
//! re-checks only the stale actions of the dirty robots.

use super::hot::{Act, Found, Station, SLOT_SOURCE, STEP_ANY, STEP_NEVER, STEP_SEVERAL};
use super::state::{MachinePhase, MachineState, SourceState, Wp};
use super::Sim;
use crate::cell::{RobotId, StationId, StationKind, WpType};
use crate::scenario::Scenario;
use crate::time::Tick;

/// What a feasibility check reads, borrowed field by field: a macro, not a method, so that a
/// refresh can hold its robot's flags and actions mutably beside it.
macro_rules! reads {
    ($s:expr) => {
        Reads {
            sc: &$s.sc,
            st: &$s.hot.st,
            sources: &$s.sources,
            machines: &$s.machines,
            wps: &$s.wps,
            items: &$s.items,
        }
    };
}

/// The one rule for what a move does to a workpiece's route (CELL-MODEL.md §4): a workpiece of
/// `ty` that needs route step `step` next, moved into station `to`, needs this step next once
/// there, or `None` where the move is not allowed. Into a machine of that step: `step + 1` (the
/// machine performs it); into a buffer: `step`; into the type's own sink with no step left:
/// `step` (nothing is left). The engine's feasibility, what the deadlock check sees
/// ([`Sim::cell_workpieces`]) and greedy's safety model all ask this.
#[inline]
pub fn next_step(sc: &Scenario, to: StationId, ty: WpType, step: u32) -> Option<u32> {
    step_into(sc, sc.station(to).kind, to, ty, step)
}

/// [`next_step`] with the kind of `to` already known (the event loop reads it from its flat
/// copy, not from the graph).
#[inline]
fn step_into(sc: &Scenario, kind: StationKind, to: StationId, ty: WpType, step: u32) -> Option<u32> {
    match kind {
        StationKind::Machine => sc.is_route_step(to, ty, step as usize).then_some(step + 1),
        StationKind::Buffer => Some(step),
        StationKind::Sink => {
            let def = sc.wp_type(ty);
            (step as usize >= def.route.len() && to == def.sink).then_some(step)
        }
        StationKind::Source => None,
    }
}

/// Whether `Sim` re-checks its incremental feasibility against a full check at every decision
/// (and panics on a difference): in debug builds and with the `recheck` feature, which the
/// test suite turns on so that `cargo test --release` keeps the check.
pub const RECHECK: bool = cfg!(any(debug_assertions, feature = "recheck"));

/// When workpiece `k` of type `ty` is released at its source.
#[inline]
fn release_time(sc: &Scenario, ty: WpType, k: u64) -> Tick {
    sc.wp_type(ty).interval.map_or(0, |dt| dt.saturating_mul(k))
}

/// The state a move's check reads: what its `from` holds and its `to`'s fill.
struct Reads<'a> {
    sc: &'a Scenario,
    st: &'a [Station],
    sources: &'a [SourceState],
    machines: &'a [MachineState],
    wps: &'a [Wp],
    items: &'a [Vec<(u32, WpType)>],
}

impl Reads<'_> {
    /// The workpiece a move would take from `a` (of kind `kind`) for type `ty`, as `(slot or
    /// None for a source workpiece not yet created, step, ready)`.
    #[inline(always)]
    fn available(&self, a: StationId, kind: StationKind, ty: WpType) -> Option<Found> {
        match kind {
            StationKind::Source => {
                let def = self.sc.wp_type(ty);
                let src = &self.sources[ty.index()];
                (def.source == a && src.released > src.reserved)
                    .then(|| (None, 0, release_time(self.sc, ty, src.reserved)))
            }
            StationKind::Machine => {
                let m = &self.machines[a.index()];
                let w = m.wp?;
                let wp = &self.wps[w as usize];
                (wp.ty == ty && m.phase == MachinePhase::Blocked && !wp.reserved).then_some((
                    Some(w),
                    wp.step,
                    wp.ready,
                ))
            }
            StationKind::Buffer => self.items[a.index()]
                .iter()
                .filter(|&&(_, t)| t == ty)
                .map(|&(w, _)| (w, &self.wps[w as usize]))
                .find(|(_, wp)| !wp.reserved)
                .map(|(w, wp)| (Some(w), wp.step, wp.ready)),
            StationKind::Sink => None,
        }
    }

    /// Whether move `act` is feasible for an idle robot now, and what it would take. Inlined
    /// into `refresh`, its one caller on the hot path, where the answer is read at once instead
    /// of passing through memory.
    #[inline(always)]
    fn check(&self, act: &Act) -> Option<Found> {
        let b = act.to.index();
        let f = &self.st[b];
        if f.occ + f.reserved >= f.cap {
            return None;
        }
        let found = self.available(act.from, act.from_kind, act.mv.ty)?;
        let step = found.1;
        // `Act::step` holds `next_step`'s answer but for a machine in several route steps.
        let ok = match act.step {
            STEP_ANY => true,
            STEP_NEVER => false,
            STEP_SEVERAL => step_into(self.sc, StationKind::Machine, act.to, act.mv.ty, step).is_some(),
            j => j == step,
        };
        ok.then_some(found)
    }
}

impl Sim {
    #[inline]
    pub(super) fn mark_dirty(&mut self, r: RobotId) {
        if !self.dirty[r.index()] {
            self.dirty[r.index()] = true;
            self.dirty_list.push(r);
        }
    }

    #[inline(always)]
    pub(super) fn mark_station(&mut self, s: StationId) {
        // Field by field, so that the scenario and the dirty set borrow apart.
        // A busy robot is dirtied by the place that ends its task (see `Sim::changed_from`).
        let (dirty, list) = (&mut self.dirty, &mut self.dirty_list);
        for &r in self.hot.robots_at(s) {
            if !dirty[r.index()] && !self.robots[r.index()].busy {
                dirty[r.index()] = true;
                list.push(r);
            }
        }
    }

    /// When workpiece `k` of type `ty` is released at its source.
    #[inline]
    pub(super) fn release_time(&self, ty: WpType, k: u64) -> Tick {
        release_time(&self.sc, ty, k)
    }

    /// What a feasibility check reads (see `reads!`).
    #[inline(always)]
    fn reads(&self) -> Reads<'_> {
        reads!(self)
    }

    /// What feasible move `act` would take (as `check_move` found it): the workpiece's slot,
    /// step and ready time.
    #[inline]
    pub(super) fn found(&self, act: &Act) -> Found {
        let Some(w) = act.slot() else {
            let ty = act.mv.ty;
            return (None, 0, self.release_time(ty, self.sources[ty.index()].reserved));
        };
        let wp = &self.wps[w as usize];
        (Some(w), wp.step, wp.ready)
    }

    /// Whether move `act` is feasible for an idle robot now; returns the workpiece's slot, step
    /// and ready time.
    #[inline]
    pub(super) fn check_move(&self, act: &Act) -> Option<Found> {
        self.reads().check(act)
    }

    /// Brings robot `r`'s feasibility up to date, re-checking only its stale actions, and
    /// returns whether any of its moves is feasible.
    #[inline(always)]
    pub(super) fn refresh(&mut self, r: RobotId) -> bool {
        let range = self.hot.range(r);
        let reads = reads!(self);
        // The robot's runs as slices walked together: no bounds check per action.
        let acts = &mut self.acts[range.clone()];
        let stale = &mut self.stale[range.clone()];
        let feasible = &mut self.feasible[range.clone()];
        let mut any = false;
        for ((act, stale), feasible) in acts.iter_mut().zip(stale.iter_mut()).zip(feasible.iter_mut()) {
            if *stale {
                let f = reads.check(act);
                // Moves from a wide source never leave the stale set (see
                // `Act::from_wide_source`).
                *stale = act.from_wide_source;
                if let Some((slot, _, _)) = f {
                    act.slot = slot.unwrap_or(SLOT_SOURCE);
                }
                *feasible = f.is_some();
            }
            any |= *feasible;
        }
        // The full re-check of the incremental feasibility: in debug builds, and in the optimised
        // test build through the `recheck` feature (see `RECHECK`).
        #[cfg(any(debug_assertions, feature = "recheck"))]
        for i in range {
            let fresh = self.check_move(&self.acts[i]);
            assert_eq!(self.feasible[i], fresh.is_some(), "stale feasibility of action {i}");
            assert!(fresh.is_none_or(|f| f == self.found(&self.acts[i])), "stale workpiece of action {i}");
        }
        any
    }

    /// A decision reserved a workpiece of type `ty` at station `s`: the moves of `ty` from it
    /// must be checked again (but the moves from a wide source, which are checked every time
    /// anyway). A move of another type takes another workpiece, which the reservation left as
    /// it was.
    #[inline]
    pub(super) fn touch_from(&mut self, s: StationId, ty: WpType) {
        self.stale_from::<false>(s, ty);
    }

    /// A decision reserved the oldest workpiece of type `ty` in buffer `s`: as
    /// [`Sim::touch_from`], and the robots other than `r` with a move of `ty` from `s` are
    /// asked again at this instant (the next workpiece of `ty` there is exposed). A robot with
    /// no move of `ty` from `s` gains nothing: what its moves of other types would take is as
    /// it was.
    #[inline(always)]
    pub(super) fn touch_from_exposing(&mut self, s: StationId, ty: WpType, r: RobotId) {
        let (stale, exposed) = (&mut self.stale, &mut self.exposed);
        for a in self.hot.acts_from(s) {
            if a.ty == ty {
                stale[a.act as usize] = true;
                if a.robot != r {
                    exposed.push(a.robot);
                }
            }
        }
    }

    /// A decision reserved a place at station `s`: the moves to it must be checked again.
    /// Nothing feasible depends on an unbounded station's capacity, so a source or sink is
    /// skipped.
    #[inline]
    pub(super) fn touch_to(&mut self, s: StationId) {
        self.stale_to::<false>(s);
    }

    /// An event changed what station `s` holds of type `ty`: as [`Sim::touch_from`], and the
    /// idle robots of those moves are dirty. Only they can have gained or lost a move: a robot
    /// whose moves all stay as they were is not asked again (an idle robot with a feasible move
    /// is dirty already, from its wait), and a busy one is asked when the place that ends its
    /// task dirties it, its marked moves re-checked then (a busy robot's moves are not read
    /// before).
    #[inline]
    pub(super) fn changed_from(&mut self, s: StationId, ty: WpType) {
        self.stale_from::<true>(s, ty);
    }

    /// An event changed station `s`'s contents plus reservations: as [`Sim::touch_to`], and
    /// the idle robots of those moves are dirty.
    #[inline]
    pub(super) fn changed_to(&mut self, s: StationId) {
        self.stale_to::<true>(s);
    }

    /// Marks stale the moves of `ty` from `s` (and, with `DIRTY`, their idle robots dirty).
    #[inline(always)]
    fn stale_from<const DIRTY: bool>(&mut self, s: StationId, ty: WpType) {
        let (stale, dirty, list) = (&mut self.stale, &mut self.dirty, &mut self.dirty_list);
        for a in self.hot.acts_from(s) {
            if a.ty == ty {
                stale[a.act as usize] = true;
                if DIRTY && !dirty[a.robot.index()] && !self.robots[a.robot.index()].busy {
                    dirty[a.robot.index()] = true;
                    list.push(a.robot);
                }
            }
        }
    }

    /// Marks stale the moves to a bounded `s` (and, with `DIRTY`, their idle robots dirty).
    #[inline(always)]
    fn stale_to<const DIRTY: bool>(&mut self, s: StationId) {
        if !self.hot.bounded(s) {
            return;
        }
        let (stale, dirty, list) = (&mut self.stale, &mut self.dirty, &mut self.dirty_list);
        for a in self.hot.acts_to(s) {
            stale[a.act as usize] = true;
            if DIRTY && !dirty[a.robot.index()] && !self.robots[a.robot.index()].busy {
                dirty[a.robot.index()] = true;
                list.push(a.robot);
            }
        }
    }
}
