//! The deterministic simulation (`mas dst`) over the protocol machines: thousands of seeded
//! fault schedules of the paper example, a switching graph and a generated 16-follower swarm,
//! each checked against `mas simulate` to the bit. A failing seed is printed with its
//! schedule; every seed that ever failed is kept below as a regression.

use agents::dst::{run_many, run_schedule, schedule::FaultMix, Reference, Schedule};
use agents::scenario::{generated, leader_share, Scenario, Topology};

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

/// `mas generate --followers 16 --seed 5 --t-end 0.05 --leader-share S`: with the default share
/// every follower also hears the leader, so follower 8 hears both the leader and follower 7.
fn swarm(share: f64) -> Scenario {
    let text = generated(Topology::parse("chain").unwrap(), 16, 2, 5, 0.05, share);
    Scenario::from_toml("generated", &text, &[]).unwrap()
}

/// Runs `count` schedules; every one passes, and the records were held against `mas simulate`:
/// in full under `wait`, and under hold and zero in full for at least `min_exact` of them.
fn check(name: &str, r: &Reference, mix: FaultMix, first: u64, count: u64, min_exact: u64) -> agents::dst::Summary {
    let sum = run_many(r, mix, first, count);
    let report: Vec<String> = sum
        .failed
        .iter()
        .take(5)
        .map(|o| format!("{}\n  -> {}", o.schedule, o.violations.join("\n  -> ")))
        .collect();
    assert!(
        sum.failed.is_empty(),
        "{name}: {} of {count} schedules failed (replay: mas dst --seed S); first ones:\n{}",
        sum.failed.len(),
        report.join("\n")
    );
    assert!(
        sum.events > count * 100,
        "{name}: only {} events in {count} runs",
        sum.events
    );
    assert!(
        sum.exact >= min_exact,
        "{name}: only {} of {count} records held against mas simulate in full, expected at least {min_exact}",
        sum.exact
    );
    sum
}

#[test]
fn the_paper_run_is_exact_under_7000_fault_schedules() {
    let r = Reference::new(paper("0.1"));
    let sum = check("paper", &r, FaultMix::ALL, 0, 7000, 7000);
    // killed writers took samples with them (168 in the first 3000), and every one of them is
    // in the record: their next incarnations said them again
    assert!(
        sum.lost_with_writer >= 100,
        "only {} samples lost with their writer: the journals are hardly exercised",
        sum.lost_with_writer
    );
    assert_eq!(sum.lost_unrecorded, 0, "under wait every one is said again");
}

#[test]
fn a_switching_graph_is_exact_under_2000_fault_schedules() {
    let r = Reference::new(switching());
    check("switching", &r, FaultMix::ALL, 0, 2000, 2000);
}

#[test]
fn a_16_follower_swarm_is_exact_under_1000_fault_schedules() {
    // a malformed leader sample claiming agent 7 was filed as follower 7's state by follower 8
    // (372 of these 1000 schedules) until the world filed samples by the writer they came on
    let r = Reference::new(swarm(leader_share(2)));
    check("swarm", &r, FaultMix::ALL, 0, 1000, 1000);
}

fn under(sc: Scenario, policy: &str) -> Scenario {
    use mas_node::timing::OnAbsent;
    let mut sc = sc;
    sc.timing.on_absent = if policy == "hold" {
        OnAbsent::Hold
    } else {
        OnAbsent::Zero
    };
    sc
}

/// Under hold and zero an absent source is left out, so the record is the simulator's only up
/// to the schedule's first fault that can cost a deadline (a kill, a pause, a sample or a match
/// slower than a third of it): every fallback the record shows is one the schedule caused. Every
/// run still ends, every measurement is recorded, nothing is recorded twice differently.
#[test]
fn under_hold_and_zero_every_fallback_is_caused_by_the_schedule() {
    for policy in ["hold", "zero"] {
        let r = Reference::new(under(paper("0.1"), policy));
        let sum = check(&format!("paper, {policy}"), &r, FaultMix::ALL, 0, 1000, 80);
        assert!(
            sum.exact_rows > 15_000,
            "{policy}: only {} rows held to the bit",
            sum.exact_rows
        );
        check(
            &format!("switching, {policy}"),
            &Reference::new(under(switching(), policy)),
            FaultMix::ALL,
            0,
            300,
            10,
        );
        check(
            &format!("swarm, {policy}"),
            &Reference::new(under(swarm(leader_share(2)), policy)),
            FaultMix::ALL,
            0,
            300,
            10,
        );
    }
}

/// Lockstep over best-effort topics: a lost sample is gone, and said again only when the plant
/// repeats its step. Exact all the same. (Before the run ended with the clock past its last
/// step, 1 schedule in 5 failed: a lost control or state of the last step was never said again,
/// its sender had ended.)
#[test]
fn over_best_effort_the_paper_run_is_exact_under_1000_fault_schedules() {
    let sc = Scenario::load(None, &["timing.t_end=0.1".into(), "timing.qos=\"best_effort\"".into()]).unwrap();
    check("paper, best effort", &Reference::new(sc), FaultMix::ALL, 0, 1000, 1000);
}

/// The check can fail: held against another run's reference, a schedule without faults shows
/// a fallback the schedule did not cause.
#[test]
fn under_hold_a_fallback_without_a_cause_is_named() {
    let r = Reference::new(under(paper("0.05"), "hold"));
    let other = under(
        Scenario::load(
            None,
            &["timing.t_end=0.05".into(), "plant.disturbance=[0.5, 0.5]".into()],
        )
        .unwrap(),
        "hold",
    );
    let wrong = Reference {
        result: agents::sim::run(&other, &agents::sim::RunOptions::default()),
        ..r
    };
    let s = Schedule::draw(
        3,
        FaultMix::parse("none").unwrap(),
        &wrong.nodes,
        wrong.sc.timing.steps(),
    );
    let o = run_schedule(&wrong, s);
    assert_eq!(o.violations.len(), 1, "{:?}", o.violations);
    assert!(
        o.violations[0].contains("simulate") && o.violations[0].ends_with("the schedule causes no fallback"),
        "{:?}",
        o.violations
    );
}

/// Under hold a follower killed for 2.6 s (seed 20: follower 3 at step 30) keeps its last control
/// on its plant for 209 steps; back at step 239, its fresh start (u ~ 6300) drives its
/// out-neighbours off, and the plant ends the run with the divergence (exit 3 on a real run):
/// an outcome of the fault, not a protocol failure. The record before the kill is still the
/// simulator's to the bit.
#[test]
fn under_hold_a_loop_left_open_by_a_fault_may_diverge_and_the_plant_says_where() {
    let r = Reference::new(under(switching(), "hold"));
    let o = run_schedule(&r, Schedule::draw(20, FaultMix::ALL, &r.nodes, r.sc.timing.steps()));
    assert!(o.violations.is_empty(), "{:?}", o.violations);
    assert!(o.diverged, "seed 20 no longer diverges: {}", o.schedule);
    assert!(
        o.exact_rows >= 25,
        "only {} rows held to the bit before the kill at step 30",
        o.exact_rows
    );
}

/// Every seed the simulation found a bug with, kept (scenario, on_absent, seed):
/// - hold 989 (and 970, 986, 991, 994): a follower far behind whose newest measurement was the
///   run's last read its backlog, then waited for a step beyond the run ("no measurement from
///   /plant for 40 s while waiting for step 101").
/// - hold 633: a leader restarted after the last /clock went out waited for a clock that never
///   came; hold 1690: the same for a follower restarted after the last measurement.
/// - hold 996 (and 181 others of the first 1000): the simulation itself started the plant
///   before the followers, whose readers then missed step 0; the plant's discovery waits for
///   them, so the world now starts it last.
/// - the 16-chain under hold and zero, seed 238 (default share) and 162 (share 0): steps slowed
///   by an absent follower spaced /clock (every 10 steps, best effort) 3.5 s apart; two lost in
///   a row and the leader took the plant for gone ("no /clock from /plant for 10.0 s"). The
///   plant now also sends it at a step begun 1 s after the last one.
/// - wait 368, 422, 760, 962, 1089 (13 of the first 3000): a follower killed while a
///   controller state of it was being repaired took the repair with it, and the recorder never
///   had that step. A resumed follower now says its journal's controller states again (the
///   plant its measurements, a restarted leader its states before the step it joins at; the
///   record may no longer lack any sample).
/// - hold 679 (once the plant said its journal again): follower 4, restarted during the plant's
///   close, missed the last end /clock (best effort) and waited 40 s for a plant that had
///   gone. A control of an earlier step during the close now makes the plant say the end
///   again.
#[test]
fn every_seed_that_found_a_bug_passes() {
    let hold =
        Reference::new(Scenario::load(None, &["timing.t_end=0.1".into(), "timing.on_absent=hold".into()]).unwrap());
    for seed in [633u64, 970, 986, 989, 991, 994, 996, 1690, 679] {
        passes("paper, hold", &hold, seed);
    }
    let wait = Reference::new(paper("0.1"));
    for seed in [368u64, 422, 760, 962, 1089] {
        passes("paper, wait", &wait, seed);
    }
    for (share, policy, seed) in [(None, "hold", 238), (None, "zero", 238), (Some(0.0), "hold", 162)] {
        let r = Reference::new(under(swarm(share.unwrap_or(leader_share(2))), policy));
        passes(&format!("16-chain, {policy}"), &r, seed);
    }
}

/// Schedule `seed` of `r` breaks no invariant.
fn passes(name: &str, r: &Reference, seed: u64) {
    let o = run_schedule(r, Schedule::draw(seed, FaultMix::ALL, &r.nodes, r.sc.timing.steps()));
    assert!(
        o.violations.is_empty(),
        "{name}, seed {seed}: {}\n  -> {}",
        o.schedule,
        o.violations.join("\n  -> ")
    );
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

/// Every node killed at every action (0 to 5 of a batch) of the run's last three steps and its
/// end, and restarted 0.1 s later: the run completes, exact. Found so (a sweep, not a seed): a
/// plant killed during its last step came back from its checkpoint of that step and waited for
/// ever for the followers, which had answered it and ended; now a lockstep run ends with the
/// clock past its last step, once the plant has every control of it.
#[test]
fn a_node_killed_at_any_action_of_the_last_steps_is_restarted_and_the_run_completes_exact() {
    use agents::dst::Fault;
    let r = Reference::new(paper("0.05"));
    let base = Schedule::draw(3, FaultMix::parse("none").unwrap(), &r.nodes, r.sc.timing.steps());
    let free = run_schedule(&r, base.clone());
    assert!(free.violations.is_empty(), "{:?}", free.violations);
    let last = (free.last_step_s.expect("the last step went out") * 1e9) as u64;
    // a step takes about three hops of the mean delay; from three steps before to one after
    let step = 3 * (base.delay.0 + base.delay.1) / 2;
    let (from, to) = (last - 3 * step, last + step);
    let mut runs = 0;
    let mut failed = Vec::new();
    for &node in &r.nodes {
        for i in 0..=40 {
            for cut in 0..6 {
                let mut s = base.clone();
                let at = from + (to - from) * i / 40;
                s.faults = vec![Fault::Kill {
                    node,
                    at,
                    cut,
                    down: 100_000_000,
                }];
                let o = run_schedule(&r, s);
                runs += 1;
                if !o.violations.is_empty() {
                    failed.push(format!(
                        "{node} at {at} ns after {cut} actions: {}",
                        o.violations.join("; ")
                    ));
                }
            }
        }
    }
    assert!(runs >= 6 * 41 * 6, "{runs} runs");
    assert!(
        failed.is_empty(),
        "{} of {runs} failed, first ones:\n{}",
        failed.len(),
        failed[..failed.len().min(5)].join("\n")
    );
}
