//! The real-time policy of [`FollowerMachine`], driven directly.

use super::tests::{control, drain, kinds, leader, machine, meas, paper, st};
use super::*;
use crate::control::faults::LinkPolicy;
use crate::control::links::Arrival;
use crate::sim::{run, RunOptions};
use mas_msgs::ControllerState;

const RT: &str = "timing.mode=\"realtime\"";

fn css(a: &[FollowerAction]) -> Vec<&ControllerState> {
    a.iter()
        .filter_map(|a| match a {
            FollowerAction::PublishControllerState(cs) => Some(cs),
            _ => None,
        })
        .collect()
}

fn x_of(k: u64) -> Vec<f64> {
    vec![0.6 + 0.01 * k as f64, -0.9 + 0.02 * k as f64]
}

fn leader_x(sc: &Scenario, k: u64) -> Vec<f64> {
    let mut y = vec![0.0; sc.n];
    sc.leader.state(sc.timing.t(k), &mut y);
    y
}

/// Measurements and in-link states delivered at once: every follower answers every step
/// with `mas simulate`'s u, to the bit (as lockstep does).
#[test]
fn delivered_at_once_it_answers_as_the_simulator_does() {
    let sc = paper(&[RT, "timing.t_end=0.05"]);
    let reference = run(&sc, &RunOptions::default());
    let lay = &reference.layout;
    for j in 0..sc.followers() {
        let mut m = machine(&sc, j, None);
        let sources = m.sources();
        for k in 0..=sc.steps {
            let row = reference.row(k as usize);
            let x = |a: usize| row[lay.cells(crate::record::Quantity::X, a)].to_vec();
            let now = k * 1_000_000;
            for &a in &sources {
                let ev = match a {
                    0 => leader(&sc, k),
                    a => FollowerEvent::State {
                        from: a,
                        msg: st(&sc, a, k, &x(a as usize - 1)),
                    },
                };
                m.handle(now, ev);
            }
            m.handle(now, meas(&sc, j as u32 + 1, k, &x(j)));
            let a = drain(&mut m, now);
            let want: &[&str] = if k == sc.steps {
                &["control", "cs", "state", "step", "finished"]
            } else {
                &["control", "cs", "state", "step"]
            };
            assert_eq!(kinds(&a), want, "follower {} step {k}", j + 1);
            let u = control(&a).unwrap().u;
            let u_ref = row[lay.cells(crate::record::Quantity::U, j)][0];
            assert_eq!(
                u.to_bits(),
                u_ref.to_bits(),
                "follower {} step {k}: {u} != {u_ref}",
                j + 1
            );
        }
        assert_eq!(m.deadline_misses(), 0);
        assert_eq!(m.poll_timeout(), None, "done: no timer");
    }
}

/// Follower 2's controller run by hand, one dt per step: each step on its x, after resolving
/// the leader's link on y(s) when `Some(s)` (else on the in-links last resolved). Its u at each.
fn by_hand(sc: &Scenario, steps: &[(Vec<f64>, Option<u64>)]) -> Vec<u64> {
    let mut c = FollowerController::new(sc.controller_config(1));
    let mut l = InLinks::new(c.neighbours(), true, sc.n);
    let mut u = Vec::new();
    for (i, (x, y)) in steps.iter().enumerate() {
        if i > 0 {
            c.advance(sc.dt);
        }
        if let Some(s) = *y {
            let ys = leader_x(sc, s);
            l.resolve(LinkPolicy::Hold, |_, _| Arrival::Delivered(s, &ys));
        }
        u.push(c.step(&l.inputs(x)).u.to_bits());
    }
    u
}

fn answered_0(sc: &Scenario) -> FollowerMachine {
    let mut m = machine(sc, 1, None);
    m.handle(0, leader(sc, 0));
    m.handle(0, meas(sc, 2, 0, &x_of(0)));
    assert_eq!(kinds(&drain(&mut m, 0)), ["control", "cs", "state", "step"]);
    m
}

/// Three measurements in one wake-up: only the newest is answered; the two it overtook run
/// on their own measurements (a lost one on the last answered x), counted as misses, their
/// controller states after the control and state that count.
#[test]
fn a_batch_answers_the_newest_and_runs_the_overtaken_steps() {
    let sc = paper(&[RT]);
    let mut m = answered_0(&sc);
    for k in 1..=3 {
        m.handle(10, meas(&sc, 2, k, &x_of(k)));
    }
    m.handle(10, leader(&sc, 3));
    let a = drain(&mut m, 10);
    assert_eq!(kinds(&a), ["control", "cs", "state", "cs", "cs", "step"]);
    let mut seq = vec![(x_of(0), Some(0)), (x_of(1), None), (x_of(2), None), (x_of(3), Some(3))];
    let u = by_hand(&sc, &seq);
    let got = |a: &[FollowerAction]| -> Vec<(u64, u64, u64)> {
        css(a)
            .iter()
            .map(|c| (c.step, c.u, c.deadline_misses))
            .map(|(k, u, d)| (k, u.to_bits(), d))
            .collect()
    };
    assert_eq!(got(&a), [(3, u[3], 2), (1, u[1], 1), (2, u[2], 2)]);
    assert_eq!(control(&a).unwrap().u.to_bits(), u[3]);
    assert_eq!(
        css(&a)[1].active_links,
        [0],
        "the overtaken steps ran on step 0's in-links"
    );
    let FollowerAction::PublishState(s) = &a[2] else {
        panic!("{a:?}")
    };
    assert_eq!((s.step, s.x.clone()), (3, x_of(3)));
    // measurement 5 lost, 6 and 4 in: step 5 runs on the last answered x (step 3's)
    m.handle(20, meas(&sc, 2, 6, &x_of(6)));
    m.handle(20, meas(&sc, 2, 4, &x_of(4)));
    let a = drain(&mut m, 20);
    assert_eq!(kinds(&a), ["control", "cs", "state", "cs", "cs", "step"]);
    seq.extend([(x_of(4), None), (x_of(3), None), (x_of(6), Some(3))]);
    let u = by_hand(&sc, &seq);
    assert_eq!(got(&a), [(6, u[6], 4), (4, u[4], 3), (5, u[5], 4)]);
    assert_eq!(m.deadline_misses(), 4);
    // measurement 1 lost: step 1 on x(0)
    let mut lost = answered_0(&sc);
    lost.handle(10, meas(&sc, 2, 2, &x_of(2)));
    let a = drain(&mut lost, 10);
    let u = by_hand(&sc, &[(x_of(0), Some(0)), (x_of(0), None), (x_of(2), Some(0))]);
    assert_eq!(got(&a), [(2, u[2], 1), (1, u[1], 1)]);
}

/// The plant says the answered step again: the same state and control go out again (not
/// recomputed), at most every 100 ms, and nothing is rejected.
#[test]
fn a_repeat_of_the_answered_step_republishes_its_messages() {
    let sc = paper(&[RT]);
    let mut m = machine(&sc, 1, None);
    m.handle(0, leader(&sc, 0));
    m.handle(0, meas(&sc, 2, 0, &x_of(0)));
    let first = drain(&mut m, 0);
    let (c, s) = (control(&first).unwrap().clone(), first[2].clone());
    m.handle(5, meas(&sc, 2, 0, &x_of(0)));
    let a = drain(&mut m, 5);
    assert_eq!(a, [s.clone(), FollowerAction::PublishControl(c.clone())]);
    m.handle(6, meas(&sc, 2, 0, &x_of(0)));
    assert!(drain(&mut m, 6).is_empty(), "not again within 100 ms");
    let later = 5 + REPEAT_EVERY;
    m.handle(later, meas(&sc, 2, 0, &x_of(0)));
    assert_eq!(drain(&mut m, later), [s, FollowerAction::PublishControl(c)]);
    assert_eq!(m.rejections().total(), 0);
    assert_eq!(m.deadline_misses(), 0);
}

/// Gains set while step 0 is answered apply from the next measurement, not before.
#[test]
fn a_parameter_change_applies_at_the_next_measurement() {
    let sc = paper(&[RT]);
    let law = sc.law_with(1.0, sc.law.nu, sc.law.omega, sc.law.varpi);
    assert_ne!(law, sc.law);
    let mut m = answered_0(&sc);
    let mut same = answered_0(&sc);
    m.handle(
        1,
        FollowerEvent::Params {
            law,
            links: Links::default(),
        },
    );
    assert!(drain(&mut m, 1).is_empty(), "nothing until a measurement");
    for f in [&mut m, &mut same] {
        f.handle(2, leader(&sc, 1));
        f.handle(2, meas(&sc, 2, 1, &x_of(1)));
    }
    let u = control(&drain(&mut m, 2)).unwrap().u;
    let u_same = control(&drain(&mut same, 2)).unwrap().u;
    // by hand: the new law from step 1 on
    let mut c = FollowerController::new(sc.controller_config(1));
    let mut l = InLinks::new(c.neighbours(), true, sc.n);
    let y0 = leader_x(&sc, 0);
    l.resolve(LinkPolicy::Hold, |_, _| Arrival::Delivered(0, &y0));
    c.step(&l.inputs(&x_of(0)));
    c.advance(sc.dt);
    c.config.law = law;
    let y1 = leader_x(&sc, 1);
    l.resolve(LinkPolicy::Hold, |_, _| Arrival::Delivered(1, &y1));
    let want = c.step(&l.inputs(&x_of(1))).u;
    assert_eq!(u.to_bits(), want.to_bits());
    assert_ne!(u.to_bits(), u_same.to_bits(), "the gains changed u");
}

/// No timer before the first answer; after it, max(200 dt, 2 s) without a measurement ends
/// the run, and each measurement puts that off.
#[test]
fn the_idle_time_out_ends_the_run_after_the_first_measurement_only() {
    let sc = paper(&[RT]);
    let mut m = machine(&sc, 1, None);
    assert_eq!(m.poll_timeout(), None, "waits for the plant as long as it takes");
    m.handle(0, leader(&sc, 0));
    assert_eq!(m.poll_timeout(), None);
    m.handle(7, meas(&sc, 2, 0, &x_of(0)));
    drain(&mut m, 7);
    let idle = 2_000_000_000;
    assert_eq!(m.poll_timeout(), Some(7 + idle));
    m.handle(100, meas(&sc, 2, 1, &x_of(1)));
    drain(&mut m, 100);
    assert_eq!(m.poll_timeout(), Some(100 + idle), "a measurement puts it off");
    m.handle_timeout(99 + idle);
    assert!(drain(&mut m, 99 + idle).is_empty(), "not yet");
    m.handle_timeout(100 + idle);
    let a = drain(&mut m, 100 + idle);
    assert_eq!(
        a,
        [FollowerAction::Finished {
            steps: 2,
            deadline_misses: 0
        }]
    );
    assert_eq!(m.poll_timeout(), None);
    m.handle(200 + idle, meas(&sc, 2, 2, &x_of(2)));
    assert!(drain(&mut m, 200 + idle).is_empty(), "over");
}

/// Follower 3 hears only follower 2 (z_{3,1} = y_2 - y_3): the link dropped at run time
/// holds y_2 of the last step it delivered, or leaves the edge out, from the next step on.
#[test]
fn a_dropped_link_falls_back_per_the_policy() {
    let sc = paper(&[RT]);
    for policy in [LinkPolicy::Hold, LinkPolicy::Disconnect] {
        let mut m = machine(&sc, 2, None);
        assert_eq!(m.sources(), [2]);
        let y2 = |k: u64| vec![1.0 + k as f64, 0.5];
        m.handle(
            0,
            FollowerEvent::State {
                from: 2,
                msg: st(&sc, 2, 0, &y2(0)),
            },
        );
        m.handle(0, meas(&sc, 3, 0, &x_of(0)));
        let a = drain(&mut m, 0);
        assert_eq!(css(&a)[0].active_links, [2]);
        let dropped = [2].into_iter().collect();
        m.handle(
            1,
            FollowerEvent::Params {
                law: sc.law,
                links: Links { dropped, policy },
            },
        );
        m.handle(
            2,
            FollowerEvent::State {
                from: 2,
                msg: st(&sc, 2, 1, &y2(1)),
            },
        );
        m.handle(2, meas(&sc, 3, 1, &x_of(1)));
        let a = drain(&mut m, 2);
        let cs = css(&a)[0];
        assert_eq!((cs.step, cs.dropped_links.as_slice()), (1, &[2][..]), "{policy:?}");
        assert!(cs.active_links.is_empty(), "{policy:?}");
        let z = cs.z[0];
        match policy {
            LinkPolicy::Hold => assert_eq!(z.to_bits(), (y2(0)[0] - x_of(1)[0]).to_bits(), "held y_2(0)"),
            LinkPolicy::Disconnect => assert_eq!(z, 0.0, "edge left out"),
        }
    }
}
