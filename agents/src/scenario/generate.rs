//! Generated scenarios (`mas generate`): N followers on a chain, ring, star or seeded random
//! graph, for scale studies.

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

/// A generated scenario: `nf` followers on `topology`, of order `n` (2: the paper's model
/// (5.1); 3: `strict3`; otherwise an integrator chain), initial states spread evenly on
/// [-1.5, 1.5] (for scale studies).
pub fn generated(t: Topology, nf: usize, n: usize, seed: u64, t_end: f64) -> String {
    let (a, b) = topology(t, nf, seed);
    let num = |v: f64| {
        if v == v.trunc() {
            format!("{v:.0}")
        } else {
            format!("{v:.3}")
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
        2 => ("model = \"paper51\"".to_string(), "(5.1)"),
        3 => ("model = \"strict3\"".to_string(), "strict3"),
        _ => (format!("model = \"chain\"\norder = {n}"), "integrator chains"),
    };
    let seed_note = if t == Topology::Random {
        format!(", seed {seed}")
    } else {
        String::new()
    };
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
