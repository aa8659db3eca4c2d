//! `cargo bench -p mas-agents`: the paper's example for 10 s at dt = 1e-3 and 1e-4 (metrics
//! only, nothing recorded), with recording, and a 200-run sweep; the same example written with
//! expressions (paper_expr.toml) against the built-in model. Prints agent-steps per second.

use agents::scenario::Scenario;
use agents::sim::study::{self, InitialDist};
use agents::sim::{self, Integrator, RunOptions};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::Instant;

fn paper(dt: &str) -> Scenario {
    Scenario::load(None, &[format!("timing.dt={dt}"), "timing.t_end=10".into()]).expect("paper scenario")
}

/// launch_scripts/scenarios/paper_expr.toml: (5.1) and y0 as expressions.
fn paper_expr(dt: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/paper_expr.toml");
    Scenario::load(Some(&path), &[format!("timing.dt={dt}"), "timing.t_end=10".into()]).expect("paper_expr scenario")
}

/// Best of `reps` wall times of `f`, in seconds.
fn best_of(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The expression form against the built-in model, in one run: the whole closed loop, and the
/// plant's RK4 step alone (the part the expressions replace).
fn expressions(_: &mut Criterion) {
    let (builtin, expr) = (paper("1e-3"), paper_expr("1e-3"));
    let opts = RunOptions {
        integrator: Integrator::Zoh,
        record_every: 0,
        progress: None,
    };
    let loop_b = best_of(20, || {
        std::hint::black_box(sim::run(&builtin, &opts));
    });
    let loop_e = best_of(20, || {
        std::hint::black_box(sim::run(&expr, &opts));
    });
    let steps = 100_000;
    let plant_step = |sc: &Scenario| {
        let n = sc.n;
        let x0: Vec<f64> = [-1.2, 1.0, 0.6, -0.9, -1.0, 0.8, 1.4, -0.6][..4 * n].to_vec();
        let u = [0.1, -0.2, 0.3, -0.4];
        best_of(10, || {
            let mut x = x0.clone();
            for k in 0..steps {
                sc.plant.rk4_step_all(k as f64 * 1e-6, 1e-6, &mut x, &u);
            }
            std::hint::black_box(&x);
        })
    };
    let (step_b, step_e) = (plant_step(&builtin), plant_step(&expr));
    println!(
        "\n{:<44} | {:>12} | {:>12} | {:>7}",
        "paper example, in-process", "paper51", "expressions", "ratio"
    );
    println!(
        "{:<44} | {:>9.3} ms | {:>9.3} ms | {:>6.2}x",
        "closed loop 10 s, dt=1e-3 (best of 20)",
        loop_b * 1e3,
        loop_e * 1e3,
        loop_e / loop_b
    );
    println!(
        "{:<44} | {:>9.1} ns | {:>9.1} ns | {:>6.2}x",
        "plant RK4 step, 4 followers (best of 10)",
        step_b / steps as f64 * 1e9,
        step_e / steps as f64 * 1e9,
        step_e / step_b
    );
}

fn bench_simulate(c: &mut Criterion) {
    let mut g = c.benchmark_group("paper_10s");
    g.sample_size(20);
    for dt in ["1e-3", "1e-4"] {
        let sc = paper(dt);
        let agent_steps = (sc.steps + 1) * sc.followers() as u64;
        g.throughput(Throughput::Elements(agent_steps));
        for (label, every) in [("metrics_only", 0), ("recorded", 1)] {
            g.bench_with_input(BenchmarkId::new(label, format!("dt={dt}")), &sc, |b, sc| {
                b.iter(|| {
                    sim::run(
                        sc,
                        &RunOptions {
                            integrator: Integrator::Zoh,
                            record_every: every,
                            progress: None,
                        },
                    )
                })
            });
        }
    }
    g.finish();
}

fn bench_sweep(c: &mut Criterion) {
    let sc = paper("1e-3");
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10);
    let runs = 200;
    g.throughput(Throughput::Elements(runs * (sc.steps + 1) * sc.followers() as u64));
    g.bench_function("200_runs_uniform_-5_5_10s", |b| {
        b.iter(|| study::sweep(&sc, &InitialDist { lo: -5.0, hi: 5.0 }, runs, 1, &|| {}))
    });
    g.finish();
}

/// One plain table in the same run, for the note: wall time and agent-steps/s per case.
fn table(_: &mut Criterion) {
    let cases: Vec<(&str, Scenario, u64)> = vec![
        ("paper 10 s, dt=1e-3", paper("1e-3"), 0),
        ("paper 10 s, dt=1e-4", paper("1e-4"), 0),
        ("paper 10 s, dt=1e-3, recorded", paper("1e-3"), 1),
    ];
    println!("\n{:<34} | {:>12} | {:>16}", "case", "best of 20", "agent-steps/s");
    for (name, sc, every) in &cases {
        let mut best = f64::INFINITY;
        for _ in 0..20 {
            let t = Instant::now();
            std::hint::black_box(sim::run(
                sc,
                &RunOptions {
                    integrator: Integrator::Zoh,
                    record_every: *every,
                    progress: None,
                },
            ));
            best = best.min(t.elapsed().as_secs_f64());
        }
        let steps = ((sc.steps + 1) * sc.followers() as u64) as f64;
        println!("{name:<34} | {:>9.3} ms | {:>16.3e}", best * 1e3, steps / best);
    }
    let sc = paper("1e-3");
    let t = Instant::now();
    std::hint::black_box(study::sweep(&sc, &InitialDist { lo: -5.0, hi: 5.0 }, 200, 1, &|| {}));
    let dt = t.elapsed().as_secs_f64();
    let steps = (200 * (sc.steps + 1) * sc.followers() as u64) as f64;
    println!(
        "{:<34} | {:>9.3} ms | {:>16.3e}  ({} threads)",
        "sweep 200 runs x 10 s, dt=1e-3",
        dt * 1e3,
        steps / dt,
        rayon::current_num_threads()
    );
}

criterion_group!(benches, bench_simulate, bench_sweep, table, expressions);
criterion_main!(benches);
