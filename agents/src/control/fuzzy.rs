//! Fuzzy basis (2.6)-(2.8) with the example's Gaussian memberships
//! mu_s(x) = exp(-((x - c_s)/w)^2) (Section 5: c_s = 6 - s, s = 1..11, w = 2) and product
//! inference over xbar_{j,i} = (x_{j,1}, ..., x_{j,i}) with one shared rule index s.
//!
//! phi_s = prod_l mu_s(x_l) / sum_s' prod_l mu_s'(x_l) is evaluated as a softmax of the
//! log-memberships, so it stays finite where the plain quotient is 0/0. Since
//! sum_l ((x_l - c)/w)^2 = (i/w^2)(c - m)^2 + (terms free of c), m = mean of x_1..x_i, the
//! softmax only depends on (c_s - m)^2; on equally spaced centres its terms follow a
//! geometric-quadratic recurrence from the centre nearest m, so psi costs 3 exp per level.

use crate::bounds::{MAX_ORDER, MAX_RULES};

#[derive(Clone, Debug, PartialEq)]
pub struct FuzzyBasis {
    centres: Vec<f64>,
    inv_w2: f64,
    hi: f64,
    /// Spacing h of the centres (0 for a single rule).
    spacing: f64,
    /// Per level i (a = i/w^2): exp(-a h^2) and the ratio step q = exp(-2 a h^2).
    e_h: [f64; MAX_ORDER],
    q: [f64; MAX_ORDER],
}

impl FuzzyBasis {
    /// `count` centres equally spaced on [lo, hi] (descending like the paper's c_s = 6 - s) and
    /// membership width `width`. Callers validate (count in 1..=MAX_RULES, width > 0).
    pub fn new(lo: f64, hi: f64, count: usize, width: f64) -> Self {
        let centres = if count == 1 {
            vec![0.5 * (lo + hi)]
        } else {
            (0..count)
                .map(|s| hi - (hi - lo) * s as f64 / (count - 1) as f64)
                .collect()
        };
        let spacing = if count > 1 { (hi - lo) / (count - 1) as f64 } else { 0.0 };
        let inv_w2 = 1.0 / (width * width);
        let level = |l: usize, k: f64| (-k * (l + 1) as f64 * inv_w2 * spacing * spacing).exp();
        FuzzyBasis {
            centres,
            inv_w2,
            hi,
            spacing,
            e_h: std::array::from_fn(|l| level(l, 1.0)),
            q: std::array::from_fn(|l| level(l, 2.0)),
        }
    }

    /// The paper's basis: centres 5, 4, ..., -5, width 2.
    pub fn paper() -> Self {
        Self::new(-5.0, 5.0, 11, 2.0)
    }

    pub fn centres(&self) -> &[f64] {
        &self.centres
    }

    /// phi(xbar) (2.7) into `out` (len = number of rules).
    pub fn phi(&self, xbar: &[f64], out: &mut [f64]) {
        let mut logit = [0.0; MAX_RULES];
        let r = self.centres.len();
        for &x in xbar {
            self.accumulate(x, &mut logit[..r]);
        }
        let m = logit[..r].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for s in 0..r {
            out[s] = (logit[s] - m).exp();
            sum += out[s];
        }
        for v in out.iter_mut().take(r) {
            *v /= sum;
        }
    }

    /// psi_{j,i} = ||phi(xbar_{j,i})||_2 + 1 for every level i = 1..x.len() at once, into `psi`.
    pub fn psi_levels(&self, x: &[f64], psi: &mut [f64]) {
        let r = self.centres.len();
        let mut sum_x = 0.0;
        for (l, &xl) in x.iter().enumerate() {
            sum_x += xl;
            if r == 1 {
                psi[l] = 2.0;
                continue;
            }
            let i = (l + 1) as f64;
            let m = sum_x / i;
            let a = i * self.inv_w2;
            let h = self.spacing;
            // nearest centre (index grows as the centre decreases); e = 1 there, < 1 elsewhere
            let pos = ((self.hi - m) / h).round();
            let star = if pos.is_nan() || pos <= 0.0 {
                0
            } else if pos >= (r - 1) as f64 {
                r - 1
            } else {
                pos as usize
            };
            let d0 = self.centres[star] - m;
            let (e_h, q) = (self.e_h[l], self.q[l]);
            let (mut sum, mut sq) = (1.0, 1.0);
            // first ratios exp(-a (h^2 -+ 2 h d0)) = e_h / g, e_h g with g = exp(-2 a h d0):
            // one exp, unless g could overflow (m far outside the centres)
            let t = 2.0 * a * h * d0;
            let (up, down) = if t.abs() < 600.0 && e_h > 1e-200 {
                let g = (-t).exp();
                (e_h / g, e_h * g)
            } else {
                ((-a * (h * h - 2.0 * h * d0)).exp(), (-a * (h * h + 2.0 * h * d0)).exp())
            };
            // towards smaller centres: exponent steps -a((d0 - k h)^2 - (d0 - (k-1) h)^2)
            let mut ratio = up;
            let mut e = 1.0;
            for _ in star + 1..r {
                e *= ratio;
                sum += e;
                sq += e * e;
                ratio *= q;
            }
            let mut ratio = down;
            let mut e = 1.0;
            for _ in 0..star {
                e *= ratio;
                sum += e;
                sq += e * e;
                ratio *= q;
            }
            psi[l] = sq.sqrt() / sum + 1.0;
        }
    }

    #[inline]
    fn accumulate(&self, x: f64, logit: &mut [f64]) {
        for (l, &c) in logit.iter_mut().zip(&self.centres) {
            let d = x - c;
            *l -= d * d * self.inv_w2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive_phi(b: &FuzzyBasis, xbar: &[f64]) -> Vec<f64> {
        let w: Vec<f64> = b
            .centres()
            .iter()
            .map(|c| xbar.iter().map(|x| (-((x - c) / 2.0).powi(2)).exp()).product())
            .collect();
        let s: f64 = w.iter().sum();
        w.iter().map(|v| v / s).collect()
    }

    #[test]
    fn paper_centres() {
        let b = FuzzyBasis::paper();
        assert_eq!(
            b.centres(),
            &[5.0, 4.0, 3.0, 2.0, 1.0, 0.0, -1.0, -2.0, -3.0, -4.0, -5.0]
        );
    }

    #[test]
    fn sums_to_one_and_matches_the_plain_quotient() {
        let b = FuzzyBasis::paper();
        let mut phi = [0.0; 11];
        for xbar in [&[0.3][..], &[-1.2, 1.0], &[4.9, -3.3, 0.1], &[12.0, -7.0]] {
            b.phi(xbar, &mut phi);
            assert!((phi.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            for (a, e) in phi.iter().zip(naive_phi(&b, xbar)) {
                assert!((a - e).abs() < 1e-14, "{a} vs {e} at {xbar:?}");
            }
        }
    }

    #[test]
    fn finite_far_outside_the_fuzzy_set() {
        let b = FuzzyBasis::paper();
        let mut phi = [0.0; 11];
        for xbar in [&[1e3][..], &[-1e3, 1e3], &[1e150, -1e150]] {
            b.phi(xbar, &mut phi);
            assert!(phi.iter().all(|v| v.is_finite()), "{phi:?}");
            assert!((phi.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            let mut psi = [0.0; 2];
            b.psi_levels(&xbar[..xbar.len().min(2)], &mut psi[..xbar.len().min(2)]);
            assert!(psi.iter().all(|v| v.is_finite()));
        }
        // the plain quotient is 0/0 there: this is why the softmax form exists
        assert!(naive_phi(&b, &[1e3]).iter().any(|v| v.is_nan()));
        // at x = 1e3 all weight sits on the nearest centre
        b.phi(&[1e3], &mut phi);
        assert_eq!(phi[0], 1.0);
    }

    #[test]
    fn psi_recurrence_equals_the_direct_softmax() {
        for b in [
            FuzzyBasis::paper(),
            FuzzyBasis::new(-3.0, 7.0, 6, 1.3),
            FuzzyBasis::new(0.0, 0.0, 1, 1.0),
            FuzzyBasis::new(-5.0, 5.0, 11, 0.05),
        ] {
            let r = b.centres().len();
            for x in [
                [0.0, 0.0, 0.0],
                [-1.2, 1.0, 0.3],
                [5.5, -7.0, 2.0],
                [60.0, -40.0, 100.0],
                [-1e3, 1e3, 3.0],
                [2.5, 2.5, 2.5],
                [1e5, -3e4, 0.0],
            ] {
                let mut psi = [0.0; 3];
                b.psi_levels(&x, &mut psi);
                let mut phi = vec![0.0; r];
                for i in 1..=3 {
                    b.phi(&x[..i], &mut phi);
                    let norm = phi.iter().map(|v| v * v).sum::<f64>().sqrt();
                    // the direct softmax loses ~x^2 eps in its logits; the recurrence does not
                    let tol = 1e-14 + 1e-16 * x.iter().map(|v| v * v).fold(0.0, f64::max);
                    assert!(
                        (psi[i - 1] - (norm + 1.0)).abs() < tol,
                        "{x:?} level {i}: {} vs {}",
                        psi[i - 1],
                        norm + 1.0
                    );
                }
            }
        }
    }

    #[test]
    fn psi_is_norm_plus_one_at_every_level() {
        let b = FuzzyBasis::paper();
        let x = [0.6, -0.9, 2.5];
        let mut psi = [0.0; 3];
        b.psi_levels(&x, &mut psi);
        for i in 1..=3 {
            let phi = naive_phi(&b, &x[..i]);
            let norm = phi.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((psi[i - 1] - (norm + 1.0)).abs() < 1e-14);
            assert!(psi[i - 1] > 1.0 && psi[i - 1] <= 2.0);
        }
    }
}
