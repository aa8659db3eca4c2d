//! Processes a test spawns, each in its own process group and killed with it ([`Group`]), the
//! CPU shares they hold ([`cpu_alone`]), and the waits on a launch's progress.

use crate::node_logs;
use crate::{assert_exits_injected, launch_said, locks, unexpected_exits, Unexpected};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

thread_local! {
    /// 0: this thread holds nothing; n > 0: n groups; usize::MAX: it runs alone.
    static HELD: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Held by a test thread for a group of processes, or for a whole real-time test.
pub struct CpuShare {
    alone: bool,
    _lock: locks::CpuLock,
}

/// Waits until no process started by another test runs on this machine (another thread of this
/// binary, another test process, another checkout's tests), and keeps them waiting until the
/// guard is dropped. Real-time runs need it: the paper's law (|u| ~ 1e3 in its first 0.1 s) does
/// not survive a measurement -> control lag of tens of steps, and two real-time runs (14
/// processes) on two cores made that lag (`a_real_time_run_tracks` diverged 1 in 4 that way).
pub fn cpu_alone() -> CpuShare {
    assert_eq!(HELD.get(), 0, "cpu_alone() must come before this test spawns anything");
    let lock = locks::cpu_exclusive();
    HELD.set(usize::MAX);
    CpuShare {
        alone: true,
        _lock: lock,
    }
}

/// A share for one group; None when this thread already runs alone.
fn cpu_share() -> Option<CpuShare> {
    let held = HELD.get();
    if held == usize::MAX {
        return None;
    }
    let lock = locks::cpu_shared(held > 0);
    HELD.set(held + 1);
    Some(CpuShare {
        alone: false,
        _lock: lock,
    })
}

impl Drop for CpuShare {
    fn drop(&mut self) {
        if self.alone {
            HELD.set(0);
        } else {
            HELD.set(HELD.get().saturating_sub(1));
        }
    }
}

/// A launch that keeps making progress is waited for at most this many times its limit.
pub const PROGRESS_CAP: u32 = 4;

/// A spawned process in its own process group; the whole group is killed on drop. A launch
/// ([`Group::watch`]) passes the exit check when it ends: in [`Group::wait_timeout`], or on drop.
pub struct Group {
    pub child: Child,
    pub name: String,
    /// The run dir of a launch.sh run, checked for un-injected exits once, when it ends.
    run: Option<PathBuf>,
    _cpu: Option<CpuShare>,
}

impl Group {
    /// Spawns `cmd` in a new process group with `ROS_DOMAIN_ID = domain`, once no real-time
    /// test runs on this machine ([`cpu_alone`]).
    pub fn spawn(name: &str, mut cmd: Command, domain: u32) -> Group {
        let cpu = cpu_share();
        cmd.env("ROS_DOMAIN_ID", domain.to_string()).process_group(0);
        let child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Group {
            child,
            name: name.to_string(),
            run: None,
            _cpu: cpu,
        }
    }

    /// This group is a launch.sh run writing to `out`: when it ends, every non-zero exit in
    /// `out/run/events.log` must have been injected ([`unexpected_exits`]).
    pub fn watch(mut self, out: &Path) -> Group {
        self.run = Some(out.to_path_buf());
        self
    }

    /// Waits until it ends (on time-out kills the group and panics); then, for a launch, the
    /// exits that no test injected. A plain group has `limit` in all; a launch has `limit` from
    /// its start or from the last step its plant reached (`run/step`), whichever is later, and
    /// at most [`PROGRESS_CAP`] times `limit` in all: a stall ends it, a run slowed by a loaded
    /// host does not.
    pub fn wait_exits(&mut self, limit: Duration) -> (ExitStatus, Vec<Unexpected>) {
        let mut progress = Progress::new(limit);
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                let bad = self.run.take().map(|r| unexpected_exits(&r)).unwrap_or_default();
                return (s, bad);
            }
            if let Some(r) = &self.run {
                progress.saw(step_now(r));
            }
            if progress.is_over() {
                let context = self
                    .run
                    .take()
                    .map(|r| node_logs::stall_context(&r))
                    .unwrap_or_default();
                self.kill();
                panic!("{} did not finish: {progress}{context}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// [`Group::wait_exits`]; panics, naming node, rc and log tail, on an un-injected exit.
    pub fn wait_timeout(&mut self, limit: Duration) -> ExitStatus {
        let run = self.run.clone();
        let (s, bad) = self.wait_exits(limit);
        if !bad.is_empty() {
            assert_exits_injected(&run.expect("a watched launch"));
        }
        s
    }

    /// Its exit status if it ends within `limit`, else `None`, leaving it running.
    pub fn ended_within(&mut self, limit: Duration) -> Option<ExitStatus> {
        let since = std::time::Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return Some(s);
            }
            if since.elapsed() >= limit {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGINT to the whole group (Ctrl-C), if it still runs; [`Group::wait_timeout`] next.
    pub fn interrupt(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) on our own process group id.
            unsafe {
                libc::kill(-(self.child.id() as i32), libc::SIGINT);
            }
        }
    }

    pub fn kill(&mut self) {
        let pid = self.child.id() as i32;
        // SAFETY: kill(2) on our own process group id.
        unsafe {
            libc::kill(-pid, libc::SIGKILL);
        }
        let _ = self.child.wait();
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        } else {
            // the leader of the group is gone; make sure nothing it started lingers
            // SAFETY: as above.
            unsafe {
                libc::kill(-(self.child.id() as i32), libc::SIGKILL);
            }
        }
        // a launch not waited for: what it saw until now
        if let Some(run) = self.run.take() {
            if !std::thread::panicking() {
                assert_exits_injected(&run);
            }
        }
    }
}

/// Waits until the plant of the launch writing to `out` is at step `k` or later (its progress
/// file `out/run/step`); panics after `limit` without progress (as [`Group::wait_exits`]) or if
/// the launch ended first.
pub fn wait_for_step(launch: &mut Group, out: &Path, k: u64, limit: Duration) -> u64 {
    let mut progress = Progress::new(limit);
    loop {
        let now = step_now(out);
        if let Some(s) = now.filter(|s| *s >= k) {
            return s;
        }
        if let Some(st) = launch.child.try_wait().expect("try_wait") {
            panic!("the launch ended ({st}) before step {k}; {}", launch_said(out));
        }
        progress.saw(now);
        assert!(
            !progress.is_over(),
            "step {k} not reached: {progress}{}",
            node_logs::stall_context(out)
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The time limit of a wait on a launch: `limit` from the start or from the last change of the
/// plant's step, whichever is later, and [`PROGRESS_CAP`] times `limit` in all.
struct Progress {
    limit: Duration,
    start: Instant,
    since: Instant,
    step: Option<u64>,
}

impl Progress {
    fn new(limit: Duration) -> Progress {
        let start = Instant::now();
        Progress {
            limit,
            start,
            since: start,
            step: None,
        }
    }

    /// The step seen now (`None`: none written yet).
    fn saw(&mut self, step: Option<u64>) {
        if step != self.step {
            self.step = step;
            self.since = Instant::now();
        }
    }

    fn is_over(&self) -> bool {
        self.since.elapsed() > self.limit || self.start.elapsed() > self.limit * PROGRESS_CAP
    }
}

impl std::fmt::Display for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} in all, {:?} since the last step ({:?} allowed)",
            self.start.elapsed(),
            self.since.elapsed(),
            self.limit
        )
    }
}

/// The step the plant has reached (`out/run/step`, rewritten every clock period); `None` before
/// it wrote one.
pub fn step_now(out: &Path) -> Option<u64> {
    std::fs::read_to_string(out.join("run/step"))
        .ok()
        .and_then(|t| t.trim().parse::<u64>().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_is_over_without_progress_or_past_the_cap_and_says_how_long() {
        let mut p = Progress::new(Duration::from_secs(3600));
        assert!(!p.is_over());
        p.saw(Some(5));
        assert_eq!(p.step, Some(5));
        let since = p.since;
        p.saw(Some(5));
        assert_eq!(p.since, since, "the same step is no progress");
        p.saw(Some(6));
        assert!(p.since >= since);
        // a zero limit is over at once, progress or not
        let mut z = Progress::new(Duration::ZERO);
        std::thread::sleep(Duration::from_millis(1));
        z.saw(Some(1));
        assert!(z.is_over(), "past PROGRESS_CAP x 0");
        let text = p.to_string();
        assert!(text.contains("in all") && text.ends_with("(3600s allowed)"), "{text}");
    }
}
