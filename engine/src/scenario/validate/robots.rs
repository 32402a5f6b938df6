//! Robots: home, speed (fast enough to cross the cell within the duration cap), pick and place
//! times. Their action lists are filled in by the assembly, once the links are known.

use super::{p, Check, Names};
use crate::cell::{Robot, StationId};
use crate::scenario::error::ErrorKind;
use crate::scenario::span::Seg;
use crate::scenario::spec::ScenarioSpec;
use crate::time::MAX_SECONDS;

pub(super) fn check(ck: &mut Check, spec: &ScenarioSpec, stations: &Names) -> Vec<Robot> {
    use Seg::{Field as F, Index as I};

    // Robots. The diagonal of the stations' bounding box bounds every travel distance, so a
    // speed that crosses it within the duration cap keeps every travel time in range.
    let finite: Vec<(f64, f64)> =
        spec.stations.iter().map(|s| s.pos).filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    let extent = |f: fn(&(f64, f64)) -> f64| {
        let lo = finite.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = finite.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        if hi > lo {
            hi - lo
        } else {
            0.0
        }
    };
    let span = extent(|p| p.0).hypot(extent(|p| p.1));
    let mut robot_defs: Vec<Robot> = Vec::new();
    for (i, r) in spec.robots.iter().enumerate() {
        let home = stations.get(ck, &r.home, p(&[F("robots"), I(i), F("home")]));
        if !(r.speed.is_finite() && r.speed > 0.0) {
            ck.err(
                p(&[F("robots"), I(i), F("speed")]),
                ErrorKind::BadSpeed { robot: r.name.clone(), value: r.speed },
            );
        } else if span / r.speed > MAX_SECONDS {
            ck.err(
                p(&[F("robots"), I(i), F("speed")]),
                ErrorKind::SlowRobot { robot: r.name.clone(), value: r.speed, span },
            );
        }
        let pick = ck.duration(
            p(&[F("robots"), I(i), F("pick")]),
            format!("robot \"{}\" pick time", r.name),
            r.pick,
        );
        let place = ck.duration(
            p(&[F("robots"), I(i), F("place")]),
            format!("robot \"{}\" place time", r.name),
            r.place,
        );
        robot_defs.push(Robot {
            name: r.name.clone(),
            home: StationId(home.unwrap_or(0)),
            speed: if r.speed.is_finite() && r.speed > 0.0 { r.speed } else { 1.0 },
            pick: pick.unwrap_or(0),
            place: place.unwrap_or(0),
            actions: Vec::new(),
        });
    }
    robot_defs
}
