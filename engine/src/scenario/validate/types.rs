//! Workpiece types: source and sink of the right kinds, quantity, release interval, and the
//! route of machine alternatives, each with a processing time for the type.

use super::{p, station_kind, Check, Names};
use crate::cell::{StationId, StationKind, WpTypeDef};
use crate::rng::Dist;
use crate::scenario::error::ErrorKind;
use crate::scenario::span::{Path, Seg};
use crate::scenario::spec::ScenarioSpec;
use crate::scenario::MAX_QUANTITY;

/// The type definitions, and per type whether its source, sink and route are sound enough for
/// the path check.
pub(super) fn check(
    ck: &mut Check,
    spec: &ScenarioSpec,
    stations: &Names,
    process: &[Option<Dist>],
) -> (Vec<WpTypeDef>, Vec<bool>) {
    use Seg::{Field as F, Index as I};

    let n_types = spec.types.len();
    let station_kind = |id: u32| station_kind(spec, id);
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
    (type_defs, type_ok)
}
