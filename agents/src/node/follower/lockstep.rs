//! Follower j in lockstep: one step per measurement of the plant (the clock master), in-links
//! waited for up to the deadline.
//!
//! Layer: node.

use crate::control::links::{Arrival, InLinks, Resolved};
use crate::node::params::LinkPolicy;
use crate::node::{wall_ns, StepStats};
use mas_msgs::lockstep::Change;
use mas_msgs::{topics, AgentState, Control, ControllerState};
use mas_node::runtime::{drain_ready, next_before};
use mas_node::RunError;
use std::time::Duration;
use tokio::time::Instant;

use super::inbox::{dispatch, Inbox, Src};
use super::Follower;

/// A follower this many steps behind the plant or less integrates over the gap; further behind
/// it re-initialises its filter and estimates as a restarted one does.
pub const MAX_CATCH_UP: u64 = 20;

/// How long a follower left far behind reads its backlog before it picks the current step.
pub const RESYNC: Duration = Duration::from_millis(50);

/// Lockstep: resolves step k's in-links as `wants` says (see [`Inbox::wants`]). A wanted state
/// that did not arrive in time counts a deadline miss and, like a link that is down, falls back
/// per the policy.
fn lockstep_links(
    inbox: &mut Inbox,
    links: &mut InLinks,
    wants: &[(u32, Option<u64>)],
    policy: LinkPolicy,
    k: u64,
    misses: &mut u64,
) -> Resolved {
    for &(a, w) in wants {
        let Some(ch) = inbox.channel(Src::Link(a)) else {
            continue;
        };
        if w.is_some_and(|s| !ch.buf.is_ready(s)) {
            *misses += 1;
            if ch.alive.missed() == Change::WentAbsent {
                tracing::warn!(
                    step = k,
                    from = ch.agent,
                    "source absent: not waiting for it until it sends again"
                );
            }
        }
    }
    let ib = &*inbox;
    let r = links.resolve(policy, |i, src| match (wants[i].1, ib.link(src)) {
        (None, _) => Arrival::Down,
        (Some(s), Some(ch)) => ch.buf.peek(s).map_or(Arrival::Missing, |v| Arrival::Delivered(s, v)),
        (Some(_), None) => Arrival::Missing,
    });
    for (i, &src) in links.sources().iter().enumerate() {
        let Some(ch) = inbox.link(src) else { continue };
        if r.missing.contains(&src) && !ch.alive.is_absent() {
            tracing::warn!(
                step = k,
                from = src,
                "deadline: no state, {}",
                if links.is_active(i) {
                    "holding the last one"
                } else {
                    "link left out"
                }
            );
        }
    }
    r
}

/// Follower j after answering step `step`: what a restarted follower resumes from
/// (`follower --checkpoint FILE --resume`), written before its control of that step goes out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FollowerCheckpoint {
    pub step: u64,
    pub memory: crate::control::controller::ControllerMemory,
    /// The last value of each in-link (neighbours in order, then the leader): what `hold` uses.
    pub held: Vec<Option<(u64, Vec<f64>)>>,
    pub deadline_misses: u64,
    pub state: AgentState,
    pub control: Control,
    pub controller_state: ControllerState,
}

/// Runs the lockstep loop until the run's last step.
pub(super) async fn run(
    f: &mut Follower<'_, '_>,
    checkpoint: Option<&crate::node::Checkpointing>,
) -> Result<(), RunError> {
    let (sc, ctrl, inbox, w, p, live, stats_path) = f.parts();
    let timing = &sc.timing;
    let n = sc.n;
    let last = timing.steps();
    let mut stats = StepStats::new(
        vec![
            "step",
            "meas_recv_ns",
            "state_pub_ns",
            "inputs_ready_ns",
            "control_pub_ns",
        ],
        last,
    );
    let mut links = InLinks::new(ctrl.neighbours(), sc.graph.b[w.j] > 0.0, n);
    let mut misses = 0u64;
    let waits = timing.waits_for_absent();
    inbox.set_absent_after(timing.absent_after, waits);
    // Without the plant (the clock master) there is no step to compute: wait this long for it.
    let gone = timing.silence_limit(
        Duration::from_secs_f64((timing.deadline_ms / 1e3 * 20.0).max(10.0)) + timing.discovery_timeout(),
    );
    let mut pos: Option<u64> = None; // the last measurement step consumed
    let mut computed: Option<u64> = None; // the last step computed
    let mut stale_skipped = 0u64;
    let mut resynced = false;
    let mut steps_done = 0u64;
    if let Some(c) = checkpoint.filter(|c| c.resume) {
        let cp: FollowerCheckpoint = crate::node::read_checkpoint(&c.path)?;
        let bad = |e: String| RunError::Input(format!("checkpoint {}: {e}", c.path.display()));
        ctrl.restore(&cp.memory).map_err(bad)?;
        w.follow_graph(sc, cp.step, inbox, ctrl, &mut links)?;
        let count = links.sources().len();
        if cp.held.len() != count || cp.state.agent != p.agent || cp.control.agent != p.agent {
            return Err(bad(format!("held: expected {count} in-links of follower {}", p.agent)));
        }
        links.held = cp.held;
        misses = cp.deadline_misses;
        pos = Some(cp.step);
        computed = Some(cp.step);
        inbox.advance_past(cp.step);
        tracing::warn!(
            step = cp.step,
            "resuming from the checkpoint {}: step {} was answered",
            c.path.display(),
            cp.step
        );
        // the previous incarnation may have died before all of step k went out: send it again
        // (receivers drop what they already have)
        p.last_state = Some(cp.state.clone());
        p.outlet
            .publish(p.state, &topics::follower_state(p.agent), cp.state, p.on_full)?;
        p.send(cp.control, cp.controller_state)?;
    }
    loop {
        live.refresh(w.node(), sc, ctrl);
        // 1. own measurement of the next step: the first one says where the run is
        let want = pos.map_or(0, |k| k + 1);
        let mut waited = Duration::ZERO;
        while inbox.newest_measurement().is_none_or(|s| s < want) {
            let deadline = Instant::now() + timing.deadline();
            match next_before(w.merged(), deadline).await? {
                Some(item) => {
                    dispatch(inbox, item, false);
                    if let Some(r) = inbox.meas_repeat.take() {
                        if Some(r) == computed {
                            p.repeat_step(r)?;
                        }
                    }
                }
                None => {
                    waited += timing.deadline();
                    if pos.is_some() {
                        misses += 1;
                        tracing::warn!(step = want, "deadline: no measurement from /plant yet, waiting");
                    }
                    if waited >= gone {
                        return Err(RunError::PeerAbsent(format!(
                            "no measurement from {} for {:.1} s while waiting for step {want}: the plant is gone",
                            topics::PLANT_NODE,
                            waited.as_secs_f64()
                        )));
                    }
                }
            }
        }
        drain_ready(w.merged(), |item| {
            dispatch(inbox, item, false);
        });
        // measurement s exists only once the plant has finished step s-1, so the newest one is
        // where the run is; and one that waited longer than the deadline to reach us is of no use
        // (the plant has given up on that step): a stopped or starved follower skips its backlog
        let s = inbox.newest_measurement().unwrap_or(want);
        pos = Some(s);
        // (under on_absent = "wait" the plant waits for us: nothing is ever skipped)
        if !waits && inbox.meas_age_ns > timing.deadline().as_nanos() as i64 && s < last {
            stale_skipped += s + 1 - want;
            inbox.advance_past(s);
            continue;
        }
        if stale_skipped > 0 {
            tracing::warn!(
                skipped = stale_skipped,
                step = s,
                "skipped measurements older than the deadline"
            );
            stale_skipped = 0;
        }
        match computed {
            Some(c) if s <= c + 1 => {}
            Some(c) if s <= c + 1 + MAX_CATCH_UP => {
                // a few steps behind (a slow step): integrate the filter and estimates over the gap
                ctrl.advance(timing.dt * (s - c - 1) as f64);
                tracing::warn!(
                    step = s,
                    skipped = s - c - 1,
                    "the plant went on without us: catching up"
                );
            }
            None if s == 0 => {}
            Some(_) if !resynced => {
                // left far behind (stopped, starved): what arrives first is our own backlog; read
                // it for a moment, then take the newest measurement
                let until = Instant::now() + RESYNC;
                while let Some(item) = next_before(w.merged(), until).await? {
                    dispatch(inbox, item, false);
                }
                resynced = true;
                inbox.advance_past(s);
                continue;
            }
            _ => {
                // joined late (a restart) or left far behind (paused): start afresh at the plant's step
                ctrl.reset();
                tracing::warn!(
                    step = s,
                    behind = computed.map_or(s, |c| s - c - 1),
                    "joined the run at step {s} (t = {} s): filter and estimates initialised here",
                    timing.t(s)
                );
            }
        }
        inbox.advance_to(s);
        computed = Some(s);
        resynced = false;
        w.follow_graph(sc, s, inbox, ctrl, &mut links)?;

        let k_now = s;
        let t = timing.t(k_now);
        let meas_recv = wall_ns();
        let Some(x) = inbox.meas.buf.take(k_now) else {
            return Err(RunError::Internal(format!(
                "measurement of step {k_now} vanished from its buffer"
            )));
        };
        inbox.meas.newest = Some((k_now, x.clone()));
        p.state(k_now, t, &x)?;
        let state_pub = wall_ns();
        // 2. in-neighbours and leader for step k (absent sources are not waited for)
        let began = Instant::now();
        let mut deadline = began + timing.deadline();
        let wants = Inbox::wants(links.sources(), &sc.faults, p.agent, k_now, t, &live.links.dropped);
        while !inbox.inputs_ready(&wants) {
            match next_before(w.merged(), deadline).await? {
                Some(item) => {
                    dispatch(inbox, item, false);
                }
                None if !waits => break,
                None => {
                    // on_absent = "wait": count the miss, keep waiting up to the absent time-out
                    let late = inbox.note_deadline(&wants, k_now);
                    misses += late.len() as u64;
                    if began.elapsed() >= timing.absent_timeout() {
                        return Err(RunError::PeerAbsent(format!(
                            "no state from agent(s) {late:?} for step {k_now} within timing.absent_timeout_s = {} s \
                             (timing.on_absent = \"wait\"): giving up",
                            timing.absent_timeout_s
                        )));
                    }
                    deadline += timing.deadline();
                }
            }
        }
        drain_ready(w.merged(), |item| {
            dispatch(inbox, item, false);
        });
        let inputs_ready = wall_ns();
        let r = lockstep_links(inbox, &mut links, &wants, live.links.policy, k_now, &mut misses);
        let s = ctrl.step(&links.inputs(&x));
        let (control, cs) = p.messages(k_now, t, s, r.used, r.down, misses);
        // advance changes the filters and estimates only, not the signals just computed
        ctrl.advance(timing.dt);
        if let Some(c) = checkpoint {
            let st = p.last_state.clone().filter(|m| m.step == k_now);
            crate::node::write_checkpoint(
                &c.path,
                &FollowerCheckpoint {
                    step: k_now,
                    memory: ctrl.memory(),
                    held: links.held.clone(),
                    deadline_misses: misses,
                    state: st.ok_or_else(|| RunError::Internal("no state message of this step".into()))?,
                    control: control.clone(),
                    controller_state: cs.clone(),
                },
            )?;
        }
        p.send(control, cs)?;
        let control_pub = wall_ns();
        inbox.advance_past(k_now);
        stats.push(&[k_now as i64, meas_recv, state_pub, inputs_ready, control_pub]);
        steps_done += 1;
        if k_now >= last {
            break;
        }
    }
    tracing::info!(steps = steps_done, deadline_misses = misses, "follower done");
    stats.write_to(stats_path)
}
