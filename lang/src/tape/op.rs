//! The instructions of a tape and the scalar functions they apply.
//!
//! The scalar functions ([`Fn1::apply`], [`Fn2::apply`]) are the single definition of each
//! operation's value: the interpreter calls them at run time and the compiler calls them to fold
//! constants, so folded and evaluated results agree bit for bit. Their derivatives sit next to them.

use std::fmt;

/// Index of a register in the workspace's register file.
pub type Reg = u32;
/// Index into the caller's input or output slice.
pub type Slot = u32;
/// Index of an instruction in the tape (a jump target).
pub type Label = u32;

/// One-argument functions. Booleans are 0.0 / 1.0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fn1 {
    Neg,
    Not,
    Sqrt,
    Exp,
    Log,
    Log10,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Abs,
    Sign,
    /// Also Modelica's `integer` (the largest integer not above the argument).
    Floor,
    Ceil,
}

/// Two-argument functions. Comparisons and logic give 0.0 / 1.0; a nonzero operand is true.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fn2 {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    And,
    Or,
    Atan2,
    Min,
    Max,
    Mod,
    Rem,
}

fn truth(b: bool) -> f64 {
    if b { 1.0 } else { 0.0 }
}

pub use crate::flat::sign;

impl Fn1 {
    #[inline(always)]
    pub fn apply(self, x: f64) -> f64 {
        use Fn1::*;
        match self {
            Neg => -x,
            Not => truth(x == 0.0),
            Sqrt => x.sqrt(),
            Exp => x.exp(),
            Log => x.ln(),
            Log10 => x.log10(),
            Sin => x.sin(),
            Cos => x.cos(),
            Tan => x.tan(),
            Asin => x.asin(),
            Acos => x.acos(),
            Atan => x.atan(),
            Sinh => x.sinh(),
            Cosh => x.cosh(),
            Tanh => x.tanh(),
            Abs => x.abs(),
            Sign => sign(x),
            Floor => x.floor(),
            Ceil => x.ceil(),
        }
    }

    /// d f / d x at `x`, given `y = f(x)`. Piecewise-constant functions have derivative 0, and
    /// `abs` takes `sign(x)` (so 0 at 0): the one-sided conventions a Newton solver copes with.
    #[inline(always)]
    pub fn derivative(self, x: f64, y: f64) -> f64 {
        use Fn1::*;
        match self {
            Neg => -1.0,
            Not | Sign | Floor | Ceil => 0.0,
            Sqrt => 0.5 / y,
            Exp => y,
            Log => 1.0 / x,
            Log10 => 1.0 / (x * std::f64::consts::LN_10),
            Sin => x.cos(),
            Cos => -x.sin(),
            Tan => 1.0 + y * y,
            Asin => 1.0 / (1.0 - x * x).sqrt(),
            Acos => -1.0 / (1.0 - x * x).sqrt(),
            Atan => 1.0 / (1.0 + x * x),
            Sinh => x.cosh(),
            Cosh => x.sinh(),
            Tanh => 1.0 - y * y,
            Abs => sign(x),
        }
    }

    pub fn name(self) -> &'static str {
        use Fn1::*;
        match self {
            Neg => "neg",
            Not => "not",
            Sqrt => "sqrt",
            Exp => "exp",
            Log => "log",
            Log10 => "log10",
            Sin => "sin",
            Cos => "cos",
            Tan => "tan",
            Asin => "asin",
            Acos => "acos",
            Atan => "atan",
            Sinh => "sinh",
            Cosh => "cosh",
            Tanh => "tanh",
            Abs => "abs",
            Sign => "sign",
            Floor => "floor",
            Ceil => "ceil",
        }
    }
}

impl Fn2 {
    #[inline(always)]
    pub fn apply(self, a: f64, b: f64) -> f64 {
        use Fn2::*;
        match self {
            Add => a + b,
            Sub => a - b,
            Mul => a * b,
            Div => a / b,
            Pow => a.powf(b),
            Lt => truth(a < b),
            Le => truth(a <= b),
            Gt => truth(a > b),
            Ge => truth(a >= b),
            Eq => truth(a == b),
            Ne => truth(a != b),
            And => truth(a != 0.0 && b != 0.0),
            Or => truth(a != 0.0 || b != 0.0),
            Atan2 => a.atan2(b),
            Min => a.min(b),
            Max => a.max(b),
            Mod => a - (a / b).floor() * b,
            Rem => a - (a / b).trunc() * b,
        }
    }

    /// `(d f / d a, d f / d b)` at `(a, b)`, given `y = f(a, b)`; `db_zero` says that the tangent
    /// of `b` is zero, so that `a ^ b` with a constant exponent does not take `log(a)` of a
    /// negative base. `min` / `max` take the derivative of the argument they return (`a` at a tie).
    #[inline(always)]
    pub fn derivative(self, a: f64, b: f64, y: f64, db_zero: bool) -> (f64, f64) {
        use Fn2::*;
        match self {
            Add => (1.0, 1.0),
            Sub => (1.0, -1.0),
            Mul => (b, a),
            Div => (1.0 / b, -y / b),
            Pow => {
                let da = if b == 0.0 { 0.0 } else { b * a.powf(b - 1.0) };
                let db = if db_zero { 0.0 } else { y * a.ln() };
                (da, db)
            }
            Lt | Le | Gt | Ge | Eq | Ne | And | Or => (0.0, 0.0),
            Atan2 => {
                let r2 = a * a + b * b;
                (b / r2, -a / r2)
            }
            Min => if a <= b || b.is_nan() { (1.0, 0.0) } else { (0.0, 1.0) },
            Max => if a >= b || b.is_nan() { (1.0, 0.0) } else { (0.0, 1.0) },
            Mod => (1.0, -(a / b).floor()),
            Rem => (1.0, -(a / b).trunc()),
        }
    }

    pub fn is_commutative(self) -> bool {
        use Fn2::*;
        matches!(self, Add | Mul | Eq | Ne | And | Or | Min | Max)
    }

    pub fn name(self) -> &'static str {
        use Fn2::*;
        match self {
            Add => "add",
            Sub => "sub",
            Mul => "mul",
            Div => "div",
            Pow => "pow",
            Lt => "lt",
            Le => "le",
            Gt => "gt",
            Ge => "ge",
            Eq => "eq",
            Ne => "ne",
            And => "and",
            Or => "or",
            Atan2 => "atan2",
            Min => "min",
            Max => "max",
            Mod => "mod",
            Rem => "rem",
        }
    }
}

/// `x ^ n` for an integer constant `n`, by multiplications for the small powers (as the
/// native code of `x.powi(4)` is: `powi` with a run-time `n` is a library loop).
#[inline(always)]
pub fn powi(x: f64, n: i32) -> f64 {
    match n {
        2 => x * x,
        3 => x * x * x,
        4 => {
            let x2 = x * x;
            x2 * x2
        }
        -1 => 1.0 / x,
        -2 => 1.0 / (x * x),
        _ => x.powi(n),
    }
}

/// The meaning of a fused instruction (see [`Op::fusion`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fusion {
    pub inner: Fn2,
    pub outer: Fn2,
    pub swap: bool,
    pub dst: Reg,
    pub a: Reg,
    pub b: Reg,
    pub c: Reg,
}

/// One instruction. Inputs and outputs are not instructions: the tape copies the input slots
/// it reads into their registers before the first instruction and the output registers out
/// after the last (tight copy loops rather than one dispatch per slot). Registers are indices
/// checked when the tape is built, so the interpreter's indexing stays within a workspace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    Copy { dst: Reg, src: Reg },
    /// The hot arithmetic has its own instructions (one dispatch instead of two).
    Add { dst: Reg, a: Reg, b: Reg },
    Sub { dst: Reg, a: Reg, b: Reg },
    Mul { dst: Reg, a: Reg, b: Reg },
    Div { dst: Reg, a: Reg, b: Reg },
    /// Two arithmetic steps in one instruction, fused from adjacent instructions whose
    /// intermediate is used nowhere else (the commonest pairs of residual code; see
    /// [`Op::fusion`]). Each is its own instruction so that it costs one dispatch. Rounded as
    /// the two separate steps (not a fused multiply-add), so results do not change.
    /// `r[dst] = r[c] - r[a] * r[b]`.
    SubMul { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = r[c] - r[a] / r[b]`.
    SubDiv { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = r[c] - (r[a] - r[b])`.
    SubSub { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = (r[a] - r[b]) * r[c]`.
    MulSub { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = (r[a] * r[b]) * r[c]`.
    MulMul { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = (r[a] * r[b]) / r[c]`.
    DivMul { dst: Reg, a: Reg, b: Reg, c: Reg },
    /// `r[dst] = (r[a] * r[b]) + r[c]`.
    AddMul { dst: Reg, a: Reg, b: Reg, c: Reg },
    PowI { dst: Reg, a: Reg, n: i32 },
    /// The commonest functions of the vehicle models have their own instructions too, so that
    /// they cost one dispatch (through [`Op::Unary`] / [`Op::Binary`] they cost two: the
    /// instruction, then the function). [`Op::unary`] and [`Op::binary`] choose the encoding.
    Neg { dst: Reg, a: Reg },
    Sqrt { dst: Reg, a: Reg },
    Exp { dst: Reg, a: Reg },
    Abs { dst: Reg, a: Reg },
    Pow { dst: Reg, a: Reg, b: Reg },
    Min { dst: Reg, a: Reg, b: Reg },
    Max { dst: Reg, a: Reg, b: Reg },
    Unary { f: Fn1, dst: Reg, a: Reg },
    Binary { f: Fn2, dst: Reg, a: Reg, b: Reg },
    /// `r[dst] = r[args + k - 1]` for `k = round(r[index])` clamped to `1..=n`; an index outside
    /// (or NaN) sets [`super::EvalStatus::select_out_of_range`].
    Select { dst: Reg, index: Reg, args: Reg, n: u32 },
    /// `r[dst] = tables[table].eval(r[args .. args + n])`.
    Table { dst: Reg, table: u32, args: Reg, n: u32 },
    Jump { target: Label },
    /// Jumps when `r[cond]` is 0 (false).
    JumpIfFalse { cond: Reg, target: Label },
    /// Loop iteration guard: `r[counter] += 1`; past [`super::LOOP_LIMIT`] iterations it sets
    /// [`super::EvalStatus::loop_limit`] and jumps to `exit`, so no loop runs forever.
    LoopGuard { counter: Reg, exit: Label },
    /// Start of a `for` loop: a zero or non-finite step sets [`super::EvalStatus::zero_step`]
    /// and jumps to `exit` (the loop would never end).
    ForCheck { step: Reg, exit: Label },
    /// Head of a `for` loop: jumps to `exit` once `var` has passed `stop` in the direction of
    /// `step` (the range is inclusive).
    ForTest { var: Reg, step: Reg, stop: Reg, exit: Label },
    /// A false `r[cond]` records the failed assertion `message` (evaluation goes on).
    Assert { cond: Reg, message: u32 },
    /// `r[dst] = r[a]` if `r[cond]` is nonzero (true), else `r[b]`: an `if` expression whose
    /// branches are registers already computed (one instruction instead of a jump, a copy, a
    /// jump and a copy). Both branches being plain registers, nothing is evaluated that the
    /// jumps would have skipped.
    IfSelect { dst: Reg, cond: Reg, a: Reg, b: Reg },
    /// The last instruction of every tape (only there): the interpreter stops on it, so it
    /// fetches instructions without checking the program counter against the tape's length.
    End,
}

impl Op {
    /// The register this instruction writes, if any.
    pub fn written(&self) -> Option<Reg> {
        let mut op = *self;
        op.written_mut().copied()
    }

    /// The register this instruction writes, to retarget it (the compiler's copy coalescing).
    pub(crate) fn written_mut(&mut self) -> Option<&mut Reg> {
        use Op::*;
        match self {
            Copy { dst, .. }
            | Add { dst, .. }
            | Sub { dst, .. }
            | Mul { dst, .. }
            | Div { dst, .. }
            | SubMul { dst, .. }
            | SubDiv { dst, .. }
            | SubSub { dst, .. }
            | MulSub { dst, .. }
            | MulMul { dst, .. }
            | DivMul { dst, .. }
            | AddMul { dst, .. }
            | PowI { dst, .. }
            | Neg { dst, .. }
            | Sqrt { dst, .. }
            | Exp { dst, .. }
            | Abs { dst, .. }
            | Pow { dst, .. }
            | Min { dst, .. }
            | Max { dst, .. }
            | Unary { dst, .. }
            | Binary { dst, .. }
            | Select { dst, .. }
            | Table { dst, .. }
            | IfSelect { dst, .. } => Some(dst),
            LoopGuard { counter, .. } => Some(counter),
            Jump { .. } | JumpIfFalse { .. } | ForCheck { .. } | ForTest { .. } | Assert { .. } | End => None,
        }
    }

    /// The instruction for `r[dst] = f(r[a])`: a dedicated one for the common functions.
    pub fn unary(f: Fn1, dst: Reg, a: Reg) -> Op {
        match f {
            Fn1::Neg => Op::Neg { dst, a },
            Fn1::Sqrt => Op::Sqrt { dst, a },
            Fn1::Exp => Op::Exp { dst, a },
            Fn1::Abs => Op::Abs { dst, a },
            _ => Op::Unary { f, dst, a },
        }
    }

    /// The instruction for `r[dst] = f(r[a], r[b])`: a dedicated one for arithmetic and the
    /// common functions.
    pub fn binary(f: Fn2, dst: Reg, a: Reg, b: Reg) -> Op {
        match f {
            Fn2::Add => Op::Add { dst, a, b },
            Fn2::Sub => Op::Sub { dst, a, b },
            Fn2::Mul => Op::Mul { dst, a, b },
            Fn2::Div => Op::Div { dst, a, b },
            Fn2::Pow => Op::Pow { dst, a, b },
            Fn2::Min => Op::Min { dst, a, b },
            Fn2::Max => Op::Max { dst, a, b },
            _ => Op::Binary { f, dst, a, b },
        }
    }

    /// `(f, dst, a)` of a one-argument function, however encoded.
    pub fn as_unary(&self) -> Option<(Fn1, Reg, Reg)> {
        match *self {
            Op::Neg { dst, a } => Some((Fn1::Neg, dst, a)),
            Op::Sqrt { dst, a } => Some((Fn1::Sqrt, dst, a)),
            Op::Exp { dst, a } => Some((Fn1::Exp, dst, a)),
            Op::Abs { dst, a } => Some((Fn1::Abs, dst, a)),
            Op::Unary { f, dst, a } => Some((f, dst, a)),
            _ => None,
        }
    }

    /// `(f, dst, a, b)` of a two-argument function, however encoded (the arithmetic included).
    pub fn as_binary(&self) -> Option<(Fn2, Reg, Reg, Reg)> {
        match *self {
            Op::Pow { dst, a, b } => Some((Fn2::Pow, dst, a, b)),
            Op::Min { dst, a, b } => Some((Fn2::Min, dst, a, b)),
            Op::Max { dst, a, b } => Some((Fn2::Max, dst, a, b)),
            Op::Binary { f, dst, a, b } => Some((f, dst, a, b)),
            _ => self.arithmetic(),
        }
    }

    /// Calls `f` on each register whose value flows into the written register's value (the
    /// data dependences, for the sparsity pattern): not the `Select` index, which only chooses.
    pub fn for_each_data_input(&self, mut f: impl FnMut(Reg)) {
        use Op::*;
        match *self {
            Copy { src, .. } => f(src),
            Add { a, b, .. }
            | Sub { a, b, .. }
            | Mul { a, b, .. }
            | Div { a, b, .. }
            | Pow { a, b, .. }
            | Min { a, b, .. }
            | Max { a, b, .. }
            | Binary { a, b, .. }
            | IfSelect { a, b, .. } => {
                f(a);
                f(b)
            }
            SubMul { a, b, c, .. }
            | SubDiv { a, b, c, .. }
            | SubSub { a, b, c, .. }
            | MulSub { a, b, c, .. }
            | MulMul { a, b, c, .. }
            | DivMul { a, b, c, .. }
            | AddMul { a, b, c, .. } => [a, b, c].into_iter().for_each(f),
            PowI { a, .. } | Neg { a, .. } | Sqrt { a, .. } | Exp { a, .. } | Abs { a, .. } | Unary { a, .. } => f(a),
            Select { args, n, .. } | Table { args, n, .. } => (args..args + n).for_each(f),
            Jump { .. } | JumpIfFalse { .. } | LoopGuard { .. } | ForCheck { .. } | ForTest { .. } | Assert { .. } | End => {}
        }
    }

    /// Calls `f` on every register the instruction reads.
    pub fn for_each_read(&self, mut f: impl FnMut(Reg)) {
        use Op::*;
        self.for_each_data_input(&mut f);
        match *self {
            Select { index, .. } => f(index),
            JumpIfFalse { cond, .. } | Assert { cond, .. } | IfSelect { cond, .. } => f(cond),
            LoopGuard { counter, .. } => f(counter),
            ForCheck { step, .. } => f(step),
            ForTest { var, step, stop, .. } => [var, step, stop].into_iter().for_each(f),
            _ => {}
        }
    }

    /// Calls `f` on every register the instruction reads or writes.
    pub fn for_each_register(&self, mut f: impl FnMut(Reg)) {
        self.for_each_read(&mut f);
        self.written().into_iter().for_each(f);
    }

    /// What a fused instruction computes: `m = inner(a, b)`, then `outer(m, c)`, or `outer(c, m)`
    /// when `swap`.
    pub fn fusion(&self) -> Option<Fusion> {
        use Fn2::{Add, Div, Mul, Sub};
        let (inner, outer, swap, dst, a, b, c) = match *self {
            Op::SubMul { dst, a, b, c } => (Mul, Sub, true, dst, a, b, c),
            Op::SubDiv { dst, a, b, c } => (Div, Sub, true, dst, a, b, c),
            Op::SubSub { dst, a, b, c } => (Sub, Sub, true, dst, a, b, c),
            Op::MulSub { dst, a, b, c } => (Sub, Mul, false, dst, a, b, c),
            Op::MulMul { dst, a, b, c } => (Mul, Mul, false, dst, a, b, c),
            Op::DivMul { dst, a, b, c } => (Mul, Div, false, dst, a, b, c),
            Op::AddMul { dst, a, b, c } => (Mul, Add, false, dst, a, b, c),
            _ => return None,
        };
        Some(Fusion { inner, outer, swap, dst, a, b, c })
    }

    /// The fused instruction for `outer(inner(a, b), c)` (`outer(c, inner(a, b))` when `swap`),
    /// if there is one; commutative outer operations accept either order.
    pub fn fused(inner: Fn2, outer: Fn2, swap: bool, dst: Reg, a: Reg, b: Reg, c: Reg) -> Option<Op> {
        use Fn2::{Add, Div, Mul, Sub};
        Some(match (inner, outer, swap) {
            (Mul, Sub, true) => Op::SubMul { dst, a, b, c },
            (Div, Sub, true) => Op::SubDiv { dst, a, b, c },
            (Sub, Sub, true) => Op::SubSub { dst, a, b, c },
            (Sub, Mul, _) => Op::MulSub { dst, a, b, c },
            (Mul, Mul, _) => Op::MulMul { dst, a, b, c },
            (Mul, Div, false) => Op::DivMul { dst, a, b, c },
            (Mul, Add, _) => Op::AddMul { dst, a, b, c },
            _ => return None,
        })
    }

    /// `(f, dst, a, b)` of the four arithmetic instructions.
    pub fn arithmetic(&self) -> Option<(Fn2, Reg, Reg, Reg)> {
        match *self {
            Op::Add { dst, a, b } => Some((Fn2::Add, dst, a, b)),
            Op::Sub { dst, a, b } => Some((Fn2::Sub, dst, a, b)),
            Op::Mul { dst, a, b } => Some((Fn2::Mul, dst, a, b)),
            Op::Div { dst, a, b } => Some((Fn2::Div, dst, a, b)),
            _ => None,
        }
    }

    /// Whether the instruction may transfer control elsewhere than the next one.
    pub(crate) fn is_jump(&self) -> bool {
        use Op::*;
        matches!(self, Jump { .. } | JumpIfFalse { .. } | LoopGuard { .. } | ForCheck { .. } | ForTest { .. } | End)
    }

    /// Jump target, for relocation.
    pub(crate) fn target_mut(&mut self) -> Option<&mut Label> {
        use Op::*;
        match self {
            Jump { target } | JumpIfFalse { target, .. } => Some(target),
            LoopGuard { exit, .. } | ForCheck { exit, .. } | ForTest { exit, .. } => Some(exit),
            _ => None,
        }
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Op::*;
        match *self {
            Copy { dst, src } => write!(f, "r{dst} = r{src}"),
            Add { dst, a, b } => write!(f, "r{dst} = add r{a}, r{b}"),
            Sub { dst, a, b } => write!(f, "r{dst} = sub r{a}, r{b}"),
            Mul { dst, a, b } => write!(f, "r{dst} = mul r{a}, r{b}"),
            Div { dst, a, b } => write!(f, "r{dst} = div r{a}, r{b}"),
            SubMul { .. } | SubDiv { .. } | SubSub { .. } | MulSub { .. } | MulMul { .. } | DivMul { .. } | AddMul { .. } => {
                let Some(Fusion { inner, outer, swap, dst, a, b, c }) = self.fusion() else { return Ok(()) };
                if swap {
                    write!(f, "r{dst} = {} r{c}, ({} r{a}, r{b})", outer.name(), inner.name())
                } else {
                    write!(f, "r{dst} = {} ({} r{a}, r{b}), r{c}", outer.name(), inner.name())
                }
            }
            PowI { dst, a, n } => write!(f, "r{dst} = powi r{a}, {n}"),
            Neg { .. } | Sqrt { .. } | Exp { .. } | Abs { .. } | Unary { .. } => {
                let Some((func, dst, a)) = self.as_unary() else { return Ok(()) };
                write!(f, "r{dst} = {} r{a}", func.name())
            }
            Pow { .. } | Min { .. } | Max { .. } | Binary { .. } => {
                let Some((func, dst, a, b)) = self.as_binary() else { return Ok(()) };
                write!(f, "r{dst} = {} r{a}, r{b}", func.name())
            }
            Select { dst, index, args, n } => write!(f, "r{dst} = select r{index} of r{args}..r{}", args + n),
            Table { dst, table, args, n } => write!(f, "r{dst} = table{table}(r{args}..r{})", args + n),
            Jump { target } => write!(f, "jump {target}"),
            JumpIfFalse { cond, target } => write!(f, "jump {target} if not r{cond}"),
            LoopGuard { counter, exit } => write!(f, "count r{counter}, exit {exit} past limit"),
            ForCheck { step, exit } => write!(f, "check step r{step}, exit {exit} if zero"),
            ForTest { var, step, stop, exit } => write!(f, "jump {exit} if r{var} past r{stop} by step r{step}"),
            Assert { cond, message } => write!(f, "assert r{cond}, message {message}"),
            IfSelect { dst, cond, a, b } => write!(f, "r{dst} = if r{cond} then r{a} else r{b}"),
            End => write!(f, "end"),
        }
    }
}
