//! The hot flat records: the scenario data that the event loop reads on every event and
//! decision, copied once per `Sim` into a few small arrays so that an event in a large cell
//! touches few cache lines: per station one 128-byte record (its kind, position and fill in
//! its first line, the moves from and to it in its second where they are few), per robot one
//! line with where its actions lie and what planning a move reads, its actions with their ends,
//! route step and loaded ticks, and the robots and actions at each station in flat lists (all
//! of them; a station's record holds a copy of its moves where they fit).

use crate::cell::{Move, RobotId, StationId, StationKind, WpType};
use crate::scenario::Scenario;
use crate::time::Tick;

/// What a feasible move would take: the workpiece's slot (`None` for one still counted at its
/// source), its route step and since when it has waited.
pub(super) type Found = (Option<u32>, u32, Tick);

/// `Act::slot` for a workpiece still counted at its source.
pub(super) const SLOT_SOURCE: u32 = u32::MAX;

/// `Act::step` when the move is never feasible: a machine `to` in no step of the route, a sink
/// not the type's own.
pub(super) const STEP_NEVER: u32 = u32::MAX;
/// `Act::step` when the machine `to` is in several steps of the route: ask the scenario.
pub(super) const STEP_SEVERAL: u32 = u32::MAX - 1;
/// `Act::step` when `to` is a buffer: any step.
pub(super) const STEP_ANY: u32 = u32::MAX - 2;

/// A source with more moves from it than this is *wide*: its moves stay stale (see
/// `Act::from_wide_source`) instead of being marked on every release and take.
pub(super) const WIDE_SOURCE: usize = 64;

/// One entry of a robot's action list: what the feasibility check reads, and the workpiece it
/// last found, in one 32-byte record (two to a cache line), so that re-checking a robot's
/// moves reads one short run of memory.
#[derive(Clone, Copy, Debug)]
#[repr(align(32))]
pub(super) struct Act {
    pub(super) mv: Move,
    pub(super) from: StationId,
    pub(super) to: StationId,
    /// The route step the workpiece must need next for the move to be allowed (CELL-MODEL.md
    /// §4), so that a check does not read `to`'s kind: for a machine `to`, the one step of
    /// `mv.ty` it is in, or `STEP_NEVER` or `STEP_SEVERAL`; for the type's own sink, the route's
    /// length (no step left); `STEP_ANY` for a buffer; `STEP_NEVER` otherwise.
    pub(super) step: u32,
    /// `from`'s kind: what the check reads first, here so that it need not read `from`'s
    /// record to learn which state to look at.
    pub(super) from_kind: StationKind,
    /// `from` is a wide source (more than `WIDE_SOURCE` moves from it). Such a move is checked
    /// afresh each time (an O(1) check): a source that feeds every line of a large cell would
    /// otherwise mark as many moves stale on each take as the cell is wide. The moves from any
    /// other source are marked stale, like those of a machine or buffer, when it changes.
    pub(super) from_wide_source: bool,
    /// `from` and `to` are both buffers (what `fifo` holds back for a workpiece that has just
    /// arrived).
    pub(super) buffer_hop: bool,
    /// `from`'s column and `to`'s row in the robot's travel table (`RobotHot::table`; 0 when
    /// the robot has none).
    pub(super) from_loc: u8,
    pub(super) to_loc: u8,
    /// Where the move is feasible (`Sim::feasible`), the workpiece it would take, as
    /// [`Sim::check_move`] found it (`SLOT_SOURCE` for one not yet created); its step and ready
    /// time are read from it when needed ([`Sim::found`]).
    pub(super) slot: u32,
}

const _: () = assert!(std::mem::size_of::<Act>() == 32);

impl Act {
    /// The workpiece slot its last check found; `None` for one still counted at the source.
    #[inline]
    pub(super) fn slot(&self) -> Option<u32> {
        (self.slot != SLOT_SOURCE).then_some(self.slot)
    }
}

/// A robot with at most this many stations where it can stand idle (its home and its moves'
/// ends) and at most this many where it picks (its moves' starts) has its empty travel times
/// from the first to the second in a table (`RobotHot::table`), instead of computing them (a
/// square root and the rounding of `travel_ticks`) at every move.
pub(super) const TABLE_STATIONS: usize = 16;

/// The most entries all the robots' travel tables may hold together (256 KiB, half the L2 of
/// the machines measured): beyond it the tables would push the cell's state out of the cache
/// (more misses than the two stations' positions that each lookup replaces), and every robot
/// computes its travel instead. The 10,000-station line cell of the scaling bench has 57,120
/// entries (2,856 robots); its tables cost it 0.1 more L2 misses per event in cachegrind and
/// save 34 instructions (BENCHMARKS.md, "scaling").
pub(super) const TABLE_ENTRIES: usize = 1 << 16;

/// Where a robot's travel table lies in `Hot::empty`: `k` columns (0 for no table), the ticks
/// from the robot's `i`-th idle station to its `j`-th pick station at `at + i * k + j`. A row
/// holds a robot's moves from where it stands, in 4-byte entries, so that a large cell's tables
/// take few cache lines.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct TravelTable {
    pub(super) at: u32,
    pub(super) k: u32,
}

/// An action listed at a station as a move from it (`Hot::st_from`): its index in `Sim::acts`,
/// its workpiece type (what the marking of the moves from a station filters by) and its robot
/// (which an event marks dirty).
#[derive(Clone, Copy, Debug)]
pub(super) struct StAct {
    pub(super) act: u32,
    pub(super) ty: WpType,
    pub(super) robot: RobotId,
}

/// An action listed at a station as a move to it (`Hot::st_to`): the marking of the moves to a
/// station takes them all, whatever their type.
#[derive(Clone, Copy, Debug)]
pub(super) struct ToAct {
    pub(super) act: u32,
    pub(super) robot: RobotId,
}

/// The most moves from a station, and the most moves to it, that its record holds itself.
pub(super) const INLINE: usize = 3;

/// `Lists::n_from` and `Lists::n_to` of a station whose lists do not fit its record.
const OUT_OF_LINE: u8 = u8::MAX;

/// A station's moves from and to it, where there are at most `INLINE` of each, in one cache
/// line: what the marking reads.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub(super) struct Lists {
    /// How many of `from` and `to` are listed (both `OUT_OF_LINE`: see the station's runs
    /// instead).
    pub(super) n_from: u8,
    pub(super) n_to: u8,
    pub(super) from: [StAct; INLINE],
    pub(super) to: [ToAct; INLINE],
}

const _: () = assert!(std::mem::size_of::<Lists>() == 64);

/// Everything an event or a feasibility check reads of a station, in one 128-byte record (two
/// cache lines, side by side): its kind and position, its contents and reservations against
/// its capacity (the one part that changes, kept by the handlers), its runs of
/// `Hot::st_robots`, `Hot::st_from` and `Hot::st_to`, and in its second line its moves from and
/// to it where they are few ([`Lists`]). In a cell of thousands of stations an event reaches
/// its stations on lines that no recent event touched: two lines each at most, not one per
/// array.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub(super) struct Station {
    pub(super) pos: (f64, f64),
    /// Workpieces physically there (machines and buffers).
    pub(super) occ: u32,
    /// Capacity reserved by robots on their way there.
    pub(super) reserved: u32,
    /// The capacity (`u32::MAX` for sources and sinks).
    pub(super) cap: u32,
    pub(super) robots: u32,
    pub(super) robots_end: u32,
    /// The moves from it: `Hot::st_from[from..from_end]`; to it: `Hot::st_to[to..to_end]`.
    pub(super) from: u32,
    pub(super) from_end: u32,
    pub(super) to: u32,
    pub(super) to_end: u32,
    pub(super) kind: StationKind,
    pub(super) lists: Lists,
}

const _: () = assert!(std::mem::size_of::<Station>() == 128);
const _: () = assert!(std::mem::offset_of!(Station, lists) == 64);

/// The scenario's data that the event loop reads on every event and decision, flattened into
/// a few small arrays. The petgraph nodes and edges hold names and lists and lie scattered;
/// in a cell of thousands of stations each touch of one is a cache miss.
#[derive(Clone, Debug)]
pub(super) struct Hot {
    /// Per station: its kind, position, fill and runs (the fill is the handlers' to keep).
    pub(super) st: Vec<Station>,
    /// Loaded travel ticks of each action's robot along its link (`Sim::acts` order; read when
    /// a move starts).
    pub(super) loaded: Vec<Tick>,
    /// The robots serving a link at each station, ascending.
    pub(super) st_robots: Vec<RobotId>,
    /// The actions from each station (but the moves from a wide source), station by station.
    pub(super) st_from: Vec<StAct>,
    /// The actions to each station, station by station.
    pub(super) st_to: Vec<ToAct>,
    /// Where each robot's actions lie and what planning a move reads of it, in one record.
    pub(super) robot: Vec<RobotHot>,
    /// The travel tables' ticks.
    pub(super) empty: Vec<u32>,
}

/// Where a robot's actions lie in `Sim::acts` (`acts[0]..acts[1]`, both ends in one entry: one
/// bounds check), and its times and travel table, what `Sim::plan` reads of it: one line, which
/// a decision reads when it re-checks the robot's moves and again when it plans the move.
#[derive(Clone, Copy, Debug)]
#[repr(align(64))]
pub(super) struct RobotHot {
    pub(super) acts: [u32; 2],
    pub(super) pick: Tick,
    pub(super) place: Tick,
    pub(super) speed: f64,
    pub(super) table: TravelTable,
}

impl Hot {
    /// The flat data, and every robot's action list, concatenated in robot order.
    pub(super) fn new(sc: &Scenario) -> (Hot, Vec<Act>) {
        let mut acts = Vec::new();
        let mut loaded = Vec::new();
        let mut act_at = Vec::new();
        for r in sc.robot_ids() {
            let start = acts.len() as u32;
            for &mv in &sc.robot(r).actions {
                let link = sc.link(mv.link);
                let link_to_machine = sc.station(link.to).kind == StationKind::Machine;
                let steps: Vec<usize> = (0..sc.wp_type(mv.ty).route.len())
                    .filter(|&j| link_to_machine && super::next_step(sc, link.to, mv.ty, j as u32).is_some())
                    .collect();
                let def = sc.wp_type(mv.ty);
                let step = match (sc.station(link.to).kind, steps.as_slice()) {
                    (StationKind::Machine, []) => STEP_NEVER,
                    (StationKind::Machine, [j]) => *j as u32,
                    (StationKind::Machine, _) => STEP_SEVERAL,
                    (StationKind::Buffer, _) => STEP_ANY,
                    (StationKind::Sink, _) if link.to == def.sink => def.route.len() as u32,
                    (StationKind::Sink | StationKind::Source, _) => STEP_NEVER,
                };
                acts.push(Act {
                    mv,
                    from: link.from,
                    to: link.to,
                    step,
                    from_kind: sc.station(link.from).kind,
                    from_wide_source: false,
                    buffer_hop: sc.station(link.from).kind == StationKind::Buffer
                        && sc.station(link.to).kind == StationKind::Buffer,
                    from_loc: 0,
                    to_loc: 0,
                    slot: SLOT_SOURCE,
                });
                loaded.push(sc.link_travel(r, mv.link));
            }
            act_at.push([start, acts.len() as u32]);
        }
        let robot_of: Vec<RobotId> =
            sc.robot_ids().flat_map(|r| std::iter::repeat_n(r, sc.robot(r).actions.len())).collect();
        let mut moves_from = vec![0usize; sc.cell.station_count()];
        for a in &acts {
            moves_from[a.from.index()] += 1;
        }
        for a in &mut acts {
            a.from_wide_source =
                sc.station(a.from).kind == StationKind::Source && moves_from[a.from.index()] > WIDE_SOURCE;
        }
        let (mut from_station, mut to_station) =
            (vec![Vec::new(); sc.cell.station_count()], vec![Vec::new(); sc.cell.station_count()]);
        for (i, a) in acts.iter().enumerate() {
            // A wide source's moves are not listed at it: they are never marked.
            if !a.from_wide_source {
                from_station[a.from.index()].push(StAct { act: i as u32, ty: a.mv.ty, robot: robot_of[i] });
            }
            to_station[a.to.index()].push(ToAct { act: i as u32, robot: robot_of[i] });
        }
        let (mut st_robots, mut st_from, mut st_to) = (Vec::new(), Vec::new(), Vec::new());
        let mut st = Vec::new();
        for ((s, from), to) in sc.cell.station_ids().zip(&from_station).zip(&to_station) {
            let (robots, from_at, to_at) = (st_robots.len() as u32, st_from.len() as u32, st_to.len() as u32);
            st_robots.extend_from_slice(sc.robots_at(s));
            st_from.extend_from_slice(from);
            st_to.extend_from_slice(to);
            let mut lists = Lists {
                n_from: OUT_OF_LINE,
                n_to: OUT_OF_LINE,
                from: [StAct { act: 0, ty: WpType(0), robot: RobotId(0) }; INLINE],
                to: [ToAct { act: 0, robot: RobotId(0) }; INLINE],
            };
            if from.len() <= INLINE && to.len() <= INLINE {
                (lists.n_from, lists.n_to) = (from.len() as u8, to.len() as u8);
                lists.from[..from.len()].copy_from_slice(from);
                lists.to[..to.len()].copy_from_slice(to);
            }
            let def = sc.station(s);
            st.push(Station {
                pos: def.pos,
                occ: 0,
                reserved: 0,
                cap: if def.is_bounded() { def.capacity } else { u32::MAX },
                robots,
                robots_end: st_robots.len() as u32,
                from: from_at,
                from_end: st_from.len() as u32,
                to: to_at,
                to_end: st_to.len() as u32,
                kind: def.kind,
                lists,
            });
        }
        // Each robot's idle stations (its home first, so that a robot at home is in row 0) and
        // pick stations, and the travel table from the first to the second where they are few
        // and every time fits an entry.
        let mut travel_table = Vec::new();
        let mut empty = Vec::new();
        for r in sc.robot_ids() {
            let range = act_at[r.index()][0] as usize..act_at[r.index()][1] as usize;
            let (mut rows, mut cols) = (vec![sc.robot(r).home], Vec::new());
            for a in &acts[range.clone()] {
                if !rows.contains(&a.to) {
                    rows.push(a.to);
                }
                if !cols.contains(&a.from) {
                    cols.push(a.from);
                }
                if rows.len() > TABLE_STATIONS || cols.len() > TABLE_STATIONS {
                    break;
                }
            }
            let ticks: Vec<Option<u32>> = rows
                .iter()
                .flat_map(|&i| cols.iter().map(move |&j| u32::try_from(sc.travel(r, i, j)).ok()))
                .collect();
            if rows.len() > TABLE_STATIONS || cols.len() > TABLE_STATIONS || ticks.iter().any(Option::is_none)
            {
                travel_table.push(TravelTable::default());
                continue;
            }
            let at = |list: &[StationId], s: StationId| list.iter().position(|&x| x == s).unwrap_or(0) as u8;
            for a in &mut acts[range] {
                (a.from_loc, a.to_loc) = (at(&cols, a.from), at(&rows, a.to));
            }
            travel_table.push(TravelTable { at: empty.len() as u32, k: cols.len() as u32 });
            empty.extend(ticks.into_iter().flatten());
        }
        if empty.len() > TABLE_ENTRIES {
            travel_table.fill(TravelTable::default());
            empty = Vec::new();
        }
        let hot = Hot {
            st,
            loaded,
            st_robots,
            st_from,
            st_to,
            robot: sc
                .robots
                .iter()
                .zip(travel_table)
                .zip(act_at)
                .map(|((r, table), acts)| RobotHot {
                    acts,
                    pick: r.pick,
                    place: r.place,
                    speed: r.speed,
                    table,
                })
                .collect(),
            empty,
        };
        (hot, acts)
    }

    /// Robot `r`'s actions as a range of `acts`.
    #[inline]
    pub(super) fn range(&self, r: RobotId) -> std::ops::Range<usize> {
        let [start, end] = self.robot[r.index()].acts;
        start as usize..end as usize
    }

    /// Station `s`'s kind.
    #[inline]
    pub(super) fn kind(&self, s: StationId) -> StationKind {
        self.st[s.index()].kind
    }

    /// Whether the station limits its contents (a machine or a buffer).
    #[inline]
    pub(super) fn bounded(&self, s: StationId) -> bool {
        matches!(self.st[s.index()].kind, StationKind::Machine | StationKind::Buffer)
    }

    /// The actions from station `s` (none listed for a wide source): from its record where
    /// they fit.
    #[inline(always)]
    pub(super) fn acts_from(&self, s: StationId) -> &[StAct] {
        let r = &self.st[s.index()];
        match r.lists.from.get(..usize::from(r.lists.n_from)) {
            Some(inline) => inline,
            None => &self.st_from[r.from as usize..r.from_end as usize],
        }
    }

    /// The actions to station `s`: from its record where they fit.
    #[inline(always)]
    pub(super) fn acts_to(&self, s: StationId) -> &[ToAct] {
        let r = &self.st[s.index()];
        match r.lists.to.get(..usize::from(r.lists.n_to)) {
            Some(inline) => inline,
            None => &self.st_to[r.to as usize..r.to_end as usize],
        }
    }

    #[inline]
    pub(super) fn robots_at(&self, s: StationId) -> &[RobotId] {
        let r = &self.st[s.index()];
        &self.st_robots[r.robots as usize..r.robots_end as usize]
    }

    /// Empty travel ticks, exactly as [`Scenario::travel`].
    #[inline]
    pub(super) fn travel(&self, r: RobotId, a: StationId, b: StationId) -> Tick {
        if a == b {
            return 0;
        }
        crate::scenario::travel_ticks(
            self.st[a.index()].pos,
            self.st[b.index()].pos,
            self.robot[r.index()].speed,
        )
    }
}
