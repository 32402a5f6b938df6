//! Stations: kinds, capacities, positions and processing times (the `process` table, one slot
//! per station and type), added to the cell graph in file order.

use std::collections::HashSet;

use super::{kind_of, p, Check, Names};
use crate::cell::{Cell, Station, StationKind};
use crate::rng::Dist;
use crate::scenario::error::ErrorKind;
use crate::scenario::span::{Path, Seg};
use crate::scenario::spec::{DistSpec, ScenarioSpec, StationKindSpec};
use crate::time::Tick;

/// The cell's stations and the processing times, `process[station * n_types + type]`.
pub(super) fn check(ck: &mut Check, spec: &ScenarioSpec, types: &Names) -> (Cell, Vec<Option<Dist>>) {
    use Seg::{Field as F, Index as I};

    let n_types = spec.types.len();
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
    (cell, process)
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
