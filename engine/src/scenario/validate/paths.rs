//! Paths: every route step must be reachable for its type, through buffers, from the step
//! before, and every station of a step must lead on to the next one and finally the sink.

use std::collections::{HashSet, VecDeque};

use super::{p, station_kind, Check};
use crate::cell::{Link, StationId, StationKind, WpType, WpTypeDef};
use crate::scenario::error::ErrorKind;
use crate::scenario::span::Seg;
use crate::scenario::spec::ScenarioSpec;

/// Checks the types whose definition is sound (`type_ok`) over the sound links.
pub(super) fn check(
    ck: &mut Check,
    spec: &ScenarioSpec,
    type_defs: &[WpTypeDef],
    type_ok: &[bool],
    links: &[(bool, Link)],
) {
    use Seg::{Field as F, Index as I};

    let station_kind = |id: u32| station_kind(spec, id);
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
}
