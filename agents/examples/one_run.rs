//! One in-process run, or one sweep, of the paper's example for 10 s: what an instruction
//! count compares (the timings of `cargo bench` vary by a few per cent here).
//!
//!     cargo build --release -p mas-agents --example one_run
//!     valgrind --tool=callgrind target/release/examples/one_run run 1e-3 0   # dt, record_every
//!     RAYON_NUM_THREADS=1 valgrind --tool=callgrind target/release/examples/one_run sweep 20
use agents::scenario::Scenario;
use agents::sim::study::{self, InitialDist};
use agents::sim::{self, Integrator, RunOptions};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let paper = |dt: &str| {
        Scenario::load(None, &[format!("timing.dt={dt}"), "timing.t_end=10".into()]).map_err(|e| e.to_string())
    };
    match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["run", dt, every] => {
            let record_every = every.parse().map_err(|e| format!("RECORD_EVERY '{every}': {e}"))?;
            let opts = RunOptions {
                integrator: Integrator::Zoh,
                record_every,
                progress: None,
            };
            std::hint::black_box(sim::run(&paper(dt)?, &opts));
        }
        ["sweep", runs] => {
            let runs = runs.parse().map_err(|e| format!("RUNS '{runs}': {e}"))?;
            let dist = InitialDist { lo: -5.0, hi: 5.0 };
            std::hint::black_box(study::sweep(&paper("1e-3")?, &dist, runs, 1, &|| {}));
        }
        _ => return Err("usage: one_run run DT RECORD_EVERY | one_run sweep RUNS".into()),
    }
    Ok(())
}
