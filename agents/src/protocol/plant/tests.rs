use super::*;

pub(super) fn paper(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::load(None, &sets).unwrap()
}

pub(super) fn drain(m: &mut PlantMachine, now: Nanos) -> Vec<PlantAction> {
    std::iter::from_fn(|| m.poll_action(now)).collect()
}

pub(super) fn kinds(a: &[PlantAction]) -> Vec<&'static str> {
    a.iter()
        .map(|a| match a {
            PlantAction::Checkpoint(_) => "checkpoint",
            PlantAction::PublishMeasurement(_) => "meas",
            PlantAction::PublishClock(_) => "clock",
            PlantAction::AwaitAcknowledgement => "ack?",
            PlantAction::Progress(_) => "progress",
            PlantAction::Step { .. } => "step",
            PlantAction::Finished(_) => "finished",
            PlantAction::Failed(_) => "failed",
        })
        .collect()
}

/// A lockstep plant whose last step is complete: the end /clock (t_end + dt) goes out
/// [`CLOSE_TIMES`] times in all, [`CLOSE_EVERY`] apart, then the report. Its actions after the
/// first end clock.
pub(super) fn close(m: &mut PlantMachine, sc: &Scenario) -> Vec<PlantAction> {
    let end = end_clock(&sc.timing);
    assert_eq!(sc.timing.step_at(end.clock.to_secs_f64()), sc.timing.steps() + 1);
    let mut a = Vec::new();
    let mut at = Vec::new();
    while let Some(t) = m.poll_timeout() {
        m.handle_timeout(t);
        at.push(t);
        a.extend(drain(m, t));
    }
    assert_eq!(at.len() as u32, CLOSE_TIMES - 1, "{a:?}");
    assert!(at.windows(2).all(|w| w[1] - w[0] == CLOSE_EVERY), "{at:?}");
    let clocks = a.iter().filter(|x| **x == PlantAction::PublishClock(end)).count();
    assert_eq!(
        (clocks, a.len()),
        (CLOSE_TIMES as usize - 1, CLOSE_TIMES as usize),
        "{a:?}"
    );
    a
}

pub(super) fn u(j: usize, k: u64, u: f64) -> PlantEvent {
    PlantEvent::Control {
        j,
        msg: Control {
            stamp: Time::ZERO,
            step: k,
            agent: j as u32 + 1,
            u,
        },
    }
}

pub(super) fn meas_steps(a: &[PlantAction]) -> Vec<(u32, u64)> {
    a.iter()
        .filter_map(|a| match a {
            PlantAction::PublishMeasurement(m) => Some((m.agent, m.step)),
            _ => None,
        })
        .collect()
}

/// Step 0 goes out with /clock and waits for its acknowledgement; once every control is in,
/// the model steps and step 1 goes out (no clock between clock periods).
#[test]
fn a_step_publishes_waits_for_every_control_and_integrates() {
    let sc = paper(&[]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    let a = drain(&mut m, 0);
    assert_eq!(
        kinds(&a),
        [
            "checkpoint",
            "meas",
            "meas",
            "meas",
            "meas",
            "clock",
            "progress",
            "ack?"
        ]
    );
    assert_eq!(meas_steps(&a), [(1, 0), (2, 0), (3, 0), (4, 0)]);
    assert_eq!(m.poll_timeout(), None, "the deadline starts after the acknowledgement");
    m.handle(1, PlantEvent::Acknowledged);
    for j in 0..3 {
        m.handle(2, u(j, 0, 1.0));
    }
    assert!(drain(&mut m, 2).is_empty(), "follower 4's control is missing");
    m.handle(3, u(3, 0, 1.0));
    let a = drain(&mut m, 3);
    assert_eq!(kinds(&a), ["step", "checkpoint", "meas", "meas", "meas", "meas"]);
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    sc.plant.rk4_step_all(0.0, sc.dt, &mut x, &[1.0; 4]);
    let PlantAction::PublishMeasurement(m4) = &a[5] else {
        panic!()
    };
    assert_eq!(m4.x, x[6..8], "follower 4 at step 1: one RK4 step with u = 1");
}

/// Under wait a missing control makes the plant say its step again at every deadline (with
/// /clock), and past timing.absent_timeout_s the run fails naming the follower.
#[test]
fn a_missing_control_is_waited_for_with_repeats_then_named() {
    let sc = paper(&["timing.absent_timeout_s=1"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    drain(&mut m, 0);
    m.handle(0, PlantEvent::Acknowledged);
    for j in [0, 1, 3] {
        m.handle(0, u(j, 0, 0.5));
    }
    assert!(drain(&mut m, 0).is_empty());
    let d = m.poll_timeout().unwrap();
    assert_eq!(d, 500_000_000);
    m.handle_timeout(d);
    let a = drain(&mut m, d);
    assert_eq!(
        kinds(&a),
        ["meas", "meas", "meas", "meas", "clock"],
        "step 0 said again"
    );
    let t = m.poll_timeout().unwrap();
    m.handle_timeout(t);
    let a = drain(&mut m, t);
    let Some(PlantAction::Failed(e)) = a.last() else {
        panic!("{a:?}")
    };
    assert_eq!(
        e.to_string(),
        "no control from /follower_3 for step 0 within timing.absent_timeout_s = 1 s (timing.on_absent = \"wait\"): giving up"
    );
}

/// Under zero an absent follower's actuator is released; under hold its last u is kept. After
/// `absent_after` missed deadlines nobody is waited for: the run goes on to its end at once.
#[test]
fn hold_and_zero_fall_back_as_their_names_say() {
    for (policy, want) in [("hold", 2.0), ("zero", 0.0)] {
        let sc = paper(&[&format!("timing.on_absent={policy}"), "timing.t_end=0.01"]);
        let mut m = PlantMachine::new(&sc, None).unwrap();
        drain(&mut m, 0);
        m.handle(0, PlantEvent::Acknowledged);
        for j in 0..4 {
            m.handle(0, u(j, 0, 2.0));
        }
        drain(&mut m, 0);
        let mut a = Vec::new();
        for _ in 0..3 {
            let t = m.poll_timeout().unwrap();
            m.handle_timeout(t);
            a = drain(&mut m, t);
        }
        assert_eq!(kinds(&a).last(), Some(&"clock"), "{policy}: the end of the run said");
        a.extend(close(&mut m, &sc));
        assert_eq!(m.u, vec![want; 4], "{policy}: absent after 3 misses");
        let Some(PlantAction::Finished(r)) = a.last() else {
            panic!()
        };
        assert_eq!(r.outages.len(), 4);
        assert_eq!(r.outages[0].step, 3, "went absent at its third miss");
        assert_eq!(r.deadline_misses, vec![10; 4], "steps 1..=10 missed");
    }
}

/// A paper-example plant checkpoint at step 1234 (the resume tests).
fn checkpoint_1234() -> PlantCheckpoint {
    PlantCheckpoint {
        step: 1234,
        x: vec![0.1; 8],
        held: vec![0.5; 4],
        disturbance: vec![0.25, 0.25],
        deadline_misses: vec![0; 4],
    }
}

/// A resumed plant starts at its checkpoint's step; a checkpoint that does not fit is named.
#[test]
fn a_resumed_plant_starts_at_its_checkpoint() {
    let sc = paper(&[]);
    let cp = checkpoint_1234();
    let mut m = PlantMachine::new(&sc, Some(cp.clone())).unwrap();
    let a = drain(&mut m, 0);
    assert_eq!(meas_steps(&a), [(1, 1234), (2, 1234), (3, 1234), (4, 1234)]);
    assert!(
        kinds(&a).contains(&"clock"),
        "the first step of an incarnation says the clock"
    );
    let e = PlantMachine::new(&sc, Some(PlantCheckpoint { x: vec![0.0; 3], ..cp }))
        .err()
        .unwrap();
    assert_eq!(e.to_string(), "checkpoint: x: expected 8 finite values");
}

/// A resumed plant says the measurements of its journal's steps before its checkpoint's again,
/// oldest first and from each step's x, before its own step (a later or malformed entry is
/// not said).
#[test]
fn a_resumed_plant_says_its_journal_again_before_its_step() {
    let sc = paper(&[]);
    let cp = checkpoint_1234();
    let x = |k: u64| (0..8).map(|i| k as f64 + i as f64 / 8.0).collect::<Vec<f64>>();
    let mut m = PlantMachine::new(&sc, Some(cp)).unwrap();
    m.set_replay(vec![
        (1232, x(1232)),
        (1233, x(1233)),
        (1234, x(1234)),
        (1200, vec![1.0; 3]),
    ]);
    let a = drain(&mut m, 0);
    let k = kinds(&a);
    assert_eq!(
        k[..9],
        ["meas"; 8].iter().chain(&["checkpoint"]).copied().collect::<Vec<_>>()[..]
    );
    let steps = meas_steps(&a);
    assert_eq!(
        steps[..8],
        [
            (1, 1232),
            (2, 1232),
            (3, 1232),
            (4, 1232),
            (1, 1233),
            (2, 1233),
            (3, 1233),
            (4, 1233)
        ]
    );
    assert_eq!(steps[8..], [(1, 1234), (2, 1234), (3, 1234), (4, 1234)]);
    let PlantAction::PublishMeasurement(third) = &a[2] else {
        panic!("{a:?}")
    };
    assert_eq!(third.x, x(1232)[4..6], "follower 3's states of step 1232");
}

/// The last step complete, the plant checkpoints the run as complete (step last + 1) before it
/// says the end; restarted from there it says the end again instead of waiting for controls of
/// the last step from followers that heard the end and went (`mas dst`, a kill at every action
/// of the last steps).
#[test]
fn a_complete_run_is_checkpointed_before_its_end_and_resumes_to_its_end() {
    let sc = paper(&["timing.t_end=0.002"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    drain(&mut m, 0);
    m.handle(0, PlantEvent::Acknowledged);
    let mut a = Vec::new();
    for k in 0..=2 {
        for j in 0..4 {
            m.handle(k, u(j, k, 1.0));
        }
        a = drain(&mut m, k);
    }
    let cps: Vec<u64> = a
        .iter()
        .filter_map(|x| match x {
            PlantAction::Checkpoint(c) => Some(c.step),
            _ => None,
        })
        .collect();
    assert_eq!(cps, [3], "{:?}", kinds(&a));
    assert_eq!(a.last(), Some(&PlantAction::PublishClock(end_clock(&sc.timing))));
    let Some(PlantAction::Checkpoint(cp)) = a.iter().find(|x| matches!(x, PlantAction::Checkpoint(_))) else {
        unreachable!()
    };
    let mut again = PlantMachine::new(&sc, Some((**cp).clone())).unwrap();
    let b = drain(&mut again, 10);
    assert_eq!(
        b,
        vec![PlantAction::PublishClock(end_clock(&sc.timing))],
        "the end, no measurement"
    );
    let rest = close(&mut again, &sc);
    let Some(PlantAction::Finished(r)) = rest.last() else {
        panic!("{rest:?}")
    };
    assert!(r.resumed && r.first == 3, "{r:?}");
}
