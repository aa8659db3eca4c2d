//! Lexing, checking and parsing an expression into a [`Node`] tree (standard precedence), and
//! the tree's two outputs: exmex's fully parenthesized text and the stack program.

use crate::tape::Ins;
use crate::{pow, BINARY, CONSTANTS, UNARY};

/// Our parse of an expression (standard precedence: `-x^2` is -(x^2), `2^3^2` is 2^9,
/// `a + b - c` is (a + b) - c; exmex's own reading differs in all three).
#[derive(Clone, Debug)]
pub(crate) enum Node {
    Num(f64),
    Var(usize),
    Neg(Box<Node>),
    Bin(char, Box<Node>, Box<Node>),
    Call(&'static str, Vec<Node>),
}

pub(crate) fn unary_fn(name: &str) -> fn(f64) -> f64 {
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

pub(crate) fn binary_fn(name: &str) -> fn(f64, f64) -> f64 {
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
pub(crate) struct Parser<'t> {
    pub(crate) toks: &'t [(usize, Tok)],
    pub(crate) k: usize,
    pub(crate) names: &'t [&'t str],
    pub(crate) end: usize,
}

impl Parser<'_> {
    fn at(&self) -> usize {
        self.toks.get(self.k).map_or(self.end, |t| t.0)
    }

    pub(crate) fn expr(&mut self, min_bp: u8) -> Result<Node, (usize, String)> {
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
    pub(crate) fn exmex(&self, names: &[&str], out: &mut String) {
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
    pub(crate) fn compile(&self, ins: &mut Vec<Ins>, depth: usize) -> usize {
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

#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Tok {
    Num(String),
    Ident(String),
    Op(char),
    Open,
    Close,
    Comma,
}

/// Tokens with their character positions.
pub(crate) fn lex(text: &str) -> Result<Vec<(usize, Tok)>, (usize, String)> {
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
pub(crate) fn check(toks: &[(usize, Tok)], a: usize, b: usize, names: &[&str]) -> Result<(), (usize, String)> {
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
