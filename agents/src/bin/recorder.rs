//! `recorder --scenario FILE --out DIR`: records a distributed run into DIR
//! (trajectories.csv, summary.json, plots). Exit status (docs/src/distributed.md, "Exit statuses"): 0 record
//! written (samples that never arrived are in it, not a failure), 1 DDS or I/O failure, 2 bad
//! input, 75 continued after a stop.

use agents::node;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "recorder",
    version,
    about = "Recorder node of mas-consensus: writes the run's report"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Continue the record an earlier recorder of this run left in DIR (after a crash): keep
    /// its rows, append the rest, continue its bag run.mcap.
    #[arg(long)]
    resume: bool,
    /// While it keeps up with the run, its loop thread runs at this nice value (0-19; 0 leaves
    /// it), back at 0 when it falls behind: nobody waits for the recorder within a step, so the
    /// plant and the followers get the cores. launch.sh passes 19 (see its --no-pin).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = mas_node::node::parse_nice)]
    nice: i32,
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("recorder", ros.log_level.as_deref());
    node::block_on("recorder", async move {
        let sc = node::load_scenario(&args.scenario)?;
        let what = match sc.timing.mode {
            agents::scenario::Mode::Lockstep => "distributed-lockstep",
            agents::scenario::Mode::Realtime => "distributed-realtime",
        };
        node::recorder::run(sc, args.out, what, args.resume, args.nice, ros).await
    })
}
