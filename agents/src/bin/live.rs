//! `live --scenario FILE [--port PORT]`: the live view of a run, a Foxglove WebSocket server
//! (subprotocol foxglove.websocket.v1) streaming every topic of the run with its ros2msg schema
//! and the run's simulated time. Connect the Foxglove app to ws://localhost:PORT (docs/src/live.md).
//! Exit status: 0 the run ended, 1 DDS or socket failure (the port taken), 2 bad input.

use agents::node;
use clap::Parser;
use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "live",
    version,
    about = "Live view node of mas-consensus: a Foxglove WebSocket server for the run's topics"
)]
struct Args {
    /// Scenario file (TOML), the same one every node of the run reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// TCP port of the WebSocket server (0: any free one, logged).
    #[arg(long, value_name = "PORT", default_value_t = 8765)]
    port: u16,
    /// Address to listen on; the default serves this machine only.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Frames each client's queue holds; when it is full (a slow viewer) frames are dropped,
    /// counted per client and topic in the node's report.
    #[arg(long, value_name = "N", default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..))]
    queue: u32,
}

fn main() -> ExitCode {
    let (argv, ros) = mas_node::rosargs::from_env_or_exit();
    let args = Args::parse_from(argv);
    mas_node::node::init_tracing("live", ros.log_level.as_deref());
    node::block_on("live", async move {
        let sc = node::load_scenario(&args.scenario)?;
        let settings = node::live::LiveSettings {
            bind: args.bind,
            port: args.port,
            queue: args.queue as usize,
        };
        node::live::run(sc, settings, ros).await
    })
}
