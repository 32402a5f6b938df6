//! Learning runs: bit-identical across runs and thread counts, resumable exactly, curriculum
//! promotion, and the shipped training configs.

use std::sync::Arc;

use rmc_learners::config::WaitRule;
use rmc_learners::imitate::{Expert, ImitateConfig};
use rmc_learners::{EpisodeRecord, LearnError, Recorder, TrainConfig, Trainer, UpdateRecord};

use crate::{rel, root, scenario};

/// Keeps every record, formatted with `{:?}` so that comparisons are bit for bit (and tell
/// -0.0 from 0.0).
#[derive(Default)]
struct Mem {
    lines: Vec<String>,
    episodes: Vec<EpisodeRecord>,
}

impl Recorder for Mem {
    fn episode(&mut self, r: &EpisodeRecord) -> Result<(), LearnError> {
        self.lines.push(format!("{r:?}"));
        self.episodes.push(r.clone());
        Ok(())
    }
    fn update(&mut self, r: &UpdateRecord) -> Result<(), LearnError> {
        self.lines.push(format!("{r:?}"));
        Ok(())
    }
}

fn small() -> (TrainConfig, Arc<rmc_engine::Scenario>) {
    let path = root().join("tests/data/train/small.ron");
    let cfg = TrainConfig::from_ron(&std::fs::read_to_string(&path).unwrap(), "small.ron").unwrap();
    (cfg, scenario("scenarios/srmc.ron"))
}

fn train(cfg: TrainConfig, sc: &Arc<rmc_engine::Scenario>) -> (Mem, String) {
    let mut t = Trainer::new(cfg, Arc::clone(sc)).unwrap();
    let mut m = Mem::default();
    while !t.finished() {
        t.tick(&mut m).unwrap();
    }
    let policy = serde_json::to_string(&t.policy().unwrap()).unwrap();
    (m, policy)
}

#[test]
fn training_is_bit_identical_across_runs_and_thread_counts() {
    let (cfg, sc) = small();
    let (a, pa) = train(cfg.clone(), &sc);
    let (b, pb) = train(cfg.clone(), &sc);
    let (c, pc) = train(TrainConfig { threads: 2, ..cfg.clone() }, &sc);
    assert!(a.episodes.len() >= 20, "too few episodes logged: {}", a.episodes.len());
    assert!(a.lines.iter().any(|l| l.starts_with("UpdateRecord")), "no update ran");
    assert_eq!(a.lines, b.lines, "two runs differ");
    assert_eq!(pa, pb, "two runs end with different networks");
    assert_eq!(a.lines, c.lines, "1 and 2 threads differ");
    assert_eq!(pa, pc);
    // A different seed is a different run.
    let (d, _) = train(TrainConfig { seed: 6, ..cfg }, &sc);
    assert_ne!(a.lines, d.lines);
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    let (cfg, sc) = small();
    resumes_exactly(cfg.clone(), &sc);
    // With the time cost too (its reference time is measured again on resume).
    resumes_exactly(TrainConfig { time: Some(Default::default()), ..cfg }, &sc);
}

fn resumes_exactly(cfg: TrainConfig, sc: &Arc<rmc_engine::Scenario>) {
    let sc = Arc::clone(sc);
    let (whole, whole_policy) = train(cfg.clone(), &sc);

    let mut first = Trainer::new(TrainConfig { episodes: 9, ..cfg.clone() }, Arc::clone(&sc)).unwrap();
    let mut m = Mem::default();
    while !first.finished() {
        first.tick(&mut m).unwrap();
    }
    // Through JSON, as on disk.
    let json = serde_json::to_string(&first.checkpoint(Default::default()).unwrap()).unwrap();
    drop(first);
    let mut ck: rmc_learners::Checkpoint = serde_json::from_str(&json).unwrap();
    ck.config.episodes = cfg.episodes;
    let mut second = Trainer::resume(ck, Arc::clone(&sc)).unwrap();
    while !second.finished() {
        second.tick(&mut m).unwrap();
    }
    assert_eq!(m.lines, whole.lines, "the resumed run logged something else");
    assert_eq!(serde_json::to_string(&second.policy().unwrap()).unwrap(), whole_policy);
}

#[test]
fn keeping_the_best_policy_does_not_disturb_training_and_keeps_the_best_evaluated() {
    let (cfg, sc) = small();
    let run = |cfg: TrainConfig| {
        let mut t = Trainer::new(cfg, Arc::clone(&sc)).unwrap();
        let mut m = Mem::default();
        while !t.finished() {
            t.tick(&mut m).unwrap();
        }
        (t, m)
    };
    let (kept, with) = run(cfg.clone());
    let (plain, without) = run(TrainConfig { keep_best: None, ..cfg.clone() });
    // The evaluations run on their own simulations: the training curve is the same bit for bit.
    assert_eq!(with.lines, without.lines);
    assert_eq!(
        serde_json::to_string(&kept.last_policy().unwrap()).unwrap(),
        serde_json::to_string(&plain.policy().unwrap()).unwrap()
    );
    assert!(plain.best_eval().is_none() && plain.last_eval().is_none());

    // Evaluations at episodes 10 and 20 and at the end (24 or a little more: the envs end
    // episodes in lock-step); the run's policy is the best of them, and evaluating it again
    // gives its recorded evaluation.
    let best = kept.best_eval().expect("no evaluation kept").clone();
    let last = kept.last_eval().unwrap().clone();
    assert_eq!(last.episode, kept.episodes_ended());
    assert!(best.episode >= 10 && best.episode <= kept.episodes_ended(), "{best:?}");
    assert!(!last.better_than(&best), "the last evaluation {last:?} beats the kept {best:?}");
    let again = rmc_learners::best::evaluate(&kept.policy().unwrap(), &sc, 3, best.episode).unwrap();
    assert_eq!(again, best);
    // On a deterministic cell one seed stands for all.
    assert_eq!(best.seeds, 1);
    // Same config, same kept policy.
    let (twice, _) = run(cfg);
    assert_eq!(
        serde_json::to_string(&twice.policy().unwrap()).unwrap(),
        serde_json::to_string(&kept.policy().unwrap()).unwrap()
    );
}

#[test]
fn evaluations_rank_finishing_first_then_makespan_then_parts() {
    use rmc_learners::Evaluation;
    let e = |reached, parts, makespan| Evaluation {
        episode: 0,
        seeds: 3,
        reached,
        mean_parts_out: parts,
        mean_makespan_s: makespan,
    };
    assert!(e(2, 30.0, Some(900.0)).better_than(&e(1, 40.0, Some(800.0))));
    assert!(e(3, 40.0, Some(850.0)).better_than(&e(3, 40.0, Some(851.0))));
    assert!(e(0, 12.0, None).better_than(&e(0, 10.0, None)));
    // Ties are not better: the earlier policy stays.
    assert!(!e(3, 40.0, Some(850.0)).better_than(&e(3, 40.0, Some(850.0))));
}

#[test]
fn curriculum_promotes_on_an_easy_target() {
    // gRMC with one workpiece of each type: the buffers make it easy from the start.
    let sc = scenario("scenarios/grmc.ron");
    let cfg = TrainConfig {
        episodes: 40,
        n_envs: 4,
        icm: Some(Default::default()),
        curriculum: Some(rmc_learners::config::CurriculumConfig {
            targets: vec![1, 2, 3],
            window: 4,
            threshold: 0.5,
        }),
        ..TrainConfig::default_srmc()
    };
    let (m, _) = train(cfg, &sc);
    let stages: Vec<usize> = m.episodes.iter().map(|e| e.stage).collect();
    assert_eq!(stages[0], 0);
    assert!(stages.iter().any(|&s| s >= 1), "never promoted: {stages:?}");
    // Each episode's target is its stage's.
    for e in &m.episodes {
        assert_eq!(e.target, [1, 2, 3][e.stage]);
    }
}

#[test]
fn shipped_training_configs_validate() {
    insta::glob!("../../scenarios/train", "*.ron", |file| {
        let text = std::fs::read_to_string(file).unwrap();
        let cfg = TrainConfig::from_ron(&text, &rel(file)).unwrap_or_else(|e| panic!("{e}"));
        let cell = file.parent().unwrap().join(&cfg.scenario);
        assert!(cell.exists(), "{} names a missing scenario", rel(file));
        scenario(&rel(&cell.canonicalize().unwrap()));
    });
}

#[test]
fn invalid_training_configs() {
    insta::glob!("../data/invalid-train", "*.ron", |file| {
        let text = std::fs::read_to_string(file).unwrap();
        let errors = TrainConfig::from_ron(&text, &rel(file)).expect_err("an invalid config validated");
        assert!(errors.0.iter().all(|e| e.pos.is_some()), "{errors}");
        // The config's own words: no Rust type name, no raw control character.
        let shown = errors.to_string();
        for rust in [
            "Config`",
            "Config ",
            "AgentsMode",
            "OptimizerSpec",
            "GmVariant",
            "GmDecision",
            "GmStart",
            "identifier",
        ] {
            assert!(!shown.contains(rust), "{rust} in {shown}");
        }
        assert!(!shown.chars().any(rmc_engine::scenario::text::is_unprintable), "{shown:?}");
        insta::assert_snapshot!("errors", shown);
    });
}

#[test]
fn the_built_in_default_is_the_shipped_srmc_icm_gm_config() {
    let text = std::fs::read_to_string(root().join("scenarios/train/srmc-icm-gm.ron")).unwrap();
    let shipped = TrainConfig::from_ron(&text, "srmc-icm-gm.ron").unwrap();
    let builtin = TrainConfig::default_srmc();
    assert_eq!(TrainConfig { scenario: builtin.scenario.clone(), ..shipped }, builtin);
}

#[test]
fn a_central_agent_decides_for_every_robot() {
    // srmc-shared: either robot may move either type, so one agent must learn for both.
    let sc = scenario("scenarios/srmc-shared.ron");
    let (cfg, _) = small();
    let cfg = TrainConfig { agents: rmc_learners::AgentsMode::Central, episodes: 8, ..cfg };
    let (a, pa) = train(cfg.clone(), &sc);
    let (b, pb) = train(cfg, &sc);
    assert!(!a.episodes.is_empty());
    assert_eq!(a.lines, b.lines);
    assert_eq!(pa, pb);
    let policy: rmc_learners::PolicyFile = serde_json::from_str(&pa).unwrap();
    assert_eq!(policy.agents.len(), 1);
    // Its input carries the acting robot: the layout's features plus one flag per robot.
    let layout = rmc_engine::ObsLayout::new(&sc);
    assert_eq!(policy.agents[0].obs_dim, layout.len() + sc.robots().len());
    assert!(a.lines.iter().any(|l| l.contains("agent: 0")));
}

#[test]
fn the_safe_wait_rule_keeps_every_episode_out_of_deadlock() {
    // A no-buffer cycle of three types, where untrained agents deadlock.
    let sc = scenario("tests/data/cells/cycle3.ron");
    let cfg = TrainConfig {
        scenario: "cycle3.ron".into(),
        episodes: 12,
        n_envs: 4,
        keep_best: None,
        ..TrainConfig::default_srmc()
    };
    let outcomes = |wait| {
        let (m, _) = train(TrainConfig { wait, ..cfg.clone() }, &sc);
        m.episodes.iter().map(|e| e.outcome.clone()).collect::<Vec<_>>()
    };
    let free = outcomes(rmc_learners::config::WaitRule::Always);
    assert!(free.iter().any(|o| o == "deadlock"), "{free:?}");
    let safe = outcomes(rmc_learners::config::WaitRule::Safe);
    assert!(safe.len() >= 12 && safe.iter().all(|o| o == "target_reached"), "{safe:?}");
}

#[test]
fn imitation_starts_from_greedy_and_is_the_first_kept_policy() {
    // The gRMC with 3 of each type; greedy's makespan there from the engine itself.
    let sc = scenario("tests/data/cells/grmc3.ron");
    let mut sim = rmc_engine::Sim::new(Arc::clone(&sc), rmc_engine::SimConfig::default());
    rmc_engine::policy::run(&mut sim, 1, rmc_engine::Baseline::Greedy.controller().as_mut()).unwrap();
    let greedy_s = rmc_engine::time::ticks_to_seconds(sim.metrics().makespan);
    let cfg = TrainConfig {
        scenario: "grmc3.ron".into(),
        episodes: 4,
        n_envs: 2,
        imitate: Some(ImitateConfig { expert: Expert::Greedy, ..Default::default() }),
        ..TrainConfig::default_srmc()
    };
    let t = Trainer::new(cfg.clone(), Arc::clone(&sc)).unwrap();
    let first = t.best_eval().expect("the cloned policy was not evaluated").clone();
    assert_eq!(first.episode, 0);
    assert_eq!((first.reached, first.mean_makespan_s), (1, Some(greedy_s)), "greedy took {greedy_s} s");
    // Without imitation nothing is evaluated before training.
    let plain = Trainer::new(TrainConfig { imitate: None, ..cfg }, Arc::clone(&sc)).unwrap();
    assert!(plain.best_eval().is_none());
}

/// A baseline's makespan on a deterministic cell, seconds.
fn baseline_seconds(sc: &Arc<rmc_engine::Scenario>, b: rmc_engine::Baseline) -> f64 {
    let mut sim = rmc_engine::Sim::new(Arc::clone(sc), rmc_engine::SimConfig::default());
    let end = rmc_engine::policy::run(&mut sim, 1, b.controller().as_mut()).unwrap();
    assert_eq!(end, rmc_engine::EndReason::TargetReached, "{} did not finish", b.name());
    rmc_engine::time::ticks_to_seconds(sim.metrics().makespan)
}

#[test]
fn imitating_the_rollout_is_deterministic_and_dagger_stops_once_the_learner_agrees() {
    let sc = scenario("tests/data/cells/grmc3.ron");
    let cfg = TrainConfig {
        scenario: "grmc3.ron".into(),
        episodes: 8,
        n_envs: 2,
        wait: WaitRule::Always,
        imitate: Some(ImitateConfig { epochs: 200, ..Default::default() }),
        ..TrainConfig::default_srmc()
    };
    let run = |cfg: TrainConfig| {
        let mut t = Trainer::new(cfg, Arc::clone(&sc)).unwrap();
        let imitation = t.imitation().expect("no imitation ran").clone();
        let mut m = Mem::default();
        while !t.finished() {
            t.tick(&mut m).unwrap();
        }
        (imitation, m.lines, serde_json::to_string(&t.policy().unwrap()).unwrap())
    };
    let (ia, la, pa) = run(cfg.clone());
    let (ib, lb, pb) = run(cfg.clone());
    assert_eq!(ia, ib, "two imitations differ");
    assert_eq!(la, lb, "two training curves after the same imitation differ");
    assert_eq!(pa, pb);
    assert_eq!(ia.expert, "rollout");
    // Round 0 is the expert's own episode: the rollout baseline's makespan.
    let rollout_s = baseline_seconds(&sc, rmc_engine::Baseline::Rollout);
    assert_eq!(ia.rounds[0].mean_makespan_s, Some(rollout_s));
    assert_eq!(ia.rounds[0].disagreements, 0);
    // The last round is the learner's own, with every labelled action taken: the cloned
    // policy makes the expert's schedule, and it is the first kept candidate.
    let last = ia.rounds.last().unwrap();
    assert!(ia.rounds.len() >= 2, "{ia:?}");
    assert_eq!((last.disagreements, last.mean_makespan_s), (0, Some(rollout_s)), "{ia:?}");
    let t = Trainer::new(cfg.clone(), Arc::clone(&sc)).unwrap();
    assert_eq!(t.best_eval().unwrap().mean_makespan_s, Some(rollout_s));
    // Another seed initialises other networks: another imitation, the same schedule.
    let (ic, lc, _) = run(TrainConfig { seed: 9, ..cfg });
    assert_ne!(la, lc);
    assert_eq!(ic.rounds.last().unwrap().mean_makespan_s, Some(rollout_s));
}

#[test]
fn a_rollout_expert_with_more_rollouts_labels_as_that_rollout_and_is_deterministic() {
    // A small stochastic cell; `wait: Always` so the expert's options are the baseline's own.
    let sc = scenario("tests/data/cells/flex3.ron");
    assert!(sc.is_stochastic());
    let cfg = |rollouts| TrainConfig {
        scenario: "flex3.ron".into(),
        episodes: 2,
        n_envs: 2,
        wait: WaitRule::Always,
        imitate: Some(ImitateConfig { episodes: 2, rounds: 1, epochs: 20, rollouts, ..Default::default() }),
        ..TrainConfig::default_srmc()
    };
    let imitation = |rollouts| {
        let t = Trainer::new(cfg(rollouts), Arc::clone(&sc)).unwrap();
        let policy = serde_json::to_string(&t.policy().unwrap()).unwrap();
        (t.imitation().expect("no imitation ran").clone(), policy)
    };
    // Leaving the field out is the baseline's four rollouts, bit for bit.
    assert_eq!(imitation(None), imitation(Some(4)));
    let (a, pa) = imitation(Some(16));
    assert_eq!((a.clone(), pa), imitation(Some(16)), "two imitations with 16 rollouts differ");
    // Round 0 is the expert's own episodes: the rollout baseline with 16 rollouts per option.
    let config = rmc_engine::policy::RolloutConfig { rollouts: 16, wait: true };
    let mut sim = rmc_engine::Sim::new(Arc::clone(&sc), rmc_engine::SimConfig::default());
    let mut total = 0.0;
    for k in 0..2 {
        let seed = rmc_learners::train::episode_seed(1, usize::MAX, k);
        let mut expert = rmc_engine::policy::RolloutPolicy::new(config);
        let end = rmc_engine::policy::run(&mut sim, seed, &mut expert).unwrap();
        assert_eq!(end, rmc_engine::EndReason::TargetReached);
        total += rmc_engine::time::ticks_to_seconds(sim.metrics().makespan);
    }
    assert_eq!(a.rounds[0].reached, 2);
    assert_eq!(a.rounds[0].mean_makespan_s, Some(total / 2.0));
    assert_eq!(a.rounds[0].disagreements, 0);
}

#[test]
fn keep_best_evaluates_on_the_seeds_from_its_first_seed() {
    // Three one-seed evaluations from seeds 1, 2, 3 make the one three-seed evaluation.
    let sc = scenario("tests/data/cells/flex3.ron");
    let cfg = TrainConfig {
        scenario: "flex3.ron".into(),
        episodes: 2,
        n_envs: 2,
        imitate: Some(ImitateConfig { expert: Expert::Greedy, epochs: 50, ..Default::default() }),
        ..TrainConfig::default_srmc()
    };
    let policy = Trainer::new(cfg.clone(), Arc::clone(&sc)).unwrap().policy().unwrap();
    let all = rmc_learners::best::evaluate(&policy, &sc, 3, 0).unwrap();
    let one = |first| rmc_learners::best::evaluate_from(&policy, &sc, first, 1, 0).unwrap();
    let singles: Vec<_> = (1..=3).map(one).collect();
    assert_eq!(all.reached, 3, "{all:?}");
    assert!(singles.iter().all(|e| e.seeds == 1 && e.reached == 1), "{singles:?}");
    let mean = singles.iter().map(|e| e.mean_makespan_s.unwrap()).sum::<f64>() / 3.0;
    assert!((mean - all.mean_makespan_s.unwrap()).abs() < 1e-9, "{mean} against {all:?}");
    // The seeds differ: a stochastic cell gives each its own makespan.
    assert_ne!(singles[0].mean_makespan_s, singles[1].mean_makespan_s);
    // The trainer's first evaluation (the imitated policy) uses `first_seed`.
    let from = |first_seed| {
        let kb = rmc_learners::config::KeepBestConfig { first_seed, ..Default::default() };
        let t = Trainer::new(TrainConfig { keep_best: Some(kb), ..cfg.clone() }, Arc::clone(&sc)).unwrap();
        t.best_eval().unwrap().clone()
    };
    assert_eq!(from(1), all);
    let later = rmc_learners::best::evaluate_from(&policy, &sc, 101, 3, 0).unwrap();
    assert_eq!(from(101), later);
    assert_ne!(later.mean_makespan_s, all.mean_makespan_s);
}

#[test]
fn expert_iteration_is_deterministic_and_its_policy_makes_the_searched_schedule() {
    let sc = scenario("tests/data/cells/grmc3.ron");
    let iterate = rmc_learners::imitate::IterateConfig { iterations: 3, budget: 300, ..Default::default() };
    let cfg = TrainConfig {
        scenario: "grmc3.ron".into(),
        episodes: 4,
        n_envs: 2,
        wait: WaitRule::Always,
        imitate: Some(ImitateConfig { epochs: 200, iterate: Some(iterate), ..Default::default() }),
        ..TrainConfig::default_srmc()
    };
    let run = |cfg: TrainConfig| {
        let mut t = Trainer::new(cfg, Arc::clone(&sc)).unwrap();
        let imitation = t.imitation().expect("no imitation ran").clone();
        let first = t.best_eval().expect("the iterated policy was not evaluated").clone();
        // Training goes on from the kept policy with its own optimizer state: the fits step
        // an optimizer of the imitation's, never the agents' (which no update has stepped).
        for a in &t.policy().unwrap().agents {
            assert_eq!((a.ac_opt.t, a.ac_opt.m.len(), a.updates), (0, 0, 0));
        }
        let mut m = Mem::default();
        while !t.finished() {
            t.tick(&mut m).unwrap();
        }
        (imitation, first, m.lines, serde_json::to_string(&t.policy().unwrap()).unwrap())
    };
    let (ia, fa, la, pa) = run(cfg.clone());
    let (ib, fb, lb, pb) = run(cfg.clone());
    assert_eq!(ia, ib, "two expert iterations differ");
    assert_eq!(fa, fb);
    assert_eq!(la, lb, "two training curves after the same iterations differ");
    assert_eq!(pa, pb);
    let its = &ia.iterations;
    assert!(!its.is_empty() && its.len() <= 3, "{its:?}");
    // The first search runs over the imitated policy, which makes the rollout's schedule; the
    // search never ends worse than its base.
    let rollout_s = baseline_seconds(&sc, rmc_engine::Baseline::Rollout);
    assert_eq!(its[0].policy_makespan_s, Some(rollout_s), "{its:?}");
    for it in its {
        let (p, s) = (it.policy_makespan_s.unwrap(), it.search_makespan_s.unwrap());
        assert!(s <= p, "the search ended worse than its base: {it:?}");
    }
    // An iteration whose fit took every decision of the schedule leaves a policy that makes
    // the searched schedule: the next search's base.
    for w in its.windows(2) {
        if w[0].disagreements == 0 {
            assert_eq!(w[1].policy_makespan_s, w[0].search_makespan_s, "{its:?}");
        }
    }
    assert!(its[0].search_makespan_s.unwrap() < rollout_s, "the search found nothing better: {its:?}");
    // Every label is one the learner may take (it may always wait here); an iteration whose
    // search improved nothing fits nothing, and its count is of the policy's own schedule,
    // every decision of which the policy takes.
    for it in its {
        assert_eq!(it.masked, 0, "{its:?}");
        assert!(it.decisions > 0, "{its:?}");
        if it.search_makespan_s == it.policy_makespan_s {
            assert_eq!((it.fits, it.disagreements), (0, 0), "{its:?}");
        }
    }
    // The kept policy, the first candidate of keep_best, is the best policy of the iterations.
    let best = its.iter().filter_map(|it| it.policy_makespan_s).fold(f64::INFINITY, f64::min);
    let kept = fa.mean_makespan_s.unwrap();
    assert!(kept <= best, "kept {kept} s, the iterations' best policy {best} s: {its:?}");
    // Without `iterate` the imitation reports no iterations.
    let plain = Trainer::new(
        TrainConfig { imitate: Some(ImitateConfig { epochs: 200, ..Default::default() }), ..cfg },
        Arc::clone(&sc),
    )
    .unwrap();
    assert!(plain.imitation().unwrap().iterations.is_empty());
}

#[test]
fn the_minimal_config_is_no_worse_than_greedy_on_a_small_cell() {
    // The minimal config as a user writes it, on the gRMC with 3 of each type.
    let text = r#"Train(scenario: "grmc3.ron", episodes: 16, n_envs: 2, icm: (), gm: ())"#;
    let cfg = TrainConfig::from_ron(text, "minimal.ron").unwrap();
    assert!(cfg.imitate.is_some(), "the minimal config does not imitate");
    let sc = scenario("tests/data/cells/grmc3.ron");
    let greedy_s = baseline_seconds(&sc, rmc_engine::Baseline::Greedy);
    let mut t = Trainer::new(cfg, Arc::clone(&sc)).unwrap();
    let mut m = Mem::default();
    while !t.finished() {
        t.tick(&mut m).unwrap();
    }
    let kept = t.best_eval().expect("nothing was evaluated").clone();
    let learned = kept.mean_makespan_s.expect("the kept policy does not finish");
    assert!(learned <= greedy_s, "learned {learned} s, greedy {greedy_s} s");
    // The policy file acts as evaluated.
    let e = rmc_learners::best::evaluate(&t.policy().unwrap(), &sc, 1, 0).unwrap();
    assert_eq!(e.mean_makespan_s, Some(learned));
}

#[test]
fn the_learned_grmc_schedule_replays_through_the_engine_and_passes_the_physics_checker() {
    // The schedule of a learned policy (RESULTS.md, "Makespan"), shorter than the reference's.
    let sc = scenario("scenarios/grmc.ron");
    let text = std::fs::read_to_string(root().join("docs/results/grmc-learned.plan.json")).unwrap();
    let plan = rmc_engine::Plan::from_json(&text, "grmc-learned.plan.json", &sc).unwrap();
    assert_eq!(plan.makespan, Some(745_254));
    let seed = plan.seed;
    let mut sim = rmc_engine::Sim::new(Arc::clone(&sc), rmc_engine::SimConfig { trace: true, reward: None });
    let mut ctl = rmc_engine::PlanPolicy::new(plan, &sc);
    let end = rmc_engine::policy::run(&mut sim, seed, &mut ctl).unwrap();
    assert_eq!(end, rmc_engine::EndReason::TargetReached);
    assert_eq!(sim.metrics().makespan, 745_254);
    let jsonl = rmc_engine::trace::to_jsonl(&sc, seed, sim.trace());
    crate::physics::check_trace(&sc, &jsonl).unwrap();
}
