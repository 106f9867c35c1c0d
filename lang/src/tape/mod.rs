//! The evaluation engine: flat expressions compiled to a register tape.
//!
//! A [`Tape`] is a flat `Vec` of [`Op`]s over a register file of `f64`, run by a `match` loop
//! with a program counter. It reads an input slice laid out by the caller (through a
//! [`SlotMap`]: x, x', y, p, t and event flags wherever the caller wants them) and writes an
//! output slice. Evaluation allocates nothing: the registers live in a [`Workspace`] made once by
//! [`Tape::workspace`]. Evaluation never panics: run-time faults (a `Select` index out of range, a
//! `for` step of zero, a loop past [`LOOP_LIMIT`] iterations, a failed `assert`, slices too short)
//! are recorded in the returned [`EvalStatus`].
//!
//! # Semantics
//! - Booleans are 0.0 / 1.0; any nonzero value is true. `and` / `or` evaluate both operands
//!   (they are pure); `if` expressions and statements evaluate only the taken branch (jumps).
//! - `initial()` and `sample(start, period)` read flag slots ([`SlotMap::initial`],
//!   [`SlotMap::sample`]); `edge(b)` is `b and not b'` where `b'` is `b` with every variable read
//!   from its `pre` slot. `noEvent(e)` and `smooth(order, e)` are `e`.
//! - User functions are inlined at each call site (`tape/compile.rs` says why); recursion is a
//!   compile error.
//! - Algorithms: see [`compile_algorithm`].
//!
//! # Speed
//! The compiler hash-conses identical subtrees, folds constants, and then rewrites the code
//! with peephole passes that keep every value bit for bit: a copy of a temporary into the
//! register of an `if` or of a function result is merged into the instruction computing it; an
//! `if` expression over ready registers becomes one [`Op::IfSelect`]; a copy overwritten before
//! any read (a function output's reset) is dropped; adjacent arithmetic pairs with a
//! single-use intermediate become three-operand instructions (`c - a * b`, ...). The commonest
//! functions (neg, sqrt, exp, abs, pow, min, max) have their own instructions, so that every
//! instruction costs one dispatch. Inputs are copied into their registers before the first
//! instruction and outputs out after the last, outside the dispatch loop. The loop fetches
//! instructions and indexes registers and slots without bounds checks: [`Tape::validate`]
//! checks every index and jump target once when the tape is built, the tape ends with
//! [`Op::End`], and the entry points check the slices' and the workspace's sizes on every call.
//! On the benchmark model (`lang/benches/tape.rs`) an interpreted residual evaluation costs
//! about 3.5 times the hand-written Rust (4.6x before these passes); what remains is one
//! dispatch and a round trip through memory per instruction.
//!
//! # Native code
//! With the cargo feature `jit` (on by default) [`Tape::eval`] and [`Tape::eval_with_tangents`]
//! run native code made by Cranelift (`tape/native.rs`): one machine function per tape and
//! pass, compiled on the tape's 4th
//! evaluation (so that tapes run a few times do not pay for it; [`Tape::compile_native`]
//! compiles at once), shared by the tape's clones and callable from several threads. It gives
//! the interpreter's results bit for bit (same IEEE operations in the same order; library
//! functions, tables and `Select` through calls of the interpreter's own functions) and the
//! same [`EvalStatus`]; a tape it cannot translate stays interpreted. On the benchmark model it
//! runs at 1.05x the hand-written Rust, and the 8-lane tangent pass 1.6x faster than
//! interpreted. The environment variable `HYB_JIT=0` keeps every tape interpreted (for
//! comparison and debugging); [`Tape::eval_interpreted`] and
//! [`Tape::eval_with_tangents_interpreted`] always interpret. The single-direction pass
//! ([`Tape::eval_with_tangent`], [`Tape::jacobian`]) is interpreted.
//!
//! # Derivatives
//! [`Tape::eval_with_tangent`] runs forward-mode AD over the same instructions (one directional
//! derivative per run), [`Tape::eval_with_tangents`] [`LANES`] directions per run (the values
//! and each instruction's derivative factors computed once; lane by lane the same numbers bit for
//! bit); [`Tape::jacobian`] assembles dense Jacobian columns from single sweeps, and
//! [`Tape::dependencies`] gives the sparsity pattern (which input slots each output depends on).

mod compile;
mod eval;
#[cfg(feature = "jit")]
mod native;
mod op;
mod slots;

pub use compile::{compile_algorithm, compile_outputs, compile_residuals, AlgorithmTape};
pub use op::{Fn1, Fn2, Label, Op, Reg, Slot};
pub use slots::{SlotLayout, SlotMap};

use crate::tables::TableData;
use std::fmt;
use std::sync::Arc;

/// Iterations after which a `while` or `for` loop is stopped (with
/// [`EvalStatus::loop_limit`] set).
pub const LOOP_LIMIT: u32 = 1_000_000;

/// Directions computed together by [`Tape::eval_with_tangents`].
pub const LANES: usize = 8;

/// Why an expression could not be compiled.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TapeError {
    /// A leaf the [`SlotMap`] gives no slot for, e.g. `der(x)` or `time`.
    #[error("no input slot for {0}")]
    Unmapped(String),
    #[error("function `{0}` calls itself (recursion is not supported)")]
    Recursive(String),
    #[error("constant `{0}` is defined through itself")]
    CyclicBinding(String),
    #[error("{0} does not exist in the model")]
    Missing(String),
    #[error("`{name}` takes {expected} arguments, found {found}")]
    Arity { name: String, expected: usize, found: usize },
    #[error("{0} is not allowed here")]
    NotAllowed(String),
    #[error("the tape would need more than 2^32 registers or instructions")]
    TooLarge,
    /// A bug of the tape compiler, caught before the tape is used.
    #[error("internal error of the tape compiler: {0}")]
    Internal(String),
}

/// What went wrong during one evaluation; all clear ([`EvalStatus::is_ok`]) normally.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[must_use]
pub struct EvalStatus {
    flags: u8,
    /// Index into [`Tape::messages`] of the first failed assertion.
    assert: Option<u32>,
}

const SELECT_OUT_OF_RANGE: u8 = 1;
const ZERO_STEP: u8 = 2;
const LOOP_LIMIT_HIT: u8 = 4;
const ASSERT_FAILED: u8 = 8;
const BAD_LENGTH: u8 = 16;

impl EvalStatus {
    pub fn is_ok(self) -> bool {
        self.flags == 0
    }
    /// A `Select` index (e.g. `ratios[gear]`) was outside `1..=n` or NaN; the nearest end was used.
    pub fn select_out_of_range(self) -> bool {
        self.flags & SELECT_OUT_OF_RANGE != 0
    }
    /// A `for` loop had a step of zero (or a non-finite step); it was skipped.
    pub fn zero_step(self) -> bool {
        self.flags & ZERO_STEP != 0
    }
    /// A loop ran [`LOOP_LIMIT`] iterations and was stopped.
    pub fn loop_limit(self) -> bool {
        self.flags & LOOP_LIMIT_HIT != 0
    }
    /// The message index ([`Tape::messages`]) of the first failed `assert`.
    pub fn failed_assert(self) -> Option<usize> {
        self.assert.map(|m| m as usize)
    }
    /// An input, output, seed or tangent slice was shorter than the tape needs; nothing ran.
    pub fn bad_length(self) -> bool {
        self.flags & BAD_LENGTH != 0
    }

    /// Both statuses: every flag of either, the first failed assertion of `self` else `other`.
    pub fn combine(self, other: EvalStatus) -> EvalStatus {
        EvalStatus { flags: self.flags | other.flags, assert: self.assert.or(other.assert) }
    }

    fn set(&mut self, flag: u8) {
        self.flags |= flag;
    }

    fn assert_failed(&mut self, message: u32) {
        self.flags |= ASSERT_FAILED;
        self.assert.get_or_insert(message);
    }
}

/// A compiled tape. Cheap to share: the table data is behind an [`Arc`].
#[derive(Clone, Debug)]
pub struct Tape {
    /// Identifies the tape for its workspaces (clones share it: same constants).
    id: u64,
    ops: Vec<Op>,
    n_regs: usize,
    /// Registers holding constants, written into a workspace when it is first used with this tape.
    constants: Vec<(Reg, f64)>,
    /// Registers set from input slots before the run, in slot order.
    inputs: Vec<(Reg, Slot)>,
    /// Output slots copied from registers after the run.
    outputs: Vec<(Slot, Reg)>,
    /// 1 + the largest input slot read.
    n_inputs: usize,
    /// 1 + the largest output slot written.
    n_outputs: usize,
    /// The model's tables used by the tape, indexed by [`Op::Table::table`].
    tables: Arc<[TableData]>,
    /// Messages of the `assert`s, indexed by [`Op::Assert::message`].
    messages: Vec<String>,
    /// Sorted input slots each output slot depends on.
    dependencies: Vec<Vec<Slot>>,
    /// The native code of the values pass, made on demand (`tape/native.rs`); clones share it,
    /// so a tape's instructions are never changed after it is built.
    #[cfg(feature = "jit")]
    native: native::Native,
    /// Without the `jit` feature: nothing (kept so that the constructor is the same in both builds).
    #[cfg(not(feature = "jit"))]
    #[allow(dead_code)]
    native: (),
}

/// Registers for evaluating one [`Tape`]; make it with [`Tape::workspace`] and reuse it.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// The tape whose constants are in `values`.
    tape: u64,
    values: Vec<f64>,
    tangents: Vec<[f64; 1]>,
    /// The tangents of [`Tape::eval_with_tangents`], `LANES` per register.
    lanes: Vec<[f64; LANES]>,
    /// Seeds and output values of [`Tape::jacobian`].
    seeds: Vec<f64>,
    outputs: Vec<f64>,
}

impl Tape {
    /// A workspace sized for this tape, with its constants in place.
    pub fn workspace(&self) -> Workspace {
        let mut ws = Workspace {
            tape: self.id,
            values: vec![0.0; self.n_regs],
            tangents: vec![[0.0]; self.n_regs],
            lanes: vec![[0.0; LANES]; self.n_regs],
            seeds: vec![0.0; self.n_inputs],
            outputs: vec![0.0; self.n_outputs],
        };
        self.write_constants(&mut ws);
        ws
    }

    fn write_constants(&self, ws: &mut Workspace) {
        for &(r, c) in &self.constants {
            ws.values[r as usize] = c;
        }
        ws.tape = self.id;
    }

    /// The instructions (without the final [`Op::End`]).
    pub fn ops(&self) -> &[Op] {
        &self.ops[..self.ops.len().saturating_sub(1)]
    }

    /// Length the input slice must have at least.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// Length the output slice must have at least.
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    pub fn n_registers(&self) -> usize {
        self.n_regs
    }

    /// Messages of the `assert`s ([`EvalStatus::failed_assert`] indexes them).
    pub fn messages(&self) -> &[String] {
        &self.messages
    }

    /// Every input slot the tape reads, by data or by control (conditions, loop bounds).
    pub fn input_slots(&self) -> impl Iterator<Item = Slot> + '_ {
        self.inputs.iter().map(|&(_, slot)| slot)
    }

    /// The input slots output `output` depends on (sorted; empty for a constant or an unknown
    /// output). A conservative structural pattern: the union over all branches.
    pub fn dependencies(&self, output: Slot) -> &[Slot] {
        self.dependencies.get(output as usize).map_or(&[], |d| d.as_slice())
    }

    /// Checks that every register index is inside the register file: the interpreter relies
    /// on it to index registers without bounds checks. A failure is a compiler bug, reported
    /// as an error rather than risked.
    ///
    /// Also checked, for the same reason: the last instruction is [`Op::End`] and the only one
    /// (so fetching never runs past the tape), every jump target is an instruction, every input
    /// slot is below [`Tape::n_inputs`] and every output slot below [`Tape::n_outputs`].
    fn validate(&self) -> Result<(), TapeError> {
        let internal = |what: &str| Err(TapeError::Internal(what.into()));
        let mut ok = true;
        let mut check = |r: Reg| ok &= (r as usize) < self.n_regs;
        self.ops.iter().for_each(|op| op.for_each_register(&mut check));
        self.inputs.iter().for_each(|&(r, _)| check(r));
        self.outputs.iter().for_each(|&(_, r)| check(r));
        self.constants.iter().for_each(|&(r, _)| check(r));
        if !ok {
            return internal("register index outside the register file");
        }
        let ends = self.ops.iter().filter(|op| matches!(op, Op::End)).count();
        if ends != 1 || !matches!(self.ops.last(), Some(Op::End)) {
            return internal("the tape does not end with its only end instruction");
        }
        if self.ops.iter().any(|op| op.clone().target_mut().is_some_and(|t| *t as usize >= self.ops.len())) {
            return internal("jump target outside the tape");
        }
        let slots_ok = self.inputs.iter().all(|&(_, s)| (s as usize) < self.n_inputs) && self.outputs.iter().all(|&(s, _)| (s as usize) < self.n_outputs);
        if !slots_ok {
            return internal("input or output slot outside the slices");
        }
        Ok(())
    }

    /// Compiles the tape to native code now rather than on its first evaluations (see
    /// `tape/native.rs`); true when [`Tape::eval`] runs native code from now on, false when it
    /// interprets (the `jit` feature off, `HYB_JIT=0`, or an instruction the translator does not
    /// handle).
    pub fn compile_native(&self) -> bool {
        #[cfg(feature = "jit")]
        return self.native.compiled(self).is_some();
        #[cfg(not(feature = "jit"))]
        false
    }

    /// [`Tape::compile_native`] for the tangent pass of [`Tape::eval_with_tangents`].
    pub fn compile_native_tangents(&self) -> bool {
        #[cfg(feature = "jit")]
        return self.native.lanes_compiled(self).is_some();
        #[cfg(not(feature = "jit"))]
        false
    }

    /// One instruction per line, with the constants first.
    pub fn describe(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Tape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "tape: {} instructions, {} registers, {} inputs, {} outputs",
            self.ops.len(),
            self.n_regs,
            self.n_inputs,
            self.n_outputs
        )?;
        for &(r, c) in &self.constants {
            writeln!(f, "  const r{r} = {c:?}")?;
        }
        for &(r, slot) in &self.inputs {
            writeln!(f, "  input r{r} = in[{slot}]")?;
        }
        for (pc, op) in self.ops().iter().enumerate() {
            writeln!(f, "{pc:5}: {op}")?;
        }
        for &(slot, r) in &self.outputs {
            writeln!(f, "  output out[{slot}] = r{r}")?;
        }
        for (k, m) in self.messages.iter().enumerate() {
            writeln!(f, "  message {k}: {m:?}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flat::{BinaryOp, Expr, FlatModel, VarId};

    /// `x * y + x` over slots 0 and 1: a tape with a register file, inputs, an output and `End`.
    fn small_tape() -> Tape {
        let (x, y) = (Expr::Var(VarId(0)), Expr::Var(VarId(1)));
        let e = Expr::binary(BinaryOp::Add, Expr::binary(BinaryOp::Mul, x.clone(), y), x);
        let slots = SlotLayout::new().with_vars(0, [VarId(0), VarId(1)]);
        compile_outputs(&[e], &slots, &FlatModel::default()).expect("compiles")
    }

    /// The interpreter's unchecked accesses rely on `validate`: each broken invariant is refused.
    #[test]
    fn validation_refuses_what_the_interpreter_may_not_meet() {
        let tape = small_tape();
        assert!(tape.validate().is_ok());
        assert!(matches!(tape.ops.last(), Some(Op::End)));
        let refused = |change: &dyn Fn(&mut Tape)| {
            let mut t = tape.clone();
            change(&mut t);
            matches!(t.validate(), Err(TapeError::Internal(_)))
        };
        assert!(refused(&|t| {
            t.ops.pop();
        }));
        assert!(refused(&|t| t.ops.insert(0, Op::End)));
        assert!(refused(&|t| t.ops.insert(0, Op::Jump { target: 99 })));
        assert!(refused(&|t| t.ops.insert(0, Op::Copy { dst: t.n_regs as Reg, src: 0 })));
        assert!(refused(&|t| t.inputs.push((0, t.n_inputs as Slot))));
        assert!(refused(&|t| t.outputs.push((t.n_outputs as Slot, 0))));
        assert!(refused(&|t| t.constants.push((t.n_regs as Reg, 1.0))));
        // A workspace of another tape's size is refused at run time, not read out of bounds.
        let other = compile_outputs(&[Expr::Const(1.0)], &SlotLayout::new(), &FlatModel::default()).expect("compiles");
        let mut ws = other.workspace();
        let mut out = [0.0];
        assert!(tape.eval(&[2.0, 3.0], &mut out, &mut ws).bad_length());
        let mut ws = tape.workspace();
        assert!(tape.eval(&[2.0, 3.0], &mut out, &mut ws).is_ok());
        assert_eq!(out[0], 2.0 * 3.0 + 2.0);
    }
}
