//! Fuzzy basis (2.6)-(2.8) with the example's Gaussian memberships
//! mu_s(x) = exp(-((x - c_s)/w)^2) (Section 5: c_s = 6 - s, s = 1..11, w = 2) and product
//! inference over xbar_{j,i} = (x_{j,1}, ..., x_{j,i}) with one shared rule index s.
//!
//! phi_s = prod_l mu_s(x_l) / sum_s' prod_l mu_s'(x_l) is evaluated as a softmax of the
//! log-memberships, so it stays finite where the plain quotient is 0/0.

/// Most rules a basis may have (scratch space lives on the stack).
pub const MAX_RULES: usize = 64;

#[derive(Clone, Debug, PartialEq)]
pub struct FuzzyBasis {
    centres: Vec<f64>,
    inv_w2: f64,
}

impl FuzzyBasis {
    /// `count` centres equally spaced on [lo, hi] (descending like the paper's c_s = 6 - s) and
    /// membership width `width`. Callers validate (count in 1..=MAX_RULES, width > 0).
    pub fn new(lo: f64, hi: f64, count: usize, width: f64) -> Self {
        let centres = if count == 1 {
            vec![0.5 * (lo + hi)]
        } else {
            (0..count).map(|s| hi - (hi - lo) * s as f64 / (count - 1) as f64).collect()
        };
        FuzzyBasis { centres, inv_w2: 1.0 / (width * width) }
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
        let mut logit = [0.0; MAX_RULES];
        let r = self.centres.len();
        for (i, &xi) in x.iter().enumerate() {
            self.accumulate(xi, &mut logit[..r]);
            let m = logit[..r].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let (mut sum, mut sq) = (0.0, 0.0);
            for &l in &logit[..r] {
                let e = (l - m).exp();
                sum += e;
                sq += e * e;
            }
            psi[i] = sq.sqrt() / sum + 1.0;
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
        assert_eq!(b.centres(), &[5.0, 4.0, 3.0, 2.0, 1.0, 0.0, -1.0, -2.0, -3.0, -4.0, -5.0]);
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
