//! The plant's DDS driver: one loop around its machine ([`PlantMachine`]), lockstep or real
//! time (`timing.mode`), then the run's report and stats.
//!
//! Layer: node.

use super::{Checkpointing, Plant};
use crate::node::journal::{self, Journal};
use crate::node::{percentiles_us, StepStats};
use crate::protocol::plant::{PlantAction, PlantEvent, PlantMachine, PlantReport, RealtimeReport};
use crate::scenario::Mode;
use mas_msgs::machine::Machine;
use mas_msgs::topics;
use mas_node::drive::Driver;
use mas_node::node::write_progress;
use mas_node::RunError;

pub(super) async fn run(plant: &mut Plant<'_, '_>, checkpoint: Option<&Checkpointing>) -> Result<(), RunError> {
    let sc = plant.sc;
    // real time never checkpoints (nor resumes)
    let checkpoint = checkpoint.filter(|_| sc.timing.mode == Mode::Lockstep);
    let resume = match checkpoint.filter(|c| c.resume) {
        Some(c) => Some(super::read_checkpoint(&c.path, sc)?),
        None => None,
    };
    let resumed = resume.is_some();
    let mut m = PlantMachine::new(sc, resume)?;
    if let (Some(c), true) = (checkpoint, resumed) {
        let journal = journal::read::<Vec<f64>>(&journal::beside(&c.path))?;
        tracing::warn!(replayed = journal.len(), "saying the measurements of the journal again");
        m.set_replay(journal);
    }
    let d = Driver::new();
    // parameters given at start-up (`-p`, `--params-file`); a resumed run has its checkpoint's
    if let Some(dist) = plant.live.changed().filter(|_| !resumed) {
        m.handle(d.now(), PlantEvent::Disturbance(dist));
    }
    let ended = drive(plant, &mut m, &d, checkpoint).await;
    plant.rejections.absorb(m.rejections());
    let (mut r, stats) = ended?;
    match r.realtime.take() {
        Some(rt) => realtime_end(plant, &r, rt),
        None => {
            lockstep_end(plant, &r);
            stats.write_to(plant.stats_path.as_deref())
        }
    }
}

/// Carries out the machine's actions until it finishes: its report and the lockstep stats.
async fn drive(
    plant: &mut Plant<'_, '_>,
    m: &mut PlantMachine,
    d: &Driver,
    checkpoint: Option<&Checkpointing>,
) -> Result<(Box<PlantReport>, StepStats), RunError> {
    let Plant {
        sc,
        io,
        merged,
        live,
        progress,
        ..
    } = plant;
    let timing = &sc.timing;
    let names = vec!["step", "meas_pub_ns", "controls_done_ns"];
    let lockstep = timing.mode == Mode::Lockstep;
    let path = plant.stats_path.as_deref().filter(|_| lockstep);
    let mut stats = StepStats::streaming(names, path, checkpoint.is_some_and(|c| c.resume))?;
    let mut journal = match checkpoint {
        Some(c) => Some(Journal::open(&journal::beside(&c.path), timing.depth, c.resume)?),
        None => None,
    };
    let to_event = |(j, r): super::Item| match r {
        Ok((msg, _)) => Some(PlantEvent::Control { j, msg }),
        Err(err) => Some(PlantEvent::Undecodable {
            topic: topics::follower_control(j as u32 + 1),
            error: format!("{err:?}"),
        }),
    };
    loop {
        if let Some(dist) = live.changed() {
            m.handle(d.now(), PlantEvent::Disturbance(dist));
        }
        while let Some(a) = m.poll_action(d.now()) {
            match a {
                PlantAction::Checkpoint(cp) => {
                    if let Some(c) = checkpoint {
                        crate::node::write_checkpoint(&c.path, &*cp)?;
                    }
                    if let Some(j) = journal.as_mut() {
                        j.append(cp.step, &cp.x)?;
                    }
                }
                PlantAction::PublishMeasurement(msg) => io.publish_measurement(msg)?,
                PlantAction::PublishClock(c) => io.publish_clock(c)?,
                PlantAction::AwaitAcknowledgement => {
                    io.first_acked(timing.observer_wait()).await;
                    m.handle(d.now(), PlantEvent::Acknowledged);
                }
                PlantAction::Progress(k) => {
                    if let Some(p) = progress.as_deref() {
                        write_progress(p, k);
                    }
                }
                PlantAction::Step { step, published, done } => {
                    stats.push(&[step as i64, d.wall_ns(published), d.wall_ns(done)]);
                }
                PlantAction::Finished(r) => return Ok((r, stats)),
                PlantAction::Failed(e) => {
                    crate::node::explain_absent(plant.ctx, &plant.prov, &e, |n| {
                        let j = (1..=plant.control_guids.len() as u32).find(|&j| topics::follower_node(j) == n)?;
                        Some((topics::follower_control(j), plant.control_guids[j as usize - 1]))
                    });
                    return Err(e.into());
                }
            }
        }
        d.wait(m, merged, to_event).await?;
    }
}

/// Lockstep: the run report's plant entry (deadline misses, outages).
fn lockstep_end(plant: &Plant<'_, '_>, r: &PlantReport) {
    let ended = r.ended;
    let outages: Vec<serde_json::Value> = r
        .outages
        .iter()
        .map(|o| {
            serde_json::json!({
                "follower": o.follower + 1,
                "from_step": o.step,
                "back_at_step": o.end_step,
                "seconds": o.seconds.unwrap_or_else(|| ended.saturating_sub(o.since) as f64 / 1e9),
            })
        })
        .collect();
    mas_node::report::append(
        topics::PLANT_NODE.trim_start_matches('/'),
        &serde_json::json!({
            "on_absent": plant.sc.timing.on_absent.as_str(),
            "resumed_from_step": r.resumed.then_some(r.first),
            "deadline_misses": r.deadline_misses,
            "outages": outages,
            "publish": plant.io.outlet.to_json(),
            "writers": plant.prov.report(),
        }),
    );
}

/// Real time: the run report's plant entry, the latencies and the rate achieved, and the
/// stats (`meas_to_control_ns` per control, a JSON summary beside them).
fn realtime_end(plant: &Plant<'_, '_>, r: &PlantReport, rt: RealtimeReport) -> Result<(), RunError> {
    let timing = &plant.sc.timing;
    let last = timing.steps();
    let wall = r.ended.saturating_sub(rt.started) as f64 / 1e9;
    let rate = last as f64 / wall;
    mas_node::report::append(
        topics::PLANT_NODE.trim_start_matches('/'),
        &serde_json::json!({"publish": plant.io.outlet.to_json(), "writers": plant.prov.report()}),
    );
    let ns = |v: &[u64]| {
        v.iter()
            .map(|&l| i64::try_from(l).unwrap_or(i64::MAX))
            .collect::<Vec<i64>>()
    };
    let mut latencies = ns(&rt.meas_to_control);
    let mut lateness = ns(&rt.tick_lateness);
    let p = percentiles_us(&mut latencies);
    let late = percentiles_us(&mut lateness);
    tracing::info!(
        steps = last + 1,
        achieved_rate_hz = rate,
        target_rate_hz = 1.0 / timing.dt,
        "plant done (real time); measurement-to-control latency p50/p90/p99/max [us] = {p:?}; tick lateness {late:?}"
    );
    let Some(path) = plant.stats_path.as_deref() else {
        return Ok(());
    };
    let mut s = StepStats::new(vec!["meas_to_control_ns"], latencies.len() as u64);
    for l in &latencies {
        s.push(&[*l]);
    }
    s.write_to(Some(path))?;
    let pj = |p: Option<[f64; 4]>| p.map(|p| serde_json::json!({"p50": p[0], "p90": p[1], "p99": p[2], "max": p[3]}));
    let summary = serde_json::json!({
        "steps": last + 1,
        "wall_s": wall,
        "achieved_rate_hz": rate,
        "target_rate_hz": 1.0 / timing.dt,
        "meas_to_control_us": pj(p),
        "tick_lateness_us": pj(late),
        "controls_received": latencies.len(),
        "controls_expected": plant.sc.followers() as u64 * (last + 1),
    });
    let jpath = path.with_extension("json");
    std::fs::write(&jpath, summary.to_string() + "\n")
        .map_err(|e| RunError::Io(format!("cannot write {}: {e}", jpath.display())))
}
