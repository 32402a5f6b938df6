//! The event trace (CELL-MODEL.md §6): typed records while running, JSON Lines with names on
//! output. Recording is off by default; when off, the engine only tests one `Option`.

use std::fmt::Write as _;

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

fn json_str(out: &mut String, s: &str) {
    // serde_json's escaping, so any name reads back exactly.
    out.push_str(&serde_json::to_string(s).unwrap_or_else(|_| "\"?\"".to_owned()));
}

/// The header line: `{"ev":"header","version":1,"scenario":…,"seed":…,"tick_ms":1}`.
pub fn header_json(scenario: &str, seed: u64) -> String {
    let mut out = String::from("{\"ev\":\"header\",\"version\":");
    let _ = write!(out, "{TRACE_VERSION},\"scenario\":");
    json_str(&mut out, scenario);
    let _ = write!(out, ",\"seed\":{seed},\"tick_ms\":1}}");
    out
}

impl TraceEvent {
    /// The event as one JSON line (without the newline), names resolved from `sc`.
    pub fn to_json(&self, sc: &Scenario) -> String {
        let mut o = String::with_capacity(96);
        let _ = write!(o, "{{\"t\":{},\"ev\":", self.t);
        let station = |o: &mut String, key: &str, s: StationId| {
            let _ = write!(o, ",\"{key}\":");
            json_str(o, &sc.station(s).name);
        };
        let robot = |o: &mut String, r: RobotId| {
            o.push_str(",\"robot\":");
            json_str(o, &sc.robot(r).name);
        };
        let wp = |o: &mut String, w: WpRef| {
            o.push_str(",\"wp\":");
            json_str(o, &format!("{}#{}", sc.wp_type(w.ty).name, w.k));
        };
        let ty = |o: &mut String, t: WpType| {
            o.push_str(",\"type\":");
            json_str(o, &sc.wp_type(t).name);
        };
        match self.kind {
            TraceKind::Release { wp: w, station: s } => {
                o.push_str("\"release\"");
                wp(&mut o, w);
                ty(&mut o, w.ty);
                station(&mut o, "station", s);
            }
            TraceKind::Decide { robot: r, action } => {
                o.push_str("\"decide\"");
                robot(&mut o, r);
                match action {
                    None => o.push_str(",\"action\":\"wait\""),
                    Some(m) => {
                        let l = sc.link(m.link);
                        o.push_str(",\"action\":{\"link\":[");
                        json_str(&mut o, &sc.station(l.from).name);
                        o.push(',');
                        json_str(&mut o, &sc.station(l.to).name);
                        o.push_str("],\"type\":");
                        json_str(&mut o, &sc.wp_type(m.ty).name);
                        o.push('}');
                    }
                }
            }
            TraceKind::MoveStart { robot: r, wp: w, from, to } => {
                o.push_str("\"move_start\"");
                robot(&mut o, r);
                wp(&mut o, w);
                station(&mut o, "from", from);
                station(&mut o, "to", to);
            }
            TraceKind::Pick { robot: r, wp: w, station: s } => {
                o.push_str("\"pick\"");
                robot(&mut o, r);
                wp(&mut o, w);
                station(&mut o, "station", s);
            }
            TraceKind::Place { robot: r, wp: w, station: s } => {
                o.push_str("\"place\"");
                robot(&mut o, r);
                wp(&mut o, w);
                station(&mut o, "station", s);
            }
            TraceKind::ProcessStart { station: s, wp: w, until } => {
                o.push_str("\"process_start\"");
                station(&mut o, "station", s);
                wp(&mut o, w);
                let _ = write!(o, ",\"until\":{until}");
            }
            TraceKind::ProcessEnd { station: s, wp: w } => {
                o.push_str("\"process_end\"");
                station(&mut o, "station", s);
                wp(&mut o, w);
            }
            TraceKind::Complete { wp: w } => {
                o.push_str("\"complete\"");
                wp(&mut o, w);
                ty(&mut o, w.ty);
            }
            TraceKind::EpisodeEnd { reason, makespan } => {
                let _ =
                    write!(o, "\"episode_end\",\"reason\":\"{}\",\"makespan\":{makespan}", reason.as_str());
            }
        }
        o.push('}');
        o
    }
}

/// A whole trace as JSON Lines: the header, then one line per event, each ending in `\n`.
pub fn to_jsonl(sc: &Scenario, seed: u64, events: &[TraceEvent]) -> String {
    let mut out = header_json(&sc.name, seed);
    out.push('\n');
    for e in events {
        out.push_str(&e.to_json(sc));
        out.push('\n');
    }
    out
}
