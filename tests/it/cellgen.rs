//! A proptest generator of random valid cells, written out as RON so that a shrunk failure can
//! be saved under `tests/data/` and replayed as a plain file.
//!
//! Every choice is a small integer read modulo what it picks from, so the strategies are
//! independent and shrink well: fewer stations, robots, types and steps, shorter times. The
//! construction guarantees what validation demands (a path of links for every route step and
//! to the sink, a processing time wherever a type is routed, no duplicate moves) and adds
//! random extra links, so cells can deadlock, wait on each other and take detours, and buffers
//! linked to each other both ways, where a policy could pass a workpiece back and forth.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// The proptest configuration of this suite: `cases` unless `PROPTEST_CASES` is set, a fixed
/// seed unless `PROPTEST_RNG_SEED` is set (CI is reproducible; set it to explore), and no
/// regression files (failures become RON files under `tests/data/` instead).
pub fn config(cases: u32) -> Config {
    let mut c = Config::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        c.rng_seed = RngSeed::Fixed(0x726d_6321);
    }
    c.failure_persistence = None;
    c
}

/// A processing time, milliseconds.
#[derive(Clone, Debug)]
pub enum DistP {
    Fixed(u32),
    Uniform(u32, u32),
    Triangular(u32, u32, u32),
    Normal(u32, u32),
    Exponential(u32),
}

#[derive(Clone, Debug)]
pub struct RobotP {
    pub home: u8,
    /// mm/s.
    pub speed: u16,
    /// ms.
    pub pick: u16,
    pub place: u16,
}

#[derive(Clone, Debug)]
pub struct TypeP {
    pub source: u8,
    pub sink: u8,
    pub quantity: u8,
    /// ms between releases.
    pub interval: Option<u32>,
    /// Each step: alternative machines.
    pub route: Vec<Vec<u8>>,
    /// Per hop: go direct or through a buffer, and which.
    pub hops: Vec<u8>,
}

#[derive(Clone, Debug)]
pub struct CellP {
    pub sources: u8,
    pub machines: u8,
    pub buffers: u8,
    pub sinks: u8,
    /// Rotates the station list, so kinds do not always sit at the same indices.
    pub rotate: u8,
    pub caps: Vec<u8>,
    pub pos: Vec<(u16, u16)>,
    pub robots: Vec<RobotP>,
    pub types: Vec<TypeP>,
    pub dists: Vec<DistP>,
    /// (from, to, type mask, robot mask, duration choice).
    pub extra: Vec<(u8, u8, u8, u8, u8)>,
    /// Pairs of buffers linked both ways for every type, and the robots that serve both links
    /// (a mask): the cells where a policy could pass a workpiece back and forth.
    pub swaps: Vec<(u8, u8, u8)>,
    /// Per link: robot mask and duration choice.
    pub link_bits: Vec<(u8, u8, u16)>,
    /// Time limit (s) and decision limit: mostly generous, sometimes tight.
    pub limits: (u32, u32),
}

fn dist_p() -> impl Strategy<Value = DistP> {
    prop_oneof![
        3 => (0u32..20_000).prop_map(DistP::Fixed),
        1 => (0u32..10_000, 0u32..10_000).prop_map(|(a, w)| DistP::Uniform(a, a + w)),
        1 => (0u32..10_000, 0u32..5_000, 0u32..5_000).prop_map(|(a, m, b)| DistP::Triangular(a, a + m, a + m + b)),
        1 => (0u32..20_000, 0u32..5_000).prop_map(|(m, s)| DistP::Normal(m, s)),
        1 => (0u32..10_000).prop_map(DistP::Exponential),
    ]
}

fn robot_p() -> impl Strategy<Value = RobotP> {
    (any::<u8>(), 50u16..3000, 0u16..2500, 0u16..2500).prop_map(|(home, speed, pick, place)| RobotP {
        home,
        speed,
        pick,
        place,
    })
}

fn type_p() -> impl Strategy<Value = TypeP> {
    (
        any::<u8>(),
        any::<u8>(),
        1u8..=5,
        prop::option::weighted(0.3, 1u32..40_000),
        vec(vec(any::<u8>(), 1..=3), 1..=5),
        vec(any::<u8>(), 8),
    )
        .prop_map(|(source, sink, quantity, interval, route, hops)| TypeP {
            source,
            sink,
            quantity,
            interval,
            route,
            hops,
        })
}

/// Random cell parameters.
pub fn cell_p() -> impl Strategy<Value = CellP> {
    (
        (1u8..=3, 1u8..=9, 0u8..=4, 1u8..=2, any::<u8>()),
        vec(1u8..=3, 2),
        vec((0u16..1500, 0u16..1000), 19),
        vec(robot_p(), 1..=5),
        vec(type_p(), 1..=5),
        vec(dist_p(), 8),
        vec(any::<(u8, u8, u8, u8, u8)>(), 0..=10),
        vec(any::<(u8, u8, u8)>(), 0..=2),
        vec(any::<(u8, u8, u16)>(), 16),
        (prop_oneof![3 => Just(20_000u32), 1 => 1u32..300], prop_oneof![3 => Just(1500u32), 1 => 1u32..100]),
    )
        .prop_map(
            |(
                (sources, machines, buffers, sinks, rotate),
                caps,
                pos,
                robots,
                types,
                dists,
                extra,
                swaps,
                link_bits,
                limits,
            )| {
                CellP {
                    sources,
                    machines,
                    buffers,
                    sinks,
                    rotate,
                    caps,
                    pos,
                    robots,
                    types,
                    dists,
                    extra,
                    swaps,
                    link_bits,
                    limits,
                }
            },
        )
}

fn secs(ms: u32) -> String {
    format!("{}.{:03}", ms / 1000, ms % 1000)
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Source,
    Machine,
    Buffer(u8),
    Sink,
}

struct LinkAcc {
    from: usize,
    to: usize,
    types: BTreeSet<usize>,
    robots: BTreeSet<usize>,
    duration: Option<u32>,
    /// (robot, ms).
    durations: Vec<(usize, u32)>,
}

impl CellP {
    /// The cell as a scenario file that validation accepts.
    pub fn to_ron(&self) -> String {
        let mut kinds: Vec<(String, Kind)> = Vec::new();
        for i in 0..self.sources {
            kinds.push((format!("S{i}"), Kind::Source));
        }
        for i in 0..self.machines {
            kinds.push((format!("M{i}"), Kind::Machine));
        }
        // A machine repeated in consecutive steps can only be reached again through a buffer.
        let needs_buffer = self.types.iter().any(|t| t.route.len() > 1);
        let buffers = if needs_buffer { self.buffers.max(1) } else { self.buffers };
        for i in 0..buffers {
            kinds.push((format!("B{i}"), Kind::Buffer(self.caps[i as usize % self.caps.len()])));
        }
        for i in 0..self.sinks {
            kinds.push((format!("Z{i}"), Kind::Sink));
        }
        let n = kinds.len();
        kinds.rotate_left(self.rotate as usize % n);
        let of = |k: Kind| -> Vec<usize> {
            (0..n).filter(|&i| std::mem::discriminant(&kinds[i].1) == std::mem::discriminant(&k)).collect()
        };
        let (srcs, machs, bufs, sinks) =
            (of(Kind::Source), of(Kind::Machine), of(Kind::Buffer(0)), of(Kind::Sink));
        let nr = self.robots.len();
        let nt = self.types.len();

        let mut links: BTreeMap<(usize, usize), LinkAcc> = BTreeMap::new();
        let mut bit = 0usize;
        let mut add = |links: &mut BTreeMap<(usize, usize), LinkAcc>, from: usize, to: usize, ty: usize| {
            let (rmask, dchoice, ms) = self.link_bits[bit % self.link_bits.len()];
            bit += 1;
            let e = links.entry((from, to)).or_insert_with(|| {
                let robots: BTreeSet<usize> =
                    (0..nr).filter(|r| (rmask as usize % ((1 << nr) - 1) + 1) & (1 << r) != 0).collect();
                let first = *robots.iter().next().unwrap();
                LinkAcc {
                    from,
                    to,
                    types: BTreeSet::new(),
                    robots,
                    duration: (dchoice % 4 == 1).then_some(u32::from(ms)),
                    durations: if dchoice % 4 == 2 { vec![(first, u32::from(ms) / 2)] } else { vec![] },
                }
            });
            e.types.insert(ty);
        };

        // Routes, with the links that make them feasible.
        let mut routes: Vec<Vec<Vec<usize>>> = Vec::new();
        for (ti, t) in self.types.iter().enumerate() {
            let src = srcs[t.source as usize % srcs.len()];
            let sink = sinks[t.sink as usize % sinks.len()];
            let mut route = Vec::new();
            let mut prev = vec![src];
            let mut hop = 0usize;
            for step in &t.route {
                let mut alts: Vec<usize> = Vec::new();
                for &m in step {
                    let m = machs[m as usize % machs.len()];
                    if !alts.contains(&m) {
                        alts.push(m);
                    }
                }
                for &p in &prev {
                    for &m in &alts {
                        let h = t.hops[hop % t.hops.len()];
                        hop += 1;
                        if p != m && (h % 2 == 0 || bufs.is_empty()) {
                            add(&mut links, p, m, ti);
                        } else {
                            let b = bufs[h as usize / 2 % bufs.len()];
                            add(&mut links, p, b, ti);
                            add(&mut links, b, m, ti);
                        }
                    }
                }
                route.push(alts.clone());
                prev = alts;
            }
            for &p in &prev {
                let h = t.hops[hop % t.hops.len()];
                hop += 1;
                if h % 2 == 0 || bufs.is_empty() {
                    add(&mut links, p, sink, ti);
                } else {
                    let b = bufs[h as usize / 2 % bufs.len()];
                    add(&mut links, p, b, ti);
                    add(&mut links, b, sink, ti);
                }
            }
            routes.push(route);
        }
        let mut links: Vec<LinkAcc> = links.into_values().collect();

        // Extra links: detours and shortcuts. One between stations already linked becomes a
        // second link entry with the types the first does not carry (two links between the
        // same stations with their own durations).
        for &(a, b, tmask, rmask, d) in &self.extra {
            let (from, to) = (a as usize % n, b as usize % n);
            if from == to || kinds[from].1 == Kind::Sink || kinds[to].1 == Kind::Source {
                continue;
            }
            let taken: BTreeSet<usize> =
                links.iter().filter(|l| l.from == from && l.to == to).flat_map(|l| l.types.clone()).collect();
            let types: BTreeSet<usize> =
                (0..nt).filter(|t| (tmask as usize) & (1 << t) != 0 && !taken.contains(t)).collect();
            if types.is_empty() {
                continue;
            }
            let robots: BTreeSet<usize> =
                (0..nr).filter(|r| (rmask as usize % ((1 << nr) - 1) + 1) & (1 << r) != 0).collect();
            links.push(LinkAcc {
                from,
                to,
                types,
                robots,
                duration: (d % 3 == 0).then_some(u32::from(d) * 40),
                durations: vec![],
            });
        }

        // Buffers linked to each other both ways, for every type the pair does not carry yet.
        for &(a, b, rmask) in &self.swaps {
            if bufs.len() < 2 {
                break;
            }
            let (a, b) = (bufs[a as usize % bufs.len()], bufs[b as usize % bufs.len()]);
            if a == b {
                continue;
            }
            let robots: BTreeSet<usize> =
                (0..nr).filter(|r| (rmask as usize % ((1 << nr) - 1) + 1) & (1 << r) != 0).collect();
            for (from, to) in [(a, b), (b, a)] {
                let taken: BTreeSet<usize> = links
                    .iter()
                    .filter(|l| l.from == from && l.to == to)
                    .flat_map(|l| l.types.clone())
                    .collect();
                let types: BTreeSet<usize> = (0..nt).filter(|t| !taken.contains(t)).collect();
                if !types.is_empty() {
                    links.push(LinkAcc {
                        from,
                        to,
                        types,
                        robots: robots.clone(),
                        duration: None,
                        durations: vec![],
                    });
                }
            }
        }

        // Processing times wherever a type is routed.
        let mut process: Vec<Vec<(usize, &DistP)>> = vec![Vec::new(); n];
        for (ti, route) in routes.iter().enumerate() {
            for &m in route.iter().flatten() {
                if !process[m].iter().any(|(t, _)| *t == ti) {
                    process[m].push((ti, &self.dists[(m * 3 + ti) % self.dists.len()]));
                }
            }
        }

        let mut o = String::from("Scenario(\n    name: \"generated\",\n    stations: [\n");
        for (i, (name, kind)) in kinds.iter().enumerate() {
            let kind = match kind {
                Kind::Source => "Source".to_owned(),
                Kind::Machine => "Machine".to_owned(),
                Kind::Buffer(c) => format!("Buffer(capacity: {c})"),
                Kind::Sink => "Sink".to_owned(),
            };
            let (x, y) = self.pos[i % self.pos.len()];
            let _ = write!(o, "        (name: \"{name}\", kind: {kind}, pos: ({x}.0, {y}.0)");
            if !process[i].is_empty() {
                o.push_str(", process: {");
                for (k, (t, d)) in process[i].iter().enumerate() {
                    let d = match d {
                        DistP::Fixed(a) => format!("Fixed({})", secs(*a)),
                        DistP::Uniform(a, b) => format!("Uniform({}, {})", secs(*a), secs(*b)),
                        DistP::Triangular(a, m, b) => {
                            format!("Triangular({}, {}, {})", secs(*a), secs(*m), secs(*b))
                        }
                        DistP::Normal(m, s) => format!("Normal({}, {})", secs(*m), secs(*s)),
                        DistP::Exponential(m) => format!("Exponential({})", secs(*m)),
                    };
                    let _ = write!(o, "{}\"T{t}\": {d}", if k > 0 { ", " } else { "" });
                }
                o.push('}');
            }
            o.push_str("),\n");
        }
        o.push_str("    ],\n    robots: [\n");
        for (i, r) in self.robots.iter().enumerate() {
            let _ = writeln!(
                o,
                "        (name: \"r{i}\", home: \"{}\", speed: {}.0, pick: {}, place: {}),",
                kinds[r.home as usize % n].0,
                r.speed,
                secs(r.pick.into()),
                secs(r.place.into())
            );
        }
        o.push_str("    ],\n    types: [\n");
        for (ti, t) in self.types.iter().enumerate() {
            let src = srcs[t.source as usize % srcs.len()];
            let sink = sinks[t.sink as usize % sinks.len()];
            let route: Vec<String> = routes[ti]
                .iter()
                .map(|alts| match alts.as_slice() {
                    [m] => format!("\"{}\"", kinds[*m].0),
                    _ => format!(
                        "[{}]",
                        alts.iter().map(|m| format!("\"{}\"", kinds[*m].0)).collect::<Vec<_>>().join(", ")
                    ),
                })
                .collect();
            let _ = write!(
                o,
                "        (name: \"T{ti}\", source: \"{}\", quantity: {}, route: [{}], sink: \"{}\"",
                kinds[src].0,
                t.quantity,
                route.join(", "),
                kinds[sink].0
            );
            if let Some(dt) = t.interval {
                let _ = write!(o, ", interval: {}", secs(dt));
            }
            o.push_str("),\n");
        }
        o.push_str("    ],\n    links: [\n");
        for l in &links {
            let names = |ids: &BTreeSet<usize>, p: &str| {
                ids.iter().map(|i| format!("\"{p}{i}\"")).collect::<Vec<_>>().join(", ")
            };
            let _ = write!(
                o,
                "        (from: \"{}\", to: \"{}\", types: [{}], robots: [{}]",
                kinds[l.from].0,
                kinds[l.to].0,
                names(&l.types, "T"),
                names(&l.robots, "r")
            );
            if let Some(d) = l.duration {
                let _ = write!(o, ", duration: {}", secs(d));
            }
            if !l.durations.is_empty() {
                let ds: Vec<String> =
                    l.durations.iter().map(|(r, d)| format!("\"r{r}\": {}", secs(*d))).collect();
                let _ = write!(o, ", durations: {{{}}}", ds.join(", "));
            }
            o.push_str("),\n");
        }
        let _ =
            write!(o, "    ],\n    limits: (time: {}.0, decisions: {}),\n)\n", self.limits.0, self.limits.1);
        o
    }
}
