//! A fault schedule: everything a simulated run's nondeterminism comes from, drawn from one
//! seed ([`Schedule::draw`]), printed when a run fails, replayed by `mas dst --seed S`.
//!
//! Layer: dst.

use crate::sim::study::SplitMix64;
use serde::Serialize;
use std::fmt;

/// The simulation's only source of randomness ([`SplitMix64`], as the sweep's).
#[derive(Debug, Clone)]
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in lo..=hi.
    pub fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next_u64() % (hi - lo + 1)
    }

    /// True with probability p.
    pub fn chance(&mut self, p: f64) -> bool {
        self.0.next_f64() <= p && p > 0.0
    }
}

/// Which kinds of fault a schedule may hold (`mas dst --faults kill,pause,...`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct FaultMix {
    /// Nodes killed, restarted later from their last checkpoint.
    pub kill: bool,
    /// Nodes stopped and continued (SIGSTOP / SIGCONT).
    pub pause: bool,
    /// Samples delivered twice.
    pub duplicate: bool,
    /// Samples repaired late (a lost DATA retransmitted after a heartbeat).
    pub loss: bool,
    /// Malformed samples from an owner's writer (wrong agent, NaN, wrong length, far ahead).
    pub malformed: bool,
}

impl FaultMix {
    pub const ALL: FaultMix = FaultMix {
        kill: true,
        pause: true,
        duplicate: true,
        loss: true,
        malformed: true,
    };
    pub const NAMES: &'static str = "kill, pause, duplicate, loss, malformed, all, none";

    /// A comma-separated list of [`Self::NAMES`].
    pub fn parse(s: &str) -> Result<FaultMix, String> {
        let mut m = FaultMix {
            kill: false,
            pause: false,
            duplicate: false,
            loss: false,
            malformed: false,
        };
        for w in s.split(',').map(str::trim).filter(|w| !w.is_empty()) {
            match w {
                "kill" => m.kill = true,
                "pause" => m.pause = true,
                "duplicate" => m.duplicate = true,
                "loss" => m.loss = true,
                "malformed" => m.malformed = true,
                "all" => m = FaultMix::ALL,
                "none" => {}
                _ => {
                    return Err(format!(
                        "--faults: unknown fault '{w}', expected some of {}",
                        Self::NAMES
                    ))
                }
            }
        }
        Ok(m)
    }
}

/// A node of a simulated run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum NodeId {
    Leader,
    /// 0-based.
    Follower(usize),
    Plant,
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NodeId::Leader => write!(f, "/leader"),
            NodeId::Follower(j) => write!(f, "/follower_{}", j + 1),
            NodeId::Plant => write!(f, "/plant"),
        }
    }
}

/// One fault of a schedule, at simulated time `at` [ns].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Fault {
    /// Killed after `cut` more actions of its next batch (its in-flight work lost), started
    /// again `down` ns later.
    Kill {
        node: NodeId,
        at: u64,
        cut: usize,
        down: u64,
    },
    /// Stopped for `for_ns`: nothing it receives is handled, no timer fires.
    Pause { node: NodeId, at: u64, for_ns: u64 },
}

/// The seeded schedule of one simulated run.
#[derive(Debug, Clone, Serialize)]
pub struct Schedule {
    pub seed: u64,
    /// Delivery delay of a sample on a link, uniform in this range [ns].
    pub delay: (u64, u64),
    /// Probability a sample is repaired late (retransmitted after `repair` ns).
    pub loss: f64,
    pub repair: u64,
    pub duplicate: f64,
    pub malformed: f64,
    /// How long a new subscription (a switching graph) or a restarted node's discovery wait
    /// takes to match [ns].
    pub match_delay: (u64, u64),
    pub faults: Vec<Fault>,
}

impl Schedule {
    /// The schedule of `seed` for a run of `nodes` and `steps` steps.
    pub fn draw(seed: u64, mix: FaultMix, nodes: &[NodeId], steps: u64) -> Schedule {
        let mut r = Rng::new(seed);
        let hi = r.range(20_000, 2_000_000);
        let mut s = Schedule {
            seed,
            delay: (r.range(5_000, hi.min(200_000)), hi),
            loss: if mix.loss {
                [0.0, 0.01, 0.1][r.range(0, 2) as usize]
            } else {
                0.0
            },
            repair: r.range(1_000_000, 200_000_000),
            duplicate: if mix.duplicate {
                [0.0, 0.01, 0.1][r.range(0, 2) as usize]
            } else {
                0.0
            },
            malformed: if mix.malformed {
                [0.0, 0.005, 0.05][r.range(0, 2) as usize]
            } else {
                0.0
            },
            match_delay: (r.range(0, 1_000_000), r.range(1_000_000, 300_000_000)),
            faults: Vec::new(),
        };
        // a step is about three hops
        let span = steps * 3 * (s.delay.0 + s.delay.1) / 2;
        let count = if mix.kill || mix.pause { r.range(0, 4) } else { 0 };
        let mut at = 0;
        for _ in 0..count {
            // often together: two faults at once, or one during the recovery from the last
            at = if r.chance(0.3) { at } else { r.range(0, span) };
            let node = nodes[r.range(0, nodes.len() as u64 - 1) as usize];
            let kill = match (mix.kill, mix.pause) {
                (true, true) => r.chance(0.5),
                (k, _) => k,
            };
            s.faults.push(if kill {
                Fault::Kill {
                    node,
                    at,
                    cut: r.range(0, 6) as usize,
                    down: r.range(1_000_000, 3_000_000_000),
                }
            } else {
                Fault::Pause {
                    node,
                    at,
                    for_ns: r.range(1_000_000, 6_000_000_000),
                }
            });
        }
        s
    }
}

impl fmt::Display for Schedule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "seed {}: delay {}-{} us, loss {} (repair {} ms), duplicate {}, malformed {}, match {}-{} ms",
            self.seed,
            self.delay.0 / 1000,
            self.delay.1 / 1000,
            self.loss,
            self.repair / 1_000_000,
            self.duplicate,
            self.malformed,
            self.match_delay.0 / 1_000_000,
            self.match_delay.1 / 1_000_000
        )?;
        for x in &self.faults {
            match x {
                Fault::Kill { node, at, cut, down } => write!(
                    f,
                    "\n  kill {node} at {:.6} s after {cut} actions, down {:.3} s",
                    *at as f64 / 1e9,
                    *down as f64 / 1e9
                )?,
                Fault::Pause { node, at, for_ns } => write!(
                    f,
                    "\n  pause {node} at {:.6} s for {:.3} s",
                    *at as f64 / 1e9,
                    *for_ns as f64 / 1e9
                )?,
            }
        }
        Ok(())
    }
}
