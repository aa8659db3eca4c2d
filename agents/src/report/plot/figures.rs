//! The five figures (Zhu & Li 2025, Figs. 4-6), one function each.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::RGBAColor;

use super::draw::{
    draw_band_edges, draw_band_fill, draw_frame, draw_hline, draw_lines, draw_t_line, draw_vline, fill_rect_px, panel,
    plot_region, Chart, Map, PanelSpec, Root,
};
use super::geometry::{auto_y_range, column_index, decimate_cols, extent, pad_range};
use super::legend::{draw_header, draw_legend, follower_items, no_data_note, LegendItem};
use super::style::{follower_color, Stroke, BAND_EDGE, BAND_FILL, LEADER, T_LINE};
use super::text::{fmt_num, label};
use super::{FollowerTrace, Prep};

/// Fig. 4a: z_{j,1}(t) with the ±nu band, and a zoom on the band after T.
pub(super) fn fig_z1(p: &Prep, root: &Root) -> Result<(), String> {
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
    let data = per_follower(p, &cols, |f| f.z1);
    let mut ext = extent(&data.iter().collect::<Vec<_>>()).unwrap_or((-1.0, 1.0));
    ext = (ext.0.min(0.0), ext.1.max(0.0));
    if let Some(nu) = nu {
        ext = (ext.0.min(-nu), ext.1.max(nu));
    }
    let (chart, m) = run_panel(p, root, &top, ext, "z_{j,1}")?;
    draw_z1_body(p, root, &m, &data, nu)?;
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
        let data = per_follower(p, &cols, |f| f.z1);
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
        draw_z1_body(p, root, &m, &data, Some(nu))?;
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
    finish_legend(p, root, items)
}

/// Fig. 4b: y_j(t) against the leader y_0(t).
pub(super) fn fig_outputs(p: &Prep, root: &Root) -> Result<(), String> {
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
    let data = per_follower(p, &cols, |f| f.y);
    let mut all: Vec<&Vec<Vec<(f64, f64)>>> = data.iter().collect();
    all.push(&lead);
    let ext = extent(&all).unwrap_or((-1.0, 1.0));
    let (chart, m) = run_panel(p, root, &region, ext, "y_{j}, y_{0}")?;
    p.draw_spans(root, &m, None)?;
    draw_follower_lines(p, root, &m, &data, 2)?;
    draw_lines(root, &m, &lead, LEADER, 2, Stroke::Dashed)?;
    finish_panel(p, root, &m)?;
    drop(chart);
    let mut items = vec![LegendItem::line(LEADER, 2, Stroke::Dashed, "y_{0}  leader")];
    items.extend(follower_items(p, |j| format!("y_{{{j}}}  follower {j}")));
    finish_legend(p, root, items)
}

/// Fig. 5b: u_j(t); when early spikes dominate, a full-range strip on top and
/// a main panel clipped to a robust range.
pub(super) fn fig_control(p: &Prep, root: &Root) -> Result<(), String> {
    let inp = p.input;
    let region = plot_region(root);
    let cols = column_index(inp.t, p.trange, region.dim_in_pixel().0 as usize);
    let data = per_follower(p, &cols, |f| f.u);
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
        draw_follower_lines(p, root, &m, &data, 1)?;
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
    draw_follower_lines(p, root, &m, &data, 2)?;
    finish_panel(p, root, &m)?;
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
pub(super) fn fig_chi_hat(p: &Prep, root: &Root) -> Result<(), String> {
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
    let (chart, m) = run_panel(p, root, &region, ext, "χ̂_{j,i}")?;
    p.draw_spans(root, &m, None)?;
    for (j, i, segs) in &data {
        draw_lines(root, &m, segs, follower_color(*j), 2, Stroke::nth(i - 1))?;
    }
    finish_panel(p, root, &m)?;
    drop(chart);
    let items: Vec<LegendItem> = data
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
    finish_legend(p, root, items)
}

/// Fig. 5a: alpha_{j,1} and its filtered version zeta_{j,1}, one panel per follower.
pub(super) fn fig_filter(p: &Prep, root: &Root) -> Result<(), String> {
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
        finish_panel(p, root, &m)?;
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

// ---------------------------------------------------------------------------
// Pieces shared by the figures
// ---------------------------------------------------------------------------

type Segments = Vec<Vec<(f64, f64)>>;

/// One series of every follower, decimated to the pixel columns `cols`.
fn per_follower<'a>(p: &Prep<'a>, cols: &[i32], series: impl Fn(&FollowerTrace<'a>) -> &'a [f64]) -> Vec<Segments> {
    let inp = p.input;
    inp.followers
        .iter()
        .map(|f| decimate_cols(cols, inp.t, series(f)))
        .collect()
}

/// A panel over the whole run whose y range is `ext` padded by 5 %.
fn run_panel<'a, 'b>(
    p: &Prep,
    root: &Root<'b>,
    area: &'a Root<'b>,
    ext: (f64, f64),
    y_label: &str,
) -> Result<(Chart<'a, 'b>, Map), String> {
    panel(
        root,
        area,
        &PanelSpec {
            x: p.trange,
            y: pad_range(ext, 0.05),
            y_label,
            caption: None,
            compact: false,
        },
    )
}

/// Each follower's polylines `data` in its colour, solid, `width` pixels wide.
fn draw_follower_lines(p: &Prep, root: &Root, m: &Map, data: &[Segments], width: u32) -> Result<(), String> {
    for (f, segs) in p.input.followers.iter().zip(data) {
        draw_lines(root, m, segs, follower_color(f.index), width, Stroke::Solid)?;
    }
    Ok(())
}

/// Spans, the ±nu band (if any), the z_{j,1} lines and the t = T line of a z1 panel.
fn draw_z1_body(p: &Prep, root: &Root, m: &Map, data: &[Segments], nu: Option<f64>) -> Result<(), String> {
    p.draw_spans(root, m, None)?;
    if let Some(nu) = nu {
        draw_band_fill(root, m, nu)?;
    }
    draw_follower_lines(p, root, m, data, 2)?;
    if let Some(nu) = nu {
        draw_band_edges(root, m, nu)?;
    }
    if let Some(t) = p.t_pred() {
        draw_t_line(root, m, t)?;
    }
    Ok(())
}

/// The t = T line (if T lies in the run) and the frame, drawn last on a panel.
fn finish_panel(p: &Prep, root: &Root, m: &Map) -> Result<(), String> {
    if let Some(t) = p.t_pred() {
        draw_t_line(root, m, t)?;
    }
    draw_frame(root, m)
}

/// `items`, then the t = T entry and the shaded spans, drawn as the legend.
fn finish_legend(p: &Prep, root: &Root, mut items: Vec<LegendItem>) -> Result<(), String> {
    items.extend(p.t_legend());
    items.extend(p.span_legend());
    draw_legend(root, &items)
}
