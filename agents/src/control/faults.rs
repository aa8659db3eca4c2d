//! Scheduled link faults (DESIGN §4): for a directed edge k -> j (k = 0 is the leader), drop it
//! on [from, until), lose each of its messages with probability p (seeded, so a faulted
//! lockstep run and its in-process twin lose the same steps), or delay it by m steps. Pure: the
//! follower node and the in-process simulator ask the same [`FaultPlan`].

use crate::control::graph::Graph;
use crate::error::FieldError;
use serde::{Deserialize, Serialize};

/// What a follower does with an in-link that delivers nothing this step (DESIGN §4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkPolicy {
    /// Use the last value the link delivered.
    #[default]
    Hold,
    /// Remove the edge from z_{j,1} and d_j until it returns.
    Disconnect,
}

impl LinkPolicy {
    pub fn parse(s: &str) -> Result<LinkPolicy, String> {
        match s {
            "hold" => Ok(LinkPolicy::Hold),
            "disconnect" => Ok(LinkPolicy::Disconnect),
            _ => Err(format!("link_policy must be \"hold\" or \"disconnect\", got \"{s}\"")),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            LinkPolicy::Hold => "hold",
            LinkPolicy::Disconnect => "disconnect",
        }
    }

    /// What a link that did not deliver contributes: the held value under `hold`, nothing (the
    /// edge leaves z_{j,1} and d_j) under `disconnect` or when nothing was ever received.
    pub fn fallback<'a>(&self, held: Option<&'a [f64]>) -> Option<&'a [f64]> {
        match self {
            LinkPolicy::Hold => held,
            LinkPolicy::Disconnect => None,
        }
    }
}

/// One `[[faults]]` table of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// "k->j": the link from source k (0 = leader) to follower j.
    pub link: String,
    /// Start of the fault window [s] (default 0).
    #[serde(default)]
    pub from: Option<f64>,
    /// End of the fault window [s], exclusive (default: the end of the run).
    #[serde(default)]
    pub until: Option<f64>,
    /// Lose each message in the window with this probability (instead of dropping them all).
    #[serde(default)]
    pub loss: Option<f64>,
    /// Seed of the loss draws.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Deliver step k - delay_steps at step k (instead of dropping).
    #[serde(default)]
    pub delay_steps: Option<u64>,
}

#[derive(Clone, Debug, PartialEq)]
enum Effect {
    Drop,
    Loss { p: f64, seed: u64 },
    Delay(u64),
}

#[derive(Clone, Debug, PartialEq)]
struct Fault {
    from: u32,
    to: u32,
    t0: f64,
    t1: f64,
    effect: Effect,
}

/// What happens to link k -> j at a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// The receiver uses the source's state of this step (the current one, or an older one
    /// when delayed).
    Deliver(u64),
    /// Nothing arrives this step: the receiver falls back per its link policy.
    Lost,
}

/// All scheduled faults of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultPlan {
    faults: Vec<Fault>,
}

fn parse_link(s: &str) -> Option<(u32, u32)> {
    let (a, b) = s.split_once("->")?;
    Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
}

impl FaultPlan {
    /// Validates `[[faults]]` against the graph; errors name `faults[i].<field>`.
    pub fn new(specs: &[FaultSpec], graph: &Graph) -> Result<FaultPlan, FieldError> {
        let n = graph.len() as u32;
        let mut faults = Vec::new();
        for (i, f) in specs.iter().enumerate() {
            let field = |name: &str| format!("faults[{i}].{name}");
            let (from, to) = parse_link(&f.link).ok_or_else(|| {
                FieldError::new(
                    field("link"),
                    format!("must be \"k->j\" (k = 0 for the leader), got \"{}\"", f.link),
                )
            })?;
            if to == 0 || to > n || from > n {
                return Err(FieldError::new(
                    field("link"),
                    format!(
                        "\"{}\": followers are 1..{n} and the leader is 0, and only followers receive",
                        f.link
                    ),
                ));
            }
            let exists = if from == 0 {
                graph.b[to as usize - 1] > 0.0
            } else {
                graph.a[(to as usize - 1, from as usize - 1)] > 0.0
            };
            if !exists {
                return Err(FieldError::new(
                    field("link"),
                    format!("\"{}\" is not an edge of the graph", f.link),
                ));
            }
            let t0 = f.from.unwrap_or(0.0);
            let t1 = f.until.unwrap_or(f64::INFINITY);
            if !t0.is_finite() || t0 < 0.0 || t1.is_nan() || t1 <= t0 {
                return Err(FieldError::new(
                    field("until"),
                    format!("the window must satisfy 0 <= from < until, got [{t0}, {t1})"),
                ));
            }
            let effect = match (f.loss, f.delay_steps) {
                (Some(_), Some(_)) => {
                    return Err(FieldError::new(
                        field("loss"),
                        "give either loss or delay_steps, not both (use two entries)",
                    ))
                }
                (Some(p), None) => {
                    if !(0.0..=1.0).contains(&p) {
                        return Err(FieldError::new(
                            field("loss"),
                            format!("must be a probability in [0, 1], got {p}"),
                        ));
                    }
                    Effect::Loss {
                        p,
                        seed: f.seed.unwrap_or(0),
                    }
                }
                (None, Some(m)) => {
                    if m == 0 || m > 100_000 {
                        return Err(FieldError::new(
                            field("delay_steps"),
                            format!("must be in 1..=100000, got {m}"),
                        ));
                    }
                    Effect::Delay(m)
                }
                (None, None) => {
                    if f.seed.is_some() {
                        return Err(FieldError::new(field("seed"), "only goes with loss"));
                    }
                    Effect::Drop
                }
            };
            faults.push(Fault {
                from,
                to,
                t0,
                t1,
                effect,
            });
        }
        Ok(FaultPlan { faults })
    }

    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Largest delay of any link into follower `to` (how much history it must keep).
    pub fn max_delay(&self, to: u32) -> u64 {
        self.faults
            .iter()
            .filter(|f| f.to == to)
            .map(|f| if let Effect::Delay(m) = f.effect { m } else { 0 })
            .max()
            .unwrap_or(0)
    }

    /// The fate of link `from -> to` at step k (time t = k dt).
    pub fn fate(&self, from: u32, to: u32, k: u64, t: f64) -> Fate {
        let mut source = k;
        for f in self
            .faults
            .iter()
            .filter(|f| f.from == from && f.to == to && t >= f.t0 && t < f.t1)
        {
            match f.effect {
                Effect::Drop => return Fate::Lost,
                Effect::Loss { p, seed } => {
                    if uniform(seed, from, to, k) < p {
                        return Fate::Lost;
                    }
                }
                Effect::Delay(m) => match source.checked_sub(m) {
                    Some(s) => source = s,
                    None => return Fate::Lost,
                },
            }
        }
        Fate::Deliver(source)
    }
}

/// A uniform number in [0, 1) that depends only on (seed, link, step).
fn uniform(seed: u64, from: u32, to: u32, k: u64) -> f64 {
    let mut z = seed ^ (u64::from(from) << 48) ^ (u64::from(to) << 32) ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph() -> Graph {
        Graph::from_rows(
            &[
                vec![0., 1., 0., 0.],
                vec![0., 0., 0., 0.],
                vec![0., 1., 0., 0.],
                vec![0., 0., 1., 0.],
            ],
            &[0., 1., 0., 0.],
        )
        .unwrap()
    }

    fn spec(link: &str) -> FaultSpec {
        FaultSpec {
            link: link.into(),
            from: None,
            until: None,
            loss: None,
            seed: None,
            delay_steps: None,
        }
    }

    #[test]
    fn drop_window_loss_and_delay() {
        let plan = FaultPlan::new(
            &[
                FaultSpec {
                    from: Some(3.0),
                    until: Some(5.0),
                    ..spec("2->3")
                },
                FaultSpec {
                    loss: Some(0.2),
                    seed: Some(7),
                    ..spec("0->2")
                },
                FaultSpec {
                    delay_steps: Some(20),
                    ..spec("3->4")
                },
            ],
            &graph(),
        )
        .unwrap();
        assert_eq!(plan.fate(2, 3, 2999, 2.999), Fate::Deliver(2999));
        assert_eq!(plan.fate(2, 3, 3000, 3.0), Fate::Lost);
        assert_eq!(plan.fate(2, 3, 5000, 5.0), Fate::Deliver(5000));
        assert_eq!(plan.fate(2, 1, 4000, 4.0), Fate::Deliver(4000), "other links untouched");
        let lost = (0..10_000)
            .filter(|k| plan.fate(0, 2, *k, *k as f64 * 1e-3) == Fate::Lost)
            .count();
        assert!((1800..2200).contains(&lost), "{lost} of 10000 lost at p = 0.2");
        assert_eq!(
            plan.fate(0, 2, 123, 0.123),
            plan.fate(0, 2, 123, 0.123),
            "deterministic"
        );
        assert_eq!(plan.fate(3, 4, 19, 0.019), Fate::Lost);
        assert_eq!(plan.fate(3, 4, 100, 0.1), Fate::Deliver(80));
        assert_eq!(plan.max_delay(4), 20);
        assert_eq!(plan.max_delay(3), 0);
    }

    #[test]
    fn errors_name_the_field() {
        let g = graph();
        let e = |s: FaultSpec| FaultPlan::new(&[s], &g).unwrap_err().to_string();
        assert_eq!(
            e(spec("2-3")),
            "faults[0].link: must be \"k->j\" (k = 0 for the leader), got \"2-3\""
        );
        assert_eq!(e(spec("1->2")), "faults[0].link: \"1->2\" is not an edge of the graph");
        assert!(e(spec("2->9")).starts_with("faults[0].link: \"2->9\": followers are 1..4"));
        assert_eq!(
            e(FaultSpec {
                loss: Some(1.5),
                ..spec("0->2")
            }),
            "faults[0].loss: must be a probability in [0, 1], got 1.5"
        );
        assert_eq!(
            e(FaultSpec {
                from: Some(5.0),
                until: Some(3.0),
                ..spec("2->3")
            }),
            "faults[0].until: the window must satisfy 0 <= from < until, got [5, 3)"
        );
        assert_eq!(
            e(FaultSpec {
                delay_steps: Some(0),
                ..spec("3->4")
            }),
            "faults[0].delay_steps: must be in 1..=100000, got 0"
        );
    }
}
