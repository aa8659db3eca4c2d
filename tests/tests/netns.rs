//! Several hosts: leader, followers and plant in different network namespaces joined by veth
//! pairs on a bridge (tests/netns/hosts.sh), DDS discovery by multicast across real interfaces
//! (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET); then packet loss on one host's link. Needs root
//! (CI runs as root); elsewhere the test says so and passes without running.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use systest::*;

const BASE: u32 = 150;

/// Namespaces PREFIX-h1..h4 (+ switch), removed on drop.
struct Hosts(String);

impl Hosts {
    fn up(prefix: &str, subnet: u8) -> Option<Hosts> {
        if unsafe { libc::geteuid() } != 0 {
            note(
                "SKIPPED",
                "netns::agents_on_four_hosts_with_a_lossy_link_still_compute_the_in_process_run",
                0,
                &["network namespaces need root".into()],
            );
            return None;
        }
        let h = Hosts(prefix.to_string());
        h.script(&["down", prefix]);
        let o = h.script(&["up", prefix, "4", &subnet.to_string()]);
        assert!(
            o.status.success(),
            "hosts.sh up: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        Some(h)
    }
    fn script(&self, args: &[&str]) -> std::process::Output {
        Command::new("bash")
            .arg(root().join("tests/netns/hosts.sh"))
            .args(args)
            .output()
            .expect("hosts.sh")
    }
    /// `cmd` as a process on host i.
    fn on(&self, i: u32, program: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &format!("{}-h{i}", self.0),
            "env",
            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET",
        ])
        .arg(program)
        .args(args)
        .stdout(std::process::Stdio::null());
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        self.script(&["down", &self.0]);
    }
}

/// One lockstep run across the hosts: plant + recorder on h1, leader on h2, followers 1-2 on
/// h3, 3-4 on h4; the record goes to `out`.
fn run_across(h: &Hosts, sc: &Path, out: &Path, d: u32) {
    let s = sc.to_str().unwrap();
    let o = out.to_str().unwrap();
    let log = |name: &str| std::fs::File::create(out.with_extension(format!("{name}.log"))).unwrap();
    let spawn = |name: &str, host: u32, b: &str, args: &[&str]| {
        let mut c = h.on(host, &bin(b), args);
        c.stderr(log(name));
        Group::spawn(name, c, d)
    };
    let mut recorder = spawn("recorder", 1, "recorder", &["--scenario", s, "--out", o]);
    let _leader = spawn("leader", 2, "leader", &["--scenario", s]);
    let _f: Vec<Group> = (1..=4)
        .map(|j| {
            spawn(
                &format!("follower_{j}"),
                if j <= 2 { 3 } else { 4 },
                "follower",
                &["--scenario", s, "--index", &j.to_string()],
            )
        })
        .collect();
    let mut plant = spawn("plant", 1, "plant", &["--scenario", s]);
    let read = |n: &str| std::fs::read_to_string(out.with_extension(format!("{n}.log"))).unwrap_or_default();
    let st = plant.wait_timeout(Duration::from_secs(240));
    assert!(st.success(), "plant failed: {}", read("plant"));
    let st = recorder.wait_timeout(Duration::from_secs(60));
    assert!(st.success(), "recorder failed: {}", read("recorder"));
    // the exit check of hand-started nodes: none panicked
    for n in PAPER_NODES {
        let log = read(n);
        assert!(!log.contains("panicked at"), "{n} panicked:\n{log}");
    }
}

#[test]
fn agents_on_four_hosts_with_a_lossy_link_still_compute_the_in_process_run() {
    let Some(h) = Hosts::up(&format!("m{}", std::process::id() % 100_000), 77) else {
        return;
    };
    let tmp = systest::tempdir();
    // a generous deadline: a lost sample is repaired by the reliable protocol, which takes
    // a heartbeat period or more
    let sc = tmp.path().join("s.toml");
    resolve(&["timing.t_end=0.8", "timing.deadline_ms=8000"], &sc);
    let sim = tmp.path().join("sim");
    simulate(&sc, &sim);
    let want = sim.join("trajectories.csv");

    // 1. clean links: discovery and every sample cross the bridge
    let clean = tmp.path().join("clean");
    run_across(&h, &sc, &clean, domain(BASE));
    assert_same_record(
        &clean.join("trajectories.csv"),
        &want,
        &format!("clean network; {}", misses_context(&clean.join("summary.json"))),
    );

    // 2. host 4 (followers 3 and 4) loses 3 % of its outgoing UDP and its link is shaped; netem
    //    where the kernel has it (delay), else nftables (loss) and tbf (rate)
    let netem = h.script(&["netem", &h.0, "4", "delay", "2ms", "loss", "3%"]);
    let how = if netem.status.success() {
        "netem delay 2ms loss 3%"
    } else {
        let o = h.script(&["loss", &h.0, "4", "3"]);
        assert!(o.status.success(), "nft: {}", String::from_utf8_lossy(&o.stderr));
        let o = h.script(&["shape", &h.0, "4", "20mbit"]);
        assert!(o.status.success(), "tbf: {}", String::from_utf8_lossy(&o.stderr));
        "nftables 3 % UDP loss + tbf 20 mbit (no netem in this kernel)"
    };
    let lossy = tmp.path().join("lossy");
    run_across(&h, &sc, &lossy, domain(BASE));
    let s = read_json(&lossy.join("summary.json"));
    assert_eq!(s["distributed"]["missing_samples"], 0, "{how}: {}", s["distributed"]);
    assert_same_record(
        &lossy.join("trajectories.csv"),
        &want,
        &format!(
            "{how}: every lost sample was repaired in time, so the run is the in-process one; {}",
            misses_context(&lossy.join("summary.json"))
        ),
    );
    if !netem.status.success() {
        // the loss really happened
        let o = Command::new("ip")
            .args(["netns", "exec", &format!("{}-h4", h.0), "nft", "list", "ruleset"])
            .output()
            .unwrap();
        let rules = String::from_utf8_lossy(&o.stdout);
        let dropped: u64 = rules
            .split("counter packets ")
            .nth(1)
            .and_then(|t| t.split_whitespace().next())
            .and_then(|t| t.parse().ok())
            .unwrap_or(0);
        assert!(dropped > 10, "{how}: only {dropped} packets dropped: {rules}");
        eprintln!("{how}: {dropped} packets dropped, run identical to in-process");
    }
}
