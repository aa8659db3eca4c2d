//! Data-space geometry: per-column min/max decimation, clipping to the plot rectangle,
//! dash patterns, percentiles and axis ranges.

/// Column marker of a non-finite time sample.
const BREAK: i32 = i32::MIN;

/// Pixel column of each sample: `-1` left of the range, `columns` right of it.
pub(super) fn column_index(t: &[f64], (x0, x1): (f64, f64), columns: usize) -> Vec<i32> {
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

pub(super) fn decimate_cols(cols: &[i32], t: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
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
pub(super) fn clip_polyline(seg: &[(f64, f64)], r: (f64, f64, f64, f64)) -> Vec<Vec<(f64, f64)>> {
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
pub(super) fn dash_polyline(pts: &[(f64, f64)], pattern: &[f64]) -> Vec<Vec<(f64, f64)>> {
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

pub(super) fn extent(sets: &[&Vec<Vec<(f64, f64)>>]) -> Option<(f64, f64)> {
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
pub(super) fn pad_range((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span.is_finite() && span > f64::EPSILON * lo.abs().max(hi.abs()) {
        sane_range((lo - frac * span, hi + frac * span))
    } else {
        sane_range((lo, hi))
    }
}

/// A finite axis range with `lo < hi`, within ±1e300 (beyond that nothing
/// useful can be drawn anyway).
pub(super) fn sane_range((lo, hi): (f64, f64)) -> (f64, f64) {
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
pub(super) struct YRange {
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) clipped: bool,
    pub(super) full: (f64, f64),
}

pub(super) fn auto_y_range(full: Option<(f64, f64)>, raw: &[&[f64]]) -> YRange {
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
    fn robust_range_clips_only_rare_spikes() {
        let mut u: Vec<f64> = (0..10_000).map(|i| (i as f64 * 0.01).sin()).collect();
        let plain = auto_y_range(Some((-1.0, 1.0)), &[&u]);
        assert!(!plain.clipped);
        u[3] = -500.0;
        let r = auto_y_range(Some((-500.0, 1.0)), &[&u]);
        assert!(r.clipped && r.lo > -5.0 && r.hi > 1.0);
    }
}
