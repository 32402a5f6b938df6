//! What is left of an episode at a decision point, for an exact search: every workpiece taken
//! from its source with where it is and from when it can go on ([`Residual`]), and the discrete
//! state with its times relative to now ([`Sim::state_key`]), equal for two simulations whose
//! futures are the same up to a shift in time.

use super::state::MachinePhase;
use super::Sim;
use crate::cell::{RobotId, StationId, StationKind, WpType};
use crate::time::Tick;

/// Where a workpiece in the cell is, with the instants that matter for what is left of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResidualAt {
    /// On robot `robot`'s transfer from `from` to `to`: picked at `pick` (in the past once
    /// picked), placed at `place`.
    Moving { robot: RobotId, from: StationId, to: StationId, pick: Tick, place: Tick },
    /// In machine `at`, processed until `until` (at most now once finished).
    Machine { at: StationId, until: Tick },
    /// In buffer `at`.
    Buffer { at: StationId },
}

/// A workpiece taken from its source and not yet complete.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResidualWp {
    pub ty: WpType,
    /// The index of the next route step it has not finished: a workpiece moving into, or in
    /// process on, the machine of step `i` has `step == i`; one finished there has `i + 1`.
    pub step: u32,
    pub at: ResidualAt,
}

/// What is left of the episode at this instant.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Residual {
    pub now: Tick,
    pub wps: Vec<ResidualWp>,
    /// Per type: workpieces not yet taken from the source, and when the last of them is
    /// released.
    pub at_source: Vec<(u64, Tick)>,
    /// Per robot: the instant it is free next (now when idle) and the station it is at then.
    pub robots: Vec<(Tick, StationId)>,
}

impl Sim {
    /// What is left of the episode now (see [`Residual`]).
    pub fn residual(&self) -> Residual {
        let mut wps = Vec::new();
        for (i, m) in self.machines.iter().enumerate() {
            let Some(w) = m.wp else { continue };
            let wp = &self.wps[w as usize];
            if wp.reserved {
                // Being picked: its robot's transfer lists it.
                continue;
            }
            let until = if m.phase == MachinePhase::Busy { m.until } else { m.until.min(self.now) };
            wps.push(ResidualWp {
                ty: wp.ty,
                step: wp.step,
                at: ResidualAt::Machine { at: StationId(i as u32), until },
            });
        }
        for (i, q) in self.items.iter().enumerate() {
            for &(w, ty) in q {
                let wp = &self.wps[w as usize];
                if !wp.reserved {
                    let at = ResidualAt::Buffer { at: StationId(i as u32) };
                    wps.push(ResidualWp { ty, step: wp.step, at });
                }
            }
        }
        let mut robots = Vec::with_capacity(self.robots.len());
        for (r, st) in self.robots.iter().enumerate() {
            let Some(t) = st.task() else {
                robots.push((self.now, st.pos));
                continue;
            };
            let act = &self.acts[t.act as usize];
            let place_leg = self.hot.loaded[t.act as usize] + self.hot.robot[r].place;
            let pick = t.end - place_leg;
            let wp = &self.wps[t.wp as usize];
            // A workpiece taken from a finished machine has its step counted on already.
            let at = ResidualAt::Moving {
                robot: RobotId(r as u32),
                from: act.from,
                to: act.to,
                pick,
                place: t.end,
            };
            wps.push(ResidualWp { ty: wp.ty, step: wp.step, at });
            robots.push((t.end, act.to));
        }
        let at_source = self
            .sc
            .type_ids()
            .map(|ty| {
                let left = self.left_at_source(ty);
                let last = self.release_time(ty, self.sc.wp_type(ty).quantity.saturating_sub(1));
                (left, last)
            })
            .collect();
        Residual { now: self.now, wps, at_source, robots }
    }

    /// The discrete state at a decision point with every time relative to now, in a fixed
    /// layout: two simulations with equal keys at instants `t1 ≤ t2` have the same futures,
    /// the second's shifted by `t2 − t1` (every pending event follows from the state: a
    /// transfer's pick and place, a processing end, a release). Workpieces are keyed by type and
    /// step, not by identity: identical workpieces are interchangeable. Bookkeeping that does
    /// not change what happens next (metrics, rewards, the trace, decision counts) is left out.
    ///
    /// Same-instant places of two workpieces of one type into one buffer are ordered by the
    /// event queue's insertion order, which the key does not hold: cells with buffers can have
    /// two equal keys whose futures differ in such a tie (an exact search should use the key
    /// for pruning only on cells without buffers).
    pub fn state_key(&self) -> Vec<u32> {
        let rel = |t: Tick| t.saturating_sub(self.now).min(u64::from(u32::MAX)) as u32;
        let mut key = Vec::with_capacity(64);
        for m in &self.machines {
            match m.wp {
                None => key.push(u32::MAX),
                Some(w) => {
                    let wp = &self.wps[w as usize];
                    key.extend([wp.ty.0, wp.step, u32::from(wp.reserved), rel(m.until)]);
                }
            }
        }
        for (i, q) in self.items.iter().enumerate() {
            if self.hot.st[i].kind == StationKind::Buffer {
                key.push(q.len() as u32);
                for &(w, ty) in q {
                    let wp = &self.wps[w as usize];
                    key.extend([ty.0, wp.step, u32::from(wp.reserved)]);
                }
            }
        }
        for (r, st) in self.robots.iter().enumerate() {
            key.push(st.pos.0);
            match st.task() {
                None => key.push(u32::MAX),
                Some(t) => {
                    let wp = &self.wps[t.wp as usize];
                    key.extend([t.act, u32::from(t.picked), rel(t.end), wp.step]);
                }
            }
            key.push(u32::from(self.dirty[r]));
        }
        for (ty, s) in self.sources.iter().enumerate() {
            let next = self.release_time(WpType(ty as u32), s.released);
            let halves = |x: u64| [x as u32, (x >> 32) as u32];
            key.extend(halves(s.released));
            key.extend(halves(s.reserved));
            key.push(rel(next));
        }
        key.extend(self.completed.iter().flat_map(|&c| [c as u32, (c >> 32) as u32]));
        match self.current {
            None => key.push(u32::MAX),
            Some(dp) => key.extend([dp.robot.0, u32::from(dp.wait_allowed)]),
        }
        key.push(u32::MAX - 1);
        key.extend(self.round[self.round_pos.min(self.round.len())..].iter().map(|r| r.0));
        key.push(u32::MAX - 1);
        key.extend(self.exposed.iter().map(|r| r.0));
        key
    }
}
