//! Follower dynamics in strict-feedback form (3.1):
//! x'_{j,i} = f_{j,i}(xbar_{j,i}) + x_{j,i+1} + tau_{j,i}(t),  x'_{j,n} = f_{j,n} + u_j + tau_{j,n}.
//! The disturbances of these models depend on t only, so they are evaluated once per time and
//! shared by all followers.
//!
//! Layer: imports only `bounds` and `error` (and `mas_expr`).

pub mod expr;

use crate::bounds::MAX_ORDER;
use serde::{Deserialize, Serialize};

/// A plant model, as chosen in a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase", deny_unknown_fields)]
pub enum PlantModel {
    /// The paper's example (5.1), n = 2:
    /// x1' = c_j cos x1 + x1^2/(1+x1^2) + d1 sin t + x2,
    /// x2' = x2 x1^2 + c_j cos(x1) x2^2 + d2 cos t + u,   c_j = 1 + 0.1 (j-1) by default.
    Paper51 {
        /// c_j per follower; empty = the paper's 1 + 0.1 (j - 1).
        #[serde(default)]
        c: Vec<f64>,
        /// Disturbance amplitudes (d1, d2); the paper's are 0.25, 0.25.
        #[serde(default = "paper_disturbance")]
        disturbance: Vec<f64>,
    },
    /// A third-order strict-feedback model (n = 3):
    /// x1' = 0.5 c_j sin x1 + x2 + d1 sin t,
    /// x2' = x1 x2 / (1 + x1^2) + x3 + d2 cos t,
    /// x3' = c_j cos(x1) x2 - x3 + d3 sin 2t + u.
    Strict3 {
        #[serde(default)]
        c: Vec<f64>,
        #[serde(default = "strict3_disturbance")]
        disturbance: Vec<f64>,
    },
    /// Integrator chain of any order n >= 2: x_i' = x_{i+1}, x_n' = u.
    Chain { order: usize },
    /// f_{j,i} and tau_i(t) as expressions ([`expr`]).
    Expr(expr::ExprPlant),
}

fn paper_disturbance() -> Vec<f64> {
    vec![0.25, 0.25]
}

fn strict3_disturbance() -> Vec<f64> {
    vec![0.1, 0.1, 0.1]
}

/// Disturbance vector tau(t) for every state (index i = 0..n-1).
pub type Tau = [f64; MAX_ORDER];

impl PlantModel {
    /// The paper's (5.1) with its parameters.
    pub fn paper() -> Self {
        PlantModel::Paper51 {
            c: Vec::new(),
            disturbance: paper_disturbance(),
        }
    }

    /// Order n of every follower.
    pub fn order(&self) -> usize {
        match self {
            PlantModel::Paper51 { .. } => 2,
            PlantModel::Strict3 { .. } => 3,
            PlantModel::Chain { order } => *order,
            PlantModel::Expr(p) => p.order(),
        }
    }

    /// The disturbance amplitudes (empty for models without disturbance).
    pub fn disturbance_amplitudes(&self) -> &[f64] {
        match self {
            PlantModel::Paper51 { disturbance, .. } | PlantModel::Strict3 { disturbance, .. } => disturbance,
            PlantModel::Chain { .. } | PlantModel::Expr(_) => &[],
        }
    }

    /// Replaces the disturbance amplitudes (callers check the length).
    pub fn set_disturbance_amplitudes(&mut self, d: &[f64]) {
        if let PlantModel::Paper51 { disturbance, .. } | PlantModel::Strict3 { disturbance, .. } = self {
            disturbance.clear();
            disturbance.extend_from_slice(d);
        }
    }

    /// Name as written in scenarios.
    pub fn name(&self) -> &'static str {
        match self {
            PlantModel::Paper51 { .. } => "paper51",
            PlantModel::Strict3 { .. } => "strict3",
            PlantModel::Chain { .. } => "chain",
            PlantModel::Expr(_) => "expr",
        }
    }

    /// Checks the parameters against the number of followers and parses expressions; errors
    /// name `plant.<field>`.
    pub fn prepare(&mut self, followers: usize) -> Result<(), crate::error::FieldError> {
        use crate::error::FieldError;
        let check_vec = |name: &str, v: &[f64], len: usize, allow_empty: bool| -> Result<(), FieldError> {
            if v.is_empty() && allow_empty {
                return Ok(());
            }
            if v.len() != len {
                return Err(FieldError::new(
                    format!("plant.{name}"),
                    format!("must have {len} entries, got {}", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(FieldError::new(
                    format!("plant.{name}[{i}]"),
                    format!("must be finite, got {}", v[i]),
                ));
            }
            Ok(())
        };
        match self {
            PlantModel::Paper51 { c, disturbance } => {
                check_vec("c", c, followers, true)?;
                check_vec("disturbance", disturbance, 2, false)
            }
            PlantModel::Strict3 { c, disturbance } => {
                check_vec("c", c, followers, true)?;
                check_vec("disturbance", disturbance, 3, false)
            }
            PlantModel::Chain { order } => {
                if !(2..=MAX_ORDER).contains(order) {
                    return Err(FieldError::new(
                        "plant.order",
                        format!("must be in 2..={MAX_ORDER}, got {order}"),
                    ));
                }
                Ok(())
            }
            PlantModel::Expr(p) => p.prepare(followers),
        }
    }

    /// Checks the model is finite at follower j's initial state (expressions can be NaN there).
    pub fn check_initial(&self, j: usize, x0: &[f64]) -> Result<(), crate::error::FieldError> {
        match self {
            PlantModel::Expr(p) => p.check_initial(j, x0),
            _ => Ok(()),
        }
    }

    fn c(c: &[f64], j: usize) -> f64 {
        if c.is_empty() {
            1.0 + 0.1 * j as f64
        } else {
            c[j]
        }
    }

    /// tau(t).
    #[inline]
    pub fn disturbance(&self, t: f64) -> Tau {
        let mut tau = [0.0; MAX_ORDER];
        match self {
            PlantModel::Paper51 { disturbance: d, .. } => {
                let (s, c) = t.sin_cos();
                tau[0] = d[0] * s;
                tau[1] = d[1] * c;
            }
            PlantModel::Strict3 { disturbance: d, .. } => {
                let (s, c) = t.sin_cos();
                tau[0] = d[0] * s;
                tau[1] = d[1] * c;
                tau[2] = d[2] * (2.0 * t).sin();
            }
            PlantModel::Chain { .. } => {}
            PlantModel::Expr(p) => return p.disturbance(t),
        }
        tau
    }

    /// x' of follower j (0-based) at time t given its state, input and tau(t).
    #[inline]
    pub fn deriv(&self, j: usize, t: f64, x: &[f64], u: f64, tau: &Tau, dx: &mut [f64]) {
        match self {
            PlantModel::Paper51 { c, .. } => {
                let cj = Self::c(c, j);
                let (x1, x2) = (x[0], x[1]);
                let cos1 = x1.cos();
                let sq = x1 * x1;
                dx[0] = cj * cos1 + sq / (1.0 + sq) + tau[0] + x2;
                dx[1] = x2 * sq + cj * cos1 * x2 * x2 + tau[1] + u;
            }
            PlantModel::Strict3 { c, .. } => {
                let cj = Self::c(c, j);
                let (x1, x2, x3) = (x[0], x[1], x[2]);
                let (s1, c1) = x1.sin_cos();
                dx[0] = 0.5 * cj * s1 + x2 + tau[0];
                dx[1] = x1 * x2 / (1.0 + x1 * x1) + x3 + tau[1];
                dx[2] = cj * c1 * x2 - x3 + tau[2] + u;
            }
            PlantModel::Chain { order } => {
                let n = *order;
                dx[..n - 1].copy_from_slice(&x[1..n]);
                dx[n - 1] = u;
            }
            PlantModel::Expr(p) => p.deriv(j, t, x, u, tau, dx),
        }
    }

    /// One classical RK4 step of all followers over [t, t + h] with each u_j held (zero-order
    /// hold); `x` holds the N states back to back (N*n values). tau is evaluated at the stage
    /// times t, t + h/2, t + h once and shared.
    pub fn rk4_step_all(&self, t: f64, h: f64, x: &mut [f64], u: &[f64]) {
        let n = self.order();
        let taus = [
            self.disturbance(t),
            self.disturbance(t + 0.5 * h),
            self.disturbance(t + h),
        ];
        for (j, xj) in x.chunks_exact_mut(n).enumerate() {
            self.rk4_with(&taus, j, t, h, xj, u[j]);
        }
    }

    #[inline]
    fn rk4_with(&self, taus: &[Tau; 3], j: usize, t: f64, h: f64, x: &mut [f64], u: f64) {
        let n = x.len();
        let mut k1 = [0.0; MAX_ORDER];
        let mut k2 = [0.0; MAX_ORDER];
        let mut k3 = [0.0; MAX_ORDER];
        let mut k4 = [0.0; MAX_ORDER];
        let mut y = [0.0; MAX_ORDER];
        self.deriv(j, t, x, u, &taus[0], &mut k1[..n]);
        for i in 0..n {
            y[i] = x[i] + 0.5 * h * k1[i];
        }
        self.deriv(j, t + 0.5 * h, &y[..n], u, &taus[1], &mut k2[..n]);
        for i in 0..n {
            y[i] = x[i] + 0.5 * h * k2[i];
        }
        self.deriv(j, t + 0.5 * h, &y[..n], u, &taus[1], &mut k3[..n]);
        for i in 0..n {
            y[i] = x[i] + h * k3[i];
        }
        self.deriv(j, t + h, &y[..n], u, &taus[2], &mut k4[..n]);
        for i in 0..n {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_model_matches_5_1() {
        let m = PlantModel::paper();
        let t = 0.7;
        let tau = m.disturbance(t);
        let mut dx = [0.0; 2];
        let x = [-1.2, 1.0];
        m.deriv(2, t, &x, 0.3, &tau, &mut dx);
        let c = 1.2;
        let e1 = c * (-1.2f64).cos() + 1.44 / 2.44 + 0.25 * t.sin() + 1.0;
        let e2 = 1.0 * 1.44 + c * (-1.2f64).cos() * 1.0 + 0.25 * t.cos() + 0.3;
        assert!((dx[0] - e1).abs() < 1e-15 && (dx[1] - e2).abs() < 1e-15);
    }

    /// Follower j's step alone, through [`PlantModel::rk4_step_all`] (the others at rest).
    fn rk4_step(m: &PlantModel, j: usize, t: f64, h: f64, x: &mut [f64], u: f64) {
        let n = x.len();
        let (mut all, mut us) = (vec![0.0; (j + 1) * n], vec![0.0; j + 1]);
        all[j * n..].copy_from_slice(x);
        us[j] = u;
        m.rk4_step_all(t, h, &mut all, &us);
        x.copy_from_slice(&all[j * n..]);
    }

    #[test]
    fn rk4_is_fourth_order_on_a_chain() {
        // x'' = u constant: exact after any step for polynomials of degree <= 4
        let m = PlantModel::Chain { order: 2 };
        let mut x = [1.0, 2.0];
        rk4_step(&m, 0, 0.0, 0.1, &mut x, 3.0);
        assert!((x[0] - (1.0 + 0.2 + 1.5 * 0.01)).abs() < 1e-15);
        assert!((x[1] - 2.3).abs() < 1e-15);
        // error of one step on the paper model shrinks ~h^5
        let p = PlantModel::paper();
        let exact = |h: f64| {
            let mut x = [0.6, -0.9];
            let k = 64;
            for s in 0..k {
                rk4_step(&p, 1, s as f64 * h / k as f64, h / k as f64, &mut x, 0.5);
            }
            x
        };
        let err = |h: f64| {
            let mut x = [0.6, -0.9];
            rk4_step(&p, 1, 0.0, h, &mut x, 0.5);
            let e = exact(h);
            (x[0] - e[0]).abs().max((x[1] - e[1]).abs())
        };
        let ratio = err(0.1) / err(0.05);
        assert!(
            ratio > 25.0 && ratio < 40.0,
            "one-step error ratio {ratio}, expected ~32"
        );
    }
}
