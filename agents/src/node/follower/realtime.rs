//! Follower j in real time: answers the newest measurement on the newest in-link states.
//!
//! Layer: node.

use crate::control::faults::{Fate, FaultPlan};
use crate::control::links::{Arrival, InLinks, Resolved};
use crate::node::{latency_ns, wall_ns, StepStats};
use futures::stream::StreamExt;
use futures::FutureExt;
use mas_msgs::ControllerState;
use mas_node::exit::{Closed, RunError};
use std::time::Duration;

use super::inbox::{dispatch, Item};
use super::{Follower, Links};
use crate::protocol::follower::{Inbox, Src};

/// Real time: resolves follower `me`'s in-links at its measurement step k (time t) on the newest
/// state received, or for a link delayed by m steps the newest one of step <= k - m; a link that
/// is down (run-time `dropped_links`, or a scheduled drop or loss) falls back per the policy on
/// the value it last delivered, so what still arrives on it changes nothing. Returns the
/// resolution and the oldest input's age in steps.
fn realtime_links(
    inbox: &Inbox,
    links: &mut InLinks,
    plan: &FaultPlan,
    me: u32,
    live: &Links,
    (k, t): (u64, f64),
) -> (Resolved, u64) {
    let mut age = 0u64;
    let r = links.resolve(live.policy, |_, src| {
        let fate = if live.dropped.contains(&src) {
            Fate::Lost
        } else {
            plan.fate(src, me, k, t)
        };
        let (Fate::Deliver(s), Some(ch)) = (fate, inbox.link(src)) else {
            return Arrival::Down;
        };
        let v = if s >= k {
            ch.newest.as_ref()
        } else {
            ch.recent.iter().rev().find(|(st, _)| *st <= s).or(ch.recent.front())
        };
        match v {
            Some((st, x)) => {
                age = age.max(k.saturating_sub(*st));
                Arrival::Delivered(*st, x)
            }
            None => Arrival::Missing,
        }
    });
    (r, age)
}

/// Runs the real-time loop until the plant stops.
pub(super) async fn run(f: &mut Follower<'_, '_>) -> Result<(), RunError> {
    let (sc, ctrl, inbox, w, p, live, stats_path) = f.parts();
    let timing = &sc.timing;
    let n = sc.n;
    let last = timing.steps();
    let mut stats = StepStats::new(
        vec!["step", "meas_latency_ns", "compute_ns", "max_input_age_steps"],
        last,
    );
    let mut links = InLinks::new(ctrl.neighbours(), sc.graph.b[w.j] > 0.0, n);
    let mut prev: Option<u64> = None;
    let mut prev_x = vec![0.0; n];
    let mut prev_r = Resolved::default();
    // steps overtaken by a newer measurement (their deadline passed unanswered)
    let mut skipped = 0u64;
    // the measurements of one wake-up, and the controller states of the steps skipped
    let mut queued: Vec<(u64, Vec<f64>)> = Vec::new();
    let mut late: Vec<ControllerState> = Vec::new();
    let idle = Duration::from_secs_f64((timing.dt * 200.0).max(2.0));
    loop {
        let item = match tokio::time::timeout(idle, w.merged().next()).await {
            Ok(Some(item)) => item,
            Ok(None) => return Err(Closed.into()),
            Err(_) if prev.is_some() => {
                tracing::info!(last_step = ?prev, "no measurement for {:.1} s: the plant has stopped", idle.as_secs_f64());
                break;
            }
            Err(_) => continue,
        };
        let latency = match &item.1 {
            Ok((_, info)) => latency_ns(info).unwrap_or(0),
            Err(_) => 0,
        };
        // the plant sends measurement 0 again until it has our control of it (best effort may
        // lose either): answer it again
        if let (Src::Meas, Ok((m, _))) = (&item.0, &item.1) {
            if prev == Some(m.step) {
                p.repeat_step(m.step)?;
                continue;
            }
        }
        let mut note = |item: &Item| {
            if let (Src::Meas, Ok((m, _))) = (&item.0, &item.1) {
                queued.push((m.step, m.x.clone()));
            }
        };
        note(&item);
        if dispatch(inbox, item, true) != Some(Src::Meas) {
            queued.clear();
            continue;
        }
        // the newest measurement is the one to answer: those queued behind it are already late
        while let Some(Some(more)) = w.merged().next().now_or_never() {
            note(&more);
            dispatch(inbox, more, true);
        }
        let started = wall_ns();
        let Some((k, x)) = inbox.meas.newest.clone() else {
            continue;
        };
        if let Some(kp) = prev {
            ctrl.advance(timing.dt);
            // steps not seen (lost, or overtaken by a newer measurement) run on the inputs last
            // had, one dt each: one Euler step over the gap makes the command filter unstable
            // once dt * gap * varpi > 2 (20 steps in the paper's example)
            // (each a missed deadline: its controller state is published, for the record,
            // its control is not, as it is late)
            // (on its own measurement when it came, overtaken, else on the last one)
            for s in kp + 1..k {
                let xs = queued.iter().find(|(q, _)| *q == s).map_or(&prev_x, |(_, x)| x);
                let sig = ctrl.step(&links.inputs(xs));
                skipped += 1;
                late.push(
                    p.messages(s, timing.t(s), sig, prev_r.used.clone(), prev_r.down.clone(), skipped)
                        .1,
                );
                ctrl.advance(timing.dt);
            }
        }
        live.refresh(w.node(), sc, ctrl);
        w.follow_graph(sc, k, inbox, ctrl, &mut links)?;
        let (r, max_age) = realtime_links(inbox, &mut links, &sc.faults, p.agent, &live.links, (k, timing.t(k)));
        let s = ctrl.step(&links.inputs(&x));
        let (c, cs) = p.messages(k, timing.t(k), s, r.used.clone(), r.down.clone(), skipped);
        prev_r = r;
        p.send(c, cs)?;
        // the state after the control: the plant waits for the control, the neighbours take
        // whatever state is newest when their own measurement comes
        p.state(k, timing.t(k), &x)?;
        // the skipped steps' controller states after the control that counts
        for cs in late.drain(..) {
            p.controller_state(cs)?;
        }
        queued.clear();
        stats.push(&[k as i64, latency, wall_ns() - started, max_age as i64]);
        prev = Some(k);
        prev_x = x;
        if k >= last {
            break;
        }
    }
    tracing::info!(last_step = ?prev, "follower done (real time)");
    stats.write_to(stats_path)
}
