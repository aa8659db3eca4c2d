//! The real-time policy of the plant machine, driven directly.

use super::tests::{drain, kinds, meas_steps, paper, u};
use super::*;
use crate::record::Quantity;
use crate::sim::{run, RunOptions};

const MS: Nanos = 1_000_000;

fn rt(sets: &[&str]) -> Scenario {
    let mut all = vec!["timing.mode=\"realtime\""];
    all.extend_from_slice(sets);
    paper(&all)
}

/// Answers step 0 from every follower at `now`; the clock starts there.
fn all_answer_step_0(m: &mut PlantMachine, now: Nanos) {
    for j in 0..4 {
        m.handle(now, u(j, 0, 0.0));
    }
    assert!(drain(m, now).is_empty());
}

fn finished(a: &[PlantAction]) -> &PlantReport {
    match a.last() {
        Some(PlantAction::Finished(r)) => r,
        other => panic!("not finished: {other:?}"),
    }
}

/// Step 0 goes out with /clock, then again every 20 ms to the followers that have not answered
/// it (measurements only); past timing.absent_timeout_s the run fails naming them.
#[test]
fn step_0_is_said_again_to_the_silent_then_they_are_named() {
    let sc = rt(&["timing.absent_timeout_s=1"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    let a = drain(&mut m, 0);
    assert_eq!(
        kinds(&a),
        ["meas", "meas", "meas", "meas", "clock"],
        "no checkpoint, no ack wait"
    );
    assert_eq!(m.poll_timeout(), Some(20 * MS));
    m.handle(5 * MS, u(0, 0, 1.0));
    m.handle(6 * MS, u(2, 0, 1.0));
    assert!(drain(&mut m, 6 * MS).is_empty());
    let mut again = 0;
    loop {
        let t = m.poll_timeout().unwrap();
        assert_eq!(t, (again + 1) * 20 * MS);
        m.handle_timeout(t);
        let a = drain(&mut m, t);
        if let Some(PlantAction::Failed(e)) = a.last() {
            assert_eq!(t, 1020 * MS, "the first repeat past 1 s");
            assert_eq!(
                e.to_string(),
                "real time: no control of step 0 from follower 2, follower 4 within timing.absent_timeout_s = 1 s"
            );
            assert!(matches!(
                mas_node::RunError::from(e.clone()),
                mas_node::RunError::PeerAbsent(_)
            ));
            break;
        }
        assert_eq!(
            meas_steps(&a),
            [(2, 0), (4, 0)],
            "repeat {again}: only the silent, no clock"
        );
        again += 1;
    }
    assert_eq!(again, 50, "20 ms .. 1000 ms");
    assert_eq!(m.poll_timeout(), None);
}

/// Once every follower has answered step 0, ticks come every dt from that moment; ticks
/// missed fire back to back (one per timeout), each with its lateness.
#[test]
fn ticks_come_every_dt_and_missed_ones_burst() {
    let sc = rt(&["timing.t_end=0.01"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    drain(&mut m, 0);
    m.handle(2 * MS, u(0, 0, 0.0));
    assert!(drain(&mut m, 2 * MS).is_empty());
    assert_eq!(m.poll_timeout(), Some(20 * MS), "follower 2..4 still silent");
    all_answer_step_0(&mut m, 7 * MS);
    assert_eq!(m.poll_timeout(), Some(8 * MS), "one dt after the last answer");
    m.handle_timeout(8 * MS);
    let a = drain(&mut m, 8 * MS);
    assert_eq!(kinds(&a), ["meas", "meas", "meas", "meas", "clock"]);
    assert_eq!(meas_steps(&a)[0], (1, 1));
    // late: 11.5 ms; ticks of 9, 10 and 11 ms are due
    let now = 11_500_000;
    let mut steps = Vec::new();
    while m.poll_timeout().is_some_and(|t| t <= now) {
        m.handle_timeout(now);
        steps.push(meas_steps(&drain(&mut m, now))[0].1);
    }
    assert_eq!(steps, [2, 3, 4]);
    assert_eq!(m.poll_timeout(), Some(12 * MS), "the schedule is kept");
    let mut last = Vec::new();
    while let Some(t) = m.poll_timeout() {
        m.handle_timeout(t);
        last = drain(&mut m, t);
    }
    let r = finished(&last).realtime.clone().unwrap();
    assert_eq!(r.started, 7 * MS);
    let ms = |v: f64| (v * 1e6) as Nanos;
    assert_eq!(
        r.tick_lateness,
        [0, ms(2.5), ms(1.5), ms(0.5), 0, 0, 0, 0, 0, 0],
        "ten ticks for steps 1..=10"
    );
}

/// The newest control wins; a stale or repeated one is rejected. Each accepted one counts its
/// latency from the publication of the step it answers.
#[test]
fn the_newest_control_wins_and_a_stale_one_is_rejected() {
    let sc = rt(&["timing.t_end=0.003"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    drain(&mut m, 0);
    all_answer_step_0(&mut m, 4 * MS);
    for t in [5 * MS, 6 * MS] {
        m.handle_timeout(t);
        drain(&mut m, t);
    }
    m.handle(6_200_000, u(1, 2, 1.5));
    m.handle(6_300_000, u(1, 1, 9.0));
    m.handle(6_400_000, u(1, 2, 8.0));
    assert_eq!(m.rejections().total(), 2, "step 1 after 2, step 2 twice");
    assert_eq!(m.controls.held[1], 1.5);
    m.handle_timeout(7 * MS);
    let a = drain(&mut m, 7 * MS);
    let r = finished(&a).realtime.clone().unwrap();
    assert_eq!(
        r.meas_to_control,
        [4 * MS, 4 * MS, 4 * MS, 4 * MS, 200_000],
        "step 0 published at 0, answered at 4 ms; step 2 at 6 ms, answered 0.2 ms later"
    );
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    for k in 0..3 {
        let held = if k == 2 { [0.0, 1.5, 0.0, 0.0] } else { [0.0; 4] };
        sc.plant.rk4_step_all(sc.timing.t(k), sc.dt, &mut x, &held);
    }
    assert_eq!(m.x, x, "u_2 = 1.5 held over the last interval only");
}

/// Every follower answering each measurement at once with `mas simulate`'s u: the real-time
/// plant's trajectory is the simulator's, to the bit; the last step ends the run with /clock.
#[test]
fn with_instant_answers_the_trajectory_equals_simulate() {
    let sc = rt(&["timing.t_end=0.05"]);
    let reference = run(&sc, &RunOptions::default());
    let lay = &reference.layout;
    let mut m = PlantMachine::new(&sc, None).unwrap();
    let (mut now, mut a) = (0, drain(&mut m, 0));
    let mut seen = 0;
    loop {
        for (agent, k) in meas_steps(&a) {
            let (j, row) = (agent as usize - 1, reference.row(k as usize));
            let x = a.iter().find_map(|a| match a {
                PlantAction::PublishMeasurement(s) if s.agent == agent => Some(s.x.clone()),
                _ => None,
            });
            let want = &row[lay.cells(Quantity::X, j)];
            let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x.unwrap()), bits(want), "x_{agent} at step {k}");
            m.handle(now, u(j, k, row[lay.cells(Quantity::U, j)][0]));
            seen += 1;
        }
        if kinds(&a).last() == Some(&"finished") {
            assert_eq!(
                kinds(&a),
                ["meas", "meas", "meas", "meas", "clock", "progress", "finished"]
            );
            break;
        }
        assert!(drain(&mut m, now).is_empty());
        now = m.poll_timeout().unwrap();
        m.handle_timeout(now);
        a = drain(&mut m, now);
    }
    assert_eq!(seen, 4 * 51);
    assert_eq!(m.poll_timeout(), None);
}

/// A disturbance set between ticks applies from the next tick on (not to a step already out).
#[test]
fn a_disturbance_change_applies_at_the_next_tick() {
    let sc = rt(&["timing.t_end=0.01"]);
    let mut m = PlantMachine::new(&sc, None).unwrap();
    drain(&mut m, 0);
    all_answer_step_0(&mut m, 0);
    m.handle_timeout(MS);
    drain(&mut m, MS);
    let before = m.model.clone();
    let mut after = m.model.clone();
    let d = vec![3.0, -2.0];
    after.set_disturbance_amplitudes(&d);
    m.handle(1_500_000, PlantEvent::Disturbance(d));
    assert_eq!(
        m.model.disturbance_amplitudes(),
        before.disturbance_amplitudes(),
        "not yet"
    );
    let (mut x1, mut x2) = (m.x.clone(), m.x.clone());
    m.handle_timeout(2 * MS);
    drain(&mut m, 2 * MS);
    after.rk4_step_all(sc.timing.t(1), sc.dt, &mut x1, &[0.0; 4]);
    before.rk4_step_all(sc.timing.t(1), sc.dt, &mut x2, &[0.0; 4]);
    assert_eq!(m.x, x1, "step 1 -> 2 under the new amplitudes");
    assert_ne!(x1, x2, "and they matter");
}

/// Real time never checkpoints, so it never resumes.
#[test]
fn real_time_refuses_a_checkpoint() {
    let sc = rt(&[]);
    let cp = PlantCheckpoint {
        step: 1,
        x: vec![0.0; 8],
        held: vec![0.0; 4],
        disturbance: vec![0.0; 2],
        deadline_misses: vec![0; 4],
    };
    let e = PlantMachine::new(&sc, Some(cp)).err().unwrap();
    assert_eq!(e.to_string(), "checkpoint: real time never resumes");
}
