//! [`Tape`]: an expression as a stack program, evaluated without allocating.

/// One instruction of a [`Tape`].
#[derive(Clone, Copy, Debug)]
pub(crate) enum Ins {
    Push(f64),
    Load(usize),
    Neg,
    Bin(fn(f64, f64) -> f64),
    F1(fn(f64) -> f64),
}

/// A stack program: evaluation walks it once with a stack on the machine stack.
#[derive(Clone, Debug)]
pub(crate) struct Tape {
    pub(crate) ins: Vec<Ins>,
}

/// Deepest stack a tape may need.
pub(crate) const TAPE_STACK: usize = 32;

impl Tape {
    #[inline]
    pub(crate) fn eval(&self, vars: &[f64]) -> f64 {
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
