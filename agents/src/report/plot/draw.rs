//! Drawing primitives: the data-to-pixel map, lines, spans, bands, frames and panels.

use std::fmt;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::RGBAColor;

use super::geometry::{clip_polyline, dash_polyline, sane_range};
use super::style::{Stroke, BAND_EDGE, BAND_FILL, HEADER_H, HEIGHT, LEGEND_W, TEXT, T_LINE, WIDTH};
use super::text::{fit_text, fmt_num, fmt_tick, font, label};

pub(super) type Root<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
pub(super) type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

pub(super) fn err<E: fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Data-to-pixel map of one panel's plotting rectangle.
#[derive(Clone, Copy, Debug)]
pub(super) struct Map {
    pub(super) x0: f64,
    pub(super) x1: f64,
    pub(super) y0: f64,
    pub(super) y1: f64,
    pub(super) px0: f64,
    pub(super) px1: f64,
    pub(super) py0: f64,
    pub(super) py1: f64,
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
    pub(super) fn px(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (
            self.px0 + (x - self.x0) / (self.x1 - self.x0) * (self.px1 - self.px0),
            self.py0 + (y - self.y0) / (self.y1 - self.y0) * (self.py1 - self.py0),
        )
    }
}

/// Draws a pixel-space polyline `width` pixels wide with anti-aliased 1 px
/// strokes (plotters' wide-path polygons misbehave on spiky data).
pub(super) fn stroke_px(root: &Root, pts: &[(f64, f64)], color: RGBColor, width: u32) -> Result<(), String> {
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
pub(super) fn draw_lines(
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

pub(super) fn draw_hline(
    root: &Root,
    m: &Map,
    y: f64,
    color: RGBColor,
    width: u32,
    dash: Stroke,
) -> Result<(), String> {
    draw_lines(root, m, &[vec![(m.x0, y), (m.x1, y)]], color, width, dash)
}

pub(super) fn draw_vline(
    root: &Root,
    m: &Map,
    x: f64,
    color: RGBColor,
    width: u32,
    dash: Stroke,
) -> Result<(), String> {
    draw_lines(root, m, &[vec![(x, m.y0), (x, m.y1)]], color, width, dash)
}

pub(super) fn fill_rect_px(root: &Root, a: (f64, f64), b: (f64, f64), color: RGBAColor) -> Result<(), String> {
    let (l, r) = (a.0.min(b.0).round() as i32, a.0.max(b.0).round() as i32);
    let (t, bt) = (a.1.min(b.1).round() as i32, a.1.max(b.1).round() as i32);
    root.draw(&Rectangle::new([(l, t), (r.max(l + 1), bt.max(t + 1))], color.filled()))
        .map_err(err)
}

/// A translucent vertical span between t = a and t = b with faint edges.
pub(super) fn draw_vspan(root: &Root, m: &Map, a: f64, b: f64, fill: RGBAColor, edge: RGBAColor) -> Result<(), String> {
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
pub(super) fn draw_band_fill(root: &Root, m: &Map, nu: f64) -> Result<(), String> {
    let lo = (-nu).max(m.y0);
    let hi = nu.min(m.y1);
    if lo >= hi {
        return Ok(());
    }
    fill_rect_px(root, m.px((m.x0, lo)), m.px((m.x1, hi)), BAND_FILL)
}

pub(super) fn draw_band_edges(root: &Root, m: &Map, nu: f64) -> Result<(), String> {
    draw_hline(root, m, nu, BAND_EDGE, 1, Stroke::Dashed)?;
    draw_hline(root, m, -nu, BAND_EDGE, 1, Stroke::Dashed)
}

/// Vertical line at t = T with a "T = .. s" tag at its top.
pub(super) fn draw_t_line(root: &Root, m: &Map, t: f64) -> Result<(), String> {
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

pub(super) fn draw_frame(root: &Root, m: &Map) -> Result<(), String> {
    let a = m.px((m.x0, m.y0));
    let b = m.px((m.x1, m.y1));
    let (l, r) = (a.0.min(b.0) as i32, a.0.max(b.0) as i32);
    let (t, bt) = (a.1.min(b.1) as i32, a.1.max(b.1) as i32);
    root.draw(&Rectangle::new([(l, t), (r, bt)], RGBColor(60, 60, 60).stroke_width(1)))
        .map_err(err)
}

pub(super) struct PanelSpec<'s> {
    pub(super) x: (f64, f64),
    pub(super) y: (f64, f64),
    pub(super) y_label: &'s str,
    pub(super) caption: Option<String>,
    /// Smaller fonts and label areas, for grids of panels.
    pub(super) compact: bool,
}

/// Builds a panel with grid, ticks and axis labels; returns its map.
pub(super) fn panel<'a, 'b>(
    root: &Root<'b>,
    area: &'a Root<'b>,
    spec: &PanelSpec,
) -> Result<(Chart<'a, 'b>, Map), String> {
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

/// Splits the canvas into the plot region (left) and returns it.
pub(super) fn plot_region<'b>(root: &Root<'b>) -> Root<'b> {
    let body = root
        .clone()
        .shrink((0, HEADER_H), (WIDTH as i32 - LEGEND_W, HEIGHT as i32 - HEADER_H));
    body.margin(0, 6, 4, 0)
}
