//! `mas generate` writes swarms that converge: every topology, 1 to 200 followers, several
//! random seeds, orders 2 to 4, run in-process (the code `mas simulate` runs).

use crate::scenario::{generated, leader_share, Scenario, Topology};
use crate::sim::{run, RunOptions};

const SIZES: [usize; 10] = [1, 2, 3, 4, 8, 16, 32, 64, 128, 200];

/// t_end of a case: the default 10 s up to 32 followers (the paper's leader swings widest near
/// t = 8 s, where weaker designs diverged), T + 1 s above (settling takes < 0.3 s).
fn t_end(nf: usize) -> f64 {
    if nf <= 32 {
        10.0
    } else {
        3.0
    }
}

/// One generated scenario (default leader share), run to `t_end`: every follower settles into
/// |z_{j,1}| <= nu within T and stays there. None, or what went wrong, naming the case, the
/// follower and its settling time.
fn check(t: Topology, nf: usize, n: usize, seed: u64, t_end: f64) -> Option<String> {
    let case = format!("{t:?} N={nf} n={n} seed={seed} t_end={t_end}");
    let text = generated(t, nf, n, seed, t_end, leader_share(n));
    let sc = Scenario::from_toml("generated", &text, &[]).unwrap_or_else(|e| panic!("{case}: {e}"));
    let opts = RunOptions {
        record_every: 0,
        ..RunOptions::default()
    };
    let res = run(&sc, &opts);
    if let Some(d) = &res.divergence {
        return Some(format!(
            "{case}: diverged at t = {} s, follower {}: {}",
            d.time_s, d.agent, d.reason
        ));
    }
    if res.summary.len() != nf {
        return Some(format!("{case}: {} followers in the summary", res.summary.len()));
    }
    let bad = res.summary.iter().find(|f| !f.settled_within_t)?;
    Some(format!(
        "{case}: follower {} settling time {:?} s (T = {} s), max |z1| on [T, t_end] = {:?} (nu = {})",
        bad.agent, bad.settling_time_s, sc.t_pred, bad.max_abs_z1_after_t, sc.law.nu
    ))
}

/// Runs every case; at least `min` of them, and none fails.
fn check_all(cases: &[(Topology, usize, usize, u64, f64)], min: usize) {
    let failed: Vec<String> = cases
        .iter()
        .filter_map(|&(t, nf, n, seed, t_end)| check(t, nf, n, seed, t_end))
        .collect();
    assert!(cases.len() >= min, "only {} cases", cases.len());
    assert!(
        failed.is_empty(),
        "{} of {} cases failed:\n{}",
        failed.len(),
        cases.len(),
        failed.join("\n")
    );
}

fn every_size(t: Topology, seed: u64) -> Vec<(Topology, usize, usize, u64, f64)> {
    SIZES.iter().map(|&nf| (t, nf, 2, seed, t_end(nf))).collect()
}

#[test]
fn generated_chains_settle_within_t_at_every_size() {
    check_all(&every_size(Topology::Chain, 0), 10);
}

#[test]
fn generated_rings_settle_within_t_at_every_size() {
    check_all(&every_size(Topology::Ring, 0), 10);
}

#[test]
fn generated_stars_settle_within_t_at_every_size() {
    check_all(&every_size(Topology::Star, 0), 10);
}

/// Random graphs of every size for each of `seeds`, and one 128-follower swarm to t_end = 10 s.
fn random_graphs(seeds: [u64; 3], long: u64) {
    let mut cases: Vec<_> = seeds
        .into_iter()
        .flat_map(|seed| every_size(Topology::Random, seed))
        .collect();
    cases.push((Topology::Random, 128, 2, long, 10.0));
    check_all(&cases, 31);
}

#[test]
fn generated_random_graphs_of_seeds_1_2_3_settle_within_t_at_every_size() {
    random_graphs([1, 2, 3], 1);
}

#[test]
fn generated_random_graphs_of_seeds_5_7_11_settle_within_t_at_every_size() {
    random_graphs([5, 7, 11], 5);
}

#[test]
fn generated_swarms_of_order_3_and_4_settle_within_t() {
    let mut cases = Vec::new();
    for n in [3, 4] {
        for t in [Topology::Chain, Topology::Ring, Topology::Star, Topology::Random] {
            for nf in [1, 4, 32, 128] {
                cases.push((t, nf, n, 5, t_end(nf)));
            }
        }
    }
    check_all(&cases, 32);
}
