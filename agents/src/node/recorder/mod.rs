//! The recorder: subscribes to every topic of a run and writes the same `trajectories.csv`,
//! `summary.json` and plots as `mas simulate`. Every step of every follower is stored exactly
//! once; what never arrived is reported as missing, never interpolated. Rows are written in
//! step order as they complete, and flushed as it goes.

use crate::protocol::recorder::{BagTail, CloseReason, RecorderAction, RecorderEvent, RecorderMachine, Sample};
use crate::record::{output, RunResult};
use crate::scenario::Scenario;
use futures::stream::{select_all, Stream, StreamExt};
use futures::FutureExt;
use mas_msgs::rcl::{ParameterEvent, PARAMETER_EVENTS};
use mas_msgs::topics::TopicId;
use mas_msgs::{topics, AgentState, Clock, Control, ControllerState};
use mas_node::node::{NodeSettings, Yielder};
use mas_node::provenance::Provenance;
use mas_node::runtime::NodeRuntime;
use mas_node::RunError;
use ros2_client::{MessageInfo, ReadResult, Subscription};
use std::path::{Path, PathBuf};
use std::time::Duration;

mod bag;
mod csv;
pub use crate::protocol::assembly::{Assembler, Missing, Part};
use bag::{Bag, BagTopic};
pub use csv::CsvStream;

/// What a subscription hands the recorder: a sample for the record (and the bag), or a sample
/// only the bag keeps (as CDR, with its stamp in ns where it has one).
enum Arrival {
    Record(RecorderEvent),
    /// The topic, the stamp (ns) and step where the message has them, the CDR.
    Bag(BagTopic, Option<u64>, Option<u64>, Vec<u8>),
    Undecodable(BagTopic),
}

type Events<'a> = futures::stream::BoxStream<'a, Arrival>;

/// The recorder's subscriptions: the record's (the leader's state, then per follower its
/// measurement and its controller state), then the bag's (the followers' states and controls,
/// /clock, /parameter_events).
struct Subscriptions {
    leader: Subscription<AgentState>,
    meas: Vec<Subscription<AgentState>>,
    cs: Vec<Subscription<ControllerState>>,
    state: Vec<Subscription<AgentState>>,
    control: Vec<Subscription<Control>>,
    clock: Subscription<Clock>,
    params: Subscription<ParameterEvent>,
}

/// Depth of the recorder's /parameter_events reader.
const PARAMETER_EVENTS_DEPTH: usize = 64;

impl Subscriptions {
    fn new(rt: &mut NodeRuntime, sc: &Scenario) -> Result<Self, RunError> {
        let profile = sc.timing.qos_kind().profile(sc.timing.depth);
        let (state_profile, _) = super::state_profiles(sc);
        let mut s = Subscriptions {
            leader: rt.subscription(topics::LEADER_STATE, &profile)?,
            meas: Vec::new(),
            cs: Vec::new(),
            state: Vec::new(),
            control: Vec::new(),
            clock: rt.subscription(topics::CLOCK, &mas_msgs::qos::clock())?,
            params: rt.subscription(PARAMETER_EVENTS, &bag::parameter_events_qos(PARAMETER_EVENTS_DEPTH))?,
        };
        for j in 0..sc.followers() as u32 {
            s.meas
                .push(rt.subscription(&topics::follower_measurement(j + 1), &profile)?);
            s.cs.push(rt.subscription(&topics::follower_controller_state(j + 1), &profile)?);
            s.state
                .push(rt.subscription(&topics::follower_state(j + 1), &state_profile)?);
            s.control
                .push(rt.subscription(&topics::follower_control(j + 1), &profile)?);
        }
        Ok(s)
    }

    /// Every subscription's samples as the machine's events, only the owners' (the leader's
    /// state, the plant's measurements, follower j's controller state).
    fn events<'a>(&'a self, prov: &Provenance, fqn: &str) -> Vec<Events<'a>> {
        fn event<M>(r: ReadResult<(M, MessageInfo)>, part: Part, sample: impl Fn(M) -> Sample) -> Arrival {
            Arrival::Record(match r {
                Ok((m, _)) => RecorderEvent::Sample(sample(m)),
                Err(err) => RecorderEvent::Undecodable {
                    part,
                    why: format!("{err:?}"),
                },
            })
        }
        let owner = |node: &str| topics::peer(fqn, node);
        let plant = owner(topics::PLANT_NODE);
        let leader = prov.gate(
            self.leader.async_stream(),
            topics::LEADER_STATE,
            &owner(topics::LEADER_NODE),
        );
        let mut streams: Vec<Events<'a>> = vec![leader.map(|r| event(r, Part::Leader, Sample::Leader)).boxed()];
        for (j, s) in self.meas.iter().enumerate() {
            let t = topics::follower_measurement(j as u32 + 1);
            let gated = prov.gate(s.async_stream(), &t, &plant);
            let p = Part::Measurement(j);
            streams.push(gated.map(move |r| event(r, p, |m| Sample::Measurement(j, m))).boxed());
        }
        for (j, s) in self.cs.iter().enumerate() {
            let a = j as u32 + 1;
            let t = topics::follower_controller_state(a);
            let gated = prov.gate(s.async_stream(), &t, &owner(&topics::follower_node(a)));
            let p = Part::ControllerState(j);
            streams.push(
                gated
                    .map(move |r| event(r, p, |m| Sample::ControllerState(j, m)))
                    .boxed(),
            );
        }
        for j in 0..self.state.len() as u32 {
            let node = owner(&topics::follower_node(j + 1));
            let (st, ct) = (TopicId::FollowerState(j + 1), TopicId::FollowerControl(j + 1));
            let s = prov.gate(self.state[j as usize].async_stream(), &st.name(), &node);
            streams.push(
                s.map(move |r| for_bag(r, BagTopic::Run(st), |m| Some((&m.stamp, Some(m.step)))))
                    .boxed(),
            );
            let c = prov.gate(self.control[j as usize].async_stream(), &ct.name(), &node);
            streams.push(
                c.map(move |r| for_bag(r, BagTopic::Run(ct), |m| Some((&m.stamp, Some(m.step)))))
                    .boxed(),
            );
        }
        let clock = prov.gate(self.clock.async_stream(), topics::CLOCK, &plant);
        streams.push(
            clock
                .map(|r| for_bag(r, BagTopic::Run(TopicId::Clock), |m| Some((&m.clock, None))))
                .boxed(),
        );
        // any node's: every node publishes its own
        let params = self.params.async_stream();
        streams.push(params.map(|r| for_bag(r, BagTopic::ParameterEvents, |_| None)).boxed());
        streams
    }
}

/// A sample only the bag keeps, re-encoded as the CDR it came as; `stamp` is its sim time
/// and its step where it has one.
fn for_bag<M: serde::Serialize>(
    r: ReadResult<(M, MessageInfo)>,
    topic: BagTopic,
    stamp: impl Fn(&M) -> Option<(&mas_msgs::Time, Option<u64>)>,
) -> Arrival {
    let Ok((m, _)) = r else {
        return Arrival::Undecodable(topic);
    };
    let Ok(bytes) = mas_msgs::cdr::to_cdr_bytes(&m) else {
        return Arrival::Undecodable(topic);
    };
    let (ns, step) = match stamp(&m) {
        Some((t, k)) => (Some(u64::try_from(t.to_nanos()).unwrap_or(0)), k),
        None => (None, None),
    };
    Arrival::Bag(topic, ns, step, bytes)
}

/// Runs the recorder until every row is complete or the run has gone quiet.
/// With `resume`, continues the record an earlier recorder of this run left in `out` (it was
/// killed): its rows are kept and the new samples appended; the bag (`run.mcap`) is continued
/// with every message the earlier file holds.
pub async fn run(
    sc: Scenario,
    out: PathBuf,
    what: &str,
    resume: bool,
    nice: i32,
    ros: mas_node::rosargs::RosArgs,
) -> Result<(), RunError> {
    std::fs::create_dir_all(&out).map_err(|x| RunError::Io(format!("cannot create {}: {x}", out.display())))?;
    let fqn = super::params::node_fqn(topics::RECORDER_NODE, &ros);
    let mut rt = NodeRuntime::create(
        &NodeSettings::new(fqn.clone())
            .parameter_services(true)
            .use_sim_time(true)
            .enclave(ros.enclave.clone()),
    )?;
    let subs = Subscriptions::new(&mut rt, &sc)?;
    // no discovery wait: the recorder takes whatever comes, whenever it comes
    rt.start()?;
    let prov = rt.provenance()?.room_for_replay(sc.timing.depth).clone();
    let mut merged = select_all(subs.events(&prov, &fqn));
    let mut asm = Assembler::new(&sc);
    let csv_path = out.join("trajectories.csv");
    let csv_err = |x: std::io::Error| RunError::Io(format!("cannot write {}: {x}", csv_path.display()));
    let mut csv = if resume && csv_path.exists() {
        let c = CsvStream::resume(&csv_path, &mut asm).map_err(RunError::Input)?;
        tracing::warn!(rows = c.written(), "resuming the record of {}", csv_path.display());
        c
    } else {
        CsvStream::create(&csv_path, &asm.columns).map_err(csv_err)?
    };
    csv.horizon = sc.timing.depth as u64;
    let mut bag = Bag::open(&out, &sc, resume);
    let mut m = RecorderMachine::new(&sc, asm, csv.written());
    tracing::info!(out = %out.display(), steps = m.assembler().last() + 1, "recorder listening");
    let mut cores = mas_node::node::Yielder::new(nice);
    let mut tail = BagTail::new(sc.followers(), m.assembler().last());
    let reason = drive(&mut m, &mut merged, &mut csv, (&mut bag, &mut tail), &mut cores)
        .await
        .map_err(csv_err)?;
    if reason == CloseReason::Complete {
        take_tail(&mut merged, &mut bag, &mut tail, m.straggle()).await;
    }
    csv.finish(m.assembler()).map_err(csv_err)?;
    if nice > 0 {
        tracing::info!(
            nice,
            lowered = cores.lowered_times,
            raised_back = cores.raised_times,
            "recorder priority while it kept up"
        );
    }
    drop(merged);
    drop(subs);
    m.assembler_mut().rejections.absorb(&prov.rejections.lock().unwrap());
    let mut distributed = m.distributed();
    distributed.insert("duplicate_node_names".into(), serde_json::json!(prov.duplicate_names()));
    // how often the recorder held a genuine writer's samples for its announcement, and how long
    distributed.insert("recorder_writers".into(), prov.report());
    distributed.insert("bag".into(), bag.finish());
    // every link down, scheduled or set at run time (`mas report` shades them)
    let dropped = crate::report::dropped_intervals(&m.assembler().dropped, sc.followers(), sc.dt);
    distributed.insert("dropped_intervals".into(), serde_json::json!(dropped));
    let missing = report(&sc, &out, what, m.assembler(), distributed)?;
    rt.shutdown(Duration::ZERO, ()).await?;
    // what never arrived is a fact of the run (reported above and in summary.json), not a
    // failure of the recorder
    if missing > 0 {
        tracing::warn!("{missing} samples never arrived (see summary.json \"distributed.missing\")");
    }
    Ok(())
}

/// Hands the machine the samples as they come and carries out its actions until it closes
/// the record; why it closed. Samples only the bag keeps go straight to it, and do not count
/// as the record's activity: the machine's wait runs from the last sample it was handed.
async fn drive(
    m: &mut RecorderMachine,
    events: &mut (impl Stream<Item = Arrival> + Unpin),
    csv: &mut CsvStream,
    (bag, tail): (&mut Bag, &mut BagTail),
    cores: &mut Yielder,
) -> std::io::Result<CloseReason> {
    loop {
        while let Some(a) = m.poll_action() {
            match a {
                RecorderAction::BagWrite(s) => bag_write(bag, &s),
                RecorderAction::AdvanceCsv { newest } => {
                    csv.advance(m.assembler(), newest)?;
                    m.handle(RecorderEvent::RowsWritten(csv.written()));
                }
                RecorderAction::Close { reason } => {
                    if let CloseReason::TimedOut { waited } = reason {
                        tracing::warn!("nothing received for {:.1} s: closing the record", waited.as_secs_f64());
                    }
                    return Ok(reason);
                }
            }
        }
        let deadline = tokio::time::Instant::now() + m.wait();
        let ev = loop {
            // queued already, or waited for: how the recorder keeps up (its priority, `--nice`)
            let next = match events.next().now_or_never() {
                Some(ev) => {
                    cores.took_queued();
                    Some(ev)
                }
                None => {
                    // nothing queued; before the first sample, discovery is still on
                    if m.any_arrived() {
                        cores.caught_up();
                    }
                    tokio::time::timeout_at(deadline, events.next()).await.ok()
                }
            };
            match next {
                None => break RecorderEvent::TimedOut,
                Some(None) => break RecorderEvent::StreamEnded,
                Some(Some(Arrival::Record(ev))) => break ev,
                Some(Some(Arrival::Bag(topic, stamp, step, bytes))) => {
                    bag_only(bag, tail, (topic, stamp, step), &bytes)
                }
                Some(Some(Arrival::Undecodable(topic))) => bag.undecodable(topic),
            }
        };
        m.handle(ev);
    }
}

/// A sample only the bag keeps, into it; the tail learns its step.
fn bag_only(
    bag: &mut Bag,
    tail: &mut BagTail,
    (topic, stamp, step): (BagTopic, Option<u64>, Option<u64>),
    bytes: &[u8],
) {
    if let (BagTopic::Run(t), Some(k)) = (&topic, step) {
        tail.saw(*t, k);
    }
    bag.write(topic, stamp, bytes);
}

/// Once the record is complete: the last step's samples only the bag keeps (every follower's
/// state and control), queued or on their way, go into the bag too; for at most `limit`.
/// A sample of the record that comes meanwhile repeats one it holds (every row is complete).
async fn take_tail(
    events: &mut (impl Stream<Item = Arrival> + Unpin),
    bag: &mut Bag,
    tail: &mut BagTail,
    limit: Duration,
) {
    let deadline = tokio::time::Instant::now() + limit;
    while !tail.is_settled() {
        match tokio::time::timeout_at(deadline, events.next()).await {
            Ok(Some(Arrival::Bag(topic, stamp, step, bytes))) => bag_only(bag, tail, (topic, stamp, step), &bytes),
            Ok(Some(Arrival::Undecodable(topic))) => bag.undecodable(topic),
            Ok(Some(Arrival::Record(_))) => {}
            Ok(None) | Err(_) => {
                let owed: Vec<String> = tail.owed().map(|t| t.name()).collect();
                tracing::warn!("the bag has no sample of the last step of {}", owed.join(", "));
                return;
            }
        }
    }
}

/// A sample the record accepted, into the bag as the CDR it came as.
fn bag_write(bag: &mut Bag, s: &Sample) {
    let (stamp, bytes) = match s {
        Sample::Leader(m) | Sample::Measurement(_, m) => (&m.stamp, mas_msgs::cdr::to_cdr_bytes(m)),
        Sample::ControllerState(_, m) => (&m.stamp, mas_msgs::cdr::to_cdr_bytes(m)),
    };
    match bytes {
        Ok(b) => bag.write(
            BagTopic::Run(s.part().topic_id()),
            u64::try_from(stamp.to_nanos()).ok(),
            &b,
        ),
        Err(_) => bag.undecodable(BagTopic::Run(s.part().topic_id())),
    }
}

/// Writes summary.json and the plots, prints the table and what never arrived; how many
/// samples never arrived.
fn report(
    sc: &Scenario,
    out: &Path,
    what: &str,
    asm: &Assembler,
    distributed: serde_json::Map<String, serde_json::Value>,
) -> Result<u64, RunError> {
    let res = asm.result(sc);
    let missing = asm.missing();
    let summary_path = out.join("summary.json");
    let mut summary = output::Summary::new(sc, &res, "zoh", what);
    summary.distributed = Some(serde_json::Value::Object(distributed));
    summary
        .write(&summary_path)
        .map_err(|x| RunError::Io(format!("cannot write {}: {x}", summary_path.display())))?;
    if res.row_count() > 1 {
        plot(sc, out, what, asm, &res, &missing);
    }
    print!("{}", output::summary_table(sc, &res));
    for m in &missing {
        let shown: Vec<String> = m
            .steps
            .iter()
            .take(8)
            .map(|(a, b)| if a == b { a.to_string() } else { format!("{a}-{b}") })
            .collect();
        let more = if m.steps.len() > 8 {
            format!(", ... ({} ranges in summary.json)", m.steps.len())
        } else {
            String::new()
        };
        println!(
            "MISSING: {} samples of {} (steps {}{more})",
            m.count,
            m.topic,
            shown.join(", ")
        );
    }
    println!("wrote {}", out.display());
    Ok(missing.iter().map(|m| m.count).sum())
}

/// The plots, shaded where links were down or a follower sent no controller state.
fn plot(sc: &Scenario, out: &Path, what: &str, asm: &Assembler, res: &RunResult, missing: &[Missing]) {
    let mut shaded = crate::report::dropped_intervals(&asm.dropped, sc.followers(), sc.dt);
    // a follower that sent no controller state (dead, restarting) is shaded too
    for m in missing {
        if m.topic == topics::follower_controller_state(m.agent) {
            for (a, b) in &m.steps {
                shaded[m.agent as usize - 1].push(crate::report::plot::Interval {
                    t0: sc.timing.t(*a),
                    t1: sc.timing.t(*b + 1),
                    label: "no controller state".into(),
                });
            }
        }
    }
    if let Err(x) = crate::report::plot_run_shaded(out, sc, res, &shaded, what) {
        tracing::error!("plots: {x}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Divergence;
    use crate::report::plot::Interval;
    use mas_msgs::Time;

    fn sc() -> Scenario {
        Scenario::load(None, &["timing.t_end=0.003".to_string()]).unwrap()
    }

    fn st(step: u64, agent: u32, x: Vec<f64>) -> AgentState {
        AgentState {
            stamp: Time::ZERO,
            step,
            agent,
            x,
        }
    }

    fn cs(step: u64, agent: u32) -> ControllerState {
        ControllerState {
            stamp: Time::ZERO,
            step,
            agent,
            z: vec![0.1, 0.2],
            alpha: vec![0.3],
            zeta: vec![0.4],
            chi_hat: vec![0.5, 0.6],
            u: 0.7,
            active_links: vec![],
            dropped_links: if step == 1 { vec![2] } else { vec![] },
            deadline_misses: step,
        }
    }

    #[test]
    fn a_part_that_comes_after_its_row_was_written_is_in_the_file() {
        // follower 3's controller state of step 1 comes after the horizon wrote row 1 without it
        let s = sc();
        let mut a = Assembler::new(&s);
        for k in 0..=3 {
            a.offer_leader(&st(k, 0, vec![0.0, 0.0]));
            for j in 0..4 {
                a.offer_measurement(j, &st(k, j as u32 + 1, vec![1.0, 2.0]));
                if (j, k) != (2, 1) {
                    a.offer_controller_state(j, &cs(k, j as u32 + 1));
                }
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        let mut w = CsvStream::create(&p, &a.columns).unwrap();
        w.horizon = 1;
        w.advance(&a, Some(3)).unwrap();
        assert_eq!(w.written(), 4, "every row out, row 1 without the part");
        assert!(std::fs::read_to_string(&p)
            .unwrap()
            .lines()
            .nth(2)
            .unwrap()
            .contains(",,"));
        assert!(a.offer_controller_state(2, &cs(1, 3)), "late, still accepted");
        w.finish(&a).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5);
        assert!(
            lines.iter().all(|l| !l.contains(",,")),
            "every part in the file: {}",
            lines[2]
        );
        assert!(!p.with_extension("csv.tmp").exists());
    }

    #[test]
    fn a_recorded_run_diverges_where_and_as_the_simulator_would_say() {
        let s = sc();
        let bound = s.divergence_bound;
        let mut a = Assembler::new(&s);
        for k in 0..=3 {
            a.offer_leader(&st(k, 0, vec![0.0, 0.0]));
            for j in 0..4 {
                // follower 2's x_2 leaves the bound at step 2; follower 4's chi_hat_2 at step 3
                let x = if (j, k) == (1, 2) {
                    vec![1.0, -2.0 * bound]
                } else {
                    vec![1.0, 2.0]
                };
                assert!(
                    a.offer_measurement(j, &st(k, j as u32 + 1, x)),
                    "accepted up to MAX_ABS_U"
                );
                let mut c = cs(k, j as u32 + 1);
                if (j, k) == (3, 3) {
                    c.chi_hat[1] = 3.0 * bound;
                }
                assert!(a.offer_controller_state(j, &c));
            }
        }
        let d = a.divergence(&s).expect("diverged");
        assert_eq!(
            (d.agent, d.step, d.time_s, d.reason.as_str()),
            (
                2,
                2,
                s.timing.t(2),
                Divergence::check_x(bound, &[1.0, -2.0 * bound]).unwrap().as_str()
            )
        );
        assert_eq!(
            d.reason,
            format!("x_2 = {} left the divergence bound {bound}", -2.0 * bound)
        );
        let r = a.result(&s);
        assert_eq!(r.divergence, Some(d));
        assert_eq!(r.steps_computed, 2);
        assert!(
            r.summary.iter().all(|f| !f.settled_within_t),
            "nothing settles in a diverged run"
        );
        // a part that never arrived (NaN cells) is not a divergence
        let mut a = Assembler::new(&s);
        for j in 1..4 {
            a.offer_controller_state(j, &cs(0, j as u32 + 1));
        }
        assert_eq!(a.divergence(&s), None);
    }

    #[test]
    fn rows_assemble_exactly_once_and_missing_is_reported() {
        let s = sc();
        let mut a = Assembler::new(&s);
        assert_eq!(a.last(), 3);
        // a leader state must hold x_0 of length n = 2, although only y_0 is recorded
        assert!(!a.offer_leader(&st(1, 0, vec![0.5])), "short");
        assert!(!a.offer_leader(&st(1, 0, vec![0.5, 0.5, 0.5])), "long");
        for k in 0..=3 {
            assert!(a.offer_leader(&st(k, 0, vec![k as f64, 0.0])));
            for j in 0..4 {
                if !(j == 2 && k >= 2) {
                    assert!(a.offer_measurement(j, &st(k, j as u32 + 1, vec![1.0, 2.0])));
                }
                assert!(a.offer_controller_state(j, &cs(k, j as u32 + 1)));
            }
        }
        assert!(!a.offer_leader(&st(1, 0, vec![9.0, 9.0])), "duplicate");
        assert!(!a.offer_measurement(0, &st(9, 1, vec![1.0, 2.0])), "beyond the end");
        assert!(!a.offer_measurement(0, &st(2, 2, vec![1.0, 2.0])), "wrong agent");
        assert_eq!(a.duplicates, 1);
        assert!(a.complete(1) && !a.complete(2) && !a.all_complete());
        assert_eq!(a.row(1)[..4], [0.001, 1.0, 1.0, 2.0]);
        assert_eq!(a.row(1)[4..11], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]);
        let m = a.missing();
        assert_eq!(
            m,
            vec![Missing {
                topic: "/follower_3/measurement".into(),
                agent: 3,
                count: 2,
                steps: vec![(2, 3)]
            }]
        );
        assert_eq!(a.deadline_misses, vec![3, 3, 3, 3]);
        let sh = crate::report::dropped_intervals(&a.dropped, 4, 0.001);
        assert_eq!(
            sh[0],
            vec![Interval {
                t0: 0.001,
                t1: 0.002,
                label: "link 2->1 down".into()
            }]
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        let mut w = CsvStream::create(&p, &a.columns).unwrap();
        w.advance(&a, None).unwrap();
        w.finish(&a).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5);
        assert!(lines[3].contains(",,"), "missing cells are empty: {}", lines[3]);
    }

    /// follower j's state and control of `step`, as the bag-only streams hand them over
    fn bag_only_of(j: u32, step: u64) -> [Arrival; 2] {
        let s = st(step, j, vec![0.0, 0.0]);
        let c = Control {
            stamp: Time::ZERO,
            step,
            agent: j,
            u: 0.5,
        };
        [
            Arrival::Bag(
                BagTopic::Run(TopicId::FollowerState(j)),
                Some(0),
                Some(step),
                mas_msgs::cdr::to_cdr_bytes(&s).unwrap(),
            ),
            Arrival::Bag(
                BagTopic::Run(TopicId::FollowerControl(j)),
                Some(0),
                Some(step),
                mas_msgs::cdr::to_cdr_bytes(&c).unwrap(),
            ),
        ]
    }

    /// A bag in `dir` for the test scenario and its tail for a record of steps 0..=3.
    fn bag_and_tail(dir: &std::path::Path) -> (Bag, BagTail) {
        let sc = sc();
        (Bag::open(dir, &sc, false), BagTail::new(sc.followers(), 3))
    }

    fn block_on<F: std::future::Future>(f: F) -> F::Output {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap()
            .block_on(f)
    }

    #[test]
    fn the_last_steps_bag_only_samples_queued_behind_the_complete_record_reach_the_bag() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bag, mut tail) = bag_and_tail(dir.path());
        // followers 1 and 2 sent theirs before the record completed
        for j in 1..=2 {
            for a in bag_only_of(j, 3) {
                let Arrival::Bag(t, ns, k, b) = a else { unreachable!() };
                bag_only(&mut bag, &mut tail, (t, ns, k), &b);
            }
        }
        // 3 and 4 after it, a record sample between them, and one more sample behind them all
        let mut queued: Vec<Arrival> = bag_only_of(3, 3).into();
        queued.push(Arrival::Record(RecorderEvent::TimedOut));
        queued.extend(bag_only_of(4, 3));
        queued.push(Arrival::Undecodable(BagTopic::ParameterEvents));
        let mut events = futures::stream::iter(queued).chain(futures::stream::pending());
        block_on(take_tail(&mut events, &mut bag, &mut tail, Duration::from_secs(60)));
        assert!(tail.is_settled(), "owed: {:?}", tail.owed().collect::<Vec<_>>());
        assert!(
            matches!(events.next().now_or_never(), Some(Some(Arrival::Undecodable(_)))),
            "took past the last owed sample"
        );
        let info = bag.finish();
        for j in 1..=4 {
            for t in [format!("/follower_{j}/state"), format!("/follower_{j}/control")] {
                assert_eq!(info["topics"][&t], 1, "{t}: {info}");
            }
        }
    }

    #[test]
    fn a_tail_that_never_comes_is_waited_for_no_longer_than_the_limit() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bag, mut tail) = bag_and_tail(dir.path());
        let mut events = futures::stream::iter(bag_only_of(2, 3)).chain(futures::stream::pending());
        let since = std::time::Instant::now();
        block_on(take_tail(&mut events, &mut bag, &mut tail, Duration::from_millis(50)));
        assert!(since.elapsed() >= Duration::from_millis(50));
        assert_eq!(tail.owed().count(), 6, "{:?}", tail.owed().collect::<Vec<_>>());
        assert_eq!(bag.finish()["topics"]["/follower_2/control"], 1);
    }
}
