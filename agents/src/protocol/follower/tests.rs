use super::*;
use crate::sim::{run, RunOptions};
use mas_msgs::Time;

pub(super) fn paper(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::load(None, &sets).unwrap()
}

pub(super) fn machine(sc: &Scenario, j: usize, resume: Option<FollowerCheckpoint>) -> FollowerMachine {
    let setup = FollowerSetup {
        j,
        keep_subscriptions: false,
        resume,
        replay: Vec::new(),
    };
    FollowerMachine::new(sc, setup).unwrap()
}

pub(super) fn drain(m: &mut FollowerMachine, now: Nanos) -> Vec<FollowerAction> {
    std::iter::from_fn(|| m.poll_action(now)).collect()
}

pub(super) fn st(sc: &Scenario, agent: u32, k: u64, x: &[f64]) -> AgentState {
    AgentState {
        stamp: Time::from_secs_f64_clamped(sc.timing.t(k)),
        step: k,
        agent,
        x: x.to_vec(),
    }
}

pub(super) fn meas(sc: &Scenario, agent: u32, k: u64, x: &[f64]) -> FollowerEvent {
    FollowerEvent::Measurement {
        msg: st(sc, agent, k, x),
        late_ns: 0,
    }
}

pub(super) fn leader(sc: &Scenario, k: u64) -> FollowerEvent {
    let mut x = vec![0.0; sc.n];
    sc.leader.state(sc.timing.t(k), &mut x);
    FollowerEvent::State {
        from: 0,
        msg: st(sc, 0, k, &x),
    }
}

pub(super) fn kinds(a: &[FollowerAction]) -> Vec<&'static str> {
    a.iter()
        .map(|a| match a {
            FollowerAction::PublishState(_) => "state",
            FollowerAction::PublishControl(_) => "control",
            FollowerAction::PublishControllerState(_) => "cs",
            FollowerAction::Checkpoint(_) => "checkpoint",
            FollowerAction::Subscribe(_) => "subscribe",
            FollowerAction::Unsubscribe(_) => "unsubscribe",
            FollowerAction::Step(_) => "step",
            FollowerAction::Finished { .. } => "finished",
            FollowerAction::Failed(_) => "failed",
        })
        .collect()
}

pub(super) fn control(a: &[FollowerAction]) -> Option<&Control> {
    a.iter().find_map(|a| match a {
        FollowerAction::PublishControl(c) => Some(c),
        _ => None,
    })
}

/// Follower 2 of the paper hears only the leader: fed the in-process run's measurements and
/// the leader's states, it answers every step with the simulator's u, to the bit.
#[test]
fn follower_2_answers_each_step_as_the_simulator_does() {
    let sc = paper(&["timing.t_end=0.05"]);
    let reference = run(&sc, &RunOptions::default());
    let (lay, j) = (&reference.layout, 1usize);
    let mut m = machine(&sc, j, None);
    assert_eq!(m.sources(), vec![0]);
    let mut answered = 0;
    for k in 0..=sc.steps {
        let row = reference.row(k as usize);
        let x = &row[lay.cells(crate::record::Quantity::X, j)];
        let now = k * 1_000_000;
        m.handle(now, meas(&sc, 2, k, x));
        let a = drain(&mut m, now);
        assert_eq!(kinds(&a), ["state"], "step {k}: the state goes out first");
        m.handle(now + 1, leader(&sc, k));
        let a = drain(&mut m, now + 1);
        assert_eq!(kinds(&a), ["checkpoint", "control", "cs", "step"], "step {k}");
        let u = control(&a).unwrap().u;
        let u_ref = row[lay.cells(crate::record::Quantity::U, j)][0];
        assert_eq!(u.to_bits(), u_ref.to_bits(), "step {k}: u {u} != simulate {u_ref}");
        answered += 1;
    }
    assert_eq!(answered, 51);
    // the last step is answered; the run ends when the plant says so: the clock past it
    let end = 51 * 1_000_000;
    let x = &reference.row(50)[lay.cells(crate::record::Quantity::X, j)];
    m.handle(end, meas(&sc, 2, 50, x));
    assert_eq!(
        kinds(&drain(&mut m, end)),
        ["state", "control"],
        "the last step said again"
    );
    m.handle(end + 1, clock(&sc, 50));
    assert!(
        drain(&mut m, end + 1).is_empty(),
        "the clock of the last step is not its end"
    );
    m.handle(end + 2, clock(&sc, 51));
    assert_eq!(kinds(&drain(&mut m, end + 2)), ["finished"]);
    assert_eq!(m.poll_timeout(), None, "done: no timer");
}

pub(super) fn clock(sc: &Scenario, k: u64) -> FollowerEvent {
    FollowerEvent::Clock(mas_msgs::Clock {
        clock: Time::from_secs_f64_clamped(sc.timing.t(k)),
    })
}

/// Without the end of the run (its /clock lost every time, or the plant gone after it had
/// everything) a follower that answered the last step ends once the plant has been silent as
/// long as it waits for a gone plant, without an error.
#[test]
fn after_the_last_step_silence_ends_the_run_without_an_error() {
    let sc = paper(&["timing.t_end=0.002"]);
    let mut m = machine(&sc, 1, None);
    for k in 0..=2 {
        m.handle(k, meas(&sc, 2, k, &[0.6, -0.9]));
        m.handle(k, leader(&sc, k));
        drain(&mut m, k);
    }
    let t = m.poll_timeout().unwrap();
    assert!(t > 30_000_000_000, "waits as for a gone plant: {t} ns");
    m.handle_timeout(t - 1);
    assert!(drain(&mut m, t - 1).is_empty());
    m.handle_timeout(t);
    assert_eq!(kinds(&drain(&mut m, t)), ["finished"]);
}

/// Under on_absent = "wait" a missing leader state is waited for deadline after deadline
/// (each one counted), and past timing.absent_timeout_s the run fails naming /leader.
#[test]
fn a_silent_leader_is_waited_for_then_named() {
    let sc = paper(&["timing.absent_timeout_s=2"]);
    let mut m = machine(&sc, 1, None);
    m.handle(0, meas(&sc, 2, 0, &[0.6, -0.9]));
    assert_eq!(kinds(&drain(&mut m, 0)), ["state"]);
    let d = 500_000_000;
    for i in 1..=3 {
        let now = m.poll_timeout().unwrap();
        assert_eq!(now, i * d);
        m.handle_timeout(now);
        assert!(drain(&mut m, now).is_empty(), "deadline {i}: still waiting");
        assert_eq!(m.deadline_misses(), i);
    }
    let now = m.poll_timeout().unwrap();
    m.handle_timeout(now);
    let a = drain(&mut m, now);
    let [FollowerAction::Failed(e)] = a.as_slice() else {
        panic!("{a:?}")
    };
    assert_eq!(
        e.to_string(),
        "no state from /leader for step 0 within timing.absent_timeout_s = 2 s (timing.on_absent = \"wait\"): giving up"
    );
}

/// A resumed follower says its checkpointed step again, then waits for the next one; a
/// repeated measurement of that step makes it repeat state and control, at most every 100 ms.
#[test]
fn a_resumed_follower_repeats_its_step_and_answers_the_next() {
    let sc = paper(&[]);
    let mut m = machine(&sc, 1, None);
    m.handle(0, meas(&sc, 2, 0, &[0.6, -0.9]));
    m.handle(0, leader(&sc, 0));
    let a = drain(&mut m, 0);
    let cp = a
        .iter()
        .find_map(|a| match a {
            FollowerAction::Checkpoint(c) => Some((**c).clone()),
            _ => None,
        })
        .unwrap();
    let mut r = machine(&sc, 1, Some(cp.clone()));
    let a = drain(&mut r, 5);
    assert_eq!(kinds(&a), ["state", "control", "cs"]);
    assert_eq!(control(&a), Some(&cp.control));
    r.handle(10, meas(&sc, 2, 0, &[0.6, -0.9]));
    assert_eq!(
        kinds(&drain(&mut r, 10)),
        ["state", "control"],
        "the plant says step 0 again"
    );
    r.handle(20, meas(&sc, 2, 0, &[0.6, -0.9]));
    assert!(drain(&mut r, 20).is_empty(), "not again within 100 ms");
    assert_eq!(r.rejections().total(), 2, "the repeats are duplicates");
    r.handle(30, meas(&sc, 2, 1, &[0.6, -0.9]));
    r.handle(30, leader(&sc, 1));
    let a = drain(&mut r, 30);
    assert_eq!(kinds(&a), ["state", "checkpoint", "control", "cs", "step"]);
    assert_eq!(control(&a).unwrap().step, 1);
    let bad = FollowerCheckpoint { held: vec![], ..cp };
    let e = FollowerMachine::new(
        &sc,
        FollowerSetup {
            j: 1,
            keep_subscriptions: false,
            resume: Some(bad),
            replay: Vec::new(),
        },
    )
    .err()
    .unwrap();
    assert_eq!(e.to_string(), "checkpoint: held: expected 1 in-links of follower 2");
}

/// A resumed follower says the controller states of its journal again, oldest first, before its
/// checkpointed step: its killed writer took with it what the recorder had not acknowledged.
/// Entries of the checkpointed step or later (a journal written ahead of a torn checkpoint)
/// are not said.
#[test]
fn a_resumed_follower_says_its_journal_again_before_its_step() {
    let sc = paper(&[]);
    let mut m = machine(&sc, 1, None);
    let mut journal = Vec::new();
    let mut cp = None;
    for k in 0..4 {
        m.handle(k * 10, meas(&sc, 2, k, &[0.6, -0.9]));
        m.handle(k * 10, leader(&sc, k));
        for a in drain(&mut m, k * 10) {
            if let FollowerAction::Checkpoint(c) = a {
                journal.push(c.controller_state.clone());
                cp = Some(*c);
            }
        }
    }
    assert_eq!(journal.len(), 4, "a checkpoint per step");
    let cp = cp.unwrap();
    assert_eq!(cp.step, 3);
    let setup = FollowerSetup {
        j: 1,
        keep_subscriptions: false,
        resume: Some(cp.clone()),
        replay: journal.clone(),
    };
    let mut r = FollowerMachine::new(&sc, setup).unwrap();
    assert_eq!(r.replay_len(), 3);
    let a = drain(&mut r, 100);
    assert_eq!(kinds(&a), ["cs", "cs", "cs", "state", "control", "cs"]);
    let said: Vec<&ControllerState> = a
        .iter()
        .filter_map(|a| match a {
            FollowerAction::PublishControllerState(cs) => Some(cs),
            _ => None,
        })
        .collect();
    assert_eq!(said[..3], journal.iter().take(3).collect::<Vec<_>>()[..]);
    assert_eq!(said[3], &cp.controller_state);
    assert_eq!(r.replay_len(), 0, "said once");
}

/// Under hold, a follower a few steps behind the plant catches up; far behind, it reads its
/// backlog for RESYNC and then starts afresh at the newest step.
#[test]
fn behind_it_catches_up_or_starts_afresh() {
    let sc = paper(&["timing.on_absent=hold"]);
    let mut m = machine(&sc, 1, None);
    m.handle(0, meas(&sc, 2, 0, &[0.6, -0.9]));
    m.handle(0, leader(&sc, 0));
    drain(&mut m, 0);
    m.handle(1, meas(&sc, 2, 5, &[0.6, -0.9]));
    m.handle(1, leader(&sc, 5));
    let a = drain(&mut m, 1);
    assert_eq!(control(&a).unwrap().step, 5, "catches up over steps 1-4");
    m.handle(2, meas(&sc, 2, 5 + MAX_CATCH_UP + 2, &[0.6, -0.9]));
    assert!(drain(&mut m, 2).is_empty(), "far behind: reads its backlog first");
    assert_eq!(m.poll_timeout(), Some(2 + RESYNC));
    let k = 5 + MAX_CATCH_UP + 3;
    m.handle(3, meas(&sc, 2, k, &[0.6, -0.9]));
    m.handle(3, leader(&sc, k));
    m.handle_timeout(2 + RESYNC);
    let a = drain(&mut m, 2 + RESYNC);
    assert_eq!(control(&a).unwrap().step, k, "answers the newest step of its backlog");
}

/// Far behind when the plant's last measurement is the newest (the run has ended without it):
/// it answers that one instead of waiting for a step beyond the run (`mas dst` seed 989 under
/// hold: "no measurement from /plant for 40 s while waiting for step 101").
#[test]
fn far_behind_at_the_last_step_it_answers_the_last_step() {
    let sc = paper(&["timing.on_absent=hold", "timing.t_end=0.1"]);
    let mut m = machine(&sc, 1, None);
    m.handle(0, meas(&sc, 2, 0, &[0.6, -0.9]));
    m.handle(0, leader(&sc, 0));
    drain(&mut m, 0);
    m.handle(1, meas(&sc, 2, 100, &[0.6, -0.9]));
    m.handle(1, leader(&sc, 100));
    assert!(drain(&mut m, 1).is_empty(), "reads its backlog first");
    m.handle_timeout(1 + RESYNC);
    let a = drain(&mut m, 1 + RESYNC);
    assert_eq!(kinds(&a), ["state", "checkpoint", "control", "cs", "step"]);
    assert_eq!(control(&a).unwrap().step, 100);
    m.handle(2 + RESYNC, clock(&sc, 101));
    assert_eq!(kinds(&drain(&mut m, 2 + RESYNC)), ["finished"]);
}
