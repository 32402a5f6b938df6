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
