//! The deterministic simulation (`mas dst`) over the protocol machines: thousands of seeded
//! fault schedules of the paper example, a switching graph and a generated 16-follower swarm,
//! each checked against `mas simulate` to the bit. A failing seed is printed with its
//! schedule; every seed that ever failed is kept below as a regression.

use agents::dst::{run_many, run_schedule, schedule::FaultMix, Reference, Schedule};
use agents::scenario::{generated, Scenario, Topology};

fn paper(t_end: &str) -> Scenario {
    Scenario::load(None, &[format!("timing.t_end={t_end}")]).unwrap()
}

/// switching.toml with its switches every 0.1 s (chain -> star -> ring, period 0.3 s).
fn switching() -> Scenario {
    let text = include_str!("../../launch_scripts/scenarios/switching.toml")
        .replace("at = 1.0", "at = 0.1")
        .replace("at = 2.0", "at = 0.2")
        .replace("period = 3.0", "period = 0.3");
    Scenario::from_toml("switching.toml", &text, &["timing.t_end=0.35".to_string()]).unwrap()
}

fn swarm() -> Scenario {
    let text = generated(Topology::parse("chain").unwrap(), 16, 2, 5, 0.05);
    Scenario::from_toml("generated", &text, &[]).unwrap()
}

fn check(name: &str, r: &Reference, mix: FaultMix, first: u64, count: u64) {
    let (events, failed) = run_many(r, mix, first, count);
    let report: Vec<String> = failed
        .iter()
        .take(5)
        .map(|o| format!("{}\n  -> {}", o.schedule, o.violations.join("\n  -> ")))
        .collect();
    assert!(
        failed.is_empty(),
        "{name}: {} of {count} schedules failed (replay: mas dst --seed S); first ones:\n{}",
        failed.len(),
        report.join("\n")
    );
    assert!(events > count * 100, "{name}: only {events} events in {count} runs");
}

#[test]
fn the_paper_run_is_exact_under_7000_fault_schedules() {
    let r = Reference::new(paper("0.1"));
    check("paper", &r, FaultMix::ALL, 0, 7000);
}

#[test]
fn a_switching_graph_is_exact_under_2000_fault_schedules() {
    let r = Reference::new(switching());
    check("switching", &r, FaultMix::ALL, 0, 2000);
}

#[test]
fn a_16_follower_swarm_is_exact_under_1000_fault_schedules() {
    let r = Reference::new(swarm());
    check("swarm", &r, FaultMix::ALL, 0, 1000);
}

/// Under hold and zero the record is not the simulator's (absent followers are left out), but
/// every run still ends, with every node done and nothing recorded twice differently.
#[test]
fn under_hold_and_zero_every_run_ends_under_1000_schedules_each() {
    for policy in ["hold", "zero"] {
        let sc = Scenario::load(None, &["timing.t_end=0.1".into(), format!("timing.on_absent={policy}")]).unwrap();
        check(policy, &Reference::new(sc), FaultMix::ALL, 0, 1000);
    }
}

/// Every seed the simulation found a bug with, kept (scenario, on_absent, seed):
/// - hold 989 (and 970, 986, 991, 994): a follower far behind whose newest measurement was the
///   run's last read its backlog, then waited for a step beyond the run ("no measurement from
///   /plant for 40 s while waiting for step 101").
/// - hold 633: a leader restarted after the last /clock went out waited for a clock that never
///   came; hold 1690: the same for a follower restarted after the last measurement.
#[test]
fn every_seed_that_found_a_bug_passes() {
    let hold =
        Reference::new(Scenario::load(None, &["timing.t_end=0.1".into(), "timing.on_absent=hold".into()]).unwrap());
    for seed in [633u64, 970, 986, 989, 991, 994, 1690] {
        let o = run_schedule(
            &hold,
            Schedule::draw(seed, FaultMix::ALL, &hold.nodes, hold.sc.timing.steps()),
        );
        assert!(
            o.violations.is_empty(),
            "{}\n  -> {}",
            o.schedule,
            o.violations.join("\n  -> ")
        );
    }
}

/// A schedule replays bit for bit: the same seed, the same events and the same record.
#[test]
fn a_seed_replays_exactly() {
    let r = Reference::new(paper("0.05"));
    for seed in [1u64, 77, 4242] {
        let a = run_schedule(&r, Schedule::draw(seed, FaultMix::ALL, &r.nodes, r.sc.timing.steps()));
        let b = run_schedule(&r, Schedule::draw(seed, FaultMix::ALL, &r.nodes, r.sc.timing.steps()));
        assert_eq!(
            (a.events, a.sim_s.to_bits(), a.restarts),
            (b.events, b.sim_s.to_bits(), b.restarts)
        );
        assert_eq!(a.schedule.to_string(), b.schedule.to_string());
    }
}

/// The simulation can fail: a node that never comes back under `wait` ends the run with an
/// error naming it, and the invariant checker reports it.
#[test]
fn a_follower_that_never_returns_is_named() {
    let r = Reference::new(paper("0.05"));
    let mut s = Schedule::draw(3, FaultMix::parse("none").unwrap(), &r.nodes, r.sc.timing.steps());
    s.faults = vec![agents::dst::Fault::Kill {
        node: agents::dst::schedule::NodeId::Follower(2),
        at: 1_000_000,
        cut: 0,
        down: 10_000_000_000_000,
    }];
    let o = run_schedule(&r, s);
    assert!(
        o.violations
            .iter()
            .any(|v| v.contains("/plant failed: no control from /follower_3")),
        "{:?}",
        o.violations
    );
}
