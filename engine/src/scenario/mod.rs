//! Scenarios: a RON file is parsed into `*Spec` structs, then validated into a [`Scenario`], the
//! only form the engine runs.

mod error;
mod span;
pub mod spec;
pub mod syntax;
pub mod text;
mod validate;

use std::collections::HashMap;

pub use error::{ErrorKind, ScenarioError, ScenarioErrors};
pub use span::{Pos, Seg};
pub use spec::ScenarioSpec;

use crate::cell::{Cell, Link, LinkId, Robot, RobotId, Station, StationId, WpType, WpTypeDef};
use crate::reward::RewardSpec;
use crate::rng::Dist;
use crate::time::Tick;

/// Default truncation: 24 hours of simulated time.
pub const DEFAULT_TIME_LIMIT: Tick = 24 * 3600 * 1000;
/// Default truncation: one million decisions.
pub const DEFAULT_DECISION_LIMIT: u64 = 1_000_000;

/// The most workpieces of one type a source may hold: 10^15, far beyond any cell (a part a
/// millisecond for 30 years is 10^12), and small enough that the quantities of a million types
/// add up without overflow. Workpieces at a source are counters, so a large quantity costs no
/// memory.
pub const MAX_QUANTITY: u64 = 1_000_000_000_000_000;

/// Ticks to travel from `pa` to `pb` (millimetres) at `speed` (mm/s): `ceil(euclid / speed)`,
/// exact where the quotient is a whole number of ticks (CELL-MODEL.md §9).
/// The one place this is computed, so that every caller gets the same float operations.
///
/// The float quotient carries the rounding of the inputs themselves (a decimal such as 250.7
/// has no exact binary form, so 650.7 − 250.7 is 400.00000000000006) and of the subtraction,
/// square root, product and division: a few units in the last place of the largest
/// coordinate, scaled to ticks, plus a few of the quotient. A quotient within eight times that
/// bound above a whole tick is taken as that tick; anything further above rounds up. The
/// tolerance is far below any distance a file can mean (at most 2e-3 ticks at the ±1e9 mm
/// bound and 1 mm/s, about 2e-12 ticks on a 1 m platform), so a true near-miss still takes the
/// extra tick. Integer micrometres would be exact too, but would round positions and speeds a
/// file may give more finely.
#[inline]
pub(crate) fn travel_ticks(pa: (f64, f64), pb: (f64, f64), speed: f64) -> Tick {
    let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
    let dist = (dx * dx + dy * dy).sqrt();
    let x = dist * 1000.0 / speed;
    let scale = pa.0.abs().max(pa.1.abs()).max(pb.0.abs()).max(pb.1.abs());
    let tol = 8.0 * f64::EPSILON * (x + scale * 1000.0 / speed);
    // `x.ceil() as Tick` without the call to `ceil` that baseline x86-64 (no SSE4.1) makes:
    // for every non-negative x (and NaN, and infinity) both give the same tick, except that a
    // fraction within `tol` of the tick below is dropped.
    let t = x as Tick;
    if x - t as f64 > tol {
        t.saturating_add(1)
    } else {
        t
    }
}

/// The longest time limit a scenario may give: 1e9 s, in ticks.
pub const MAX_TIME_LIMIT: Tick = 1_000_000_000_000;

/// Where the value at `path` (from the document's root: `[Field("types"), Index(1)]` for
/// `types[1]`) starts in the RON text `src`, or its deepest ancestor that `src` holds; `None`
/// when `src` holds no value at all. For messages about files that `ron` accepted, which keeps
/// no positions: validation uses it for scenarios, and the learners for training configs.
pub fn locate(src: &str, path: &[Seg]) -> Option<Pos> {
    span::Locator::new(src).locate(path)
}

/// When an episode is truncated. A [`Scenario`] holds only limits that
/// [`Scenario::with_limits`] accepts: both at least 1, the time at most [`MAX_TIME_LIMIT`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    pub time: Tick,
    pub decisions: u64,
}

/// A validated cell and its workload: everything the engine needs, nothing it must check again.
///
/// The fields are private beside the indexes derived from them: read them through the
/// accessors, and change a validated scenario only through the checked `with_*` methods.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub(crate) name: String,
    pub(crate) description: Option<String>,
    pub(crate) cell: Cell,
    pub(crate) robots: Vec<Robot>,
    pub(crate) types: Vec<WpTypeDef>,
    pub(crate) limits: Limits,
    pub(crate) reward: RewardSpec,
    /// Processing time per (station, type): `process[station * types + type]`.
    process: Vec<Option<Dist>>,
    /// For each station, the robots with a link from or to it, ascending.
    station_robots: Vec<Vec<RobotId>>,
    /// For each link, `(robot, loaded travel ticks)` for every robot that serves it.
    link_ticks: Vec<Vec<(RobotId, Tick)>>,
    /// For each (machine, type), `route_steps[machine * types + type]`: the route steps of the
    /// type that list the machine, ascending. A feasibility check asks this instead of scanning
    /// a step's alternatives, which grow with the cell in a flexible job shop.
    route_steps: Vec<Vec<u32>>,
}

impl Scenario {
    /// Parses and validates RON text. `file` names the source in error messages.
    pub fn from_ron(src: &str, file: &str) -> Result<Scenario, ScenarioErrors> {
        validate::from_ron(src, file)
    }

    /// Validates an already-deserialized spec (errors carry no positions).
    pub fn from_spec(spec: &ScenarioSpec, file: &str) -> Result<Scenario, ScenarioErrors> {
        validate::from_spec(spec, file, None)
    }

    /// The same cell with every type's source quantity (and so the episode target) set to `n`,
    /// clamped to `1..=MAX_QUANTITY`.
    pub fn with_target(&self, n: u64) -> Scenario {
        let mut s = self.clone();
        for t in &mut s.types {
            t.quantity = n.clamp(1, MAX_QUANTITY);
        }
        s
    }

    /// The same cell with other truncation limits, or an error (one, named by the scenario's
    /// name) if a limit is 0 or the time limit exceeds [`MAX_TIME_LIMIT`]: the bounds that
    /// validation gives a file's `limits`.
    pub fn with_limits(&self, limits: Limits) -> Result<Scenario, ScenarioErrors> {
        let reason = if limits.time == 0 {
            Some(("time limit", limits.time, "the time limit must be > 0"))
        } else if limits.time > MAX_TIME_LIMIT {
            Some(("time limit", limits.time, "larger than the 1e12 ticks (1e9 s) a scenario may give"))
        } else if limits.decisions == 0 {
            Some(("decision limit", 0, "the decision limit must be > 0"))
        } else {
            None
        };
        if let Some((what, value, reason)) = reason {
            let kind = ErrorKind::BadNumber { what: what.into(), value: value as f64, reason };
            return Err(ScenarioErrors(vec![ScenarioError { file: self.name.clone(), pos: None, kind }]));
        }
        let mut s = self.clone();
        s.limits = limits;
        Ok(s)
    }

    /// The scenario's name, as its file gives it.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file's description, if it gives one.
    pub fn description(&self) -> Option<&str> {
        self.description.as_deref()
    }

    /// The cell graph: stations and links.
    pub fn cell(&self) -> &Cell {
        &self.cell
    }

    /// The robots, in scenario order (index = [`RobotId::index`]).
    pub fn robots(&self) -> &[Robot] {
        &self.robots
    }

    /// The workpiece types, in scenario order (index = [`WpType::index`]).
    pub fn types(&self) -> &[WpTypeDef] {
        &self.types
    }

    /// When an episode is truncated.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// The extrinsic reward the file gives.
    pub fn reward(&self) -> &RewardSpec {
        &self.reward
    }

    pub fn station(&self, id: StationId) -> &Station {
        self.cell.station(id)
    }

    pub fn link(&self, id: LinkId) -> &Link {
        self.cell.link(id)
    }

    pub fn robot(&self, id: RobotId) -> &Robot {
        &self.robots[id.index()]
    }

    pub fn wp_type(&self, id: WpType) -> &WpTypeDef {
        &self.types[id.index()]
    }

    /// The robot at `index` in scenario order, if there is one.
    pub fn robot_id(&self, index: usize) -> Option<RobotId> {
        (index < self.robots.len()).then_some(RobotId(index as u32))
    }

    /// The workpiece type at `index` in scenario order, if there is one.
    pub fn type_id(&self, index: usize) -> Option<WpType> {
        (index < self.types.len()).then_some(WpType(index as u32))
    }

    pub fn robot_ids(&self) -> impl ExactSizeIterator<Item = RobotId> {
        (0..self.robots.len() as u32).map(RobotId)
    }

    pub fn type_ids(&self) -> impl ExactSizeIterator<Item = WpType> {
        (0..self.types.len() as u32).map(WpType)
    }

    /// The processing time of `ty` on `machine`, if the scenario gives one.
    pub fn process_time(&self, machine: StationId, ty: WpType) -> Option<&Dist> {
        self.process[machine.index() * self.types.len() + ty.index()].as_ref()
    }

    /// Whether `machine` is one of the alternatives of route step `step` of `ty`.
    #[inline]
    pub fn is_route_step(&self, machine: StationId, ty: WpType, step: usize) -> bool {
        self.route_steps[machine.index() * self.types.len() + ty.index()].iter().any(|&s| s as usize == step)
    }

    /// Fills the index behind [`Scenario::is_route_step`] from the types' routes.
    fn index_routes(&mut self) {
        let n_types = self.types.len();
        let mut steps = vec![Vec::new(); self.cell.station_count() * n_types];
        for (t, def) in self.types.iter().enumerate() {
            for (j, alts) in def.route.iter().enumerate() {
                for m in alts {
                    let v: &mut Vec<u32> = &mut steps[m.index() * n_types + t];
                    if v.last() != Some(&(j as u32)) {
                        v.push(j as u32);
                    }
                }
            }
        }
        self.route_steps = steps;
    }

    /// Robots that serve a link from or to `station`, ascending.
    pub fn robots_at(&self, station: StationId) -> &[RobotId] {
        &self.station_robots[station.index()]
    }

    /// Empty travel ticks for robot `r` from `a` to `b`: `ceil(euclid(a, b) / speed)`.
    #[inline]
    pub fn travel(&self, r: RobotId, a: StationId, b: StationId) -> Tick {
        if a == b {
            return 0;
        }
        travel_ticks(self.station(a).pos, self.station(b).pos, self.robot(r).speed)
    }

    /// Loaded travel ticks for robot `r` along `link`: its override if any, else by positions.
    #[inline]
    pub fn link_travel(&self, r: RobotId, link: LinkId) -> Tick {
        match self.link_ticks[link.index()].iter().find(|(rr, _)| *rr == r) {
            Some(&(_, t)) => t,
            None => {
                let l = self.link(link);
                self.travel(r, l.from, l.to)
            }
        }
    }

    /// Per-robot loaded travel ticks of a link, for reports.
    pub fn link_ticks(&self, link: LinkId) -> &[(RobotId, Tick)] {
        &self.link_ticks[link.index()]
    }

    /// The id of each station by name.
    pub fn station_names(&self) -> HashMap<&str, StationId> {
        self.cell.station_ids().map(|id| (self.station(id).name.as_str(), id)).collect()
    }

    /// The workpieces of every type together (saturating, though validation keeps the sum of
    /// up to a million types in range).
    pub fn total_quantity(&self) -> u64 {
        self.types.iter().fold(0u64, |a, t| a.saturating_add(t.quantity))
    }

    /// The most actions any robot has (the width of a shared action head).
    pub fn max_actions(&self) -> usize {
        self.robots.iter().map(|r| r.actions.len()).max().unwrap_or(0)
    }

    /// Whether any processing time is random.
    pub fn is_stochastic(&self) -> bool {
        self.process.iter().flatten().any(Dist::is_random)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_by_index_are_checked() {
        let src = include_str!("../../../scenarios/srmc.ron");
        let sc = Scenario::from_ron(src, "srmc.ron").unwrap();
        assert_eq!(sc.robot_id(1).map(|r| sc.robot(r).name.as_str()), Some("irb1400"));
        assert_eq!(sc.robot_id(2), None);
        assert_eq!(sc.type_id(1).map(|t| sc.wp_type(t).name.as_str()), Some("WP2"));
        assert_eq!(sc.type_id(2), None);
        assert_eq!(sc.cell().station_id(5).map(|s| sc.station(s).name.as_str()), Some("OB"));
        assert_eq!(sc.cell().station_id(6), None);
        let last = sc.cell().link_id(7).map(|l| sc.link(l)).map(|l| (l.from.index(), l.to.index()));
        assert_eq!(last, Some((4, 5)), "M3 -> OB");
        assert_eq!(sc.cell().link_id(8), None);
        for (i, r) in sc.robot_ids().enumerate() {
            assert_eq!(sc.robot_id(i), Some(r));
            assert_eq!(r.index(), i);
        }
    }

    #[test]
    fn with_limits_checks_what_validation_checks() {
        let src = include_str!("../../../scenarios/srmc.ron");
        let sc = Scenario::from_ron(src, "srmc.ron").unwrap();
        assert_eq!(sc.limits(), Limits { time: 7_200_000, decisions: 100_000 });
        let ok = sc.with_limits(Limits { time: MAX_TIME_LIMIT, decisions: 1 }).unwrap();
        assert_eq!(ok.limits(), Limits { time: MAX_TIME_LIMIT, decisions: 1 });
        assert_eq!(ok.name(), "srmc");
        assert_eq!(sc.limits().time, 7_200_000, "the original is unchanged");
        let msg = |l| sc.with_limits(l).unwrap_err().to_string();
        assert_eq!(
            msg(Limits { time: 0, decisions: 1 }),
            "srmc: time limit is 0: the time limit must be > 0"
        );
        assert_eq!(
            msg(Limits { time: 1, decisions: 0 }),
            "srmc: decision limit is 0: the decision limit must be > 0"
        );
        assert_eq!(
            msg(Limits { time: MAX_TIME_LIMIT + 1, decisions: 1 }),
            "srmc: time limit is 1000000000001: larger than the 1e12 ticks (1e9 s) a scenario may give"
        );
    }

    /// The exact tick count for whole-micrometre positions and a whole mm/s speed: the least
    /// `t` with `t * speed >= euclid` in micrometres, in integers.
    fn exact(pa: (i64, i64), pb: (i64, i64), speed: u64) -> Tick {
        let (dx, dy) = ((pb.0 - pa.0) as i128, (pb.1 - pa.1) as i128);
        let d2 = (dx * dx + dy * dy) as u128;
        let v = speed as u128;
        let mut t = ((d2 as f64).sqrt() / speed as f64) as u128;
        while (t * v) * (t * v) < d2 {
            t += 1;
        }
        while t > 0 && ((t - 1) * v) * ((t - 1) * v) >= d2 {
            t -= 1;
        }
        t as Tick
    }

    fn mm(p: (i64, i64)) -> (f64, f64) {
        (p.0 as f64 / 1000.0, p.1 as f64 / 1000.0)
    }

    #[test]
    fn whole_ticks_are_exact() {
        // The case of issue 9: 400.0 mm at 1000 mm/s between decimals with no binary form.
        assert_eq!(travel_ticks((250.7, 0.0), (650.7, 0.0), 1000.0), 400);
        assert_eq!(travel_ticks((650.7, 0.0), (250.7, 0.0), 1000.0), 400);
        // A 3-4-5 triangle off the grid: 500 mm at 500 mm/s.
        assert_eq!(travel_ticks((0.1, 0.2), (300.1, 400.2), 500.0), 1000);
        // A speed with no binary form over its own distance: one second.
        assert_eq!(travel_ticks((0.0, 0.3), (333.3, 0.3), 333.3), 1000);
        assert_eq!(travel_ticks((1.5, 2.5), (1.5, 2.5), 700.0), 0);
    }

    #[test]
    fn near_misses_still_round_up() {
        assert_eq!(travel_ticks((250.7, 0.0), (650.701, 0.0), 1000.0), 401);
        assert_eq!(travel_ticks((250.7, 0.0), (650.700001, 0.0), 1000.0), 401);
        assert_eq!(travel_ticks((250.7, 0.0), (650.7000001, 0.0), 1000.0), 401);
        assert_eq!(travel_ticks((250.7, 0.0), (650.699, 0.0), 1000.0), 400);
        // Far from the origin the inputs are coarser, but a micrometre is still seen.
        assert_eq!(travel_ticks((1e8, 0.0), (1e8 + 400.001, 0.0), 1000.0), 401);
        assert_eq!(travel_ticks((1e8 + 0.7, 0.0), (1e8 + 400.7, 0.0), 1000.0), 400);
    }

    #[test]
    fn agrees_with_integer_micrometres() {
        // Positions on a 0.1 mm grid (decimals with no binary form), integer speeds: every
        // pair of a small grid against the exact integer answer.
        let coords: Vec<i64> = (0..40).map(|k| 250_700 + k * 100_100).collect();
        for &speed in &[1u64, 7, 100, 333, 500, 1000, 1234] {
            for (i, &x0) in coords.iter().enumerate() {
                for &x1 in &coords[i..] {
                    for &y in &[0i64, 300_300, 400_400] {
                        let (a, b) = ((x0, 100), (x1, 100 + y));
                        assert_eq!(
                            travel_ticks(mm(a), mm(b), speed as f64),
                            exact(a, b, speed),
                            "{a:?} -> {b:?} at {speed} mm/s"
                        );
                    }
                }
            }
        }
    }
}
