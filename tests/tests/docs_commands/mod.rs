//! The command checker of `docs::every_command_shown_exists_with_every_flag_shown`: a command
//! line shown in the docs is cut into commands (at `&&`, `;`, `|`, `&`), and each command of
//! ours is checked: a script exists and every `--flag` shown is in its `--help`; a binary exists,
//! and for `mas` its subcommand and every flag are in `mas SUB --help`; a `ros2` command has a
//! verb (and a sub-verb) the ros2 CLI has; `cargo bench --bench B` names a bench; every path of
//! the repository a command names exists.

use std::collections::HashMap;
use std::process::Command;
use systest::root;

/// Scripts whose `--help` prints their usage (others run when called: deps.sh, tests/run.sh).
const HELPFUL: &[&str] = &[
    "launch_scripts/bench.sh",
    "launch_scripts/drop_link.sh",
    "launch_scripts/fault_study.sh",
    "launch_scripts/keystore.sh",
    "launch_scripts/kill_agent.sh",
    "launch_scripts/launch.sh",
    "launch_scripts/run.sh",
    "launch_scripts/soak.sh",
    "tests/ros2/match_times.sh",
    "tests/ros2/param_call_times.sh",
];

/// The ros2 CLI's verbs and, for those the docs use, their sub-verbs (ros2cli, Kilted).
const ROS2: &[(&str, &[&str])] = &[
    (
        "topic",
        &["list", "echo", "info", "hz", "pub", "bw", "type", "find", "delay"],
    ),
    ("param", &["list", "get", "set", "describe", "dump", "load", "delete"]),
    ("node", &["list", "info"]),
    ("bag", &["info", "play", "record", "list", "convert", "reindex"]),
    ("service", &["list", "call", "type", "find"]),
    (
        "security",
        &[
            "create_enclave",
            "create_keystore",
            "create_permission",
            "generate_artifacts",
            "list_enclaves",
        ],
    ),
    ("launch", &[]),
    ("run", &[]),
    ("interface", &["list", "show", "package", "packages", "proto"]),
    ("daemon", &["start", "stop", "status"]),
];

/// The binaries `tests/run.sh` builds, as commands (`target/release/X` or bare).
const BINARIES: &[&str] = &[
    "mas",
    "leader",
    "follower",
    "plant",
    "recorder",
    "pingpong",
    "dds_forger",
];

/// Top folders of the repository: a word starting with one of them is a path that must exist.
const TOP: &[&str] = &[
    "launch_scripts/",
    "tests/",
    "agents/",
    "msgs/",
    "leader/",
    "vendor/",
    "docs/",
];

#[derive(Default)]
pub struct Checker {
    pub failures: Vec<String>,
    pub counts: HashMap<&'static str, usize>,
    help: HashMap<String, Option<String>>,
}

fn clean(w: &str) -> &str {
    w.trim_matches(|c| matches!(c, '[' | ']' | '(' | ')' | ',' | '"' | '\'' | ':'))
}

impl Checker {
    fn count(&mut self, kind: &'static str) {
        *self.counts.entry(kind).or_default() += 1;
    }

    fn fail(&mut self, at: &str, cmd: &str, why: String) {
        self.failures.push(format!("{at}: `{cmd}`: {why}"));
    }

    /// The `--help` text of a program (run once), or None if it cannot be run.
    fn help_of(&mut self, program: &[&str]) -> Option<String> {
        let key = program.join(" ");
        if let Some(h) = self.help.get(&key) {
            return h.clone();
        }
        let (exe, args) = program.split_first().unwrap();
        let out = Command::new(exe)
            .args(args)
            .arg("--help")
            .current_dir(root())
            .output()
            .ok();
        // a usage printed with an error status counts (pingpong, drop_link.sh)
        let h = out
            .map(|o| {
                let text = format!(
                    "{}{}",
                    String::from_utf8_lossy(&o.stdout),
                    String::from_utf8_lossy(&o.stderr)
                );
                (o.status.success(), text)
            })
            .filter(|(ok, text)| *ok || text.to_lowercase().contains("usage:"))
            .map(|(_, text)| text);
        self.help.insert(key, h.clone());
        h
    }

    /// A code block's line: every command on it.
    pub fn line(&mut self, at: &str, line: &str) {
        let line = line.split_once(" #").map_or(line, |(a, _)| a);
        // a host prompt (`hostA$ `)
        let line = match line.split_once("$ ") {
            Some((host, rest)) if !host.is_empty() && host.chars().all(|c| c.is_alphanumeric()) => rest,
            _ => line,
        };
        let line = line.replace("2>&1", "").replace("&&", ";").replace(['|', '&'], ";");
        for cmd in line.split(';') {
            let words: Vec<&str> = cmd.split_whitespace().collect();
            self.command(at, cmd.trim(), &words, false);
        }
    }

    /// Inline code: checked when it starts with a command of ours.
    pub fn inline(&mut self, at: &str, span: &str) {
        let words: Vec<&str> = span.split_whitespace().collect();
        self.command(at, span, &words, true);
    }

    fn command(&mut self, at: &str, cmd: &str, words: &[&str], inline: bool) {
        // leading env assignments and wrappers
        let mut w = words;
        while let Some((first, rest)) = w.split_first() {
            if first.contains('=') && !first.starts_with('-')
                || ["export", "bash", "nice", "sudo", "time"].contains(first)
            {
                w = rest;
            } else {
                break;
            }
        }
        let Some((&first, args)) = w.split_first() else { return };
        let name = first.rsplit('/').next().unwrap_or(first);
        let script = if first.ends_with(".sh") && TOP.iter().any(|t| first.starts_with(t)) {
            Some(first.to_string())
        } else if first.ends_with(".sh") && !first.contains('/') && root().join("launch_scripts").join(first).exists() {
            Some(format!("launch_scripts/{first}"))
        } else {
            None
        };
        if let Some(s) = script {
            return self.script(at, cmd, &s, args);
        }
        // a bare binary name is a command when it has arguments (not a word of a table row)
        let is_bin = first.starts_with("target/release/") || BINARIES.contains(&first) && !args.is_empty();
        if is_bin {
            return self.binary(at, cmd, name, args);
        }
        if first == "ros2" && !args.is_empty() {
            return self.ros2(at, cmd, args);
        }
        if first == "cargo" && args.first() == Some(&"bench") {
            if let Some(i) = args.iter().position(|a| *a == "--bench") {
                self.count("binary");
                let b = args.get(i + 1).copied().unwrap_or("");
                if !root().join("agents/benches").join(format!("{b}.rs")).exists() {
                    self.fail(at, cmd, format!("no bench {b} (agents/benches/{b}.rs)"));
                }
            }
        }
        if !inline {
            self.paths(at, cmd, w);
        }
    }

    /// Every repository path a command line names exists.
    fn paths(&mut self, at: &str, cmd: &str, words: &[&str]) {
        for word in words.iter().map(|w| clean(w)) {
            let word = word.split_once('=').map_or(word, |(_, v)| v);
            if TOP.iter().any(|t| word.starts_with(t)) && !word.contains(['*', '<']) && !word.contains("...") {
                self.count("path");
                if !root().join(word).exists() {
                    self.fail(at, cmd, format!("{word} does not exist"));
                }
            }
        }
    }

    fn flags<'a>(args: &[&'a str]) -> Vec<&'a str> {
        args.iter()
            .take_while(|a| **a != "--ros-args" && **a != "--")
            .map(|a| clean(a))
            .filter(|a| a.starts_with("--") && a.len() > 2)
            .map(|a| a.split_once('=').map_or(a, |(f, _)| f))
            .collect()
    }

    fn script(&mut self, at: &str, cmd: &str, script: &str, args: &[&str]) {
        self.count("script");
        if !root().join(script).is_file() {
            return self.fail(at, cmd, format!("{script} does not exist"));
        }
        self.paths(at, cmd, args);
        let flags = Self::flags(args);
        if flags.is_empty() || script == "tests/run.sh" {
            return; // tests/run.sh passes its arguments to cargo nextest
        }
        if !HELPFUL.contains(&script) {
            return self.fail(at, cmd, format!("{script} has no --help to check {flags:?} against"));
        }
        let help = self.help_of(&["bash", script]).unwrap_or_default();
        for f in flags {
            self.count("script flag");
            if !help.contains(&format!("{f} ")) && !help.contains(&format!("{f}]")) && !help.contains(&format!("{f}\n"))
            {
                self.fail(at, cmd, format!("{script} --help does not list {f}"));
            }
        }
    }

    fn binary(&mut self, at: &str, cmd: &str, name: &str, args: &[&str]) {
        self.count("binary");
        let path = ["target/release", "target/release/examples"]
            .iter()
            .map(|d| root().join(d).join(name))
            .find(|p| p.is_file());
        let Some(path) = path else {
            return self.fail(at, cmd, format!("no binary {name} in target/release"));
        };
        let exe = path.to_string_lossy().to_string();
        let (program, args): (Vec<&str>, &[&str]) = if name == "mas" {
            let Some(sub) = args
                .first()
                .map(|s| clean(s))
                .filter(|s| !s.starts_with('-') && !s.is_empty())
            else {
                return;
            };
            self.count("mas");
            (vec![&exe, sub], &args[1..])
        } else {
            (vec![&exe], args)
        };
        let Some(help) = self.help_of(&program) else {
            let sub: String = program[1..].iter().map(|s| format!(" {s}")).collect();
            return self.fail(at, cmd, format!("`{name}{sub} --help` fails"));
        };
        self.paths(at, cmd, args);
        for f in Self::flags(args) {
            self.count(if name == "mas" { "mas flag" } else { "binary" });
            if !help.contains(&format!("{f} ")) && !help.contains(&format!("{f}\n")) {
                self.fail(
                    at,
                    cmd,
                    format!("{name} {} --help does not list {f}", program[1..].join(" ")),
                );
            }
        }
    }

    fn ros2(&mut self, at: &str, cmd: &str, args: &[&str]) {
        self.count("ros2");
        let verb = clean(args[0]);
        let Some((_, subs)) = ROS2.iter().find(|(v, _)| *v == verb) else {
            return self.fail(at, cmd, format!("ros2 has no verb {verb}"));
        };
        if subs.is_empty() {
            return;
        }
        let Some(sub) = args.get(1).map(|s| clean(s)) else {
            return;
        };
        for s in sub.split('/') {
            if !subs.contains(&s) {
                self.fail(at, cmd, format!("ros2 {verb} has no sub-verb {s}"));
            }
        }
    }
}
