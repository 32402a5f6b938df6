//! Reading a saved JSON Lines trace back into typed events, resolved against its scenario:
//! every malformed line is an error naming the file, the line and what is wrong.

use std::collections::HashMap;
use std::path::Path;

use rmc_engine::trace::{TraceEvent, TraceKind, WpRef, TRACE_VERSION};
use rmc_engine::{EndReason, LinkId, Move, RobotId, Scenario, StationId, WpType};
use serde_json::Value;

use crate::InvalidInput;

/// A trace read from a file: its seed and its events.
#[derive(Debug)]
pub struct LoadedTrace {
    pub seed: u64,
    pub events: Vec<TraceEvent>,
}

struct Names<'a> {
    stations: HashMap<&'a str, StationId>,
    robots: HashMap<&'a str, RobotId>,
    types: HashMap<&'a str, WpType>,
    /// Links by their ends; several links may join the same two stations (one per type).
    links: HashMap<(StationId, StationId), Vec<LinkId>>,
}

impl<'a> Names<'a> {
    fn new(sc: &'a Scenario) -> Names<'a> {
        Names {
            stations: sc.station_names(),
            robots: sc.robot_ids().map(|r| (sc.robot(r).name.as_str(), r)).collect(),
            types: sc.type_ids().map(|t| (sc.wp_type(t).name.as_str(), t)).collect(),
            links: sc.cell().link_ids().fold(HashMap::new(), |mut m, l| {
                m.entry((sc.link(l).from, sc.link(l).to)).or_insert_with(Vec::new).push(l);
                m
            }),
        }
    }
}

fn field<'v>(v: &'v Value, key: &str) -> Result<&'v Value, String> {
    v.get(key).ok_or_else(|| format!("missing field \"{key}\""))
}

fn text<'v>(v: &'v Value, key: &str) -> Result<&'v str, String> {
    field(v, key)?.as_str().ok_or_else(|| format!("field \"{key}\" is not a string"))
}

fn int(v: &Value, key: &str) -> Result<u64, String> {
    field(v, key)?.as_u64().ok_or_else(|| format!("field \"{key}\" is not a non-negative integer"))
}

impl Names<'_> {
    fn station_named(&self, name: &str, sc_name: &str) -> Result<StationId, String> {
        self.stations.get(name).copied().ok_or_else(|| format!("no station \"{name}\" in scenario {sc_name}"))
    }

    fn station(&self, v: &Value, key: &str, sc_name: &str) -> Result<StationId, String> {
        self.station_named(text(v, key)?, sc_name)
    }

    fn robot(&self, v: &Value, sc_name: &str) -> Result<RobotId, String> {
        let name = text(v, "robot")?;
        self.robots.get(name).copied().ok_or_else(|| format!("no robot \"{name}\" in scenario {sc_name}"))
    }

    fn ty_named(&self, name: &str, sc_name: &str) -> Result<WpType, String> {
        self.types
            .get(name)
            .copied()
            .ok_or_else(|| format!("no workpiece type \"{name}\" in scenario {sc_name}"))
    }

    fn wp(&self, v: &Value, sc_name: &str) -> Result<WpRef, String> {
        let id = text(v, "wp")?;
        let (ty, k) =
            id.rsplit_once('#').ok_or_else(|| format!("workpiece \"{id}\" is not of the form TYPE#k"))?;
        let k = k.parse().map_err(|_| format!("workpiece \"{id}\" is not of the form TYPE#k"))?;
        Ok(WpRef { ty: self.ty_named(ty, sc_name)?, k })
    }

    fn action(&self, v: &Value, sc: &Scenario, robot: RobotId) -> Result<Option<Move>, String> {
        let sc_name = sc.name();
        let a = field(v, "action")?;
        if a.as_str() == Some("wait") {
            return Ok(None);
        }
        let ends = a
            .get("link")
            .and_then(Value::as_array)
            .filter(|l| l.len() == 2)
            .and_then(|l| Some((l[0].as_str()?, l[1].as_str()?)))
            .ok_or("field \"action\" is neither \"wait\" nor {\"link\":[from,to],\"type\":T}")?;
        let (from, to) = (self.station_named(ends.0, sc_name)?, self.station_named(ends.1, sc_name)?);
        let ty = self.ty_named(text(a, "type")?, sc_name)?;
        let links = self.links.get(&(from, to)).map_or(&[][..], Vec::as_slice);
        if links.is_empty() {
            return Err(format!("no link {} -> {} in scenario {sc_name}", ends.0, ends.1));
        }
        // The robot's own action for these ends and this type.
        let link = links
            .iter()
            .copied()
            .find(|&l| sc.robot(robot).actions.contains(&Move { link: l, ty }))
            .ok_or_else(|| {
            format!(
                "robot {} has no action {} -> {} for type {}",
                sc.robot(robot).name,
                ends.0,
                ends.1,
                sc.wp_type(ty).name
            )
        })?;
        Ok(Some(Move { link, ty }))
    }
}

fn end_reason(s: &str) -> Result<EndReason, String> {
    [EndReason::TargetReached, EndReason::Deadlock, EndReason::TimeLimit, EndReason::DecisionLimit]
        .into_iter()
        .find(|r| r.to_string() == s)
        .ok_or_else(|| format!("unknown end reason \"{s}\""))
}

fn event(v: &Value, n: &Names, scenario: &Scenario) -> Result<TraceEvent, String> {
    let sc = scenario.name();
    let t = int(v, "t")?;
    let kind = match text(v, "ev")? {
        "release" => {
            let wp = n.wp(v, sc)?;
            if n.ty_named(text(v, "type")?, sc)? != wp.ty {
                return Err("field \"type\" differs from the workpiece's type".into());
            }
            TraceKind::Release { wp, station: n.station(v, "station", sc)? }
        }
        "decide" => {
            let robot = n.robot(v, sc)?;
            TraceKind::Decide { robot, action: n.action(v, scenario, robot)? }
        }
        "move_start" => TraceKind::MoveStart {
            robot: n.robot(v, sc)?,
            wp: n.wp(v, sc)?,
            from: n.station(v, "from", sc)?,
            to: n.station(v, "to", sc)?,
        },
        "pick" => TraceKind::Pick {
            robot: n.robot(v, sc)?,
            wp: n.wp(v, sc)?,
            station: n.station(v, "station", sc)?,
        },
        "place" => TraceKind::Place {
            robot: n.robot(v, sc)?,
            wp: n.wp(v, sc)?,
            station: n.station(v, "station", sc)?,
        },
        "process_start" => TraceKind::ProcessStart {
            station: n.station(v, "station", sc)?,
            wp: n.wp(v, sc)?,
            until: int(v, "until")?,
        },
        "process_end" => TraceKind::ProcessEnd { station: n.station(v, "station", sc)?, wp: n.wp(v, sc)? },
        "complete" => TraceKind::Complete { wp: n.wp(v, sc)? },
        "episode_end" => {
            TraceKind::EpisodeEnd { reason: end_reason(text(v, "reason")?)?, makespan: int(v, "makespan")? }
        }
        "header" => return Err("a second header".into()),
        other => return Err(format!("unknown event \"{other}\"")),
    };
    Ok(TraceEvent { t, kind })
}

/// Parses `text` (the content of `path`) as a trace of `sc`. The header must name `sc`; events
/// must be in time order.
pub fn parse(src: &str, path: &Path, sc: &Scenario) -> Result<LoadedTrace, InvalidInput> {
    let shown = path.display();
    let at = |line: usize, msg: String| InvalidInput(format!("{shown}:{line}: {msg}"));
    let mut lines = src.lines().enumerate().map(|(i, l)| (i + 1, l)).filter(|(_, l)| !l.trim().is_empty());
    let Some((hl, header)) = lines.next() else {
        return Err(InvalidInput(format!("{shown}: empty trace, expected a header line first")));
    };
    let parse_line = |line: usize, l: &str| -> Result<Value, InvalidInput> {
        serde_json::from_str(l).map_err(|e| {
            InvalidInput(format!(
                "{shown}:{line}:{}: not JSON: {}",
                e.column(),
                strip_position(&e.to_string())
            ))
        })
    };
    let h = parse_line(hl, header)?;
    if h.get("ev").and_then(Value::as_str) != Some("header") {
        return Err(at(hl, "expected the header {\"ev\":\"header\",…} as the first line".into()));
    }
    let version = int(&h, "version").map_err(|e| at(hl, format!("header: {e}")))?;
    if version != u64::from(TRACE_VERSION) {
        return Err(at(hl, format!("trace version {version}; this rmc reads version {TRACE_VERSION}")));
    }
    let name = text(&h, "scenario").map_err(|e| at(hl, format!("header: {e}")))?;
    if name != sc.name() {
        return Err(at(
            hl,
            format!(
                "the trace is of scenario \"{name}\", not of \"{}\"; give the scenario it was recorded on",
                sc.name()
            ),
        ));
    }
    let seed = int(&h, "seed").map_err(|e| at(hl, format!("header: {e}")))?;
    let names = Names::new(sc);
    let mut events = Vec::new();
    let mut last = 0;
    for (line, l) in lines {
        let v = parse_line(line, l)?;
        let e = event(&v, &names, sc).map_err(|m| at(line, m))?;
        if e.t < last {
            return Err(at(line, format!("time {} is before the previous event's {last}", e.t)));
        }
        last = e.t;
        events.push(e);
    }
    Ok(LoadedTrace { seed, events })
}

/// serde_json's message without its own " at line 1 column N" (the caller gives the position).
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(i) => msg[..i].to_owned(),
        None => msg.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use rmc_engine::policy::Baseline;
    use rmc_engine::{trace, Sim, SimConfig};

    use super::*;

    fn shipped(name: &str) -> Scenario {
        let path = format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
        Scenario::from_ron(&std::fs::read_to_string(&path).unwrap(), name).unwrap()
    }

    #[test]
    fn a_written_trace_reads_back_as_the_same_events() {
        for name in ["srmc.ron", "srmc-shared.ron", "grmc.ron", "flex.ron"] {
            let sc = Arc::new(shipped(name));
            for policy in Baseline::ALL {
                let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
                rmc_engine::policy::run(&mut sim, 5, policy.controller().as_mut()).unwrap();
                let text = trace::to_jsonl(&sc, 5, sim.trace());
                let back = parse(&text, Path::new("t.jsonl"), &sc).unwrap();
                assert_eq!(back.seed, 5);
                assert_eq!(back.events.len(), sim.trace().len());
                for (i, (a, b)) in back.events.iter().zip(sim.trace()).enumerate() {
                    assert_eq!(a, b, "{name} {} event {i}", policy.name());
                }
            }
        }
    }

    fn error(text: &str) -> String {
        parse(text, Path::new("t.jsonl"), &shipped("srmc.ron")).unwrap_err().0
    }

    #[test]
    fn a_malformed_trace_names_the_line_and_what_is_wrong() {
        let h = r#"{"ev":"header","version":1,"scenario":"srmc","seed":1,"tick_ms":1}"#;
        let cases = [
            (String::new(), "t.jsonl: empty trace, expected a header line first"),
            (format!("{h}\n{{\"t\":0,\"ev\":\"release\"\n"), "t.jsonl:2:"),
            (r#"{"ev":"header","version":1,"scenario":"grmc","seed":1,"tick_ms":1}"#.into(), "t.jsonl:1: the trace is of scenario \"grmc\", not of \"srmc\""),
            (r#"{"ev":"header","version":9,"scenario":"srmc","seed":1}"#.into(), "t.jsonl:1: trace version 9"),
            (r#"{"t":0,"ev":"release"}"#.into(), "t.jsonl:1: expected the header"),
            (format!("{h}\n{{\"t\":0,\"ev\":\"pick\",\"robot\":\"cobra\",\"wp\":\"WP1#0\",\"station\":\"M9\"}}"), "t.jsonl:2: no station \"M9\" in scenario srmc"),
            (format!("{h}\n\n{{\"t\":0,\"ev\":\"pick\",\"robot\":\"r2\",\"wp\":\"WP1#0\",\"station\":\"M1\"}}"), "t.jsonl:3: no robot \"r2\""),
            (format!("{h}\n{{\"t\":0,\"ev\":\"complete\",\"wp\":\"WP1\"}}"), "t.jsonl:2: workpiece \"WP1\" is not of the form TYPE#k"),
            (format!("{h}\n{{\"t\":-1,\"ev\":\"complete\",\"wp\":\"WP1#0\"}}"), "t.jsonl:2: field \"t\" is not a non-negative integer"),
            (format!("{h}\n{{\"t\":5,\"ev\":\"complete\",\"wp\":\"WP1#0\"}}\n{{\"t\":4,\"ev\":\"complete\",\"wp\":\"WP1#1\"}}"), "t.jsonl:3: time 4 is before the previous event's 5"),
            (format!("{h}\n{{\"t\":0,\"ev\":\"teleport\"}}"), "t.jsonl:2: unknown event \"teleport\""),
            (format!("{h}\n{{\"t\":0,\"ev\":\"decide\",\"robot\":\"cobra\",\"action\":{{\"link\":[\"M3\",\"IB1\"],\"type\":\"WP1\"}}}}"), "t.jsonl:2: no link M3 -> IB1 in scenario srmc"),
            (format!("{h}\n{{\"t\":0,\"ev\":\"episode_end\",\"reason\":\"bored\",\"makespan\":0}}"), "t.jsonl:2: unknown end reason \"bored\""),
        ];
        for (text, want) in cases {
            let e = error(&text);
            assert!(e.starts_with(want), "{e:?} does not start with {want:?}");
        }
    }
}
