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
//!
//! The real-time pattern (the plant's tick): `--period-us P` makes ping send a
//! round every P us on the clock instead of after each echo, `--fanout N` sends
//! each round to N pongs (`--id 1..N`, topics `/pingpong/ping_I`, `/pingpong/pong_I`)
//! and `--qos best_effort` is the real-time QoS. Ping then prints the latency
//! of every echo from its round's send, and how many echoes never came.
//! `--progress FILE` (ping): the rounds begun so far, every 100 rounds, as the
//! plant writes its steps (bench.sh reads the machine's CPU between two counts).

use std::{
    process::ExitCode,
    time::{Duration, Instant},
};

use futures::{pin_mut, StreamExt};
use mas_msgs::{qos, Control, Time};
use mas_node::{
    discovery::{wait_for_matches, Requirement},
    domain::DomainConfig,
    node::{create_node, create_publisher, create_subscription, spawn_spinner, write_progress, NodeSettings},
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
    /// ping: pongs per round (1: the base topics)
    fanout: usize,
    /// pong: which of the fan-out it is (None: the base topics)
    id: Option<usize>,
    /// ping: a round every this long on the clock (None: after each echo)
    period: Option<Duration>,
    qos: qos::QosKind,
    /// ping: where the rounds sent so far go
    progress: Option<std::path::PathBuf>,
}

fn usage() -> &'static str {
    "usage: pingpong --role ping|pong [--count N] [--warmup N] [--runtime current|multi] [--discovery-timeout SECS] \
     [--qos reliable|best_effort] [ping: --fanout N --period-us P --progress FILE] [pong: --id I]"
}

/// (ping topic, pong topic) of pong `id` (None: the base pair).
fn topics(id: Option<usize>) -> (String, String) {
    match id {
        None => (PING_TOPIC.to_owned(), PONG_TOPIC.to_owned()),
        Some(i) => (format!("{PING_TOPIC}_{i}"), format!("{PONG_TOPIC}_{i}")),
    }
}

fn pong_name(id: Option<usize>) -> String {
    id.map_or("/pong".to_owned(), |i| format!("/pong_{i}"))
}

fn parse_args(mut it: impl Iterator<Item = String>) -> Result<Args, String> {
    let mut role = None;
    let mut args = Args {
        role: Role::Ping,
        count: 1000,
        warmup: 100,
        multi_thread: false,
        discovery_timeout: Duration::from_secs(30),
        fanout: 1,
        id: None,
        period: None,
        qos: qos::QosKind::Reliable,
        progress: None,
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
            "--fanout" => {
                let v = value()?;
                args.fanout = v
                    .parse()
                    .ok()
                    .filter(|n| (1..=1000).contains(n))
                    .ok_or_else(|| format!("--fanout '{v}': expected an integer in 1..=1000"))?;
            }
            "--id" => {
                let v = value()?;
                args.id = Some(
                    v.parse()
                        .ok()
                        .filter(|n| (1..=1000).contains(n))
                        .ok_or_else(|| format!("--id '{v}': expected an integer in 1..=1000"))?,
                );
            }
            "--period-us" => {
                let v = value()?;
                let us: u64 = v
                    .parse()
                    .ok()
                    .filter(|us| (1..=10_000_000).contains(us))
                    .ok_or_else(|| format!("--period-us '{v}': expected an integer in 1..=10000000"))?;
                args.period = Some(Duration::from_micros(us));
            }
            "--progress" => args.progress = Some(value()?.into()),
            "--qos" => {
                let v = value()?;
                args.qos = v.parse().map_err(|e| format!("--qos: {e}"))?;
            }
            "-h" | "--help" => return Err(usage().to_owned()),
            other => return Err(format!("unknown argument '{other}'; {}", usage())),
        }
    }
    args.role = role.ok_or_else(|| format!("--role is required; {}", usage()))?;
    match args.role {
        Role::Ping if args.id.is_some() => return Err("--id is for pong; ping takes --fanout".into()),
        Role::Pong if args.fanout > 1 || args.period.is_some() || args.progress.is_some() => {
            return Err("--fanout, --period-us and --progress are for ping; pong takes --id".into())
        }
        Role::Ping if args.fanout > 1 && args.period.is_none() => {
            return Err("--fanout N > 1 needs --period-us: only a paced ping sends one round to many".into())
        }
        _ => {}
    }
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

/// "min ..  median ..  p90 ..  p99 ..  max ..  (mean ..)" of sorted microseconds.
fn summary(sorted: &[f64]) -> String {
    let mean = sorted.iter().sum::<f64>() / sorted.len().max(1) as f64;
    format!(
        "min {:.1}  median {:.1}  p90 {:.1}  p99 {:.1}  max {:.1}  (mean {:.1})",
        percentile(sorted, 0.0),
        percentile(sorted, 50.0),
        percentile(sorted, 90.0),
        percentile(sorted, 99.0),
        percentile(sorted, 100.0),
        mean
    )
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
    let ctx = mas_node::domain::create_context(cfg).map_err(|e| e.to_string())?;
    // this node's name, and per peer: (topic out, topic in, peer)
    let (name, links): (String, Vec<(String, String, String)>) = match args.role {
        Role::Ping => {
            let ids: Vec<Option<usize>> = if args.fanout == 1 {
                vec![None]
            } else {
                (1..=args.fanout).map(Some).collect()
            };
            let links = ids
                .into_iter()
                .map(|id| {
                    let (ping, pong) = topics(id);
                    (ping, pong, pong_name(id))
                })
                .collect();
            ("/ping".to_owned(), links)
        }
        Role::Pong => {
            let (ping, pong) = topics(args.id);
            (pong_name(args.id), vec![(pong, ping, "/ping".to_owned())])
        }
    };
    let name = name.as_str();
    let mut node = create_node(&ctx, &NodeSettings::new(name).enable_rosout(false)).map_err(|e| e.to_string())?;
    let q = args.qos.profile(qos::LOCKSTEP_DEFAULT_DEPTH);
    let mut publishers = Vec::new();
    let mut subs = Vec::new();
    for (out_topic, in_topic, _) in &links {
        publishers.push(create_publisher::<Control>(&ctx, &mut node, out_topic, &q).map_err(|e| e.to_string())?);
        subs.push(create_subscription::<Control>(&ctx, &mut node, in_topic, &q).map_err(|e| e.to_string())?);
    }
    let spinner = spawn_spinner(&mut node).map_err(|e| e.to_string())?;
    let peers: Vec<&str> = links.iter().map(|l| l.2.as_str()).collect();
    eprintln!(
        "{name}: domain {} ({}), {}, waiting for {} ...",
        cfg.domain_id,
        cfg.range,
        args.qos,
        peers.join(", ")
    );

    let t0 = Instant::now();
    let reqs: Vec<Requirement> = links
        .iter()
        .zip(publishers.iter().zip(&subs))
        .flat_map(|((out_topic, in_topic, peer), (p, s))| {
            [
                Requirement::new(p, out_topic.clone(), 1).peers([peer.clone()]),
                Requirement::new(s, in_topic.clone(), 1).peers([peer.clone()]),
            ]
        })
        .collect();
    let matched = wait_for_matches(&node, &reqs, args.discovery_timeout)
        .await
        .map_err(|e| e.to_string());

    let result = match (matched, args.period) {
        (Ok(()), period) => {
            eprintln!("{name}: matched in {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
            match period {
                Some(period) => paced(&args, period, &publishers, &subs).await,
                None => exchange(&args, name, &publishers[0], &subs[0]).await,
            }
        }
        (Err(e), _) => Err(e),
    };

    // Orderly shutdown on every path: entities, then node + spinner, then
    // (at return) the context.
    drop(reqs);
    drop(subs);
    drop(publishers);
    if let Err(e) = spinner.shutdown(node, Duration::from_secs(2)).await {
        eprintln!("{name}: {e}");
    }
    result
}

/// Ping on the clock: round k goes to every pong at its tick, whatever has come back; each
/// echo's latency counts from its round's send. Best effort may lose either way: a lost echo is
/// counted, not waited for.
async fn paced(
    args: &Args,
    period: Duration,
    publishers: &[Publisher<Control>],
    subs: &[Subscription<Control>],
) -> Result<(), String> {
    let n = publishers.len();
    let total = args.warmup + args.count;
    let mut merged = futures::stream::select_all(
        subs.iter()
            .enumerate()
            .map(|(i, s)| Box::pin(s.async_stream().map(move |r| (i, r)))),
    );
    let mut sent_at: Vec<Option<Instant>> = vec![None; total];
    let mut seen = vec![false; n * total];
    let mut lat_us = Vec::with_capacity(n * args.count);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let mut k = 0usize;
    let mut cpu_from = (cpu_s(), Instant::now());
    let mut cpu = (0.0, 0.0);
    // after the last round: how long its echoes may take
    let mut drain_until = None;
    eprintln!("ping: running, {n} pongs, a round every {} us", period.as_micros());
    while !(k == total && lat_us.len() == n * args.count) {
        let deadline = drain_until.unwrap_or_else(|| Instant::now() + REPLY_TIMEOUT);
        tokio::select! {
            biased;
            item = merged.next() => match item {
                Some((i, Ok((m, _)))) => {
                    let s = m.step as usize;
                    if let Some(Some(t)) = sent_at.get(s) {
                        if m != msg(m.step, i as f64) {
                            return Err(format!("ping: echo {m:?} of pong {} differs from what was sent", i + 1));
                        }
                        if !std::mem::replace(&mut seen[s * n + i], true) && s >= args.warmup {
                            lat_us.push(t.elapsed().as_secs_f64() * 1e6);
                        }
                    }
                }
                Some((i, Err(e))) => return Err(format!("ping: receive error from pong {}: {e}", i + 1)),
                None => return Err("ping: every echo stream ended".to_owned()),
            },
            _ = ticker.tick(), if k < total => {
                if k == args.warmup {
                    cpu_from = (cpu_s(), Instant::now());
                }
                sent_at[k] = Some(Instant::now());
                for (i, p) in publishers.iter().enumerate() {
                    p.async_publish(msg(k as u64, i as f64))
                        .await
                        .map_err(|e| format!("ping: publish of round {k} to pong {} failed: {e}", i + 1))?;
                }
                k += 1;
                if let Some(p) = args.progress.as_deref().filter(|_| k.is_multiple_of(100) || k == total) {
                    write_progress(p, k as u64);
                }
                if k == total {
                    cpu = (cpu_s() - cpu_from.0, cpu_from.1.elapsed().as_secs_f64());
                    drain_until = Some(Instant::now() + REPLY_TIMEOUT);
                }
            }
            _ = tokio::time::sleep_until(deadline.into()), if drain_until.is_some() => break,
        }
    }
    for _ in 0..3 {
        for p in publishers {
            let _ = p.async_publish(msg(STOP_STEP, 0.0)).await;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let expected = n * args.count;
    lat_us.sort_by(f64::total_cmp);
    let late = lat_us.iter().filter(|l| **l > period.as_secs_f64() * 1e6).count();
    println!(
        "rounds: {} measured (after {} warm-up), one every {} us to {n} pongs ({})",
        args.count,
        args.warmup,
        period.as_micros(),
        args.qos
    );
    println!(
        "echoes: {} of {expected} came back, {} later than one period",
        lat_us.len(),
        late
    );
    println!("latency us: {}", summary(&lat_us));
    println!(
        "CPU us per round (ping process, all its threads): {:.1}; busy {:.0} % of one core",
        cpu.0 / args.count.max(1) as f64 * 1e6,
        cpu.0 / cpu.1 * 100.0
    );
    if lat_us.is_empty() {
        Err("ping: no echo came back".to_owned())
    } else {
        Ok(())
    }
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
                if let Some(p) = args.progress.as_deref().filter(|_| i.is_multiple_of(100)) {
                    write_progress(p, i);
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
                    println!(
                        "round trips: {} measured (after {} warm-up), {} timed out (> {:?})",
                        rtts_us.len(),
                        args.warmup,
                        timeouts,
                        REPLY_TIMEOUT
                    );
                    println!("RTT us: {}", summary(&rtts_us));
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
