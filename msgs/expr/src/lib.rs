//! Expressions from scenario files (plant terms f_{j,i}, disturbances tau_{j,i}(t), the leader's
//! y_0(t)): parsed once, checked against the variables a field may use, evaluated without
//! allocating, differentiated symbolically.
//!
//! Our parse (standard precedence) is run as a stack program; exmex gets the same expression
//! fully parenthesized, and differentiates it (its own priorities read `-x^2` as (-x)^2,
//! `a + b - c` as a + (b - c), `2^3^2` as 64: it never sees an operator without parentheses). A test checks
//! the program and exmex's evaluation give the same bits.
//!
//! Syntax: numbers, `+ - * / ^`, parentheses, the constants `PI`, `E`, `TAU`, the functions
//! [`UNARY`] of one argument and [`BINARY`] of two (`atan2(y, x)`, `min(a, b)`, `max(a, b)`).
//! Errors say what is wrong and where: the 0-based character position in the expression.
//!
//! Pure: no I/O.

use std::fmt;

mod parse;
mod set;
mod tape;
#[cfg(test)]
mod tests;

pub use set::ExprSet;

use parse::{check, lex, Node, Parser};
use tape::{Tape, TAPE_STACK};

use exmex::prelude::*;
use exmex::{BinOp, Differentiate, FloatOpsFactory, MakeOperators, Operator};

/// exmex's float operators, with `a^2` as `a*a` (exact, as `powf(a, 2)` is, and 20 times faster).
#[derive(Clone, Debug)]
pub struct Ops;

fn pow(a: f64, b: f64) -> f64 {
    if b == 2.0 {
        a * a
    } else {
        a.powf(b)
    }
}

impl MakeOperators<f64> for Ops {
    fn make<'a>() -> Vec<Operator<'a, f64>> {
        let mut ops = FloatOpsFactory::<f64>::make();
        for op in ops.iter_mut() {
            if op.repr() == "^" {
                *op = Operator::make_bin(
                    "^",
                    BinOp {
                        apply: pow,
                        prio: 4,
                        is_commutative: false,
                    },
                );
            }
        }
        ops
    }
}

type Flat = FlatEx<f64, Ops>;

/// Functions of one argument.
pub const UNARY: &[&str] = &[
    "abs", "signum", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
    "floor", "round", "ceil", "trunc", "fract", "exp", "sqrt", "cbrt", "ln", "log2", "log10", "log",
];

/// Functions of two arguments, written `f(a, b)` (exmex's infix `a f b`).
pub const BINARY: &[&str] = &["atan2", "min", "max"];

/// Named constants.
pub const CONSTANTS: &[&str] = &["PI", "E", "e", "TAU", "π", "τ"];

/// Most distinct variables one expression may use (evaluated from a buffer on the stack).
pub const MAX_VARS: usize = 16;

/// What is wrong with an expression, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct ExprError {
    /// 0-based character position in the expression, when one place is to blame.
    pub position: Option<usize>,
    pub message: String,
    pub expr: String,
}

impl fmt::Display for ExprError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.position {
            Some(p) => write!(f, "{} at position {p} in \"{}\"", self.message, self.expr),
            None => write!(f, "{} in \"{}\"", self.message, self.expr),
        }
    }
}

impl std::error::Error for ExprError {}

/// A parsed expression over a caller's variable table: slot i of the table is `names[i]` of
/// [`Expr::parse`].
#[derive(Clone, Debug)]
pub struct Expr {
    text: String,
    /// exmex's form, fully parenthesized from our parse (its derivatives come from here).
    ex: Flat,
    /// For exmex's k-th variable (alphabetical), its slot in the caller's table.
    slots: Vec<usize>,
    /// Our parse as a stack program (what `eval` runs); none for a derivative.
    tape: Option<Tape>,
    /// Our parse (for [`ExprSet`]); none for a derivative.
    tree: Option<Node>,
}

impl PartialEq for Expr {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text && self.slots == other.slots
    }
}

impl Expr {
    /// Parses `text`, whose variables may only be `names` (slot i = `names[i]`).
    pub fn parse(text: &str, names: &[&str]) -> Result<Expr, ExprError> {
        let err = |position: Option<usize>, message: String| ExprError {
            position,
            message,
            expr: text.to_string(),
        };
        if let Some(n) = names
            .iter()
            .find(|n| UNARY.contains(n) || BINARY.contains(n) || CONSTANTS.contains(n))
        {
            return Err(err(
                None,
                format!("'{n}' is the name of a function or constant, not a variable"),
            ));
        }
        let toks = lex(text).map_err(|(p, m)| err(Some(p), m))?;
        if toks.is_empty() {
            return Err(err(None, "empty expression".into()));
        }
        check(&toks, 0, toks.len(), names).map_err(|(p, m)| err(Some(p), m))?;
        let mut parser = Parser {
            toks: &toks,
            k: 0,
            names,
            end: text.chars().count(),
        };
        let tree = parser.expr(0).map_err(|(p, m)| err(Some(p), m))?;
        if parser.k < toks.len() {
            return Err(err(Some(toks[parser.k].0), "unexpected here".into()));
        }
        let mut ins = Vec::new();
        if tree.compile(&mut ins, 0) > TAPE_STACK {
            return Err(err(
                None,
                format!("nested too deeply (a stack of more than {TAPE_STACK})"),
            ));
        }
        let mut exmex_text = String::new();
        tree.exmex(names, &mut exmex_text);
        let ex = Flat::parse(&exmex_text).map_err(|e| err(None, format!("cannot parse: {}", e.msg())))?;
        let mut e = Self::from_flat(text.to_string(), ex, names).map_err(|m| err(None, m))?;
        if e.slots.len() > MAX_VARS {
            return Err(err(
                None,
                format!("uses {} variables, at most {MAX_VARS}", e.slots.len()),
            ));
        }
        e.tape = Some(Tape { ins });
        e.tree = Some(tree);
        Ok(e)
    }

    fn from_flat(text: String, ex: Flat, names: &[&str]) -> Result<Expr, String> {
        let slots = ex
            .var_names()
            .iter()
            .map(|v| {
                names
                    .iter()
                    .position(|n| n == v)
                    .ok_or_else(|| format!("unknown variable '{v}'"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Expr {
            text,
            ex,
            slots,
            tape: None,
            tree: None,
        })
    }

    /// The expression as written.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Whether the expression uses the variable in `slot`.
    pub fn uses(&self, slot: usize) -> bool {
        self.slots.contains(&slot)
    }

    /// The slots it uses.
    pub fn used(&self) -> &[usize] {
        &self.slots
    }

    /// Its value with the variable table `vars` (indexed by slot); no allocation (a derivative,
    /// run by exmex, keeps up to 32 nodes on the stack; agents' `no_alloc` test).
    #[inline]
    pub fn eval(&self, vars: &[f64]) -> f64 {
        if let Some(t) = &self.tape {
            return t.eval(vars);
        }
        let mut buf = [0.0; MAX_VARS];
        let n = self.slots.len();
        for (b, s) in buf.iter_mut().zip(&self.slots) {
            *b = vars[*s];
        }
        // exmex fails only for a wrong number of values, which from_flat rules out
        self.ex.eval(&buf[..n]).unwrap_or(f64::NAN)
    }

    /// d/d(variable in `slot`), symbolically; the text says what it is the derivative of.
    pub fn derivative(&self, slot: usize, names: &[&str]) -> Result<Expr, ExprError> {
        let text = format!("d/d{}({})", names.get(slot).copied().unwrap_or("?"), self.text);
        let err = |message: String| ExprError {
            position: None,
            message,
            expr: self.text.clone(),
        };
        let ex = match self.slots.iter().position(|s| *s == slot) {
            Some(k) => self
                .ex
                .clone()
                .partial(k)
                .map_err(|e| err(format!("cannot differentiate: {}", e.msg())))?,
            None => Flat::parse("0").map_err(|e| err(e.msg().to_string()))?,
        };
        Self::from_flat(text, ex, names).map_err(err)
    }
}
