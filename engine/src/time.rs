//! Simulation time: integer ticks of one millisecond, and the one place seconds become ticks.

/// Simulation time in ticks; one tick is one millisecond.
pub type Tick = u64;

/// Ticks per second.
pub const TICKS_PER_SECOND: u64 = 1000;

/// The largest duration, in seconds, a scenario may give (about 31.7 years). It keeps every
/// converted value exact in an `f64` and every sum of a few of them far from `u64::MAX`.
pub const MAX_SECONDS: f64 = 1.0e9;

/// Converts seconds to ticks, rounding to the nearest tick. `None` if the value is negative,
/// not finite, or larger than [`MAX_SECONDS`].
pub fn seconds_to_ticks(seconds: f64) -> Option<Tick> {
    if !seconds.is_finite() || !(0.0..=MAX_SECONDS).contains(&seconds) {
        return None;
    }
    Some((seconds * TICKS_PER_SECOND as f64).round() as Tick)
}

/// Ticks as seconds, for reports.
pub fn ticks_to_seconds(ticks: Tick) -> f64 {
    ticks as f64 / TICKS_PER_SECOND as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_to_nearest_tick() {
        assert_eq!(seconds_to_ticks(1.2345), Some(1235));
        assert_eq!(seconds_to_ticks(0.0), Some(0));
        assert_eq!(seconds_to_ticks(-0.001), None);
        assert_eq!(seconds_to_ticks(f64::NAN), None);
        assert_eq!(seconds_to_ticks(f64::INFINITY), None);
        assert_eq!(seconds_to_ticks(2.0e9), None);
    }
}
