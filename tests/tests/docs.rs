//! The docs a newcomer reads: README.md (the front door) and the book under docs/ (mdBook).
//! The book builds without a warning; every relative link and #anchor resolves; every command
//! the pages show (in code blocks, and in inline code that starts with a command of ours)
//! exists with every flag it is shown with; the scenario reference is `mas scenario-reference`'s
//! output; every chapter is in SUMMARY.md. Each failure names file:line and the command.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use systest::{bin, root};

/// README.md and every page of the book, relative to the root.
fn pages() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("docs/src"))
        .expect("docs/src")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| p.strip_prefix(root()).unwrap().to_path_buf())
        .collect();
    v.sort();
    v.insert(0, PathBuf::from("README.md"));
    assert!(v.len() >= 13, "only {} pages: {v:?}", v.len());
    v
}

/// A line of a page: its number, its text, the info string of the code block it is in, and
/// whether it starts inside an inline code span (one that began on the line before).
struct Line {
    no: usize,
    text: String,
    block: Option<String>,
    in_span: bool,
}

fn lines(page: &Path) -> Vec<Line> {
    let text = std::fs::read_to_string(root().join(page)).unwrap();
    let mut block: Option<String> = None;
    let mut in_span = false;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if let Some(info) = l.trim_start().strip_prefix("```") {
            block = match block {
                None => Some(info.trim().to_string()),
                Some(_) => None,
            };
            continue;
        }
        if l.trim().is_empty() {
            in_span = false;
        }
        out.push(Line {
            no: i + 1,
            text: l.to_string(),
            block: block.clone(),
            in_span,
        });
        if block.is_none() && l.matches('`').count() % 2 == 1 {
            in_span = !in_span;
        }
    }
    out
}

/// Text outside inline code spans, and the spans (a span that goes on from the line before
/// counts as one from the line's start).
fn split_code(l: &Line) -> (String, Vec<String>) {
    let (mut prose, mut spans) = (String::new(), Vec::new());
    for (i, part) in l.text.split('`').enumerate() {
        if (i % 2 == 0) != l.in_span {
            prose.push_str(part);
        } else {
            spans.push(part.to_string());
        }
    }
    (prose, spans)
}

/// mdBook's heading id (mdbook-html `id_from_content`, on the heading's text), which GitHub's
/// README anchors also follow for these headings.
fn slug(heading: &str) -> String {
    let text: String = heading.chars().filter(|c| !matches!(c, '`' | '*')).collect();
    text.trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            c if c.is_alphanumeric() || c == '_' || c == '-' => Some(c),
            c if c.is_whitespace() => Some('-'),
            _ => None,
        })
        .collect()
}

/// The anchors of a page: its headings' ids, made unique as mdBook does.
fn anchors(page: &Path) -> HashSet<String> {
    let mut used = HashSet::new();
    for l in lines(page).iter().filter(|l| l.block.is_none()) {
        let t = l.text.trim_start_matches('#');
        if l.text.starts_with('#') && t.starts_with(' ') {
            let id = slug(t);
            let mut unique = id.clone();
            let mut k = 1;
            while !used.insert(unique.clone()) {
                unique = format!("{id}-{k}");
                k += 1;
            }
        }
    }
    used
}

/// The targets of `[text](target)` links outside code.
fn links(prose: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = prose;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        let end = after.find(')').unwrap_or(after.len());
        out.push(after[..end].to_string());
        rest = &after[end..];
    }
    out
}

#[test]
fn every_relative_link_and_anchor_resolves() {
    let mut failures = Vec::new();
    let (mut files, mut anchored) = (0, 0);
    for page in pages() {
        for l in lines(&page).iter().filter(|l| l.block.is_none()) {
            for target in links(&split_code(l).0) {
                if target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                let (file, anchor) = target.split_once('#').unwrap_or((&target, ""));
                let dest = if file.is_empty() {
                    page.clone()
                } else {
                    page.parent().unwrap().join(file)
                };
                let where_ = format!("{}:{}: ({target})", page.display(), l.no);
                if !root().join(&dest).exists() {
                    failures.push(format!("{where_}: {} does not exist", dest.display()));
                    continue;
                }
                files += 1;
                if !anchor.is_empty() {
                    anchored += 1;
                    if !anchors(&dest).contains(anchor) {
                        failures.push(format!(
                            "{where_}: no heading of {} has the id #{anchor}",
                            dest.display()
                        ));
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} broken links:\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(
        files >= 40 && anchored >= 12,
        "only {files} links and {anchored} anchors checked"
    );
}

#[test]
fn every_chapter_is_in_the_summary_and_the_book_builds_without_a_warning() {
    let summary = std::fs::read_to_string(root().join("docs/src/SUMMARY.md")).unwrap();
    let listed: BTreeSet<String> = links(&summary).into_iter().collect();
    for page in pages().iter().skip(1) {
        let name = page.file_name().unwrap().to_string_lossy().to_string();
        assert!(
            name == "SUMMARY.md" || listed.contains(&name),
            "{} is not in docs/src/SUMMARY.md",
            page.display()
        );
    }
    let book = std::fs::read_to_string(root().join("docs/book.toml")).unwrap();
    assert!(
        book.contains("create-missing = false"),
        "docs/book.toml must fail on a missing chapter"
    );
    let mdbook = mdbook();
    let out_dir = systest::tempdir();
    let out = Command::new(&mdbook)
        .args(["build", "docs", "--dest-dir"])
        .arg(out_dir.path())
        .current_dir(root())
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let warned: Vec<&str> = said
        .lines()
        .filter(|l| l.contains("WARN") || l.contains("ERROR"))
        .collect();
    assert!(
        out.status.success() && warned.is_empty(),
        "mdbook build docs: {}\n{said}",
        out.status
    );
    // every chapter became a page, with its text
    let mut pages_built = 0;
    for name in &listed {
        let html = out_dir.path().join(name.replace(".md", ".html"));
        let text = std::fs::read_to_string(&html).unwrap_or_else(|e| panic!("{}: {e}", html.display()));
        let title = std::fs::read_to_string(root().join("docs/src").join(name)).unwrap();
        let title = title.lines().next().unwrap().trim_start_matches("# ");
        assert!(
            text.contains(&title.replace('&', "&amp;")),
            "{}: no title {title:?}",
            html.display()
        );
        pages_built += 1;
    }
    assert!(pages_built >= 12, "only {pages_built} pages");
    // the search box's index (the one feature tests/docs/setup.sh builds mdbook with)
    let index = std::fs::read_dir(out_dir.path())
        .unwrap()
        .any(|e| e.unwrap().file_name().to_string_lossy().starts_with("searchindex"));
    assert!(index, "mdbook wrote no search index");
}

/// The pinned mdbook (tests/docs/setup.sh: cached; installs it when missing).
fn mdbook() -> PathBuf {
    let out = Command::new("bash")
        .arg(root().join("tests/docs/setup.sh"))
        .arg("--print-path")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "tests/docs/setup.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

#[test]
fn the_scenario_reference_is_the_output_of_mas_scenario_reference() {
    let out = Command::new(bin("mas")).arg("scenario-reference").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let want = String::from_utf8(out.stdout).unwrap();
    let path = root().join("docs/src/scenario-reference.md");
    let got = std::fs::read_to_string(&path).unwrap();
    let fix = "regenerate it: target/release/mas scenario-reference > docs/src/scenario-reference.md";
    let (mut g, mut w) = (got.lines(), want.lines());
    for no in 1.. {
        match (g.next(), w.next()) {
            (None, None) => break,
            (a, b) if a == b => {}
            (a, b) => panic!(
                "docs/src/scenario-reference.md:{no} differs from `mas scenario-reference` ({fix}):\n  file:    {}\n  command: {}",
                a.unwrap_or("(end of file)"),
                b.unwrap_or("(end of output)")
            ),
        }
    }
    assert!(want.lines().filter(|l| l.starts_with("| `")).count() >= 50);
}

#[test]
fn the_readme_shows_the_two_commands_as_they_are() {
    let readme = lines(Path::new("README.md"));
    let start = readme
        .iter()
        .position(|l| l.text == "## The two commands")
        .expect("README.md: no section \"The two commands\"");
    let block: Vec<&Line> = readme[start..]
        .iter()
        .skip_while(|l| l.block.is_none())
        .take_while(|l| l.block.is_some())
        .collect();
    let commands: Vec<&str> = block
        .iter()
        .filter_map(|l| l.text.split_whitespace().next())
        .filter(|w| !w.starts_with('#'))
        .collect();
    assert_eq!(
        commands,
        ["launch_scripts/run.sh", "tests/run.sh"],
        "README.md:{}",
        start + 1
    );
    let ci = std::fs::read_to_string(root().join(".ci/run")).unwrap();
    assert!(
        ci.lines().any(|l| l == "bash tests/run.sh"),
        ".ci/run does not run the test command"
    );
}

#[path = "docs_commands/mod.rs"]
mod commands;

#[test]
fn every_command_shown_exists_with_every_flag_shown() {
    let mut c = commands::Checker::default();
    for page in pages() {
        for l in lines(&page) {
            let at = format!("{}:{}", page.display(), l.no);
            match l.block.as_deref() {
                Some("toml") => {}
                // output blocks: only the prompted lines are commands
                Some("text") | Some("console") => {
                    if let Some(cmd) = l.text.trim_start().strip_prefix("$ ") {
                        c.line(&at, cmd);
                    }
                }
                Some(_) => c.line(&at, &l.text),
                None => {
                    for span in split_code(&l).1 {
                        c.inline(&at, &span);
                    }
                }
            }
        }
    }
    let counts: BTreeMap<&str, usize> = c.counts.iter().map(|(k, v)| (*k, *v)).collect();
    assert!(
        c.failures.is_empty(),
        "{} failures (of {counts:?} checks):\n{}",
        c.failures.len(),
        c.failures.join("\n")
    );
    eprintln!("checked: {counts:?}");
    // about 80 % of what the pages show today (2026-12-24: 98 scripts, 41 script flags, 50 mas
    // subcommands, 37 mas flags, 34 ros2 commands, 83 binaries and their flags, 10 paths)
    for (kind, min) in [
        ("script", 80),
        ("script flag", 33),
        ("mas", 40),
        ("mas flag", 30),
        ("ros2", 27),
        ("binary", 65),
        ("path", 8),
    ] {
        let n = counts.get(kind).copied().unwrap_or(0);
        assert!(n >= min, "only {n} {kind} checks (at least {min}): {counts:?}");
    }
}
