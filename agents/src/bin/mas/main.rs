//! `mas`: the in-process simulator, convergence study and initial-condition sweep, and the
//! commands around runs (resolve, generate, reports, policy, dst, scenario-reference).
//!
//! Exit status: 0 done, 1 I/O failure, 2 bad input (scenario, flags), 3 the run diverged;
//! `soak-report`: 0 pass, 1 fail, 2 bad usage or input; `report`: 0 written, 2 a run's file
//! cannot be read (named).

use agents::record::output;
use agents::scenario::Scenario;
use agents::sim::study;
use agents::sim::{self, Integrator, RunOptions};
use clap::{Args, Parser, Subcommand};
use mas_node::exit::EXIT_DIVERGED;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod reports;
use reports::{compare, node_reports, policy, report, soak_report};

#[derive(Parser)]
#[command(
    name = "mas",
    version,
    about = "Predefined-time consensus tracking (Zhu & Li 2025): in-process simulator"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args, Clone)]
struct ScenarioArgs {
    /// Scenario file (TOML); default: the paper's example (launch_scripts/scenarios/paper.toml).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Override a scenario value, e.g. --set controller.nu=8/121 --set timing.t_end=20.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one scenario and write trajectories.csv, summary.json and plots.
    Simulate {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Output directory (default results/sim-<UTC timestamp>).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "zoh")]
        integrator: Integrator,
        /// Write every N-th step to trajectories.csv (metrics always use every step).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        every: u64,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
    },
    /// Rerun at dt, dt/2, dt/4, ... and print the discretisation error against coupled RK4.
    Convergence {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// How many step sizes (dt / 2^l for l < levels).
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(2..=8))]
        levels: u32,
    },
    /// Validate a scenario (with --set overrides) and write it out resolved, for the nodes of a
    /// distributed run (`launch_scripts/launch.sh` uses this).
    Resolve {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Where to write the resolved TOML (default: standard output).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
    },
    /// Write a generated scenario: N followers on a chain (j hears j-1, and j-2 with weight 0.5),
    /// ring, star or seeded random graph, of order n (2: the paper's model (5.1), 3: strict3,
    /// 4: integrator chains), initial states spread on [-1.5, 1.5]. Weights are normalised
    /// (d_j + b_j = 1) and every follower hears the leader with --leader-share of it, so that
    /// every follower settles within T (checked in-process for 1..=200 followers, every
    /// topology); the paper's Theorem 4.1 gives no such guarantee for paths or cycles of
    /// followers (book: Scenarios > Generated swarms).
    Generate {
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=200))]
        followers: u32,
        #[arg(long, default_value = "chain", value_parser = ["chain", "ring", "star", "random"])]
        topology: String,
        /// Seed of the random topology.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// 2..=4: from order 5 on the law with T = 2 diverges within 0.12 s even for one follower.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(2..=4))]
        order: u32,
        #[arg(long, default_value_t = 10.0)]
        t_end: f64,
        /// The leader's share b_j / (d_j + b_j) of every follower's in-weight, in [0, 1)
        /// (default: 0.25 for order 2, 0.5 for 3, 0.9 for 4); 0 keeps the topology's own leader
        /// links only (order 2: a chain then diverges from 64 followers, a ring from 8).
        #[arg(long, value_parser = leader_share)]
        leader_share: Option<f64>,
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Print facts about a scenario as key=value lines (followers, order, mode, steps, dt, t_end,
    /// the graph's in-links FROM->TO with 0 the leader, the timing's timeouts).
    Info {
        #[command(flatten)]
        scenario: ScenarioArgs,
    },
    /// Compare finished runs (their summary.json) in one markdown table, e.g. the fault study.
    Compare {
        /// A run to compare: NAME=DIR (DIR holds summary.json). Repeat, in table order.
        #[arg(long = "case", value_name = "NAME=DIR", required = true)]
        cases: Vec<String>,
        /// Write the table here (default: standard output).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
    },
    /// Write one self-contained HTML page of a finished run (a `mas simulate` directory or a
    /// distributed run's): the paper's figures as zoomable plots with the links down and the
    /// outages shaded, the settling table, the faults and restarts on a timeline, the summary's
    /// counts. Opens with no network. Exit status 2 if a file of the run cannot be read (the
    /// file, line and field named).
    Report {
        /// The run directory (holds summary.json; trajectories.csv, scenario.toml, faults.tsv,
        /// run/events.log and run/*.report.jsonl are read when present).
        #[arg(value_name = "RUN_DIR")]
        run: PathBuf,
        /// Where to write the page (default RUN_DIR/report.html).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
    },
    /// Fold the nodes' end-of-run reports (RUN/run/*.report.jsonl: refused writes, outages,
    /// resumes) into RUN/summary.json under "distributed.nodes" (launch.sh does this).
    NodeReports {
        /// The run directory (holds summary.json and run/).
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
    },
    /// The soak's report (`launch_scripts/soak.sh`): from the run directory and soak.sh's fault
    /// log, write DIR/soak.json and DIR/soak.md (also printed). Exit status 0 pass, 1 fail (the
    /// reasons on stderr), 2 bad usage or input (the file and field named).
    SoakReport {
        /// The scenario of the run, as given to launch.sh.
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// The run directory (launch.sh --out).
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
        /// soak.sh's fault log (default DIR/faults.tsv).
        #[arg(long, value_name = "FILE")]
        faults: Option<PathBuf>,
        #[arg(long)]
        seed: u64,
        /// The run's ROS_DOMAIN_ID.
        #[arg(long)]
        domain: u32,
        /// launch.sh's exit status.
        #[arg(long)]
        launch_rc: i32,
        /// Wall time of the run [s].
        #[arg(long)]
        wall_s: f64,
    },
    /// bench.sh's table: from its run directories in DIR, write DIR/bench.json and DIR/bench.md
    /// (also printed). Exit status 2 if a run the table needs cannot be read (file and field named).
    BenchReport {
        /// bench.sh's directory of runs.
        #[arg(long, value_name = "DIR")]
        dir: PathBuf,
        /// Wall time of the in-process simulator's run [ns].
        #[arg(long)]
        sim_ns: u64,
        /// Simulated seconds of the paper runs (bench.sh --t-end).
        #[arg(long)]
        t_end: f64,
    },
    /// Write the DDS Security documents of a run (unsigned; `launch_scripts/keystore.sh` signs
    /// them): DIR/governance.xml and DIR/<node>/permissions.xml for every node, least privilege
    /// from the scenario's graph. Prints the node names, one per line.
    Policy {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// The DDS domain the documents allow (default: ROS_DOMAIN_ID, else 0).
        #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
        domain: Option<u16>,
        /// Encrypt data and metadata (AES-GCM) instead of signing them.
        #[arg(long)]
        encrypt: bool,
        /// Start of the permissions' validity, UTC `YYYY-MM-DDTHH:MM:SS`.
        #[arg(long, value_name = "DATE")]
        not_before: String,
        /// End of the permissions' validity, UTC `YYYY-MM-DDTHH:MM:SS`.
        #[arg(long, value_name = "DATE")]
        not_after: String,
        /// Where to write (the keystore's `enclaves/`).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Deterministic simulation: run the scenario's protocol machines (leader, plant, followers)
    /// in one thread over a simulated network under seeded fault schedules and check every run's
    /// invariants (it ends; under on_absent = "wait" the record equals `mas simulate` to the bit;
    /// nothing recorded twice differently; no panic). Prints failing seeds with their schedule;
    /// exits 5 if any failed.
    Dst {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// How many schedules, from --first-seed on.
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
        seeds: u64,
        #[arg(long, default_value_t = 0)]
        first_seed: u64,
        /// Replay one schedule (prints it, and what it broke).
        #[arg(long, conflicts_with_all = ["seeds", "first_seed"])]
        seed: Option<u64>,
        /// Which faults schedules may hold: some of kill, pause, duplicate, loss, malformed, all, none.
        #[arg(long, default_value = "all")]
        faults: String,
    },
    /// Print the reference of every scenario key (path, type, default, allowed values, meaning)
    /// as Markdown: the book's docs/src/scenario-reference.md is this output.
    ScenarioReference,
    /// Run many random initial conditions in parallel and report the settling-time distribution.
    Sweep {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Distribution of every initial state, `uniform:LO:HI`.
        #[arg(long, value_name = "uniform:LO:HI")]
        initial: study::InitialDist,
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        runs: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Directory for sweep.csv and sweep.json (optional).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
}

fn load(a: &ScenarioArgs) -> Result<Scenario, ExitCode> {
    Scenario::load(a.scenario.as_deref(), &a.sets).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

fn io_fail(what: &str, path: &Path, e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: cannot write {what} {}: {e}", path.display());
    ExitCode::from(1)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // the simulated nodes' warnings (thousands of deadlines, restarts) only with RUST_LOG
    let quiet = if matches!(cli.cmd, Cmd::Dst { .. }) {
        "error"
    } else {
        "warn"
    };
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| quiet.into()))
        .with_writer(std::io::stderr)
        .init();
    let r = match cli.cmd {
        Cmd::Simulate {
            scenario,
            out,
            integrator,
            every,
            no_plots,
        } => simulate(&scenario, out, integrator, every, no_plots),
        Cmd::Convergence { scenario, levels } => convergence(&scenario, levels),
        Cmd::Resolve { scenario, out } => resolve(&scenario, out),
        Cmd::Info { scenario } => info(&scenario),
        Cmd::ScenarioReference => {
            print!("{}", agents::scenario::reference::markdown());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Compare { cases, out } => compare(&cases, out),
        Cmd::NodeReports { run } => node_reports(&run),
        Cmd::Report { run, out } => report(&run, out.as_deref()),
        Cmd::BenchReport { dir, sim_ns, t_end } => {
            let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
            let i = agents::report::bench::BenchInput {
                dir: &dir,
                sim_ns,
                t_end,
                ncpu,
            };
            match agents::report::bench::write_bench_report(&i) {
                Ok(md) => {
                    print!("{md}");
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    Err(ExitCode::from(2))
                }
            }
        }
        Cmd::SoakReport {
            scenario,
            run,
            faults,
            seed,
            domain,
            launch_rc,
            wall_s,
        } => soak_report(
            &scenario,
            &run,
            faults,
            agents::report::soak::SoakFacts {
                seed,
                domain,
                launch_rc,
                wall_s,
            },
        ),
        Cmd::Generate {
            followers,
            topology,
            seed,
            order,
            t_end,
            leader_share,
            out,
        } => generate(
            &topology,
            (followers as usize, order as usize),
            seed,
            (t_end, leader_share),
            &out,
        ),
        Cmd::Policy {
            scenario,
            domain,
            encrypt,
            not_before,
            not_after,
            out,
        } => policy(&scenario, domain, encrypt, [&not_before, &not_after], &out),
        Cmd::Sweep {
            scenario,
            initial,
            runs,
            seed,
            out,
        } => sweep(&scenario, initial, runs, seed, out),
        Cmd::Dst {
            scenario,
            seeds,
            first_seed,
            seed,
            faults,
        } => dst(
            &scenario,
            seed.map_or((first_seed, seeds), |s| (s, 1)),
            seed.is_some(),
            &faults,
        ),
    };
    r.unwrap_or_else(|code| code)
}

fn simulate(
    a: &ScenarioArgs,
    out: Option<PathBuf>,
    integrator: Integrator,
    every: u64,
    no_plots: bool,
) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let out = out.unwrap_or_else(|| PathBuf::from(format!("results/sim-{}", study::utc_stamp())));
    std::fs::create_dir_all(&out).map_err(|e| io_fail("directory", &out, e))?;
    let bar = indicatif::ProgressBar::new(sc.steps + 1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} simulating [{bar:40}] {percent}% ({eta} left)")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |k: u64| bar.set_position(k);
    let show = sc.steps >= 200_000;
    let res = sim::run(
        &sc,
        &RunOptions {
            integrator,
            record_every: every,
            progress: if show { Some(&progress) } else { None },
        },
    );
    bar.finish_and_clear();
    let csv = out.join("trajectories.csv");
    output::write_csv(&csv, &res.columns, &res.rows).map_err(|e| io_fail("trajectories", &csv, e))?;
    let summary = out.join("summary.json");
    output::Summary::new(&sc, &res, integrator.name(), "in-process")
        .write(&summary)
        .map_err(|e| io_fail("summary", &summary, e))?;
    if !no_plots && res.row_count() > 1 {
        match agents::report::plot_run(&out, &sc, &res) {
            Ok(files) => tracing::info!("wrote {} plots", files.len()),
            Err(e) => return Err(io_fail("plots in", &out, e)),
        }
    }
    print!("{}", output::summary_table(&sc, &res));
    println!("wrote {}", out.display());
    Ok(if res.divergence.is_some() {
        ExitCode::from(EXIT_DIVERGED)
    } else {
        ExitCode::SUCCESS
    })
}

fn convergence(a: &ScenarioArgs, levels: u32) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let table = study::convergence(&sc, levels).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    print!("{}", table.render());
    Ok(if table.diverged() {
        ExitCode::from(EXIT_DIVERGED)
    } else {
        ExitCode::SUCCESS
    })
}

fn sweep(
    a: &ScenarioArgs,
    initial: study::InitialDist,
    runs: u64,
    seed: u64,
    out: Option<PathBuf>,
) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let bar = indicatif::ProgressBar::new(runs);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} sweep [{bar:40}] {pos}/{len} runs ({eta} left)")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let rep = study::sweep(&sc, &initial, runs, seed, &|| bar.inc(1));
    bar.finish_and_clear();
    if let Some(dir) = out {
        std::fs::create_dir_all(&dir).map_err(|e| io_fail("directory", &dir, e))?;
        rep.write(&dir).map_err(|e| io_fail("sweep results in", &dir, e))?;
    }
    print!("{}", rep.render());
    Ok(ExitCode::SUCCESS)
}

fn resolve(a: &ScenarioArgs, out: Option<PathBuf>) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let text = toml::to_string(sc.as_written()).map_err(|e| {
        eprintln!("error: cannot write the scenario as TOML: {e}");
        ExitCode::from(1)
    })?;
    let text = format!("# resolved from {} {}\n{text}", sc.source, a.sets.join(" "));
    match out {
        Some(p) => std::fs::write(&p, text).map_err(|e| io_fail("scenario", &p, e))?,
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

fn info(a: &ScenarioArgs) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let mode = match sc.timing.mode {
        agents::scenario::Mode::Lockstep => "lockstep",
        agents::scenario::Mode::Realtime => "realtime",
    };
    // the in-links FROM->TO (0 = the leader): a_jk != 0 (j hears k), then b_j != 0
    let g = &sc.graph;
    let nf = g.len();
    let links: Vec<String> = (0..nf)
        .flat_map(|j| {
            (0..nf)
                .filter(move |&k| g.a[(j, k)] != 0.0)
                .map(move |k| format!("{}->{}", k + 1, j + 1))
        })
        .chain((0..nf).filter(|&j| g.b[j] != 0.0).map(|j| format!("0->{}", j + 1)))
        .collect();
    println!(
        "followers={}\norder={}\nmode={mode}\nsteps={}\ndt={}\nt_end={}\nlinks={}\n\
         absent_timeout_s={}\ndiscovery_timeout_s={}",
        sc.followers(),
        sc.n,
        sc.steps,
        sc.dt,
        sc.t_end,
        links.join(" "),
        sc.timing.absent_timeout_s,
        sc.timing.discovery_timeout_s
    );
    Ok(ExitCode::SUCCESS)
}

/// `--leader-share`: a number in [0, 1).
fn leader_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..1.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a number in [0, 1), got \"{s}\"")),
    }
}

fn generate(
    topology: &str,
    (nf, n): (usize, usize),
    seed: u64,
    (t_end, share): (f64, Option<f64>),
    out: &Path,
) -> Result<ExitCode, ExitCode> {
    let t = agents::scenario::Topology::parse(topology).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    let share = share.unwrap_or_else(|| agents::scenario::leader_share(n));
    let text = agents::scenario::generated(t, nf, n, seed, t_end, share);
    // the generated text must itself be a valid scenario
    if let Err(e) = Scenario::from_toml("generated", &text, &[]) {
        eprintln!("error: {e}");
        return Err(ExitCode::from(2));
    }
    std::fs::write(out, text).map_err(|e| io_fail("scenario", out, e))?;
    Ok(ExitCode::SUCCESS)
}

fn dst(a: &ScenarioArgs, (first, count): (u64, u64), replay: bool, faults: &str) -> Result<ExitCode, ExitCode> {
    use agents::dst;
    let mix = dst::schedule::FaultMix::parse(faults).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    let sc = load(a)?;
    if sc.timing.mode != mas_node::timing::Mode::Lockstep {
        eprintln!(
            "error: timing.mode: the deterministic simulation checks lockstep runs, got \"realtime\" \
             (a real-time run is not held to mas simulate; drop --set timing.mode)"
        );
        return Err(ExitCode::from(2));
    }
    let r = dst::Reference::new(sc);
    let began = std::time::Instant::now();
    let dst::Summary {
        events,
        failed,
        exact,
        exact_rows,
        diverged,
        lost_with_writer,
        lost_unrecorded,
    } = dst::run_many(&r, mix, first, count);
    let secs = began.elapsed().as_secs_f64();
    if replay {
        println!("{}", dst::Schedule::draw(first, mix, &r.nodes, r.sc.timing.steps()));
    }
    for o in &failed {
        println!("FAILED {}", o.schedule);
        for v in &o.violations {
            println!("  -> {v}");
        }
        println!(
            "  replay: mas dst --seed {} --faults {faults} (with the same scenario and --set)",
            o.schedule.seed
        );
    }
    println!(
        "dst: {} schedules ({} failed) of {} followers x {} steps, {events} events, in {secs:.2} s: {:.0} schedules/s; \
         {exact} held against mas simulate in full, {exact_rows} rows to the bit, \
         {diverged} diverged after a fault (hold, zero), \
         {lost_with_writer} samples lost with their killed writer ({lost_unrecorded} not said again)",
        count,
        failed.len(),
        r.sc.followers(),
        r.sc.timing.steps() + 1,
        count as f64 / secs.max(1e-9)
    );
    // 5: a schedule broke an invariant (docs/src/distributed.md, "Exit statuses")
    Ok(if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(5)
    })
}
