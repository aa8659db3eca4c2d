//! `follower --scenario FILE --index J`: follower J's node. `--index 1,2,3`: several followers
//! in this one process, one ROS 2 node each on one DDS participant (`launch.sh --per-process`).
//! Honours `ROS_DOMAIN_ID` and `RUST_LOG`. Exit status (docs/src/distributed.md, "Exit
//! statuses"): 0 done, 1 DDS or I/O failure, 2 bad input, 4 a peer absent past its time-out,
//! 75 continued after a stop.

use agents::node;
use agents::node::group;
use clap::Parser;
use mas_node::RunError;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "follower",
    version,
    about = "Follower node of mas-consensus: runs the controller of follower J (or of several, one node each)"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Which follower, 1..N; several (`--index 1,2,3`, or the flag repeated) run in this one
    /// process, each its own ROS 2 node on one DDS participant. Then the paths of --stats and
    /// --checkpoint hold {j}, replaced by each follower's index, and --resume resumes those
    /// whose checkpoint exists.
    #[arg(long, value_name = "J[,J...]", required = true, value_delimiter = ',',
          value_parser = clap::value_parser!(u32).range(1..))]
    index: Vec<u32>,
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
        let checkpoint = args
            .checkpoint
            .checkpoint
            .as_deref()
            .map(|p| (p, args.checkpoint.resume));
        let members = group::members(
            &args.index,
            sc.followers(),
            args.stats.as_deref(),
            checkpoint,
            &ros,
            |p| p.exists(),
        )
        .map_err(|e| RunError::Input(e.to_string()))?;
        group::run(sc, members, ros).await
    })
}
