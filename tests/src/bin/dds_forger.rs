//! `dds_forger`: a RustDDS (ros2-client) participant that forges follower J's state, for the
//! security tests. It loads an enclave (`--enclave DIR`: the six rmw_dds_common files, the
//! governance optionally replaced by `--governance FILE`) and publishes AgentState samples on
//! `/follower_J/state` (agent J, steps just ahead of the measurements it hears, or of its own
//! 1 kHz count when it hears none, made-up x) for `--seconds`, or until the file `--until`
//! names exists (a run's summary.json).
//!
//! Prints one JSON line: `{"published":N,"measurements":M,"max_matched_readers":R}`, or
//! `{"refused":"..."}` (exit 3) when its own access control refuses the writer, or
//! `{"error":"..."}` (exit 2) when the participant cannot be built.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use futures::StreamExt;
use mas_msgs::{qos, topics, AgentState, Time};
use mas_node::node::{create_node, create_publisher, create_subscription, spawn_spinner, NodeSettings};
use ros2_client::dds::rustdds::{DomainParticipantBuilder, DomainParticipantSecurityConfigFiles};

struct Args {
    enclave: PathBuf,
    governance: Option<PathBuf>,
    index: u32,
    seconds: f64,
    until: Option<PathBuf>,
    ahead: u64,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        enclave: PathBuf::new(),
        governance: None,
        index: 2,
        seconds: 30.0,
        until: None,
        ahead: 3,
    };
    let mut it = std::env::args().skip(1);
    while let Some(f) = it.next() {
        let mut v = || it.next().ok_or(format!("{f} needs a value"));
        match f.as_str() {
            "--enclave" => a.enclave = v()?.into(),
            "--governance" => a.governance = Some(v()?.into()),
            "--index" => a.index = v()?.parse().map_err(|e| format!("--index: {e}"))?,
            "--seconds" => a.seconds = v()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--until" => a.until = Some(v()?.into()),
            "--ahead" => a.ahead = v()?.parse().map_err(|e| format!("--ahead: {e}"))?,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if a.enclave.as_os_str().is_empty() {
        return Err("--enclave DIR is required".into());
    }
    Ok(a)
}

fn json_str(s: &str) -> String {
    serde_json::to_string(s).unwrap()
}

fn main() -> std::process::ExitCode {
    let a = match args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("dds_forger: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let domain = mas_node::domain::domain_id_from_env().unwrap_or(0);
    let mut files = DomainParticipantSecurityConfigFiles::with_ros_default_names(&a.enclave, String::new());
    if let Some(g) = &a.governance {
        files.domain_governance_document = g.clone();
    }
    let dp = match DomainParticipantBuilder::new(domain)
        .with_only_networks([std::net::Ipv4Addr::LOCALHOST])
        .builtin_security(files)
        .build()
    {
        Ok(dp) => dp,
        Err(e) => {
            println!("{{\"error\":{}}}", json_str(&format!("{e}")));
            return std::process::ExitCode::from(2);
        }
    };
    let ctx = ros2_client::Context::from_domain_participant(dp).expect("context");
    let mut node = create_node(&ctx, &NodeSettings::new("/forger")).expect("node");
    let state_topic = topics::follower_state(a.index);
    let profile = qos::lockstep(1000);
    let publisher = match create_publisher::<AgentState>(&ctx, &mut node, &state_topic, &profile) {
        Ok(p) => p,
        Err(e) => {
            println!("{{\"refused\":{}}}", json_str(&format!("{e}")));
            return std::process::ExitCode::from(3);
        }
    };
    let meas =
        create_subscription::<AgentState>(&ctx, &mut node, &topics::follower_measurement(a.index), &profile).ok();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let _entered = rt.enter();
    let spinner = spawn_spinner(&mut node).expect("spinner");
    let (mut published, mut measurements, mut matched) = (0u64, 0u64, 0usize);
    rt.block_on(async {
        let start = Instant::now();
        let end = start + Duration::from_secs_f64(a.seconds);
        let mut stream = meas.as_ref().map(|m| m.async_stream().boxed());
        let mut next = 1u64;
        let mut dim = 2usize;
        let mut turns = 0u64;
        while Instant::now() < end {
            turns += 1;
            if turns.is_multiple_of(100) && a.until.as_ref().is_some_and(|f| f.exists()) {
                break;
            }
            // the newest step heard, or our own count
            let mut k = start.elapsed().as_millis() as u64;
            if let Some(s) = stream.as_mut() {
                if let Ok(Some(Ok((m, _)))) = tokio::time::timeout(Duration::from_millis(1), s.next()).await {
                    measurements += 1;
                    dim = m.x.len().max(1);
                    k = m.step;
                }
            } else {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            next = next.max(k + 1);
            while next <= k + a.ahead {
                let t = next as f64 * 1e-3;
                let m = AgentState {
                    stamp: Time::from_secs_f64(t).unwrap_or(Time::ZERO),
                    step: next,
                    agent: a.index,
                    x: (0..dim).map(|i| 3.0 + 0.5 * i as f64).collect(),
                };
                if publisher.publish(m).is_ok() {
                    published += 1;
                }
                next += 1;
            }
            matched = matched.max(publisher.get_subscription_count(&node));
        }
    });
    println!("{{\"published\":{published},\"measurements\":{measurements},\"max_matched_readers\":{matched}}}");
    drop(spinner);
    std::process::ExitCode::SUCCESS
}
