//! A plant written in the scenario (`model = "expr"`): the f_{j,i} terms of (3.1) and the
//! disturbances tau_i(t) as expressions over `x1..xn`, `t` and the names of `[plant.params]`.
//!
//! ```toml
//! [plant]
//! model = "expr"
//! f = ["c*cos(x1) + x1^2/(1+x1^2)", "x2*x1^2 + c*cos(x1)*x2*x2"]
//! tau = ["d1*sin(t)", "d2*cos(t)"]
//! [plant.params]
//! c = [1.0, 1.1, 1.2, 1.3]   # one value per follower
//! d1 = 0.25                  # one value for all
//! ```
//!
//! x'_i = f_i + tau_i + x_{i+1}, x'_n = f_n + tau_n + u: f_i may use x1..xi (strict-feedback
//! form), `t` and every parameter; tau_i only `t` and parameters with one value (tau is shared
//! by all followers, evaluated once per time). `[[plant.override]]` gives some followers other
//! f terms. Parsed once ([`ExprPlant::prepare`]); the step loop evaluates without allocating.
//!
//! Layer: imports only `bounds` and `error`.

use std::collections::BTreeMap;

use mas_expr::{Expr, ExprSet};
use serde::{Deserialize, Serialize};

use crate::bounds::MAX_ORDER;
use crate::error::FieldError;

/// A parameter: one value for every follower, or one per follower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Param {
    All(f64),
    PerFollower(Vec<f64>),
}

/// `[plant.params]`; a bad value is named (`params.c: ...`), not "no variant matched".
fn params_map<'de, D: serde::Deserializer<'de>>(d: D) -> Result<BTreeMap<String, Param>, D::Error> {
    let raw = BTreeMap::<String, toml::Value>::deserialize(d)?;
    raw.into_iter()
        .map(|(k, v)| {
            let number = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
            let p = match &v {
                toml::Value::Array(a) => a
                    .iter()
                    .map(number)
                    .collect::<Option<Vec<f64>>>()
                    .map(Param::PerFollower),
                other => number(other).map(Param::All),
            };
            p.map(|p| (k.clone(), p)).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "params.{k}: must be a number, or an array of numbers (one per follower), got {v}"
                ))
            })
        })
        .collect()
}

/// Other f terms for some followers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Override {
    /// 1-based follower numbers.
    pub followers: Vec<usize>,
    pub f: Vec<String>,
}

/// The plant as written (what scenarios hold).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExprSpec {
    /// f_1..f_n, for every follower an override does not name; n = its length.
    pub f: Vec<String>,
    /// tau_1..tau_n; empty = none.
    #[serde(default)]
    pub tau: Vec<String>,
    #[serde(default, deserialize_with = "params_map")]
    pub params: BTreeMap<String, Param>,
    #[serde(default, rename = "override", skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<Override>,
}

/// Parsed expressions; slots: x1..xn, t, then the parameters in name order.
#[derive(Clone, Debug)]
struct Compiled {
    /// f sets: 0 the shared one, k + 1 override k.
    f: Vec<Vec<Expr>>,
    /// The same, each evaluated as one set (common subexpressions once).
    sets: Vec<ExprSet>,
    /// Per follower (0-based), its f set.
    set_of: Vec<usize>,
    tau: Vec<Option<Expr>>,
    /// Parameter values, per follower.
    values: Vec<Vec<f64>>,
    /// The shared slots of tau (t, scalar parameters).
    shared: Vec<f64>,
}

/// A plant model from expressions ([`crate::plant::PlantModel::Expr`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(from = "ExprSpec", into = "ExprSpec")]
pub struct ExprPlant {
    pub spec: ExprSpec,
    compiled: Option<Compiled>,
}

impl PartialEq for ExprPlant {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl From<ExprSpec> for ExprPlant {
    fn from(spec: ExprSpec) -> Self {
        ExprPlant { spec, compiled: None }
    }
}

impl From<ExprPlant> for ExprSpec {
    fn from(p: ExprPlant) -> Self {
        p.spec
    }
}

fn valid_name(name: &str) -> bool {
    let mut c = name.chars();
    c.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_') && c.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl ExprPlant {
    /// Order n.
    pub fn order(&self) -> usize {
        self.spec.f.len()
    }

    /// The variable names, in slot order.
    fn names(&self) -> Vec<String> {
        let n = self.order();
        (1..=n)
            .map(|i| format!("x{i}"))
            .chain(["t".to_string()])
            .chain(self.spec.params.keys().cloned())
            .collect()
    }

    /// Checks everything against `followers` and parses the expressions; errors name the
    /// field (`plant.f[1]`, `plant.params.c`, ...), the expression and the position.
    pub fn prepare(&mut self, followers: usize) -> Result<(), FieldError> {
        let s = &self.spec;
        let n = s.f.len();
        if !(2..=MAX_ORDER).contains(&n) {
            return Err(FieldError::new(
                "plant.f",
                format!("must hold one term per state, n in 2..={MAX_ORDER}, got {n}"),
            ));
        }
        if !s.tau.is_empty() && s.tau.len() != n {
            return Err(FieldError::new(
                "plant.tau",
                format!(
                    "must be empty or have n = {n} entries (one per state), got {}",
                    s.tau.len()
                ),
            ));
        }
        if s.params.len() > mas_expr::MAX_VARS {
            return Err(FieldError::new(
                "plant.params",
                format!("at most {} parameters, got {}", mas_expr::MAX_VARS, s.params.len()),
            ));
        }
        for (name, p) in &s.params {
            let field = format!("plant.params.{name}");
            let reserved = name == "t" || (name.starts_with('x') && name[1..].parse::<usize>().is_ok());
            if !valid_name(name) || reserved {
                return Err(FieldError::new(
                    field,
                    "a parameter name is letters, digits and '_', starts with a letter, and is not t or x1, x2, ...",
                ));
            }
            let vals: &[f64] = match p {
                Param::All(v) => std::slice::from_ref(v),
                Param::PerFollower(v) => {
                    if v.len() != followers {
                        return Err(FieldError::new(
                            field,
                            format!(
                                "must be one number, or one per follower (N = {followers}), got {}",
                                v.len()
                            ),
                        ));
                    }
                    v
                }
            };
            if let Some(i) = vals.iter().position(|v| !v.is_finite()) {
                return Err(FieldError::new(field, format!("must be finite, got {}", vals[i])));
            }
        }
        let names = self.names();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let per_follower: Vec<usize> = s
            .params
            .values()
            .enumerate()
            .filter(|(_, p)| matches!(p, Param::PerFollower(_)))
            .map(|(k, _)| n + 1 + k)
            .collect();
        let parse_f = |field: &str, terms: &[String]| -> Result<Vec<Expr>, FieldError> {
            if terms.len() != n {
                return Err(FieldError::new(
                    field,
                    format!("must have n = {n} terms (as plant.f), got {}", terms.len()),
                ));
            }
            terms
                .iter()
                .enumerate()
                .map(|(i, text)| {
                    let fi = format!("{field}[{i}]");
                    let e = Expr::parse(text, &names).map_err(|e| FieldError::new(&fi, e.to_string()))?;
                    // (3.1): f_{j,i} depends on xbar_{j,i} = (x1..xi); f_n on all
                    if let Some(k) = (i + 1..n).find(|k| e.uses(*k)) {
                        return Err(FieldError::new(
                            fi,
                            format!(
                                "uses x{}, but f_{} may depend on x1..x{} only (strict-feedback form (3.1)) in \"{text}\"",
                                k + 1,
                                i + 1,
                                i + 1
                            ),
                        ));
                    }
                    Ok(e)
                })
                .collect()
        };
        let mut f = vec![parse_f("plant.f", &s.f)?];
        let mut set_of = vec![0; followers];
        for (k, o) in s.overrides.iter().enumerate() {
            f.push(parse_f(&format!("plant.override[{k}].f"), &o.f)?);
            if o.followers.is_empty() {
                return Err(FieldError::new(
                    format!("plant.override[{k}].followers"),
                    "must name at least one follower",
                ));
            }
            for &j in &o.followers {
                if !(1..=followers).contains(&j) {
                    return Err(FieldError::new(
                        format!("plant.override[{k}].followers"),
                        format!("names follower {j}; followers are 1..={followers}"),
                    ));
                }
                if set_of[j - 1] != 0 {
                    return Err(FieldError::new(
                        format!("plant.override[{k}].followers"),
                        format!("names follower {j}, which an earlier override already names"),
                    ));
                }
                set_of[j - 1] = k + 1;
            }
        }
        let tau = s
            .tau
            .iter()
            .enumerate()
            .map(|(i, text)| {
                let fi = format!("plant.tau[{i}]");
                let e = Expr::parse(text, &names).map_err(|e| FieldError::new(&fi, e.to_string()))?;
                if let Some(k) = (0..n).find(|k| e.uses(*k)) {
                    return Err(FieldError::new(
                        fi,
                        format!("uses x{}, but a disturbance depends on t only (3.1) in \"{text}\"", k + 1),
                    ));
                }
                if let Some(k) = per_follower.iter().find(|k| e.uses(**k)) {
                    return Err(FieldError::new(
                        fi,
                        format!(
                            "uses '{}', a parameter with one value per follower; tau is shared by all followers (t and one-value parameters only) in \"{text}\"",
                            names[*k]
                        ),
                    ));
                }
                Ok(Some(e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let tau = if tau.is_empty() { vec![None; n] } else { tau };
        let values: Vec<Vec<f64>> = (0..followers)
            .map(|j| {
                s.params
                    .values()
                    .map(|p| match p {
                        Param::All(v) => *v,
                        Param::PerFollower(v) => v[j],
                    })
                    .collect()
            })
            .collect();
        let mut shared = vec![0.0; names.len()];
        for (k, p) in s.params.values().enumerate() {
            if let Param::All(v) = p {
                shared[n + 1 + k] = *v;
            }
        }
        self.compiled = Some(Compiled {
            sets: f.iter().map(|set| ExprSet::new(set)).collect(),
            f,
            set_of,
            tau,
            values,
            shared,
        });
        Ok(())
    }

    /// Checks f and tau are finite at follower j's initial state `x0` at t = 0.
    pub fn check_initial(&self, j: usize, x0: &[f64]) -> Result<(), FieldError> {
        let Some(c) = &self.compiled else {
            return Err(FieldError::new("plant", "not prepared"));
        };
        let mut vars = [0.0; mas_expr::MAX_VARS + MAX_ORDER + 1];
        let tau = self.disturbance(0.0);
        self.fill(c, j, 0.0, x0, &mut vars);
        let set = c.set_of[j];
        for (i, e) in c.f[set].iter().enumerate() {
            let v = e.eval(&vars);
            if !v.is_finite() {
                let field = if set == 0 {
                    format!("plant.f[{i}]")
                } else {
                    format!("plant.override[{}].f[{i}]", set - 1)
                };
                return Err(FieldError::new(
                    field,
                    format!(
                        "is {v} for follower {} at its initial state x = {x0:?}, t = 0: \"{}\"",
                        j + 1,
                        e.text()
                    ),
                ));
            }
        }
        for (i, e) in c.tau.iter().enumerate() {
            if let Some(e) = e {
                if !tau[i].is_finite() {
                    return Err(FieldError::new(
                        format!("plant.tau[{i}]"),
                        format!("is {} at t = 0: \"{}\"", tau[i], e.text()),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The variable table of follower j: x, t, its parameter values.
    #[inline]
    fn fill(&self, c: &Compiled, j: usize, t: f64, x: &[f64], vars: &mut [f64]) {
        let n = x.len();
        vars[..n].copy_from_slice(x);
        vars[n] = t;
        let p = &c.values[j];
        vars[n + 1..n + 1 + p.len()].copy_from_slice(p);
    }

    /// tau(t): entry i = tau_i(t) (0 where none).
    #[inline]
    pub fn disturbance(&self, t: f64) -> [f64; MAX_ORDER] {
        let mut tau = [0.0; MAX_ORDER];
        if let Some(c) = &self.compiled {
            let mut vars = [0.0; mas_expr::MAX_VARS + MAX_ORDER + 1];
            let m = c.shared.len();
            vars[..m].copy_from_slice(&c.shared);
            vars[self.order()] = t;
            for (slot, e) in tau.iter_mut().zip(&c.tau) {
                if let Some(e) = e {
                    *slot = e.eval(&vars[..m]);
                }
            }
        }
        tau
    }

    /// x' of follower j: f_i + tau_i + x_{i+1}, and f_n + tau_n + u (the order of the built-in
    /// models' sums). NaN if [`Self::prepare`] has not run.
    #[inline]
    pub fn deriv(&self, j: usize, t: f64, x: &[f64], u: f64, tau: &[f64; MAX_ORDER], dx: &mut [f64]) {
        let Some(c) = &self.compiled else {
            dx.fill(f64::NAN);
            return;
        };
        let n = x.len();
        let mut vars = [0.0; mas_expr::MAX_VARS + MAX_ORDER + 1];
        self.fill(c, j, t, x, &mut vars);
        let mut f = [0.0; MAX_ORDER];
        c.sets[c.set_of[j]].eval_into(&vars, &mut f[..n]);
        for i in 0..n {
            let next = if i + 1 < n { x[i + 1] } else { u };
            dx[i] = f[i] + tau[i] + next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(toml_text: &str, followers: usize) -> Result<ExprPlant, FieldError> {
        let spec: ExprSpec = toml::from_str(toml_text).map_err(|e| FieldError::new("toml", e.to_string()))?;
        let mut p = ExprPlant::from(spec);
        p.prepare(followers)?;
        Ok(p)
    }

    const PAPER: &str = r#"
        f = ["c*cos(x1) + x1^2/(1+x1^2)", "x2*x1^2 + c*cos(x1)*x2*x2"]
        tau = ["d1*sin(t)", "d2*cos(t)"]
        [params]
        c = [1.0, 1.1, 1.2, 1.3]
        d1 = 0.25
        d2 = 0.25
    "#;

    #[test]
    fn the_papers_5_1_as_expressions() {
        let p = plant(PAPER, 4).unwrap();
        let t = 0.7;
        let tau = p.disturbance(t);
        assert_eq!(tau[0], 0.25 * t.sin());
        assert_eq!(tau[1], 0.25 * t.cos());
        let mut dx = [0.0; 2];
        p.deriv(2, t, &[-1.2, 1.0], 0.3, &tau, &mut dx);
        let c = 1.2f64;
        let e1 = c * (-1.2f64).cos() + 1.44 / 2.44 + 0.25 * t.sin() + 1.0;
        let e2 = 1.44 + c * (-1.2f64).cos() + 0.25 * t.cos() + 0.3;
        assert!(
            (dx[0] - e1).abs() < 1e-15 && (dx[1] - e2).abs() < 1e-15,
            "{dx:?} vs {e1} {e2}"
        );
    }

    #[test]
    fn errors_name_the_field_the_expression_and_the_position() {
        let err = |text: &str, nf: usize| plant(text, nf).unwrap_err().to_string();
        assert_eq!(
            err(r#"f = ["x2", "u"]"#, 2),
            "plant.f[0]: uses x2, but f_1 may depend on x1..x1 only (strict-feedback form (3.1)) in \"x2\""
        );
        assert_eq!(
            err(r#"f = ["x1", "k*x2"]"#, 2),
            "plant.f[1]: unknown variable 'k' (this field may use: x1, x2, t) at position 0 in \"k*x2\""
        );
        assert_eq!(
            err("f = [\"x1\", \"x2\"]\ntau = [\"c*t\", \"0\"]\n[params]\nc = [1, 2]", 2),
            "plant.tau[0]: uses 'c', a parameter with one value per follower; tau is shared by all followers (t and one-value parameters only) in \"c*t\""
        );
        assert_eq!(
            err("f = [\"x1\", \"x2\"]\n[params]\nc = [1, 2, 3]", 2),
            "plant.params.c: must be one number, or one per follower (N = 2), got 3"
        );
        assert_eq!(
            err("f = [\"x1\", \"x2\"]\n[params]\nx3 = 1", 2),
            "plant.params.x3: a parameter name is letters, digits and '_', starts with a letter, and is not t or x1, x2, ..."
        );
        assert_eq!(
            err(
                "f = [\"x1\", \"x2\"]\n[[override]]\nfollowers = [3]\nf = [\"0\", \"0\"]",
                2
            ),
            "plant.override[0].followers: names follower 3; followers are 1..=2"
        );
        assert_eq!(
            err(r#"f = ["x1"]"#, 2),
            "plant.f: must hold one term per state, n in 2..=8, got 1"
        );
        let p = plant(r#"f = ["ln(x1)", "x2"]"#, 1).unwrap();
        assert_eq!(
            p.check_initial(0, &[-1.0, 0.0]).unwrap_err().to_string(),
            "plant.f[0]: is NaN for follower 1 at its initial state x = [-1.0, 0.0], t = 0: \"ln(x1)\""
        );
    }

    #[test]
    fn an_override_gives_some_followers_other_terms() {
        let p = plant(
            "f = [\"0\", \"0\"]\n[[override]]\nfollowers = [2]\nf = [\"x1\", \"t\"]",
            2,
        )
        .unwrap();
        let tau = p.disturbance(0.5);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        p.deriv(0, 0.5, &[3.0, 4.0], 1.0, &tau, &mut a);
        p.deriv(1, 0.5, &[3.0, 4.0], 1.0, &tau, &mut b);
        assert_eq!(a, [4.0, 1.0]);
        assert_eq!(b, [7.0, 1.5]);
    }
}
