//! Links: two different stations (none into a source, none out of a sink), their types and
//! robots without repeats, loaded durations, and no move (from, to, type, robot) given twice.

use std::collections::{HashMap, HashSet};

use super::{p, station_kind, Check, Names};
use crate::cell::{Link, RobotId, StationId, StationKind, WpType};
use crate::scenario::error::ErrorKind;
use crate::scenario::span::Seg;
use crate::scenario::spec::ScenarioSpec;

/// Every link, with whether its ends are sound enough for the path check.
pub(super) fn check(
    ck: &mut Check,
    spec: &ScenarioSpec,
    stations: &Names,
    types: &Names,
    robots: &Names,
) -> Vec<(bool, Link)> {
    use Seg::{Field as F, Index as I};

    let station_kind = |id: u32| station_kind(spec, id);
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
    links
}
