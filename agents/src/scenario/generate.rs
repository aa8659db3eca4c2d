//! Generated scenarios (`mas generate`): N followers on a chain, ring, star or seeded random
//! graph, for scale studies, with weights chosen so that the law converges at any size
//! ([`weights_for_convergence`]; the reason is in the book, Scenarios > Generated swarms).

/// The graph of a generated scenario ([`generated`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topology {
    /// 1 hears the leader, j hears j-1 (weight 1) and j-2 (weight 0.5).
    Chain,
    /// 1 hears the leader and N, j hears j-1: a directed cycle.
    Ring,
    /// 1 hears the leader, every other follower hears 1.
    Star,
    /// Seeded: follower j (in a shuffled order) hears one earlier follower or the leader, so
    /// every follower has a path from the leader, plus each other link with probability 0.3;
    /// weights in [0.5, 1.5].
    Random,
}

impl Topology {
    pub fn parse(s: &str) -> Result<Topology, String> {
        match s {
            "chain" => Ok(Topology::Chain),
            "ring" => Ok(Topology::Ring),
            "star" => Ok(Topology::Star),
            "random" => Ok(Topology::Random),
            _ => Err(format!("--topology {s}: expected chain, ring, star or random")),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Topology::Chain => "chain",
            Topology::Ring => "ring",
            Topology::Star => "star",
            Topology::Random => "random",
        }
    }
}

/// splitmix64: the generator's seeded randomness (reproducible across platforms).
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// (a_jk, b_j) of a topology with `nf` followers.
pub fn topology(t: Topology, nf: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut a = vec![vec![0.0; nf]; nf];
    let mut b = vec![0.0; nf];
    b[0] = 1.0;
    match t {
        Topology::Chain => {
            for j in 1..nf {
                a[j][j - 1] = 1.0;
                if j >= 2 {
                    a[j][j - 2] = 0.5;
                }
            }
        }
        Topology::Ring => {
            for j in 1..nf {
                a[j][j - 1] = 1.0;
            }
            if nf > 1 {
                a[0][nf - 1] = 1.0;
            }
        }
        Topology::Star => {
            for row in a.iter_mut().skip(1) {
                row[0] = 1.0;
            }
        }
        Topology::Random => {
            let mut st = seed;
            let mut unit = || (splitmix(&mut st) >> 11) as f64 / (1u64 << 53) as f64;
            b[0] = 0.0;
            let mut order: Vec<usize> = (0..nf).collect();
            for i in (1..nf).rev() {
                let k = (unit() * (i + 1) as f64) as usize;
                order.swap(i, k.min(i));
            }
            for (pos, &j) in order.iter().enumerate() {
                // the first hears the leader; the others one earlier follower, or the leader
                let parent = (unit() * (pos + 1) as f64) as usize;
                if pos == 0 || parent == pos {
                    b[j] = 0.5 + unit();
                } else {
                    a[j][order[parent.min(pos - 1)]] = 0.5 + unit();
                }
            }
            for (j, row) in a.iter_mut().enumerate() {
                for (k, w) in row.iter_mut().enumerate() {
                    if j != k && *w == 0.0 && unit() < 0.3 {
                        *w = 0.5 + unit();
                    }
                }
            }
        }
    }
    (a, b)
}

/// The leader's share b_j / (d_j + b_j) that [`generated`] gives every follower of order n by
/// default (orders 2..=4; `mas generate` offers no other).
///
/// Each follower copies its in-neighbours' x_{k,2} through Lambda_{j,1} (4.7) and the command
/// filter (3.5); linearised (order 2), one hop passes a neighbour's velocity on with a gain whose
/// peak is 1.133 at 31 rad/s for the generated gains (T = 2, nu = 16/121, varpi = 100). Along a
/// path or around a cycle the hops multiply, scaled by the neighbours' share 1 - b_j/(d_j + b_j),
/// so a share of 1/4 keeps every hop below 0.75 * 1.133 = 0.85 whatever the graph and its size.
/// Every further level adds a filter between Lambda and x_{j,2}: the shares below are the
/// smallest of 1/4, 1/2, 3/4, 0.9 that settled every topology at 4, 32 and 128 followers.
pub fn leader_share(n: usize) -> f64 {
    match n {
        0..=2 => 0.25,
        3 => 0.5,
        _ => 0.9,
    }
}

/// Row-normalised weights: every follower's in-weights sum to d_j + b_j = 1, and every
/// follower hears the leader with at least `share` of it (the topology's own links keep their
/// proportions). `share = 0` only normalises.
pub fn weights_for_convergence(a: &mut [Vec<f64>], b: &mut [f64], share: f64) {
    for (row, bj) in a.iter_mut().zip(b.iter_mut()) {
        let d: f64 = row.iter().sum();
        if *bj < share * (d + *bj) {
            *bj = share * d / (1.0 - share);
        }
        let total = d + *bj;
        row.iter_mut().for_each(|w| *w /= total);
        *bj /= total;
    }
}

/// c_j of the paper's four followers (1 + 0.1 (j - 1)) repeated: (5.1) and `strict3` with
/// c_j growing with j (c_128 = 13.7) no longer settle from follower 14 on.
fn plant_c(nf: usize) -> String {
    let c: Vec<String> = (0..nf).map(|j| format!("{:.1}", 1.0 + 0.1 * (j % 4) as f64)).collect();
    format!("\nc = [{}]", c.join(", "))
}

/// A generated scenario: `nf` followers on `topology` with [`weights_for_convergence`] at
/// `leader_share`, of order `n` (2: the paper's model (5.1); 3: `strict3`; otherwise an
/// integrator chain), initial states spread evenly on [-1.5, 1.5] (for scale studies).
pub fn generated(t: Topology, nf: usize, n: usize, seed: u64, t_end: f64, leader_share: f64) -> String {
    let (mut a, mut b) = topology(t, nf, seed);
    weights_for_convergence(&mut a, &mut b, leader_share);
    let num = |v: f64| {
        if v == v.trunc() {
            format!("{v:.0}")
        } else {
            // 4 decimals: d_j + b_j = 1 to within 5e-4 (the law divides by the sum as written)
            format!("{}", (v * 1e4).round() / 1e4)
        }
    };
    let rows: Vec<String> = a
        .iter()
        .map(|r| format!("  [{}],", r.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ")))
        .collect();
    let b: Vec<String> = b.iter().map(|v| num(*v)).collect();
    let x: Vec<String> = (0..nf)
        .map(|j| {
            let s = if nf > 1 { j as f64 / (nf - 1) as f64 } else { 0.5 };
            let mut x = vec![format!("{:.3}", -1.5 + 3.0 * s), format!("{:.3}", 1.0 - 2.0 * s)];
            x.resize(n, "0.0".into());
            format!("  [{}],", x.join(", "))
        })
        .collect();
    let (plant, what) = match n {
        2 => (format!("model = \"paper51\"{}", plant_c(nf)), "(5.1)"),
        3 => (format!("model = \"strict3\"{}", plant_c(nf)), "strict3"),
        _ => (format!("model = \"chain\"\norder = {n}"), "integrator chains"),
    };
    let seed_note = if t == Topology::Random {
        format!(", seed {seed}")
    } else {
        String::new()
    };
    let seed_note = format!("{seed_note}, leader share {leader_share}");
    format!(
        "# generated: {nf} followers of {what} on a {} graph{seed_note}\nname = \"{}{nf}\"\n\n[graph]\nadjacency = [\n{}\n]\nleader = [{}]\n\n\
         [plant]\n{plant}\n\n[initial]\nx = [\n{}\n]\n\n[controller]\nT = 2.0\nnu = \"16/121\"\nomega = 0.01\nvarpi = 100.0\n\n\
         [timing]\ndt = 1e-3\nt_end = {t_end}\n",
        t.name(),
        t.name(),
        rows.join("\n"),
        b.join(", "),
        x.join("\n")
    )
}
