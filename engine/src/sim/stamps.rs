//! Stamps of where the cell's workpieces changed: one per station, renewed whenever the part of
//! [`Sim::cell_workpieces`](super::Sim::cell_workpieces) at that station changes, so that a
//! policy can keep an answer about some stations between decisions and know exactly when it
//! went stale.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::cell::StationId;

/// The next lineage: every `Sim`, every episode of one and every clone of one stamps in a
/// lineage of its own, so a stamp read from one is never taken for a stamp of another.
static LINEAGES: AtomicU64 = AtomicU64::new(1);

fn fresh_lineage() -> u64 {
    LINEAGES.fetch_add(1, Ordering::Relaxed)
}

/// The stamps of a simulation: within one lineage, a station's stamp is the same at two
/// instants only if the workpieces listed at it (the machine's, the buffer's in FIFO order, those
/// on their way there) are too. A stamp counts the changes at its station: it only grows.
#[derive(Debug)]
pub(super) struct Stamps {
    lineage: u64,
    station: Vec<u64>,
}

impl Stamps {
    pub(super) fn new(stations: usize) -> Stamps {
        Stamps { lineage: fresh_lineage(), station: vec![0; stations] }
    }

    /// Every station changed (a new episode): a new lineage, cheaper than a new stamp for
    /// each station.
    pub(super) fn renew_all(&mut self) {
        self.lineage = fresh_lineage();
    }

    /// The workpieces listed at `s` changed.
    #[inline]
    pub(super) fn touch(&mut self, s: StationId) {
        // No panic path: every station of the scenario has a stamp.
        if let Some(st) = self.station.get_mut(s.index()) {
            *st += 1;
        }
    }

    pub(super) fn lineage(&self) -> u64 {
        self.lineage
    }

    pub(super) fn stations(&self) -> &[u64] {
        &self.station
    }
}

impl Clone for Stamps {
    /// A clone runs on apart from its original: a lineage of its own.
    fn clone(&self) -> Stamps {
        Stamps { lineage: fresh_lineage(), station: self.station.clone() }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use crate::rng::{below, stream};
    use crate::sim::CellWp;
    use crate::{Action, Scenario, Sim, SimConfig, Status};

    /// What `Sim::cell_workpieces` lists at each station.
    fn lists(sim: &Sim) -> Vec<Vec<CellWp>> {
        let all = sim.cell_workpieces();
        (0..sim.scenario().cell().station_count())
            .map(|s| all.iter().filter(|w| w.at.index() == s).copied().collect())
            .collect()
    }

    fn feasible(sim: &Sim) -> Vec<usize> {
        sim.mask().iter().enumerate().filter(|(_, &f)| f).map(|(i, _)| i).collect()
    }

    /// Two clones of one state that take different moves count the same number of changes at
    /// some station while listing other workpieces there: equal stamps, different lists. Only
    /// their lineages tell those reads apart, so two reads with the same lineage and stamp
    /// must list the same. On gRMC episodes under random moves, at every decision with a
    /// choice, one clone takes the first feasible move and another the last, then both take
    /// their first feasible moves for four decisions more, read after every step. Such
    /// stations must occur (else the lineage is never what keeps the reads apart).
    #[test]
    fn only_the_lineage_tells_apart_clones_whose_stamps_agree() {
        let src = include_str!("../../../scenarios/grmc.ron");
        let sc = Arc::new(Scenario::from_ron(src, "grmc.ron").unwrap());
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        let mut rng = stream(3, "test/stamps");
        let (mut reads, mut agreeing) = (0, 0);
        for seed in 1..=5 {
            let mut step = sim.reset(seed);
            while let Status::Decide(_) = step.status {
                let moves = feasible(&sim);
                if moves.len() > 1 {
                    let (mut a, mut b) = (sim.clone(), sim.clone());
                    let mut at = [
                        a.step(Action::Move(moves[0])).unwrap(),
                        b.step(Action::Move(moves[moves.len() - 1])).unwrap(),
                    ];
                    for _ in 0..5 {
                        let ((la, sa), (lb, sb)) = (a.workpiece_stamps(), b.workpiece_stamps());
                        let (wa, wb) = (lists(&a), lists(&b));
                        for s in 0..wa.len() {
                            if la == lb && sa[s] == sb[s] {
                                assert_eq!(
                                    wa[s], wb[s],
                                    "station {s}: the same lineage {la} and stamp {}",
                                    sa[s]
                                );
                            }
                            agreeing += usize::from(sa[s] == sb[s] && wa[s] != wb[s]);
                        }
                        reads += 1;
                        let (Status::Decide(_), Status::Decide(_)) = (at[0].status, at[1].status) else {
                            break;
                        };
                        let next = |s: &Sim| feasible(s).first().map_or(Action::Wait, |&m| Action::Move(m));
                        let (na, nb) = (next(&a), next(&b));
                        at = [a.step(na).unwrap(), b.step(nb).unwrap()];
                    }
                }
                let n = moves.len() as u64;
                let act =
                    if n == 0 { Action::Wait } else { Action::Move(moves[below(&mut rng, n) as usize]) };
                step = sim.step(act).unwrap();
            }
        }
        assert!(
            reads > 100 && agreeing > 0,
            "{reads} reads, {agreeing} stations with equal stamps and other lists"
        );
    }
}
