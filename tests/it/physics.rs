//! The trace checker: replays a JSON Lines trace against its scenario and asserts the physics
//! of CELL-MODEL.md — conservation, capacities, one transfer per robot at a time, route order,
//! travel and process durations, reservations, release times, FIFO order, decisions only for
//! idle robots with a feasible move, a monotone clock, what each episode end claims, and the §6
//! fields.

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
    /// When it arrived where it is, as (time, line): the FIFO order of a buffer.
    arrived: (Tick, usize),
}

#[derive(Clone, Debug)]
struct Transfer {
    wp: String,
    ty: usize,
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
    pub decisions: u64,
}

/// The cell as the trace has built it so far.
struct State<'a> {
    sc: &'a Scenario,
    wps: HashMap<String, Wp>,
    robots: Vec<RobotSt>,
    occupancy: Vec<u32>,
    reserved: Vec<u32>,
}

impl State<'_> {
    /// The workpiece a move of type `ty` takes from `a`: at a source the lowest id, at a buffer
    /// the oldest arrival (FIFO per type), at a machine the finished one.
    fn available(&self, a: StationId, ty: usize) -> Option<&str> {
        self.wps
            .iter()
            .filter(|(_, w)| w.ty == ty && w.place == Place::At(a) && !w.reserved && w.ready)
            .min_by_key(|(_, w)| w.arrived)
            .map(|(n, _)| n.as_str())
    }

    /// Whether `mv` is feasible for an idle robot now (CELL-MODEL.md §4).
    fn feasible(&self, mv: rmc_engine::Move) -> bool {
        let sc = self.sc;
        let l = sc.link(mv.link);
        let b = l.to;
        let st = sc.station(b);
        if st.is_bounded() && self.occupancy[b.index()] + self.reserved[b.index()] >= st.capacity {
            return false;
        }
        let Some(name) = self.available(l.from, mv.ty.index()) else { return false };
        let wp = &self.wps[name];
        let def = &sc.types()[wp.ty];
        match st.kind {
            StationKind::Machine => def.route.get(wp.step).is_some_and(|alts| alts.contains(&b)),
            StationKind::Buffer => true,
            StationKind::Sink => wp.step == def.route.len() && b == def.sink,
            StationKind::Source => false,
        }
    }

    fn any_feasible(&self, r: RobotId) -> bool {
        self.sc.robot(r).actions.iter().any(|&m| self.feasible(m))
    }

    /// The robot's move along `from -> to` for type `ty`: (from, to, type, robot) names at most
    /// one link, since validation refuses duplicates.
    fn find_move(&self, r: RobotId, from: StationId, to: StationId, ty: usize) -> Option<rmc_engine::Move> {
        self.sc.robot(r).actions.iter().copied().find(|m| {
            let l = self.sc.link(m.link);
            l.from == from && l.to == to && m.ty.index() == ty
        })
    }
}

/// Releases due by time `t`: everything at 0, or one every `interval` from 0.
/// A length or speed as a whole number of thousandths (micrometres, µm/s), when it is one.
fn thousandths(v: f64) -> Option<i128> {
    let k = (v * 1000.0).round();
    (k.abs() < 1e15 && (v * 1000.0 - k).abs() < 1e-6).then_some(k as i128)
}

/// Empty travel ticks, computed apart from the engine: the least `t` with
/// `t * speed >= euclid(a, b)` (CELL-MODEL.md §2, exact at whole ticks by §9), in integers
/// for positions and speeds given to three decimals (every shipped and generated cell);
/// otherwise the engine's own answer, which cannot be checked independently.
pub fn travel(sc: &Scenario, r: RobotId, a: StationId, b: StationId) -> Tick {
    if a == b {
        return 0;
    }
    let (pa, pb, speed) = (sc.station(a).pos, sc.station(b).pos, sc.robot(r).speed);
    let (Some(ax), Some(ay), Some(bx), Some(by), Some(v)) =
        (thousandths(pa.0), thousandths(pa.1), thousandths(pb.0), thousandths(pb.1), thousandths(speed))
    else {
        return sc.travel(r, a, b);
    };
    // t ms at v µm/s cover t * v / 1000 µm: t * v >= 1000 * euclid, squared.
    let need = ((bx - ax).pow(2) + (by - ay).pow(2)) as u128 * 1_000_000;
    let v = v as u128;
    let mut t = ((need as f64).sqrt() / v as f64) as u128;
    while (t * v).pow(2) < need {
        t += 1;
    }
    while t > 0 && ((t - 1) * v).pow(2) >= need {
        t -= 1;
    }
    t as Tick
}

/// Loaded travel ticks of the link `from -> to` for `r`: the robot's override, else the
/// link's, else positions.
pub fn loaded_travel(sc: &Scenario, r: RobotId, link: rmc_engine::LinkId) -> Tick {
    let l = sc.link(link);
    l.robot_durations
        .iter()
        .find(|(rr, _)| *rr == r)
        .map(|&(_, t)| t)
        .or(l.duration)
        .unwrap_or_else(|| travel(sc, r, l.from, l.to))
}

fn due(def: &rmc_engine::WpTypeDef, t: Tick) -> u64 {
    match def.interval {
        None => def.quantity,
        Some(dt) => (t / dt).saturating_add(1).min(def.quantity),
    }
}

/// Replays `jsonl` against `sc`; an `Err` names the first violated rule and the line.
pub fn check_trace(sc: &Scenario, jsonl: &str) -> Result<Replay> {
    let station = sc.station_names();
    let robot: HashMap<&str, RobotId> = sc.robot_ids().map(|r| (sc.robot(r).name.as_str(), r)).collect();
    let ty_of: HashMap<&str, usize> =
        sc.types().iter().enumerate().map(|(i, t)| (t.name.as_str(), i)).collect();
    let st = |name: &str| station.get(name).copied().ok_or_else(|| anyhow!("unknown station {name}"));
    let ty_named = |name: &str| ty_of.get(name).copied().ok_or_else(|| anyhow!("unknown type {name}"));

    let mut s = State {
        sc,
        wps: HashMap::new(),
        robots: sc.robots().iter().map(|r| RobotSt { pos: r.home, transfer: None }).collect(),
        occupancy: vec![0u32; sc.cell().station_count()],
        reserved: vec![0u32; sc.cell().station_count()],
    };
    let mut processing: HashMap<StationId, (String, Tick)> = HashMap::new();
    let mut released = vec![0u64; sc.types().len()];
    let mut completed = vec![0u64; sc.types().len()];
    let mut decisions = 0u64;
    // The line that must come next: (event, field, its value), and why.
    let mut expect: Option<(&str, &str, String, &str)> = None;
    let mut last_place: Option<(Tick, String, StationId)> = None;
    let mut clock = 0;
    // Decision rounds: the line of the last event of the current instant, and of each robot's
    // last decision. After an instant with events every idle robot with a feasible move has
    // been asked (CELL-MODEL.md §4), so a missed one means feasibility went stale.
    let mut last_event_line = 0usize;
    let mut instant_has_events = false;
    let mut last_decide = vec![0usize; sc.robots().len()];
    let all_asked = |s: &State, last_event_line: usize, last_decide: &[usize], t: Tick| -> Result<()> {
        for r in sc.robot_ids() {
            ensure!(
                s.robots[r.index()].transfer.is_some()
                    || last_decide[r.index()] > last_event_line
                    || !s.any_feasible(r),
                "t={t}: robot {} had a feasible move but was not asked after the events of the instant",
                sc.robot(r).name
            );
        }
        Ok(())
    };
    let mut ended = None;
    let mut lines = jsonl.lines();

    let header: Value = serde_json::from_str(lines.next().context("empty trace")?)?;
    ensure!(text(&header, "ev")? == "header", "first line is not the header");
    ensure!(num(&header, "version")? == 1 && num(&header, "tick_ms")? == 1, "bad header {header}");
    ensure!(text(&header, "scenario")? == sc.name(), "header names another scenario");
    num(&header, "seed")?;

    for (i, line) in lines.enumerate() {
        let lineno = i + 2;
        let v: Value = serde_json::from_str(line).with_context(|| format!("line {lineno}: not JSON"))?;
        let t = num(&v, "t")?;
        let ev = text(&v, "ev")?;
        let at = || format!("line {lineno} (t={t}, {ev})");
        ensure!(ended.is_none(), "{}: event after episode_end", at());
        ensure!(t >= clock, "{}: clock went back from {clock}", at());
        ensure!(t <= sc.limits().time, "{}: past the time limit {}", at(), sc.limits().time);
        if let Some((want, key, who, why)) = expect.take() {
            let got = v.get(key).and_then(Value::as_str).unwrap_or("");
            ensure!(ev == want && got == who, "{}: expected {want} of {who} ({why})", at());
        }
        if t > clock && instant_has_events {
            all_asked(&s, last_event_line, &last_decide, clock)?;
            instant_has_events = false;
        }
        if matches!(ev, "release" | "pick" | "place" | "process_end") {
            last_event_line = lineno;
            instant_has_events = true;
        }
        clock = t;
        match ev {
            "release" => {
                let name = text(&v, "wp")?.to_owned();
                let ty = ty_named(text(&v, "type")?)?;
                let def = &sc.types()[ty];
                let s_at = st(text(&v, "station")?)?;
                ensure!(s_at == def.source, "{}: released away from its source", at());
                let k = released[ty];
                ensure!(k < def.quantity, "{}: more releases than the quantity {}", at(), def.quantity);
                ensure!(
                    name == format!("{}#{k}", def.name),
                    "{}: release {name} out of order, expected #{k}",
                    at()
                );
                let when = def.interval.map_or(0, |dt| dt.saturating_mul(k));
                ensure!(t == when, "{}: {name} released at {t}, its interval says {when}", at());
                released[ty] += 1;
                ensure!(!s.wps.contains_key(&name), "{}: {name} released twice", at());
                s.wps.insert(
                    name,
                    Wp {
                        ty,
                        place: Place::At(s_at),
                        step: 0,
                        ready: true,
                        reserved: false,
                        arrived: (t, lineno),
                    },
                );
            }
            "decide" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                ensure!(s.robots[r.index()].transfer.is_none(), "{}: a busy robot decided", at());
                ensure!(s.any_feasible(r), "{}: asked a robot that has no feasible move", at());
                decisions += 1;
                ensure!(decisions <= sc.limits().decisions, "{}: past the decision limit", at());
                last_decide[r.index()] = lineno;
                let action = field(&v, "action")?;
                if action.as_str() == Some("wait") {
                    // Allowed while an event is pending, or a later robot of the round can move.
                    let pending = s.robots.iter().any(|r| r.transfer.is_some())
                        || !processing.is_empty()
                        || sc
                            .types()
                            .iter()
                            .zip(&released)
                            .any(|(d, &n)| d.interval.is_some() && n < d.quantity);
                    let later = sc
                        .robot_ids()
                        .filter(|o| o.index() > r.index())
                        .any(|o| s.robots[o.index()].transfer.is_none() && s.any_feasible(o));
                    ensure!(
                        pending || later,
                        "{}: a wait with nothing pending and no later robot to move",
                        at()
                    );
                } else {
                    let link = field(action, "link")?.as_array().context("link is not a list")?;
                    ensure!(link.len() == 2, "{}: link needs two stations", at());
                    let name = |i: usize| link[i].as_str().context("station is not a string");
                    let (from, to) = (st(name(0)?)?, st(name(1)?)?);
                    let ty = ty_named(text(action, "type")?)?;
                    let mv = s
                        .find_move(r, from, to, ty)
                        .with_context(|| format!("{}: not in the robot's action list", at()))?;
                    ensure!(s.feasible(mv), "{}: an infeasible move was taken", at());
                    expect = Some((
                        "move_start",
                        "robot",
                        text(&v, "robot")?.to_owned(),
                        "a move starts when decided",
                    ));
                }
            }
            "move_start" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let (from, to) = (st(text(&v, "from")?)?, st(text(&v, "to")?)?);
                let name = text(&v, "wp")?.to_owned();
                let first =
                    s.available(from, s.wps.get(&name).map_or(usize::MAX, |w| w.ty)).map(str::to_owned);
                let State { robots, wps, occupancy, reserved, .. } = &mut s;
                let rs = &mut robots[r.index()];
                ensure!(rs.transfer.is_none(), "{}: robot already busy (two transfers at once)", at());
                let wp = wps.get_mut(&name).with_context(|| format!("{}: unknown workpiece {name}", at()))?;
                ensure!(wp.place == Place::At(from), "{}: {name} is not at {from:?}", at());
                ensure!(!wp.reserved, "{}: {name} already reserved", at());
                ensure!(wp.ready, "{}: {name} still in process", at());
                ensure!(
                    first.as_deref() == Some(name.as_str()),
                    "{}: {name} jumps the queue ({first:?} first)",
                    at()
                );
                let def = &sc.types()[wp.ty];
                let link_ok = sc.cell().link_ids().any(|l| {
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
                rs.transfer = Some(Transfer { wp: name, ty: wp.ty, from, to, start: t, picked_at: None });
            }
            "pick" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let s_at = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?;
                let rs = &mut s.robots[r.index()];
                let tr =
                    rs.transfer.as_mut().with_context(|| format!("{}: pick without a transfer", at()))?;
                ensure!(
                    tr.wp == name && tr.from == s_at && tr.picked_at.is_none(),
                    "{}: pick does not match its move",
                    at()
                );
                let expect_t = tr.start + travel(sc, r, rs.pos, s_at) + sc.robot(r).pick;
                ensure!(t == expect_t, "{}: pick at {t}, travel and pick time say {expect_t}", at());
                tr.picked_at = Some(t);
                let wp = s.wps.get_mut(name).context("unknown workpiece")?;
                if sc.station(s_at).is_bounded() {
                    s.occupancy[s_at.index()] -= 1;
                }
                wp.place = Place::Carried(r);
                rs.pos = s_at;
            }
            "place" => {
                let r = *robot.get(text(&v, "robot")?).context("unknown robot")?;
                let s_at = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?.to_owned();
                let tr = s.robots[r.index()]
                    .transfer
                    .take()
                    .with_context(|| format!("{}: place without a transfer", at()))?;
                let picked = tr.picked_at.with_context(|| format!("{}: place before pick", at()))?;
                ensure!(tr.wp == name && tr.to == s_at, "{}: place does not match its move", at());
                let mv = s.find_move(r, tr.from, s_at, tr.ty).context("no link for this transfer")?;
                let expect_t = picked + loaded_travel(sc, r, mv.link) + sc.robot(r).place;
                ensure!(t == expect_t, "{}: place at {t}, travel and place time say {expect_t}", at());
                s.robots[r.index()].pos = s_at;
                let wp = s.wps.get_mut(&name).context("unknown workpiece")?;
                ensure!(wp.place == Place::Carried(r), "{}: {name} is not on this robot", at());
                wp.reserved = false;
                if sc.station(s_at).is_bounded() {
                    s.reserved[s_at.index()] -= 1;
                    s.occupancy[s_at.index()] += 1;
                    ensure!(
                        s.occupancy[s_at.index()] <= sc.station(s_at).capacity,
                        "{}: capacity exceeded at {s_at:?}",
                        at()
                    );
                }
                wp.place = Place::At(s_at);
                wp.arrived = (t, lineno);
                wp.ready = sc.station(s_at).kind != StationKind::Machine;
                match sc.station(s_at).kind {
                    StationKind::Machine => {
                        expect = Some(("process_start", "wp", name.clone(), "processing starts on the place"))
                    }
                    StationKind::Sink => {
                        expect = Some(("complete", "wp", name.clone(), "a part completes on the place"))
                    }
                    _ => {}
                }
                last_place = Some((t, name, s_at));
            }
            "process_start" => {
                let s_at = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?.to_owned();
                let until = num(&v, "until")?;
                ensure!(
                    last_place.as_ref() == Some(&(t, name.clone(), s_at)),
                    "{}: processing does not start with the place",
                    at()
                );
                let wp = &s.wps[&name];
                let ty = sc.type_id(wp.ty).context("no such type")?;
                ensure!(until >= t, "{}: processing ends before it starts", at());
                let d = until - t;
                match sc.process_time(s_at, ty).context("no processing time")? {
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
                    processing.insert(s_at, (name, until)).is_none(),
                    "{}: machine already processing",
                    at()
                );
            }
            "process_end" => {
                let s_at = st(text(&v, "station")?)?;
                let name = text(&v, "wp")?;
                let (w, until) =
                    processing.remove(&s_at).with_context(|| format!("{}: nothing in process", at()))?;
                ensure!(w == name && until == t, "{}: process_end does not match its start", at());
                let wp = s.wps.get_mut(name).context("unknown workpiece")?;
                wp.step += 1;
                wp.ready = true;
                wp.arrived = (t, lineno);
            }
            "complete" => {
                let name = text(&v, "wp")?;
                let wp = s.wps.get_mut(name).context("unknown workpiece")?;
                let def = &sc.types()[wp.ty];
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
                for (ty, def) in sc.types().iter().enumerate() {
                    ensure!(
                        released[ty] == due(def, t),
                        "{}: {} of {} released, {} due",
                        at(),
                        released[ty],
                        def.name,
                        due(def, t)
                    );
                }
                let target = sc.types().iter().zip(&completed).all(|(d, &c)| c == d.quantity);
                if matches!(reason.as_str(), "deadlock" | "time_limit") && instant_has_events {
                    all_asked(&s, last_event_line, &last_decide, t)?;
                }
                match reason.as_str() {
                    "target_reached" => {
                        ensure!(target, "{}: target_reached with {completed:?} completed", at())
                    }
                    "deadlock" => {
                        ensure!(!target, "{}: deadlock with the target reached", at());
                        ensure!(
                            s.robots.iter().all(|r| r.transfer.is_none()),
                            "{}: deadlock while a robot is busy",
                            at()
                        );
                        ensure!(processing.is_empty(), "{}: deadlock while a machine processes", at());
                        ensure!(
                            sc.types().iter().zip(&released).all(|(d, &n)| n == d.quantity),
                            "{}: deadlock with releases pending",
                            at()
                        );
                        for r in sc.robot_ids() {
                            ensure!(
                                !s.any_feasible(r),
                                "{}: deadlock while {} can move",
                                at(),
                                sc.robot(r).name
                            );
                        }
                    }
                    "time_limit" => ensure!(t == sc.limits().time, "{}: time_limit before the limit", at()),
                    "decision_limit" => ensure!(
                        decisions == sc.limits().decisions,
                        "{}: decision_limit after {decisions} decisions",
                        at()
                    ),
                    other => bail!("{}: unknown reason {other}", at()),
                }
                ended = Some((reason, makespan));
            }
            other => bail!("line {lineno}: unknown event {other}"),
        }
        // Conservation: every released workpiece is in exactly one place, and the counts add up.
        let in_cell =
            s.wps.values().filter(|w| matches!(w.place, Place::At(a) if sc.station(a).is_bounded())).count();
        ensure!(in_cell as u32 == s.occupancy.iter().sum::<u32>(), "{}: workpieces lost or duplicated", at());
    }
    ensure!(expect.is_none(), "the trace ends in the middle of an event: {expect:?}");
    let (reason, makespan) = ended.context("trace has no episode_end")?;
    Ok(Replay { reason, makespan, completed, decisions })
}
