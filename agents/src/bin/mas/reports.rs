//! `mas soak-report`, `mas policy`, `mas compare`, `mas node-reports` and `mas report`: the commands that
//! read a run directory or a scenario and write a report or documents.

use crate::{io_fail, load, ScenarioArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub(crate) fn soak_report(
    a: &ScenarioArgs,
    run: &Path,
    faults: Option<PathBuf>,
    facts: agents::report::soak::SoakFacts,
) -> Result<ExitCode, ExitCode> {
    let sc = load(a)?;
    let faults = faults.unwrap_or_else(|| run.join("faults.tsv"));
    let (report, md) = agents::report::soak::write_soak_report(run, &faults, &sc, &facts).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    print!("{md}");
    for f in &report.fail {
        eprintln!("FAIL: {f}");
    }
    Ok(ExitCode::from(if report.pass { 0 } else { 1 }))
}

pub(crate) fn policy(
    a: &ScenarioArgs,
    domain: Option<u16>,
    encrypt: bool,
    [not_before, not_after]: [&String; 2],
    out: &Path,
) -> Result<ExitCode, ExitCode> {
    use mas_node::security::{governance_xml, permissions_xml, Protection};
    let sc = load(a)?;
    for (flag, d) in [("--not-before", not_before), ("--not-after", not_after)] {
        let ok = d.len() == 19
            && d.bytes().enumerate().all(|(i, c)| match i {
                4 | 7 => c == b'-',
                10 => c == b'T',
                13 | 16 => c == b':',
                _ => c.is_ascii_digit(),
            });
        if !ok {
            eprintln!("error: {flag} '{d}': expected a UTC date YYYY-MM-DDTHH:MM:SS");
            return Err(ExitCode::from(2));
        }
    }
    let domain = match domain {
        Some(d) => d,
        None => mas_node::domain::domain_id_from_env().map_err(|e| {
            eprintln!("error: {e}");
            ExitCode::from(2)
        })?,
    };
    let protection = if encrypt { Protection::Encrypt } else { Protection::Sign };
    let write = |p: PathBuf, text: String| {
        p.parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&p, text))
            .map_err(|e| io_fail("policy file", &p, e))
    };
    write(out.join("governance.xml"), governance_xml(domain, protection))?;
    for g in agents::node::keystore::grants(&sc) {
        let dir = out.join(g.node.trim_start_matches('/'));
        write(
            dir.join("permissions.xml"),
            permissions_xml(&g, domain, not_before, not_after),
        )?;
        println!("{}", g.node);
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn compare(cases: &[String], out: Option<PathBuf>) -> Result<ExitCode, ExitCode> {
    let bad = |m: String| {
        eprintln!("error: {m}");
        ExitCode::from(2)
    };
    let mut loaded = Vec::new();
    for c in cases {
        let Some((name, dir)) = c.split_once('=').filter(|(n, d)| !n.is_empty() && !d.is_empty()) else {
            return Err(bad(format!("--case: expected NAME=DIR, got '{c}'")));
        };
        let path = Path::new(dir).join("summary.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| bad(format!("--case {name}: cannot read {}: {e}", path.display())))?;
        let summary =
            serde_json::from_str(&text).map_err(|e| bad(format!("--case {name}: {}: {e}", path.display())))?;
        loaded.push(agents::report::Case {
            name: name.to_string(),
            summary,
        });
    }
    let table = agents::report::compare_table(&loaded).map_err(bad)?;
    match out {
        Some(p) => std::fs::write(&p, table).map_err(|e| io_fail("table", &p, e))?,
        None => print!("{table}"),
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn node_reports(run: &Path) -> Result<ExitCode, ExitCode> {
    let bad = |m: String| {
        eprintln!("error: {m}");
        ExitCode::from(2)
    };
    let path = run.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| bad(format!("cannot read {}: {e}", path.display())))?;
    let mut summary: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    let reports = agents::report::page::read_node_reports(&run.join("run")).map_err(|e| bad(e.to_string()))?;
    agents::report::fold_node_reports(&mut summary, &reports).map_err(bad)?;
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n";
    std::fs::write(&path, text).map_err(|e| io_fail("summary", &path, e))?;
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn report(run: &Path, out: Option<&Path>) -> Result<ExitCode, ExitCode> {
    let path = agents::report::page::write_report(run, out).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    println!("wrote {}", path.display());
    Ok(ExitCode::SUCCESS)
}
