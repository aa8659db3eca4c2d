//! The legend strip right of the plots, the figure header and the no-data note.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::RGBAColor;

use super::draw::{err, plot_region, stroke_px, Root};
use super::geometry::dash_polyline;
use super::style::{follower_color, Stroke, HEADER_H, HEIGHT, LEGEND_W, SUBTLE, TEXT, WIDTH};
use super::text::{fit_text, label};
use super::Prep;

enum Swatch {
    Line(RGBColor, u32, Stroke),
    Fill(RGBAColor, RGBAColor),
    Heading,
}

pub(super) struct LegendItem {
    swatch: Swatch,
    text: String,
    sub: Option<String>,
}

impl LegendItem {
    pub(super) fn line(c: RGBColor, w: u32, d: Stroke, text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Line(c, w, d),
            text: text.into(),
            sub: None,
        }
    }
    pub(super) fn fill(fill: RGBAColor, edge: RGBAColor, text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Fill(fill, edge),
            text: text.into(),
            sub: None,
        }
    }
    pub(super) fn heading(text: impl Into<String>) -> Self {
        LegendItem {
            swatch: Swatch::Heading,
            text: text.into(),
            sub: None,
        }
    }
    pub(super) fn with_sub(mut self, s: impl Into<String>) -> Self {
        self.sub = Some(s.into());
        self
    }
}

/// Draws the legend in the strip right of the plots.
pub(super) fn draw_legend(root: &Root, items: &[LegendItem]) -> Result<(), String> {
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
pub(super) fn draw_header(root: &Root, title: &str, run: &str, note: Option<&str>) -> Result<(), String> {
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

pub(super) fn follower_items(p: &Prep, name: impl Fn(usize) -> String) -> Vec<LegendItem> {
    p.input
        .followers
        .iter()
        .map(|f| LegendItem::line(follower_color(f.index), 2, Stroke::Solid, name(f.index)))
        .collect()
}

pub(super) fn no_data_note(root: &Root, what: &str) -> Result<(), String> {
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
