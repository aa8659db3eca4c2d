//! The plant in lockstep: publishes x(t_k), waits for every u_j(k) up to the deadline, steps.
//!
//! Layer: node.

use super::{check, Checkpoint, Checkpointing, Outage, Plant};
use crate::node::{wall_ns, StepStats};
use mas_msgs::lockstep::{Change, Liveness};
use mas_msgs::topics;
use mas_node::node::write_progress;
use mas_node::runtime::{drain_ready, next_before};
use mas_node::RunError;
use tokio::time::Instant;

pub(super) async fn run(plant: &mut Plant<'_, '_>, checkpoint: Option<&Checkpointing>) -> Result<(), RunError> {
    let prov = plant.prov.clone();
    let (sc, io, controls, merged, live, stats_path, progress) = plant.parts();
    use mas_node::timing::OnAbsent;
    let timing = &sc.timing;
    let nf = sc.followers();
    let last = timing.steps();
    let every = timing.clock_every();
    let waits = timing.waits_for_absent();
    let mut x: Vec<f64> = sc.x0.iter().flatten().copied().collect();
    let mut u = vec![0.0; nf];
    let mut misses = vec![0u64; nf];
    let mut first = 0u64;
    if let Some(c) = checkpoint.filter(|c| c.resume) {
        let cp = Checkpoint::read(&c.path, sc)?;
        tracing::warn!(
            step = cp.step,
            "resuming the run from the checkpoint {}",
            c.path.display()
        );
        first = cp.step;
        x = cp.x;
        controls.held = cp.held;
        misses = cp.deadline_misses;
        if cp.disturbance.as_slice() != live.model.disturbance_amplitudes() {
            live.model.set_disturbance_amplitudes(&cp.disturbance);
        }
        for j in 0..nf {
            controls.bufs[j].advance_to(first);
        }
    }
    let mut alive: Vec<Liveness> = (0..nf)
        .map(|_| {
            if waits {
                Liveness::always_waited(timing.absent_after)
            } else {
                Liveness::new(timing.absent_after)
            }
        })
        .collect();
    let mut outages: Vec<Outage> = Vec::new();
    let came_back = |outages: &mut Vec<Outage>, j: usize, k: u64| {
        if let Some(o) = outages
            .iter_mut()
            .rev()
            .find(|o| o.follower == j && o.end_step.is_none())
        {
            o.end_step = Some(k);
            o.seconds = Some(o.since.elapsed().as_secs_f64());
        }
    };
    let went_absent = |outages: &mut Vec<Outage>, j: usize, k: u64| {
        outages.push(Outage {
            follower: j,
            step: k,
            since: std::time::Instant::now(),
            end_step: None,
            seconds: None,
        });
        tracing::warn!(
            step = k,
            follower = j + 1,
            misses_in_row = timing.absent_after,
            "follower absent: {}",
            match timing.on_absent {
                OnAbsent::Wait => "simulated time stops until it is back",
                OnAbsent::Hold => "not waiting for it, its last control held until it is back",
                OnAbsent::Zero => "not waiting for it, u = 0 until it is back",
            }
        );
    };
    let mut stats = StepStats::new(vec!["step", "meas_pub_ns", "controls_done_ns"], last);
    for k in first..=last {
        live.refresh();
        check(sc, k, &x)?;
        if let Some(c) = checkpoint {
            Checkpoint {
                step: k,
                x: x.clone(),
                held: controls.held.clone(),
                disturbance: live.model.disturbance_amplitudes().to_vec(),
                deadline_misses: misses.clone(),
            }
            .write(&c.path)?;
        }
        io.publish(sc, k, &x, k % every == 0 || k == last || k == first)?;
        if k == first {
            io.first_acked(timing.observer_wait()).await;
        }
        if let Some(p) = progress {
            if k % every == 0 || k == last {
                write_progress(p, k);
            }
        }
        let published = wall_ns();
        let began = Instant::now();
        let mut deadline = began + timing.deadline();
        // absent followers are not waited for (unless on_absent = "wait"), but what they send is
        // taken
        while !(0..nf).all(|j| !alive[j].wait_for() || controls.bufs[j].is_ready(k)) {
            match next_before(merged, deadline).await? {
                Some(item) => {
                    if let Some(j) = controls.receive(item, &mut alive, k) {
                        came_back(&mut outages, j, k);
                    }
                }
                None if !waits => break,
                None => {
                    // on_absent = "wait": a deadline without the control counts a miss; time
                    // stands still until it comes or the absent time-out ends the run
                    let late: Vec<usize> = (0..nf).filter(|&j| !controls.bufs[j].is_ready(k)).collect();
                    for &j in &late {
                        misses[j] += 1;
                        if alive[j].missed() == Change::WentAbsent {
                            went_absent(&mut outages, j, k);
                        } else if !alive[j].is_absent() {
                            tracing::warn!(step = k, follower = j + 1, "deadline: no control yet, waiting");
                        }
                    }
                    // a restarted follower (or the neighbours it needs) missed this step's
                    // messages: say the step again (who has answered it answers again)
                    io.publish(sc, k, &x, true)?;
                    if began.elapsed() >= timing.absent_timeout() {
                        let who: Vec<String> = late.iter().map(|j| topics::follower_node(*j as u32 + 1)).collect();
                        return Err(RunError::PeerAbsent(format!(
                            "no control from {} for step {k} within timing.absent_timeout_s = {} s \
                             (timing.on_absent = \"wait\"): giving up",
                            who.join(", "),
                            timing.absent_timeout_s
                        )));
                    }
                    deadline += timing.deadline();
                }
            }
        }
        // what has already arrived from anyone (absent ones included), without waiting
        drain_ready(merged, |item| {
            if let Some(j) = controls.receive(item, &mut alive, k) {
                came_back(&mut outages, j, k);
            }
        });
        for j in 0..nf {
            match controls.bufs[j].take(k) {
                Some(v) => {
                    u[j] = v;
                    controls.held[j] = v;
                }
                None => {
                    misses[j] += 1;
                    let was_absent = alive[j].is_absent();
                    if alive[j].missed() == Change::WentAbsent {
                        went_absent(&mut outages, j, k);
                    }
                    // hold through single misses; an absent follower's actuator is released under
                    // on_absent = "zero"
                    u[j] = if alive[j].is_absent() && timing.on_absent == OnAbsent::Zero {
                        0.0
                    } else {
                        controls.held[j]
                    };
                    if !was_absent {
                        tracing::warn!(step = k, follower = j + 1, u = u[j], "deadline: no control");
                    }
                }
            }
            controls.bufs[j].advance_to(k + 1);
        }
        stats.push(&[k as i64, published, wall_ns()]);
        if k == last {
            break;
        }
        live.model.rk4_step_all(timing.t(k), timing.dt, &mut x, &u);
    }
    let counts: Vec<u32> = alive.iter().map(|l| l.outages).collect();
    tracing::info!(steps = last + 1, deadline_misses = ?misses, outages = ?counts, on_absent = timing.on_absent.as_str(), "plant done");
    let outages: Vec<serde_json::Value> = outages
        .iter()
        .map(|o| {
            serde_json::json!({
                "follower": o.follower + 1,
                "from_step": o.step,
                "back_at_step": o.end_step,
                "seconds": o.seconds.unwrap_or_else(|| o.since.elapsed().as_secs_f64()),
            })
        })
        .collect();
    mas_node::report::append(
        topics::PLANT_NODE.trim_start_matches('/'),
        &serde_json::json!({
            "on_absent": timing.on_absent.as_str(),
            "resumed_from_step": checkpoint.filter(|c| c.resume).map(|_| first),
            "deadline_misses": misses,
            "outages": outages,
            "publish": io.outlet.to_json(),
            "writers": prov.report(),
        }),
    );
    stats.write_to(stats_path)
}
