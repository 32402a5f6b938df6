//! The trace checker: replays a JSON Lines trace against its scenario and asserts the physics
//! of CELL-MODEL.md — conservation, capacities, one transfer per robot at a time, route order,
//! travel and process durations, reservations, a monotone clock, and the §6 fields.

use std::collections::HashMap;

use anyhow::{anyhow, bail, ensure, Context, Result};
use rmc_engine::rng::Dist;
use rmc_engine::{RobotId, Scenario, StationId, StationKind, Tick};
use serde_json::Value;

#[derive(Clone, Debug, PartialEq)]
enum Place {
    At(StationId),
    Carried(RobotId),
    Done,
}

#[derive(Clone, Debug)]
struct Wp {
    ty: usize,
    place: Place,
    step: usize,
    /// Processing at its machine has finished (or it never was processed there).
    ready: bool,
    reserved: bool,
}

#[derive(Clone, Debug)]
struct Transfer {
    wp: String,
    from: StationId,
    to: StationId,
    start: Tick,
    picked_at: Option<Tick>,
}

#[derive(Clone, Debug)]
struct RobotSt {
    pos: StationId,
    transfer: Option<Transfer>,
}

fn field<'a>(v: &'a Value, key: &str) -> Result<&'a Value> {
    v.get(key).ok_or_else(|| anyhow!("missing field \"{key}\" in {v}"))
}

fn text<'a>(v: &'a Value, key: &str) -> Result<&'a str> {
    field(v, key)?.as_str().ok_or_else(|| anyhow!("field \"{key}\" is not a string in {v}"))
}

fn num(v: &Value, key: &str) -> Result<u64> {
    field(v, key)?.as_u64().ok_or_else(|| anyhow!("field \"{key}\" is not an integer in {v}"))
}

/// What a replay found, for tests that want more than "the physics held".
#[derive(Debug, Default)]
pub struct Replay {
    pub reason: String,
    pub makespan: Tick,
    pub completed: Vec<u64>,
}

/// Replays `jsonl` against `sc`; an `Err` names the first violated rule and the line.
pub fn check_trace(sc: &Scenario, jsonl: &str) -> Result<Replay> {
    let station = sc.station_names();
    let robot: HashMap<&str, RobotId> = sc.robot_ids().map(|r| (sc.robot(r).name.as_str(), r)).collect();
    let ty_of: HashMap<&str, usize> =
        sc.types.iter().enumerate().map(|(i, t)| (t.name.as_str(), i)).collect();
    let st = |name: &str| station.get(name).copied().ok_or_else(|| anyhow!("unknown station {name}"));

    let mut wps: HashMap<String, Wp> = HashMap::new();
    let mut robots: Vec<RobotSt> =
        sc.robots.iter().map(|r| RobotSt { pos: r.home, transfer: None }).collect();
    let mut occupancy = vec![0u32; sc.cell.station_count()];
    let mut reserved = vec![0u32; sc.cell.station_count()];
    let mut processing: HashMap<StationId, (String, Tick)> = HashMap::new();
    let mut last_place: Option<(Tick, String, StationId)> = None;
    let mut completed = vec![0u64; sc.types.len()];
    let mut clock = 0;
    let mut ended = None;
    let mut lines = jsonl.lines();

    let header: Value = serde_json::from_str(lines.next().context("empty trace")?)?;
    ensure!(text(&header, "ev")? == "header", "first line is not the header");
    ensure!(num(&header, "version")? == 1 && num(&header, "tick_ms")? == 1, "bad header {header}");
    ensure!(text(&header, "scenario")? == sc.name, "header names another scenario");
    num(&header, "seed")?;

    for (i, line) in lines.enumerate() {
        let lineno = i + 2;
        let v: Value = serde_json::from_str(line).with_context(|| format!("line {lineno}: not JSON"))?;
        let t = num(&v, "t")?;
        let ev = text(&v, "ev")?;
        let at = || format!("line {lineno} (t={t}, {ev})");
        ensure!(ended.is_none(), "{}: event after episode_end", at());
        ensure!(t >= clock, "{}: clock went back from {clock}", at());
        clock = t;
        match ev {
            "release" => {
                let name = text(&v, "wp")?.to_owned();
                let ty = *ty_of.get(text(&v, "type")?).context("unknown type")?;
                let s = st(text(&v, "station")?)?;
                ensure!(s == sc.types[ty].source, "{}: released away from its source", at());
                ensure!(name.starts_with(&format!("{}#", sc.types[ty].name)), "{}: bad id {name}", at());
                ensure!(!wps.contains_key(&name), "{}: {name} released twice", at());
                wps.insert(name, Wp { ty, place: Place::At(s), step: 0, ready: true, reserved: false });
            }
            "decide" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                ensure!(robots[r.index()].transfer.is_none(), "{}: a busy robot decided", at());
                let action = field(&v, "action")?;
                if action.as_str() != Some("wait") {
                    let link = field(action, "link")?.as_array().context("link is not a list")?;
                    ensure!(link.len() == 2, "{}: link needs two stations", at());
                    text(action, "type")?;
                }
            }
            "move_start" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let (from, to) = (st(text(&v, "from")?)?, st(text(&v, "to")?)?);
                let name = text(&v, "wp")?.to_owned();
                let rs = &mut robots[r.index()];
                ensure!(rs.transfer.is_none(), "{}: robot already busy (two transfers at once)", at());
                let wp = wps.get_mut(&name).with_context(|| format!("{}: unknown workpiece {name}", at()))?;
                ensure!(wp.place == Place::At(from), "{}: {name} is not at {from:?}", at());
                ensure!(!wp.reserved, "{}: {name} already reserved", at());
                ensure!(wp.ready, "{}: {name} still in process", at());
                let def = &sc.types[wp.ty];
                let link_ok = sc.cell.link_ids().any(|l| {
                    let l = sc.link(l);
                    l.from == from
                        && l.to == to
                        && l.robots.contains(&r)
                        && l.types.iter().any(|t| t.index() == wp.ty)
                });
                ensure!(link_ok, "{}: no link {from:?}->{to:?} for this robot and type", at());
                match sc.station(to).kind {
                    StationKind::Machine => ensure!(
                        def.route.get(wp.step).is_some_and(|alts| alts.contains(&to)),
                        "{}: {name} sent to a machine out of route order",
                        at()
                    ),
                    StationKind::Sink => {
                        ensure!(wp.step == def.route.len(), "{}: {name} sent out unfinished", at())
                    }
                    StationKind::Buffer => {}
                    StationKind::Source => bail!("{}: move into a source", at()),
                }
                let cap = sc.station(to).capacity;
                if sc.station(to).is_bounded() {
                    ensure!(
                        occupancy[to.index()] + reserved[to.index()] < cap,
                        "{}: no free capacity at {to:?} (reservations not honoured)",
                        at()
                    );
                    reserved[to.index()] += 1;
                }
                wp.reserved = true;
                rs.transfer = Some(Transfer { wp: name, from, to, start: t, picked_at: None });
            }
            "pick" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let s = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?;
                let rs = &mut robots[r.index()];
                let tr =
                    rs.transfer.as_mut().with_context(|| format!("{}: pick without a transfer", at()))?;
                ensure!(
                    tr.wp == name && tr.from == s && tr.picked_at.is_none(),
                    "{}: pick does not match its move",
                    at()
                );
                let expect = tr.start + sc.travel(r, rs.pos, s) + sc.robot(r).pick;
                ensure!(t == expect, "{}: pick at {t}, travel and pick time say {expect}", at());
                tr.picked_at = Some(t);
                let wp = wps.get_mut(name).context("unknown workpiece")?;
                if sc.station(s).is_bounded() {
                    occupancy[s.index()] -= 1;
                }
                wp.place = Place::Carried(r);
                rs.pos = s;
            }
            "place" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let s = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?.to_owned();
                let rs = &mut robots[r.index()];
                let tr = rs.transfer.take().with_context(|| format!("{}: place without a transfer", at()))?;
                let picked = tr.picked_at.with_context(|| format!("{}: place before pick", at()))?;
                ensure!(tr.wp == name && tr.to == s, "{}: place does not match its move", at());
                let link = sc
                    .cell
                    .link_ids()
                    .find(|&l| {
                        sc.link(l).from == tr.from && sc.link(l).to == s && sc.link(l).robots.contains(&r)
                    })
                    .context("no link")?;
                let expect = picked + sc.link_travel(r, link) + sc.robot(r).place;
                ensure!(t == expect, "{}: place at {t}, travel and place time say {expect}", at());
                let wp = wps.get_mut(&name).context("unknown workpiece")?;
                ensure!(wp.place == Place::Carried(r), "{}: {name} is not on this robot", at());
                wp.reserved = false;
                rs.pos = s;
                if sc.station(s).is_bounded() {
                    reserved[s.index()] -= 1;
                    occupancy[s.index()] += 1;
                    ensure!(
                        occupancy[s.index()] <= sc.station(s).capacity,
                        "{}: capacity exceeded at {s:?}",
                        at()
                    );
                }
                wp.place = Place::At(s);
                wp.ready = sc.station(s).kind != StationKind::Machine;
                last_place = Some((t, name, s));
            }
            "process_start" => {
                let s = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?.to_owned();
                let until = num(&v, "until")?;
                ensure!(
                    last_place.as_ref() == Some(&(t, name.clone(), s)),
                    "{}: processing does not start with the place",
                    at()
                );
                let wp = &wps[&name];
                let ty = rmc_engine::WpType(wp.ty as u32);
                let d = until - t;
                match sc.process_time(s, ty).context("no processing time")? {
                    Dist::Fixed(x) => {
                        ensure!(d == *x, "{}: processing took {d}, the scenario says {x}", at())
                    }
                    Dist::Uniform(a, b) => ensure!(
                        (a.round() as u64..=b.round() as u64).contains(&d),
                        "{}: out of Uniform bounds",
                        at()
                    ),
                    Dist::Triangular(a, _, b) => {
                        ensure!(
                            (a.round() as u64..=b.round() as u64).contains(&d),
                            "{}: out of Triangular bounds",
                            at()
                        )
                    }
                    Dist::Normal(..) | Dist::Exponential(..) => {}
                }
                ensure!(
                    processing.insert(s, (name, until)).is_none(),
                    "{}: machine already processing",
                    at()
                );
            }
            "process_end" => {
                let s = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?;
                let (w, until) =
                    processing.remove(&s).with_context(|| format!("{}: nothing in process", at()))?;
                ensure!(w == name && until == t, "{}: process_end does not match its start", at());
                let wp = wps.get_mut(name).context("unknown workpiece")?;
                wp.step += 1;
                wp.ready = true;
            }
            "complete" => {
                let name = text(&v, "wp")?;
                let wp = wps.get_mut(name).context("unknown workpiece")?;
                let def = &sc.types[wp.ty];
                ensure!(text(&v, "type")? == def.name, "{}: wrong type", at());
                ensure!(wp.place == Place::At(def.sink), "{}: completed away from its sink", at());
                ensure!(wp.step == def.route.len(), "{}: completed before its route", at());
                wp.place = Place::Done;
                completed[wp.ty] += 1;
            }
            "episode_end" => {
                let reason = text(&v, "reason")?.to_owned();
                let makespan = num(&v, "makespan")?;
                ensure!(makespan == t, "{}: makespan is not the end time", at());
                match reason.as_str() {
                    "target_reached" => ensure!(
                        sc.types.iter().zip(&completed).all(|(d, &c)| c == d.quantity),
                        "{}: target_reached with {completed:?} completed",
                        at()
                    ),
                    "deadlock" => {
                        ensure!(
                            robots.iter().all(|r| r.transfer.is_none()),
                            "{}: deadlock while a robot is busy",
                            at()
                        );
                        ensure!(processing.is_empty(), "{}: deadlock while a machine processes", at());
                    }
                    "time_limit" | "decision_limit" => {}
                    other => bail!("{}: unknown reason {other}", at()),
                }
                ended = Some((reason, makespan));
            }
            other => bail!("line {lineno}: unknown event {other}"),
        }
        // Conservation: every released workpiece is in exactly one place, and the counts add up.
        let in_cell =
            wps.values().filter(|w| matches!(w.place, Place::At(s) if sc.station(s).is_bounded())).count();
        ensure!(in_cell as u32 == occupancy.iter().sum::<u32>(), "{}: workpieces lost or duplicated", at());
    }
    let (reason, makespan) = ended.context("trace has no episode_end")?;
    Ok(Replay { reason, makespan, completed })
}
