//! `follower --scenario FILE --index J`: follower J's node. Honours `ROS_DOMAIN_ID` and
//! `RUST_LOG`. Exit status (docs/src/distributed.md, "Exit statuses"): 0 done, 1 DDS or I/O failure, 2 bad
//! input, 4 a peer absent past its time-out, 75 continued after a stop.

use agents::node;
use clap::Parser;
use mas_node::RunError;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "follower",
    version,
    about = "Follower node of mas-consensus: runs the controller of follower J"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Which follower, 1..N.
    #[arg(long, value_name = "J", value_parser = clap::value_parser!(u32).range(1..))]
    index: u32,
    /// Write per-step event times (CSV, wall-clock ns) here.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    #[command(flatten)]
    checkpoint: node::CheckpointArgs,
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("follower", ros.log_level.as_deref());
    node::block_on("follower", async move {
        let sc = node::load_scenario(&args.scenario)?;
        if args.index as usize > sc.followers() {
            return Err(RunError::Input(format!(
                "--index {}: the scenario has followers 1..{}",
                args.index,
                sc.followers()
            )));
        }
        let checkpoint = args.checkpoint.checkpointing();
        node::follower::run(sc, args.index as usize - 1, args.stats, checkpoint, ros).await
    })
}
