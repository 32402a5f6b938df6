//! The cell as flat tables, read once from a validated `rmc_engine::Scenario`: what the models
//! of `model.rs` read on every event.

use std::sync::Arc;

use anyhow::{bail, Result};
use rmc_engine::policy::cell_parts;
use rmc_engine::rng::Dist;
use rmc_engine::{RobotId, Scenario, StationId, StationKind, WpType};

/// One move of a robot's action list (CELL-MODEL.md §4), in the engine's order.
#[derive(Clone, Copy, Debug)]
pub struct Act {
    pub from: usize,
    pub to: usize,
    pub ty: usize,
    /// Loaded travel: from the link, or from the positions.
    pub loaded: u64,
    /// A move from one buffer into another.
    pub hop: bool,
}

/// Everything the models need, by index.
#[derive(Debug, Default)]
pub struct Tables {
    /// The scenario itself, for the engine's safety check (`greedy`); `None` only in a
    /// default-built table (never run).
    pub sc: Option<Arc<Scenario>>,
    pub names: Vec<String>,
    pub kind: Vec<StationKind>,
    pub cap: Vec<u32>,
    pub bounded: Vec<bool>,
    /// Robots that serve a link from or to each station, ascending.
    pub robots_at: Vec<Vec<usize>>,
    pub station_ids: Vec<StationId>,
    pub type_ids: Vec<WpType>,
    pub robot_ids: Vec<RobotId>,
    pub acts: Vec<Vec<Act>>,
    /// Empty travel of robot r from station s to the start of its action i:
    /// `empty[r][s * acts[r].len() + i]`.
    pub empty: Vec<Vec<u64>>,
    pub home: Vec<usize>,
    pub pick: Vec<u64>,
    pub place: Vec<u64>,
    pub source: Vec<usize>,
    pub sink: Vec<usize>,
    pub route: Vec<Vec<Vec<usize>>>,
    pub quantity: Vec<u64>,
    pub interval: Vec<Option<u64>>,
    /// Processing time per machine and type.
    pub process: Vec<Vec<Option<Dist>>>,
    /// Whether a machine has a random processing time (and so its own stream).
    pub random: Vec<bool>,
    pub limit_time: u64,
    pub limit_decisions: u64,
    /// Link distances for `greedy`'s buffer-hop rules, in cells with buffer-to-buffer links
    /// (empty in others): `hops[ty][step][s]`, the number of links (allowed for type `ty`
    /// and served by a robot) from station `s` to a machine of route step `step`, or to the
    /// type's sink for the step after the last, passing through buffers only; `u32::MAX`
    /// where none leads there.
    pub hops: Vec<Vec<Vec<u32>>>,
    /// Per station, its part of the cell (`rmc_engine::policy::cell_parts`: `u32::MAX` for
    /// sources and sinks), and how many parts there are (what the parted `greedy` splits
    /// the cell's workpieces by).
    pub part: Vec<u32>,
    pub parts: usize,
}

impl Tables {
    pub fn new(sc: Arc<Scenario>) -> Result<Tables> {
        let station_ids: Vec<StationId> = sc.cell().station_ids().collect();
        let type_ids: Vec<WpType> = sc.type_ids().collect();
        let robot_ids: Vec<RobotId> = sc.robot_ids().collect();
        let n = station_ids.len();
        let kind: Vec<StationKind> = station_ids.iter().map(|&s| sc.station(s).kind).collect();
        let mut acts = Vec::new();
        let mut empty = Vec::new();
        for &r in &robot_ids {
            let robot = sc.robot(r);
            let list: Vec<Act> = robot
                .actions
                .iter()
                .map(|mv| {
                    let l = sc.link(mv.link);
                    let (from, to) = (l.from.index(), l.to.index());
                    Act {
                        from,
                        to,
                        ty: mv.ty.index(),
                        loaded: sc.link_travel(r, mv.link),
                        hop: kind[from] == StationKind::Buffer && kind[to] == StationKind::Buffer,
                    }
                })
                .collect();
            let mut e = Vec::with_capacity(n * list.len());
            for &s in &station_ids {
                for a in &list {
                    e.push(sc.travel(r, s, station_ids[a.from]));
                }
            }
            acts.push(list);
            empty.push(e);
        }
        let process: Vec<Vec<Option<Dist>>> = station_ids
            .iter()
            .map(|&s| type_ids.iter().map(|&t| sc.process_time(s, t).copied()).collect())
            .collect();
        for (i, row) in process.iter().enumerate() {
            if row.iter().flatten().any(|d| matches!(d, Dist::Fixed(0))) {
                bail!(
                    "{}: a processing time of 0 ticks is not modelled by this peer",
                    sc.station(station_ids[i]).name
                );
            }
        }
        let pick: Vec<u64> = robot_ids.iter().map(|&r| sc.robot(r).pick).collect();
        let place: Vec<u64> = robot_ids.iter().map(|&r| sc.robot(r).place).collect();
        if let Some(r) = robot_ids.iter().find(|&&r| sc.robot(r).pick == 0 || sc.robot(r).place == 0) {
            bail!("robot {}: a pick or place of 0 ticks is not modelled by this peer", sc.robot(*r).name);
        }
        let has_hops = acts.iter().flatten().any(|a| a.hop);
        let route: Vec<Vec<Vec<usize>>> = type_ids
            .iter()
            .map(|&t| {
                sc.wp_type(t).route.iter().map(|alts| alts.iter().map(|m| m.index()).collect()).collect()
            })
            .collect();
        let sink: Vec<usize> = type_ids.iter().map(|&t| sc.wp_type(t).sink.index()).collect();
        let hops = if has_hops { link_distances(&kind, &acts, &route, &sink) } else { Vec::new() };
        let part = cell_parts(&sc);
        let parts = part.iter().filter(|&&p| p != u32::MAX).max().map_or(0, |&p| p as usize + 1);
        Ok(Tables {
            names: station_ids.iter().map(|&s| sc.station(s).name.clone()).collect(),
            cap: station_ids.iter().map(|&s| sc.station(s).capacity).collect(),
            bounded: station_ids.iter().map(|&s| sc.station(s).is_bounded()).collect(),
            robots_at: station_ids
                .iter()
                .map(|&s| sc.robots_at(s).iter().map(|r| r.index()).collect())
                .collect(),
            home: robot_ids.iter().map(|&r| sc.robot(r).home.index()).collect(),
            pick,
            place,
            source: type_ids.iter().map(|&t| sc.wp_type(t).source.index()).collect(),
            sink,
            route,
            quantity: type_ids.iter().map(|&t| sc.wp_type(t).quantity).collect(),
            interval: type_ids.iter().map(|&t| sc.wp_type(t).interval).collect(),
            random: process.iter().map(|row| row.iter().flatten().any(|d| d.is_random())).collect(),
            process,
            limit_time: sc.limits().time,
            limit_decisions: sc.limits().decisions,
            hops,
            part,
            parts,
            kind,
            station_ids,
            type_ids,
            robot_ids,
            acts,
            empty,
            sc: Some(sc),
        })
    }

    /// Whether action `i` of robot `r`, a buffer hop of a workpiece at route step `step`,
    /// brings it strictly closer (in links) to its next step.
    #[inline]
    pub fn shortens(&self, r: usize, i: usize, step: u32) -> bool {
        let act = self.acts[r][i];
        let hops = &self.hops[act.ty][step as usize];
        hops[act.to] < hops[act.from]
    }

    /// Empty travel of robot `r` from station `s` to the start of its action `i`.
    #[inline]
    pub fn empty(&self, r: usize, s: usize, i: usize) -> u64 {
        self.empty[r][s * self.acts[r].len() + i]
    }
}

/// [`Tables::hops`]: per type and route step (the last being the sink), a breadth-first search
/// backwards from the step's machines (or the sink) over the robots' moves of the type (each
/// move is a link allowed for the type and served by a robot, and every such link is some
/// robot's move), continued through buffers only.
fn link_distances(
    kind: &[StationKind],
    acts: &[Vec<Act>],
    route: &[Vec<Vec<usize>>],
    sink: &[usize],
) -> Vec<Vec<Vec<u32>>> {
    let n = kind.len();
    let mut into: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for a in acts.iter().flatten() {
        into[a.to].push((a.from, a.ty));
    }
    let mut queue = std::collections::VecDeque::new();
    (0..route.len())
        .map(|ty| {
            (0..=route[ty].len())
                .map(|step| {
                    let mut hops = vec![u32::MAX; n];
                    queue.clear();
                    match route[ty].get(step) {
                        Some(alts) => queue.extend(alts.iter().copied()),
                        None => queue.push_back(sink[ty]),
                    }
                    for &s in &queue {
                        hops[s] = 0;
                    }
                    while let Some(s) = queue.pop_front() {
                        for &(a, t) in &into[s] {
                            if t != ty || hops[a] != u32::MAX {
                                continue;
                            }
                            hops[a] = hops[s] + 1;
                            if kind[a] == StationKind::Buffer {
                                queue.push_back(a);
                            }
                        }
                    }
                    hops
                })
                .collect()
        })
        .collect()
}
