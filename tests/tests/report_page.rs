//! `mas report` opened in headless Chromium (Debian's `chromium`, installed by
//! tests/report/setup_chromium.sh, which tests/run.sh runs beside the build): the page renders
//! without script errors, every plot holds trajectories.csv's data, the shaded intervals are the
//! run's link drops, and a screenshot is kept (target/report-screenshot.png).

use std::path::{Path, PathBuf};
use std::process::Command;

/// A run with a scheduled drop of 2->3 on [3, 5) s and a lossy leader link 0->2 on [1, 1.5) s.
const SETS: [&str; 2] = [
    "timing.t_end=6",
    "faults=[{link=\"2->3\",from=3.0,until=5.0},{link=\"0->2\",loss=0.3,seed=7,from=1.0,until=1.5}]",
];

fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("MAS_CHROMIUM") {
        return PathBuf::from(p);
    }
    let o = Command::new("bash")
        .arg(systest::root().join("tests/report/setup_chromium.sh"))
        .output()
        .expect("run setup_chromium.sh");
    assert!(
        o.status.success(),
        "setup_chromium.sh: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let p = PathBuf::from("/usr/bin/chromium");
    assert!(
        p.exists(),
        "chromium is missing and tests/report/setup_chromium.sh could not install it: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    p
}

/// Chromium, headless, as root, with nothing from the network and a fresh profile.
fn browser(profile: &Path, args: &[String]) -> std::process::Output {
    Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
            "--virtual-time-budget=15000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .output()
        .expect("run chromium")
}

/// The text of `<pre id="ID" ...>` in a dumped DOM, unescaped.
fn probe(dom: &str, id: &str) -> String {
    let start = dom
        .find(&format!("<pre id=\"{id}\""))
        .unwrap_or_else(|| panic!("no #{id} in the DOM:\n{}", &dom[..dom.len().min(2000)]));
    let body = &dom[start..];
    let open = body.find('>').unwrap() + 1;
    let close = body.find("</pre>").unwrap();
    body[open..close]
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&amp;", "&")
}

/// (count, first, last, sum) of a CSV column's finite values.
fn column_stats(rows: &[Vec<f64>], c: usize) -> (usize, f64, f64, f64) {
    let v: Vec<f64> = rows.iter().map(|r| r[c]).filter(|x| x.is_finite()).collect();
    (v.len(), v[0], v[v.len() - 1], v.iter().sum())
}

#[test]
fn the_report_page_renders_the_records_data_and_its_link_drops_in_chromium() {
    let dir = systest::tempdir();
    let run = dir.path().join("run");
    let mut sim = Command::new(systest::bin("mas"));
    sim.args(["simulate", "--no-plots", "--out"]).arg(&run);
    for s in SETS {
        sim.args(["--set", s]);
    }
    let o = sim.output().expect("run mas simulate");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(systest::bin("mas"))
        .arg("report")
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "mas report: {}", String::from_utf8_lossy(&o.stderr));
    let page = run.join("report.html");
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        format!("wrote {}", page.display())
    );

    let url = format!("file://{}", page.display());
    let profile = dir.path().join("profile");
    let o = browser(
        &profile,
        &["--window-size=1400,900".into(), "--dump-dom".into(), url.clone()],
    );
    let dom = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        dom.contains("data-ready=\"1\""),
        "the page's script did not finish; chromium said: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(probe(&dom, "errors"), "[]", "script or console errors");
    let plotted: serde_json::Value = serde_json::from_str(&probe(&dom, "plotted")).unwrap();

    // every line of every figure holds its trajectories.csv column (read here on its own)
    let (header, rows) = systest::read_csv(&run.join("trajectories.csv"));
    assert!(rows.len() >= 6001, "{} rows", rows.len());
    assert_eq!(plotted["rows"], rows.len());
    let figures = plotted["figures"].as_array().unwrap();
    assert!(
        figures.len() >= 9,
        "z1, its zoom, outputs, control, chi_hat, 4 filter panels: {}",
        figures.len()
    );
    let mut checked = 0;
    for f in figures {
        let lines = f["lines"].as_array().unwrap();
        assert!(!lines.is_empty(), "figure {} has no lines", f["id"]);
        for l in lines {
            let name = l["column"].as_str().unwrap();
            let c = systest::col(&header, name);
            let (count, first, last, sum) = column_stats(&rows, c);
            let got = (
                l["count"].as_u64().unwrap() as usize,
                l["first"].as_f64().unwrap(),
                l["last"].as_f64().unwrap(),
            );
            assert_eq!(
                got,
                (count, first, last),
                "figure {}, line {name}: (points, first, last)",
                f["id"]
            );
            let s = l["sum"].as_f64().unwrap();
            assert!(
                (s - sum).abs() <= 1e-9 * sum.abs().max(1.0),
                "figure {}, line {name}: sum {s} != {sum}",
                f["id"]
            );
            checked += 1;
        }
    }
    // z1 4, its zoom 4, outputs 5, control 4, chi_hat 8, the filter panels 8
    assert_eq!(checked, 33, "lines checked");

    // the shaded spans are the simulator's own link drops
    let sc = agents::scenario::Scenario::load(None, &SETS.map(String::from)).unwrap();
    let res = agents::sim::run(&sc, &agents::sim::RunOptions::default());
    let expected = agents::report::dropped_intervals(&res.dropped, sc.followers(), sc.dt);
    let spans = |id: &str| -> Vec<(f64, f64, String)> {
        let f = figures
            .iter()
            .find(|f| f["id"] == id)
            .unwrap_or_else(|| panic!("no figure {id}"));
        f["spans"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                (
                    s["t0"].as_f64().unwrap(),
                    s["t1"].as_f64().unwrap(),
                    s["label"].as_str().unwrap().to_string(),
                )
            })
            .collect()
    };
    let mut all: Vec<(f64, f64, String)> = Vec::new();
    for i in expected.iter().flatten() {
        let s = (i.t0, i.t1, i.label.clone());
        if !all.contains(&s) {
            all.push(s);
        }
    }
    assert!(all.contains(&(3.0, 5.0, "link 2->3 down".into())), "{all:?}");
    let lossy = all.iter().filter(|s| s.2 == "link 0->2 (leader) down").count();
    assert!(lossy >= 10, "the loss of 0->2 drops some of its 500 steps: {lossy}");
    for id in ["z1", "outputs", "control", "chi_hat"] {
        let got = spans(id);
        assert_eq!(got.len(), all.len(), "{id}: spans");
        if let Some(i) = (0..all.len()).find(|&i| got[i] != all[i]) {
            panic!("{id}: span {i} is {:?}, the simulator dropped {:?}", got[i], all[i]);
        }
    }
    for (j, iv) in expected.iter().enumerate() {
        let want: Vec<(f64, f64, String)> = iv.iter().map(|i| (i.t0, i.t1, i.label.clone())).collect();
        assert_eq!(spans(&format!("filter_{}", j + 1)), want, "follower {}'s panel", j + 1);
    }
    let lanes = plotted["timeline"]["lanes"].as_array().unwrap();
    for lane in ["scenario faults", "link 2->3", "link 0->2 (leader)"] {
        assert!(lanes.iter().any(|l| l == lane), "timeline lane {lane}: {lanes:?}");
    }

    // driven like a user: hover shows y_0 of the nearest sample, the wheel zooms in time
    // around the pointer, a double-click goes back to the first view
    let driven = drive(&page, &dir.path().join("profile3"));
    assert_eq!(driven["error"], serde_json::Value::Null, "{driven}");
    let view = |k: &str| -> [f64; 4] { ["x0", "x1", "y0", "y1"].map(|c| driven[k][c].as_f64().unwrap()) };
    let (home, zoomed, reset) = (view("home"), view("zoomed"), view("reset"));
    assert_eq!(reset, home, "double-click: back to the first view");
    let (w0, w1) = (home[1] - home[0], zoomed[1] - zoomed[0]);
    assert!(
        (w1 - w0 / 1.2).abs() < 1e-9 * w0,
        "one wheel step zooms in time by 1.2: {home:?} -> {zoomed:?}"
    );
    assert!(
        zoomed[0] > home[0] && zoomed[1] < home[1] && zoomed[2..] == home[2..],
        "{zoomed:?}"
    );
    let tip: Vec<String> = driven["tip"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let t: f64 = tip[0]
        .trim_start_matches("t = ")
        .trim_end_matches(" s")
        .parse()
        .unwrap();
    let row = rows
        .iter()
        .find(|r| (r[0] - t).abs() < 1e-9)
        .unwrap_or_else(|| panic!("no row at t = {t}: {tip:?}"));
    let y0_shown: f64 = tip
        .iter()
        .find_map(|l| l.strip_prefix("y0  leader = "))
        .unwrap_or_else(|| panic!("no y_0 in the readout: {tip:?}"))
        .parse()
        .unwrap();
    let y0 = row[systest::col(&header, "y0")];
    assert!(
        (y0_shown - y0).abs() <= 1e-5 * y0.abs() + 1e-12,
        "readout y_0 = {y0_shown} at t = {t}, the record has {y0}"
    );
    assert!(tip.len() >= 6, "t and the 5 lines: {tip:?}");

    // the screenshot, kept
    let shot = systest::root().join("target/report-screenshot.png");
    let _ = std::fs::remove_file(&shot);
    let o = browser(
        &dir.path().join("profile2"),
        &[
            "--window-size=1400,4700".into(),
            format!("--screenshot={}", shot.display()),
            url,
        ],
    );
    let png = std::fs::read(&shot).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; chromium said {}",
            shot.display(),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(png.len() > 100_000, "{} bytes", png.len());
    systest::note(
        "NOTE",
        "report_page",
        1,
        &[format!(
            "the report's screenshot: {} ({} bytes)",
            shot.display(),
            png.len()
        )],
    );
}

/// A test driver appended to the page: one wheel step in, a double-click, a hover over the
/// middle of the outputs figure; what it saw, as JSON.
const DRIVER: &str = "<script>(function () { var out = {}; try {
  var cv = window.__report.canvases.outputs, c = cv.canvas, r = c.getBoundingClientRect();
  var x = r.left + r.width / 2, y = r.top + r.height / 2;
  out.home = Object.assign({}, cv.view);
  c.dispatchEvent(new WheelEvent('wheel', { clientX: x, clientY: y, deltaY: -100, bubbles: true, cancelable: true }));
  out.zoomed = Object.assign({}, cv.view);
  c.dispatchEvent(new MouseEvent('dblclick', { bubbles: true }));
  out.reset = Object.assign({}, cv.view);
  c.dispatchEvent(new MouseEvent('mousemove', { clientX: x, clientY: y, bubbles: true }));
  out.tip = Array.prototype.map.call(cv.tip.children, function (d) { return d.textContent; });
} catch (e) { out.error = String(e); }
var p = document.createElement('pre'); p.id = 'driven'; p.textContent = JSON.stringify(out);
document.body.appendChild(p); })();</script>";

fn drive(page: &Path, profile: &Path) -> serde_json::Value {
    let html = std::fs::read_to_string(page).unwrap();
    let at = html.rfind("</body>").expect("the page's </body>");
    let driven = page.with_file_name("report-driven.html");
    std::fs::write(&driven, format!("{}{DRIVER}{}", &html[..at], &html[at..])).unwrap();
    let o = browser(
        profile,
        &[
            "--window-size=1400,900".into(),
            "--dump-dom".into(),
            format!("file://{}", driven.display()),
        ],
    );
    let dom = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(probe(&dom, "errors"), "[]", "script errors while driven");
    serde_json::from_str(&probe(&dom, "driven")).unwrap()
}
