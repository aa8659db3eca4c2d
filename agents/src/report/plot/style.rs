//! Canvas size, colours and stroke patterns shared by every figure.

use plotters::style::{RGBAColor, RGBColor};

pub(super) const WIDTH: u32 = 1200;
pub(super) const HEIGHT: u32 = 800;
pub(super) const HEADER_H: i32 = 66;
pub(super) const LEGEND_W: i32 = 250;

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
pub(super) const SPAN_COLORS: [(u8, u8, u8); 4] = [(230, 60, 60), (60, 90, 230), (230, 170, 0), (0, 170, 150)];
pub(super) const LEADER: RGBColor = RGBColor(0, 0, 0);
pub(super) const T_LINE: RGBColor = RGBColor(70, 70, 70);
pub(super) const BAND_EDGE: RGBColor = RGBColor(90, 90, 90);
pub(super) const BAND_FILL: RGBAColor = RGBAColor(120, 120, 120, 0.16);
pub(super) const TEXT: RGBColor = RGBColor(20, 20, 20);
pub(super) const SUBTLE: RGBColor = RGBColor(90, 90, 90);

pub(super) fn follower_color(j: usize) -> RGBColor {
    let (r, g, b) = follower_rgb(j);
    RGBColor(r, g, b)
}

/// The colour of the i-th kind of shaded span (in order of first appearance), as (r, g, b).
pub fn span_rgb(i: usize) -> (u8, u8, u8) {
    SPAN_COLORS[i % SPAN_COLORS.len()]
}

/// Follower j's colour (1-based), as (r, g, b); the HTML report uses the same.
pub fn follower_rgb(j: usize) -> (u8, u8, u8) {
    PALETTE[j.saturating_sub(1) % PALETTE.len()]
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Stroke {
    Solid,
    Dashed,
    Dotted,
    DashDot,
    LongDash,
}

impl Stroke {
    /// On/off lengths in pixels.
    pub(super) fn pattern(self) -> &'static [f64] {
        match self {
            Stroke::Solid => &[],
            Stroke::Dashed => &[9.0, 6.0],
            Stroke::Dotted => &[2.5, 4.0],
            Stroke::DashDot => &[11.0, 4.0, 2.5, 4.0],
            Stroke::LongDash => &[18.0, 6.0],
        }
    }
    pub(super) fn nth(i: usize) -> Stroke {
        [
            Stroke::Solid,
            Stroke::Dashed,
            Stroke::Dotted,
            Stroke::DashDot,
            Stroke::LongDash,
        ][i % 5]
    }
}
