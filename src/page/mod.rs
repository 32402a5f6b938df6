//! The self-contained replay page: one HTML file holding the cell and one or two traces as
//! JSON, with the page's own CSS and JavaScript inline (kept as real files in `assets/`), no
//! network and no build step.
//!
//! Data goes in a `<script type="application/json">` element with `<`, `>`, `&`, U+2028 and
//! U+2029 escaped as `\uXXXX`, so no name can close the element; the script puts names into the
//! DOM as text only.

pub mod state;
pub mod trace_in;
pub mod verbs;

use rmc_engine::trace::{TraceEvent, TraceKind};
use rmc_engine::Scenario;
use serde_json::{json, Value};

use crate::gantt::PALETTE;

const TEMPLATE: &str = include_str!("assets/page.html");
const CSS: &str = include_str!("assets/page.css");
const JS: &str = include_str!("assets/page.js");

/// One traced episode shown on a page.
#[derive(Debug)]
pub struct Run<'a> {
    /// What produced it, e.g. the policy's name or the trace file.
    pub label: String,
    pub seed: u64,
    pub events: &'a [TraceEvent],
}

/// Events per record in the page's flat event array: `[t, code, a, b, c, d, e]`.
const STRIDE: usize = 7;

/// The cell as the page draws it: names once, everything else by index.
fn cell_json(sc: &Scenario) -> Value {
    let ix = |s: rmc_engine::StationId| s.index();
    json!({
        "name": sc.name(),
        "stations": sc.cell().station_ids().map(|id| {
            let s = sc.station(id);
            json!({
                "name": s.name, "kind": s.kind.as_str(), "pos": [s.pos.0, s.pos.1],
                "capacity": if s.is_bounded() { json!(s.capacity) } else { Value::Null },
            })
        }).collect::<Vec<_>>(),
        "links": sc.cell().link_ids().map(|lid| {
            let l = sc.link(lid);
            json!({
                "from": ix(l.from), "to": ix(l.to),
                "types": l.types.iter().map(|t| t.index()).collect::<Vec<_>>(),
                "robots": l.robots.iter().map(|r| r.index()).collect::<Vec<_>>(),
            })
        }).collect::<Vec<_>>(),
        "robots": sc.robots().iter().map(|r| json!({
            "name": r.name, "home": ix(r.home), "pick": r.pick, "place": r.place,
        })).collect::<Vec<_>>(),
        "types": sc.types().iter().map(|t| json!({
            "name": t.name, "source": ix(t.source), "sink": ix(t.sink), "target": t.quantity,
            "route": t.route.iter().map(|alts| alts.iter().map(|m| ix(*m)).collect::<Vec<_>>()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

/// The end reasons by the code the page's event array gives them.
const REASONS: [&str; 4] = ["target_reached", "deadlock", "time_limit", "decision_limit"];

/// A trace as a flat array of integers, `STRIDE` per event (see `assets/page.js`, `CODES`).
fn events_flat(sc: &Scenario, events: &[TraceEvent]) -> Vec<i64> {
    let mut out = Vec::with_capacity(events.len() * STRIDE);
    for e in events {
        let i = |x: usize| x as i64;
        let rec: [i64; 6] = match e.kind {
            TraceKind::Release { wp, station } => {
                [0, i(wp.ty.index()), wp.k as i64, i(station.index()), 0, 0]
            }
            TraceKind::Decide { robot, action: None } => [1, i(robot.index()), -1, -1, -1, 0],
            TraceKind::Decide { robot, action: Some(m) } => {
                let l = sc.link(m.link);
                [1, i(robot.index()), i(l.from.index()), i(l.to.index()), i(m.ty.index()), 0]
            }
            TraceKind::MoveStart { robot, wp, from, to } => {
                [2, i(robot.index()), i(wp.ty.index()), wp.k as i64, i(from.index()), i(to.index())]
            }
            TraceKind::Pick { robot, wp, station } => {
                [3, i(robot.index()), i(wp.ty.index()), wp.k as i64, i(station.index()), 0]
            }
            TraceKind::Place { robot, wp, station } => {
                [4, i(robot.index()), i(wp.ty.index()), wp.k as i64, i(station.index()), 0]
            }
            TraceKind::ProcessStart { station, wp, until } => {
                [5, i(station.index()), i(wp.ty.index()), wp.k as i64, until as i64, 0]
            }
            TraceKind::ProcessEnd { station, wp } => {
                [6, i(station.index()), i(wp.ty.index()), wp.k as i64, 0, 0]
            }
            TraceKind::Complete { wp } => [7, i(wp.ty.index()), wp.k as i64, 0, 0, 0],
            TraceKind::EpisodeEnd { reason, makespan } => {
                let code = REASONS.iter().position(|r| *r == reason.to_string()).unwrap_or(0);
                [8, i(code), makespan as i64, 0, 0, 0]
            }
        };
        out.push(e.t as i64);
        out.extend_from_slice(&rec);
    }
    out
}

fn run_json(sc: &Scenario, run: &Run) -> Value {
    let end = run.events.iter().rev().find_map(|e| match e.kind {
        TraceKind::EpisodeEnd { reason, makespan } => Some((reason, makespan)),
        _ => None,
    });
    let last_t = run.events.last().map_or(0, |e| e.t);
    let cycle = state::deadlock_cycle(sc, run.events);
    json!({
        "label": run.label,
        "seed": run.seed,
        "reason": end.map(|e| e.0),
        "makespan": end.map_or(last_t, |e| e.1),
        "end": last_t,
        "events": events_flat(sc, run.events),
        "deadlock": {
            "stations": cycle.stations.iter().map(|s| s.index()).collect::<Vec<_>>(),
            "wps": cycle.wps.iter().map(|w| [w.ty.index() as u64, w.k]).collect::<Vec<_>>(),
        },
    })
}

/// JSON text safe inside a `<script>` element: `<`, `>`, `&`, U+2028 and U+2029 as `\uXXXX`.
/// These characters occur in JSON text only inside strings, where the escapes mean the same.
pub fn script_safe_json(v: &Value) -> String {
    let raw = serde_json::to_string(v).unwrap_or_else(|_| "null".to_owned());
    let mut out = String::with_capacity(raw.len() + raw.len() / 64);
    for c in raw.chars() {
        match c {
            '<' => out.push_str("\\u003c"),
            '>' => out.push_str("\\u003e"),
            '&' => out.push_str("\\u0026"),
            '\u{2028}' => out.push_str("\\u2028"),
            '\u{2029}' => out.push_str("\\u2029"),
            c => out.push(c),
        }
    }
    out
}

fn html_text(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The page for `runs` (one, or two in lock-step) of scenario `sc`.
pub fn html(sc: &Scenario, title: &str, runs: &[Run]) -> String {
    let data = json!({
        "format": "rmc-page",
        "version": 1,
        "title": title,
        "stride": STRIDE,
        "reasons": REASONS,
        "palette": PALETTE,
        "cell": cell_json(sc),
        "runs": runs.iter().map(|r| run_json(sc, r)).collect::<Vec<_>>(),
    });
    let data = script_safe_json(&data);
    let title = html_text(title);
    // One pass over the template, so nothing inserted is searched for markers again.
    let mut out = String::with_capacity(TEMPLATE.len() + CSS.len() + JS.len() + data.len());
    let mut rest = TEMPLATE;
    while let Some(i) = rest.find("{{") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        let j = after.find("}}").unwrap_or(after.len());
        match &after[..j] {
            "CSS" => out.push_str(CSS),
            "JS" => out.push_str(JS),
            "DATA" => out.push_str(&data),
            "TITLE" => out.push_str(&title),
            other => {
                out.push_str("{{");
                out.push_str(other);
                out.push_str("}}");
            }
        }
        rest = after.get(j + 2..).unwrap_or("");
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_safe_json_leaves_no_markup_and_reads_back_the_same() {
        let name = "</script><script>alert(1)</script> & \u{2028}\u{2029}";
        let v = json!({"name": name});
        let s = script_safe_json(&v);
        for bad in ['<', '>', '&', '\u{2028}', '\u{2029}'] {
            assert!(!s.contains(bad), "{s}");
        }
        let back: Value = serde_json::from_str(&s).unwrap();
        assert_eq!(back["name"], name);
    }

    #[test]
    fn the_inline_assets_cannot_close_their_elements() {
        assert!(!JS.to_ascii_lowercase().contains("</script"));
        assert!(!CSS.to_ascii_lowercase().contains("</style"));
        for marker in ["{{CSS}}", "{{JS}}", "{{DATA}}", "{{TITLE}}"] {
            assert_eq!(TEMPLATE.matches(marker).count(), 1, "{marker}");
        }
    }
}
