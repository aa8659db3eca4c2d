//! Scalar pieces of the control law: signed powers, Xi (4.8), the gains of Theorem 4.1 and
//! the comparison law (5.2), and the constant K2 of Lemma 2.4.

/// sign(x) |x|^p: for nu = k1/k2 (k1 even, k2 odd) the exponents 1 ± nu are odd/odd, so
/// `x^(1±nu)` is this odd function.
#[inline]
pub fn spow(x: f64, p: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.signum() * x.abs().powf(p)
    }
}

/// (sign(x)|x|^(1-nu), sign(x)|x|^(1+nu)) from one |x|^nu = exp(nu ln|x|): the two powers
/// every level of the law needs, at the cost of one ln and one exp.
#[inline]
pub fn spow_pair(x: f64, nu: f64) -> (f64, f64) {
    if x == 0.0 {
        return (0.0, 0.0);
    }
    let a = x.abs();
    let p = (nu * a.ln()).exp();
    let sa = x.signum() * a;
    (sa / p, sa * p)
}

/// Xi (4.8) (Lemma 2.7 with alpha = nu): continuous, with continuous derivative at |z| = nu.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Xi {
    pub nu: f64,
    pub m1: f64,
    pub m2: f64,
    ln_nu: f64,
}

impl Xi {
    /// m1 = (-1 - ln nu) / (1 - nu - nu ln nu), m2 = nu^(-2 nu) / (1 - nu - nu ln nu).
    pub fn new(nu: f64) -> Xi {
        let ln = nu.ln();
        let den = 1.0 - nu - nu * ln;
        Xi {
            nu,
            m1: (-1.0 - ln) / den,
            m2: nu.powf(-2.0 * nu) / den,
            ln_nu: ln,
        }
    }

    /// Xi(z) (4.8).
    #[inline]
    pub fn xi_fn(&self, z: f64) -> f64 {
        if z == 0.0 {
            return 0.0;
        }
        let p = (self.nu * z.abs().ln()).exp();
        self.xi_with(z, p)
    }

    /// Xi(z) given p = |z|^nu (z != 0): |z|^(1-nu) = |z|/p, |z|^(2-nu) = z^2/p.
    #[inline]
    fn xi_with(&self, z: f64, p: f64) -> f64 {
        let a = z.abs();
        if a >= self.nu {
            z / p
        } else {
            self.m1 * z * a / p + self.m2 * (a * self.ln_nu).exp() * z
        }
    }

    /// dXi/dz (Lemma 2.7).
    pub fn xi_prime(&self, z: f64) -> f64 {
        let a = z.abs();
        let nu = self.nu;
        if a >= nu {
            (1.0 - nu) * a.powf(-nu)
        } else {
            self.m1 * (2.0 - nu) * a.powf(1.0 - nu) + self.m2 * (a * nu.ln() + 1.0) * nu.powf(a)
        }
    }
}

/// Which law a follower runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LawKind {
    /// The proposed law (4.7), (4.23), (4.32) with adaptive laws (4.9), (4.25), (4.34).
    Proposed,
    /// The comparison law (5.2): no mu1 term, no Xi.
    Baseline,
}

/// Everything the law needs besides the signals: gains and design constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawParams {
    pub kind: LawKind,
    pub nu: f64,
    pub mu1: f64,
    pub mu2: f64,
    pub mu3: f64,
    pub k2: f64,
    pub omega: f64,
    pub varpi: f64,
    pub xi: Xi,
}

/// K2 of Lemma 2.4 (printed formula garbled): 2^(-(1-nu)) / (2 - nu), from Young's inequality
/// with upsilon = 1 - nu (DESIGN §6).
pub fn k2_default(nu: f64) -> f64 {
    2f64.powf(-(1.0 - nu)) / (2.0 - nu)
}

/// Gains (mu1, mu2, mu3) of the proposed law, proof of Theorem 4.1:
/// mu1 = 6/(nu T), mu2 = 3/(nu T 2^(1-nu/2)), mu3 = 3 n^(nu/2) / (2 nu T).
pub fn gains_proposed(t_pred: f64, nu: f64, n: usize) -> (f64, f64, f64) {
    let nt = nu * t_pred;
    (
        6.0 / nt,
        3.0 / (nt * 2f64.powf(1.0 - nu / 2.0)),
        3.0 * (n as f64).powf(nu / 2.0) / (2.0 * nt),
    )
}

/// Gains (mu2, mu3) of the comparison law, below (5.3) as printed:
/// mu2 = pi/(nu T), mu3 = pi 2^(nu/2) 4^(nu/2) / (nu T 2^(1+nu/2)).
pub fn gains_baseline(t_pred: f64, nu: f64) -> (f64, f64) {
    let nt = nu * t_pred;
    let pi = std::f64::consts::PI;
    (
        pi / nt,
        pi * 2f64.powf(nu / 2.0) * 4f64.powf(nu / 2.0) / (nt * 2f64.powf(1.0 + nu / 2.0)),
    )
}

impl LawParams {
    /// Gains from (T, nu, n) for the chosen law; `k2 = None` takes [`k2_default`].
    pub fn new(kind: LawKind, t_pred: f64, nu: f64, n: usize, omega: f64, varpi: f64, k2: Option<f64>) -> Self {
        let (mu1, mu2, mu3) = match kind {
            LawKind::Proposed => gains_proposed(t_pred, nu, n),
            LawKind::Baseline => {
                let (mu2, mu3) = gains_baseline(t_pred, nu);
                (0.0, mu2, mu3)
            }
        };
        LawParams {
            kind,
            nu,
            mu1,
            mu2,
            mu3,
            k2: k2.unwrap_or_else(|| k2_default(nu)),
            omega,
            varpi,
            xi: Xi::new(nu),
        }
    }

    /// The stabilising part of every virtual control:
    /// proposed C(z) = (mu1/2) z + mu2 Xi(z) + mu3 z^(1+nu); baseline mu2 z^(1-nu) + mu3 z^(1+nu).
    #[inline]
    pub fn c_fn(&self, z: f64) -> f64 {
        if z == 0.0 {
            return 0.0;
        }
        let p = (self.nu * z.abs().ln()).exp();
        match self.kind {
            LawKind::Proposed => 0.5 * self.mu1 * z + self.mu2 * self.xi.xi_with(z, p) + self.mu3 * z * p,
            LawKind::Baseline => self.mu2 * z / p + self.mu3 * z * p,
        }
    }

    /// R = chi_hat psi tanh(z psi / omega) and the adaptive law's rate (4.9)/(4.25)/(4.34):
    /// chi_hat' = z psi tanh(z psi/omega) - mu1 chi_hat - (mu2/K2) chi_hat^(1-nu) - mu3 chi_hat^(1+nu).
    /// Returns (R, chi_hat').
    #[inline]
    pub fn robust_and_adaptive(&self, z: f64, psi: f64, chi_hat: f64) -> (f64, f64) {
        let th = (z * psi / self.omega).tanh();
        let r = chi_hat * psi * th;
        let (lo, hi) = spow_pair(chi_hat, self.nu);
        let rate = z * psi * th - self.mu1 * chi_hat - (self.mu2 / self.k2) * lo - self.mu3 * hi;
        (r, rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NU: f64 = 16.0 / 121.0;

    #[test]
    fn signed_powers_of_negative_numbers() {
        assert_eq!(spow(-8.0, 1.0 / 3.0), -2.0);
        assert_eq!(spow(0.0, 0.5), 0.0);
        assert!((spow(-2.0, 1.0 + NU) + 2f64.powf(1.0 + NU)).abs() < 1e-15);
        assert!((spow(-0.25, 1.0 - NU) + 0.25f64.powf(1.0 - NU)).abs() < 1e-15);
        assert!(spow(-1e-300, 1.0 - NU).is_finite());
        assert_eq!(spow(3.0, 1.0), 3.0);
    }

    #[test]
    fn shared_powers_equal_powf() {
        for x in [-37.5, -1.0, -0.2, -1e-9, 1e-300, 0.05, 0.132, 0.9, 4.0, 1e8] {
            let (lo, hi) = spow_pair(x, NU);
            // exp(nu ln|x|) carries the rounding of nu ln|x|: relative error ~ eps (1 + |ln x|)
            let tol = 2.3e-16 * (1.0 + x.abs().ln().abs());
            assert!((lo - spow(x, 1.0 - NU)).abs() <= tol * lo.abs(), "{x}");
            assert!((hi - spow(x, 1.0 + NU)).abs() <= tol * hi.abs(), "{x}");
        }
        assert_eq!(spow_pair(0.0, NU), (0.0, 0.0));
        let xi = Xi::new(NU);
        for z in [-2.0f64, -0.1, -0.01, 0.001, 0.13, 0.2, 3.0] {
            let reference = if z.abs() >= NU {
                spow(z, 1.0 - NU)
            } else {
                xi.m1 * spow(z, 2.0 - NU) + xi.m2 * NU.powf(z.abs()) * z
            };
            assert!((xi.xi_fn(z) - reference).abs() <= 1e-15 * reference.abs(), "Xi({z})");
        }
    }

    #[test]
    fn m1_m2_values() {
        let xi = Xi::new(NU);
        let ln = NU.ln();
        let den = 1.0 - NU - NU * ln;
        assert!((xi.m1 - (-1.0 - ln) / den).abs() < 1e-15);
        // Reference values for nu = 16/121, evaluated independently in Python.
        assert!((xi.m1 - 0.901_261_649_698_371).abs() < 1e-13, "m1 = {}", xi.m1);
        assert!((xi.m2 - 1.504_055_643_166_54).abs() < 1e-13, "m2 = {}", xi.m2);
    }

    #[test]
    fn xi_and_its_derivative_are_continuous_at_plus_minus_nu() {
        for nu in [16.0 / 121.0, 12.0 / 121.0, 8.0 / 121.0, 2.0 / 9.0] {
            let xi = Xi::new(nu);
            for s in [1.0, -1.0] {
                let at = s * nu;
                let inside = s * nu * (1.0 - 1e-12);
                let lim = xi.xi_fn(at);
                assert!((xi.xi_fn(inside) - lim).abs() < 1e-10, "Xi jumps at {at}");
                assert!((lim - spow(at, 1.0 - nu)).abs() < 1e-15);
                let d_out = xi.xi_prime(at);
                let d_in = xi.xi_prime(inside);
                assert!((d_out - d_in).abs() < 1e-9, "Xi' jumps at {at}: {d_in} vs {d_out}");
                // and the analytic derivative is the derivative
                let h = 1e-7;
                let fd = (xi.xi_fn(0.5 * at + h) - xi.xi_fn(0.5 * at - h)) / (2.0 * h);
                assert!((fd - xi.xi_prime(0.5 * at)).abs() < 1e-6);
            }
            assert_eq!(xi.xi_fn(0.0), 0.0);
            assert!((xi.xi_fn(-0.3 * nu) + xi.xi_fn(0.3 * nu)).abs() < 1e-16, "Xi is odd");
        }
    }

    #[test]
    fn gains_of_theorem_4_1() {
        let (mu1, mu2, mu3) = gains_proposed(2.0, NU, 2);
        assert!((mu1 - 6.0 / (NU * 2.0)).abs() < 1e-12);
        assert!((mu1 - 22.6875).abs() < 1e-12, "mu1 = 363/16");
        assert!((mu2 - 3.0 / (NU * 2.0 * 2f64.powf(1.0 - NU / 2.0))).abs() < 1e-12);
        assert!((mu2 - 5.937_853_257_966_30).abs() < 1e-12, "mu2 = {mu2}");
        assert!((mu3 - 3.0 * 2f64.powf(NU / 2.0) / (2.0 * NU * 2.0)).abs() < 1e-12);
        // printed form 3 2^(nu/2) n^(nu/2) / (nu T 2^(1+nu/2)) is the same number
        let printed = 3.0 * 2f64.powf(NU / 2.0) * 2f64.powf(NU / 2.0) / (NU * 2.0 * 2f64.powf(1.0 + NU / 2.0));
        assert!((mu3 - printed).abs() < 1e-12);
        let (b2, b3) = gains_baseline(2.0, NU);
        assert!((b2 - std::f64::consts::PI / (NU * 2.0)).abs() < 1e-12);
        assert!((b3 - std::f64::consts::PI * 2f64.powf(NU) / (2.0 * NU * 2.0)).abs() < 1e-12);
        assert!((k2_default(NU) - 2f64.powf(NU - 1.0) / (2.0 - NU)).abs() < 1e-15);
    }

    #[test]
    fn c_fn_is_odd_and_baseline_has_no_mu1() {
        let p = LawParams::new(LawKind::Proposed, 2.0, NU, 2, 0.01, 100.0, None);
        let b = LawParams::new(LawKind::Baseline, 2.0, NU, 2, 0.01, 100.0, None);
        assert_eq!(b.mu1, 0.0);
        for z in [0.01, 0.1, 0.5, 3.0] {
            assert_eq!(p.c_fn(-z), -p.c_fn(z));
            assert_eq!(b.c_fn(-z), -b.c_fn(z));
        }
        let (r, rate) = p.robust_and_adaptive(0.0, 1.5, 0.0);
        assert_eq!((r, rate), (0.0, 0.0));
    }
}
