//! The event trace (CELL-MODEL.md §6): typed records while running, JSON Lines with names on
//! output. Recording is off by default; when off, the engine only tests one `Option`.
//!
//! The JSON comes from derived `Serialize` impls over borrowed names (`Line`, `Ev`): the field
//! order is the declaration order, escaping is serde_json's, so any name reads back exactly.

use serde::Serialize;

use crate::cell::{Move, RobotId, StationId, WpType};
use crate::scenario::Scenario;
use crate::sim::stepping::EndReason;
use crate::time::Tick;

/// Trace format version written in the header.
pub const TRACE_VERSION: u32 = 1;

/// A workpiece by its type and per-type release index: `TYPE#k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct WpRef {
    pub ty: WpType,
    pub k: u64,
}

/// One traced event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TraceKind {
    Release {
        wp: WpRef,
        station: StationId,
    },
    /// `action: None` is `Wait`.
    Decide {
        robot: RobotId,
        action: Option<Move>,
    },
    MoveStart {
        robot: RobotId,
        wp: WpRef,
        from: StationId,
        to: StationId,
    },
    Pick {
        robot: RobotId,
        wp: WpRef,
        station: StationId,
    },
    Place {
        robot: RobotId,
        wp: WpRef,
        station: StationId,
    },
    ProcessStart {
        station: StationId,
        wp: WpRef,
        until: Tick,
    },
    ProcessEnd {
        station: StationId,
        wp: WpRef,
    },
    Complete {
        wp: WpRef,
    },
    EpisodeEnd {
        reason: EndReason,
        makespan: Tick,
    },
}

/// A traced event at a time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TraceEvent {
    pub t: Tick,
    pub kind: TraceKind,
}

/// The header line: `{"ev":"header","version":1,"scenario":…,"seed":…,"tick_ms":1}`.
pub fn header_json(scenario: &str, seed: u64) -> String {
    json(&Header { ev: "header", version: TRACE_VERSION, scenario, seed, tick_ms: 1 })
}

impl TraceEvent {
    /// The event as one JSON line (without the newline), names resolved from `sc`.
    pub fn to_json(&self, sc: &Scenario) -> String {
        json(&self.line(sc))
    }

    /// The event's JSON form: the same fields, names borrowed from `sc`.
    fn line<'a>(&self, sc: &'a Scenario) -> Line<'a> {
        let station = |s: StationId| sc.station(s).name.as_str();
        let robot = |r: RobotId| sc.robot(r).name.as_str();
        let ty = |t: WpType| sc.wp_type(t).name.as_str();
        let wp = |w: WpRef| WpName { ty: ty(w.ty), k: w.k };
        let ev = match self.kind {
            TraceKind::Release { wp: w, station: s } => {
                Ev::Release { wp: wp(w), ty: ty(w.ty), station: station(s) }
            }
            TraceKind::Decide { robot: r, action } => Ev::Decide {
                robot: robot(r),
                action: match action {
                    None => Choice::Wait,
                    Some(m) => {
                        let l = sc.link(m.link);
                        Choice::Move { link: [station(l.from), station(l.to)], ty: ty(m.ty) }
                    }
                },
            },
            TraceKind::MoveStart { robot: r, wp: w, from, to } => {
                Ev::MoveStart { robot: robot(r), wp: wp(w), from: station(from), to: station(to) }
            }
            TraceKind::Pick { robot: r, wp: w, station: s } => {
                Ev::Pick { robot: robot(r), wp: wp(w), station: station(s) }
            }
            TraceKind::Place { robot: r, wp: w, station: s } => {
                Ev::Place { robot: robot(r), wp: wp(w), station: station(s) }
            }
            TraceKind::ProcessStart { station: s, wp: w, until } => {
                Ev::ProcessStart { station: station(s), wp: wp(w), until }
            }
            TraceKind::ProcessEnd { station: s, wp: w } => Ev::ProcessEnd { station: station(s), wp: wp(w) },
            TraceKind::Complete { wp: w } => Ev::Complete { wp: wp(w), ty: ty(w.ty) },
            TraceKind::EpisodeEnd { reason, makespan } => Ev::EpisodeEnd { reason, makespan },
        };
        Line { t: self.t, ev }
    }
}

/// A whole trace as JSON Lines: the header, then one line per event, each ending in `\n`.
pub fn to_jsonl(sc: &Scenario, seed: u64, events: &[TraceEvent]) -> String {
    let mut out = header_json(&sc.name, seed).into_bytes();
    out.push(b'\n');
    for e in events {
        // Into one buffer: no string per line.
        if serde_json::to_writer(&mut out, &e.line(sc)).is_err() {
            out.extend_from_slice(FAILED.as_bytes());
        }
        out.push(b'\n');
    }
    String::from_utf8(out).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
}

/// What a line would read if serialising it failed, which no value here can make it do: every
/// field is a string, an integer or a unit variant.
const FAILED: &str = "{\"ev\":\"unencodable\"}";

fn json(v: &impl Serialize) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| FAILED.to_owned())
}

/// The header line's fields, in order.
#[derive(Serialize)]
struct Header<'a> {
    ev: &'static str,
    version: u32,
    scenario: &'a str,
    seed: u64,
    tick_ms: u32,
}

/// One event line: `t`, then the event's tag `ev` and its fields.
#[derive(Serialize)]
struct Line<'a> {
    t: Tick,
    #[serde(flatten)]
    ev: Ev<'a>,
}

/// An event with its names resolved, tagged by `ev`.
#[derive(Serialize)]
#[serde(tag = "ev", rename_all = "snake_case")]
enum Ev<'a> {
    Release {
        wp: WpName<'a>,
        #[serde(rename = "type")]
        ty: &'a str,
        station: &'a str,
    },
    Decide {
        robot: &'a str,
        action: Choice<'a>,
    },
    MoveStart {
        robot: &'a str,
        wp: WpName<'a>,
        from: &'a str,
        to: &'a str,
    },
    Pick {
        robot: &'a str,
        wp: WpName<'a>,
        station: &'a str,
    },
    Place {
        robot: &'a str,
        wp: WpName<'a>,
        station: &'a str,
    },
    ProcessStart {
        station: &'a str,
        wp: WpName<'a>,
        until: Tick,
    },
    ProcessEnd {
        station: &'a str,
        wp: WpName<'a>,
    },
    Complete {
        wp: WpName<'a>,
        #[serde(rename = "type")]
        ty: &'a str,
    },
    EpisodeEnd {
        reason: EndReason,
        makespan: Tick,
    },
}

/// A decision: `"wait"`, or the move as `{"link":[from,to],"type":T}`.
#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum Choice<'a> {
    Wait,
    #[serde(untagged)]
    Move {
        link: [&'a str; 2],
        #[serde(rename = "type")]
        ty: &'a str,
    },
}

/// A workpiece's name, `TYPE#k`, written straight into the output.
struct WpName<'a> {
    ty: &'a str,
    k: u64,
}

impl Serialize for WpName<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{}#{}", self.ty, self.k))
    }
}
