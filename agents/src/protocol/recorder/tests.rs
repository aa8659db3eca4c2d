use super::*;
use mas_msgs::Time;

/// The paper's scenario over steps 0..=3, with waits that differ from one another: first
/// 2 + 5 = 7 s, straggle 10 x 1 s = 10 s, idle (`on_absent = "wait"`) 20 + 2 + 10 = 32 s.
fn paper(sets: &[&str]) -> Scenario {
    let mut all: Vec<String> = [
        "timing.t_end=0.003",
        "timing.discovery_timeout_s=2",
        "timing.absent_timeout_s=20",
        "timing.deadline_ms=1000",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    all.extend(sets.iter().map(|s| s.to_string()));
    Scenario::load(None, &all).unwrap()
}

fn machine(sc: &Scenario) -> RecorderMachine {
    RecorderMachine::new(sc, Assembler::new(sc), 0)
}

fn drain(m: &mut RecorderMachine) -> Vec<RecorderAction> {
    std::iter::from_fn(|| m.poll_action()).collect()
}

fn state(step: u64, agent: u32) -> AgentState {
    AgentState {
        stamp: Time::ZERO,
        step,
        agent,
        x: vec![1.0, 2.0],
    }
}

fn leader(k: u64) -> RecorderEvent {
    RecorderEvent::Sample(Sample::Leader(state(k, 0)))
}

fn meas(j: usize, k: u64) -> RecorderEvent {
    RecorderEvent::Sample(Sample::Measurement(j, state(k, j as u32 + 1)))
}

fn ctrl(j: usize, k: u64) -> RecorderEvent {
    RecorderEvent::Sample(Sample::ControllerState(
        j,
        ControllerState {
            stamp: Time::ZERO,
            step: k,
            agent: j as u32 + 1,
            z: vec![0.1, 0.2],
            alpha: vec![0.3],
            zeta: vec![0.4],
            chi_hat: vec![0.5, 0.6],
            u: 0.7,
            active_links: vec![],
            dropped_links: vec![],
            deadline_misses: 0,
        },
    ))
}

/// Every part of step k: the leader, then per follower its measurement and controller state.
fn row(sc: &Scenario, k: u64) -> Vec<RecorderEvent> {
    let mut evs = vec![leader(k)];
    for j in 0..sc.followers() {
        evs.push(meas(j, k));
        evs.push(ctrl(j, k));
    }
    evs
}

/// (part, step) of every bag write.
fn bagged(a: &[RecorderAction]) -> Vec<(Part, u64)> {
    a.iter()
        .filter_map(|a| match a {
            RecorderAction::BagWrite(s) => Some((s.part(), s.step())),
            _ => None,
        })
        .collect()
}

fn advances(a: &[RecorderAction]) -> usize {
    a.iter()
        .filter(|a| matches!(a, RecorderAction::AdvanceCsv { .. }))
        .count()
}

#[test]
fn the_wait_is_first_then_idle_then_straggle() {
    let sc = paper(&[]);
    let w = Waits::new(&sc.timing);
    let want = Waits {
        first: Duration::from_secs(7),
        idle: Duration::from_secs(32),
        straggle: Duration::from_secs(10),
    };
    assert_eq!(w, want);
    let mut m = machine(&sc);
    assert_eq!(m.wait(), want.first, "before any sample");
    assert!(!m.any_arrived());
    m.handle(leader(0));
    assert_eq!(m.wait(), want.idle, "after a sample");
    m.handle(meas(0, 2));
    assert_eq!(
        (m.wait(), m.newest()),
        (want.idle, Some(2)),
        "a measurement before the last step"
    );
    m.handle(leader(3));
    assert_eq!(m.wait(), want.idle, "the leader's last step is not a measurement");
    m.handle(meas(1, 3));
    assert_eq!(
        (m.wait(), m.newest()),
        (want.straggle, Some(3)),
        "a measurement of the last step"
    );
    assert_eq!(bagged(&drain(&mut m)).len(), 4);
    // an undecodable sample counts as arrived; without on_absent = "wait", idle is straggle
    let sc = paper(&["timing.on_absent=hold"]);
    let mut m = machine(&sc);
    m.handle(RecorderEvent::Undecodable {
        part: Part::Leader,
        why: "bad".into(),
    });
    assert_eq!(m.wait(), Duration::from_secs(10));
}

#[test]
fn a_complete_run_closes_as_complete_without_a_time_out() {
    let sc = paper(&[]);
    let mut m = machine(&sc);
    let mut a = Vec::new();
    for k in 0..=3 {
        for ev in row(&sc, k) {
            assert_eq!(m.closed(), None, "closed before step {k} was complete");
            m.handle(ev);
            a.extend(drain(&mut m));
        }
    }
    let bag = bagged(&a);
    assert_eq!(bag.len(), 36, "4 rows x 9 parts, each once: {bag:?}");
    // 36 samples: an advance after every 9th, and one as it closes
    assert_eq!(advances(&a), 5, "{a:?}");
    assert_eq!(
        a[a.len() - 2..],
        [
            RecorderAction::AdvanceCsv { newest: Some(3) },
            RecorderAction::Close {
                reason: CloseReason::Complete
            }
        ]
    );
    assert_eq!(m.closed().map(|r| r.as_str()), Some("complete"));
    m.handle(leader(0));
    m.handle(RecorderEvent::TimedOut);
    assert!(drain(&mut m).is_empty(), "nothing after the close");
    let d = m.distributed();
    let keys: Vec<&str> = d.keys().map(|k| k.as_str()).collect();
    assert_eq!(
        keys,
        [
            "deadline_misses",
            "duplicates",
            "late_samples",
            "missing",
            "missing_samples",
            "rejected",
            "resumed_rows",
            "steps_with_dropped_links"
        ]
    );
    let counts: Vec<Option<u64>> = ["missing_samples", "duplicates", "late_samples", "resumed_rows"]
        .iter()
        .map(|k| d[*k].as_u64())
        .collect();
    assert_eq!(counts, [Some(0); 4], "{d:?}");
    assert_eq!(d["deadline_misses"], serde_json::json!([0, 0, 0, 0]));
}

#[test]
fn a_time_out_or_the_end_of_the_streams_closes_the_record() {
    let sc = paper(&[]);
    let mut m = machine(&sc);
    m.handle(leader(0));
    m.handle(meas(0, 1));
    assert_eq!(bagged(&drain(&mut m)).len(), 2);
    m.handle(RecorderEvent::TimedOut);
    let a = drain(&mut m);
    let want = CloseReason::TimedOut {
        waited: Duration::from_secs(32),
    };
    assert_eq!(
        a,
        [
            RecorderAction::AdvanceCsv { newest: Some(1) },
            RecorderAction::Close { reason: want }
        ]
    );
    assert_eq!(want.as_str(), "timed out");
    // nothing came at all: closed after the first wait
    let mut m = machine(&sc);
    m.handle(RecorderEvent::TimedOut);
    assert_eq!(
        m.closed(),
        Some(CloseReason::TimedOut {
            waited: Duration::from_secs(7)
        })
    );
    let d = m.distributed();
    assert_eq!(d["missing_samples"].as_u64(), Some(36), "{d:?}");
    let mut m = machine(&sc);
    m.handle(RecorderEvent::StreamEnded);
    assert_eq!(drain(&mut m).len(), 2);
    assert_eq!(m.closed().map(|r| r.as_str()), Some("stream ended"));
}

#[test]
fn a_duplicate_is_not_bag_written_twice() {
    let sc = paper(&[]);
    let mut m = machine(&sc);
    for _ in 0..3 {
        m.handle(ctrl(2, 1));
        m.handle(meas(2, 1));
    }
    let bag = bagged(&drain(&mut m));
    assert_eq!(
        bag,
        [(Part::ControllerState(2), 1), (Part::Measurement(2), 1)],
        "each part once"
    );
    assert_eq!(m.assembler().duplicates, 4);
    let d = m.distributed();
    assert_eq!(d["duplicates"].as_u64(), Some(4));
    let key = "/follower_3/measurement: duplicate step (the first sample is kept)";
    assert_eq!(d["rejected"][key].as_u64(), Some(2), "{d:?}");
}

#[test]
fn a_sample_for_a_row_already_written_counts_late() {
    let sc = paper(&[]);
    let mut m = machine(&sc);
    m.handle(leader(0));
    m.handle(RecorderEvent::RowsWritten(2));
    // rows 0 and 1 are in the file: step 1 is late, step 2 is not, a duplicate is not accepted
    m.handle(ctrl(0, 1));
    m.handle(leader(1));
    m.handle(ctrl(0, 2));
    m.handle(leader(0));
    assert_eq!(bagged(&drain(&mut m)).len(), 4);
    assert_eq!(m.late(), 2);
    assert_eq!(m.distributed()["late_samples"].as_u64(), Some(2));
}

#[test]
fn an_undecodable_sample_is_rejected_under_its_topic() {
    let sc = paper(&[]);
    let mut m = machine(&sc);
    for _ in 0..2 {
        m.handle(RecorderEvent::Undecodable {
            part: Part::ControllerState(1),
            why: "Deserialization(\"eof\")".into(),
        });
    }
    assert!(drain(&mut m).is_empty(), "nothing to the bag");
    let d = m.distributed();
    let key = "/follower_2/controller_state: undecodable sample: Deserialization(\"eof\")";
    assert_eq!(d["rejected"][key].as_u64(), Some(2), "{d:?}");
    assert_eq!(d["rejected"].as_object().map(|r| r.len()), Some(1), "{d:?}");
    assert_eq!(m.wait(), Duration::from_secs(32), "it counts as arrived");
}

#[test]
fn the_csv_advances_after_every_2nf_plus_one_samples() {
    // 4 followers: every 9th sample, accepted, refused or undecodable alike
    let sc = paper(&["timing.t_end=0.05"]);
    let mut m = machine(&sc);
    let mut at = Vec::new();
    let mut n = 0;
    for k in 0..5 {
        for ev in row(&sc, k) {
            let dup = matches!(ev, RecorderEvent::Sample(Sample::Leader(_)));
            for e in [Some(ev), dup.then(|| leader(k))].into_iter().flatten() {
                n += 1;
                m.handle(e);
                for a in drain(&mut m) {
                    if let RecorderAction::AdvanceCsv { newest } = a {
                        at.push((n, newest));
                    }
                }
            }
        }
        n += 1;
        m.handle(RecorderEvent::Undecodable {
            part: Part::Leader,
            why: "bad".into(),
        });
        for a in drain(&mut m) {
            if let RecorderAction::AdvanceCsv { newest } = a {
                at.push((n, newest));
            }
        }
    }
    assert_eq!(n, 55);
    let want: Vec<(usize, Option<u64>)> = vec![
        (9, Some(0)),
        (18, Some(1)),
        (27, Some(2)),
        (36, Some(3)),
        (45, Some(3)),
        (54, Some(4)),
    ];
    assert_eq!(at, want);
    assert_eq!(m.closed(), None);
}

#[test]
fn a_resumed_record_that_is_complete_closes_at_once() {
    let sc = paper(&[]);
    let mut asm = Assembler::new(&sc);
    let w = asm.layout.width();
    for k in 0..=3 {
        asm.restore_row(k, &vec![Some(1.0); w]).unwrap();
    }
    let mut m = RecorderMachine::new(&sc, asm, 4);
    assert_eq!(
        drain(&mut m),
        [
            RecorderAction::AdvanceCsv { newest: None },
            RecorderAction::Close {
                reason: CloseReason::Complete
            }
        ]
    );
    assert_eq!(m.distributed()["resumed_rows"].as_u64(), Some(4));
    // a resumed record with rows to come: a sample of a row put back is a duplicate
    let mut asm = Assembler::new(&sc);
    asm.restore_row(0, &vec![Some(1.0); w]).unwrap();
    let mut m = RecorderMachine::new(&sc, asm, 1);
    m.handle(leader(0));
    m.handle(leader(1));
    assert_eq!(bagged(&drain(&mut m)), [(Part::Leader, 1)]);
    assert_eq!((m.late(), m.closed()), (0, None));
}
