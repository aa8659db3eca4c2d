//! The leader of the consensus tracking problem: its output y_0(t) and the derivatives
//! x_0 = (y_0, y_0', ..., y_0^(n-1)) the followers need (paper (3.2); Section 5 uses
//! y_0 = -cos(1.5 t) + sin(0.5 t)).
//!
//! The trajectory is a sum of sinusoids plus an offset, so every derivative is exact; or an
//! expression of t (`y0 = "..."`), whose derivatives are derived symbolically and checked
//! against finite differences when the scenario loads.

pub mod node;
pub mod protocol;

use mas_expr::Expr;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Derivatives of an expression leader derived at load: y_0, y_0', ... up to this many in all
/// (the highest order a follower may have).
pub const MAX_DERIVS: usize = 8;

/// y_0(t) written as an expression of t, with its derivatives.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct LeaderExpr {
    text: String,
    /// y_0, y_0', ...: as many as could be derived (up to [`MAX_DERIVS`]).
    derivs: Vec<Expr>,
    /// Why there are no more.
    stop: Option<String>,
}

impl PartialEq for LeaderExpr {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text
    }
}

impl TryFrom<String> for LeaderExpr {
    type Error = String;
    fn try_from(text: String) -> Result<Self, String> {
        let names = ["t"];
        let y = Expr::parse(&text, &names).map_err(|e| e.to_string())?;
        let mut derivs = vec![y];
        let mut stop = None;
        while derivs.len() < MAX_DERIVS {
            match derivs.last().unwrap().derivative(0, &names) {
                Ok(d) => derivs.push(d),
                Err(e) => {
                    stop = Some(e.message);
                    break;
                }
            }
        }
        Ok(LeaderExpr { text, derivs, stop })
    }
}

impl From<LeaderExpr> for String {
    fn from(e: LeaderExpr) -> String {
        e.text
    }
}

impl LeaderExpr {
    /// Checks y_0 .. y_0^(m-1) exist, are finite at t = 0 and agree with finite differences.
    fn check(&self, m: usize) -> Result<(), String> {
        if self.derivs.len() < m {
            return Err(format!(
                "order n = {m} needs y0 and {} derivative(s); derivative {} of \"{}\": {}",
                m - 1,
                self.derivs.len(),
                self.text,
                self.stop.as_deref().unwrap_or("unavailable")
            ));
        }
        for (k, d) in self.derivs.iter().take(m).enumerate() {
            let v = d.eval(&[0.0]);
            if !v.is_finite() {
                return Err(format!("derivative {k} of \"{}\" is {v} at t = 0", self.text));
            }
        }
        let h = 1e-5;
        for k in 1..m {
            for t in [0.1, 0.7, 1.3, 4.1] {
                let (lo, hi) = (self.derivs[k - 1].eval(&[t - h]), self.derivs[k - 1].eval(&[t + h]));
                let fd = (hi - lo) / (2.0 * h);
                let d = self.derivs[k].eval(&[t]);
                if d.is_finite() && fd.is_finite() && (fd - d).abs() > 1e-5 * d.abs().max(1.0) {
                    return Err(format!(
                        "derivative {k} of \"{}\" at t = {t} is {d}, but finite differences give {fd}",
                        self.text
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Which elementary function a term uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Wave {
    Sin,
    Cos,
}

/// One term `amplitude * wave(omega t + phase)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    pub kind: Wave,
    pub amplitude: f64,
    /// Angular frequency [rad/s].
    pub omega: f64,
    /// Phase [rad].
    #[serde(default)]
    pub phase: f64,
}

/// y_0(t) = offset + sum of terms, or the expression `y0`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    #[serde(default)]
    pub offset: f64,
    #[serde(default)]
    pub terms: Vec<Term>,
    /// y_0(t) as an expression of t (then no offset and no terms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y0: Option<LeaderExpr>,
}

/// A leader setting that breaks a rule; `field` is the dotted path inside the leader table.
#[derive(Clone, Debug, PartialEq)]
pub struct LeaderError {
    pub field: String,
    pub message: String,
}

impl fmt::Display for LeaderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl std::error::Error for LeaderError {}

impl Default for Trajectory {
    /// The paper's leader, Section 5: y_0 = -cos(1.5 t) + sin(0.5 t).
    fn default() -> Self {
        Trajectory {
            offset: 0.0,
            terms: vec![
                Term {
                    kind: Wave::Cos,
                    amplitude: -1.0,
                    omega: 1.5,
                    phase: 0.0,
                },
                Term {
                    kind: Wave::Sin,
                    amplitude: 1.0,
                    omega: 0.5,
                    phase: 0.0,
                },
            ],
            y0: None,
        }
    }
}

impl Trajectory {
    /// [`Self::validate`], and that x_0 of order `n` (y_0 .. y_0^(n-1)) can be computed.
    pub fn validate_order(&self, n: usize) -> Result<(), LeaderError> {
        self.validate()?;
        match &self.y0 {
            Some(e) => e.check(n).map_err(|message| LeaderError {
                field: "y0".into(),
                message,
            }),
            None => Ok(()),
        }
    }

    /// Checks every number is finite and every frequency non-negative.
    pub fn validate(&self) -> Result<(), LeaderError> {
        if self.y0.is_some() && (self.offset != 0.0 || !self.terms.is_empty()) {
            return Err(LeaderError {
                field: "y0".into(),
                message: "with y0, leave out offset and terms (y0 is the whole trajectory)".into(),
            });
        }
        if !self.offset.is_finite() {
            return Err(LeaderError {
                field: "offset".into(),
                message: format!("must be a finite number, got {}", self.offset),
            });
        }
        for (i, term) in self.terms.iter().enumerate() {
            for (name, v) in [
                ("amplitude", term.amplitude),
                ("omega", term.omega),
                ("phase", term.phase),
            ] {
                if !v.is_finite() {
                    return Err(LeaderError {
                        field: format!("terms[{i}].{name}"),
                        message: format!("must be a finite number, got {v}"),
                    });
                }
            }
            if term.omega < 0.0 {
                return Err(LeaderError {
                    field: format!("terms[{i}].omega"),
                    message: format!("must be >= 0 (angular frequency), got {}", term.omega),
                });
            }
        }
        Ok(())
    }

    /// y_0(t).
    pub fn output(&self, t: f64) -> f64 {
        let mut x = [0.0];
        self.state(t, &mut x);
        x[0]
    }

    /// Writes x_0(t) = (y_0, y_0', ..., y_0^(m-1)) into `out` (m = out.len()).
    pub fn state(&self, t: f64, out: &mut [f64]) {
        if let Some(e) = &self.y0 {
            for (slot, d) in out.iter_mut().zip(&e.derivs) {
                *slot = d.eval(&[t]);
            }
            // beyond what could be derived (validate_order rules it out)
            out.iter_mut().skip(e.derivs.len()).for_each(|v| *v = f64::NAN);
            return;
        }
        out.fill(0.0);
        if let Some(first) = out.first_mut() {
            *first = self.offset;
        }
        for term in &self.terms {
            let (s, c) = (term.omega * t + term.phase).sin_cos();
            // d-th derivative cycles through the four signed phases.
            let cycle = match term.kind {
                Wave::Sin => [s, c, -s, -c],
                Wave::Cos => [c, -s, -c, s],
            };
            let mut scale = term.amplitude;
            for (d, slot) in out.iter_mut().enumerate() {
                *slot += scale * cycle[d % 4];
                scale *= term.omega;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_leader_and_derivatives() {
        let leader = Trajectory::default();
        for &t in &[0.0, 0.3, 1.7, 9.25] {
            let mut x = [0.0; 4];
            leader.state(t, &mut x);
            let y = -(1.5 * t).cos() + (0.5 * t).sin();
            let dy = 1.5 * (1.5 * t).sin() + 0.5 * (0.5 * t).cos();
            let ddy = 2.25 * (1.5 * t).cos() - 0.25 * (0.5 * t).sin();
            let dddy = -3.375 * (1.5 * t).sin() - 0.125 * (0.5 * t).cos();
            assert!((x[0] - y).abs() < 1e-15, "y0 at {t}");
            assert!((x[1] - dy).abs() < 1e-14, "y0' at {t}");
            assert!((x[2] - ddy).abs() < 1e-14, "y0'' at {t}");
            assert!((x[3] - dddy).abs() < 1e-14, "y0''' at {t}");
        }
        assert_eq!(leader.output(0.0), -1.0);
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let leader = Trajectory {
            offset: 0.5,
            terms: vec![Term {
                kind: Wave::Sin,
                amplitude: 2.0,
                omega: 3.0,
                phase: 0.4,
            }],
            y0: None,
        };
        let h = 1e-6;
        let (mut a, mut b, mut x) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        leader.state(1.0 - h, &mut a);
        leader.state(1.0 + h, &mut b);
        leader.state(1.0, &mut x);
        for d in 0..2 {
            let fd = (b[d] - a[d]) / (2.0 * h);
            assert!((fd - x[d + 1]).abs() < 1e-6, "derivative {d}: {fd} vs {}", x[d + 1]);
        }
    }

    #[test]
    fn an_expression_leader_equals_the_sinusoids() {
        let e: Trajectory = toml::from_str("y0 = \"-cos(1.5*t) + sin(0.5*t)\"").unwrap();
        e.validate_order(4).unwrap();
        let s = Trajectory::default();
        for t in [0.0, 0.3, 1.7, 9.25] {
            let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
            e.state(t, &mut a);
            s.state(t, &mut b);
            for d in 0..4 {
                assert!(
                    (a[d] - b[d]).abs() < 1e-14,
                    "derivative {d} at {t}: {} vs {}",
                    a[d],
                    b[d]
                );
            }
        }
    }

    #[test]
    fn expression_errors_name_y0() {
        let err = |text: &str| toml::from_str::<Trajectory>(text).unwrap_err().to_string();
        assert!(
            err("y0 = \"sin(x)\"").contains("unknown variable 'x' (this field may use: t) at position 4 in \"sin(x)\""),
            "{}",
            err("y0 = \"sin(x)\"")
        );
        let both: Trajectory = toml::from_str("y0 = \"t\"\noffset = 1.0").unwrap();
        assert_eq!(
            both.validate().unwrap_err().to_string(),
            "y0: with y0, leave out offset and terms (y0 is the whole trajectory)"
        );
        let nan: Trajectory = toml::from_str("y0 = \"ln(t)\"").unwrap();
        assert_eq!(
            nan.validate_order(2).unwrap_err().to_string(),
            "y0: derivative 0 of \"ln(t)\" is -inf at t = 0"
        );
        let kink: Trajectory = toml::from_str("y0 = \"abs(t - 1)\"").unwrap();
        let e = kink.validate_order(3).unwrap_err().to_string();
        assert!(e.starts_with("y0: "), "{e}");
    }

    #[test]
    fn validation_names_the_field() {
        let mut leader = Trajectory::default();
        leader.terms[1].omega = -1.0;
        assert_eq!(
            leader.validate().unwrap_err().to_string(),
            "terms[1].omega: must be >= 0 (angular frequency), got -1"
        );
        leader.terms[1].omega = 1.0;
        leader.offset = f64::NAN;
        assert_eq!(leader.validate().unwrap_err().field, "offset");
    }
}
