//! The recorder: subscribes to every topic of a run and writes the same `trajectories.csv`,
//! `summary.json` and plots as `mas simulate`. Every step of every follower is stored exactly
//! once; what never arrived is reported as missing, never interpolated. Rows are written in
//! step order as they complete, and flushed as it goes.

use crate::record::output;
use crate::scenario::Scenario;
use futures::stream::{select_all, StreamExt};
use futures::FutureExt;
use mas_msgs::RosMessageType;
use mas_msgs::{topics, AgentState, ControllerState};
use mas_node::node::NodeSettings;
use mas_node::runtime::NodeRuntime;
use mas_node::RunError;
use ros2_client::{MessageInfo, Subscription};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

mod csv;
pub use crate::protocol::assembly::{Assembler, Missing, Part};
pub use csv::CsvStream;

/// The run as MCAP (ROS 2 CDR, ros2msg schemas): every sample the record accepted. A bag
/// failure is logged and reported in summary.json; it never stops the CSV record.
struct Bag {
    w: Option<crate::record::bag::BagWriter>,
    channels: BTreeMap<Part, (u16, u32)>,
    error: Option<String>,
    path: PathBuf,
}

type BagRecord = Option<(Part, u64, Vec<u8>)>;

impl Bag {
    fn open(path: &Path, nf: usize) -> Bag {
        let mut b = Bag {
            w: None,
            channels: BTreeMap::new(),
            error: None,
            path: path.to_path_buf(),
        };
        let r = (|| -> Result<crate::record::bag::BagWriter, crate::record::bag::BagError> {
            let mut w = crate::record::bag::BagWriter::create(path)?;
            let mut parts = vec![Part::Leader];
            parts.extend((0..nf).map(Part::Measurement));
            parts.extend((0..nf).map(Part::ControllerState));
            for p in parts {
                let (ty, schema) = match p {
                    Part::ControllerState(_) => (ControllerState::ros_type(), ControllerState::schema_text()),
                    _ => (AgentState::ros_type(), AgentState::schema_text()),
                };
                let id = w.add_topic(&p.topic(), &ty, &schema)?;
                b.channels.insert(p, (id, 0));
            }
            Ok(w)
        })();
        match r {
            Ok(w) => b.w = Some(w),
            Err(e) => b.fail(e.to_string()),
        }
        b
    }

    fn fail(&mut self, e: String) {
        tracing::error!("bag: {e}; the CSV record goes on without it");
        self.error = Some(e);
        self.w = None;
    }

    fn encode<M: serde::Serialize>(p: Part, m: &M, stamp: &mas_msgs::Time) -> BagRecord {
        let t = u64::try_from(stamp.to_nanos()).unwrap_or(0);
        mas_msgs::cdr::to_cdr_bytes(m).ok().map(|b| (p, t, b))
    }

    fn write(&mut self, rec: BagRecord) {
        let (Some(w), Some((p, t, bytes))) = (self.w.as_mut(), rec) else {
            return;
        };
        let Some((id, seq)) = self.channels.get_mut(&p) else {
            return;
        };
        *seq += 1;
        if let Err(e) = w.write(*id, *seq, t, t, &bytes) {
            self.fail(e.to_string());
        }
    }

    /// Closes the file; what summary.json says about it.
    fn finish(mut self) -> serde_json::Value {
        if let Some(w) = self.w.take() {
            if let Err(e) = w.finish() {
                self.error = Some(e.to_string());
            }
        }
        let messages: u32 = self.channels.values().map(|(_, s)| *s).sum();
        serde_json::json!({"path": self.path, "messages": messages, "error": self.error})
    }
}

enum Msg {
    Leader(AgentState),
    Meas(usize, AgentState),
    Cs(usize, ControllerState),
    Bad(Part, String),
}

/// Runs the recorder until every row is complete or the run has gone quiet.
/// With `resume`, continues the record an earlier recorder of this run left in `out` (it was
/// killed): its rows are kept and the new samples appended; the bag goes to the next free
/// `run.<i>.mcap`.
pub async fn run(
    sc: Scenario,
    out: PathBuf,
    what: &str,
    resume: bool,
    nice: i32,
    ros: mas_node::rosargs::RosArgs,
) -> Result<(), RunError> {
    std::fs::create_dir_all(&out).map_err(|x| RunError::Io(format!("cannot create {}: {x}", out.display())))?;
    let timing = sc.timing.clone();
    let nf = sc.followers();
    let fqn = super::params::node_fqn(topics::RECORDER_NODE, &ros);
    let mut rt = NodeRuntime::create(
        &NodeSettings::new(fqn.clone())
            .parameter_services(true)
            .use_sim_time(true)
            .enclave(ros.enclave.clone()),
    )?;
    let profile = timing.qos_kind().profile(timing.depth);
    let leader_sub: Subscription<AgentState> = rt.subscription(topics::LEADER_STATE, &profile)?;
    let mut meas: Vec<Subscription<AgentState>> = Vec::new();
    let mut cs: Vec<Subscription<ControllerState>> = Vec::new();
    for j in 0..nf as u32 {
        meas.push(rt.subscription(&topics::follower_measurement(j + 1), &profile)?);
        cs.push(rt.subscription(&topics::follower_controller_state(j + 1), &profile)?);
    }
    // no discovery wait: the recorder takes whatever comes, whenever it comes
    rt.start()?;
    type S<'a> = futures::stream::BoxStream<'a, Msg>;
    let fold = |p: Part, r: ros2_client::ReadResult<(AgentState, MessageInfo)>| match r {
        Ok((m, _)) => match p {
            Part::Leader => Msg::Leader(m),
            Part::Measurement(j) => Msg::Meas(j, m),
            Part::ControllerState(_) => unreachable!("controller states use their own stream"),
        },
        Err(err) => Msg::Bad(p, format!("undecodable sample: {err:?}")),
    };
    // only the owners' samples: the leader's state, the plant's measurements, follower j's
    // controller state
    let prov = rt.provenance()?.clone();
    let owner = |node: &str| topics::peer(&fqn, node);
    let plant = owner(topics::PLANT_NODE);
    let mut streams: Vec<S<'_>> = vec![prov
        .gate(
            leader_sub.async_stream(),
            topics::LEADER_STATE,
            &owner(topics::LEADER_NODE),
        )
        .map(move |r| fold(Part::Leader, r))
        .boxed()];
    for (j, s) in meas.iter().enumerate() {
        let t = topics::follower_measurement(j as u32 + 1);
        streams.push(
            prov.gate(s.async_stream(), &t, &plant)
                .map(move |r| fold(Part::Measurement(j), r))
                .boxed(),
        );
    }
    for (j, s) in cs.iter().enumerate() {
        let a = j as u32 + 1;
        streams.push(
            prov.gate(
                s.async_stream(),
                &topics::follower_controller_state(a),
                &owner(&topics::follower_node(a)),
            )
            .map(move |r| match r {
                Ok((m, _)) => Msg::Cs(j, m),
                Err(err) => Msg::Bad(Part::ControllerState(j), format!("undecodable sample: {err:?}")),
            })
            .boxed(),
        );
    }
    let mut merged = select_all(streams);
    let mut asm = Assembler::new(&sc);
    let csv_path = out.join("trajectories.csv");
    let mut csv = if resume && csv_path.exists() {
        let c = CsvStream::resume(&csv_path, &mut asm).map_err(RunError::Input)?;
        tracing::warn!(rows = c.written(), "resuming the record of {}", csv_path.display());
        c
    } else {
        CsvStream::create(&csv_path, &asm.columns)
            .map_err(|x| RunError::Io(format!("cannot write {}: {x}", csv_path.display())))?
    };
    csv.horizon = timing.depth as u64;
    let resumed_rows = csv.written();
    let bag_path = (0..)
        .map(|i| {
            if i == 0 {
                out.join("run.mcap")
            } else {
                out.join(format!("run.{i}.mcap"))
            }
        })
        .find(|p| !resume || !p.exists())
        .unwrap_or_else(|| out.join("run.mcap"));
    let mut bag = Bag::open(&bag_path, nf);
    let mut newest: Option<u64> = None;
    let mut late = 0u64;
    tracing::info!(out = %out.display(), steps = asm.last() + 1, "recorder listening");
    let first_wait = timing.discovery_timeout() + Duration::from_secs(5);
    // once the plant's last step is in, only stragglers can come; before that, simulated time
    // may stand still while a node is away (on_absent = "wait")
    let straggle = Duration::from_secs_f64((timing.deadline_ms / 1e3 * 10.0).max(5.0));
    let idle = timing.silence_limit(straggle);
    let mut any = false;
    let mut since_flush = 0usize;
    let mut cores = mas_node::node::Yielder::new(nice);
    while !asm.all_complete() {
        let wait = match (any, newest) {
            (_, Some(k)) if k >= asm.last() => straggle,
            (true, _) => idle,
            (false, _) => first_wait,
        };
        // queued already, or waited for: how the recorder keeps up (its priority, `--nice`)
        let ready = match merged.next().now_or_never() {
            Some(m) => {
                cores.took_queued();
                Ok(m)
            }
            None => {
                // nothing queued; before the first sample, discovery is still on
                if any {
                    cores.caught_up();
                }
                tokio::time::timeout(wait, merged.next()).await
            }
        };
        let msg = match ready {
            Ok(Some(m)) => m,
            Ok(None) => break,
            Err(_) => {
                tracing::warn!("nothing received for {:.1} s: closing the record", wait.as_secs_f64());
                break;
            }
        };
        any = true;
        // what was accepted into the record also goes to the bag
        let accepted = match msg {
            Msg::Leader(m) => {
                let rec = Bag::encode(Part::Leader, &m, &m.stamp);
                let step = m.step;
                asm.offer_leader(&m).then_some((rec, step, false))
            }
            Msg::Meas(j, m) => {
                let rec = Bag::encode(Part::Measurement(j), &m, &m.stamp);
                let step = m.step;
                asm.offer_measurement(j, &m).then_some((rec, step, true))
            }
            Msg::Cs(j, m) => {
                let rec = Bag::encode(Part::ControllerState(j), &m, &m.stamp);
                let step = m.step;
                asm.offer_controller_state(j, &m).then_some((rec, step, false))
            }
            Msg::Bad(p, why) => {
                asm.rejections.reject_other(&p.topic(), &why);
                None
            }
        };
        if let Some((rec, step, measurement)) = accepted {
            bag.write(rec);
            late += u64::from(step < csv.written());
            if measurement {
                newest = newest.max(Some(step));
            }
        }
        since_flush += 1;
        if since_flush > 2 * nf {
            csv.advance(&asm, newest)
                .map_err(|x| RunError::Io(format!("cannot write {}: {x}", csv_path.display())))?;
            since_flush = 0;
        }
    }
    csv.advance(&asm, newest)
        .map_err(|x| RunError::Io(format!("cannot write {}: {x}", csv_path.display())))?;
    csv.finish(&asm)
        .map_err(|x| RunError::Io(format!("cannot write {}: {x}", csv_path.display())))?;
    if nice > 0 {
        tracing::info!(
            nice,
            lowered = cores.lowered_times,
            raised_back = cores.raised_times,
            "recorder priority while it kept up"
        );
    }
    drop(merged);
    drop((leader_sub, meas, cs));
    asm.rejections.absorb(&prov.rejections.lock().unwrap());
    let res = asm.result(&sc);
    let missing = asm.missing();
    let distributed = serde_json::json!({
        "missing": missing,
        "missing_samples": missing.iter().map(|m| m.count).sum::<u64>(),
        "duplicates": asm.duplicates,
        "duplicate_node_names": prov.duplicate_names(),
        "rejected": asm.rejections.counts(),
        "deadline_misses": asm.deadline_misses,
        "steps_with_dropped_links": asm.dropped.len(),
        // samples that came after their row was first written (finish() wrote the file anew)
        "late_samples": late,
        "resumed_rows": resumed_rows,
        "bag": bag.finish(),
    });
    let summary_path = out.join("summary.json");
    let mut summary = output::Summary::new(&sc, &res, "zoh", what);
    summary.distributed = Some(distributed);
    summary
        .write(&summary_path)
        .map_err(|x| RunError::Io(format!("cannot write {}: {x}", summary_path.display())))?;
    if res.row_count() > 1 {
        let mut shaded = crate::report::dropped_intervals(&asm.dropped, sc.followers(), sc.dt);
        // a follower that sent no controller state (dead, restarting) is shaded too
        for m in &missing {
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
        if let Err(x) = crate::report::plot_run_shaded(&out, &sc, &res, &shaded, what) {
            tracing::error!("plots: {x}");
        }
    }
    print!("{}", output::summary_table(&sc, &res));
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
    rt.shutdown(Duration::ZERO, ()).await?;
    // what never arrived is a fact of the run (reported above and in summary.json), not a
    // failure of the recorder
    if !missing.is_empty() {
        tracing::warn!(
            "{} samples never arrived (see summary.json \"distributed.missing\")",
            missing.iter().map(|m| m.count).sum::<u64>()
        );
    }
    Ok(())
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
}
