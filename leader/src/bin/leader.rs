//! `leader --scenario FILE`: the leader node (publishes `/leader/state`). Honours
//! `ROS_DOMAIN_ID` and `RUST_LOG`. Exit status: 0 done, 1 runtime failure, 2 bad input.

use clap::Parser;
use leader::node::{run, LeaderView};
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
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("leader");
    let text = match std::fs::read_to_string(&args.scenario) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot read scenario {}: {e}", args.scenario.display());
            return ExitCode::from(2);
        }
    };
    let view = match LeaderView::parse(&text) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: scenario {}: {e}", args.scenario.display());
            return ExitCode::from(2);
        }
    };
    let ns = ros.namespace.clone().unwrap_or_default();
    let name = ros.node_name.clone().unwrap_or_else(|| "leader".into());
    mas_node::node::block_on("leader", run(view, &format!("{ns}/{name}"), ros.enclave.clone()))
}
