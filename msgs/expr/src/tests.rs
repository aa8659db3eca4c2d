//! Tests of the expression language.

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
