//! Step k's in-links in lockstep: what each wanted source delivered, and the deadline misses.
//!
//! Layer: protocol.

use super::inbox::{Inbox, Src};
use crate::control::faults::LinkPolicy;
use crate::control::links::{Arrival, InLinks, Resolved};
use mas_msgs::lockstep::Change;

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
