//! The layer rule of `lib.rs`: a module imports only layers below its own.

use std::path::{Path, PathBuf};

/// Layers from the bottom; a module of rank r may use `crate::m` only for m of rank < r.
const RANKS: &[(&str, u32)] = &[
    ("bounds", 0),
    ("error", 0),
    ("control", 1),
    ("plant", 1),
    ("scenario", 2),
    ("record", 3),
    ("sim", 4),
    ("protocol", 5),
    ("report", 5),
    ("dst", 6),
    ("node", 7),
];

fn rank(module: &str) -> Option<u32> {
    RANKS.iter().find(|(m, _)| *m == module).map(|(_, r)| *r)
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `crate::NAME` references outside comments, with their line numbers.
fn crate_refs(text: &str) -> Vec<(usize, String)> {
    let mut refs = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(p) = rest.find("crate::") {
            let name: String = rest[p + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            refs.push((i + 1, name));
            rest = &rest[p + 7..];
        }
    }
    refs
}

#[test]
fn imports_go_down_only() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    assert!(
        files.len() > 20,
        "found only {} source files under {}",
        files.len(),
        src.display()
    );
    let mut wrong = Vec::new();
    let mut checked = 0;
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .into_owned();
        let top = top.trim_end_matches(".rs");
        if top == "bin" || top == "lib" || top == "layers" {
            continue;
        }
        let own = rank(top).unwrap_or_else(|| panic!("{}: module {top} has no layer in RANKS", rel.display()));
        for (line, used) in crate_refs(&std::fs::read_to_string(f).unwrap()) {
            checked += 1;
            if used == top {
                continue;
            }
            match rank(&used) {
                Some(r) if r < own => {}
                _ => wrong.push(format!(
                    "{}:{line}: {top} (layer {own}) uses crate::{used}",
                    rel.display()
                )),
            }
        }
    }
    assert!(checked > 50, "only {checked} crate:: references found");
    assert!(wrong.is_empty(), "imports up or sideways:\n{}", wrong.join("\n"));
}

/// What a sans-IO machine never names outside comments: runtimes, DDS, clocks, files, sockets.
const NOT_IN_PROTOCOL: &[&str] = &[
    "tokio",
    "ros2_client",
    "rustdds",
    "Instant",
    "SystemTime",
    "std::fs",
    "std::net",
    "std::thread",
];

#[test]
fn the_protocol_machines_do_no_io() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/protocol");
    let mut files = Vec::new();
    sources(&dir, &mut files);
    assert!(
        files.len() >= 10,
        "found only {} files under {}",
        files.len(),
        dir.display()
    );
    let mut wrong = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for w in NOT_IN_PROTOCOL.iter().filter(|w| code.contains(*w)) {
                wrong.push(format!("{}:{}: {w}", f.display(), i + 1));
            }
        }
    }
    assert!(wrong.is_empty(), "I/O in the protocol layer:\n{}", wrong.join("\n"));
}

#[test]
fn the_rule_catches_an_upward_import() {
    let refs = crate_refs("use crate::node::plant; // crate::sim\nlet x = crate::record::columns(1, 2);");
    assert_eq!(refs, vec![(1, "node".to_string()), (2, "record".to_string())]);
}
