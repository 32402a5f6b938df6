//! The event handlers and transfer planning: what a release, a pick, a place and the end of a
//! processing do to the state, how a decided move starts (reservations, the pick and place
//! instants), time and phase accounting, rewards, and the trace records they write.

use super::hot::Act;
use super::state::{Event, MachinePhase, RobotPhase, RobotState, Task, Wp, NOWHERE};
use super::Sim;
use crate::cell::{RobotId, StationKind};
use crate::rng::Dist;
use crate::time::Tick;
use crate::trace::{TraceEvent, TraceKind, WpRef};

impl Sim {
    pub(super) fn take_reward(&mut self) -> f64 {
        std::mem::take(&mut self.reward_acc)
    }

    pub(super) fn pay(&mut self, r: f64) {
        self.reward_acc += r;
        self.return_acc += r;
    }

    pub(super) fn record(&mut self, kind: TraceKind) {
        if let Some(t) = &mut self.trace.events {
            t.push(TraceEvent { t: self.now, kind });
        }
    }

    pub(super) fn accrue_time(&mut self, t: Tick) {
        if self.pays_time && t > self.now {
            self.pay(self.reward_spec.per_second * (t - self.now) as f64 / 1000.0);
        }
        self.now = t;
    }

    pub(super) fn wp_ref(&self, w: u32) -> WpRef {
        let wp = &self.wps[w as usize];
        WpRef { ty: wp.ty, k: wp.k }
    }

    // Inlined into every copy of the event loop (see `Sim::advance`).
    #[inline(always)]
    pub(super) fn apply(&mut self, ev: Event) {
        // Each handler takes the records it changes once, field by field, rather than through
        // `self` at every access (which would load each vector's bounds again after every store).
        let now = self.now;
        match ev {
            Event::Release(ty) => {
                let def = self.sc.wp_type(ty);
                let (interval, quantity, source) = (def.interval, def.quantity, def.source);
                let src = &mut self.sources[ty.index()];
                let first = src.released;
                src.released = match interval {
                    Some(_) => first + 1,
                    None => quantity,
                };
                let last = src.released;
                if let (Some(dt), true) = (interval, last < quantity) {
                    self.queue.push(now.saturating_add(dt), Event::Release(ty));
                }
                if self.trace.events.is_some() {
                    for k in first..last {
                        self.record(TraceKind::Release { wp: WpRef { ty, k }, station: source });
                    }
                }
                // More released: the moves from the source (all its robots: a wide source's
                // moves are not listed at it).
                self.changed_from(source, ty);
                self.mark_station(source);
            }
            Event::Pick(r) => {
                let st = &mut self.robots[r.index()];
                if !st.busy {
                    return;
                }
                st.picked = true;
                let (w, end, a) = (st.wp, st.end, st.from);
                st.pos = a;
                st.set_phase(RobotPhase::Empty, RobotPhase::Loaded, now);
                match self.hot.kind(a) {
                    StationKind::Machine => {
                        let m = &mut self.machines[a.index()];
                        m.wp = None;
                        m.set_phase(MachinePhase::Blocked, MachinePhase::Starved, now);
                        self.hot.st[a.index()].occ -= 1;
                    }
                    StationKind::Buffer => {
                        let q = &mut self.items[a.index()];
                        if let Some(i) = q.iter().position(|&(x, _)| x == w) {
                            q.remove(i);
                        }
                        self.hot.st[a.index()].occ -= 1;
                    }
                    StationKind::Source | StationKind::Sink => {}
                }
                // Picked when planned, so placed when planned.
                self.queue.push(end, Event::Place(r));
                if self.trace.events.is_some() {
                    // Only when recording: the workpiece is not otherwise read here.
                    self.record(TraceKind::Pick { robot: r, wp: self.wp_ref(w), station: a });
                }
                // A place freed at `a`. The moves from it are as they were: the workpiece
                // taken was reserved, so no move could take it, and what the next one would
                // take was marked when it was reserved.
                self.changed_to(a);
            }
            Event::Place(r) => {
                let st = &mut self.robots[r.index()];
                if !st.busy {
                    return;
                }
                let (w, a, b) = (st.wp, st.from, st.to);
                st.arrive();
                st.set_phase(RobotPhase::Loaded, RobotPhase::Idle, now);
                self.mark_dirty(r);
                let wref = self.wp_ref(w);
                self.record(TraceKind::Place { robot: r, wp: wref, station: b });
                let kind = self.hot.kind(b);
                match kind {
                    StationKind::Machine => {
                        let f = &mut self.hot.st[b.index()];
                        f.reserved -= 1;
                        f.occ += 1;
                        let wp = &mut self.wps[w as usize];
                        wp.reserved = false;
                        wp.came_from = a.0;
                        let m = &mut self.machines[b.index()];
                        let stream = m.rng as usize;
                        let d = match (self.sc.process_time(b, wp.ty), self.rngs.get_mut(stream)) {
                            (Some(Dist::Fixed(t)), _) => *t,
                            (Some(dist), Some(rng)) => dist.sample(&mut self.draws[stream].with(rng)),
                            _ => 0,
                        };
                        let until = now.saturating_add(d);
                        m.wp = Some(w);
                        m.started = now;
                        m.until = until;
                        m.set_phase(MachinePhase::Starved, MachinePhase::Busy, now);
                        self.queue.push(until, Event::ProcessEnd(b));
                        self.record(TraceKind::ProcessStart { station: b, wp: wref, until });
                        self.pay(self.reward_spec.per_step);
                    }
                    StationKind::Buffer => {
                        let f = &mut self.hot.st[b.index()];
                        f.reserved -= 1;
                        f.occ += 1;
                        let wp = &mut self.wps[w as usize];
                        wp.reserved = false;
                        wp.ready = now;
                        wp.came_from = a.0;
                        self.items[b.index()].push((w, wref.ty));
                        // Listed in the buffer's order now, no longer among the robots' tasks.
                        self.stamps.touch(b);
                        // Contents plus reservations at `b` are as they were (one reservation
                        // became one workpiece), so the moves to it are too. The workpiece can
                        // be taken on: the moves of its type from it.
                        self.changed_from(b, wref.ty);
                    }
                    StationKind::Sink => {
                        let wp = self.wps[w as usize];
                        self.completed[wp.ty.index()] += 1;
                        if self.completed[wp.ty.index()] == self.sc.wp_type(wp.ty).quantity {
                            self.types_short -= 1;
                        }
                        self.flow_sum[wp.ty.index()] += u128::from(now - self.release_time(wp.ty, wp.k));
                        self.free_wps.push(w);
                        self.record(TraceKind::Complete { wp: wref });
                        self.pay(self.reward_spec.per_part);
                    }
                    StationKind::Source => {}
                }
                // A workpiece on a machine can be taken on only once processed, which its
                // process end marks: no other robot's move changed.
            }
            Event::ProcessEnd(s) => {
                let m = &mut self.machines[s.index()];
                let Some(w) = m.wp else {
                    return;
                };
                m.set_phase(MachinePhase::Busy, MachinePhase::Blocked, now);
                let wp = &mut self.wps[w as usize];
                wp.step += 1;
                wp.ready = now;
                let ty = wp.ty;
                if self.trace.events.is_some() {
                    self.record(TraceKind::ProcessEnd { station: s, wp: self.wp_ref(w) });
                }
                // The workpiece can be taken: the moves of its type from the machine (its
                // contents, and so the moves to it, are as they were).
                self.changed_from(s, ty);
            }
        }
    }

    // Inlined into `Sim::step` and into the controller's copy of the event loop (see
    // `Sim::advance`).
    #[inline(always)]
    pub(super) fn start_move(&mut self, r: RobotId, act_index: usize) {
        let act = self.acts[act_index];
        let (m, a, b) = (act.mv, act.from, act.to);
        let now = self.now;
        // Feasible (the caller checked), so the slot its check found is current.
        let w = match act.slot() {
            Some(w) => w,
            None => {
                let src = &mut self.sources[m.ty.index()];
                let k = src.reserved;
                src.reserved += 1;
                let ready = self.release_time(m.ty, k);
                let wp = Wp { ty: m.ty, k, step: 0, ready, came_from: NOWHERE, reserved: false };
                match self.free_wps.pop() {
                    Some(w) => {
                        self.wps[w as usize] = wp;
                        w
                    }
                    None => {
                        self.wps.push(wp);
                        (self.wps.len() - 1) as u32
                    }
                }
            }
        };
        self.wps[w as usize].reserved = true;
        // The workpieces listed at `a` (one reserved) and at `b` (one on its way) changed.
        self.stamps.touch(a);
        self.stamps.touch(b);
        if self.hot.bounded(b) {
            self.hot.st[b.index()].reserved += 1;
        }
        // The workpiece is reserved: the moves from `a` (what they would take); `b` has one
        // place less: the moves to it. `a`'s contents and `b`'s workpieces are as they were.
        // Reserving the oldest workpiece of a type in a buffer exposes the next one of that
        // type, which the other robots' moves of that type from `a` may take: the only way a
        // decision adds a feasible move.
        if act.from_kind == StationKind::Buffer {
            self.touch_from_exposing(a, m.ty, r);
        } else {
            self.touch_from(a, m.ty);
        }
        self.touch_to(b);
        let st = &self.robots[r.index()];
        let (pick_at, end) = self.plan_from(r, st, &act, act_index);
        let st = &mut self.robots[r.index()];
        st.begin(Task { wp: w, act: act_index as u32, start: now, end, picked: false }, &act);
        st.set_phase(RobotPhase::Idle, RobotPhase::Empty, now);
        self.queue.push(pick_at, Event::Pick(r));
        if self.trace.events.is_some() {
            let wref = self.wp_ref(w);
            self.record(TraceKind::Decide { robot: r, action: Some(m) });
            self.record(TraceKind::MoveStart { robot: r, wp: wref, from: a, to: b });
        }
    }

    /// When idle robot `r`, starting action `act_index` now, would pick and place: empty
    /// travel and pick, then loaded travel and place.
    #[inline(always)]
    pub(super) fn plan(&self, r: RobotId, act_index: usize) -> (Tick, Tick) {
        self.plan_from(r, &self.robots[r.index()], &self.acts[act_index], act_index)
    }

    /// [`Sim::plan`] with the robot's state `st` and the action `act` at `act_index` already
    /// read (`start_move` has both at hand). For an idle robot: a busy one's table row
    /// (`RobotState::loc`) is of the station it last stood idle at, which after its pick is
    /// not `pos` (see [`Sim::duration_by`]).
    #[inline(always)]
    fn plan_from(&self, r: RobotId, st: &RobotState, act: &Act, act_index: usize) -> (Tick, Tick) {
        let rh = &self.hot.robot[r.index()];
        let table = rh.table;
        let empty = match table.k {
            0 => self.hot.travel(r, st.pos, act.from),
            k => Tick::from(
                self.hot.empty[(table.at + u32::from(st.loc()) * k + u32::from(act.from_loc)) as usize],
            ),
        };
        if super::feasible::RECHECK {
            assert_eq!(empty, self.hot.travel(r, st.pos, act.from), "travel table of robot {}", r.index());
        }
        self.plan_after(r, empty, act_index)
    }

    /// When robot `r`, `empty` ticks of travel away from action `act_index`'s `from`, would
    /// pick and place if it started that action now.
    #[inline(always)]
    pub(super) fn plan_after(&self, r: RobotId, empty: Tick, act_index: usize) -> (Tick, Tick) {
        let rh = &self.hot.robot[r.index()];
        let pick_at = self.now.saturating_add(empty).saturating_add(rh.pick);
        let end = pick_at.saturating_add(self.hot.loaded[act_index]).saturating_add(rh.place);
        (pick_at, end)
    }
}
