//! Follower j's in-links at one step (DESIGN §4): what each delivers, what a link that delivers
//! nothing falls back to under the link policy, and the controller [`Inputs`] they make. The
//! in-process simulator and the follower node (lockstep and real time) resolve links here; they
//! differ only in where an [`Arrival`] comes from.
//!
//! Layer: control (imports `control::controller` and `control::faults`).

use crate::control::controller::{FollowerController, Inputs};
use crate::control::faults::LinkPolicy;
use crate::control::graph::Graph;

/// What one in-link offers at a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Arrival<'a> {
    /// The source's state of step s (s < k on a delayed link).
    Delivered(u64, &'a [f64]),
    /// Wanted, but not there: late, or nothing received yet.
    Missing,
    /// Down: a scheduled drop or loss, or the run-time `dropped_links` parameter.
    Down,
}

/// The sources of one step's in-links by outcome, as agent ids (0 = leader, k = follower k).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Resolved {
    pub used: Vec<u32>,
    pub down: Vec<u32>,
    pub missing: Vec<u32>,
}

/// Follower j's in-links, neighbours in [`crate::control::controller::FollowerController::neighbours`]
/// order, then the leader when b_j > 0, with the inputs of the last step resolved.
#[derive(Clone, Debug)]
pub struct InLinks {
    n: usize,
    /// Agent id of each link's source.
    sources: Vec<u32>,
    hears_leader: bool,
    /// The last value each link delivered, (step, x): what `hold` uses while it delivers nothing.
    pub held: Vec<Option<(u64, Vec<f64>)>>,
    neighbours: Vec<f64>,
    active: Vec<bool>,
    leader: Vec<f64>,
    leader_active: bool,
}

impl InLinks {
    /// `neighbours` as (follower index 0-based, weight).
    pub fn new(neighbours: &[(usize, f64)], hears_leader: bool, n: usize) -> Self {
        let sources: Vec<u32> = neighbours
            .iter()
            .map(|(k, _)| *k as u32 + 1)
            .chain(hears_leader.then_some(0))
            .collect();
        InLinks {
            n,
            held: vec![None; sources.len()],
            sources,
            hears_leader,
            neighbours: vec![0.0; neighbours.len() * n],
            active: vec![false; neighbours.len()],
            leader: vec![0.0; n.max(2)],
            leader_active: false,
        }
    }

    /// Follower j's controller and in-links on graph `g` (a switch): a link both graphs have
    /// keeps the value it last delivered, a new one has none yet.
    pub fn rewire(&mut self, ctrl: &mut FollowerController, g: &Graph, j: usize) {
        ctrl.config.rewire(g, j);
        let mut next = InLinks::new(ctrl.neighbours(), g.b[j] > 0.0, self.n);
        for (i, src) in next.sources.iter().enumerate() {
            if let Some(o) = self.sources.iter().position(|s| s == src) {
                next.held[i] = self.held[o].take();
            }
        }
        *self = next;
    }

    /// Agent ids of the links' sources, in link order.
    pub fn sources(&self) -> &[u32] {
        &self.sources
    }

    /// Resolves every link of step k from `offer(link index, source)`: a delivered state is used
    /// and held; a missing or down link falls back per `policy` on the value it last delivered
    /// (left out, `active` false, when the policy or the lack of one says so).
    pub fn resolve<'a>(&mut self, policy: LinkPolicy, offer: impl FnMut(usize, u32) -> Arrival<'a>) -> Resolved {
        let mut r = Resolved::default();
        self.resolve_into(policy, offer, &mut r);
        r
    }

    /// [`Self::resolve`] into `r` (cleared first): no allocation once `r` has room, for the
    /// simulator's inner loop (an allocation per follower and step cost 7 % of `mas simulate`).
    pub fn resolve_into<'a>(
        &mut self,
        policy: LinkPolicy,
        mut offer: impl FnMut(usize, u32) -> Arrival<'a>,
        r: &mut Resolved,
    ) {
        let n = self.n;
        r.used.clear();
        r.down.clear();
        r.missing.clear();
        let m_count = self.active.len();
        for i in 0..self.sources.len() {
            let src = self.sources[i];
            let value: Option<&[f64]> = match offer(i, src) {
                Arrival::Delivered(s, v) => {
                    match &mut self.held[i] {
                        Some((hs, hv)) if hv.len() == v.len() => {
                            *hs = s;
                            hv.copy_from_slice(v);
                        }
                        h => *h = Some((s, v.to_vec())),
                    }
                    r.used.push(src);
                    Some(v)
                }
                o => {
                    (if o == Arrival::Down {
                        &mut r.down
                    } else {
                        &mut r.missing
                    })
                    .push(src);
                    policy.fallback(self.held[i].as_ref().map(|(_, x)| x.as_slice()))
                }
            };
            if i < m_count {
                self.active[i] = value.is_some();
                if let Some(v) = value {
                    self.neighbours[i * n..i * n + n].copy_from_slice(&v[..n]);
                }
            } else {
                self.leader_active = value.is_some();
                if let Some(v) = value {
                    self.leader[..n].copy_from_slice(&v[..n]);
                }
            }
        }
    }

    /// Whether the link of this index takes part in the last resolved step.
    pub fn is_active(&self, i: usize) -> bool {
        if i < self.active.len() {
            self.active[i]
        } else {
            self.hears_leader && self.leader_active
        }
    }

    /// The controller inputs of the last resolved step with own state `x`.
    pub fn inputs<'a>(&'a self, x: &'a [f64]) -> Inputs<'a> {
        Inputs {
            x,
            neighbours: &self.neighbours,
            active: &self.active,
            leader: &self.leader,
            leader_active: self.leader_active,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delivered_is_used_and_held_missing_and_down_fall_back_per_policy() {
        // follower 3 hears follower 2 and the leader, n = 2
        let mut l = InLinks::new(&[(1, 1.0)], true, 2);
        assert_eq!(l.sources(), &[2, 0]);
        let (a, b) = ([1.0, 2.0], [3.0, 4.0]);
        let r = l.resolve(LinkPolicy::Hold, |i, _| {
            Arrival::Delivered(5, if i == 0 { &a } else { &b })
        });
        assert_eq!(r.used, vec![2, 0]);
        let i = l.inputs(&[0.0, 0.0]);
        assert_eq!(
            (i.neighbours, i.active, &i.leader[..2], i.leader_active),
            (&a[..], &[true][..], &b[..], true)
        );
        assert_eq!(l.held, vec![Some((5, a.to_vec())), Some((5, b.to_vec()))]);

        let r = l.resolve(
            LinkPolicy::Hold,
            |i, _| if i == 0 { Arrival::Down } else { Arrival::Missing },
        );
        assert_eq!((r.used, r.down, r.missing), (vec![], vec![2], vec![0]));
        let i = l.inputs(&[0.0, 0.0]);
        assert_eq!(
            (i.neighbours, i.active, i.leader_active),
            (&a[..], &[true][..], true),
            "held"
        );

        let r = l.resolve(LinkPolicy::Disconnect, |_, _| Arrival::Down);
        assert_eq!(r.down, vec![2, 0]);
        let i = l.inputs(&[0.0, 0.0]);
        assert_eq!((i.active, i.leader_active), (&[false][..], false), "left out");
        assert!(!l.is_active(0) && !l.is_active(1));

        // nothing ever delivered: hold has nothing to hold
        let mut l = InLinks::new(&[(0, 1.0)], false, 2);
        l.resolve(LinkPolicy::Hold, |_, _| Arrival::Missing);
        assert_eq!(l.inputs(&[0.0, 0.0]).active, &[false]);
        assert!(!l.is_active(1), "no leader link");
    }

    #[test]
    fn rewiring_keeps_what_a_kept_link_last_delivered() {
        use crate::control::fuzzy::FuzzyBasis;
        use crate::control::law::{LawKind, LawParams};
        // follower 3 (j = 2) hears 2 and the leader, then 1 and 2
        let g0 = Graph::from_rows(&[vec![0., 0., 0.], vec![0., 0., 0.], vec![0., 1., 0.]], &[1., 1., 1.]).unwrap();
        let g1 = Graph::from_rows(&[vec![0., 0., 0.], vec![0., 0., 0.], vec![2., 1., 0.]], &[1., 1., 0.]).unwrap();
        let mut ctrl = FollowerController::new(crate::control::controller::ControllerConfig {
            law: LawParams::new(LawKind::Proposed, 2.0, 16.0 / 121.0, 2, 0.01, 100.0, None),
            fuzzy: FuzzyBasis::new(-5.0, 5.0, 11, 2.0),
            n: 2,
            neighbours: g0.in_neighbours(2),
            b: g0.b[2],
            chi_hat0: 0.0,
        });
        let mut l = InLinks::new(ctrl.neighbours(), true, 2);
        let (x2, x0) = ([1.0, 2.0], [3.0, 4.0]);
        l.resolve(LinkPolicy::Hold, |i, _| {
            Arrival::Delivered(7, if i == 0 { &x2 } else { &x0 })
        });
        l.rewire(&mut ctrl, &g1, 2);
        assert_eq!(l.sources(), &[1, 2]);
        assert_eq!(ctrl.neighbours(), &[(0, 2.0), (1, 1.0)]);
        assert_eq!(ctrl.config.b, 0.0);
        assert_eq!(
            l.held,
            vec![None, Some((7, x2.to_vec()))],
            "2's value kept, 1 has none yet"
        );
        l.resolve(LinkPolicy::Hold, |_, _| Arrival::Missing);
        let i = l.inputs(&[0.0, 0.0]);
        assert_eq!((i.active, &i.neighbours[2..]), (&[false, true][..], &x2[..]));
        assert!(!i.leader_active);
    }
}
