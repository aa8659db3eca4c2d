//! How many samples a lockstep step writes and delivers, from the run's scenario: bench.sh's
//! CPU per sample rows divide the measured CPU per step by these.
//!
//! Who reads what (the nodes' subscriptions): follower j its measurement, its sources' states
//! (in-neighbours, and the leader where b_j > 0) and `/clock`; the plant every control; the
//! leader `/clock`; the recorder every topic of the run (`TopicId::all`, the bag).

use crate::scenario::Scenario;

/// Samples per step, averaged over a clock period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplesPerStep {
    pub written: f64,
    pub delivered: f64,
}

/// A lockstep step of `sc` at step 0's graph: the plant writes N measurements, each follower its
/// state, control and controller state, the leader its state (4N + 1), and every
/// `timing.clock_every()` steps the plant writes `/clock`, which the leader, the N followers
/// and the recorder read.
pub fn lockstep_samples_per_step(sc: &Scenario) -> SamplesPerStep {
    let n = sc.followers();
    let sources: usize = (0..n).map(|j| sc.graphs.sources(j, 0, 0).len()).sum();
    let run = (4 * n + 1) as f64;
    let clock = 1.0 / sc.timing.clock_every() as f64;
    SamplesPerStep {
        written: run + clock,
        // the recorder takes every write; follower j its measurement; the plant every control
        delivered: run + (2 * n + sources) as f64 + clock * (n + 2) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_step_writes_17_and_delivers_29_besides_the_clock() {
        let sc = Scenario::load(None, &[]).unwrap();
        assert_eq!(sc.timing.clock_every(), 10);
        // 2->1, 2->3, 3->4 and the leader to follower 2: 4 sources
        let s = lockstep_samples_per_step(&sc);
        assert_eq!(s.written, 17.0 + 0.1, "{s:?}");
        assert!((s.delivered - (17.0 + 8.0 + 4.0 + 0.6)).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn a_generated_chain_of_16_delivers_in_proportion_to_its_links() {
        use crate::scenario::{generated, leader_share, Topology};
        let text = generated(Topology::Chain, 16, 2, 5, 1.0, leader_share(2));
        // every follower hears the leader, 2 its predecessor, 3..=16 their two predecessors: 45
        // sources; /clock every 10 steps (bench.sh's chain16), to the leader, 16 followers and
        // the recorder
        let sc = Scenario::from_toml("chain16", &text, &[]).unwrap();
        let s = lockstep_samples_per_step(&sc);
        assert!((s.written - 65.1).abs() < 1e-12, "{s:?}");
        assert!((s.delivered - (65.0 + 32.0 + 45.0 + 1.8)).abs() < 1e-12, "{s:?}");
        // /clock every step
        let sets = ["timing.clock_period_s=0.001".to_string()];
        let sc = Scenario::from_toml("chain16", &text, &sets).unwrap();
        let s = lockstep_samples_per_step(&sc);
        assert_eq!(s.written, 65.0 + 1.0, "{s:?}");
        assert_eq!(s.delivered, 65.0 + 32.0 + 45.0 + 18.0, "{s:?}");
    }
}
