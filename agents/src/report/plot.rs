//! PNG figures of one consensus-tracking run (Zhu & Li 2025, Figs. 4-6).
//!
//! [`write_plots`] writes five 1200x800 PNG files into a directory:
//! `z1.png`, `outputs.png`, `control.png`, `chi_hat.png` and `filter.png`.
//!
//! * Text uses DejaVu Sans, embedded with `include_bytes!` from
//!   `assets/DejaVuSans.ttf` under the crate root (`CARGO_MANIFEST_DIR`) and
//!   registered with plotters' `ab_glyph` font table, so nothing is read from
//!   the system's fonts at run time.
//! * Long series are reduced per pixel column to the first, minimum, maximum
//!   and last sample of the column ([`decimate_minmax`]), so spikes survive
//!   and a million samples render quickly.
//! * Non-finite samples are skipped and break the line; lines are clipped to
//!   the plot rectangle.
//! * Each follower keeps one colour in every figure; legends sit in a strip
//!   to the right of the plots, so they never cover data.

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::{register_font, FontStyle, RGBAColor};

use ab_glyph::{point, Font, FontRef, Glyph, GlyphId, PxScale, ScaleFont};

// ---------------------------------------------------------------------------
// Public API
// ---------------------------------------------------------------------------

/// A shaded time span, e.g. a dropped communication link.
#[derive(Debug, Clone, PartialEq)]
pub struct Interval {
    pub t0: f64,
    pub t1: f64,
    pub label: String,
}

/// The traces of one follower `j`; every slice has the length of `PlotInput::t`.
#[derive(Debug, Clone)]
pub struct FollowerTrace<'a> {
    /// j, 1-based.
    pub index: usize,
    /// Output y_j = x_{j,1}.
    pub y: &'a [f64],
    /// Consensus error z_{j,1}.
    pub z1: &'a [f64],
    /// Control input u_j.
    pub u: &'a [f64],
    /// Adaptive parameters chi_hat_{j,1..n}.
    pub chi_hat: Vec<&'a [f64]>,
    /// Virtual control alpha_{j,1}.
    pub alpha1: &'a [f64],
    /// Its command-filter output zeta_{j,1}.
    pub zeta1: &'a [f64],
    /// Fault intervals for this follower (may be empty).
    pub shaded: Vec<Interval>,
}

/// Everything [`write_plots`] draws.
#[derive(Debug, Clone)]
pub struct PlotInput<'a> {
    pub t: &'a [f64],
    /// Leader output y_0.
    pub y0: &'a [f64],
    /// Half-width of the tracking band.
    pub nu: f64,
    /// How the band is written, e.g. "16/121".
    pub nu_label: String,
    /// Predefined time T (a vertical line is drawn at t = T).
    pub t_pred: f64,
    /// Run description, printed under each figure's title.
    pub title: String,
    pub followers: Vec<FollowerTrace<'a>>,
}

/// Why [`write_plots`] failed.
#[derive(Debug)]
pub enum PlotError {
    /// The series `t` has no samples.
    EmptyTime,
    /// No sample of `t` is finite.
    NoFiniteTime,
    /// A series does not have the length of `t`.
    LengthMismatch {
        series: String,
        len: usize,
        expected: usize,
    },
    /// The embedded font could not be parsed.
    Font,
    /// Drawing a figure failed.
    Draw { file: PathBuf, message: String },
    /// Creating or writing a file failed.
    Io { file: PathBuf, source: std::io::Error },
    /// PNG encoding failed.
    Encode { file: PathBuf, message: String },
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::EmptyTime => write!(f, "cannot plot: series `t` is empty"),
            PlotError::NoFiniteTime => {
                write!(f, "cannot plot: series `t` has no finite sample")
            }
            PlotError::LengthMismatch { series, len, expected } => write!(
                f,
                "cannot plot: series `{series}` has {len} samples but `t` has {expected}"
            ),
            PlotError::Font => write!(
                f,
                "cannot plot: the embedded font assets/DejaVuSans.ttf could not be parsed"
            ),
            PlotError::Draw { file, message } => {
                write!(f, "cannot draw {}: {message}", file.display())
            }
            PlotError::Io { file, source } => {
                write!(f, "cannot write {}: {source}", file.display())
            }
            PlotError::Encode { file, message } => {
                write!(f, "cannot encode {} as PNG: {message}", file.display())
            }
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PlotError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Writes `z1.png`, `outputs.png`, `control.png`, `chi_hat.png` and
/// `filter.png` into `dir` (which must exist) and returns their paths in that
/// order. The input is checked first: an empty `t`, or any series whose length
/// differs from `t`'s, is an error naming the series and no file is written.
pub fn write_plots(dir: &Path, input: &PlotInput) -> Result<Vec<PathBuf>, PlotError> {
    validate(input)?;
    ensure_font()?;
    let prep = Prep::new(input)?;

    type Figure = fn(&Prep, &Root) -> Result<(), String>;
    let figures: [(&str, Figure); 5] = [
        ("z1.png", fig_z1),
        ("outputs.png", fig_outputs),
        ("control.png", fig_control),
        ("chi_hat.png", fig_chi_hat),
        ("filter.png", fig_filter),
    ];

    // The figures are independent: two threads take them in turn.
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<Result<PathBuf, PlotError>>> = figures.iter().map(|_| None).collect();
    std::thread::scope(|s| {
        let worker = || {
            let mut done = Vec::new();
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((name, fig)) = figures.get(i) else {
                    break;
                };
                done.push((i, render_file(&dir.join(name), &prep, *fig)));
            }
            done
        };
        let handles = [s.spawn(worker), s.spawn(worker)];
        for h in handles {
            if let Ok(done) = h.join() {
                for (i, r) in done {
                    results[i] = Some(r);
                }
            }
        }
    });
    results
        .into_iter()
        .zip(figures.iter())
        .map(|(r, (name, _))| {
            r.unwrap_or_else(|| {
                Err(PlotError::Draw {
                    file: dir.join(name),
                    message: "the renderer panicked".to_string(),
                })
            })
        })
        .collect()
}

/// Reduces `(t, y)` to at most four points per pixel column (first, minimum,
/// maximum and last sample of the column, in time order), for `columns`
/// columns spanning `x_range`. Samples left of the range share one extra
/// column, as do samples right of it, so a line entering the range is kept.
/// A non-finite `t` or `y` ends the current polyline; the result is a list of
/// polylines. The global minimum and maximum of the finite samples are
/// always kept. Only the first `min(t.len(), y.len())` samples are read.
pub fn decimate_minmax(t: &[f64], y: &[f64], x_range: (f64, f64), columns: usize) -> Vec<Vec<(f64, f64)>> {
    let n = t.len().min(y.len());
    let cols = column_index(&t[..n], x_range, columns);
    decimate_cols(&cols, t, y)
}

// ---------------------------------------------------------------------------
// Validation and shared preparation
// ---------------------------------------------------------------------------

fn validate(input: &PlotInput) -> Result<(), PlotError> {
    let n = input.t.len();
    if n == 0 {
        return Err(PlotError::EmptyTime);
    }
    let check = |name: String, s: &[f64]| {
        if s.len() == n {
            Ok(())
        } else {
            Err(PlotError::LengthMismatch {
                series: name,
                len: s.len(),
                expected: n,
            })
        }
    };
    check("y0".to_string(), input.y0)?;
    for f in &input.followers {
        let j = f.index;
        check(format!("y of follower {j}"), f.y)?;
        check(format!("z1 of follower {j}"), f.z1)?;
        check(format!("u of follower {j}"), f.u)?;
        for (i, c) in f.chi_hat.iter().enumerate() {
            check(format!("chi_hat[{}] of follower {j}", i + 1), c)?;
        }
        check(format!("alpha1 of follower {j}"), f.alpha1)?;
        check(format!("zeta1 of follower {j}"), f.zeta1)?;
    }
    if !input.t.iter().any(|v| v.is_finite()) {
        return Err(PlotError::NoFiniteTime);
    }
    Ok(())
}

static FONT_BYTES: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/DejaVuSans.ttf"));
const FAMILY: &str = "sans-serif";

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
            && register_font(FAMILY, FontStyle::Bold, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Shaded spans with the same label are drawn in one colour with one legend entry.
struct SpanGroup {
    label: String,
    fill: RGBAColor,
    edge: RGBAColor,
    /// (follower index j, t0, t1)
    spans: Vec<(usize, f64, f64)>,
}

struct Prep<'a> {
    input: &'a PlotInput<'a>,
    trange: (f64, f64),
    groups: Vec<SpanGroup>,
}

impl<'a> Prep<'a> {
    fn new(input: &'a PlotInput<'a>) -> Result<Self, PlotError> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in input.t.iter().filter(|v| v.is_finite()) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if lo > hi {
            return Err(PlotError::NoFiniteTime);
        }
        if hi <= lo {
            lo -= 0.5;
            hi += 0.5;
        }
        let mut groups: Vec<SpanGroup> = Vec::new();
        for f in &input.followers {
            for iv in &f.shaded {
                if !iv.t0.is_finite() || !iv.t1.is_finite() {
                    continue;
                }
                let (a, b) = if iv.t0 <= iv.t1 { (iv.t0, iv.t1) } else { (iv.t1, iv.t0) };
                let g = match groups.iter_mut().position(|g| g.label == iv.label) {
                    Some(k) => &mut groups[k],
                    None => {
                        let (r, gc, bc) = SPAN_COLORS[groups.len() % SPAN_COLORS.len()];
                        groups.push(SpanGroup {
                            label: iv.label.clone(),
                            fill: RGBAColor(r, gc, bc, 0.16),
                            edge: RGBAColor(r, gc, bc, 0.55),
                            spans: Vec::new(),
                        });
                        groups.last_mut().expect("just pushed")
                    }
                };
                g.spans.push((f.index, a, b));
            }
        }
        Ok(Prep {
            input,
            trange: (lo, hi),
            groups,
        })
    }

    fn t_pred(&self) -> Option<f64> {
        let t = self.input.t_pred;
        (t.is_finite() && t >= self.trange.0 && t <= self.trange.1).then_some(t)
    }

    fn nu(&self) -> Option<f64> {
        let nu = self.input.nu;
        (nu.is_finite() && nu > 0.0).then_some(nu)
    }

    /// Legend entries for the shaded spans.
    fn span_legend(&self) -> Vec<LegendItem> {
        self.groups
            .iter()
            .map(|g| {
                let mut js: Vec<usize> = g.spans.iter().map(|s| s.0).collect();
                js.sort_unstable();
                js.dedup();
                let who = if js.len() == 1 {
                    format!("follower {}", js[0])
                } else {
                    format!(
                        "followers {}",
                        js.iter().map(|j| j.to_string()).collect::<Vec<_>>().join(", ")
                    )
                };
                let label = if g.label.is_empty() {
                    "shaded interval".to_string()
                } else {
                    g.label.clone()
                };
                LegendItem::fill(g.fill, g.edge, label).with_sub(who)
            })
            .collect()
    }

    /// Draws the shaded spans (of follower `only`, or of all followers).
    fn draw_spans(&self, root: &Root, m: &Map, only: Option<usize>) -> Result<(), String> {
        for g in &self.groups {
            let mut drawn: Vec<(f64, f64)> = Vec::new();
            for &(j, a, b) in &g.spans {
                if only.is_some_and(|o| o != j) || drawn.contains(&(a, b)) {
                    continue;
                }
                drawn.push((a, b));
                draw_vspan(root, m, a, b, g.fill, g.edge)?;
            }
        }
        Ok(())
    }

    fn t_legend(&self) -> Option<LegendItem> {
        self.t_pred()
            .map(|t| LegendItem::line(T_LINE, 2, Stroke::DashDot, format!("t = T = {} s", fmt_num(t))))
    }
}

// ---------------------------------------------------------------------------
// Styling
// ---------------------------------------------------------------------------

const WIDTH: u32 = 1200;
const HEIGHT: u32 = 800;
const HEADER_H: i32 = 66;
const LEGEND_W: i32 = 250;

/// Tableau-10: follower j gets colour (j - 1) mod 10.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];
const SPAN_COLORS: [(u8, u8, u8); 4] = [(230, 60, 60), (60, 90, 230), (230, 170, 0), (0, 170, 150)];
const LEADER: RGBColor = RGBColor(0, 0, 0);
const T_LINE: RGBColor = RGBColor(70, 70, 70);
const BAND_EDGE: RGBColor = RGBColor(90, 90, 90);
const BAND_FILL: RGBAColor = RGBAColor(120, 120, 120, 0.16);
const TEXT: RGBColor = RGBColor(20, 20, 20);
const SUBTLE: RGBColor = RGBColor(90, 90, 90);

fn follower_color(j: usize) -> RGBColor {
    let (r, g, b) = PALETTE[j.saturating_sub(1) % PALETTE.len()];
    RGBColor(r, g, b)
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Stroke {
    Solid,
    Dashed,
    Dotted,
    DashDot,
    LongDash,
}

impl Stroke {
    /// On/off lengths in pixels.
    fn pattern(self) -> &'static [f64] {
        match self {
            Stroke::Solid => &[],
            Stroke::Dashed => &[9.0, 6.0],
            Stroke::Dotted => &[2.5, 4.0],
            Stroke::DashDot => &[11.0, 4.0, 2.5, 4.0],
            Stroke::LongDash => &[18.0, 6.0],
        }
    }
    fn nth(i: usize) -> Stroke {
        [
            Stroke::Solid,
            Stroke::Dashed,
            Stroke::Dotted,
            Stroke::DashDot,
            Stroke::LongDash,
        ][i % 5]
    }
}

fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&TEXT)
}

/// A number with up to 4 significant digits, trailing zeros trimmed.
fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    if v == 0.0 {
        return "0".to_string();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return trim_exp(&format!("{v:.3e}"));
    }
    let mag = a.log10().floor() as i32;
    let dec = (3 - mag).clamp(0, 8) as usize;
    trim_zeros(&format!("{v:.dec$}"))
}

/// Tick label for a value on an axis spanning `span`.
fn fmt_tick(v: f64, span: f64) -> String {
    if v.abs() <= span.abs() * 1e-9 {
        return "0".to_string();
    }
    let a = v.abs();
    if a >= 1e5 || span < 1e-3 {
        return trim_exp(&format!("{v:.3e}"));
    }
    let dec = (-(span / 20.0).log10()).ceil().clamp(0.0, 8.0) as usize;
    trim_zeros(&format!("{v:.dec$}"))
}

fn trim_zeros(s: &str) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s.to_string()
    }
}

fn trim_exp(s: &str) -> String {
    match s.split_once('e') {
        Some((m, e)) => format!("{}e{}", trim_zeros(m), e),
        None => s.to_string(),
    }
}

// ---------------------------------------------------------------------------
// Decimation and clipping
// ---------------------------------------------------------------------------

/// Column marker of a non-finite time sample.
const BREAK: i32 = i32::MIN;

/// Pixel column of each sample: `-1` left of the range, `columns` right of it.
fn column_index(t: &[f64], (x0, x1): (f64, f64), columns: usize) -> Vec<i32> {
    let cols = columns.clamp(1, 1 << 20) as i32;
    let span = x1 - x0;
    let scale = if span > 0.0 && span.is_finite() {
        f64::from(cols) / span
    } else {
        0.0
    };
    t.iter()
        .map(|&ti| {
            if !ti.is_finite() {
                BREAK
            } else if ti < x0 {
                -1
            } else if ti > x1 {
                cols
            } else {
                (((ti - x0) * scale) as i32).min(cols - 1)
            }
        })
        .collect()
}

struct Bucket {
    col: i32,
    first: usize,
    last: usize,
    imin: usize,
    imax: usize,
    ymin: f64,
    ymax: f64,
}

impl Bucket {
    fn new(col: i32, i: usize, y: f64) -> Self {
        Bucket {
            col,
            first: i,
            last: i,
            imin: i,
            imax: i,
            ymin: y,
            ymax: y,
        }
    }
    #[inline]
    fn add(&mut self, i: usize, y: f64) {
        self.last = i;
        if y < self.ymin {
            self.ymin = y;
            self.imin = i;
        }
        if y > self.ymax {
            self.ymax = y;
            self.imax = i;
        }
    }
    fn flush(&self, t: &[f64], y: &[f64], out: &mut Vec<(f64, f64)>) {
        let mut idx = [self.first, self.imin, self.imax, self.last];
        idx.sort_unstable();
        let mut prev = usize::MAX;
        for i in idx {
            if i != prev {
                out.push((t[i], y[i]));
                prev = i;
            }
        }
    }
}

fn decimate_cols(cols: &[i32], t: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let n = cols.len().min(t.len()).min(y.len());
    let mut out = Vec::new();
    let mut seg: Vec<(f64, f64)> = Vec::new();
    let mut bucket: Option<Bucket> = None;
    for i in 0..n {
        let c = cols[i];
        let yi = y[i];
        if c == BREAK || !yi.is_finite() {
            if let Some(b) = bucket.take() {
                b.flush(t, y, &mut seg);
            }
            if !seg.is_empty() {
                out.push(std::mem::take(&mut seg));
            }
            continue;
        }
        match bucket.as_mut() {
            Some(b) if b.col == c => b.add(i, yi),
            _ => {
                if let Some(b) = bucket.take() {
                    b.flush(t, y, &mut seg);
                }
                bucket = Some(Bucket::new(c, i, yi));
            }
        }
    }
    if let Some(b) = bucket.take() {
        b.flush(t, y, &mut seg);
    }
    if !seg.is_empty() {
        out.push(seg);
    }
    out
}

/// Liang-Barsky: the part of segment `p`-`q` inside the rectangle, if any.
fn clip_segment(
    p: (f64, f64),
    q: (f64, f64),
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (q.0 - p.0, q.1 - p.1);
    let mut a = 0.0_f64;
    let mut b = 1.0_f64;
    for (pk, qk) in [(-dx, p.0 - x0), (dx, x1 - p.0), (-dy, p.1 - y0), (dy, y1 - p.1)] {
        if pk == 0.0 {
            if qk < 0.0 {
                return None;
            }
        } else {
            let r = qk / pk;
            if pk < 0.0 {
                a = a.max(r);
            } else {
                b = b.min(r);
            }
        }
    }
    if a > b || a.is_nan() || b.is_nan() {
        return None;
    }
    let pa = if a == 0.0 { p } else { (p.0 + a * dx, p.1 + a * dy) };
    let pb = if b == 1.0 { q } else { (p.0 + b * dx, p.1 + b * dy) };
    let finite = |p: (f64, f64)| p.0.is_finite() && p.1.is_finite();
    (finite(pa) && finite(pb)).then_some((pa, pb))
}

/// Splits a polyline into its pieces inside the rectangle.
fn clip_polyline(seg: &[(f64, f64)], r: (f64, f64, f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    if seg.len() == 1 {
        let p = seg[0];
        if p.0 >= r.0 && p.0 <= r.1 && p.1 >= r.2 && p.1 <= r.3 {
            out.push(vec![p]);
        }
        return out;
    }
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for w in seg.windows(2) {
        match clip_segment(w[0], w[1], r) {
            Some((a, b)) => {
                if cur.last() != Some(&a) {
                    if !cur.is_empty() {
                        out.push(std::mem::take(&mut cur));
                    }
                    cur.push(a);
                }
                cur.push(b);
            }
            None => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Splits a pixel-space polyline into the "on" pieces of a dash pattern.
fn dash_polyline(pts: &[(f64, f64)], pattern: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let length: f64 = pts.windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum();
    // An absurdly long (or NaN-length) path is drawn solid.
    if pattern.is_empty() || pts.len() < 2 || length.is_nan() || length >= 1e7 {
        return vec![pts.to_vec()];
    }
    let mut out = Vec::new();
    let mut k = 0usize; // pattern index; even = on
    let mut left = pattern[0];
    let mut cur: Vec<(f64, f64)> = vec![pts[0]];
    for w in pts.windows(2) {
        let (mut p, q) = (w[0], w[1]);
        let mut d = ((q.0 - p.0).powi(2) + (q.1 - p.1).powi(2)).sqrt();
        while d > left {
            let f = left / d;
            let m = (p.0 + (q.0 - p.0) * f, p.1 + (q.1 - p.1) * f);
            if k & 1 == 0 {
                cur.push(m);
                out.push(std::mem::take(&mut cur));
            } else {
                cur = vec![m];
            }
            d -= left;
            p = m;
            k = (k + 1) % pattern.len();
            left = pattern[k];
        }
        left -= d;
        if k & 1 == 0 {
            cur.push(q);
        }
    }
    if k & 1 == 0 && cur.len() > 1 {
        out.push(cur);
    }
    out
}

/// Percentiles `qs` (in [0, 1]) of the finite samples, from at most ~200k of them.
fn percentiles(series: &[&[f64]], qs: &[f64]) -> Option<Vec<f64>> {
    let total: usize = series.iter().map(|s| s.len()).sum();
    let stride = total.div_ceil(200_000).max(1);
    let mut v: Vec<f64> = Vec::with_capacity(total / stride + series.len());
    for s in series {
        v.extend(s.iter().step_by(stride).copied().filter(|x| x.is_finite()));
    }
    if v.is_empty() {
        return None;
    }
    let n = v.len();
    Some(
        qs.iter()
            .map(|&q| {
                let k = ((q.clamp(0.0, 1.0) * (n - 1) as f64).round() as usize).min(n - 1);
                *v.select_nth_unstable_by(k, f64::total_cmp).1
            })
            .collect(),
    )
}

fn extent(sets: &[&Vec<Vec<(f64, f64)>>]) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for segs in sets {
        for p in segs.iter().flatten() {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Pads a value range by `frac` of its span on both sides; widens empty ones.
fn pad_range((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span.is_finite() && span > f64::EPSILON * lo.abs().max(hi.abs()) {
        sane_range((lo - frac * span, hi + frac * span))
    } else {
        sane_range((lo, hi))
    }
}

/// A finite axis range with `lo < hi`, within ±1e300 (beyond that nothing
/// useful can be drawn anyway).
fn sane_range((lo, hi): (f64, f64)) -> (f64, f64) {
    const LIM: f64 = 1e300;
    let fix = |v: f64, d: f64| if v.is_nan() { d } else { v.clamp(-LIM, LIM) };
    let (lo, hi) = (fix(lo, -1.0), fix(hi, 1.0));
    let (lo, hi) = (lo.min(hi), lo.max(hi));
    if hi - lo > f64::EPSILON * lo.abs().max(hi.abs()) {
        return (lo, hi);
    }
    let c = 0.5 * (lo + hi);
    let d = if c == 0.0 { 1.0 } else { 0.1 * c.abs() };
    (c - d, c + d)
}

/// The y range of a panel: the full range, or a robust range around the
/// 5th-95th percentiles (± 40 % of their spread) when a few spikes would
/// squash everything else.
struct YRange {
    lo: f64,
    hi: f64,
    clipped: bool,
    full: (f64, f64),
}

fn auto_y_range(full: Option<(f64, f64)>, raw: &[&[f64]]) -> YRange {
    let full = full.unwrap_or((-1.0, 1.0));
    let plain = |f: (f64, f64)| {
        let (lo, hi) = pad_range(f, 0.05);
        YRange {
            lo,
            hi,
            clipped: false,
            full: f,
        }
    };
    let Some(p) = percentiles(raw, &[0.05, 0.95]) else {
        return plain(full);
    };
    let (r0, r1) = pad_range((p[0], p[1]), 0.4);
    let rspan = r1 - r0;
    let fspan = full.1 - full.0;
    if (full.0 >= r0 && full.1 <= r1) || fspan <= 2.5 * rspan || fspan.is_nan() || rspan.is_nan() {
        return plain(full);
    }
    // A side whose excursion beyond the robust range is modest is shown whole.
    let lo = if full.0 >= r0 - 0.5 * rspan {
        full.0 - 0.05 * rspan
    } else {
        r0
    };
    let hi = if full.1 <= r1 + 0.5 * rspan {
        full.1 + 0.05 * rspan
    } else {
        r1
    };
    YRange {
        lo,
        hi,
        clipped: true,
        full,
    }
}

// ---------------------------------------------------------------------------
// Drawing primitives
// ---------------------------------------------------------------------------

type Root<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn err<E: fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Data-to-pixel map of one panel's plotting rectangle.
#[derive(Clone, Copy, Debug)]
struct Map {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    px0: f64,
    px1: f64,
    py0: f64,
    py1: f64,
}

impl Map {
    fn of(chart: &Chart, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Map {
        let a = chart.backend_coord(&(x0, y0));
        let b = chart.backend_coord(&(x1, y1));
        Map {
            x0,
            x1,
            y0,
            y1,
            px0: f64::from(a.0),
            px1: f64::from(b.0),
            py0: f64::from(a.1),
            py1: f64::from(b.1),
        }
    }
    fn rect(&self) -> (f64, f64, f64, f64) {
        (self.x0, self.x1, self.y0, self.y1)
    }
    fn px(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (
            self.px0 + (x - self.x0) / (self.x1 - self.x0) * (self.px1 - self.px0),
            self.py0 + (y - self.y0) / (self.y1 - self.y0) * (self.py1 - self.py0),
        )
    }
}

/// Draws a pixel-space polyline `width` pixels wide with anti-aliased 1 px
/// strokes (plotters' wide-path polygons misbehave on spiky data).
fn stroke_px(root: &Root, pts: &[(f64, f64)], color: RGBColor, width: u32) -> Result<(), String> {
    let mut ip: Vec<(i32, i32)> = Vec::with_capacity(pts.len());
    for p in pts {
        if !(p.0.is_finite() && p.1.is_finite()) {
            continue;
        }
        let q = (p.0.round().clamp(-1e6, 1e6) as i32, p.1.round().clamp(-1e6, 1e6) as i32);
        if ip.last() != Some(&q) {
            ip.push(q);
        }
    }
    match ip.len() {
        0 => return Ok(()),
        1 => ip.push(ip[0]),
        _ => {}
    }
    let offsets: &[(i32, i32)] = match width {
        0 | 1 => &[(0, 0)],
        2 => &[(0, 0), (1, 0), (0, 1), (1, 1)],
        _ => &[(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)],
    };
    let style = ShapeStyle {
        color: color.to_rgba(),
        filled: false,
        stroke_width: 1,
    };
    for &(dx, dy) in offsets {
        let shifted: Vec<(i32, i32)> = ip.iter().map(|&(x, y)| (x + dx, y + dy)).collect();
        root.draw(&PathElement::new(shifted, style)).map_err(err)?;
    }
    Ok(())
}

/// Draws data-space polylines clipped to the panel.
fn draw_lines(
    root: &Root,
    m: &Map,
    segs: &[Vec<(f64, f64)>],
    color: RGBColor,
    width: u32,
    dash: Stroke,
) -> Result<(), String> {
    // Axis ranges lie within ±1e300 (see `sane_range`), so clamping to ±1e301
    // keeps every outside point outside while keeping differences finite.
    let tame = |v: f64| v.clamp(-1e301, 1e301);
    for seg in segs {
        let seg: Vec<(f64, f64)> = seg.iter().map(|p| (tame(p.0), tame(p.1))).collect();
        for piece in clip_polyline(&seg, m.rect()) {
            // Clipped points lie in the panel; the clamp only guards the dasher.
            let px: Vec<(f64, f64)> = piece
                .iter()
                .map(|&p| {
                    let q = m.px(p);
                    (q.0.clamp(-1e5, 1e5), q.1.clamp(-1e5, 1e5))
                })
                .collect();
            for d in dash_polyline(&px, dash.pattern()) {
                stroke_px(root, &d, color, width)?;
            }
        }
    }
    Ok(())
}

fn draw_hline(root: &Root, m: &Map, y: f64, color: RGBColor, width: u32, dash: Stroke) -> Result<(), String> {
    draw_lines(root, m, &[vec![(m.x0, y), (m.x1, y)]], color, width, dash)
}

fn draw_vline(root: &Root, m: &Map, x: f64, color: RGBColor, width: u32, dash: Stroke) -> Result<(), String> {
    draw_lines(root, m, &[vec![(x, m.y0), (x, m.y1)]], color, width, dash)
}

fn fill_rect_px(root: &Root, a: (f64, f64), b: (f64, f64), color: RGBAColor) -> Result<(), String> {
    let (l, r) = (a.0.min(b.0).round() as i32, a.0.max(b.0).round() as i32);
    let (t, bt) = (a.1.min(b.1).round() as i32, a.1.max(b.1).round() as i32);
    root.draw(&Rectangle::new([(l, t), (r.max(l + 1), bt.max(t + 1))], color.filled()))
        .map_err(err)
}

/// A translucent vertical span between t = a and t = b with faint edges.
fn draw_vspan(root: &Root, m: &Map, a: f64, b: f64, fill: RGBAColor, edge: RGBAColor) -> Result<(), String> {
    let a = a.max(m.x0);
    let b = b.min(m.x1);
    if a > b {
        return Ok(());
    }
    let pa = m.px((a, m.y0));
    let pb = m.px((b, m.y1));
    fill_rect_px(root, pa, pb, fill)?;
    for x in [pa.0, pb.0] {
        let xi = x.round() as i32;
        root.draw(&PathElement::new(
            vec![(xi, pa.1.round() as i32), (xi, pb.1.round() as i32)],
            ShapeStyle {
                color: edge,
                filled: false,
                stroke_width: 1,
            },
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// The ±nu band: translucent fill and dashed edges.
fn draw_band_fill(root: &Root, m: &Map, nu: f64) -> Result<(), String> {
    let lo = (-nu).max(m.y0);
    let hi = nu.min(m.y1);
    if lo >= hi {
        return Ok(());
    }
    fill_rect_px(root, m.px((m.x0, lo)), m.px((m.x1, hi)), BAND_FILL)
}

fn draw_band_edges(root: &Root, m: &Map, nu: f64) -> Result<(), String> {
    draw_hline(root, m, nu, BAND_EDGE, 1, Stroke::Dashed)?;
    draw_hline(root, m, -nu, BAND_EDGE, 1, Stroke::Dashed)
}

/// Vertical line at t = T with a "T = .. s" tag at its top.
fn draw_t_line(root: &Root, m: &Map, t: f64) -> Result<(), String> {
    if t < m.x0 || t > m.x1 {
        return Ok(());
    }
    draw_vline(root, m, t, T_LINE, 2, Stroke::DashDot)?;
    let p = m.px((t, m.y1));
    label(
        root,
        &format!("T = {} s", fmt_num(t)),
        14.0,
        T_LINE,
        (p.0.round() as i32 + 5, p.1.round() as i32 + 4),
        HPos::Left,
        VPos::Top,
        false,
    )
}

fn draw_frame(root: &Root, m: &Map) -> Result<(), String> {
    let a = m.px((m.x0, m.y0));
    let b = m.px((m.x1, m.y1));
    let (l, r) = (a.0.min(b.0) as i32, a.0.max(b.0) as i32);
    let (t, bt) = (a.1.min(b.1) as i32, a.1.max(b.1) as i32);
    root.draw(&Rectangle::new([(l, t), (r, bt)], RGBColor(60, 60, 60).stroke_width(1)))
        .map_err(err)
}

struct PanelSpec<'s> {
    x: (f64, f64),
    y: (f64, f64),
    y_label: &'s str,
    caption: Option<String>,
    /// Smaller fonts and label areas, for grids of panels.
    compact: bool,
}

/// Builds a panel with grid, ticks and axis labels; returns its map.
fn panel<'a, 'b>(root: &Root<'b>, area: &'a Root<'b>, spec: &PanelSpec) -> Result<(Chart<'a, 'b>, Map), String> {
    let (tick, desc, cap) = if spec.compact {
        (13, 15.0, 15.0)
    } else {
        (15, 17.0, 16.0)
    };
    let x_area = if spec.compact { 44 } else { 50 };
    let y_area = if spec.compact { 74 } else { 88 };
    let mut b = ChartBuilder::on(area);
    b.margin_top(if spec.caption.is_some() { 30 } else { 10 })
        .margin_right(18)
        .margin_left(6)
        .margin_bottom(4)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area);
    let (x, y) = (sane_range(spec.x), sane_range(spec.y));
    let mut chart = b.build_cartesian_2d(x.0..x.1, y.0..y.1).map_err(err)?;
    let xspan = x.1 - x.0;
    let yspan = y.1 - y.0;
    let fx = move |v: &f64| fmt_tick(*v, xspan);
    let fy = move |v: &f64| fmt_tick(*v, yspan);
    chart
        .configure_mesh()
        .label_style(font(tick))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .max_light_lines(4)
        .axis_style(RGBColor(60, 60, 60))
        .x_labels(if spec.compact { 7 } else { 11 })
        .y_labels(if spec.compact { 6 } else { 9 })
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .draw()
        .map_err(err)?;
    let m = Map::of(&chart, x, y);
    let (l, r) = (m.px0.min(m.px1) as i32, m.px0.max(m.px1) as i32);
    let (t, bt) = (m.py0.min(m.py1) as i32, m.py0.max(m.py1) as i32);
    let mid_x = (l + r) / 2;
    let mid_y = (t + bt) / 2;
    label(
        root,
        "t [s]",
        desc,
        TEXT,
        (mid_x, bt + x_area - 2),
        HPos::Center,
        VPos::Bottom,
        false,
    )?;
    let left = area.get_pixel_range().0.start;
    label(
        root,
        spec.y_label,
        desc,
        TEXT,
        (left + 8, mid_y),
        HPos::Center,
        VPos::Top,
        true,
    )?;
    if let Some(c) = &spec.caption {
        let c = fit_text(c, cap, (r - l).max(20) as u32);
        label(root, &c, cap, TEXT, (mid_x, t - 8), HPos::Center, VPos::Bottom, false)?;
    }
    Ok((chart, m))
}

// ---------------------------------------------------------------------------
// Text: laid out with ab_glyph directly (plotters' ab_glyph path ignores
// glyph side bearings), with a tiny markup: `_{...}` is a subscript.
// ---------------------------------------------------------------------------

fn glyph_font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok()).as_ref()
}

/// Splits `a_{b}c` into runs: [("a", false), ("b", true), ("c", false)].
fn parse_markup(s: &str) -> Vec<(String, bool)> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut rest = s;
    while let Some(k) = rest.find("_{") {
        let after = &rest[k + 2..];
        let Some(end) = after.find('}') else {
            break;
        };
        cur.push_str(&rest[..k]);
        if !cur.is_empty() {
            out.push((std::mem::take(&mut cur), false));
        }
        out.push((after[..end].to_string(), true));
        rest = &after[end + 1..];
    }
    cur.push_str(rest);
    if !cur.is_empty() {
        out.push((cur, false));
    }
    out
}

struct Laid {
    glyphs: Vec<Glyph>,
    width: f32,
    ascent: f32,
    descent: f32,
}

fn layout(text: &str, size: f32) -> Laid {
    let mut glyphs = Vec::new();
    let Some(font) = glyph_font() else {
        return Laid {
            glyphs,
            width: 0.0,
            ascent: size,
            descent: 0.0,
        };
    };
    let main = font.as_scaled(PxScale::from(size));
    let mut x = 0.0f32;
    for (run, sub) in parse_markup(text) {
        let scale = PxScale::from(if sub { size * 0.72 } else { size });
        let sf = font.as_scaled(scale);
        let dy = if sub { size * 0.2 } else { 0.0 };
        let mut prev: Option<GlyphId> = None;
        for c in run.chars() {
            let id = sf.glyph_id(c);
            if let Some(p) = prev {
                x += sf.kern(p, id);
            }
            glyphs.push(id.with_scale_and_position(scale, point(x, dy)));
            x += sf.h_advance(id);
            prev = Some(id);
        }
    }
    Laid {
        glyphs,
        width: x,
        ascent: main.ascent(),
        descent: main.descent(),
    }
}

fn text_width(text: &str, size: f32) -> u32 {
    layout(text, size).width.ceil().max(0.0) as u32
}

/// Draws `text` anchored at `at`; `rotated` turns it 90° to read bottom-up
/// (the anchor then refers to the unrotated box).
#[allow(clippy::too_many_arguments)]
fn label(
    root: &Root,
    text: &str,
    size: f32,
    color: RGBColor,
    at: (i32, i32),
    h: HPos,
    v: VPos,
    rotated: bool,
) -> Result<(), String> {
    let Some(font) = glyph_font() else {
        return Ok(());
    };
    let laid = layout(text, size);
    let ox = match h {
        HPos::Left => 0.0,
        HPos::Center => -laid.width / 2.0,
        HPos::Right => -laid.width,
    };
    let oy = match v {
        VPos::Top => laid.ascent,
        VPos::Center => (laid.ascent + laid.descent) / 2.0,
        VPos::Bottom => laid.descent,
    };
    let mut pixels: Vec<((i32, i32), f32)> = Vec::new();
    for g in laid.glyphs {
        if let Some(og) = font.outline_glyph(g) {
            let b = og.px_bounds();
            og.draw(|px, py, c| {
                if c > 0.02 {
                    let lx = (b.min.x + px as f32 + ox).round() as i32;
                    let ly = (b.min.y + py as f32 + oy).round() as i32;
                    let p = if rotated {
                        (at.0 + ly, at.1 - lx)
                    } else {
                        (at.0 + lx, at.1 + ly)
                    };
                    pixels.push((p, c.min(1.0)));
                }
            });
        }
    }
    for (p, c) in pixels {
        root.draw_pixel(p, &color.mix(f64::from(c))).map_err(err)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Legend and header
// ---------------------------------------------------------------------------

enum Swatch {
    Line(RGBColor, u32, Stroke),
    Fill(RGBAColor, RGBAColor),
    Heading,
}

struct LegendItem {
    swatch: Swatch,
    text: String,
    sub: Option<String>,
}

impl LegendItem {
    fn line(c: RGBColor, w: u32, d: Stroke, text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Line(c, w, d),
            text: text.into(),
            sub: None,
        }
    }
    fn fill(fill: RGBAColor, edge: RGBAColor, text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Fill(fill, edge),
            text: text.into(),
            sub: None,
        }
    }
    fn heading(text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Heading,
            text: text.into(),
            sub: None,
        }
    }
    fn with_sub(mut self, s: impl Into<String>) -> Self {
        self.sub = Some(s.into());
        self
    }
}

/// Shortens `s` with an ellipsis until it fits `max_w` pixels.
fn fit_text(s: &str, size: f32, max_w: u32) -> String {
    if text_width(s, size) <= max_w {
        return s.to_string();
    }
    let chars: Vec<char> = s.chars().collect();
    let mut n = chars.len();
    while n > 1 {
        n -= 1;
        let t: String = chars[..n].iter().collect::<String>() + "…";
        if text_width(&t, size) <= max_w {
            return t;
        }
    }
    "…".to_string()
}

/// Draws the legend in the strip right of the plots.
fn draw_legend(root: &Root, items: &[LegendItem]) -> Result<(), String> {
    let x = WIDTH as i32 - LEGEND_W + 6;
    let w = LEGEND_W - 16;
    let top = HEADER_H + 14;
    let avail = HEIGHT as i32 - top - 10;
    let need = |row: i32, sub: i32| {
        items
            .iter()
            .map(|it| row + if it.sub.is_some() { sub } else { 0 })
            .sum::<i32>()
            + 16
    };
    let (mut size, mut row, mut sub) = (15i32, 24i32, 17i32);
    if need(row, sub) > avail {
        (size, row, sub) = (13, 19, 14);
    }
    let shown = if need(row, sub) > avail {
        let mut h = 16 + row; // room for "+k more"
        let mut k = 0;
        for it in items {
            let ih = row + if it.sub.is_some() { sub } else { 0 };
            if h + ih > avail {
                break;
            }
            h += ih;
            k += 1;
        }
        k
    } else {
        items.len()
    };
    let height = need(row, sub).min(avail);
    root.draw(&Rectangle::new(
        [(x, top), (x + w, top + height)],
        RGBColor(255, 255, 255).filled(),
    ))
    .map_err(err)?;
    root.draw(&Rectangle::new(
        [(x, top), (x + w, top + height)],
        RGBColor(150, 150, 150).stroke_width(1),
    ))
    .map_err(err)?;
    let size = size as f32;
    let sw = 38; // swatch width
    let text_x = x + 10 + sw + 8;
    let text_w = (x + w - 6 - text_x).max(10) as u32;
    let mut y = top + 8;
    for it in &items[..shown] {
        let cy = y + row / 2;
        match it.swatch {
            Swatch::Line(c, lw, d) => {
                let pts = [
                    (f64::from(x + 10), f64::from(cy)),
                    (f64::from(x + 10 + sw), f64::from(cy)),
                ];
                for piece in dash_polyline(&pts, d.pattern()) {
                    stroke_px(root, &piece, c, lw)?;
                }
            }
            Swatch::Fill(f, e) => {
                root.draw(&Rectangle::new([(x + 10, cy - 7), (x + 10 + sw, cy + 7)], f.filled()))
                    .map_err(err)?;
                root.draw(&Rectangle::new(
                    [(x + 10, cy - 7), (x + 10 + sw, cy + 7)],
                    ShapeStyle {
                        color: e,
                        filled: false,
                        stroke_width: 1,
                    },
                ))
                .map_err(err)?;
            }
            Swatch::Heading => {}
        }
        let (tx, tw) = match it.swatch {
            Swatch::Heading => (x + 10, (w - 16) as u32),
            _ => (text_x, text_w),
        };
        let s = fit_text(&it.text, size, tw);
        label(root, &s, size, TEXT, (tx, cy), HPos::Left, VPos::Center, false)?;
        y += row;
        if let Some(sb) = &it.sub {
            let s = fit_text(sb, size - 2.0, tw);
            label(
                root,
                &s,
                size - 2.0,
                SUBTLE,
                (tx, y + sub / 2 - 4),
                HPos::Left,
                VPos::Center,
                false,
            )?;
            y += sub;
        }
    }
    if shown < items.len() {
        label(
            root,
            &format!("… {} more not listed", items.len() - shown),
            size - 2.0,
            SUBTLE,
            (x + 10, y + row / 2),
            HPos::Left,
            VPos::Center,
            false,
        )?;
    }
    Ok(())
}

/// Title, run description and an optional note at the top of a figure.
fn draw_header(root: &Root, title: &str, run: &str, note: Option<&str>) -> Result<(), String> {
    let max_w = WIDTH - 32;
    let s = fit_text(title, 23.0, max_w);
    label(root, &s, 23.0, TEXT, (16, 10), HPos::Left, VPos::Top, false)?;
    let line = match note {
        Some(n) if !run.is_empty() => format!("{run}   —   {n}"),
        Some(n) => n.to_string(),
        None => run.to_string(),
    };
    let s = fit_text(&line, 15.0, max_w);
    label(root, &s, 15.0, SUBTLE, (16, 42), HPos::Left, VPos::Top, false)?;
    Ok(())
}

/// Splits the canvas into the plot region (left) and returns it.
fn plot_region<'b>(root: &Root<'b>) -> Root<'b> {
    let body = root
        .clone()
        .shrink((0, HEADER_H), (WIDTH as i32 - LEGEND_W, HEIGHT as i32 - HEADER_H));
    body.margin(0, 6, 4, 0)
}

fn follower_items(p: &Prep, name: impl Fn(usize) -> String) -> Vec<LegendItem> {
    p.input
        .followers
        .iter()
        .map(|f| LegendItem::line(follower_color(f.index), 2, Stroke::Solid, name(f.index)))
        .collect()
}

fn no_data_note(root: &Root, what: &str) -> Result<(), String> {
    let area = plot_region(root);
    let (xr, yr) = area.get_pixel_range();
    label(
        root,
        what,
        18.0,
        SUBTLE,
        ((xr.start + xr.end) / 2, (yr.start + yr.end) / 2),
        HPos::Center,
        VPos::Center,
        false,
    )
}

// ---------------------------------------------------------------------------
// Figures
// ---------------------------------------------------------------------------

fn render_file(path: &Path, prep: &Prep, fig: fn(&Prep, &Root) -> Result<(), String>) -> Result<PathBuf, PlotError> {
    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        fig(prep, &root).map_err(|message| PlotError::Draw {
            file: path.to_path_buf(),
            message,
        })?;
        root.present().map_err(|e| PlotError::Draw {
            file: path.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    let io = |source| PlotError::Io {
        file: path.to_path_buf(),
        source,
    };
    let enc = |e: png::EncodingError| PlotError::Encode {
        file: path.to_path_buf(),
        message: e.to_string(),
    };
    let file = File::create(path).map_err(io)?;
    let mut w = BufWriter::new(file);
    {
        let mut e = png::Encoder::new(&mut w, WIDTH, HEIGHT);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        e.set_compression(png::Compression::Default);
        let mut writer = e.write_header().map_err(enc)?;
        writer.write_image_data(&buf).map_err(enc)?;
        writer.finish().map_err(enc)?;
    }
    w.flush().map_err(io)?;
    Ok(path.to_path_buf())
}

/// Fig. 4a: z_{j,1}(t) with the ±nu band, and a zoom on the band after T.
fn fig_z1(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    draw_header(root, "Consensus tracking errors z_{j,1}(t)", &inp.title, None)?;
    let region = plot_region(root);
    let nu = p.nu();
    let t_pred = p.t_pred();
    let (top, bottom) = if nu.is_some() {
        let h = region.dim_in_pixel().1;
        let (a, b) = region.split_vertically((h as f64 * 0.56) as u32);
        (a, Some(b))
    } else {
        (region, None)
    };

    // Main panel.
    let cols = column_index(inp.t, p.trange, top.dim_in_pixel().0 as usize);
    let data: Vec<_> = inp
        .followers
        .iter()
        .map(|f| decimate_cols(&cols, inp.t, f.z1))
        .collect();
    let mut ext = extent(&data.iter().collect::<Vec<_>>()).unwrap_or((-1.0, 1.0));
    ext = (ext.0.min(0.0), ext.1.max(0.0));
    if let Some(nu) = nu {
        ext = (ext.0.min(-nu), ext.1.max(nu));
    }
    let (chart, m) = panel(
        root,
        &top,
        &PanelSpec {
            x: p.trange,
            y: pad_range(ext, 0.05),
            y_label: "z_{j,1}",
            caption: None,
            compact: false,
        },
    )?;
    p.draw_spans(root, &m, None)?;
    if let Some(nu) = nu {
        draw_band_fill(root, &m, nu)?;
    }
    for (f, segs) in inp.followers.iter().zip(&data) {
        draw_lines(root, &m, segs, follower_color(f.index), 2, Stroke::Solid)?;
    }
    if let Some(nu) = nu {
        draw_band_edges(root, &m, nu)?;
    }
    if let Some(t) = t_pred {
        draw_t_line(root, &m, t)?;
    }
    draw_frame(root, &m)?;
    drop(chart);

    // Zoom on the band after T.
    if let (Some(nu), Some(bottom)) = (nu, bottom) {
        let (t0, t1) = p.trange;
        let x0 = match t_pred {
            Some(t) if t < t1 => (t - 0.04 * (t1 - t)).max(t0),
            _ => t0 + 0.5 * (t1 - t0),
        };
        let xr = (x0, t1);
        let cols = column_index(inp.t, xr, bottom.dim_in_pixel().0 as usize);
        let data: Vec<_> = inp
            .followers
            .iter()
            .map(|f| decimate_cols(&cols, inp.t, f.z1))
            .collect();
        let (chart, m) = panel(
            root,
            &bottom,
            &PanelSpec {
                x: xr,
                y: (-3.0 * nu, 3.0 * nu),
                y_label: "z_{j,1}  (zoom)",
                caption: Some(match t_pred {
                    Some(_) => "zoom after t = T: |z| ≤ 3ν".to_string(),
                    None => "zoom on the second half of the run: |z| ≤ 3ν".to_string(),
                }),
                compact: false,
            },
        )?;
        p.draw_spans(root, &m, None)?;
        draw_band_fill(root, &m, nu)?;
        for (f, segs) in inp.followers.iter().zip(&data) {
            draw_lines(root, &m, segs, follower_color(f.index), 2, Stroke::Solid)?;
        }
        draw_band_edges(root, &m, nu)?;
        if let Some(t) = t_pred {
            draw_t_line(root, &m, t)?;
        }
        // Tag the band edges inside the zoom panel.
        let pu = m.px((m.x1, nu));
        let pl = m.px((m.x1, -nu));
        label(
            root,
            &format!("+ν = {}", inp.nu_label),
            14.0,
            BAND_EDGE,
            (pu.0 as i32 - 6, pu.1 as i32 - 3),
            HPos::Right,
            VPos::Bottom,
            false,
        )?;
        label(
            root,
            &format!("−ν = −{}", inp.nu_label),
            14.0,
            BAND_EDGE,
            (pl.0 as i32 - 6, pl.1 as i32 + 4),
            HPos::Right,
            VPos::Top,
            false,
        )?;
        draw_frame(root, &m)?;
        drop(chart);
    }

    let mut items = follower_items(p, |j| format!("z_{{{j},1}}  follower {j}"));
    if let Some(nu) = nu {
        items.push(
            LegendItem::fill(BAND_FILL, BAND_EDGE.to_rgba(), format!("±ν = {}", inp.nu_label))
                .with_sub(format!("ν ≈ {}", fmt_num(nu))),
        );
    }
    items.extend(p.t_legend());
    items.extend(p.span_legend());
    draw_legend(root, &items)
}

/// Fig. 4b: y_j(t) against the leader y_0(t).
fn fig_outputs(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    draw_header(
        root,
        "Outputs y_{j}(t) of the followers and y_{0}(t) of the leader",
        &inp.title,
        None,
    )?;
    let region = plot_region(root);
    let cols = column_index(inp.t, p.trange, region.dim_in_pixel().0 as usize);
    let lead = decimate_cols(&cols, inp.t, inp.y0);
    let data: Vec<_> = inp.followers.iter().map(|f| decimate_cols(&cols, inp.t, f.y)).collect();
    let mut all: Vec<&Vec<Vec<(f64, f64)>>> = data.iter().collect();
    all.push(&lead);
    let ext = extent(&all).unwrap_or((-1.0, 1.0));
    let (chart, m) = panel(
        root,
        &region,
        &PanelSpec {
            x: p.trange,
            y: pad_range(ext, 0.05),
            y_label: "y_{j}, y_{0}",
            caption: None,
            compact: false,
        },
    )?;
    p.draw_spans(root, &m, None)?;
    for (f, segs) in inp.followers.iter().zip(&data) {
        draw_lines(root, &m, segs, follower_color(f.index), 2, Stroke::Solid)?;
    }
    draw_lines(root, &m, &lead, LEADER, 2, Stroke::Dashed)?;
    if let Some(t) = p.t_pred() {
        draw_t_line(root, &m, t)?;
    }
    draw_frame(root, &m)?;
    drop(chart);
    let mut items = vec![LegendItem::line(LEADER, 2, Stroke::Dashed, "y_{0}  leader")];
    items.extend(follower_items(p, |j| format!("y_{{{j}}}  follower {j}")));
    items.extend(p.t_legend());
    items.extend(p.span_legend());
    draw_legend(root, &items)
}

/// Fig. 5b: u_j(t); when early spikes dominate, a full-range strip on top and
/// a main panel clipped to a robust range.
fn fig_control(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    let region = plot_region(root);
    let cols = column_index(inp.t, p.trange, region.dim_in_pixel().0 as usize);
    let data: Vec<_> = inp.followers.iter().map(|f| decimate_cols(&cols, inp.t, f.u)).collect();
    let raw: Vec<&[f64]> = inp.followers.iter().map(|f| f.u).collect();
    let yr = auto_y_range(extent(&data.iter().collect::<Vec<_>>()), &raw);

    let note = if yr.clipped {
        // Where is the largest |u|?
        let mut peak = (0.0f64, f64::NAN);
        for pt in data.iter().flatten().flatten() {
            if pt.1.abs() > peak.0.abs() {
                peak = (pt.1, pt.0);
            }
        }
        Some(format!(
            "lower panel: y clipped to [{}, {}] (5th–95th percentile ± 40 %); peak u = {} at t = {} s",
            fmt_num(yr.lo),
            fmt_num(yr.hi),
            fmt_num(peak.0),
            fmt_num(peak.1)
        ))
    } else {
        None
    };
    draw_header(root, "Control inputs u_{j}(t)", &inp.title, note.as_deref())?;

    let main = if yr.clipped {
        let (_, h) = region.dim_in_pixel();
        let (a, b) = region.split_vertically((h as f64 * 0.3) as u32);
        let (chart, m) = panel(
            root,
            &a,
            &PanelSpec {
                x: p.trange,
                y: pad_range(yr.full, 0.05),
                y_label: "u_{j}  (full range)",
                caption: None,
                compact: true,
            },
        )?;
        p.draw_spans(root, &m, None)?;
        for (f, segs) in inp.followers.iter().zip(&data) {
            draw_lines(root, &m, segs, follower_color(f.index), 1, Stroke::Solid)?;
        }
        if let Some(t) = p.t_pred() {
            draw_vline(root, &m, t, T_LINE, 2, Stroke::DashDot)?;
        }
        // Mark the clipped window of the lower panel.
        let lo = yr.lo.max(m.y0);
        let hi = yr.hi.min(m.y1);
        if lo < hi {
            fill_rect_px(root, m.px((m.x0, lo)), m.px((m.x1, hi)), RGBAColor(0, 90, 200, 0.08))?;
        }
        draw_frame(root, &m)?;
        drop(chart);
        b
    } else {
        region
    };
    let (chart, m) = panel(
        root,
        &main,
        &PanelSpec {
            x: p.trange,
            y: (yr.lo, yr.hi),
            y_label: "u_{j}",
            caption: yr
                .clipped
                .then(|| "y range clipped to the bulk of the signal".to_string()),
            compact: false,
        },
    )?;
    p.draw_spans(root, &m, None)?;
    draw_hline(root, &m, 0.0, RGBColor(150, 150, 150), 1, Stroke::Solid)?;
    for (f, segs) in inp.followers.iter().zip(&data) {
        draw_lines(root, &m, segs, follower_color(f.index), 2, Stroke::Solid)?;
    }
    if let Some(t) = p.t_pred() {
        draw_t_line(root, &m, t)?;
    }
    draw_frame(root, &m)?;
    drop(chart);

    let mut items = follower_items(p, |j| format!("u_{{{j}}}  follower {j}"));
    items.extend(p.t_legend());
    if yr.clipped {
        items.push(
            LegendItem::fill(
                RGBAColor(0, 90, 200, 0.08),
                RGBAColor(0, 90, 200, 0.3),
                "window of lower panel",
            )
            .with_sub("(shaded in the full-range strip)"),
        );
    }
    items.extend(p.span_legend());
    draw_legend(root, &items)
}

/// Fig. 6b: chi_hat_{j,i}(t), colour by follower, dash pattern by i.
fn fig_chi_hat(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    draw_header(root, "Adaptive parameter estimates χ̂_{j,i}(t)", &inp.title, None)?;
    if inp.followers.iter().all(|f| f.chi_hat.is_empty()) {
        return no_data_note(root, "no adaptive parameters in this run");
    }
    let region = plot_region(root);
    let cols = column_index(inp.t, p.trange, region.dim_in_pixel().0 as usize);
    let mut data = Vec::new();
    for f in &inp.followers {
        for (i, c) in f.chi_hat.iter().enumerate() {
            data.push((f.index, i + 1, decimate_cols(&cols, inp.t, c)));
        }
    }
    let ext = extent(&data.iter().map(|d| &d.2).collect::<Vec<_>>()).unwrap_or((-1.0, 1.0));
    let (chart, m) = panel(
        root,
        &region,
        &PanelSpec {
            x: p.trange,
            y: pad_range(ext, 0.05),
            y_label: "χ̂_{j,i}",
            caption: None,
            compact: false,
        },
    )?;
    p.draw_spans(root, &m, None)?;
    for (j, i, segs) in &data {
        draw_lines(root, &m, segs, follower_color(*j), 2, Stroke::nth(i - 1))?;
    }
    if let Some(t) = p.t_pred() {
        draw_t_line(root, &m, t)?;
    }
    draw_frame(root, &m)?;
    drop(chart);
    let mut items: Vec<LegendItem> = data
        .iter()
        .map(|(j, i, _)| {
            LegendItem::line(
                follower_color(*j),
                2,
                Stroke::nth(i - 1),
                format!("χ̂_{{{j},{i}}}  follower {j}, i = {i}"),
            )
        })
        .collect();
    items.extend(p.t_legend());
    items.extend(p.span_legend());
    draw_legend(root, &items)
}

/// Fig. 5a: alpha_{j,1} and its filtered version zeta_{j,1}, one panel per follower.
fn fig_filter(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    draw_header(
        root,
        "Virtual control α_{j,1}(t) and command-filter output ζ_{j,1}(t)",
        &inp.title,
        None,
    )?;
    let n = inp.followers.len();
    if n == 0 {
        return no_data_note(root, "no followers in this run");
    }
    let region = plot_region(root);
    let ncols = match n {
        1 => 1,
        2..=4 => 2,
        _ => 3,
    };
    let nrows = n.div_ceil(ncols);
    let cells = region.split_evenly((nrows, ncols));
    let mut any_clipped = false;
    for (f, cell) in inp.followers.iter().zip(cells.iter()) {
        let cols = column_index(inp.t, p.trange, cell.dim_in_pixel().0 as usize);
        let a = decimate_cols(&cols, inp.t, f.alpha1);
        let z = decimate_cols(&cols, inp.t, f.zeta1);
        let yr = auto_y_range(extent(&[&a, &z]), &[f.alpha1, f.zeta1]);
        any_clipped |= yr.clipped;
        let j = f.index;
        let caption = if yr.clipped {
            format!(
                "follower {j}  (y clipped; full range [{}, {}])",
                fmt_num(yr.full.0),
                fmt_num(yr.full.1)
            )
        } else {
            format!("follower {j}")
        };
        let (chart, m) = panel(
            root,
            cell,
            &PanelSpec {
                x: p.trange,
                y: (yr.lo, yr.hi),
                y_label: &format!("α_{{{j},1}}, ζ_{{{j},1}}"),
                caption: Some(caption),
                compact: n > 1,
            },
        )?;
        p.draw_spans(root, &m, Some(j))?;
        draw_lines(root, &m, &a, follower_color(j), 3, Stroke::Solid)?;
        draw_lines(root, &m, &z, LEADER, 1, Stroke::Dashed)?;
        if let Some(t) = p.t_pred() {
            draw_t_line(root, &m, t)?;
        }
        draw_frame(root, &m)?;
        drop(chart);
    }
    let mut items = vec![
        LegendItem::line(RGBColor(110, 110, 110), 3, Stroke::Solid, "α_{j,1}  virtual control")
            .with_sub("in the follower's colour"),
        LegendItem::line(LEADER, 1, Stroke::Dashed, "ζ_{j,1}  filter output"),
        LegendItem::heading("followers"),
    ];
    items.extend(follower_items(p, |j| format!("follower {j}")));
    items.extend(p.t_legend());
    items.extend(p.span_legend());
    if any_clipped {
        items.push(LegendItem::heading("y clipped where noted"));
    }
    draw_legend(root, &items)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_cuts_segments_at_the_rectangle() {
        let r = (0.0, 10.0, -1.0, 1.0);
        assert_eq!(clip_segment((-5.0, 0.0), (5.0, 0.0), r), Some(((0.0, 0.0), (5.0, 0.0))));
        assert_eq!(clip_segment((1.0, 2.0), (9.0, 2.0), r), None);
        let pieces = clip_polyline(&[(0.0, 0.0), (1.0, 5.0), (2.0, 0.0), (3.0, 0.5)], r);
        assert_eq!(pieces.len(), 2);
        assert!(pieces.iter().flatten().all(|p| p.1 <= 1.0 && p.1 >= -1.0));
    }

    #[test]
    fn dashes_alternate_on_and_off() {
        let d = dash_polyline(&[(0.0, 0.0), (30.0, 0.0)], &[5.0, 5.0]);
        assert_eq!(d.len(), 3);
        assert_eq!(d[1], vec![(10.0, 0.0), (15.0, 0.0)]);
    }

    #[test]
    fn numbers_and_markup() {
        assert_eq!(fmt_num(16.0 / 121.0), "0.1322");
        assert_eq!(fmt_num(2.0), "2");
        assert_eq!(fmt_num(-259.4), "-259.4");
        assert_eq!(fmt_num(2.5e6), "2.5e6");
        assert_eq!(fmt_tick(0.30000000000000004, 1.0), "0.3");
        assert_eq!(fmt_tick(1e-17, 1.0), "0");
        assert_eq!(
            parse_markup("z_{j,1}(t) a_b"),
            vec![
                ("z".to_string(), false),
                ("j,1".to_string(), true),
                ("(t) a_b".to_string(), false)
            ]
        );
    }

    #[test]
    fn robust_range_clips_only_rare_spikes() {
        let mut u: Vec<f64> = (0..10_000).map(|i| (i as f64 * 0.01).sin()).collect();
        let plain = auto_y_range(Some((-1.0, 1.0)), &[&u]);
        assert!(!plain.clipped);
        u[3] = -500.0;
        let r = auto_y_range(Some((-500.0, 1.0)), &[&u]);
        assert!(r.clipped && r.lo > -5.0 && r.hi > 1.0);
    }
}
