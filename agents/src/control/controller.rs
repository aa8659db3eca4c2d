//! One follower's controller: everything follower j computes locally from what it can know
//! (its own state, its in-neighbours' states, the leader's state if b_j > 0).
//!
//! Per step (DESIGN §6): z_{j,1} (3.3), z_{j,i} = x_{j,i} - zeta_{j,i-1} (3.4), the virtual
//! controls alpha_{j,1} (4.7), alpha_{j,i} (4.23), the input u_j (4.32), the command filters
//! zeta' = -varpi (zeta - alpha) (3.5) and the adaptive laws (4.9), (4.25), (4.34).

use crate::bounds::MAX_ORDER;
use crate::control::fuzzy::FuzzyBasis;
use crate::control::law::LawParams;

/// What follower j receives for one step. Neighbour states are flattened: neighbour m (in the
/// order of [`FollowerController::neighbours`]) occupies `neighbours[m*n .. (m+1)*n]`.
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    /// Own state x_{j,1..n}.
    pub x: &'a [f64],
    /// In-neighbours' states, n values each.
    pub neighbours: &'a [f64],
    /// Which in-links take part this step (false = removed from z_{j,1} and d_j: the
    /// `disconnect` policy). Same length as the neighbour list.
    pub active: &'a [bool],
    /// Leader state x_0 = (y_0, y_0', ...), at least 2 values; ignored when b_j = 0.
    pub leader: &'a [f64],
    /// Whether the leader link takes part this step.
    pub leader_active: bool,
}

/// Internal signals of one step; `zeta` and `chi_hat` are the values used in the step (before
/// its update).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signals {
    pub z: Vec<f64>,
    pub alpha: Vec<f64>,
    pub zeta: Vec<f64>,
    pub zeta_dot: Vec<f64>,
    pub chi_hat: Vec<f64>,
    pub chi_hat_dot: Vec<f64>,
    pub psi: Vec<f64>,
    pub u: f64,
    /// d_j + b_j over the links active this step.
    pub degree: f64,
}

impl Signals {
    pub fn new(n: usize) -> Self {
        Signals {
            z: vec![0.0; n],
            alpha: vec![0.0; n - 1],
            zeta: vec![0.0; n - 1],
            zeta_dot: vec![0.0; n - 1],
            chi_hat: vec![0.0; n],
            chi_hat_dot: vec![0.0; n],
            psi: vec![0.0; n],
            u: 0.0,
            degree: 0.0,
        }
    }
}

/// The configuration a follower needs: law, basis, its in-links and its order.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    pub law: LawParams,
    pub fuzzy: FuzzyBasis,
    pub n: usize,
    /// In-neighbours (k 0-based, a_jk > 0).
    pub neighbours: Vec<(usize, f64)>,
    /// Leader weight b_j.
    pub b: f64,
    /// chi_hat(0) for every level (the paper: 0).
    pub chi_hat0: f64,
}

impl ControllerConfig {
    /// Follower j on graph `g` (a switch): its in-neighbours, their weights and b_j.
    pub fn rewire(&mut self, g: &crate::control::graph::Graph, j: usize) {
        self.neighbours = g.in_neighbours(j);
        self.b = g.b[j];
    }

    /// Evaluates the law at one instant (pure). `zeta` holds zeta_{j,1..n-1}; with `init` it
    /// is set to alpha level by level first (zeta(0) = alpha(0), (3.5)). Results go to `s`.
    pub fn evaluate(&self, zeta: &mut [f64], chi_hat: &[f64], inp: &Inputs, init: bool, s: &mut Signals) {
        let n = self.n;
        let law = &self.law;
        let x = inp.x;
        let yj = x[0];
        // (3.3) and Lambda_{j,1}; sums in neighbour order, then the leader.
        let (mut z1, mut lambda, mut degree) = (0.0, 0.0, 0.0);
        for (m, &(_, a)) in self.neighbours.iter().enumerate() {
            if inp.active[m] {
                let xk = &inp.neighbours[m * n..m * n + n];
                z1 += a * (xk[0] - yj);
                lambda += a * xk[1];
                degree += a;
            }
        }
        if self.b > 0.0 && inp.leader_active {
            z1 += self.b * (inp.leader[0] - yj);
            lambda += self.b * inp.leader[1];
            degree += self.b;
        }
        s.degree = degree;
        self.fuzzy.psi_levels(x, &mut s.psi);
        s.chi_hat.copy_from_slice(&chi_hat[..n]);

        // Step 1, (4.7): alpha_{j,1} = [C(z1) + R1 + z1/2 + Lambda1] / (d_j + b_j).
        let (r, rate) = law.robust_and_adaptive(z1, s.psi[0], chi_hat[0]);
        s.z[0] = z1;
        s.chi_hat_dot[0] = rate;
        // With every link removed the follower knows nothing: z1 = 0 and alpha_{j,1} = 0.
        s.alpha[0] = if degree > 0.0 {
            (law.c_fn(z1) + r + 0.5 * z1 + lambda) / degree
        } else {
            0.0
        };
        if init {
            zeta[0] = s.alpha[0];
        }
        // Steps 2..n, (4.23) and (4.32), iota_2 = -(d_j + b_j), iota_i = 1 for i >= 3.
        for l in 1..n {
            let zeta_dot = -law.varpi * (zeta[l - 1] - s.alpha[l - 1]);
            s.zeta_dot[l - 1] = zeta_dot;
            s.zeta[l - 1] = zeta[l - 1];
            let zl = x[l] - zeta[l - 1];
            s.z[l] = zl;
            let iota = if l == 1 { -degree } else { 1.0 };
            let (r, rate) = law.robust_and_adaptive(zl, s.psi[l], chi_hat[l]);
            s.chi_hat_dot[l] = rate;
            let common = law.c_fn(zl) + r + iota * s.z[l - 1] - zeta_dot;
            if l < n - 1 {
                s.alpha[l] = -(common + 0.5 * zl);
                if init {
                    zeta[l] = s.alpha[l];
                }
            } else {
                s.u = -common;
            }
        }
    }
}

/// Follower j's controller with its filter and adaptive states.
#[derive(Clone, Debug)]
pub struct FollowerController {
    pub config: ControllerConfig,
    zeta: [f64; MAX_ORDER],
    chi_hat: [f64; MAX_ORDER],
    initialised: bool,
    signals: Signals,
}

/// What a step leaves behind for the next one (command filters and adaptive estimates): all a
/// restarted follower needs to go on with the same computation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerMemory {
    pub zeta: Vec<f64>,
    pub chi_hat: Vec<f64>,
    pub initialised: bool,
}

impl FollowerController {
    /// The filter and estimate states (after [`FollowerController::advance`]).
    pub fn memory(&self) -> ControllerMemory {
        let n = self.config.n;
        ControllerMemory {
            zeta: self.zeta[..n - 1].to_vec(),
            chi_hat: self.chi_hat[..n].to_vec(),
            initialised: self.initialised,
        }
    }

    /// Restores [`FollowerController::memory`]; errors name the field that does not fit.
    pub fn restore(&mut self, m: &ControllerMemory) -> Result<(), String> {
        let n = self.config.n;
        if m.zeta.len() != n - 1 || m.zeta.iter().any(|v| !v.is_finite()) {
            return Err(format!("zeta: expected {} finite values, got {:?}", n - 1, m.zeta));
        }
        if m.chi_hat.len() != n || m.chi_hat.iter().any(|v| !v.is_finite()) {
            return Err(format!("chi_hat: expected {n} finite values, got {:?}", m.chi_hat));
        }
        self.zeta = [0.0; MAX_ORDER];
        self.chi_hat = [0.0; MAX_ORDER];
        self.zeta[..n - 1].copy_from_slice(&m.zeta);
        self.chi_hat[..n].copy_from_slice(&m.chi_hat);
        self.initialised = m.initialised;
        Ok(())
    }

    pub fn new(config: ControllerConfig) -> Self {
        let n = config.n;
        let mut c = FollowerController {
            config,
            zeta: [0.0; MAX_ORDER],
            chi_hat: [0.0; MAX_ORDER],
            initialised: false,
            signals: Signals::new(n),
        };
        c.reset();
        c
    }

    /// Back to the initial filter and estimate states (zeta re-initialised at the next step).
    pub fn reset(&mut self) {
        self.zeta = [0.0; MAX_ORDER];
        self.chi_hat = [0.0; MAX_ORDER];
        self.chi_hat[..self.config.n].fill(self.config.chi_hat0);
        self.initialised = false;
    }

    /// In-neighbours (k, a_jk) in the order `Inputs::neighbours` must follow.
    pub fn neighbours(&self) -> &[(usize, f64)] {
        &self.config.neighbours
    }

    /// Computes u_j and the signals from this step's inputs (no state change besides the
    /// first step's zeta(0) = alpha(0)).
    pub fn step(&mut self, inp: &Inputs) -> &Signals {
        let n = self.config.n;
        self.config.evaluate(
            &mut self.zeta[..n - 1],
            &self.chi_hat[..n],
            inp,
            !self.initialised,
            &mut self.signals,
        );
        self.initialised = true;
        &self.signals
    }

    /// Advances zeta and chi_hat by one forward-Euler step of length dt with the rates of the
    /// last `step`.
    pub fn advance(&mut self, dt: f64) {
        let n = self.config.n;
        for l in 0..n - 1 {
            self.zeta[l] += dt * self.signals.zeta_dot[l];
        }
        for l in 0..n {
            self.chi_hat[l] += dt * self.signals.chi_hat_dot[l];
        }
    }

    pub fn signals(&self) -> &Signals {
        &self.signals
    }

    pub fn zeta(&self) -> &[f64] {
        &self.zeta[..self.config.n - 1]
    }

    pub fn chi_hat(&self) -> &[f64] {
        &self.chi_hat[..self.config.n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::law::{LawKind, Xi};

    fn law(kind: LawKind) -> LawParams {
        LawParams::new(kind, 2.0, 16.0 / 121.0, 2, 0.01, 100.0, None)
    }

    fn follower1() -> FollowerController {
        FollowerController::new(ControllerConfig {
            law: law(LawKind::Proposed),
            fuzzy: FuzzyBasis::paper(),
            n: 2,
            neighbours: vec![(1, 1.0)],
            b: 0.0,
            chi_hat0: 0.0,
        })
    }

    #[test]
    fn first_step_by_hand() {
        // follower 1 of the paper at t = 0: hears follower 2 only.
        let mut c = follower1();
        let x = [-1.2, 1.0];
        let xk = [0.6, -0.9];
        let leader = [-1.0, 0.5];
        let s = c
            .step(&Inputs {
                x: &x,
                neighbours: &xk,
                active: &[true],
                leader: &leader,
                leader_active: true,
            })
            .clone();
        let z1: f64 = 0.6 - (-1.2);
        assert_eq!(s.z[0], z1);
        let p = law(LawKind::Proposed);
        let xi = Xi::new(p.nu);
        // chi_hat = 0: no robust term; d_j + b_j = 1; Lambda = x_{2,2}
        let c_z1 = p.mu1 / 2.0 * z1 + p.mu2 * xi.xi_fn(z1) + p.mu3 * z1.powf(1.0 + p.nu);
        let alpha1 = c_z1 + z1 / 2.0 + (-0.9);
        assert!((s.alpha[0] - alpha1).abs() < 1e-12);
        // zeta(0) = alpha(0), so zeta' = 0 and z2 = x2 - alpha1
        assert_eq!(s.zeta[0], s.alpha[0]);
        assert_eq!(s.zeta_dot[0], 0.0);
        let z2 = 1.0 - alpha1;
        assert!((s.z[1] - z2).abs() < 1e-12);
        let c_z2 = p.mu1 / 2.0 * z2 + p.mu2 * xi.xi_fn(z2) + p.mu3 * crate::control::law::spow(z2, 1.0 + p.nu);
        // u = -[C(z2) + R2 - (d+b) z1 - zeta'] with R2 = 0
        assert!((s.u - -(c_z2 - z1)).abs() < 1e-9, "{} vs {}", s.u, -(c_z2 - z1));
        // chi_hat' = z psi tanh(z psi / omega) at chi_hat = 0
        let psi1 = s.psi[0];
        assert!((s.chi_hat_dot[0] - z1 * psi1 * (z1 * psi1 / 0.01).tanh()).abs() < 1e-12);
        assert!(s.chi_hat_dot.iter().all(|r| *r > 0.0));
    }

    #[test]
    fn advance_is_forward_euler_and_reset_restores() {
        let mut c = follower1();
        let inp = Inputs {
            x: &[-1.2, 1.0],
            neighbours: &[0.6, -0.9],
            active: &[true],
            leader: &[0.0, 0.0],
            leader_active: true,
        };
        let s = c.step(&inp).clone();
        c.advance(1e-3);
        assert_eq!(c.zeta()[0], s.zeta[0] + 1e-3 * s.zeta_dot[0]);
        assert_eq!(c.chi_hat()[1], 1e-3 * s.chi_hat_dot[1]);
        // second step: zeta no longer re-initialised
        let s2 = c.step(&inp).clone();
        assert_eq!(s2.zeta[0], c.zeta()[0]);
        c.reset();
        assert_eq!(c.chi_hat(), &[0.0, 0.0]);
        let s3 = c.step(&inp).clone();
        assert_eq!(s3, s);
    }

    #[test]
    fn disconnected_links_leave_the_sum() {
        let mut c = follower1();
        let s = c
            .step(&Inputs {
                x: &[-1.2, 1.0],
                neighbours: &[0.6, -0.9],
                active: &[false],
                leader: &[0.0, 0.0],
                leader_active: true,
            })
            .clone();
        assert_eq!((s.z[0], s.degree, s.alpha[0]), (0.0, 0.0, 0.0));
        assert!(s.u.is_finite());
    }

    #[test]
    fn third_order_uses_iota_one_and_filters_both_levels() {
        let mut c = FollowerController::new(ControllerConfig {
            law: LawParams::new(LawKind::Proposed, 2.0, 16.0 / 121.0, 3, 0.01, 100.0, None),
            fuzzy: FuzzyBasis::paper(),
            n: 3,
            neighbours: vec![],
            b: 2.0,
            chi_hat0: 0.0,
        });
        let s = c
            .step(&Inputs {
                x: &[0.1, 0.2, 0.3],
                neighbours: &[],
                active: &[],
                leader: &[0.4, 0.1, 0.0],
                leader_active: true,
            })
            .clone();
        assert_eq!(s.degree, 2.0);
        assert_eq!(s.zeta, s.alpha);
        let p = c.config.law;
        let z3 = 0.3 - s.alpha[1];
        assert!((s.z[2] - z3).abs() < 1e-15);
        let expect_u = -(p.c_fn(z3) + 1.0 * s.z[1]);
        assert!((s.u - expect_u).abs() < 1e-9 * expect_u.abs().max(1.0));
    }
}
