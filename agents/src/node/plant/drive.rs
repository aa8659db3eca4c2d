//! The plant in lockstep: the DDS driver of its machine ([`PlantMachine`]).
//!
//! Layer: node.

use super::{Checkpointing, Plant};
use crate::node::StepStats;
use crate::protocol::plant::{PlantAction, PlantEvent, PlantMachine, PlantReport};
use mas_msgs::machine::Machine;
use mas_msgs::topics;
use mas_node::drive::Driver;
use mas_node::node::write_progress;

pub(super) async fn run(
    plant: &mut Plant<'_, '_>,
    checkpoint: Option<&Checkpointing>,
) -> Result<(), mas_node::RunError> {
    let prov = plant.prov.clone();
    let (sc, io, controls, merged, live, stats_path, progress) = plant.parts();
    let timing = &sc.timing;
    let resume = match checkpoint.filter(|c| c.resume) {
        Some(c) => Some(super::read_checkpoint(&c.path, sc)?),
        None => None,
    };
    let resume_step = resume.as_ref().map(|c| c.step);
    let mut m = PlantMachine::new(sc, resume)?;
    let d = Driver::new();
    let mut stats = StepStats::new(vec!["step", "meas_pub_ns", "controls_done_ns"], timing.steps());
    let report: Option<Box<PlantReport>>;
    let to_event = |(j, r): super::Item| match r {
        Ok((msg, _)) => Some(PlantEvent::Control { j, msg }),
        Err(err) => Some(PlantEvent::Undecodable {
            topic: topics::follower_control(j as u32 + 1),
            error: format!("{err:?}"),
        }),
    };
    if resume_step.is_none() {
        // parameters given at start-up (`-p`, `--params-file`)
        m.handle(
            d.now(),
            PlantEvent::Disturbance(live.model.disturbance_amplitudes().to_vec()),
        );
    }
    'run: loop {
        if let Some(dist) = live.changed() {
            m.handle(d.now(), PlantEvent::Disturbance(dist));
        }
        while let Some(a) = m.poll_action(d.now()) {
            match a {
                PlantAction::Checkpoint(cp) => {
                    if let Some(c) = checkpoint {
                        crate::node::write_checkpoint(&c.path, &*cp)?;
                    }
                }
                PlantAction::PublishMeasurement(msg) => io.publish_measurement(msg)?,
                PlantAction::PublishClock(c) => io.publish_clock(c)?,
                PlantAction::AwaitAcknowledgement => {
                    io.first_acked(timing.observer_wait()).await;
                    m.handle(d.now(), PlantEvent::Acknowledged);
                }
                PlantAction::Progress(k) => {
                    if let Some(p) = progress {
                        write_progress(p, k);
                    }
                }
                PlantAction::Step { step, published, done } => {
                    stats.push(&[step as i64, d.wall_ns(published), d.wall_ns(done)]);
                }
                PlantAction::Finished(r) => {
                    report = Some(r);
                    break 'run;
                }
                PlantAction::Failed(e) => return Err(e.into()),
            }
        }
        d.wait(&mut m, merged, to_event).await?;
    }
    controls.rejections.absorb(m.rejections());
    if let Some(r) = report {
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
                "on_absent": timing.on_absent.as_str(),
                "resumed_from_step": r.resumed.then_some(r.first),
                "deadline_misses": r.deadline_misses,
                "outages": outages,
                "publish": io.outlet.to_json(),
                "writers": prov.report(),
            }),
        );
    }
    stats.write_to(stats_path)
}
