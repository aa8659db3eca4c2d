//! The plant in real time: steps at wall-clock rate 1/dt on the newest u_j it holds.
//!
//! Layer: node.

use super::{check, Plant};
use crate::node::{percentiles_us, wall_ns, StepStats};
use futures::stream::StreamExt;
use mas_msgs::topics;
use mas_node::exit::{Closed, RunError};
use mas_node::node::write_progress;
use std::time::Duration;

pub(super) async fn run(plant: &mut Plant<'_, '_>) -> Result<(), RunError> {
    let prov = plant.prov.clone();
    let (sc, io, controls, merged, live, stats_path, progress) = plant.parts();
    let timing = &sc.timing;
    let nf = sc.followers();
    let last = timing.steps();
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    let mut newest = vec![None; nf];
    let mut published_at = vec![0i64; last as usize + 1];
    let mut latencies: Vec<i64> = Vec::with_capacity(nf * (last as usize + 1));
    let mut lateness: Vec<i64> = Vec::with_capacity(last as usize + 1);
    check(sc, 0, &x)?;
    io.publish(sc, 0, &x, true)?;
    published_at[0] = wall_ns();
    // The clock starts once every follower has answered step 0: started at once, the plant would
    // run open loop for however long the first samples take (tens of ms on a loaded machine),
    // and the paper's law, with |u| ~ 1e3-1e4 in its first 0.1 s, does not survive a lag that long.
    // Best effort may lose a measurement: it goes out again, every 20 ms, to whoever has not answered.
    let answered_by = std::time::Instant::now() + timing.absent_timeout();
    let mut again = tokio::time::interval(Duration::from_millis(20));
    again.tick().await;
    while newest.iter().any(Option::is_none) {
        tokio::select! {
            item = merged.next() => match item {
                Some((j, Ok((c, _)))) => {
                    if controls.offer_latest(j, c, &mut newest) == Some(0) {
                        latencies.push(wall_ns() - published_at[0]);
                    }
                }
                Some((j, Err(err))) => controls
                    .rejections
                    .reject_other(&topics::follower_control(j as u32 + 1), &format!("undecodable sample: {err:?}")),
                None => return Err(Closed.into()),
            },
            _ = again.tick() => {
                if std::time::Instant::now() > answered_by {
                    let silent: Vec<String> = (0..nf).filter(|&j| newest[j].is_none()).map(|j| format!("follower {}", j + 1)).collect();
                    return Err(RunError::PeerAbsent(format!(
                        "real time: no control of step 0 from {} within timing.absent_timeout_s = {} s",
                        silent.join(", "),
                        timing.absent_timeout().as_secs_f64()
                    )));
                }
                for j in (0..nf).filter(|&j| newest[j].is_none()) {
                    io.measure(sc, j, 0, &x)?;
                }
            }
        }
    }
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(timing.dt));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    ticker.tick().await;
    let start = std::time::Instant::now();
    let mut k = 0u64;
    while k < last {
        tokio::select! {
            biased;
            item = merged.next() => match item {
                Some((j, Ok((c, _)))) => {
                    if let Some(s) = controls.offer_latest(j, c, &mut newest) {
                        if let Some(p) = published_at.get(s as usize).filter(|p| **p > 0) {
                            latencies.push(wall_ns() - p);
                        }
                    }
                }
                Some((j, Err(err))) => controls
                    .rejections
                    .reject_other(&topics::follower_control(j as u32 + 1), &format!("undecodable sample: {err:?}")),
                None => return Err(Closed.into()),
            },
            tick = ticker.tick() => {
                lateness.push(tick.elapsed().as_nanos() as i64);
                // x(t_{k}) -> x(t_{k+1}) with the newest u_j held over the interval
                live.refresh();
                live.model.rk4_step_all(timing.t(k), timing.dt, &mut x, &controls.held);
                k += 1;
                check(sc, k, &x)?;
                io.publish(sc, k, &x, true)?;
                published_at[k as usize] = wall_ns();
                if let Some(p) = progress.filter(|_| k.is_multiple_of(timing.clock_every()) || k == last) {
                    write_progress(p, k);
                }
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let rate = last as f64 / wall;
    mas_node::report::append(
        topics::PLANT_NODE.trim_start_matches('/'),
        &serde_json::json!({"publish": io.outlet.to_json(), "writers": prov.report()}),
    );
    let p = percentiles_us(&mut latencies);
    let late = percentiles_us(&mut lateness);
    tracing::info!(
        steps = last + 1,
        achieved_rate_hz = rate,
        target_rate_hz = 1.0 / timing.dt,
        "plant done (real time); measurement-to-control latency p50/p90/p99/max [us] = {p:?}; tick lateness {late:?}"
    );
    if let Some(path) = stats_path {
        let mut s = StepStats::new(vec!["meas_to_control_ns"], latencies.len() as u64);
        for l in &latencies {
            s.push(&[*l]);
        }
        s.write_to(Some(path))?;
        let pj =
            |p: Option<[f64; 4]>| p.map(|p| serde_json::json!({"p50": p[0], "p90": p[1], "p99": p[2], "max": p[3]}));
        let summary = serde_json::json!({
            "steps": last + 1,
            "wall_s": wall,
            "achieved_rate_hz": rate,
            "target_rate_hz": 1.0 / timing.dt,
            "meas_to_control_us": pj(p),
            "tick_lateness_us": pj(late),
            "controls_received": latencies.len(),
            "controls_expected": nf as u64 * (last + 1),
        });
        let jpath = path.with_extension("json");
        std::fs::write(&jpath, summary.to_string() + "\n")
            .map_err(|e| RunError::Io(format!("cannot write {}: {e}", jpath.display())))?;
    }
    Ok(())
}
