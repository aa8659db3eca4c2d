//! `plant --scenario FILE`: the plant simulator node (integrates the followers, owns `/clock`).
//! Honours `ROS_DOMAIN_ID` and `RUST_LOG`. Exit status (docs/src/distributed.md, "Exit statuses"): 0 done,
//! 1 DDS or I/O failure, 2 bad input, 3 diverged, 4 a follower absent past its time-out, 75
//! continued after a stop.

use agents::node;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "plant",
    version,
    about = "Plant simulator node of mas-consensus: integrates the followers and owns /clock"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Write per-step event times (CSV, wall-clock ns) here.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Keep the current step in this file (rewritten atomically every /clock period), for
    /// scripts that act at a sim time (e.g. `launch_scripts/fault_study.sh`).
    #[arg(long, value_name = "FILE")]
    progress: Option<PathBuf>,
    #[command(flatten)]
    checkpoint: node::CheckpointArgs,
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("plant", ros.log_level.as_deref());
    node::block_on("plant", async move {
        let sc = node::load_scenario(&args.scenario)?;
        node::plant::run(sc, args.stats, args.progress, args.checkpoint.checkpointing(), ros).await
    })
}
