//! Studies built on the simulator: discretisation convergence and initial-condition sweeps.

use crate::record::output;
use crate::record::{Divergence, Quantity, RunResult};
use crate::scenario::Scenario;
use crate::sim::{self, Integrator, RunOptions};
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

/// UTC time as `YYYYmmdd-HHMMSS` (for default output directories).
pub fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // civil-from-days (H. Hinnant)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

// ---------------------------------------------------------------- convergence

/// One line of the convergence table.
#[derive(Clone, Debug, Serialize)]
pub struct ConvergenceRow {
    pub dt: f64,
    pub integrator: &'static str,
    /// max |x - x_ref| over all states and followers at the common times t = m dt.
    pub err_x: Option<f64>,
    /// log2 of the error ratio to the previous row: the observed order.
    pub order: Option<f64>,
    pub err_z1: Option<f64>,
    pub worst_settling_time_s: Option<f64>,
    pub divergence: Option<Divergence>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ConvergenceTable {
    pub rows: Vec<ConvergenceRow>,
}

impl ConvergenceTable {
    pub fn diverged(&self) -> bool {
        self.rows.iter().any(|r| r.divergence.is_some())
    }

    pub fn render(&self) -> String {
        let mut s = String::from(
            "dt          | integrator  | max|x - x_ref| | order | max|z1 - z1_ref| | worst t_s [s]\n\
             ------------+-------------+----------------+-------+------------------+--------------\n",
        );
        let e = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3e}"));
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{:<11} | {:<11} | {:>14} | {:>5} | {:>16} | {:>12}{}",
                format!("{:e}", r.dt),
                r.integrator,
                e(r.err_x),
                r.order.map_or("-".to_string(), |o| format!("{o:.2}")),
                e(r.err_z1),
                r.worst_settling_time_s
                    .map_or("never".to_string(), |t| format!("{t:.4}")),
                r.divergence.as_ref().map_or(String::new(), |d| format!(
                    "  DIVERGED (follower {} at t = {})",
                    d.agent, d.time_s
                )),
            );
        }
        s
    }
}

fn max_diff(a: &RunResult, b: &RunResult, cols: &[usize]) -> Option<f64> {
    if a.row_count() != b.row_count() || a.divergence.is_some() || b.divergence.is_some() {
        return None;
    }
    let mut m: f64 = 0.0;
    for r in 0..a.row_count() {
        let (ra, rb) = (a.row(r), b.row(r));
        for &c in cols {
            m = m.max((ra[c] - rb[c]).abs());
        }
    }
    Some(m)
}

/// Runs `zoh` at dt / 2^l (l < levels) and `coupled-rk4` at dt / 2^levels as the reference,
/// compared at the times of the coarsest grid.
pub fn convergence(sc: &Scenario, levels: u32) -> Result<ConvergenceTable, crate::error::FieldError> {
    let mut jobs: Vec<(f64, Integrator, u64)> = (0..levels)
        .map(|l| (sc.dt / f64::from(1u32 << l), Integrator::Zoh, 1u64 << l))
        .collect();
    jobs.push((
        sc.dt / f64::from(1u32 << levels),
        Integrator::CoupledRk4,
        1u64 << levels,
    ));
    let scenarios: Vec<Scenario> = jobs
        .iter()
        .map(|(dt, _, _)| sc.with_dt(*dt))
        .collect::<Result<_, _>>()?;
    let results: Vec<RunResult> = scenarios
        .par_iter()
        .zip(jobs.par_iter())
        .map(|(s, (_, integ, every))| {
            sim::run(
                s,
                &RunOptions {
                    integrator: *integ,
                    record_every: *every,
                    progress: None,
                },
            )
        })
        .collect();
    let reference = &results[levels as usize];
    let is_x = reference.layout.columns_of(Quantity::X, None);
    // z_{j,1} only: a name test like starts_with('z') && ends_with("_1") also took zeta{j}_1
    let is_z1 = reference.layout.columns_of(Quantity::Z, Some(1));
    let mut rows: Vec<ConvergenceRow> = Vec::new();
    for (i, res) in results.iter().enumerate() {
        let is_ref = i == levels as usize;
        let err_x = if is_ref { None } else { max_diff(res, reference, &is_x) };
        let order = match (rows.last().and_then(|r| r.err_x), err_x) {
            (Some(p), Some(e)) if e > 0.0 && !is_ref => Some((p / e).log2()),
            _ => None,
        };
        rows.push(ConvergenceRow {
            dt: jobs[i].0,
            integrator: jobs[i].1.name(),
            err_x,
            order,
            err_z1: if is_ref { None } else { max_diff(res, reference, &is_z1) },
            worst_settling_time_s: res.worst_settling_time(),
            divergence: res.divergence.clone(),
        });
    }
    Ok(ConvergenceTable { rows })
}

// ---------------------------------------------------------------- sweep

/// Distribution of each initial state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialDist {
    pub lo: f64,
    pub hi: f64,
}

impl FromStr for InitialDist {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--initial must be uniform:LO:HI with finite LO < HI, got \"{s}\"");
        let mut p = s.split(':');
        if p.next() != Some("uniform") {
            return Err(bad());
        }
        let lo: f64 = p.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        let hi: f64 = p.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        if p.next().is_some() || !lo.is_finite() || !hi.is_finite() || lo >= hi {
            return Err(bad());
        }
        Ok(InitialDist { lo, hi })
    }
}

/// SplitMix64: small, seedable, reproducible across platforms.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Initial states of sweep run `r` (depends only on seed and r).
pub fn sweep_initial(dist: &InitialDist, followers: usize, n: usize, seed: u64, r: u64) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed ^ (r.wrapping_add(1)).wrapping_mul(0xD1B5_4A32_D192_ED03));
    (0..followers)
        .map(|_| (0..n).map(|_| dist.lo + (dist.hi - dist.lo) * rng.next_f64()).collect())
        .collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepRun {
    pub run: u64,
    pub x0: Vec<Vec<f64>>,
    /// max_j |z_{j,1}(0)|: how far from consensus the run starts.
    pub max_abs_z1_0: f64,
    pub worst_settling_time_s: Option<f64>,
    pub settling_time_s: Vec<Option<f64>>,
    #[serde(rename = "worst_max_abs_z1_after_T")]
    pub worst_max_abs_z1_after_t: Option<f64>,
    pub max_abs_u: f64,
    pub divergence: Option<Divergence>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    pub lo: f64,
    pub hi: f64,
    pub seed: u64,
    #[serde(rename = "T")]
    pub t_pred: f64,
    pub runs: Vec<SweepRun>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// Runs `runs` random initial conditions in parallel (metrics only, nothing recorded).
pub fn sweep(sc: &Scenario, dist: &InitialDist, runs: u64, seed: u64, tick: &(dyn Fn() + Sync)) -> SweepReport {
    let (nf, n) = (sc.followers(), sc.n);
    let y00 = sc.leader.output(0.0);
    let out: Vec<SweepRun> = (0..runs)
        .into_par_iter()
        .map(|r| {
            let x0 = sweep_initial(dist, nf, n, seed, r);
            let s = sc
                .with_initial(x0.clone())
                .expect("sweep initial states are finite and of the right shape");
            let res = sim::run(
                &s,
                &RunOptions {
                    integrator: Integrator::Zoh,
                    record_every: 0,
                    progress: None,
                },
            );
            let z10 = (0..nf)
                .map(|j| {
                    let mut z = sc.graph.b[j] * (y00 - x0[j][0]);
                    for (k, a) in sc.graph.in_neighbours(j) {
                        z += a * (x0[k][0] - x0[j][0]);
                    }
                    z.abs()
                })
                .fold(0.0, f64::max);
            tick();
            SweepRun {
                run: r,
                max_abs_z1_0: z10,
                worst_settling_time_s: res.worst_settling_time(),
                settling_time_s: res.summary.iter().map(|f| f.settling_time_s).collect(),
                worst_max_abs_z1_after_t: res.summary.iter().filter_map(|f| f.max_abs_z1_after_t).reduce(f64::max),
                max_abs_u: res.summary.iter().map(|f| f.max_abs_u).fold(0.0, f64::max),
                divergence: res.divergence,
                x0,
            }
        })
        .collect();
    SweepReport {
        lo: dist.lo,
        hi: dist.hi,
        seed,
        t_pred: sc.t_pred(),
        runs: out,
    }
}

impl SweepReport {
    pub fn diverged(&self) -> impl Iterator<Item = &SweepRun> {
        self.runs.iter().filter(|r| r.divergence.is_some())
    }

    pub fn never_settled(&self) -> impl Iterator<Item = &SweepRun> {
        self.runs
            .iter()
            .filter(|r| r.divergence.is_none() && r.worst_settling_time_s.is_none())
    }

    pub fn settled_times(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.runs.iter().filter_map(|r| r.worst_settling_time_s).collect();
        v.sort_by(f64::total_cmp);
        v
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        let total = self.runs.len();
        let ts = self.settled_times();
        let within = ts.iter().filter(|t| **t <= self.t_pred * (1.0 + 1e-12)).count();
        let _ = writeln!(
            s,
            "sweep: {total} runs, every initial state uniform on [{}, {}], seed {}",
            self.lo, self.hi, self.seed
        );
        let _ = writeln!(
            s,
            "settled within T = {} s: {within}   settled after T: {}   never settled: {}   diverged: {}",
            self.t_pred,
            ts.len() - within,
            self.never_settled().count(),
            self.diverged().count()
        );
        if !ts.is_empty() {
            let mean = ts.iter().sum::<f64>() / ts.len() as f64;
            let _ = writeln!(s, "worst settling time over followers, runs that settled [s]:");
            let _ = writeln!(
                s,
                "  min {:.4}  p10 {:.4}  median {:.4}  p90 {:.4}  max {:.4}  mean {:.4}",
                ts[0],
                quantile(&ts, 0.1),
                quantile(&ts, 0.5),
                quantile(&ts, 0.9),
                ts[ts.len() - 1],
                mean
            );
        }
        // Does t_s depend on how far from consensus a run starts? Quartiles of max|z1(0)|.
        let mut by: Vec<&SweepRun> = self.runs.iter().collect();
        by.sort_by(|a, b| a.max_abs_z1_0.total_cmp(&b.max_abs_z1_0));
        if by.len() >= 4 {
            let _ = writeln!(s, "by initial distance from consensus (quartiles of max_j |z_j1(0)|):");
            let _ = writeln!(s, "  max|z1(0)| range   | runs | median t_s | max t_s | not settled");
            for q in 0..4 {
                let part = &by[q * by.len() / 4..(q + 1) * by.len() / 4];
                let mut t: Vec<f64> = part.iter().filter_map(|r| r.worst_settling_time_s).collect();
                t.sort_by(f64::total_cmp);
                let med = if t.is_empty() {
                    "-".into()
                } else {
                    format!("{:.4}", quantile(&t, 0.5))
                };
                let max = t.last().map_or("-".into(), |v| format!("{v:.4}"));
                let _ = writeln!(
                    s,
                    "  {:>7.3} .. {:<7.3} | {:>4} | {:>10} | {:>7} | {:>3}",
                    part[0].max_abs_z1_0,
                    part[part.len() - 1].max_abs_z1_0,
                    part.len(),
                    med,
                    max,
                    part.len() - t.len()
                );
            }
        }
        for r in self.diverged().take(10) {
            let d = r
                .divergence
                .as_ref()
                .map(|d| format!("follower {} at t = {} s: {}", d.agent, d.time_s, d.reason))
                .unwrap_or_default();
            let _ = writeln!(s, "  diverged: run {} x0 = {:?}: {d}", r.run, r.x0);
        }
        for r in self.never_settled().take(10) {
            let _ = writeln!(
                s,
                "  never settled: run {} x0 = {:?}, worst max|z1| after T = {:?}",
                r.run, r.x0, r.worst_max_abs_z1_after_t
            );
        }
        s
    }

    /// sweep.csv (one row per run) and sweep.json.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let n_f = self.runs.first().map_or(0, |r| r.x0.len());
        let n = self.runs.first().and_then(|r| r.x0.first()).map_or(0, |x| x.len());
        let mut cols = vec!["run".to_string()];
        for j in 1..=n_f {
            cols.extend((1..=n).map(|i| format!("x{j}_{i}_0")));
        }
        cols.extend(
            [
                "max_abs_z1_0",
                "worst_settling_time_s",
                "worst_max_abs_z1_after_T",
                "max_abs_u",
                "diverged",
            ]
            .map(String::from),
        );
        let nan = f64::NAN;
        let rows: Vec<f64> = self
            .runs
            .iter()
            .flat_map(|r| {
                let mut v = vec![r.run as f64];
                v.extend(r.x0.iter().flatten());
                v.extend([
                    r.max_abs_z1_0,
                    r.worst_settling_time_s.unwrap_or(nan),
                    r.worst_max_abs_z1_after_t.unwrap_or(nan),
                    r.max_abs_u,
                    f64::from(u8::from(r.divergence.is_some())),
                ]);
                v
            })
            .collect();
        output::write_csv(&dir.join("sweep.csv"), &cols, &rows)?;
        std::fs::write(
            dir.join("sweep.json"),
            serde_json::to_string_pretty(self).map_err(std::io::Error::other)? + "\n",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn initial_dist_parses_and_rejects() {
        assert_eq!(
            "uniform:-5:5".parse::<InitialDist>(),
            Ok(InitialDist { lo: -5.0, hi: 5.0 })
        );
        for bad in [
            "normal:0:1",
            "uniform:5:-5",
            "uniform:1",
            "uniform:0:nan",
            "uniform:0:1:2",
        ] {
            assert_eq!(
                bad.parse::<InitialDist>().unwrap_err(),
                format!("--initial must be uniform:LO:HI with finite LO < HI, got \"{bad}\"")
            );
        }
    }

    /// max |z_{j,1} - z_{j,1,ref}| is over the z1 columns only (it once took zeta{j}_1 too and
    /// printed 2.7e-1 at dt = 1e-3 where the z1 error is 7.0e-3).
    #[test]
    fn convergence_compares_z1_columns_only() {
        let sc = Scenario::load(None, &["timing.t_end=0.5".to_string()]).unwrap();
        let table = convergence(&sc, 1).unwrap();
        let run = |dt: f64, integrator, every| {
            sim::run(
                &sc.with_dt(dt).unwrap(),
                &RunOptions {
                    integrator,
                    record_every: every,
                    progress: None,
                },
            )
        };
        let (a, r) = (
            run(sc.dt, Integrator::Zoh, 1),
            run(sc.dt / 2.0, Integrator::CoupledRk4, 2),
        );
        let z1: Vec<usize> = (1..=sc.followers())
            .map(|j| a.columns.iter().position(|c| *c == format!("z{j}_1")).unwrap())
            .collect();
        let want = (0..a.row_count())
            .flat_map(|k| z1.iter().map(move |&c| (k, c)))
            .map(|(k, c)| (a.row(k)[c] - r.row(k)[c]).abs())
            .fold(0.0, f64::max);
        assert!(want > 0.0);
        assert_eq!(table.rows[0].err_z1, Some(want));
    }

    #[test]
    fn sweep_initial_is_reproducible_and_in_range() {
        let d = InitialDist { lo: -2.0, hi: 3.0 };
        let a = sweep_initial(&d, 4, 2, 7, 11);
        assert_eq!(a, sweep_initial(&d, 4, 2, 7, 11));
        assert_ne!(a, sweep_initial(&d, 4, 2, 7, 12));
        assert_ne!(a, sweep_initial(&d, 4, 2, 8, 11));
        assert!(a.iter().flatten().all(|v| (-2.0..3.0).contains(v)));
        let mut rng = SplitMix64::new(0);
        let mean = (0..10_000).map(|_| rng.next_f64()).sum::<f64>() / 1e4;
        assert!((mean - 0.5).abs() < 0.01);
    }

    #[test]
    fn utc_stamp_shape() {
        let s = utc_stamp();
        assert_eq!(s.len(), 15);
        assert_eq!(&s[8..9], "-");
        assert!(s.starts_with("20"));
    }
}
