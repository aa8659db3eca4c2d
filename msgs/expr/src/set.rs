//! [`ExprSet`]: several expressions evaluated together, each common subexpression once.

use crate::parse::{binary_fn, unary_fn, Node};
use crate::Expr;

/// Several expressions over one variable table evaluated together, each common subexpression
/// once (the f_1..f_n of a plant share `cos(x1)`, `x1^2`, ...): the same values as evaluating
/// each alone, bit for bit.
#[derive(Clone, Debug)]
pub struct ExprSet {
    /// Register r = ops[r] of earlier registers.
    pub(crate) ops: Vec<Op>,
    /// The register of each expression's value.
    outputs: Vec<usize>,
    /// Evaluated one by one when a set has too many distinct subexpressions for the registers.
    pub(crate) alone: Option<Vec<Expr>>,
}

#[derive(Clone, Copy, Debug)]
pub(crate) enum Op {
    Num(f64),
    Load(usize),
    Neg(usize),
    Bin(fn(f64, f64) -> f64, usize, usize),
    F1(fn(f64) -> f64, usize),
}

/// Registers of an [`ExprSet`] (on the stack).
const REGISTERS: usize = 128;

/// A subtree's identity for sharing: its operation and operand registers.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Key {
    Num(u64),
    Load(usize),
    Neg(usize),
    Bin(String, usize, usize),
    Call(&'static str, Vec<usize>),
}

impl ExprSet {
    /// The set of `exprs` (parsed ones; a derivative is evaluated alone).
    pub fn new(exprs: &[Expr]) -> ExprSet {
        let mut ops = Vec::new();
        let mut index = std::collections::HashMap::new();
        let mut outputs = Vec::new();
        for e in exprs {
            match &e.tree {
                Some(t) => outputs.push(Self::add(t, &mut ops, &mut index)),
                None => outputs.push(usize::MAX),
            }
        }
        let alone = (ops.len() > REGISTERS || outputs.contains(&usize::MAX)).then(|| exprs.to_vec());
        ExprSet { ops, outputs, alone }
    }

    fn add(t: &Node, ops: &mut Vec<Op>, index: &mut std::collections::HashMap<Key, usize>) -> usize {
        let (key, op) = match t {
            Node::Num(v) => (Key::Num(v.to_bits()), Op::Num(*v)),
            Node::Var(s) => (Key::Load(*s), Op::Load(*s)),
            Node::Neg(a) => {
                let a = Self::add(a, ops, index);
                (Key::Neg(a), Op::Neg(a))
            }
            Node::Bin(c, a, b) => {
                let (a, b) = (Self::add(a, ops, index), Self::add(b, ops, index));
                (Key::Bin(c.to_string(), a, b), Op::Bin(binary_fn(&c.to_string()), a, b))
            }
            Node::Call(f, args) if args.len() == 1 => {
                let a = Self::add(&args[0], ops, index);
                (Key::Call(f, vec![a]), Op::F1(unary_fn(f), a))
            }
            Node::Call(f, args) => {
                let (a, b) = (Self::add(&args[0], ops, index), Self::add(&args[1], ops, index));
                (Key::Call(f, vec![a, b]), Op::Bin(binary_fn(f), a, b))
            }
        };
        *index.entry(key).or_insert_with(|| {
            ops.push(op);
            ops.len() - 1
        })
    }

    /// out[i] = expression i at `vars` (indexed by slot). No allocation.
    #[inline]
    pub fn eval_into(&self, vars: &[f64], out: &mut [f64]) {
        if let Some(alone) = &self.alone {
            for (o, e) in out.iter_mut().zip(alone) {
                *o = e.eval(vars);
            }
            return;
        }
        let mut r = [0.0f64; REGISTERS];
        for (k, op) in self.ops.iter().enumerate() {
            r[k] = match *op {
                Op::Num(v) => v,
                Op::Load(s) => vars[s],
                Op::Neg(a) => -r[a],
                Op::Bin(f, a, b) => f(r[a], r[b]),
                Op::F1(f, a) => f(r[a]),
            };
        }
        for (o, k) in out.iter_mut().zip(&self.outputs) {
            *o = r[*k];
        }
    }
}
