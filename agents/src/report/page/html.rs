//! The page itself: the tables as HTML, the data as JSON, the plotter's script and style inline
//! (agents/assets/report.js, report.css), so the file opens with no network.

use super::{Page, SettlingRow};

const SCRIPT: &str = include_str!("../../../assets/report.js");
const STYLE: &str = include_str!("../../../assets/report.css");

/// Collects script errors and console errors into #errors (read by the page's test), before
/// anything else runs.
const ERRORS: &str = "window.__errors=[];(function(){var e=function(m){window.__errors.push(String(m));\
var p=document.getElementById('errors');if(p){p.textContent=JSON.stringify(window.__errors);}};\
window.addEventListener('error',function(ev){e((ev.message||'error')+' at '+(ev.filename||'')+':'+(ev.lineno||0));});\
window.addEventListener('unhandledrejection',function(ev){e('unhandled rejection: '+ev.reason);});\
var ce=console.error;console.error=function(){e(Array.prototype.join.call(arguments,' '));ce.apply(console,arguments);};})();";

/// Text for HTML (element content and attribute values).
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// JSON that is safe inside `<script type="application/json">`: no `<` at all (it can only
/// stand in strings, where `\u003c` means the same).
pub fn script_json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v)
        .unwrap_or_else(|_| "null".into())
        .replace('<', "\\u003c")
}

fn num(v: Option<f64>, prec: usize) -> String {
    v.map_or("never".into(), |v| format!("{v:.prec$}"))
}

/// The settling table: per follower, settled within T, t_s against T, the largest |z_j,1|
/// after T against nu and the largest |u_j|.
pub fn settling_table(rows: &[SettlingRow], nu: f64, nu_label: &str) -> String {
    let mut s = format!(
        "<table class=\"settling\"><thead><tr><th>follower</th><th>settled within T</th><th>t<sub>s</sub> [s]</th>\
         <th>T [s]</th><th>max |z<sub>j,1</sub>| on [T, t<sub>end</sub>]</th><th>≤ ν = {}</th><th>max |u<sub>j</sub>|</th>\
         </tr></thead><tbody>",
        escape(nu_label)
    );
    for r in rows {
        let inside = r.max_abs_z1_after_t.map(|z| z <= nu);
        let yes = |b: Option<bool>| match b {
            Some(true) => "<td class=\"yes\">yes</td>",
            Some(false) => "<td class=\"no\">no</td>",
            None => "<td>-</td>",
        };
        s.push_str(&format!(
            "<tr><td>{}</td>{}<td>{}</td><td>{}</td><td>{}</td>{}<td>{}</td></tr>",
            r.agent,
            yes(Some(r.settled_within_t)),
            num(r.settling_time_s, 3),
            r.t_pred.map_or("-".into(), |t| t.to_string()),
            r.max_abs_z1_after_t.map_or("-".into(), |v| format!("{v:.6}")),
            yes(inside),
            num(r.max_abs_u, 3),
        ));
    }
    s.push_str("</tbody></table>");
    s
}

fn counts_table(p: &Page) -> String {
    let mut s = String::from("<table class=\"counts\"><tbody>");
    for (k, v) in &p.counts {
        s.push_str(&format!("<tr><th>{}</th><td>{}</td></tr>", escape(k), escape(v)));
    }
    s.push_str("</tbody></table>");
    if !p.nodes.is_empty() {
        s.push_str(
            "<h3>The nodes' own reports (run/*.report.jsonl)</h3><table class=\"counts\"><thead><tr><th>node</th>\
             <th>incarnations</th><th>writes refused by a full send window</th><th>messages rejected</th></tr></thead><tbody>",
        );
        for (name, n, wb, rej) in &p.nodes {
            s.push_str(&format!(
                "<tr><th>{}</th><td>{n}</td><td>{wb}</td><td>{rej}</td></tr>",
                escape(name)
            ));
        }
        s.push_str("</tbody></table>");
    }
    s
}

/// The whole page.
pub fn render(p: &Page) -> String {
    let nu = p.data.figures.iter().find_map(|f| f.band.clone());
    let (nu, nu_label) = nu.map_or((f64::INFINITY, "-".to_string()), |b| (b.nu, b.label));
    let notes = if p.notes.is_empty() {
        String::new()
    } else {
        let items: String = p.notes.iter().map(|n| format!("<li>{}</li>", escape(n))).collect();
        format!("<ul id=\"notes\" class=\"notes\">{items}</ul>")
    };
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{title}</title><script>{ERRORS}</script><style>{STYLE}</style></head><body>\
         <header><h1>{title}</h1><p class=\"sub\">{sub}</p>{notes}\
         <nav><a href=\"#settling\">settling</a> · <a href=\"#figures\">figures</a> · \
         <a href=\"#timeline\">faults and restarts</a> · <a href=\"#counts\">counts</a></nav></header>\
         <section id=\"settling\"><h2>Settling</h2>{settling}</section>\
         <section id=\"figures\"><h2>Figures</h2><p class=\"help\">Wheel: zoom in time (shift: in y) · drag: zoom \
         to the box · shift-drag: pan · double-click: back · click a legend entry: hide or show it</p>\
         <div id=\"figs\"></div></section>\
         <section id=\"timeline\"><h2>Faults and restarts</h2><div id=\"lanes\"></div></section>\
         <section id=\"counts\"><h2>Counts (summary.json)</h2>{counts}</section>\
         <pre id=\"errors\" class=\"probe\">[]</pre><pre id=\"plotted\" class=\"probe\"></pre>\
         <script type=\"application/json\" id=\"data\">{data}</script><script>{SCRIPT}</script></body></html>\n",
        title = escape(&p.data.title),
        sub = escape(&p.subtitle),
        settling = settling_table(&p.settling, nu, &nu_label),
        counts = counts_table(p),
        data = script_json(&p.data),
    )
}
