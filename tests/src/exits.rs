//! The exit check every launch passes through when it ends (docs/src/faults.md: any exit that a
//! test did not inject fails the test that saw it, restarted or not). `launch.sh` writes each
//! node's exit to `run/events.log`; the helpers that inject an exit (`kill_agent`, `signal`)
//! record it here, and a test that expects a node's own failure declares it ([`expect_exit`]).

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// (run dir, node, rc) of every exit a test injected or expects, in this test binary.
static INJECTED: Mutex<Vec<(PathBuf, String, i32)>> = Mutex::new(Vec::new());

/// Declares that node `node` of the launch writing to `out` will exit with `rc` once more (a
/// kill: 128 + the signal; a panic: 101; a verdict: 1-4).
pub fn expect_exit(out: &Path, node: &str, rc: i32) {
    INJECTED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((out.to_path_buf(), node.to_string(), rc));
}

fn injected(out: &Path, node: &str, rc: i32) -> usize {
    INJECTED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .filter(|(o, n, r)| o == out && n == node && *r == rc)
        .count()
}

/// Sends `sig` to node `name` of the launch in `out`; returns its pid. SIGKILL and SIGTERM are
/// recorded as injected exits (rc 128 + sig); any other signal is not: SIGSTOP and SIGCONT end
/// nothing, and an exit by SIGABRT or SIGSEGV is a crash, which the exit check reports.
pub fn signal(out: &Path, name: &str, sig: i32) -> i32 {
    let pid = crate::pid_of(out, name);
    if sig == libc::SIGKILL || sig == libc::SIGTERM {
        expect_exit(out, name, 128 + sig);
    }
    // SAFETY: kill(2) of a node this test started (through launch.sh).
    let r = unsafe { libc::kill(pid, sig) };
    assert_eq!(
        r,
        0,
        "kill({pid}, {sig}) of {name}: {}",
        std::io::Error::last_os_error()
    );
    pid
}

/// An exit (or a panic in a node's log) that no test injected or expected.
#[derive(Debug, Clone, PartialEq)]
pub struct Unexpected {
    pub node: String,
    /// None: a "panicked at" in the log of a node whose exits were all injected.
    pub rc: Option<i32>,
    /// The events.log line, or the log line of the panic.
    pub what: String,
    /// The last lines of logs/NODE.log.
    pub log_tail: String,
}

impl fmt::Display for Unexpected {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self.rc {
            Some(rc) => write!(f, "{} exited rc={rc}, not injected ({})", self.node, self.what)?,
            None => write!(f, "{} panicked ({})", self.node, self.what)?,
        }
        write!(f, "\n  logs/{}.log ends:\n{}", self.node, self.log_tail)
    }
}

fn log_tail(out: &Path, node: &str) -> String {
    let log = node_log(out, node);
    let tail: Vec<&str> = log.lines().rev().take(12).collect();
    tail.into_iter()
        .rev()
        .map(|l| format!("    {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// `out/run/events.log`, what launch.sh wrote of the run's exits and restarts ("" if none).
pub fn events_log(out: &Path) -> String {
    std::fs::read_to_string(out.join("run/events.log")).unwrap_or_default()
}

/// How many times events.log says `name` was restarted.
pub fn restarts(out: &Path, name: &str) -> usize {
    let line = format!(" restart {name}");
    events_log(out).lines().filter(|l| l.ends_with(&line)).count()
}

/// The plant's step in events.log's line of `name`'s first exit: launch.sh writes the plant's
/// progress into it when it sees the exit.
pub fn step_at_exit(out: &Path, name: &str) -> u64 {
    let ev = events_log(out);
    let exit = format!(" exit {name} ");
    ev.lines()
        .find(|l| l.contains(&exit))
        .and_then(|l| l.split("step=").nth(1))
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no exit of {name} with a step in events.log:\n{ev}"))
}

/// `out/logs/NAME.log`, a node's log ("" if it wrote none).
pub fn node_log(out: &Path, name: &str) -> String {
    std::fs::read_to_string(out.join("logs").join(format!("{name}.log"))).unwrap_or_default()
}

/// (node, rc, line) of every "exit NAME pid=P rc=RC" of `out/run/events.log`.
pub fn exits(out: &Path) -> Vec<(String, i32, String)> {
    events_log(out)
        .lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            let i = w.iter().position(|x| *x == "exit")?;
            let rc = w.get(i + 3)?.strip_prefix("rc=")?.parse().ok()?;
            Some((w.get(i + 1)?.to_string(), rc, l.to_string()))
        })
        .collect()
}

/// Every non-zero exit in `out/run/events.log` beyond those injected for that node and rc, and
/// every "panicked at" in `out/logs/*.log` of a node with no injected panic (rc 101).
pub fn unexpected_exits(out: &Path) -> Vec<Unexpected> {
    let mut seen: Vec<(String, i32)> = Vec::new();
    let mut bad = Vec::new();
    for (node, rc, line) in exits(out).into_iter().filter(|e| e.1 != 0) {
        seen.push((node.clone(), rc));
        let n = seen.iter().filter(|s| s.0 == node && s.1 == rc).count();
        if n > injected(out, &node, rc) {
            let log_tail = log_tail(out, &node);
            bad.push(Unexpected {
                node,
                rc: Some(rc),
                what: line,
                log_tail,
            });
        }
    }
    let mut logs: Vec<PathBuf> = std::fs::read_dir(out.join("logs"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    logs.sort();
    for p in logs.iter().filter(|p| p.extension().is_some_and(|e| e == "log")) {
        let node = p.file_stem().unwrap().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(p).unwrap_or_default();
        let Some(line) = text.lines().find(|l| l.contains("panicked at")) else {
            continue;
        };
        if injected(out, &node, 101) > 0 || bad.iter().any(|b| b.node == node && b.rc == Some(101)) {
            continue;
        }
        let log_tail = log_tail(out, &node);
        bad.push(Unexpected {
            node,
            rc: None,
            what: line.to_string(),
            log_tail,
        });
    }
    bad
}

/// The nodes (`/leader`, `/plant`, `/follower_J`) an error line names, as log names.
fn named_nodes(text: &str) -> Vec<String> {
    let mut names = Vec::new();
    for (i, _) in text.match_indices('/') {
        let rest = &text[i + 1..];
        let name: String = if let Some(r) = rest.strip_prefix("follower_") {
            let digits: String = r.chars().take_while(|c| c.is_ascii_digit()).collect();
            if digits.is_empty() {
                continue;
            }
            format!("follower_{digits}")
        } else if rest.starts_with("leader") || rest.starts_with("plant") {
            rest.chars().take_while(|c| c.is_ascii_alphabetic()).collect()
        } else {
            continue;
        };
        if !names.contains(&name) {
            names.push(name);
        }
    }
    names
}

/// Panics, naming each node, rc and its log's tail, if [`unexpected_exits`] found any; with
/// the log tails of the nodes their error lines name (the follower the plant waited for).
pub fn assert_exits_injected(out: &Path) {
    let bad = unexpected_exits(out);
    if !bad.is_empty() {
        let list: Vec<String> = bad.iter().map(|b| b.to_string()).collect();
        let errors: String = bad
            .iter()
            .flat_map(|b| b.log_tail.lines().filter(|l| l.contains("error")))
            .collect();
        let named: Vec<String> = named_nodes(&errors)
            .into_iter()
            .filter(|n| !bad.iter().any(|b| &b.node == n))
            .map(|n| format!("  logs/{n}.log ends:\n{}", log_tail(out, &n)))
            .collect();
        panic!(
            "{} exit(s) that the test did not inject in {}:\n{}\n{}\nevents.log:\n{}",
            bad.len(),
            out.display(),
            list.join("\n"),
            named.join("\n"),
            std::fs::read_to_string(out.join("run/events.log")).unwrap_or_default()
        );
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_error_line_names_its_nodes() {
        let e = "error: plant: no control from /follower_1 for step 1200 (/follower_12, /leader/state, /plant)";
        assert_eq!(super::named_nodes(e), ["follower_1", "follower_12", "leader", "plant"]);
        assert!(super::named_nodes("/follower_/x /tmp/a").is_empty());
    }
}
