//! Read-only views of a running simulation for controllers, observers and tests: the pending
//! decision and its mask, the feasible candidates, and the state of stations, robots and
//! workpieces. None of them changes the episode (`reseed_processing` changes only future
//! draws).

use std::sync::Arc;

use super::state::MachinePhase;
use super::{next_step, DecisionPoint, EndReason, Sim};
use crate::cell::{Move, RobotId, StationId, WpType};
use crate::rng;
use crate::scenario::Scenario;
use crate::time::Tick;
use crate::trace::TraceEvent;

/// A feasible move, as a policy sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Candidate {
    pub action: usize,
    pub mv: Move,
    pub from: StationId,
    pub to: StationId,
    /// Since when the workpiece has waited at `from`.
    pub ready: Tick,
    /// The workpiece's next route step before the move.
    pub step: u32,
    /// The station the workpiece was last moved from to reach `from` (a buffer it was passed
    /// on from, a machine, a source); `None` for one still at its source.
    pub came_from: Option<StationId>,
}

/// A feasible move as `fifo` ranks it, without the rest of a [`Candidate`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Waiting {
    pub action: usize,
    /// Since when the workpiece has waited at the move's `from`.
    pub ready: Tick,
    /// The move passes the workpiece from one buffer into another.
    pub buffer_hop: bool,
}

/// A workpiece in the cell as the deadlock check sees it: where it is or is going, and the
/// route step it will need next once there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellWp {
    pub ty: WpType,
    pub at: StationId,
    pub next_step: u32,
    /// When it arrived, or will arrive, at `at`: a buffer's FIFO order.
    pub since: Tick,
}

impl Sim {
    pub fn scenario(&self) -> &Arc<Scenario> {
        &self.sc
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Draws the processing times still to come from the streams `process/<machine>` of `seed`
    /// instead of the episode's: a lookahead on a clone must not see the episode's own future
    /// draws. The episode's seed (`Sim::seed`) is unchanged.
    pub fn reseed_processing(&mut self, seed: u64) {
        for (rng, name) in self.rngs.iter_mut().zip(&self.rng_names) {
            *rng = rng::stream(seed, name);
        }
        self.draws.fill(rng::Draws::default());
    }

    pub fn now(&self) -> Tick {
        self.now
    }

    /// The pending decision, if any.
    pub fn decision(&self) -> Option<DecisionPoint> {
        self.current
    }

    /// The feasibility of each action of the deciding robot (its action list's length).
    pub fn mask(&self) -> &[bool] {
        let n = self.current.map_or(0, |dp| self.hot.range(dp.robot).len());
        let start = self.current.map_or(0, |dp| self.hot.range(dp.robot).start);
        &self.feasible[start..start + n]
    }

    /// The feasible moves of the deciding robot, with what a policy needs to rank them.
    pub fn candidates(&self) -> impl Iterator<Item = Candidate> + '_ {
        let range = self.current.map_or(0..0, |dp| self.hot.range(dp.robot));
        let feasible = &self.feasible[range.clone()];
        self.acts[range].iter().zip(feasible).enumerate().filter(|(_, (_, &f))| f).map(|(i, (act, _))| {
            let (w, step, ready) = self.found(act);
            let came_from = w.and_then(|w| self.wps[w as usize].came_from());
            Candidate { action: i, mv: act.mv, from: act.from, to: act.to, ready, step, came_from }
        })
    }

    /// The feasible moves of the deciding robot, in action order, with since when each
    /// workpiece has waited: [`Sim::candidates`] for a policy that ranks by waiting time alone.
    #[inline]
    pub fn waiting(&self) -> impl Iterator<Item = Waiting> + '_ {
        let range = self.current.map_or(0..0, |dp| self.hot.range(dp.robot));
        let feasible = &self.feasible[range.clone()];
        let acts = &self.acts[range][..feasible.len()];
        // By index over the flags alone, the action read where one is set.
        let mut i = 0;
        std::iter::from_fn(move || {
            while i < feasible.len() {
                i += 1;
                if feasible[i - 1] {
                    let act = &acts[i - 1];
                    return Some(Waiting {
                        action: i - 1,
                        ready: self.found(act).2,
                        buffer_hop: act.buffer_hop,
                    });
                }
            }
            None
        })
    }

    /// Ticks from now until the deciding robot, making move `c`, would place the workpiece
    /// (empty travel, pick, loaded travel, place); 0 when no decision is pending.
    pub fn duration(&self, c: &Candidate) -> Tick {
        self.current.map_or(0, |dp| self.duration_by(dp.robot, c))
    }

    /// Ticks from now until robot `r`, making move `c` (`c.action` an index into `r`'s own
    /// actions) from where it stands, would place the workpiece: what a policy asks about a
    /// robot other than the deciding one.
    pub fn duration_by(&self, r: RobotId, c: &Candidate) -> Tick {
        let i = self.hot.range(r).start + c.action;
        let st = &self.robots[r.index()];
        let (_, end) = if st.busy {
            // From where it stands (its move's `from` once it has picked), computed: its travel
            // table's row is of the station it last stood idle at.
            self.plan_after(r, self.hot.travel(r, st.pos, self.acts[i].from), i)
        } else {
            self.plan(r, i)
        };
        end - self.now
    }

    /// Every workpiece in the cell (not at its source, not bound for the sink), where it is or
    /// is going, the route step it needs next once there, and since when it is (or from when it
    /// will be) there, which orders a buffer's workpieces of one type (FIFO).
    pub fn cell_workpieces(&self) -> Vec<CellWp> {
        let mut out = Vec::new();
        let all = (0..self.sc.cell.station_count() as u32).map(StationId);
        self.list_workpieces(all, |_| true, &mut out);
        out
    }

    /// The workpieces of [`Sim::cell_workpieces`] at (or bound for) the stations of `stations`
    /// (in index order), in the same order as there, into `out` (cleared first); `within`
    /// says whether a station is one of them.
    pub fn cell_workpieces_in(
        &self,
        stations: &[StationId],
        within: impl Fn(StationId) -> bool,
        out: &mut Vec<CellWp>,
    ) {
        out.clear();
        self.list_workpieces(stations.iter().copied(), within, out);
    }

    /// Where the cell's workpieces last changed: a lineage and, per station, a stamp. Two reads
    /// with the same lineage and the same stamp at a station list the same workpieces there,
    /// in the same order ([`Sim::cell_workpieces`]); every episode, and every clone (so every
    /// lookahead on one), has a lineage of its own.
    pub fn workpiece_stamps(&self) -> (u64, &[u64]) {
        (self.stamps.lineage(), self.stamps.stations())
    }

    fn list_workpieces(
        &self,
        stations: impl Iterator<Item = StationId> + Clone,
        within: impl Fn(StationId) -> bool,
        out: &mut Vec<CellWp>,
    ) {
        for m in stations.clone() {
            let st = &self.machines[m.index()];
            let Some(w) = st.wp else { continue };
            let wp = &self.wps[w as usize];
            // Processing, it needs what the move into the machine left it needing (always
            // `Some`: that move was feasible); finished, its step has moved on already.
            let next = match st.phase {
                MachinePhase::Busy => next_step(&self.sc, m, wp.ty, wp.step),
                _ => Some(wp.step),
            };
            if let (false, Some(next)) = (wp.reserved, next) {
                out.push(CellWp { ty: wp.ty, at: m, next_step: next, since: st.started });
            }
        }
        for s in stations {
            for &(w, _) in &self.items[s.index()] {
                let wp = &self.wps[w as usize];
                if !wp.reserved {
                    out.push(CellWp { ty: wp.ty, at: s, next_step: wp.step, since: wp.ready });
                }
            }
        }
        for r in &self.robots {
            if let Some(t) = r.task() {
                let b = self.acts[t.act as usize].to;
                if !self.hot.bounded(b) || !within(b) {
                    continue;
                }
                let wp = &self.wps[t.wp as usize];
                if let Some(next) = next_step(&self.sc, b, wp.ty, wp.step) {
                    out.push(CellWp { ty: wp.ty, at: b, next_step: next, since: t.end });
                }
            }
        }
    }

    /// Workpieces physically at a station (machines and buffers).
    pub fn occupancy(&self, s: StationId) -> u32 {
        self.hot.st[s.index()].occ
    }

    /// Capacity reserved by robots on their way to a station.
    pub fn reserved_in(&self, s: StationId) -> u32 {
        self.hot.st[s.index()].reserved
    }

    /// Completed workpieces per type.
    pub fn completed(&self) -> &[u64] {
        &self.completed
    }

    /// Workpieces of `ty` not yet taken from their source (released or not).
    pub fn left_at_source(&self, ty: WpType) -> u64 {
        self.sc.wp_type(ty).quantity - self.sources[ty.index()].reserved
    }

    /// Workpieces of `ty` released and waiting at their source.
    pub fn waiting_at_source(&self, ty: WpType) -> u64 {
        let s = &self.sources[ty.index()];
        s.released - s.reserved
    }

    /// A machine's content: `(type, finished)`, or `None` when empty.
    pub fn machine_content(&self, s: StationId) -> Option<(WpType, bool)> {
        let m = &self.machines[s.index()];
        m.wp.map(|w| (self.wps[w as usize].ty, m.phase == MachinePhase::Blocked))
    }

    /// Fraction of the current processing left on a machine (0 when not processing).
    pub fn machine_remaining(&self, s: StationId) -> f32 {
        let m = &self.machines[s.index()];
        if m.phase != MachinePhase::Busy || m.until <= m.started {
            return 0.0;
        }
        (m.until.saturating_sub(self.now)) as f32 / (m.until - m.started) as f32
    }

    /// Workpieces of `ty` in a buffer.
    pub fn buffer_count(&self, s: StationId, ty: WpType) -> usize {
        self.items[s.index()].iter().filter(|&&(_, t)| t == ty).count()
    }

    /// A robot's state: `(station it is at or heading to, carried type, remaining fraction of its
    /// task)`; `None` for the last two when idle.
    pub fn robot_state(&self, r: RobotId) -> (StationId, Option<WpType>, Option<f32>) {
        let st = &self.robots[r.index()];
        match st.task() {
            None => (st.pos, None, None),
            Some(t) => {
                let act = &self.acts[t.act as usize];
                let at = if t.picked { act.to } else { act.from };
                let carried = t.picked.then(|| self.wps[t.wp as usize].ty);
                let rem = if t.end > t.start {
                    t.end.saturating_sub(self.now) as f32 / (t.end - t.start) as f32
                } else {
                    0.0
                };
                (at, carried, Some(rem))
            }
        }
    }

    /// Events scheduled and not yet processed.
    pub fn pending(&self) -> usize {
        self.queue.len()
    }

    /// Decisions taken so far.
    pub fn decisions(&self) -> u64 {
        self.decisions
    }

    /// How the episode ended, once it has.
    pub fn outcome(&self) -> Option<EndReason> {
        self.outcome
    }

    /// Extrinsic reward paid so far this episode.
    pub fn extrinsic_return(&self) -> f64 {
        self.return_acc
    }

    /// The recorded trace (empty when recording is off).
    pub fn trace(&self) -> &[TraceEvent] {
        self.trace.events.as_deref().unwrap_or(&[])
    }
}
