//! The sRMC deadlock of CELL-MODEL.md §4, scripted: M1 holds a finished WP1 that needs M2 while
//! M2 holds a finished WP2 that needs M1.

use rmc_engine::policy::{run, Controller};
use rmc_engine::{Action, DecisionPoint, EndReason, Sim, SimConfig, Status};

use crate::physics::check_trace;
use crate::scenario;

/// Plays moves named by `(robot, from, to, type)`, in order, as they are asked for.
struct Script(Vec<(&'static str, &'static str, &'static str, &'static str)>, usize);

impl Controller for Script {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let sc = sim.scenario();
        let (robot, from, to, ty) = self.0[self.1];
        assert_eq!(sc.robot(point.robot).name, robot, "the script expected {robot} to be asked");
        self.1 += 1;
        let i = sc
            .robot(point.robot)
            .actions
            .iter()
            .position(|m| {
                let l = sc.link(m.link);
                sc.station(l.from).name == from && sc.station(l.to).name == to && sc.wp_type(m.ty).name == ty
            })
            .expect("scripted move not in the robot's action list");
        assert!(sim.mask()[i], "scripted move {from}->{to} is not feasible");
        Action::Move(i)
    }
}

#[test]
fn srmc_cross_blocking_is_a_deadlock() {
    let sc = scenario("scenarios/srmc.ron");
    let mut sim = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
    let mut script = Script(vec![("cobra", "IB1", "M1", "WP1"), ("irb1400", "IB2", "M2", "WP2")], 0);
    let end = run(&mut sim, 1, &mut script).unwrap();
    assert_eq!(end, EndReason::Deadlock);
    assert_eq!(script.1, 2, "no further decision may be asked once both machines hold");

    // The deadlock is declared when the last processing ends: WP2 on M2.
    let irb = sc.robot_ids().find(|&r| sc.robot(r).name == "irb1400").unwrap();
    let (ib2, m2) = (sc.cell().station_by_name("IB2").unwrap(), sc.cell().station_by_name("M2").unwrap());
    let link = sc.cell().link_ids().find(|&l| sc.link(l).from == ib2 && sc.link(l).to == m2).unwrap();
    let wp2 = sc.type_ids().find(|&t| sc.wp_type(t).name == "WP2").unwrap();
    let rob = sc.robot(irb);
    let expected = sc.travel(irb, rob.home, ib2)
        + rob.pick
        + sc.link_travel(irb, link)
        + rob.place
        + match sc.process_time(m2, wp2) {
            Some(rmc_engine::rng::Dist::Fixed(t)) => *t,
            _ => unreachable!(),
        };
    // From srmc.ron: 0 + 1200 (pick) + 800 (400 mm at 500 mm/s) + 1200 (place) + 14000 (M2, WP2).
    assert_eq!(expected, 17_200);
    assert_eq!(sim.metrics().makespan, expected);

    let m = sim.metrics();
    assert_eq!(m.parts_out(), 0);
    let jsonl = rmc_engine::trace::to_jsonl(&sc, 1, sim.trace());
    let replay = check_trace(&sc, &jsonl).unwrap();
    assert_eq!(replay.reason, "deadlock");
    assert!(jsonl
        .trim_end()
        .ends_with(r#"{"t":17200,"ev":"episode_end","reason":"deadlock","makespan":17200}"#));
}

#[test]
fn stepping_api_reports_deadlock_and_refuses_further_steps() {
    let sc = scenario("scenarios/srmc.ron");
    let mut sim = Sim::new(sc, SimConfig::default());
    let mut st = sim.reset(1);
    let mut moves = 0;
    while let Status::Decide(_) = st.status {
        // The first feasible move: both robots load their first machine, then nothing is possible.
        let i = sim.mask().iter().position(|&f| f).unwrap();
        st = sim.step(Action::Move(i)).unwrap();
        moves += 1;
    }
    assert_eq!(st.status, Status::Done(EndReason::Deadlock));
    assert_eq!(moves, 2);
    assert_eq!(sim.step(Action::Wait), Err(rmc_engine::ActionError::EpisodeOver));
}

#[test]
fn wait_is_refused_when_nothing_is_pending() {
    let sc = scenario("scenarios/srmc.ron");
    let mut sim = Sim::new(sc, SimConfig::default());
    let st = sim.reset(1);
    let Status::Decide(dp) = st.status else { panic!("no decision") };
    // At t = 0 only the releases have run: nothing is pending, but irb1400 can still move,
    // so cobra may wait; irb1400, asked last, may not.
    assert!(dp.wait_allowed);
    let st = sim.step(Action::Wait).unwrap();
    let Status::Decide(dp) = st.status else { panic!("no decision") };
    assert_eq!(sim.scenario().robot(dp.robot).name, "irb1400");
    assert!(!dp.wait_allowed);
    assert!(matches!(sim.step(Action::Wait), Err(rmc_engine::ActionError::WaitNotAllowed { .. })));
}
