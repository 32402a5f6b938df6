//! The deadlock-safety test (`SafetyCheck`) against a plain reference: the banker's algorithm
//! as its documentation states it, in passes over every workpiece until none more can finish.
//! On the states the baselines meet (every shipped cell, the generated line cells, random cells
//! under random moves), for the cell as it is and after every feasible move, both answer the
//! same, and so does `PartedSafety` (the test part by part, with answers kept between
//! decisions), whose engine stamps are checked too: a station whose stamp did not change
//! lists the same workpieces as before.

use std::sync::Arc;

use proptest::prelude::*;
use rmc_engine::cell::Link;
use rmc_engine::policy::{after_move, after_move_into, Baseline, PartedSafety, SafetyCheck};
use rmc_engine::rng::{self, below};
use rmc_engine::sim::{next_step, CellWp};
use rmc_engine::{Action, Scenario, Sim, SimConfig, StationKind, Status};

use crate::cellgen::{cell_p, config};
use crate::generated::common;

/// The banker's test as the documentation of `SafetyCheck` states it (and as it was first
/// written): pass after pass over the workpieces left, in list order, finishing every one that
/// has no older one of its type in its buffer and can reach its sink alone through free
/// capacity, until all are finished (safe) or a pass finishes none (unsafe).
fn reference_is_safe(sc: &Scenario, wps: &[CellWp]) -> bool {
    let (n, nt) = (sc.cell().station_count(), sc.types().len());
    let mut occ = vec![0u32; n];
    let mut per_type = vec![0u32; n * nt];
    for w in wps {
        occ[w.at.index()] += 1;
        per_type[w.at.index() * nt + w.ty.index()] += 1;
    }
    let mut out: Vec<Vec<&Link>> = vec![Vec::new(); n];
    for l in sc.cell().links() {
        out[l.from.index()].push(l);
    }
    let mut left: Vec<CellWp> = wps.to_vec();
    loop {
        let before = left.len();
        let mut i = 0;
        while i < left.len() {
            let w = left[i];
            let behind = sc.station(w.at).kind == StationKind::Buffer
                && left
                    .iter()
                    .enumerate()
                    .any(|(j, o)| o.at == w.at && o.ty == w.ty && (o.since, j) < (w.since, i));
            if !behind && reference_can_finish(sc, &out, &occ, &per_type, w) {
                occ[w.at.index()] -= 1;
                per_type[w.at.index() * nt + w.ty.index()] -= 1;
                left.remove(i);
            } else {
                i += 1;
            }
        }
        if left.is_empty() {
            return true;
        }
        if left.len() == before {
            return false;
        }
    }
}

/// Whether `w` alone reaches its sink: a breadth-first search of (station, step) states.
fn reference_can_finish(sc: &Scenario, out: &[Vec<&Link>], occ: &[u32], per_type: &[u32], w: CellWp) -> bool {
    let steps = sc.wp_type(w.ty).route.len() + 1;
    let nt = sc.types().len();
    let mut seen = vec![false; sc.cell().station_count() * steps];
    let mut queue = std::collections::VecDeque::from([(w.at, w.next_step)]);
    seen[w.at.index() * steps + w.next_step as usize] = true;
    while let Some((s, step)) = queue.pop_front() {
        for link in &out[s.index()] {
            if !link.types.contains(&w.ty) || link.robots.is_empty() {
                continue;
            }
            let b = link.to;
            let st = sc.station(b);
            let own = u32::from(b == w.at);
            let free = occ[b.index()] - own < st.capacity;
            let Some(next) = next_step(sc, b, w.ty, step) else { continue };
            let ok = match st.kind {
                StationKind::Sink => return true,
                StationKind::Machine => free,
                StationKind::Buffer => free && per_type[b.index() * nt + w.ty.index()] == own,
                StationKind::Source => false,
            };
            if ok && !seen[b.index() * steps + next as usize] {
                seen[b.index() * steps + next as usize] = true;
                queue.push_back((b, next));
            }
        }
    }
    false
}

/// Checks the cell as it is and after each feasible move against the reference, through
/// `is_safe` and through `is_safe_now` and `is_safe_after` (two tests, each reused over the
/// whole episode, as a policy keeps one, so that what a call leaves in the scratch space
/// cannot change the next answer), and through `PartedSafety` kept over the episode; returns
/// how many states were checked and how many of them were unsafe.
fn agree_here(
    sim: &Sim,
    check: &mut SafetyCheck,
    kept: &mut SafetyCheck,
    parts: &mut PartedSafety,
    buf: &mut Vec<CellWp>,
) -> Result<(u64, u64), String> {
    let sc = sim.scenario();
    let base = sim.cell_workpieces();
    let (mut states, mut unsafe_) = (0, 0);
    let at = |what: &str, want: bool, got: (bool, bool)| {
        if got == (want, want) {
            Ok(())
        } else {
            Err(format!(
                "{} at t = {} {what}: reference {want}, is_safe {}, kept {}",
                sc.name(),
                sim.now(),
                got.0,
                got.1
            ))
        }
    };
    let want = reference_is_safe(sc, &base);
    at("as it is", want, (check.is_safe(sc, &base), kept.is_safe_now(sim, &base)))?;
    let mut parted = SafetyCheck::default();
    at("as it is, part by part", want, (parts.is_safe_now(sim, &mut parted), want))?;
    states += 1;
    unsafe_ += u64::from(!want);
    for c in sim.candidates() {
        after_move_into(sim, &base, &c, buf);
        if *buf != after_move(sim, &base, &c) {
            return Err(format!("after_move_into differs from after_move on {c:?}"));
        }
        let want = reference_is_safe(sc, buf);
        at(&format!("after {c:?}"), want, (check.is_safe(sc, buf), kept.is_safe_after(sim, &base, &c)))?;
        at(&format!("after {c:?}, part by part"), want, (parts.is_safe_after(sim, &mut parted, &c), want))?;
        states += 1;
        unsafe_ += u64::from(!want);
    }
    Ok((states, unsafe_))
}

/// Runs an episode of `sc` under `policy` (or seeded random moves, when `None`), checking at
/// every decision; returns the states checked and how many were unsafe.
fn agree_over_episode(sc: &Arc<Scenario>, policy: Option<Baseline>, seed: u64) -> Result<(u64, u64), String> {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut ctl = policy.map(Baseline::controller);
    if let Some(ctl) = ctl.as_mut() {
        ctl.begin(&sim, seed);
    }
    let mut rng = rng::stream(seed, "test/safety");
    let (mut check, mut kept, mut buf) = (SafetyCheck::default(), SafetyCheck::default(), Vec::new());
    let mut parts = PartedSafety::default();
    let (mut states, mut unsafe_) = (0, 0);
    let mut stamped = Stamped::default();
    let mut step = sim.reset(seed);
    while let Status::Decide(dp) = step.status {
        stamps_hold(&sim, &mut stamped)?;
        let (s, u) = agree_here(&sim, &mut check, &mut kept, &mut parts, &mut buf)?;
        states += s;
        unsafe_ += u;
        let a = match ctl.as_mut() {
            Some(ctl) => ctl.decide(&sim, &dp),
            None => {
                let feasible: Vec<usize> =
                    sim.mask().iter().enumerate().filter(|(_, &f)| f).map(|(i, _)| i).collect();
                match feasible.len() {
                    0 => Action::Wait,
                    n => Action::Move(feasible[below(&mut rng, n as u64) as usize]),
                }
            }
        };
        step = sim.step(a).map_err(|e| format!("{a:?}: {e}"))?;
    }
    Ok((states, unsafe_))
}

/// What an episode's decisions so far listed at each station, per stamp it had then.
#[derive(Default)]
struct Stamped {
    lineage: Option<u64>,
    lists: Vec<std::collections::HashMap<u64, Vec<CellWp>>>,
}

/// Checks `Sim::workpiece_stamps` against every earlier decision of the episode: two reads with
/// the same lineage and the same stamp at a station list the same workpieces there, in the
/// same order, whichever two decisions they are (not only two in a row: a stamp that came back
/// to an old value over other lists would pass that). And `Sim::cell_workpieces_in` of each
/// station against `Sim::cell_workpieces`.
fn stamps_hold(sim: &Sim, seen: &mut Stamped) -> Result<(), String> {
    let (lineage, stamps) = sim.workpiece_stamps();
    let all = sim.cell_workpieces();
    let lists: Vec<Vec<CellWp>> = sim
        .scenario()
        .cell()
        .station_ids()
        .map(|s| all.iter().filter(|w| w.at == s).copied().collect())
        .collect();
    let mut one = Vec::new();
    for s in sim.scenario().cell().station_ids() {
        sim.cell_workpieces_in(&[s], |o| o == s, &mut one);
        if one != lists[s.index()] {
            return Err(format!(
                "cell_workpieces_in({s:?}) lists {one:?}, cell_workpieces {:?}",
                lists[s.index()]
            ));
        }
    }
    match seen.lineage {
        Some(l0) if l0 != lineage => {
            return Err(format!("the lineage changed within an episode: {l0} then {lineage}"));
        }
        _ => seen.lineage = Some(lineage),
    }
    seen.lists.resize_with(lists.len(), Default::default);
    for (i, (&stamp, list)) in stamps.iter().zip(lists).enumerate() {
        match seen.lists[i].get(&stamp) {
            Some(earlier) if *earlier != list => {
                return Err(format!(
                    "{} at t = {}: station {i} has stamp {stamp} again but lists {list:?}, with it before {earlier:?}",
                    sim.scenario().name(),
                    sim.now(),
                ));
            }
            Some(_) => {}
            None => {
                seen.lists[i].insert(stamp, list);
            }
        }
    }
    Ok(())
}

/// Every shipped cell and the generated 11- and 102-station line cells, under `greedy`, `fifo`
/// (which deadlocks the gRMC, so it meets unsafe states) and random moves, three seeds each.
#[test]
fn the_safety_check_agrees_with_the_reference_on_the_shipped_cells() {
    let mut cells: Vec<Arc<Scenario>> = common::shipped().into_iter().map(|(_, sc)| sc).collect();
    cells.push(common::line_cell(10));
    cells.push(common::line_cell(100));
    let (mut states, mut unsafe_) = (0, 0);
    for sc in &cells {
        for policy in [Some(Baseline::Greedy), Some(Baseline::Fifo), None] {
            for seed in 1..=3 {
                let (s, u) = agree_over_episode(sc, policy, seed).unwrap();
                states += s;
                unsafe_ += u;
            }
        }
    }
    // Both answers occur, many times each.
    assert!(states > 10_000, "only {states} states checked");
    assert!(unsafe_ > 100 && unsafe_ < states, "{unsafe_} of {states} states unsafe");
}

proptest! {
    #![proptest_config(config(48))]

    /// Random cells (some with buffers linked both ways, so that paths can cycle) under random
    /// moves and under `greedy`.
    #[test]
    fn the_safety_check_agrees_with_the_reference_on_random_cells(cell in cell_p(), seed in 0u64..1000) {
        let sc = Arc::new(Scenario::from_ron(&cell.to_ron(), "generated.ron").map_err(|e| TestCaseError::fail(e.to_string()))?);
        for policy in [None, Some(Baseline::Greedy)] {
            agree_over_episode(&sc, policy, seed).map_err(TestCaseError::fail)?;
        }
    }
}

/// A clone runs on apart from its original, so its stamps are in a lineage of their own, and
/// so are a new episode's: an answer kept for one is never taken for the other.
#[test]
fn a_clone_and_an_episode_stamp_in_a_lineage_of_their_own() {
    let mut sim = Sim::new(common::line_cell(10), SimConfig::default());
    sim.reset(1);
    let clone = sim.clone();
    let (lineage, stamps) = sim.workpiece_stamps();
    assert_ne!(lineage, clone.workpiece_stamps().0);
    assert_eq!(stamps, clone.workpiece_stamps().1);
    sim.reset(1);
    assert_ne!(lineage, sim.workpiece_stamps().0);
}

/// A move of a robot other than the deciding one is timed with that robot's own position and
/// actions (`Sim::duration_by`), as `greedy`'s rule for the later robots of a round asks it:
/// at t = 0 of the sRMC cobra decides first and may wait, then irb1400 decides at the same
/// instant in the same state, and its own `duration` of each of its moves must be what
/// `duration_by` said before. Timing them as the deciding robot's (`duration`, which reads
/// cobra's actions at irb1400's indices) gives another answer for some of them.
#[test]
fn a_later_robots_move_is_timed_with_its_own_actions() {
    let sc = crate::scenario("scenarios/srmc.ron");
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    let Status::Decide(first) = sim.reset(1).status else { panic!("no decision at t = 0") };
    let later = sc.robot_ids().find(|&o| o > first.robot).expect("a second robot");
    let cands: Vec<rmc_engine::sim::Candidate> = (0..sc.robot(later).actions.len())
        .map(|i| crate::candidate(&sc, later, i))
        .filter(|c| c.action < sc.robot(first.robot).actions.len())
        .collect();
    assert!(!cands.is_empty());
    let by: Vec<u64> = cands.iter().map(|c| sim.duration_by(later, c)).collect();
    let as_first: Vec<u64> = cands.iter().map(|c| sim.duration(c)).collect();
    assert!(first.wait_allowed);
    let Status::Decide(dp) = sim.step(Action::Wait).unwrap().status else { panic!("no second decision") };
    assert_eq!((dp.robot, sim.now()), (later, 0));
    let own: Vec<u64> = cands.iter().map(|c| sim.duration(c)).collect();
    assert_eq!(by, own);
    assert_ne!(as_first, own, "the deciding robot's timing should differ on this cell");
}

/// One `PartedSafety` asked in turn about an episode and about clones of it that take other
/// moves (as a search asks a policy about the states it tries) answers each as the reference
/// does. (Its answers are guarded twice: by the clone's own stamp lineage and by comparing a
/// part's workpieces with those its answer was about; this checks the answers, not which of
/// the two guards gave them.)
#[test]
fn parted_answers_follow_clones_that_diverge() {
    let mut clones_of = Vec::new();
    for file in ["scenarios/grmc.ron", "scenarios/srmc.ron", "scenarios/srmc-shared.ron"] {
        let sc = crate::scenario(file);
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        let (mut check, mut kept, mut buf) = (SafetyCheck::default(), SafetyCheck::default(), Vec::new());
        let mut parts = PartedSafety::default();
        let mut rng = rng::stream(7, "test/safety-clones");
        let mut clones = 0;
        for seed in 1..=20 {
            let mut step = sim.reset(seed);
            while let Status::Decide(_) = step.status {
                let feasible: Vec<usize> =
                    sim.mask().iter().enumerate().filter(|(_, &f)| f).map(|(i, _)| i).collect();
                if feasible.len() > 1 {
                    // The clone takes the last feasible move, the episode the first; the same
                    // policy state is asked about the clone, then the episode, then the clone's
                    // next state, then the episode again.
                    let mut other = sim.clone();
                    agree_here(&other, &mut check, &mut kept, &mut parts, &mut buf).unwrap();
                    let next = other.step(Action::Move(feasible[feasible.len() - 1])).unwrap();
                    agree_here(&sim, &mut check, &mut kept, &mut parts, &mut buf).unwrap();
                    if let Status::Decide(_) = next.status {
                        agree_here(&other, &mut check, &mut kept, &mut parts, &mut buf).unwrap();
                    }
                    clones += 1;
                }
                agree_here(&sim, &mut check, &mut kept, &mut parts, &mut buf).unwrap();
                let a = match feasible.len() {
                    0 => Action::Wait,
                    n => Action::Move(feasible[below(&mut rng, n as u64) as usize]),
                };
                step = sim.step(a).unwrap();
            }
        }
        clones_of.push(clones);
    }
    // The sRMC's robots seldom have two moves at once; the gRMC's often do.
    assert!(clones_of[0] > 50 && clones_of[2] > 10, "states with a choice per cell: {clones_of:?}");
}
