//! `leader --scenario FILE`: the leader node (publishes `/leader/state`). Honours
//! `ROS_DOMAIN_ID` and `RUST_LOG`. Exit status (docs/src/distributed.md, "Exit statuses"): 0 done, 1 DDS or
//! I/O failure, 2 bad input, 4 the plant absent past its time-out, 75 continued after a stop.

use clap::Parser;
use leader::node::{run, LeaderView};
use mas_node::exit::block_on;
use mas_node::RunError;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "leader",
    version,
    about = "Leader node of mas-consensus: publishes x_0(t_k) on /leader/state"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Restarted into a running run (launch.sh --restart): followers or a plant that are dead
    /// now are waited for by the run, not by the start-up discovery wait.
    #[arg(long)]
    rejoin: bool,
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("leader", ros.log_level.as_deref());
    block_on("leader", async move {
        let shown = args.scenario.display();
        let text = std::fs::read_to_string(&args.scenario)
            .map_err(|e| RunError::Input(format!("cannot read scenario {shown}: {e}")))?;
        let view = LeaderView::parse(&text).map_err(|e| RunError::Input(format!("scenario {shown}: {e}")))?;
        let ns = ros.namespace.clone().unwrap_or_default();
        let name = ros.node_name.clone().unwrap_or_else(|| "leader".into());
        run(view, &format!("{ns}/{name}"), ros.enclave.clone(), args.rejoin).await
    })
}
