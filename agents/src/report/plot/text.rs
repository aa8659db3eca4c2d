//! Text: the embedded font, number formatting, and labels laid out with ab_glyph directly
//! (plotters' ab_glyph path ignores glyph side bearings), with a tiny markup: `_{...}` is a
//! subscript.

use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::{register_font, FontStyle};

use ab_glyph::{point, Font, FontRef, Glyph, GlyphId, PxScale, ScaleFont};

use super::draw::{err, Root};
use super::style::TEXT;
use super::PlotError;

static FONT_BYTES: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/DejaVuSans.ttf"));
const FAMILY: &str = "sans-serif";

pub(super) fn ensure_font() -> Result<(), PlotError> {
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

pub(super) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&TEXT)
}

/// A number with up to 4 significant digits, trailing zeros trimmed.
pub(super) fn fmt_num(v: f64) -> String {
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
pub(super) fn fmt_tick(v: f64, span: f64) -> String {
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
pub(super) fn label(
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

/// Shortens `s` with an ellipsis until it fits `max_w` pixels.
pub(super) fn fit_text(s: &str, size: f32, max_w: u32) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
