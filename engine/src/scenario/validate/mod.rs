//! Validation: `ScenarioSpec` in, a checked `Scenario` or every error found out. Never panics.
//!
//! The checks run by concern, in this order, each collecting its errors in one [`Check`]:
//! `stations`, `robots`, `types`, `links`, `paths`, then the limits here; only a spec without
//! errors reaches `assembly`. Errors are sorted by position at the end, so the order of the
//! checks shows only among errors without one. This file holds the shared helpers: the error
//! collector, names with "did you mean", and the scenario-wide checks.

use std::collections::HashMap;

use ron::extensions::Extensions;
use ron::Options;

use super::error::{ErrorKind, ScenarioError, ScenarioErrors};
use super::span::{Locator, Path, Pos, Seg};
use super::spec::{ScenarioSpec, StationKindSpec};
use super::text::is_unprintable;
use super::{Limits, Scenario, DEFAULT_DECISION_LIMIT, DEFAULT_TIME_LIMIT};
use crate::cell::StationKind;
use crate::time::{seconds_to_ticks, Tick};

mod assembly;
mod links;
mod paths;
mod robots;
mod stations;
mod types;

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

/// The kind of station `id` of the file.
fn station_kind(spec: &ScenarioSpec, id: u32) -> StationKind {
    kind_of(&spec.stations[id as usize].kind)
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

    let (cell, process) = stations::check(ck, spec, &types);
    let robot_defs = robots::check(ck, spec, &stations);
    let (type_defs, type_ok) = types::check(ck, spec, &stations, &process);
    let links = links::check(ck, spec, &stations, &types, &robots);
    paths::check(ck, spec, &type_defs, &type_ok, &links);
    let limits = limits(ck, spec);

    if !ck.errors.is_empty() {
        return None;
    }
    Some(assembly::assemble(spec, cell, links, robot_defs, type_defs, limits, process))
}

/// Limits and reward.
fn limits(ck: &mut Check, spec: &ScenarioSpec) -> Limits {
    use Seg::Field as F;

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
    Limits { time, decisions }
}
