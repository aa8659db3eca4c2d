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
//!
//! Layer: report (imports nothing above report).

mod draw;
mod figures;
mod geometry;
mod legend;
mod style;
mod text;

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use plotters::prelude::*;
use plotters::style::RGBAColor;

use draw::{draw_vspan, Map, Root};
use figures::{fig_chi_hat, fig_control, fig_filter, fig_outputs, fig_z1};
use geometry::{column_index, decimate_cols};
use legend::LegendItem;
pub use style::{follower_rgb, span_rgb};
use style::{Stroke, HEIGHT, SPAN_COLORS, T_LINE, WIDTH};
use text::{ensure_font, fmt_num};

// ---------------------------------------------------------------------------
// Public API
// ---------------------------------------------------------------------------

/// A shaded time span, e.g. a dropped communication link.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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
