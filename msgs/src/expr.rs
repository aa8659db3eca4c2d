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

/// Several expressions over one variable table evaluated together, each common subexpression
/// once (the f_1..f_n of a plant share `cos(x1)`, `x1^2`, ...): the same values as evaluating
/// each alone, bit for bit.
#[derive(Clone, Debug)]
pub struct ExprSet {
    /// Register r = ops[r] of earlier registers.
    ops: Vec<Op>,
    /// The register of each expression's value.
    outputs: Vec<usize>,
    /// Evaluated one by one when a set has too many distinct subexpressions for the registers.
    alone: Option<Vec<Expr>>,
}

#[derive(Clone, Copy, Debug)]
enum Op {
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

/// One instruction of a [`Tape`].
#[derive(Clone, Copy, Debug)]
enum Ins {
    Push(f64),
    Load(usize),
    Neg,
    Bin(fn(f64, f64) -> f64),
    F1(fn(f64) -> f64),
}

/// A stack program: evaluation walks it once with a stack on the machine stack.
#[derive(Clone, Debug)]
struct Tape {
    ins: Vec<Ins>,
}

/// Deepest stack a tape may need.
const TAPE_STACK: usize = 32;

impl Tape {
    #[inline]
    fn eval(&self, vars: &[f64]) -> f64 {
        let mut st = [0.0f64; TAPE_STACK];
        let mut sp = 0usize;
        for i in &self.ins {
            match *i {
                Ins::Push(v) => {
                    st[sp] = v;
                    sp += 1;
                }
                Ins::Load(s) => {
                    st[sp] = vars[s];
                    sp += 1;
                }
                Ins::Neg => st[sp - 1] = -st[sp - 1],
                Ins::Bin(f) => {
                    sp -= 1;
                    st[sp - 1] = f(st[sp - 1], st[sp]);
                }
                Ins::F1(f) => st[sp - 1] = f(st[sp - 1]),
            }
        }
        st[0]
    }
}

/// Our parse of an expression (standard precedence: `-x^2` is -(x^2), `2^3^2` is 2^9,
/// `a + b - c` is (a + b) - c; exmex's own reading differs in all three).
#[derive(Clone, Debug)]
enum Node {
    Num(f64),
    Var(usize),
    Neg(Box<Node>),
    Bin(char, Box<Node>, Box<Node>),
    Call(&'static str, Vec<Node>),
}

fn unary_fn(name: &str) -> fn(f64) -> f64 {
    match name {
        "abs" => f64::abs,
        "signum" => f64::signum,
        "sin" => f64::sin,
        "cos" => f64::cos,
        "tan" => f64::tan,
        "asin" => f64::asin,
        "acos" => f64::acos,
        "atan" => f64::atan,
        "sinh" => f64::sinh,
        "cosh" => f64::cosh,
        "tanh" => f64::tanh,
        "asinh" => f64::asinh,
        "acosh" => f64::acosh,
        "atanh" => f64::atanh,
        "floor" => f64::floor,
        "round" => f64::round,
        "ceil" => f64::ceil,
        "trunc" => f64::trunc,
        "fract" => f64::fract,
        "exp" => f64::exp,
        "sqrt" => f64::sqrt,
        "cbrt" => f64::cbrt,
        "log2" => f64::log2,
        "log10" => f64::log10,
        _ => f64::ln, // ln, log
    }
}

fn binary_fn(name: &str) -> fn(f64, f64) -> f64 {
    match name {
        "atan2" => f64::atan2,
        "min" => f64::min,
        "max" => f64::max,
        "+" => |a, b| a + b,
        "-" => |a, b| a - b,
        "*" => |a, b| a * b,
        "/" => |a, b| a / b,
        _ => pow,
    }
}

fn constant(name: &str) -> Option<f64> {
    match name {
        "PI" | "π" => Some(std::f64::consts::PI),
        "E" | "e" => Some(std::f64::consts::E),
        "TAU" | "τ" => Some(std::f64::consts::TAU),
        _ => None,
    }
}

/// Pratt parser over checked tokens ([`check`] has ruled out unknown names, arities and
/// unbalanced parentheses); what is left to find is operators without operands.
struct Parser<'t> {
    toks: &'t [(usize, Tok)],
    k: usize,
    names: &'t [&'t str],
    end: usize,
}

impl Parser<'_> {
    fn at(&self) -> usize {
        self.toks.get(self.k).map_or(self.end, |t| t.0)
    }

    fn expr(&mut self, min_bp: u8) -> Result<Node, (usize, String)> {
        let mut lhs = self.prefix()?;
        while let Some((_, Tok::Op(c))) = self.toks.get(self.k) {
            let (l, r) = match c {
                '+' | '-' => (1, 2),
                '*' | '/' => (3, 4),
                _ => (8, 7), // '^': right-associative, above unary minus
            };
            if l < min_bp {
                break;
            }
            let c = *c;
            self.k += 1;
            let rhs = self.expr(r)?;
            lhs = Node::Bin(c, Box::new(lhs), Box::new(rhs));
        }
        match self.toks.get(self.k) {
            None | Some((_, Tok::Op(_))) | Some((_, Tok::Close)) | Some((_, Tok::Comma)) => Ok(lhs),
            Some((p, _)) => Err((*p, "expected an operator between two operands".into())),
        }
    }

    fn prefix(&mut self) -> Result<Node, (usize, String)> {
        let pos = self.at();
        let Some((_, t)) = self.toks.get(self.k) else {
            return Err((pos, "expected a number, variable, function or '(' at the end".into()));
        };
        self.k += 1;
        match t {
            Tok::Num(s) => Ok(Node::Num(s.parse().unwrap_or(f64::NAN))),
            Tok::Op('-') => Ok(Node::Neg(Box::new(self.expr(5)?))),
            Tok::Op('+') => self.expr(5),
            Tok::Open => {
                let e = self.expr(0)?;
                self.close()?;
                Ok(e)
            }
            Tok::Ident(id) if matches!(self.toks.get(self.k), Some((_, Tok::Open))) => {
                let name = *UNARY.iter().chain(BINARY).find(|n| *n == id).unwrap_or(&"ln");
                self.k += 1;
                let mut args = vec![self.expr(0)?];
                if BINARY.contains(&name) {
                    match self.toks.get(self.k) {
                        Some((_, Tok::Comma)) => self.k += 1,
                        _ => return Err((self.at(), format!("'{name}' takes 2 arguments"))),
                    }
                    args.push(self.expr(0)?);
                }
                self.close()?;
                Ok(Node::Call(name, args))
            }
            Tok::Ident(id) => match constant(id) {
                Some(v) => Ok(Node::Num(v)),
                None => Ok(Node::Var(self.names.iter().position(|n| n == id).unwrap_or(0))),
            },
            _ => Err((pos, "expected a number, variable, function or '('".into())),
        }
    }

    fn close(&mut self) -> Result<(), (usize, String)> {
        match self.toks.get(self.k) {
            Some((_, Tok::Close)) => {
                self.k += 1;
                Ok(())
            }
            _ => Err((self.at(), "expected ')'".into())),
        }
    }
}

impl Node {
    /// exmex's text of this tree, every operation in parentheses (so exmex's priorities do
    /// not matter).
    fn exmex(&self, names: &[&str], out: &mut String) {
        match self {
            Node::Num(v) => out.push_str(&format!("{v}")),
            Node::Var(s) => out.push_str(names[*s]),
            Node::Neg(a) => {
                out.push_str("(-(");
                a.exmex(names, out);
                out.push_str("))");
            }
            Node::Bin(c, a, b) => {
                out.push_str("((");
                a.exmex(names, out);
                out.push_str(&format!("){c}("));
                b.exmex(names, out);
                out.push_str("))");
            }
            Node::Call(f, args) if args.len() == 1 => {
                out.push_str(&format!("{f}("));
                args[0].exmex(names, out);
                out.push(')');
            }
            Node::Call(f, args) => {
                out.push_str("((");
                args[0].exmex(names, out);
                out.push_str(&format!(") {f} ("));
                args[1].exmex(names, out);
                out.push_str("))");
            }
        }
    }

    /// The stack program; returns the deepest stack it needs.
    fn compile(&self, ins: &mut Vec<Ins>, depth: usize) -> usize {
        match self {
            Node::Num(v) => {
                ins.push(Ins::Push(*v));
                depth + 1
            }
            Node::Var(s) => {
                ins.push(Ins::Load(*s));
                depth + 1
            }
            Node::Neg(a) => {
                let d = a.compile(ins, depth);
                ins.push(Ins::Neg);
                d
            }
            Node::Bin(c, a, b) => {
                let da = a.compile(ins, depth);
                let db = b.compile(ins, depth + 1);
                ins.push(Ins::Bin(binary_fn(&c.to_string())));
                da.max(db)
            }
            Node::Call(f, args) if args.len() == 1 => {
                let d = args[0].compile(ins, depth);
                ins.push(Ins::F1(unary_fn(f)));
                d
            }
            Node::Call(f, args) => {
                let da = args[0].compile(ins, depth);
                let db = args[1].compile(ins, depth + 1);
                ins.push(Ins::Bin(binary_fn(f)));
                da.max(db)
            }
        }
    }
}

impl PartialEq for Expr {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text && self.slots == other.slots
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(String),
    Ident(String),
    Op(char),
    Open,
    Close,
    Comma,
}

/// Tokens with their character positions.
fn lex(text: &str) -> Result<Vec<(usize, Tok)>, (usize, String)> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let start = i;
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit())) {
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            // exponent: 1e-3, 2E5
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut k = i + 1;
                if k < chars.len() && (chars[k] == '+' || chars[k] == '-') {
                    k += 1;
                }
                if k < chars.len() && chars[k].is_ascii_digit() {
                    i = k;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s: String = chars[start..i].iter().collect();
            if s.parse::<f64>().is_err() {
                return Err((start, format!("malformed number '{s}'")));
            }
            out.push((start, Tok::Num(s)));
        } else if c.is_alphabetic() || c == '_' {
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((start, Tok::Ident(chars[start..i].iter().collect())));
        } else {
            let t = match c {
                '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
                '(' => Tok::Open,
                ')' => Tok::Close,
                ',' => Tok::Comma,
                _ => return Err((start, format!("unexpected character '{c}'"))),
            };
            out.push((start, t));
            i += 1;
        }
    }
    Ok(out)
}

/// Index of the `)` that closes the `(` at `open`.
fn closing(toks: &[(usize, Tok)], open: usize) -> Option<usize> {
    let mut depth = 0usize;
    for (k, (_, t)) in toks.iter().enumerate().skip(open) {
        match t {
            Tok::Open => depth += 1,
            Tok::Close => {
                depth -= 1;
                if depth == 0 {
                    return Some(k);
                }
            }
            _ => {}
        }
    }
    None
}

/// Top-level commas of the tokens strictly between `open` and its `close`.
fn top_commas(toks: &[(usize, Tok)], open: usize, close: usize) -> Vec<usize> {
    let mut depth = 0usize;
    let mut commas = Vec::new();
    for (k, (_, t)) in toks.iter().enumerate().take(close).skip(open + 1) {
        match t {
            Tok::Open => depth += 1,
            Tok::Close => depth -= 1,
            Tok::Comma if depth == 0 => commas.push(k),
            _ => {}
        }
    }
    commas
}

/// Checks names, functions, arities and parentheses of `toks[a..b]`.
fn check(toks: &[(usize, Tok)], a: usize, b: usize, names: &[&str]) -> Result<(), (usize, String)> {
    let mut k = a;
    while k < b {
        let (pos, t) = &toks[k];
        match t {
            Tok::Num(_) | Tok::Op(_) => {}
            Tok::Comma => return Err((*pos, "',' outside the arguments of a function of two arguments".into())),
            Tok::Close => return Err((*pos, "')' without its '('".into())),
            Tok::Open => {
                let close = closing(toks, k)
                    .filter(|c| *c < b)
                    .ok_or((*pos, "'(' is never closed".to_string()))?;
                if let Some(c) = top_commas(toks, k, close).first() {
                    return Err((
                        toks[*c].0,
                        "',' outside the arguments of a function of two arguments".into(),
                    ));
                }
                if close == k + 1 {
                    return Err((*pos, "empty parentheses".into()));
                }
                check(toks, k + 1, close, names)?;
                k = close;
            }
            Tok::Ident(id) => {
                let call = matches!(toks.get(k + 1), Some((_, Tok::Open))) && k + 1 < b;
                if call {
                    let unary = UNARY.contains(&id.as_str());
                    let binary = BINARY.contains(&id.as_str());
                    if !unary && !binary {
                        return Err((
                            *pos,
                            format!(
                                "unknown function '{id}' (known: {}, {})",
                                UNARY.join(", "),
                                BINARY.join(", ")
                            ),
                        ));
                    }
                    let open = k + 1;
                    let close = closing(toks, open)
                        .filter(|c| *c < b)
                        .ok_or((toks[open].0, "'(' is never closed".to_string()))?;
                    let commas = top_commas(toks, open, close);
                    let want = if unary { 1 } else { 2 };
                    let got = if close == open + 1 { 0 } else { commas.len() + 1 };
                    if got != want {
                        return Err((
                            *pos,
                            format!(
                                "'{id}' takes {want} argument{}, got {got}",
                                if want == 1 { "" } else { "s" }
                            ),
                        ));
                    }
                    if unary {
                        check(toks, open + 1, close, names)?;
                    } else {
                        let c = commas[0];
                        if c == open + 1 || c + 1 == close {
                            return Err((toks[c].0, format!("an argument of '{id}' is empty")));
                        }
                        check(toks, open + 1, c, names)?;
                        check(toks, c + 1, close, names)?;
                    }
                    k = close;
                } else if UNARY.contains(&id.as_str()) || BINARY.contains(&id.as_str()) {
                    return Err((*pos, format!("function '{id}' needs its argument in parentheses")));
                } else if !CONSTANTS.contains(&id.as_str()) && !names.contains(&id.as_str()) {
                    return Err((
                        *pos,
                        format!(
                            "unknown variable '{id}' (this field may use: {})",
                            if names.is_empty() {
                                "no variables".to_string()
                            } else {
                                names.join(", ")
                            }
                        ),
                    ));
                }
            }
        }
        k += 1;
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    const NAMES: &[&str] = &["x1", "x2", "t", "c"];

    fn msg(text: &str) -> String {
        Expr::parse(text, NAMES).unwrap_err().to_string()
    }

    #[test]
    fn evaluates_the_papers_terms() {
        let f1 = Expr::parse("c*cos(x1) + x1^2/(1+x1^2)", NAMES).unwrap();
        let f2 = Expr::parse("x2*x1^2 + c*cos(x1)*x2^2", NAMES).unwrap();
        let v = [-1.2, 1.0, 0.0, 1.1];
        let (x1, x2, c) = (-1.2f64, 1.0f64, 1.1f64);
        assert!((f1.eval(&v) - (c * x1.cos() + x1 * x1 / (1.0 + x1 * x1))).abs() < 1e-15);
        assert!((f2.eval(&v) - (x2 * x1 * x1 + c * x1.cos() * x2 * x2)).abs() < 1e-15);
        assert!(f1.uses(0) && !f1.uses(1) && f1.uses(3) && !f1.uses(2));
    }

    #[test]
    fn functions_of_two_arguments_and_constants() {
        let e = Expr::parse("atan2(x2, x1) + max(x1, min(c, 2)) + PI*0 + 1e-3 + 2.5e-30*1e30", NAMES).unwrap();
        let v = [1.0, 2.0, 0.0, 0.5];
        let want = 2.0f64.atan2(1.0) + 1.0f64.max(0.5f64.min(2.0)) + 1e-3 + 2.5;
        assert!((e.eval(&v) - want).abs() < 1e-15, "{} vs {want}", e.eval(&v));
    }

    #[test]
    fn errors_say_what_and_where() {
        assert_eq!(
            msg("c*cos(x3)"),
            "unknown variable 'x3' (this field may use: x1, x2, t, c) at position 6 in \"c*cos(x3)\""
        );
        assert!(
            msg("foo(x1)").starts_with("unknown function 'foo' (known: abs, "),
            "{}",
            msg("foo(x1)")
        );
        assert_eq!(
            msg("1 + sin(x1, x2)"),
            "'sin' takes 1 argument, got 2 at position 4 in \"1 + sin(x1, x2)\""
        );
        assert_eq!(
            msg("atan2(x1)"),
            "'atan2' takes 2 arguments, got 1 at position 0 in \"atan2(x1)\""
        );
        assert_eq!(msg("(x1 + 2"), "'(' is never closed at position 0 in \"(x1 + 2\"");
        assert_eq!(msg("x1 + 2)"), "')' without its '(' at position 6 in \"x1 + 2)\"");
        assert_eq!(msg("x1 # 2"), "unexpected character '#' at position 3 in \"x1 # 2\"");
        assert_eq!(
            msg("x1, 2"),
            "',' outside the arguments of a function of two arguments at position 2 in \"x1, 2\""
        );
        assert_eq!(
            msg("sin + 1"),
            "function 'sin' needs its argument in parentheses at position 0 in \"sin + 1\""
        );
        assert_eq!(msg(""), "empty expression in \"\"");
        assert_eq!(
            msg("x1 * * 2"),
            "expected a number, variable, function or '(' at position 5 in \"x1 * * 2\""
        );
        assert_eq!(
            msg("x1 x2"),
            "expected an operator between two operands at position 3 in \"x1 x2\""
        );
        assert_eq!(
            msg("2 *"),
            "expected a number, variable, function or '(' at the end at position 3 in \"2 *\""
        );
        assert!(Expr::parse("x1", &["sin"])
            .unwrap_err()
            .message
            .contains("name of a function"));
    }

    #[test]
    fn standard_precedence_and_exmex_agree_on_our_parenthesized_form() {
        let v = [3.0, 0.5, 1.25, -0.75];
        let at = |t: &str| Expr::parse(t, NAMES).unwrap().eval(&v);
        assert_eq!(at("-x1^2"), -9.0, "unary minus below ^");
        assert_eq!(at("2^3^2"), 512.0, "^ right-associative");
        assert_eq!(
            at("10000000000000000 + 1 - 10000000000000000"),
            0.0,
            "left to right: (1e16 + 1) - 1e16"
        );
        assert_eq!(at("x1 - x2 + c"), (3.0 - 0.5) + -0.75);
        assert_eq!(at("x1 / x2 * c"), (3.0 / 0.5) * -0.75);
        assert_eq!(at("2*-x1"), -6.0);
        assert_eq!(at("x1^-1"), 1.0 / 3.0);
        assert_eq!(at("+x1"), 3.0);
        // the program we run and exmex's evaluation of the form we give it: the same numbers
        for text in [
            "c*cos(x1) + x1^2/(1 + x1^2)",
            "x2*x1^2 + c*cos(x1)*x2*x2",
            "-x1^2 - -x2 + 2^x2^2 / (t - 3) * atan2(x2, -x1)",
            "max(x1, min(x2, c)) - sqrt(abs(c)) + exp(-t) * sinh(x2) - ln(x1) / log10(x1)",
            "x1 - x2 + c - t * x1 / x2 * c ^ 2",
        ] {
            let e = Expr::parse(text, NAMES).unwrap();
            let mut buf = [0.0; MAX_VARS];
            for p in [[3.0, 0.5, 1.25, -0.75], [0.1, -2.0, 0.0, 4.0], [7.5, 1.0, -1.0, 0.25]] {
                for (b, s) in buf.iter_mut().zip(e.used()) {
                    *b = p[*s];
                }
                let by_exmex = e.ex.eval(&buf[..e.used().len()]).unwrap();
                let ours = e.eval(&p);
                assert!(
                    ours.to_bits() == by_exmex.to_bits() || (ours.is_nan() && by_exmex.is_nan()),
                    "{text} at {p:?}: {ours} (ours) vs {by_exmex} (exmex)"
                );
            }
        }
    }

    #[test]
    fn a_set_shares_subexpressions_and_gives_the_same_bits() {
        let f: Vec<Expr> = [
            "c*cos(x1) + x1^2/(1 + x1^2)",
            "x2*x1^2 + c*cos(x1)*x2*x2",
            "-x1^2 + atan2(x2, x1)",
        ]
        .iter()
        .map(|t| Expr::parse(t, NAMES).unwrap())
        .collect();
        let set = ExprSet::new(&f);
        assert!(set.alone.is_none());
        // x1, c, cos(x1), c*cos(x1), 2, x1^2, 1, 1+x1^2, /, +, x2, x2*x1^2, *x2, *x2, +, -x1^2,
        // atan2, +: each once
        assert_eq!(set.ops.len(), 18, "{:?}", set.ops);
        let v = [0.3, -1.7, 0.0, 1.1];
        let mut out = [0.0; 3];
        set.eval_into(&v, &mut out);
        for (o, e) in out.iter().zip(&f) {
            assert_eq!(o.to_bits(), e.eval(&v).to_bits(), "{}", e.text());
        }
    }

    #[test]
    fn derivatives_are_symbolic_and_agree_with_finite_differences() {
        let names = ["t"];
        let y = Expr::parse("-cos(1.5*t) + sin(0.5*t)", &names).unwrap();
        let d1 = y.derivative(0, &names).unwrap();
        let d2 = d1.derivative(0, &names).unwrap();
        for t in [0.0f64, 0.3, 1.7, 9.25] {
            let dy = 1.5 * (1.5 * t).sin() + 0.5 * (0.5 * t).cos();
            let ddy = 2.25 * (1.5 * t).cos() - 0.25 * (0.5 * t).sin();
            assert!((d1.eval(&[t]) - dy).abs() < 1e-14, "y' at {t}");
            assert!((d2.eval(&[t]) - ddy).abs() < 1e-14, "y'' at {t}");
        }
        // a variable it does not use: zero
        let x = Expr::parse("x1^2", NAMES).unwrap();
        assert_eq!(x.derivative(2, NAMES).unwrap().eval(&[3.0, 0.0, 0.0, 0.0]), 0.0);
        assert_eq!(x.derivative(0, NAMES).unwrap().eval(&[3.0, 0.0, 0.0, 0.0]), 6.0);
    }
}
