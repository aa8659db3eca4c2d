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
        assert_eq!(kinds(&a).last(), Some(&"finished"), "{policy}");
        assert_eq!(m.u, vec![want; 4], "{policy}: absent after 3 misses");
        let Some(PlantAction::Finished(r)) = a.last() else {
            panic!()
        };
        assert_eq!(r.outages.len(), 4);
        assert_eq!(r.outages[0].step, 3, "went absent at its third miss");
        assert_eq!(r.deadline_misses, vec![10; 4], "steps 1..=10 missed");
    }
}

/// A resumed plant starts at its checkpoint's step; a checkpoint that does not fit is named.
#[test]
fn a_resumed_plant_starts_at_its_checkpoint() {
    let sc = paper(&[]);
    let cp = PlantCheckpoint {
        step: 1234,
        x: vec![0.1; 8],
        held: vec![0.5; 4],
        disturbance: vec![0.25, 0.25],
        deadline_misses: vec![0; 4],
    };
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
