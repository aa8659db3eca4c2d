//! The leader of the consensus tracking problem: its output y_0(t) and the derivatives
//! x_0 = (y_0, y_0', ..., y_0^(n-1)) the followers need (paper (3.2); Section 5 uses
//! y_0 = -cos(1.5 t) + sin(0.5 t)).
//!
//! The trajectory is a sum of sinusoids plus an offset, so every derivative is exact.

pub mod node;

use serde::{Deserialize, Serialize};
use std::fmt;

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

/// y_0(t) = offset + sum of terms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    #[serde(default)]
    pub offset: f64,
    pub terms: Vec<Term>,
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
        }
    }
}

impl Trajectory {
    /// Checks every number is finite and every frequency non-negative.
    pub fn validate(&self) -> Result<(), LeaderError> {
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
