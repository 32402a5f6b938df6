//! Validation: `ScenarioSpec` in, a checked `Scenario` or every error found out. Never panics.

use std::collections::{HashMap, HashSet, VecDeque};

use ron::extensions::Extensions;
use ron::Options;

use super::error::{ErrorKind, ScenarioError, ScenarioErrors};
use super::span::{Locator, Path, Pos, Seg};
use super::spec::{DistSpec, ScenarioSpec, StationKindSpec};
use super::text::is_unprintable;
use super::{Limits, Scenario, DEFAULT_DECISION_LIMIT, DEFAULT_TIME_LIMIT, MAX_QUANTITY};
use crate::cell::{Cell, Link, Move, Robot, RobotId, Station, StationId, StationKind, WpType, WpTypeDef};
use crate::rng::Dist;
use crate::time::{seconds_to_ticks, Tick, MAX_SECONDS};

/// The RON options every file is read with: `Some(..)` may be left out around optional values.
pub fn ron_options() -> Options {
    Options::default().with_default_extension(Extensions::IMPLICIT_SOME)
}

pub(super) fn from_ron(src: &str, file: &str) -> Result<Scenario, ScenarioErrors> {
    let spec: ScenarioSpec = ron_options().from_str(src).map_err(|e| {
        ScenarioErrors(vec![ScenarioError {
            file: file.to_owned(),
            pos: Some(Pos { line: e.span.start.line, col: e.span.start.col }),
            kind: ErrorKind::Syntax(super::syntax::describe(&e, src, super::syntax::SCENARIO_WORDS)),
        }])
    })?;
    from_spec(&spec, file, Some(&Locator::new(src)))
}

/// Collects errors with their paths; positions are resolved at the end.
struct Check<'a> {
    file: &'a str,
    errors: Vec<(Path, ErrorKind)>,
}

impl Check<'_> {
    fn err(&mut self, path: Path, kind: ErrorKind) {
        self.errors.push((path, kind));
    }

    /// Seconds to ticks, or an error at `path`.
    fn duration(&mut self, path: Path, what: String, secs: f64) -> Option<Tick> {
        let r = seconds_to_ticks(secs);
        if r.is_none() {
            let reason = if secs.is_nan() {
                "not a number"
            } else if secs.is_infinite() {
                "not finite"
            } else if secs < 0.0 {
                "durations must not be negative"
            } else {
                "larger than the 1e9 s a scenario may give"
            };
            self.err(path, ErrorKind::BadNumber { what, value: secs, reason });
        }
        r
    }
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(!ca.eq_ignore_ascii_case(cb));
            cur.push(sub.min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The closest known name, if it is close enough to be a typo.
pub(super) fn did_you_mean<'a>(name: &str, known: impl Iterator<Item = &'a str>) -> Option<String> {
    let limit = (name.chars().count().div_ceil(3)).clamp(1, 3);
    known
        .map(|k| (levenshtein(name, k), k))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k.to_owned())
}

/// Names of one kind of entity, with their ids.
struct Names<'a> {
    what: &'static str,
    ids: HashMap<&'a str, u32>,
    order: Vec<&'a str>,
}

impl<'a> Names<'a> {
    fn build(
        ck: &mut Check,
        what: &'static str,
        names: impl Iterator<Item = &'a str>,
        path: impl Fn(usize) -> Path,
    ) -> Names<'a> {
        let mut ids = HashMap::new();
        let mut order = Vec::new();
        for (i, n) in names.enumerate() {
            if let Some(c) = n.chars().find(|&c| is_unprintable(c)) {
                // Still registered, so that its uses do not each report an unknown name.
                ck.err(
                    path(i),
                    ErrorKind::Unprintable {
                        what: format!("{what} name"),
                        name: n.to_owned(),
                        code: c as u32,
                    },
                );
            }
            if n.trim().is_empty() {
                ck.err(path(i), ErrorKind::Empty { what: format!("{what} name") });
            } else if ids.contains_key(n) {
                ck.err(path(i), ErrorKind::DuplicateName { what, name: n.to_owned() });
            } else {
                ids.insert(n, i as u32);
            }
            order.push(n);
        }
        Names { what, ids, order }
    }

    fn get(&self, ck: &mut Check, name: &str, path: Path) -> Option<u32> {
        let r = self.ids.get(name).copied();
        if r.is_none() {
            let suggestion = did_you_mean(name, self.order.iter().copied());
            ck.err(path, ErrorKind::UnknownName { what: self.what, name: name.to_owned(), suggestion });
        }
        r
    }
}

fn p(segs: &[Seg]) -> Path {
    segs.to_vec()
}

fn kind_of(k: &StationKindSpec) -> StationKind {
    match k {
        StationKindSpec::Source => StationKind::Source,
        StationKindSpec::Machine => StationKind::Machine,
        StationKindSpec::Buffer { .. } => StationKind::Buffer,
        StationKindSpec::Sink => StationKind::Sink,
    }
}

fn dist(ck: &mut Check, path: Path, what: &str, d: &DistSpec) -> Option<Dist> {
    let mut ticks = |i: usize, name: &str, v: f64| {
        ck.duration(
            {
                let mut q = path.clone();
                q.push(Seg::Index(i));
                q
            },
            format!("{what}: {name}"),
            v,
        )
        .map(|t| t as f64)
    };
    let out = match *d {
        DistSpec::Fixed(s) => Dist::Fixed(ticks(0, "Fixed time", s)? as Tick),
        DistSpec::Uniform(a, b) => {
            let (a, b) = (ticks(0, "Uniform low", a), ticks(1, "Uniform high", b));
            let (a, b) = (a?, b?);
            if a > b {
                ck.err(
                    path,
                    ErrorKind::BadNumber {
                        what: format!("{what}: Uniform low"),
                        value: a / 1000.0,
                        reason: "the low bound exceeds the high bound",
                    },
                );
                return None;
            }
            Dist::Uniform(a, b)
        }
        DistSpec::Triangular(a, m, b) => {
            let (a, m, b) = (
                ticks(0, "Triangular low", a),
                ticks(1, "Triangular mode", m),
                ticks(2, "Triangular high", b),
            );
            let (a, m, b) = (a?, m?, b?);
            if !(a <= m && m <= b) {
                ck.err(
                    path,
                    ErrorKind::BadNumber {
                        what: format!("{what}: Triangular mode"),
                        value: m / 1000.0,
                        reason: "Triangular(low, mode, high) needs low <= mode <= high",
                    },
                );
                return None;
            }
            Dist::Triangular(a, m, b)
        }
        DistSpec::Normal(mean, sd) => {
            let (mean, sd) = (ticks(0, "Normal mean", mean), ticks(1, "Normal sd", sd));
            Dist::Normal(mean?, sd?)
        }
        DistSpec::Exponential(mean) => Dist::Exponential(ticks(0, "Exponential mean", mean)?),
    };
    Some(out)
}

pub(super) fn from_spec(
    spec: &ScenarioSpec,
    file: &str,
    loc: Option<&Locator>,
) -> Result<Scenario, ScenarioErrors> {
    let mut ck = Check { file, errors: Vec::new() };
    let scenario = build(&mut ck, spec);
    if ck.errors.is_empty() {
        if let Some(s) = scenario {
            return Ok(s);
        }
    }
    let file = ck.file.to_owned();
    let mut errs: Vec<ScenarioError> = ck
        .errors
        .into_iter()
        .map(|(path, kind)| ScenarioError {
            file: file.clone(),
            pos: loc.and_then(|l| l.locate(&path)),
            kind,
        })
        .collect();
    // Report in file order; errors without a position last. The sort is stable.
    errs.sort_by_key(|e| e.pos.map(|p| (0, p.line, p.col)).unwrap_or((1, 0, 0)));
    errs.dedup();
    Err(ScenarioErrors(errs))
}

fn build(ck: &mut Check, spec: &ScenarioSpec) -> Option<Scenario> {
    use Seg::{Field as F, Index as I};

    if spec.name.trim().is_empty() {
        ck.err(p(&[F("name")]), ErrorKind::Empty { what: "scenario name".into() });
    }
    if let Some(c) = spec.name.chars().find(|&c| is_unprintable(c)) {
        ck.err(
            p(&[F("name")]),
            ErrorKind::Unprintable { what: "scenario name".into(), name: spec.name.clone(), code: c as u32 },
        );
    }
    // A description may run over several lines; nothing else unprintable.
    if let Some(c) = spec.description.iter().flat_map(|d| d.chars()).find(|&c| c != '\n' && is_unprintable(c))
    {
        ck.err(
            p(&[F("description")]),
            ErrorKind::Unprintable {
                what: "the description".into(),
                name: spec.description.clone().unwrap_or_default(),
                code: c as u32,
            },
        );
    }
    for (what, empty, field) in [
        ("stations", spec.stations.is_empty(), "stations"),
        ("robots", spec.robots.is_empty(), "robots"),
        ("types", spec.types.is_empty(), "types"),
        ("links", spec.links.is_empty(), "links"),
    ] {
        if empty {
            ck.err(p(&[F(field)]), ErrorKind::Empty { what: what.into() });
        }
    }

    let stations = Names::build(ck, "station", spec.stations.iter().map(|s| s.name.as_str()), |i| {
        p(&[F("stations"), I(i), F("name")])
    });
    let robots = Names::build(ck, "robot", spec.robots.iter().map(|r| r.name.as_str()), |i| {
        p(&[F("robots"), I(i), F("name")])
    });
    let types = Names::build(ck, "type", spec.types.iter().map(|t| t.name.as_str()), |i| {
        p(&[F("types"), I(i), F("name")])
    });
    let n_types = spec.types.len();

    // Stations.
    let mut cell = Cell::default();
    let mut process = vec![None; spec.stations.len() * n_types];
    for (i, s) in spec.stations.iter().enumerate() {
        let kind = kind_of(&s.kind);
        let capacity = match s.kind {
            StationKindSpec::Buffer { capacity: 0 } => {
                ck.err(
                    p(&[F("stations"), I(i), F("kind"), F("capacity")]),
                    ErrorKind::ZeroCapacity { station: s.name.clone() },
                );
                1
            }
            StationKindSpec::Buffer { capacity } => capacity,
            StationKindSpec::Machine => 1,
            StationKindSpec::Source | StationKindSpec::Sink => u32::MAX,
        };
        for (axis, v) in [("x", s.pos.0), ("y", s.pos.1)] {
            if !v.is_finite() || v.abs() > 1.0e9 {
                ck.err(
                    p(&[F("stations"), I(i), F("pos")]),
                    ErrorKind::BadNumber {
                        what: format!("station \"{}\" position {axis}", s.name),
                        value: v,
                        reason: "positions must be finite millimetres within ±1e9",
                    },
                );
            }
        }
        if kind != StationKind::Machine && !s.process.0.is_empty() {
            ck.err(
                p(&[F("stations"), I(i), F("process")]),
                ErrorKind::ProcessOnNonMachine { station: s.name.clone(), kind: kind.as_str() },
            );
        }
        let mut seen = HashSet::new();
        for (k, (tname, d)) in s.process.0.iter().enumerate() {
            let path = p(&[F("stations"), I(i), F("process"), I(k)]);
            if !seen.insert(tname.as_str()) {
                ck.err(
                    path.clone(),
                    ErrorKind::DuplicateKey {
                        what: format!("processing time for type in station \"{}\"", s.name),
                        key: tname.clone(),
                    },
                );
                continue;
            }
            let t = types.get(ck, tname, path.clone());
            let what = format!("processing time of \"{tname}\" on \"{}\"", s.name);
            let d = dist(ck, p(&[F("stations"), I(i), F("process"), Seg::Key(tname.clone())]), &what, d);
            if let (Some(t), Some(d)) = (t, d) {
                process[i * n_types + t as usize] = Some(d);
            }
        }
        cell.add_station(Station { name: s.name.clone(), kind, pos: s.pos, capacity });
    }
    let station_kind = |id: u32| kind_of(&spec.stations[id as usize].kind);

    // Robots. The diagonal of the stations' bounding box bounds every travel distance, so a
    // speed that crosses it within the duration cap keeps every travel time in range.
    let finite: Vec<(f64, f64)> =
        spec.stations.iter().map(|s| s.pos).filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    let extent = |f: fn(&(f64, f64)) -> f64| {
        let lo = finite.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = finite.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        if hi > lo {
            hi - lo
        } else {
            0.0
        }
    };
    let span = extent(|p| p.0).hypot(extent(|p| p.1));
    let mut robot_defs: Vec<Robot> = Vec::new();
    for (i, r) in spec.robots.iter().enumerate() {
        let home = stations.get(ck, &r.home, p(&[F("robots"), I(i), F("home")]));
        if !(r.speed.is_finite() && r.speed > 0.0) {
            ck.err(
                p(&[F("robots"), I(i), F("speed")]),
                ErrorKind::BadSpeed { robot: r.name.clone(), value: r.speed },
            );
        } else if span / r.speed > MAX_SECONDS {
            ck.err(
                p(&[F("robots"), I(i), F("speed")]),
                ErrorKind::SlowRobot { robot: r.name.clone(), value: r.speed, span },
            );
        }
        let pick = ck.duration(
            p(&[F("robots"), I(i), F("pick")]),
            format!("robot \"{}\" pick time", r.name),
            r.pick,
        );
        let place = ck.duration(
            p(&[F("robots"), I(i), F("place")]),
            format!("robot \"{}\" place time", r.name),
            r.place,
        );
        robot_defs.push(Robot {
            name: r.name.clone(),
            home: StationId(home.unwrap_or(0)),
            speed: if r.speed.is_finite() && r.speed > 0.0 { r.speed } else { 1.0 },
            pick: pick.unwrap_or(0),
            place: place.unwrap_or(0),
            actions: Vec::new(),
        });
    }

    // Types.
    let mut type_defs = Vec::new();
    let mut type_ok = vec![true; n_types];
    for (i, t) in spec.types.iter().enumerate() {
        let tp = |segs: &[Seg]| {
            let mut v = p(&[F("types"), I(i)]);
            v.extend_from_slice(segs);
            v
        };
        let expect_kind = |ck: &mut Check, name: &str, path: Path, want: StationKind, context: String| {
            let id = stations.get(ck, name, path.clone());
            if let Some(id) = id {
                let found = station_kind(id);
                if found != want {
                    ck.err(
                        path,
                        ErrorKind::WrongKind {
                            context,
                            name: name.to_owned(),
                            expected: want.as_str(),
                            found: found.as_str(),
                        },
                    );
                    return None;
                }
            }
            id
        };
        let source = expect_kind(
            ck,
            &t.source,
            tp(&[F("source")]),
            StationKind::Source,
            format!("type \"{}\" source", t.name),
        );
        let sink = expect_kind(
            ck,
            &t.sink,
            tp(&[F("sink")]),
            StationKind::Sink,
            format!("type \"{}\" sink", t.name),
        );
        if t.quantity == 0 {
            ck.err(tp(&[F("quantity")]), ErrorKind::NoQuantity { ty: t.name.clone() });
        } else if t.quantity > MAX_QUANTITY {
            ck.err(
                tp(&[F("quantity")]),
                ErrorKind::HugeQuantity { ty: t.name.clone(), value: t.quantity, max: MAX_QUANTITY },
            );
        }
        let interval = t.interval.and_then(|s| {
            let v = ck.duration(tp(&[F("interval")]), format!("type \"{}\" release interval", t.name), s);
            if v == Some(0) {
                ck.err(
                    tp(&[F("interval")]),
                    ErrorKind::BadNumber {
                        what: format!("type \"{}\" release interval", t.name),
                        value: s,
                        reason: if s > 0.0 {
                            "it rounds to 0 ticks (time has a resolution of 1 ms); give at least 0.0005 s, \
                             or leave it out to release everything at t = 0"
                        } else {
                            "an interval must be > 0 (leave it out to release everything at t = 0)"
                        },
                    },
                );
            }
            v
        });
        if t.route.is_empty() {
            ck.err(tp(&[F("route")]), ErrorKind::NoRoute { ty: t.name.clone() });
        }
        let mut route = Vec::new();
        let mut ok = source.is_some() && sink.is_some();
        for (j, step) in t.route.iter().enumerate() {
            if step.0.is_empty() {
                ck.err(
                    tp(&[F("route"), I(j)]),
                    ErrorKind::Empty { what: format!("type \"{}\" route step {}", t.name, j + 1) },
                );
                ok = false;
            }
            let mut alts = Vec::new();
            for (k, m) in step.0.iter().enumerate() {
                let path = tp(&[F("route"), I(j), I(k)]);
                match expect_kind(
                    ck,
                    m,
                    path.clone(),
                    StationKind::Machine,
                    format!("type \"{}\" route", t.name),
                ) {
                    Some(id) => {
                        if alts.contains(&StationId(id)) {
                            ck.err(
                                path,
                                ErrorKind::DuplicateKey {
                                    what: format!("alternative in type \"{}\" route step {}", t.name, j + 1),
                                    key: m.clone(),
                                },
                            );
                        } else {
                            alts.push(StationId(id));
                            if process[id as usize * n_types + i].is_none()
                                && !spec.stations[id as usize].process.0.iter().any(|(n, _)| n == &t.name)
                            {
                                ck.err(
                                    path,
                                    ErrorKind::NoProcessTime { machine: m.clone(), ty: t.name.clone() },
                                );
                            }
                        }
                    }
                    None => ok = false,
                }
            }
            route.push(alts);
        }
        type_ok[i] = ok && !t.route.is_empty();
        type_defs.push(WpTypeDef {
            name: t.name.clone(),
            source: StationId(source.unwrap_or(0)),
            quantity: t.quantity,
            interval,
            route,
            sink: StationId(sink.unwrap_or(0)),
        });
    }

    // Links.
    let mut links = Vec::new();
    let mut seen_moves: HashMap<(u32, u32, u32, u32), usize> = HashMap::new();
    for (i, l) in spec.links.iter().enumerate() {
        let lp = |segs: &[Seg]| {
            let mut v = p(&[F("links"), I(i)]);
            v.extend_from_slice(segs);
            v
        };
        let from = stations.get(ck, &l.from, lp(&[F("from")]));
        let to = stations.get(ck, &l.to, lp(&[F("to")]));
        let mut link_ok = from.is_some() && to.is_some();
        if let (Some(a), Some(b)) = (from, to) {
            let reason = if a == b {
                Some("a link must join two different stations".to_owned())
            } else if station_kind(b) == StationKind::Source {
                Some(format!("\"{}\" is a source; nothing can be moved into a source", l.to))
            } else if station_kind(a) == StationKind::Sink {
                Some(format!("\"{}\" is a sink; nothing leaves a sink", l.from))
            } else {
                None
            };
            if let Some(reason) = reason {
                ck.err(lp(&[F("to")]), ErrorKind::BadLink { from: l.from.clone(), to: l.to.clone(), reason });
                link_ok = false;
            }
        }
        let mut ltypes = Vec::new();
        for (k, tn) in l.types.iter().enumerate() {
            if let Some(t) = types.get(ck, tn, lp(&[F("types"), I(k)])) {
                if ltypes.contains(&WpType(t)) {
                    ck.err(
                        lp(&[F("types"), I(k)]),
                        ErrorKind::DuplicateOnLink {
                            from: l.from.clone(),
                            to: l.to.clone(),
                            what: "type",
                            name: tn.clone(),
                        },
                    );
                } else {
                    ltypes.push(WpType(t));
                }
            }
        }
        if l.types.is_empty() {
            ck.err(lp(&[F("types")]), ErrorKind::NoTypesOnLink { from: l.from.clone(), to: l.to.clone() });
        }
        let mut lrobots = Vec::new();
        for (k, rn) in l.robots.iter().enumerate() {
            if let Some(r) = robots.get(ck, rn, lp(&[F("robots"), I(k)])) {
                if lrobots.contains(&RobotId(r)) {
                    ck.err(
                        lp(&[F("robots"), I(k)]),
                        ErrorKind::DuplicateOnLink {
                            from: l.from.clone(),
                            to: l.to.clone(),
                            what: "robot",
                            name: rn.clone(),
                        },
                    );
                } else {
                    lrobots.push(RobotId(r));
                }
            }
        }
        if l.robots.is_empty() {
            ck.err(lp(&[F("robots")]), ErrorKind::UnservedLink { from: l.from.clone(), to: l.to.clone() });
        }
        let duration = l.duration.and_then(|s| {
            ck.duration(lp(&[F("duration")]), format!("link {} -> {} duration", l.from, l.to), s)
        });
        let mut robot_durations = Vec::new();
        let mut seen = HashSet::new();
        for (k, (rn, s)) in l.durations.0.iter().enumerate() {
            let path = lp(&[F("durations"), I(k)]);
            if !seen.insert(rn.as_str()) {
                ck.err(
                    path,
                    ErrorKind::DuplicateKey {
                        what: format!("robot duration on link {} -> {}", l.from, l.to),
                        key: rn.clone(),
                    },
                );
                continue;
            }
            let Some(r) = robots.get(ck, rn, path.clone()) else {
                continue;
            };
            if !lrobots.contains(&RobotId(r)) {
                ck.err(
                    path.clone(),
                    ErrorKind::DurationForNonServingRobot {
                        from: l.from.clone(),
                        to: l.to.clone(),
                        robot: rn.clone(),
                    },
                );
            }
            let what = format!("link {} -> {} duration for robot \"{rn}\"", l.from, l.to);
            if let Some(t) = ck.duration(lp(&[F("durations"), Seg::Key(rn.clone())]), what, *s) {
                robot_durations.push((RobotId(r), t));
            }
        }
        if let (Some(a), Some(b)) = (from, to) {
            for &t in &ltypes {
                for &r in &lrobots {
                    if let Some(_first) = seen_moves.insert((a, b, t.0, r.0), i) {
                        ck.err(
                            lp(&[F("from")]),
                            ErrorKind::DuplicateLink {
                                from: l.from.clone(),
                                to: l.to.clone(),
                                ty: spec.types[t.index()].name.clone(),
                                robot: spec.robots[r.index()].name.clone(),
                            },
                        );
                    }
                }
            }
        }
        links.push((
            link_ok,
            Link {
                from: StationId(from.unwrap_or(0)),
                to: StationId(to.unwrap_or(0)),
                types: ltypes,
                robots: lrobots,
                duration,
                robot_durations,
            },
        ));
    }

    // Paths: every route step must be reachable for its type, through buffers, from the step
    // before, and every station of a step must lead on to the next one and finally the sink.
    for (i, t) in type_defs.iter().enumerate() {
        if !type_ok[i] {
            continue;
        }
        let ty = WpType(i as u32);
        let usable: Vec<&Link> = links
            .iter()
            .filter(|(ok, l)| *ok && !l.robots.is_empty() && l.types.contains(&ty))
            .map(|(_, l)| l)
            .collect();
        let reach = |start: StationId| -> HashSet<StationId> {
            // Stations reachable from `start` moving through buffers only.
            let mut seen = HashSet::new();
            let mut q = VecDeque::from([start]);
            let mut out = HashSet::new();
            while let Some(s) = q.pop_front() {
                for l in usable.iter().filter(|l| l.from == s) {
                    out.insert(l.to);
                    if station_kind(l.to.0) == StationKind::Buffer && seen.insert(l.to) {
                        q.push_back(l.to);
                    }
                }
            }
            out
        };
        let name = |id: StationId| spec.stations[id.index()].name.clone();
        let mut prev = vec![t.source];
        for (j, step) in t.route.iter().enumerate() {
            let path = p(&[F("types"), I(i), F("route"), I(j)]);
            let reached: Vec<HashSet<StationId>> = prev.iter().map(|&s| reach(s)).collect();
            for (&s, r) in prev.iter().zip(&reached) {
                if !step.iter().any(|m| r.contains(m)) {
                    let to = if step.len() == 1 {
                        format!("\"{}\"", name(step[0]))
                    } else {
                        format!(
                            "any of {}",
                            step.iter().map(|&m| format!("\"{}\"", name(m))).collect::<Vec<_>>().join(", ")
                        )
                    };
                    ck.err(
                        path.clone(),
                        ErrorKind::NoPath { ty: t.name.clone(), step: j + 1, from: name(s), to },
                    );
                }
            }
            for (k, &m) in step.iter().enumerate() {
                if !reached.iter().any(|r| r.contains(&m)) && step.len() > 1 {
                    let mut q = path.clone();
                    q.push(I(k));
                    let from =
                        prev.iter().map(|&s| format!("\"{}\"", name(s))).collect::<Vec<_>>().join(" or ");
                    ck.err(
                        q,
                        ErrorKind::NoPath {
                            ty: t.name.clone(),
                            step: j + 1,
                            from: from.trim_matches('"').to_owned(),
                            to: format!("\"{}\"", name(m)),
                        },
                    );
                }
            }
            prev = step.clone();
        }
        for &s in &prev {
            if !reach(s).contains(&t.sink) {
                ck.err(
                    p(&[F("types"), I(i), F("sink")]),
                    ErrorKind::UnreachableSink { ty: t.name.clone(), from: name(s), sink: name(t.sink) },
                );
            }
        }
    }

    // Limits and reward.
    let time = match spec.limits.time {
        Some(s) => {
            ck.duration(p(&[F("limits"), F("time")]), "time limit".into(), s).unwrap_or(DEFAULT_TIME_LIMIT)
        }
        None => DEFAULT_TIME_LIMIT,
    };
    if let Some(s) = spec.limits.time.filter(|&s| s <= 0.0 || (s > 0.0 && time == 0)) {
        ck.err(
            p(&[F("limits"), F("time")]),
            ErrorKind::BadNumber {
                what: "time limit".into(),
                value: s,
                reason: if s > 0.0 {
                    "it rounds to 0 ticks (time has a resolution of 1 ms); give at least 0.0005 s"
                } else {
                    "the time limit must be > 0"
                },
            },
        );
    }
    let decisions = spec.limits.decisions.unwrap_or(DEFAULT_DECISION_LIMIT);
    if decisions == 0 {
        ck.err(
            p(&[F("limits"), F("decisions")]),
            ErrorKind::BadNumber {
                what: "decision limit".into(),
                value: 0.0,
                reason: "the decision limit must be > 0",
            },
        );
    }
    for field in spec.reward.non_finite_fields() {
        ck.err(
            p(&[F("reward")]),
            ErrorKind::BadNumber {
                what: format!("reward {field}"),
                value: f64::NAN,
                reason: "rewards must be finite numbers",
            },
        );
    }

    if !ck.errors.is_empty() {
        return None;
    }

    // Assemble: links into the graph, each robot's action list in scenario order.
    let mut link_ticks = Vec::new();
    for (_, l) in links {
        cell.add_link(l);
    }
    for lid in cell.link_ids() {
        let l = cell.link(lid);
        for &r in &l.robots {
            for &ty in &l.types {
                robot_defs[r.index()].actions.push(Move { link: lid, ty });
            }
        }
    }
    let mut station_robots = vec![Vec::new(); cell.station_count()];
    for (r, def) in robot_defs.iter().enumerate() {
        for m in &def.actions {
            let l = cell.link(m.link);
            for s in [l.from, l.to] {
                let v: &mut Vec<RobotId> = &mut station_robots[s.index()];
                if v.last() != Some(&RobotId(r as u32)) && !v.contains(&RobotId(r as u32)) {
                    v.push(RobotId(r as u32));
                }
            }
        }
    }
    for v in &mut station_robots {
        v.sort_unstable();
    }
    let mut scenario = Scenario {
        name: spec.name.clone(),
        description: spec.description.clone(),
        cell,
        robots: robot_defs,
        types: type_defs,
        limits: Limits { time, decisions },
        reward: spec.reward.clone(),
        process,
        station_robots,
        link_ticks: Vec::new(),
        route_steps: Vec::new(),
    };
    scenario.index_routes();
    for lid in scenario.cell.link_ids() {
        let l = scenario.link(lid);
        let ticks: Vec<(RobotId, Tick)> = l
            .robots
            .iter()
            .map(|&r| {
                let t = l
                    .robot_durations
                    .iter()
                    .find(|(rr, _)| *rr == r)
                    .map(|&(_, t)| t)
                    .or(l.duration)
                    .unwrap_or_else(|| scenario.travel(r, l.from, l.to));
                (r, t)
            })
            .collect();
        link_ticks.push(ticks);
    }
    scenario.link_ticks = link_ticks;
    Some(scenario)
}
