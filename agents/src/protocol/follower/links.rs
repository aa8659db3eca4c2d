//! Step k's in-links: what each wanted source delivered and the deadline misses (lockstep),
//! the newest states (real time), the graph a switching run is on, and the messages the
//! step's answer makes.
//!
//! Layer: protocol.

use super::inbox::{Inbox, Src};
use super::{ahead, Links};
use crate::control::controller::{FollowerController, Signals};
use crate::control::faults::{Fate, FaultPlan, LinkPolicy};
use crate::control::links::{Arrival, InLinks, Resolved};
use crate::scenario::Scenario;
use mas_msgs::lockstep::Change;
use mas_msgs::{Control, ControllerState, Time};

/// Resolves step k's in-links as `wants` says (see [`Inbox::wants`]). A wanted state that did
/// not arrive in time counts a deadline miss and, like a link that is down, falls back per the
/// policy.
pub(super) fn lockstep_links(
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

/// Real time: resolves follower `me`'s in-links at its measurement step k (time t) on the newest
/// state received, or for a link delayed by m steps the newest one of step <= k - m; a link that
/// is down (run-time `dropped_links`, or a scheduled drop or loss) falls back per the policy on
/// the value it last delivered, so what still arrives on it changes nothing. Returns the
/// resolution and the oldest input's age in steps.
pub(super) fn realtime_links(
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

/// Before step k, on a switching graph: the inbox's channels for the sources of steps
/// k..=k+ahead (new ones [`super::AHEAD_S`] early, old ones dropped at the switch; with `keep`, none
/// dropped) and the controller and in-links on step k's graph (`interval` is the one they are
/// on). Returns the sources to subscribe to and to drop.
#[allow(clippy::too_many_arguments)]
pub fn follow_graph(
    sc: &Scenario,
    j: usize,
    keep: bool,
    k: u64,
    inbox: &mut Inbox,
    interval: &mut usize,
    ctrl: &mut FollowerController,
    links: &mut InLinks,
) -> (Vec<u32>, Vec<u32>) {
    let g = &sc.graphs;
    if !g.switches() {
        return (Vec::new(), Vec::new());
    }
    let mut sources = g.sources(j, k, ahead(sc.dt));
    if keep {
        let kept: Vec<u32> = inbox
            .links
            .iter()
            .map(|c| c.agent)
            .filter(|a| !sources.contains(a))
            .collect();
        sources.extend(kept);
    }
    let (added, removed) = inbox.set_sources(&sources, k);
    if !added.is_empty() || !removed.is_empty() {
        tracing::info!(step = k, subscribed = ?added, dropped = ?removed, "the graph switches: in-links follow");
    }
    let i = g.interval(k);
    if i != *interval {
        *interval = i;
        links.rewire(ctrl, &g.graphs[i], j);
    }
    (added, removed)
}

/// Follower j's control and controller state of step k.
pub fn messages(agent: u32, k: u64, t: f64, s: &Signals, r: Resolved, misses: u64) -> (Control, ControllerState) {
    let stamp = Time::from_secs_f64_clamped(t);
    let c = Control {
        stamp,
        step: k,
        agent,
        u: s.u,
    };
    let cs = ControllerState {
        stamp,
        step: k,
        agent,
        z: s.z.clone(),
        alpha: s.alpha.clone(),
        zeta: s.zeta.clone(),
        chi_hat: s.chi_hat.clone(),
        u: s.u,
        active_links: r.used,
        dropped_links: r.down,
        deadline_misses: misses,
    };
    (c, cs)
}
