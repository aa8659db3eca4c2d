//! The closed loop as a specification: the paper's example, determinism, convergence of the
//! default discretisation, a third-order case and divergence reporting.

use agents::record::RunResult;
use agents::scenario::Scenario;
use agents::sim::study;
use agents::sim::{self, Integrator, RunOptions};

fn scenario(sets: &[&str]) -> Scenario {
    Scenario::load(None, &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>()).expect("scenario")
}

fn run(sc: &Scenario) -> RunResult {
    sim::run(sc, &RunOptions::default())
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn paper_example_settles_inside_the_band_within_t() {
    let sc = scenario(&[]);
    let res = run(&sc);
    assert!(res.divergence.is_none());
    assert_eq!(res.row_count(), 10_001);
    let nu = 16.0 / 121.0;
    // measured with dt = 1e-3 (zoh); the claim is t_s <= T = 2 s
    let expect_ts = [0.160, 0.216, 0.153, 0.239];
    let expect_max_z1 = [0.01310, 0.07512, 0.02693, 0.03029];
    let expect_max_u = [1010.11, 901.31, 893.70, 1391.86];
    for (j, f) in res.summary.iter().enumerate() {
        let ts = f.settling_time_s.expect("settles");
        assert!(close(ts, expect_ts[j], 0.002), "follower {}: t_s = {ts}", j + 1);
        assert!(f.settled_within_t);
        let m = f.max_abs_z1_after_t.expect("run is longer than T");
        assert!(m < nu, "follower {}: max |z1| after T = {m} leaves the band", j + 1);
        assert!(
            close(m, expect_max_z1[j], 2e-4),
            "follower {}: max |z1| after T = {m}",
            j + 1
        );
        assert!(
            close(f.max_abs_u, expect_max_u[j], 0.05),
            "follower {}: max |u| = {}",
            j + 1,
            f.max_abs_u
        );
    }
    // consensus means y_j follows y_0: at t_end every |y_j - y_0| is small
    let last = res.row(res.row_count() - 1);
    let y0 = last[1];
    for j in 0..4 {
        let yj = last[2 + j * 9];
        assert!(
            (yj - y0).abs() < 0.15,
            "follower {} at t_end: y = {yj}, y0 = {y0}",
            j + 1
        );
    }
}

#[test]
fn first_row_is_the_initial_state() {
    let res = run(&scenario(&["timing.t_end=0.01"]));
    let r0 = res.row(0);
    assert_eq!(&r0[..4], &[0.0, -1.0, -1.2, 1.0]);
    // z_{1,1}(0) = y_2 - y_1 = 0.6 + 1.2; zeta(0) = alpha(0); chi_hat(0) = 0
    assert_eq!(r0[4], 0.6 - -1.2);
    assert_eq!(r0[6], r0[7]);
    assert_eq!(&r0[8..10], &[0.0, 0.0]);
    // z_{2,1}(0) = b_2 (y_0 - y_2) = -1 - 0.6
    assert_eq!(r0[11 + 2], -1.0 - 0.6);
    assert_eq!(res.row(1)[0], 0.001);
}

#[test]
fn a_run_is_deterministic_to_the_bit() {
    let sc = scenario(&["timing.t_end=3"]);
    let (a, b) = (run(&sc), run(&sc));
    assert_eq!(a.rows.len(), b.rows.len());
    assert!(a.rows.iter().zip(&b.rows).all(|(x, y)| x.to_bits() == y.to_bits()));
    // recording does not change the computation
    let c = sim::run(
        &sc,
        &RunOptions {
            record_every: 0,
            ..Default::default()
        },
    );
    assert_eq!(c.summary, a.summary);
    assert!(c.rows.is_empty());
}

#[test]
fn zoh_converges_to_coupled_rk4_at_first_order() {
    let sc = scenario(&["timing.t_end=4"]);
    let table = study::convergence(&sc, 3).unwrap();
    let errs: Vec<f64> = table.rows[..3].iter().map(|r| r.err_x.unwrap()).collect();
    assert!(errs[0] > errs[1] && errs[1] > errs[2], "{errs:?}");
    for r in &table.rows[1..3] {
        let p = r.order.unwrap();
        assert!((0.85..1.2).contains(&p), "observed order {p} at dt = {}", r.dt);
    }
    assert!(errs[2] < 0.1, "{errs:?}");
    assert!(table.rows[3].integrator == "coupled-rk4" && table.rows[3].err_x.is_none());
    // both schemes agree on the claim
    for r in &table.rows {
        let t = r.worst_settling_time_s.unwrap();
        assert!(
            close(t, 0.239, 0.002),
            "worst t_s {t} at dt {} ({})",
            r.dt,
            r.integrator
        );
    }
}

#[test]
fn coupled_rk4_reproduces_the_paper_example_too() {
    let sc = scenario(&[]);
    let res = sim::run(
        &sc,
        &RunOptions {
            integrator: Integrator::CoupledRk4,
            ..Default::default()
        },
    );
    assert!(res
        .summary
        .iter()
        .all(|f| f.settled_within_t && f.max_abs_z1_after_t.unwrap() < 16.0 / 121.0));
}

#[test]
fn third_order_followers_track() {
    let sc = scenario(&[
        "plant={model=\"strict3\"}",
        "initial.x=[[-1.2,1.0,0.0],[0.6,-0.9,0.2],[-1.0,0.8,-0.3],[1.4,-0.6,0.1]]",
    ]);
    assert_eq!(sc.n, 3);
    let res = run(&sc);
    assert!(res.divergence.is_none());
    assert_eq!(res.width(), 2 + 4 * 14);
    for f in &res.summary {
        assert!(f.settled_within_t, "follower {}: {:?}", f.agent, f.settling_time_s);
        assert!(
            f.max_abs_z1_after_t.unwrap() < 0.03,
            "follower {}: {:?}",
            f.agent,
            f.max_abs_z1_after_t
        );
    }
}

#[test]
fn six_followers_with_a_cycle_track() {
    // 1 hears the leader; 1 -> 2 -> 3 -> 1 cycle; 3 -> 4, 4 -> 5, 2 -> 6, weights not all 1
    let sc = scenario(&[
        "graph.adjacency=[[0,0,0.5,0,0,0],[1,0,0,0,0,0],[0,1,0,0,0,0],[0,0,2,0,0,0],[0,0,0,1,0,0],[0,1,0,0,0,0]]",
        "graph.leader=[1,0,0,0,0,0]",
        "initial.x=[[-1.2,1.0],[0.6,-0.9],[-1.0,0.8],[1.4,-0.6],[0.3,0.3],[-0.5,0.0]]",
    ]);
    let res = run(&sc);
    assert!(res.divergence.is_none());
    for f in &res.summary {
        assert!(f.settled_within_t, "follower {}: {:?}", f.agent, f.settling_time_s);
    }
}

#[test]
fn divergence_is_reported_with_agent_and_time_not_written_as_nan() {
    let sc = scenario(&["timing.dt=0.05"]);
    let res = run(&sc);
    let d = res
        .divergence
        .as_ref()
        .expect("dt = 0.05 is far too coarse for these gains");
    assert!((1..=4).contains(&d.agent));
    assert_eq!(d.time_s, d.step as f64 * 0.05);
    assert!(d.reason.contains("left the divergence bound"), "{}", d.reason);
    assert!(res.rows.iter().all(|v| v.is_finite()));
    assert_eq!(res.row_count() as u64, d.step);
    assert!(res
        .summary
        .iter()
        .all(|f| f.settling_time_s.is_none() && !f.settled_within_t));
}

#[test]
fn sweep_reports_every_run() {
    let sc = scenario(&["timing.t_end=3"]);
    let rep = study::sweep(&sc, &study::InitialDist { lo: -3.0, hi: 3.0 }, 8, 42, &|| {});
    assert_eq!(rep.runs.len(), 8);
    assert_eq!(
        rep.runs.iter().map(|r| r.run).collect::<Vec<_>>(),
        (0..8).collect::<Vec<_>>()
    );
    let again = study::sweep(&sc, &study::InitialDist { lo: -3.0, hi: 3.0 }, 8, 42, &|| {});
    assert_eq!(
        rep.runs.iter().map(|r| r.worst_settling_time_s).collect::<Vec<_>>(),
        again.runs.iter().map(|r| r.worst_settling_time_s).collect::<Vec<_>>()
    );
    let text = rep.render();
    assert!(
        text.starts_with("sweep: 8 runs, every initial state uniform on [-3, 3], seed 42"),
        "{text}"
    );
    assert!(text.contains("by initial distance from consensus"), "{text}");
}

#[test]
fn scheduled_link_faults_and_the_link_policy() {
    let base = ["timing.t_end=4"];
    let clean = run(&scenario(&base));
    let drop = |policy: &str| {
        run(&scenario(&[
            "timing.t_end=4",
            "faults=[{link=\"2->3\",from=1.0,until=2.5}]",
            &format!("controller.link_policy=\"{policy}\""),
        ]))
    };
    let (hold, disc) = (drop("hold"), drop("disconnect"));
    // follower 3 loses its only in-link: under hold it tracks a frozen y_2 (its own z_{3,1} looks
    // small), under disconnect z_{3,1} = 0 by definition; the true error shows when the link
    // returns at t = 2.5
    let z31 = |r: &RunResult, t: f64| r.row((t / 1e-3).round() as usize)[2 + 2 * 9 + 2];
    assert_eq!(z31(&clean, 0.5), z31(&hold, 0.5), "identical before the fault");
    assert!(z31(&hold, 2.4).abs() < 16.0 / 121.0, "hold: z31 = {}", z31(&hold, 2.4));
    assert_eq!(z31(&disc, 2.0), 0.0, "disconnect removes the only edge");
    for r in [&hold, &disc] {
        assert!(
            z31(r, 2.5).abs() > 16.0 / 121.0,
            "the error appears when the link returns: {}",
            z31(r, 2.5)
        );
    }
    assert!(hold.summary[2].settling_time_s.unwrap() > 2.5 && disc.summary[2].settling_time_s.unwrap() > 2.5);
    // followers upstream are untouched
    assert_eq!(hold.summary[0], clean.summary[0]);
    assert_eq!(hold.summary[1], clean.summary[1]);
    // every faulted step is reported: 1500 steps on one link
    let steps: usize = hold.dropped.iter().filter(|(_, j, l)| *j == 2 && l == &vec![2]).count();
    assert_eq!(steps, 1500);
    // seeded loss is reproducible and about the asked fraction
    let lossy = |seed: u64| {
        run(&scenario(&[
            "timing.t_end=4",
            &format!("faults=[{{link=\"0->2\",loss=0.2,seed={seed}}}]"),
        ]))
    };
    let (a, b, c) = (lossy(7), lossy(7), lossy(8));
    assert_eq!(a.rows, b.rows);
    assert_ne!(a.rows, c.rows);
    let lost = a.dropped.len() as f64 / 4001.0;
    assert!((0.17..0.23).contains(&lost), "lost fraction {lost}");
}

/// The figures README gives for the comparison law (5.2) and the smaller bands.
#[test]
fn the_comparison_law_and_smaller_nu_values_settle_inside_their_bands() {
    for (sets, nu, ts_range, max_u) in [
        (vec!["controller.kind=\"baseline\""], 16.0 / 121.0, (0.19, 0.32), 768.44),
        (vec!["controller.nu=\"12/121\""], 12.0 / 121.0, (0.12, 0.19), 2380.96),
        (vec!["controller.nu=\"8/121\""], 8.0 / 121.0, (0.09, 0.13), 5178.43),
    ] {
        let res = run(&scenario(&sets));
        assert!(res.divergence.is_none(), "{sets:?}");
        for (j, f) in res.summary.iter().enumerate() {
            let ts = f
                .settling_time_s
                .unwrap_or_else(|| panic!("{sets:?}: follower {} never settles", j + 1));
            assert!(f.settled_within_t, "{sets:?}: follower {}", j + 1);
            assert!(
                ts >= ts_range.0 && ts <= ts_range.1,
                "{sets:?}: follower {}: t_s = {ts} outside README's {ts_range:?}",
                j + 1
            );
            let m = f.max_abs_z1_after_t.unwrap();
            assert!(
                m < nu,
                "{sets:?}: follower {}: max |z1| after T = {m} >= nu = {nu}",
                j + 1
            );
        }
        let worst_u = res.summary.iter().map(|f| f.max_abs_u).fold(0.0, f64::max);
        assert!(
            (worst_u - max_u).abs() < 0.05,
            "{sets:?}: max |u| = {worst_u}, README says {max_u}"
        );
    }
}

/// README: `mas sweep --initial uniform:-5:5 --runs 200 --seed 1` settles 195 runs within T and
/// 5 diverge in finite time (also at dt = 1e-5, so the continuous loop, not the step).
#[test]
fn the_sweep_of_readme_finds_five_diverging_runs_of_two_hundred() {
    let sc = scenario(&[]);
    let rep = study::sweep(&sc, &study::InitialDist { lo: -5.0, hi: 5.0 }, 200, 1, &|| {});
    let diverged: Vec<u64> = rep.diverged().map(|r| r.run).collect();
    assert_eq!(diverged.len(), 5, "diverging runs: {diverged:?}");
    let settled = rep
        .runs
        .iter()
        .filter(|r| r.divergence.is_none() && r.worst_settling_time_s.is_some_and(|t| t <= 2.0))
        .count();
    assert_eq!(settled, 195);
    // the same initial state at dt = 1e-5 diverges too
    let first = rep.runs.iter().find(|r| r.divergence.is_some()).unwrap();
    let fine = scenario(&["timing.dt=1e-5", "timing.t_end=3"])
        .with_initial(first.x0.clone())
        .unwrap();
    assert!(run(&fine).divergence.is_some(), "run {} at dt = 1e-5", first.run);
}

/// `launch_scripts/scenarios/NAME`.
fn scenario_file(name: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../launch_scripts/scenarios")
        .join(name);
    Scenario::load(Some(&path), &[]).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn the_paper_example_written_as_expressions_reproduces_paper_toml() {
    // paper_expr.toml: (5.1) as f and tau expressions, y0 as an expression (its derivative
    // symbolic); every column of every row within 1e-9 of the built-in model's run
    let (e, p) = (scenario_file("paper_expr.toml"), scenario_file("paper.toml"));
    assert_eq!(e.plant.name(), "expr");
    let (a, b) = (run(&e), run(&p));
    assert_eq!(a.columns, b.columns);
    assert_eq!(a.rows.len(), b.rows.len(), "row counts");
    assert_eq!(a.rows.len(), a.width() * 10_001, "every step of t_end = 10 s");
    let w = a.width();
    if let Some(i) = (0..a.rows.len()).find(|i| !(a.rows[*i] - b.rows[*i]).abs().le(&1e-9)) {
        panic!(
            "row {} column {}: {} (expressions) vs {} (paper51)",
            i / w,
            a.columns[i % w],
            a.rows[i],
            b.rows[i]
        );
    }
    assert_eq!(a.summary.len(), 4);
    for (x, y) in a.summary.iter().zip(&b.summary) {
        assert!(close(x.max_abs_u, y.max_abs_u, 1e-9), "{x:?} vs {y:?}");
    }
}

#[test]
fn on_a_switching_graph_each_step_uses_its_intervals_links_and_every_follower_settles() {
    // switching.toml: chain, star, ring every 1 s, repeating every 3 s
    use agents::record::{Quantity, RowLayout};
    let sc = scenario_file("switching.toml");
    let r = run(&sc);
    let l = RowLayout::new(6, 2);
    let (x1, z1) = (|j| l.col(Quantity::X, j, 1), |j| l.col(Quantity::Z, j, 1));
    // z_{j,1} = sum_k a_jk (y_k - y_j) + b_j (y_0 - y_j) (3.3) with step k's graph, at every step
    let mut worst = (0.0f64, 0usize, 0usize);
    for k in 0..r.row_count() {
        let row = r.row(k);
        let g = sc.graphs.at(k as u64);
        for j in 0..6 {
            let mut z = g.b[j] * (row[RowLayout::Y0] - row[x1(j)]);
            for (m, a) in g.in_neighbours(j) {
                z += a * (row[x1(m)] - row[x1(j)]);
            }
            let d = (z - row[z1(j)]).abs();
            if d > worst.0 {
                worst = (d, k, j);
            }
        }
    }
    assert!(
        worst.0 < 1e-12,
        "z{}_1 at step {}: off by {:e}",
        worst.2 + 1,
        worst.1,
        worst.0
    );
    // follower 3 hears 2 in the chain and 1 in the star: its z changes definition at the switch
    let row = |k: usize| r.row(k);
    assert_eq!(row(999)[z1(2)], row(999)[x1(1)] - row(999)[x1(2)]);
    assert_eq!(row(1000)[z1(2)], row(1000)[x1(0)] - row(1000)[x1(2)]);
    // every follower enters the band within T and stays in it across six later switches
    for f in &r.summary {
        assert!(f.settled_within_t, "follower {}: {f:?}", f.agent);
        assert!(
            f.max_abs_z1_after_t.unwrap() <= sc.law.nu,
            "follower {}: {f:?}",
            f.agent
        );
    }
    // the coupled RK4 reference switches at the same steps
    let c = sim::run(
        &sc,
        &RunOptions {
            integrator: Integrator::CoupledRk4,
            ..RunOptions::default()
        },
    );
    for (a, b) in r.summary.iter().zip(&c.summary) {
        assert!(close(a.max_abs_u, b.max_abs_u, 0.05 * b.max_abs_u), "{a:?} vs {b:?}");
    }
}
