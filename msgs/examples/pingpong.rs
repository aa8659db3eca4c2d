//! Round-trip latency yardstick: two processes exchange `Control` messages
//! over reliable (lockstep) QoS.
//!
//! ```text
//! ROS_DOMAIN_ID=77 cargo run --release --example pingpong -- --role pong --count 2000 &
//! ROS_DOMAIN_ID=77 cargo run --release --example pingpong -- --role ping --count 2000
//! ```
//!
//! Options: `--role ping|pong` (required), `--count N` measured round trips
//! (default 1000), `--warmup N` unmeasured ones first (default 100),
//! `--runtime current|multi` tokio flavor (default current),
//! `--discovery-timeout SECS` (default 30). Ping prints min / median / p90 /
//! p99 / max in microseconds and then tells pong to stop.

use std::{
    process::ExitCode,
    time::{Duration, Instant},
};

use futures::{pin_mut, StreamExt};
use mas_msgs::{
    discovery::{wait_for_matches, Requirement},
    domain::DomainConfig,
    node::{create_node, create_publisher, create_subscription, spawn_spinner, NodeSettings},
    qos, Control, Time,
};
use ros2_client::{Publisher, Subscription};

const PING_TOPIC: &str = "/pingpong/ping";
const PONG_TOPIC: &str = "/pingpong/pong";
/// `step` of the message that tells pong to exit.
const STOP_STEP: u64 = u64::MAX;
const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
const PONG_IDLE_TIMEOUT: Duration = Duration::from_secs(60);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Ping,
    Pong,
}

#[derive(Debug, Clone)]
struct Args {
    role: Role,
    count: usize,
    warmup: usize,
    multi_thread: bool,
    discovery_timeout: Duration,
}

fn usage() -> &'static str {
    "usage: pingpong --role ping|pong [--count N] [--warmup N] [--runtime current|multi] [--discovery-timeout SECS]"
}

fn parse_args(mut it: impl Iterator<Item = String>) -> Result<Args, String> {
    let mut role = None;
    let mut args = Args {
        role: Role::Ping,
        count: 1000,
        warmup: 100,
        multi_thread: false,
        discovery_timeout: Duration::from_secs(30),
    };
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value; {}", usage()));
        match flag.as_str() {
            "--role" => {
                role = Some(match value()?.as_str() {
                    "ping" => Role::Ping,
                    "pong" => Role::Pong,
                    other => return Err(format!("--role '{other}': expected ping or pong")),
                })
            }
            "--count" => {
                let v = value()?;
                args.count = v
                    .parse()
                    .map_err(|_| format!("--count '{v}': expected a non-negative integer"))?;
            }
            "--warmup" => {
                let v = value()?;
                args.warmup = v
                    .parse()
                    .map_err(|_| format!("--warmup '{v}': expected a non-negative integer"))?;
            }
            "--runtime" => {
                args.multi_thread = match value()?.as_str() {
                    "current" => false,
                    "multi" => true,
                    other => return Err(format!("--runtime '{other}': expected current or multi")),
                }
            }
            "--discovery-timeout" => {
                let v = value()?;
                let secs: f64 = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0 && *s < 1e6)
                    .ok_or_else(|| format!("--discovery-timeout '{v}': expected seconds > 0"))?;
                args.discovery_timeout = Duration::from_secs_f64(secs);
            }
            "-h" | "--help" => return Err(usage().to_owned()),
            other => return Err(format!("unknown argument '{other}'; {}", usage())),
        }
    }
    args.role = role.ok_or_else(|| format!("--role is required; {}", usage()))?;
    Ok(args)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    // Nearest-rank.
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn msg(step: u64, u: f64) -> Control {
    Control {
        stamp: Time::ZERO,
        step,
        agent: 1,
        u,
    }
}

async fn run(args: Args) -> Result<(), String> {
    let cfg = DomainConfig::from_env().map_err(|e| e.to_string())?;
    let ctx = mas_msgs::domain::create_context(cfg).map_err(|e| e.to_string())?;
    let (name, out_topic, in_topic) = match args.role {
        Role::Ping => ("/ping", PING_TOPIC, PONG_TOPIC),
        Role::Pong => ("/pong", PONG_TOPIC, PING_TOPIC),
    };
    let peer = if args.role == Role::Ping { "/pong" } else { "/ping" };
    let mut node = create_node(&ctx, &NodeSettings::new(name).enable_rosout(false)).map_err(|e| e.to_string())?;
    let q = qos::lockstep(qos::LOCKSTEP_DEFAULT_DEPTH);
    let publisher = create_publisher::<Control>(&ctx, &mut node, out_topic, &q).map_err(|e| e.to_string())?;
    let sub = create_subscription::<Control>(&ctx, &mut node, in_topic, &q).map_err(|e| e.to_string())?;
    let spinner = spawn_spinner(&mut node).map_err(|e| e.to_string())?;
    eprintln!(
        "{name}: domain {} ({}), waiting for {peer} ...",
        cfg.domain_id, cfg.range
    );

    let t0 = Instant::now();
    let matched = wait_for_matches(
        &node,
        &[
            Requirement::new(&publisher, out_topic, 1).peers([peer]),
            Requirement::new(&sub, in_topic, 1).peers([peer]),
        ],
        args.discovery_timeout,
    )
    .await
    .map_err(|e| e.to_string());

    let result = match matched {
        Ok(()) => {
            eprintln!("{name}: matched in {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
            exchange(&args, name, &publisher, &sub).await
        }
        Err(e) => Err(e),
    };

    // Orderly shutdown on every path: entities, then node + spinner, then
    // (at return) the context.
    drop(sub);
    drop(publisher);
    if let Err(e) = spinner.shutdown(node, Duration::from_secs(2)).await {
        eprintln!("{name}: {e}");
    }
    result
}

async fn exchange(
    args: &Args,
    name: &str,
    publisher: &Publisher<Control>,
    sub: &Subscription<Control>,
) -> Result<(), String> {
    let stream = sub.async_stream();
    pin_mut!(stream);
    eprintln!("{name}: running");
    match args.role {
        Role::Pong => {
            let mut answered = 0u64;
            loop {
                let next = tokio::time::timeout(PONG_IDLE_TIMEOUT, stream.next()).await;
                match next {
                    Err(_) => break Err(format!("pong: no ping for {PONG_IDLE_TIMEOUT:?}, giving up")),
                    Ok(None) => break Err("pong: subscription stream ended".to_owned()),
                    Ok(Some(Err(e))) => eprintln!("pong: receive error: {e}"),
                    Ok(Some(Ok((m, _)))) => {
                        if m.step == STOP_STEP {
                            eprintln!("pong: stop received after {answered} replies");
                            break Ok(());
                        }
                        if let Err(e) = publisher.async_publish(m).await {
                            eprintln!("pong: publish error: {e}");
                        }
                        answered += 1;
                    }
                }
            }
        }
        Role::Ping => {
            let total = args.warmup + args.count;
            let mut rtts_us = Vec::with_capacity(args.count);
            let mut timeouts = 0usize;
            let mut failure = None;
            let mut cpu_from = (cpu_s(), Instant::now());
            for i in 0..total as u64 {
                if i as usize == args.warmup {
                    cpu_from = (cpu_s(), Instant::now());
                }
                let start = Instant::now();
                if let Err(e) = publisher.async_publish(msg(i, i as f64)).await {
                    failure = Some(format!("ping: publish {i} failed: {e}"));
                    break;
                }
                // Wait for the echo of step i, skipping late echoes of earlier steps.
                let got = tokio::time::timeout(REPLY_TIMEOUT, async {
                    loop {
                        match stream.next().await {
                            Some(Ok((m, _))) if m.step == i => return Ok(m),
                            Some(Ok(_)) => continue,
                            Some(Err(e)) => return Err(format!("receive error: {e}")),
                            None => return Err("subscription stream ended".to_owned()),
                        }
                    }
                })
                .await;
                let rtt = start.elapsed();
                match got {
                    Err(_) => timeouts += 1,
                    Ok(Err(e)) => {
                        failure = Some(format!("ping: {e}"));
                        break;
                    }
                    Ok(Ok(m)) => {
                        if m != msg(i, i as f64) {
                            failure = Some(format!("ping: echo {m:?} differs from what was sent"));
                            break;
                        }
                        if i as usize >= args.warmup {
                            rtts_us.push(rtt.as_secs_f64() * 1e6);
                        }
                    }
                }
            }
            let (cpu, wall) = (cpu_s() - cpu_from.0, cpu_from.1.elapsed().as_secs_f64());
            // Tell pong to stop (a few times, in case one is still in flight).
            for _ in 0..3 {
                let _ = publisher.async_publish(msg(STOP_STEP, 0.0)).await;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
            match failure {
                Some(f) => Err(f),
                None => {
                    rtts_us.sort_by(f64::total_cmp);
                    let mean = rtts_us.iter().sum::<f64>() / rtts_us.len().max(1) as f64;
                    println!(
                        "round trips: {} measured (after {} warm-up), {} timed out (> {:?})",
                        rtts_us.len(),
                        args.warmup,
                        timeouts,
                        REPLY_TIMEOUT
                    );
                    println!(
                        "RTT us: min {:.1}  median {:.1}  p90 {:.1}  p99 {:.1}  max {:.1}  (mean {:.1})",
                        percentile(&rtts_us, 0.0),
                        percentile(&rtts_us, 50.0),
                        percentile(&rtts_us, 90.0),
                        percentile(&rtts_us, 99.0),
                        percentile(&rtts_us, 100.0),
                        mean
                    );
                    // what one sample costs this process: per round trip it writes one and takes one
                    println!(
                        "CPU us per round trip (ping process, all its threads): {:.1}; busy {:.0} % of one core",
                        cpu / rtts_us.len().max(1) as f64 * 1e6,
                        cpu / wall * 100.0
                    );
                    if timeouts > 0 {
                        Err(format!("ping: {timeouts} round trips timed out"))
                    } else {
                        Ok(())
                    }
                }
            }
        }
    }
}

fn main() -> ExitCode {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,rustdds=error")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let args = match parse_args(std::env::args().skip(1)) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let rt = if args.multi_thread {
        tokio::runtime::Builder::new_multi_thread().enable_all().build()
    } else {
        tokio::runtime::Builder::new_current_thread().enable_all().build()
    };
    let rt = match rt {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("cannot start tokio runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}

/// User + system CPU time of this process (every thread), in seconds.
fn cpu_s() -> f64 {
    // SAFETY: getrusage writes only the struct it is given
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}
