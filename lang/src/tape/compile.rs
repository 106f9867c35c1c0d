//! From flat expressions, functions and algorithms to a [`Tape`].
//!
//! # Registers
//! Four kinds, all in one register file: constants (written once per workspace), input slots
//! (copied in before the first instruction, so each is shared by the whole tape),
//! temporaries (written once per pass: each instruction's result), and the mutable registers of
//! locals and of variables assigned by an algorithm.
//!
//! # Common subexpressions and constant folding
//! Every pure instruction is hash-consed on its operation and operand registers: an identical
//! subtree compiles to the register computed before. Because of jumps, a cached register is only
//! reused where it is sure to have been computed: entries made inside a branch, a loop body or an
//! inlined function body are dropped at its end (scopes with an undo log), entries reading a
//! mutable register are dropped when it is written, and before a loop every register the loop
//! writes is dropped (its value changes between iterations). Operations on constants are folded
//! with the same scalar functions the interpreter runs; an `if` with a constant condition
//! compiles only the taken branch.
//!
//! # Functions are inlined
//! Each call site gets its own copy of the body, with the function's locals in fresh registers.
//! Functions in these models are small (clamps, efficiency maps, a Newton step), so inlining
//! costs little code and buys a flat tape with no call stack: the interpreter stays one loop,
//! forward-mode AD and the sparsity analysis see through calls without a separate calling
//! convention, and arguments that the body never assigns are read straight from the caller's
//! registers without copies. Identical calls (same function, same argument registers) are
//! shared like any other pure subexpression. Recursion cannot be inlined and is rejected.

use super::op::{powi, Fn1, Fn2, Label, Op, Reg, Slot};
use super::slots::SlotMap;
use super::{Tape, TapeError};
use crate::flat::{Algorithm, BinaryOp, Builtin, Equation, Expr, FlatModel, Function, FunctionId, LocalId, Statement, Target, TableId, VarId, VarKind};
use crate::tables::TableData;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};

/// A tape whose `k`-th output is the `k`-th expression.
pub fn compile_outputs(exprs: &[Expr], slots: &dyn SlotMap, model: &FlatModel) -> Result<Tape, TapeError> {
    let mut c = Compiler::new(model, slots);
    for (k, e) in exprs.iter().enumerate() {
        let r = c.expr(e)?;
        c.outputs.push((k as Slot, r));
    }
    c.finish()
}

/// A tape whose `k`-th output is the residual `lhs - rhs` of the `k`-th equation.
pub fn compile_residuals(equations: &[Equation], slots: &dyn SlotMap, model: &FlatModel) -> Result<Tape, TapeError> {
    let mut c = Compiler::new(model, slots);
    for (k, eq) in equations.iter().enumerate() {
        let l = c.expr(&eq.lhs)?;
        let r = c.expr(&eq.rhs)?;
        let res = c.binary(Fn2::Sub, l, r);
        c.outputs.push((k as Slot, res));
    }
    c.finish()
}

/// A compiled algorithm section: output `k` is the final value of `assigned[k]`, and output
/// `assigned.len() + k` the value `reinit` gives `reinits[k]`.
#[derive(Clone, Debug)]
pub struct AlgorithmTape {
    pub tape: Tape,
    /// The model variables the algorithm assigns, in order of first assignment.
    pub assigned: Vec<VarId>,
    /// The variables of `reinit` statements, in order of first appearance.
    pub reinits: Vec<VarId>,
}

/// Compiles an algorithm section. Each evaluation starts the locals at zero (declared initial
/// values are assignments in the body), each assigned variable at its `pre` slot if mapped, else
/// its `var` slot if mapped, else zero (Modelica: discrete variables start from `pre(v)`), and
/// each `reinit` output at the variable's `var` slot (unchanged unless a `reinit` runs). A `when`
/// statement runs its first branch whose condition is true at this evaluation: deciding when an
/// event instant is (the `sample` and edge flags) is the caller's job.
pub fn compile_algorithm(algorithm: &Algorithm, slots: &dyn SlotMap, model: &FlatModel) -> Result<AlgorithmTape, TapeError> {
    let mut c = Compiler::new(model, slots);
    let mut assigned = Vec::new();
    let mut reinits = Vec::new();
    collect_var_targets(&algorithm.body, &mut assigned, &mut reinits);
    for &v in &assigned {
        let slot = slots.pre(v).or_else(|| slots.var(v));
        let init = match slot {
            Some(s) => c.load(s),
            None => c.constant(0.0),
        };
        let r = c.mutable_copy_of(init);
        c.var_regs.insert(v, r);
    }
    for &v in &reinits {
        let init = match slots.var(v) {
            Some(s) => c.load(s),
            None => c.constant(0.0),
        };
        let r = c.mutable_copy_of(init);
        c.reinit_regs.insert(v, r);
    }
    let zero = c.constant(0.0);
    c.frame.locals = (0..algorithm.locals.len()).map(|_| c.mutable_copy_of(zero)).collect();
    c.frame.in_function = false;
    c.statements(&algorithm.body)?;
    let returns = std::mem::take(&mut c.frame.returns);
    returns.into_iter().for_each(|at| c.patch(at));
    let finals = assigned.iter().map(|v| c.var_regs.get(v)).chain(reinits.iter().map(|v| c.reinit_regs.get(v)));
    let finals: Vec<Reg> = finals.flatten().copied().collect();
    for (k, src) in finals.into_iter().enumerate() {
        c.outputs.push((k as Slot, src));
    }
    Ok(AlgorithmTape { tape: c.finish()?, assigned, reinits })
}

/// Model variables assigned (`v := e`) and reinitialised, each in order of first appearance.
fn collect_var_targets(statements: &[Statement], assigned: &mut Vec<VarId>, reinits: &mut Vec<VarId>) {
    for s in statements {
        match s {
            Statement::Assign { target: Target::Var(v), .. } if !assigned.contains(v) => assigned.push(*v),
            Statement::Reinit { var, .. } if !reinits.contains(var) => reinits.push(*var),
            Statement::If { branches, otherwise, .. } => {
                branches.iter().for_each(|(_, body)| collect_var_targets(body, assigned, reinits));
                collect_var_targets(otherwise, assigned, reinits);
            }
            Statement::When { branches, .. } => branches.iter().for_each(|(_, body)| collect_var_targets(body, assigned, reinits)),
            Statement::For { body, .. } | Statement::While { body, .. } => collect_var_targets(body, assigned, reinits),
            _ => {}
        }
    }
}

/// Every target a block writes (assignments, `for` variables, reinits), recursively.
fn collect_writes(statements: &[Statement], out: &mut Vec<Write>) {
    for s in statements {
        match s {
            Statement::Assign { target, .. } => out.push(match target {
                Target::Var(v) => Write::Var(*v),
                Target::Local(l) => Write::Local(*l),
            }),
            Statement::Reinit { var, .. } => out.push(Write::Reinit(*var)),
            Statement::For { var, body, .. } => {
                out.push(Write::Local(*var));
                collect_writes(body, out);
            }
            Statement::While { body, .. } => collect_writes(body, out),
            Statement::If { branches, otherwise, .. } => {
                branches.iter().for_each(|(_, body)| collect_writes(body, out));
                collect_writes(otherwise, out);
            }
            Statement::When { branches, .. } => branches.iter().for_each(|(_, body)| collect_writes(body, out)),
            Statement::Assert { .. } | Statement::Break { .. } | Statement::Return { .. } => {}
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Write {
    Var(VarId),
    Local(LocalId),
    Reinit(VarId),
}

/// The key of a pure instruction for hash-consing.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Key {
    Unary(Fn1, Reg),
    Binary(Fn2, Reg, Reg),
    PowI(Reg, i32),
    Select(Reg, Vec<Reg>),
    Table(u32, Vec<Reg>),
    Call(FunctionId, Vec<Reg>),
}

impl Key {
    fn reads(&self, r: Reg) -> bool {
        match self {
            Key::Unary(_, a) | Key::PowI(a, _) => *a == r,
            Key::Binary(_, a, b) => *a == r || *b == r,
            Key::Select(i, args) => *i == r || args.contains(&r),
            Key::Table(_, args) | Key::Call(_, args) => args.contains(&r),
        }
    }
}

/// The function body or algorithm being compiled.
#[derive(Default)]
struct Frame {
    /// Register of each local.
    locals: Vec<Reg>,
    /// Exit jumps (`break`) to patch, per enclosing loop.
    loops: Vec<Vec<usize>>,
    /// `return` jumps to patch.
    returns: Vec<usize>,
    in_function: bool,
}

static NEXT_TAPE_ID: AtomicU64 = AtomicU64::new(1);

/// Largest `|n|` compiled as `powi` for a constant integer exponent.
const MAX_POWI: f64 = 64.0;

struct Compiler<'a> {
    model: &'a FlatModel,
    slots: &'a dyn SlotMap,
    /// Output slots and the registers they are copied from after the run.
    outputs: Vec<(Slot, Reg)>,
    code: Vec<Op>,
    n_regs: usize,
    constants: Vec<(Reg, f64)>,
    /// Value of each constant register (for folding).
    const_value: HashMap<Reg, f64>,
    /// Constant register by value bits.
    const_reg: HashMap<u64, Reg>,
    loads: HashMap<Slot, Reg>,
    cse: HashMap<Key, Reg>,
    /// Keys inserted into `cse`, for dropping a scope's entries at its end.
    cse_log: Vec<Key>,
    /// Registers of locals and assigned variables (written more than once).
    mutable: HashSet<Reg>,
    tables: Vec<TableData>,
    table_index: HashMap<TableId, u32>,
    messages: Vec<String>,
    /// Functions being inlined (to reject recursion).
    calls: Vec<FunctionId>,
    /// Constants whose bindings are being compiled (to reject cycles).
    bindings: Vec<VarId>,
    /// Inside `edge(...)`: variables read their `pre` slot.
    pre_mode: bool,
    frame: Frame,
    /// Registers of the model variables an algorithm assigns.
    var_regs: HashMap<VarId, Reg>,
    reinit_regs: HashMap<VarId, Reg>,
}

impl<'a> Compiler<'a> {
    fn new(model: &'a FlatModel, slots: &'a dyn SlotMap) -> Compiler<'a> {
        Compiler {
            model,
            slots,
            outputs: Vec::new(),
            code: Vec::new(),
            n_regs: 0,
            constants: Vec::new(),
            const_value: HashMap::new(),
            const_reg: HashMap::new(),
            loads: HashMap::new(),
            cse: HashMap::new(),
            cse_log: Vec::new(),
            mutable: HashSet::new(),
            tables: Vec::new(),
            table_index: HashMap::new(),
            messages: Vec::new(),
            calls: Vec::new(),
            bindings: Vec::new(),
            pre_mode: false,
            frame: Frame { in_function: false, ..Frame::default() },
            var_regs: HashMap::new(),
            reinit_regs: HashMap::new(),
        }
    }

    fn finish(self) -> Result<Tape, TapeError> {
        if self.n_regs > u32::MAX as usize || self.code.len() > u32::MAX as usize {
            return Err(TapeError::TooLarge);
        }
        // In slot order, so that the copy reads the input slice front to back.
        let mut inputs: Vec<(Reg, Slot)> = self.loads.into_iter().map(|(slot, r)| (r, slot)).collect();
        inputs.sort_by_key(|&(_, slot)| slot);
        let n_inputs = inputs.last().map_or(0, |&(_, slot)| slot as usize + 1);
        let n_outputs = self.outputs.iter().map(|&(slot, _)| slot as usize + 1).max().unwrap_or(0);
        let mut ops = optimize(self.code, &self.outputs, &self.mutable, self.n_regs);
        let dependencies = dependencies(&ops, &inputs, &self.outputs, self.n_regs, n_outputs);
        ops.push(Op::End);
        let tape = Tape {
            id: NEXT_TAPE_ID.fetch_add(1, Ordering::Relaxed),
            ops,
            n_regs: self.n_regs,
            constants: self.constants,
            inputs,
            outputs: self.outputs,
            n_inputs,
            n_outputs,
            tables: self.tables.into(),
            messages: self.messages,
            dependencies,
            native: Default::default(),
        };
        tape.validate()?;
        Ok(tape)
    }

    fn emit(&mut self, op: Op) -> usize {
        self.code.push(op);
        self.code.len() - 1
    }

    /// Points the jump at `at` to the next instruction.
    fn patch(&mut self, at: usize) {
        let here = self.code.len() as Label;
        if let Some(t) = self.code.get_mut(at).and_then(Op::target_mut) {
            *t = here;
        }
    }

    fn fresh(&mut self) -> Reg {
        self.n_regs += 1;
        (self.n_regs - 1) as Reg
    }

    fn constant(&mut self, c: f64) -> Reg {
        if let Some(&r) = self.const_reg.get(&c.to_bits()) {
            return r;
        }
        let r = self.fresh();
        self.constants.push((r, c));
        self.const_value.insert(r, c);
        self.const_reg.insert(c.to_bits(), r);
        r
    }

    fn const_of(&self, r: Reg) -> Option<f64> {
        self.const_value.get(&r).copied()
    }

    fn load(&mut self, slot: Slot) -> Reg {
        if let Some(&r) = self.loads.get(&slot) {
            return r;
        }
        let r = self.fresh();
        self.loads.insert(slot, r);
        r
    }

    fn load_or(&mut self, slot: Option<Slot>, what: impl FnOnce() -> String) -> Result<Reg, TapeError> {
        slot.map(|s| self.load(s)).ok_or_else(|| TapeError::Unmapped(what()))
    }

    /// A new mutable register, set to `init` where the code is now.
    fn mutable_copy_of(&mut self, init: Reg) -> Reg {
        let r = self.fresh();
        self.mutable.insert(r);
        self.emit(Op::Copy { dst: r, src: init });
        r
    }

    /// `r[dst] = r[src]` for a mutable `dst`, forgetting what was cached about `dst`.
    fn write(&mut self, dst: Reg, src: Reg) {
        if dst != src {
            self.emit(Op::Copy { dst, src });
        }
        self.invalidate(dst);
    }

    fn invalidate(&mut self, r: Reg) {
        self.cse.retain(|k, v| *v != r && !k.reads(r));
    }

    fn scope(&self) -> usize {
        self.cse_log.len()
    }

    fn end_scope(&mut self, mark: usize) {
        for key in self.cse_log.drain(mark..) {
            self.cse.remove(&key);
        }
    }

    /// The register for `key`, built by `build` unless an identical instruction is in reach.
    fn cached(&mut self, key: Key, build: impl FnOnce(&mut Self) -> Result<Reg, TapeError>) -> Result<Reg, TapeError> {
        if let Some(&r) = self.cse.get(&key) {
            return Ok(r);
        }
        let r = build(self)?;
        self.cse.insert(key.clone(), r);
        self.cse_log.push(key);
        Ok(r)
    }

    fn unary(&mut self, f: Fn1, a: Reg) -> Reg {
        if let Some(x) = self.const_of(a) {
            return self.constant(f.apply(x));
        }
        let built = self.cached(Key::Unary(f, a), |c| {
            let dst = c.fresh();
            c.emit(Op::unary(f, dst, a));
            Ok(dst)
        });
        built.unwrap_or(a) // the builder cannot fail
    }

    fn binary(&mut self, f: Fn2, a: Reg, b: Reg) -> Reg {
        if f == Fn2::Pow {
            if let Some(n) = self.const_of(b).filter(|n| n.fract() == 0.0 && n.abs() <= MAX_POWI) {
                return self.powi(a, n as i32);
            }
        }
        if let (Some(x), Some(y)) = (self.const_of(a), self.const_of(b)) {
            return self.constant(f.apply(x, y));
        }
        // Identities that hold for every `f64`, NaN and signed zeros included (`x + 0` does
        // not: `-0 + 0` is `+0`).
        let positive_zero = |x: Option<f64>| x.map(f64::to_bits) == Some(0);
        match (f, self.const_of(a), self.const_of(b)) {
            (Fn2::Sub, _, b) if positive_zero(b) => return a,
            (Fn2::Mul | Fn2::Div, _, Some(1.0)) => return a,
            (Fn2::Mul, Some(1.0), _) => return b,
            _ => {}
        }
        let (a, b) = if f.is_commutative() && b < a { (b, a) } else { (a, b) };
        let built = self.cached(Key::Binary(f, a, b), |c| {
            let dst = c.fresh();
            c.emit(Op::binary(f, dst, a, b));
            Ok(dst)
        });
        built.unwrap_or(a) // the builder cannot fail
    }

    /// `a ^ n`; `x ^ 0` is 1 for every `x` (as `powf`), `x ^ 1` is `x`, `x ^ 2` is `x * x`.
    fn powi(&mut self, a: Reg, n: i32) -> Reg {
        if let Some(x) = self.const_of(a) {
            return self.constant(powi(x, n));
        }
        match n {
            0 => self.constant(1.0),
            1 => a,
            2 => self.binary(Fn2::Mul, a, a),
            _ => {
                let built = self.cached(Key::PowI(a, n), |c| {
                    let dst = c.fresh();
                    c.emit(Op::PowI { dst, a, n });
                    Ok(dst)
                });
                built.unwrap_or(a) // the builder cannot fail
            }
        }
    }

    /// `regs` in consecutive registers (for `Select` and `Table`): as they are when already
    /// consecutive, as new constants when all are constant, else copied.
    fn gather(&mut self, regs: &[Reg]) -> Reg {
        let first = regs.first().copied().unwrap_or(0);
        if regs.iter().zip(first..).all(|(&r, k)| r == k) {
            return first;
        }
        let values: Option<Vec<f64>> = regs.iter().map(|&r| self.const_of(r)).collect();
        let start = self.n_regs as Reg;
        for &r in regs {
            let dst = self.fresh();
            match values {
                // Not entered in `const_reg`: these registers belong to this block.
                Some(ref v) => self.constants.push((dst, v[(dst - start) as usize])),
                None => {
                    self.emit(Op::Copy { dst, src: r });
                }
            }
        }
        start
    }

    fn expr(&mut self, e: &Expr) -> Result<Reg, TapeError> {
        match e {
            Expr::Const(c) => Ok(self.constant(*c)),
            Expr::Bool(b) => Ok(self.constant(if *b { 1.0 } else { 0.0 })),
            Expr::Var(v) => self.var(*v),
            Expr::Local(l) => self.frame.locals.get(l.index()).copied().ok_or_else(|| TapeError::Missing(format!("local {l}"))),
            Expr::Time => self.load_or(self.slots.time(), || "time".into()),
            Expr::Der(v) => {
                if self.pre_mode {
                    return Err(TapeError::NotAllowed("der inside edge".into()));
                }
                let (slot, model) = (self.slots.der(*v), self.model);
                self.load_or(slot, || format!("der({})", var_name(model, *v)))
            }
            Expr::Pre(v) => {
                let (slot, model) = (self.slots.pre(*v), self.model);
                self.load_or(slot, || format!("pre({})", var_name(model, *v)))
            }
            Expr::Neg(x) => {
                let a = self.expr(x)?;
                Ok(self.unary(Fn1::Neg, a))
            }
            Expr::Not(x) => {
                let a = self.expr(x)?;
                Ok(self.unary(Fn1::Not, a))
            }
            Expr::Binary(op, x, y) => {
                let a = self.expr(x)?;
                let b = self.expr(y)?;
                Ok(self.binary(binary_fn(*op), a, b))
            }
            Expr::If(cond, then, otherwise) => self.if_expr(cond, then, otherwise),
            Expr::Builtin(b, args) => self.builtin(*b, args),
            Expr::Call(f, args) => self.call(*f, args),
            Expr::Table(t, args) => self.table(*t, args),
            Expr::Select { elements, index } => self.select(elements, index),
        }
    }

    fn var(&mut self, v: VarId) -> Result<Reg, TapeError> {
        if !self.pre_mode {
            if let Some(&r) = self.var_regs.get(&v) {
                return Ok(r);
            }
        }
        let slot = if self.pre_mode { self.slots.pre(v) } else { self.slots.var(v) };
        if let Some(s) = slot {
            return Ok(self.load(s));
        }
        let var = self.model.variables.get(v.index()).ok_or_else(|| TapeError::Missing(format!("variable {v}")))?;
        match (&var.kind, &var.binding) {
            (VarKind::Constant, Some(binding)) => {
                if self.bindings.contains(&v) {
                    return Err(TapeError::CyclicBinding(var.name.clone()));
                }
                // The binding is an expression of the model, not of the current function.
                self.bindings.push(v);
                let outer = std::mem::take(&mut self.frame);
                let r = self.expr(binding);
                self.frame = outer;
                self.bindings.pop();
                r
            }
            _ => Err(TapeError::Unmapped(if self.pre_mode { format!("pre({})", var.name) } else { var.name.clone() })),
        }
    }

    /// Only the taken branch runs: `r = cond ? then : otherwise` through jumps.
    fn if_expr(&mut self, cond: &Expr, then: &Expr, otherwise: &Expr) -> Result<Reg, TapeError> {
        let c = self.expr(cond)?;
        if let Some(c) = self.const_of(c) {
            return self.expr(if c != 0.0 { then } else { otherwise });
        }
        let dst = self.fresh();
        let to_else = self.emit(Op::JumpIfFalse { cond: c, target: Label::MAX });
        let mark = self.scope();
        let a = self.expr(then)?;
        self.emit(Op::Copy { dst, src: a });
        self.end_scope(mark);
        let to_end = self.emit(Op::Jump { target: Label::MAX });
        self.patch(to_else);
        let b = self.expr(otherwise)?;
        self.emit(Op::Copy { dst, src: b });
        self.end_scope(mark);
        self.patch(to_end);
        Ok(dst)
    }

    fn args(&mut self, args: &[Expr]) -> Result<Vec<Reg>, TapeError> {
        args.iter().map(|a| self.expr(a)).collect()
    }

    fn builtin(&mut self, b: Builtin, args: &[Expr]) -> Result<Reg, TapeError> {
        if args.len() != b.arity() {
            return Err(TapeError::Arity { name: b.name().into(), expected: b.arity(), found: args.len() });
        }
        use Builtin::*;
        let unary = match b {
            Sqrt => Some(Fn1::Sqrt),
            Exp => Some(Fn1::Exp),
            Log => Some(Fn1::Log),
            Log10 => Some(Fn1::Log10),
            Sin => Some(Fn1::Sin),
            Cos => Some(Fn1::Cos),
            Tan => Some(Fn1::Tan),
            Asin => Some(Fn1::Asin),
            Acos => Some(Fn1::Acos),
            Atan => Some(Fn1::Atan),
            Sinh => Some(Fn1::Sinh),
            Cosh => Some(Fn1::Cosh),
            Tanh => Some(Fn1::Tanh),
            Abs => Some(Fn1::Abs),
            Sign => Some(Fn1::Sign),
            Floor | Integer => Some(Fn1::Floor),
            Ceil => Some(Fn1::Ceil),
            _ => None,
        };
        if let Some(f) = unary {
            let a = self.expr(&args[0])?;
            return Ok(self.unary(f, a));
        }
        let binary = match b {
            Atan2 => Some(Fn2::Atan2),
            Min => Some(Fn2::Min),
            Max => Some(Fn2::Max),
            Mod => Some(Fn2::Mod),
            Rem => Some(Fn2::Rem),
            _ => None,
        };
        if let Some(f) = binary {
            let x = self.expr(&args[0])?;
            let y = self.expr(&args[1])?;
            return Ok(self.binary(f, x, y));
        }
        match b {
            Initial => self.load_or(self.slots.initial(), || "initial()".into()),
            Sample => {
                let (slot, model) = (self.slots.sample(&args[0], &args[1]), self.model);
                self.load_or(slot, || format!("sample({}, {})", model.expr_to_string(&args[0], &[]), model.expr_to_string(&args[1], &[])))
            }
            Edge => {
                let now = self.expr(&args[0])?;
                let outer = std::mem::replace(&mut self.pre_mode, true);
                let before = self.expr(&args[0]);
                self.pre_mode = outer;
                let not_before = self.unary(Fn1::Not, before?);
                Ok(self.binary(Fn2::And, now, not_before))
            }
            NoEvent => self.expr(&args[0]),
            Smooth => self.expr(&args[1]),
            _ => Err(TapeError::NotAllowed(format!("built-in `{}`", b.name()))),
        }
    }

    fn select(&mut self, elements: &[Expr], index: &Expr) -> Result<Reg, TapeError> {
        if elements.is_empty() {
            return Err(TapeError::NotAllowed("indexing an empty array".into()));
        }
        let i = self.expr(index)?;
        if let Some(k) = self.const_of(i).map(f64::round).filter(|k| *k >= 1.0 && *k <= elements.len() as f64) {
            // Elements are pure: the others need not be computed.
            return self.expr(&elements[k as usize - 1]);
        }
        let regs = self.args(elements)?;
        self.cached(Key::Select(i, regs.clone()), |c| {
            let args = c.gather(&regs);
            let dst = c.fresh();
            c.emit(Op::Select { dst, index: i, args, n: regs.len() as u32 });
            Ok(dst)
        })
    }

    fn table(&mut self, t: TableId, args: &[Expr]) -> Result<Reg, TapeError> {
        let table = self.model.tables.get(t.index()).ok_or_else(|| TapeError::Missing(format!("table {t}")))?;
        if args.len() != table.data.arity() {
            return Err(TapeError::Arity { name: table.name.clone(), expected: table.data.arity(), found: args.len() });
        }
        let regs = self.args(args)?;
        if let Some(values) = regs.iter().map(|&r| self.const_of(r)).collect::<Option<Vec<f64>>>() {
            return Ok(self.constant(table.data.eval(&values)));
        }
        let index = match self.table_index.get(&t) {
            Some(&k) => k,
            None => {
                self.tables.push(table.data.clone());
                let k = (self.tables.len() - 1) as u32;
                self.table_index.insert(t, k);
                k
            }
        };
        self.cached(Key::Table(index, regs.clone()), |c| {
            let args = c.gather(&regs);
            let dst = c.fresh();
            c.emit(Op::Table { dst, table: index, args, n: regs.len() as u32 });
            Ok(dst)
        })
    }

    fn call(&mut self, id: FunctionId, args: &[Expr]) -> Result<Reg, TapeError> {
        let model = self.model;
        let f = model.functions.get(id.index()).ok_or_else(|| TapeError::Missing(format!("function {id}")))?;
        if args.len() != f.n_inputs {
            return Err(TapeError::Arity { name: f.name.clone(), expected: f.n_inputs, found: args.len() });
        }
        if f.n_outputs == 0 || f.locals.len() < f.n_inputs + f.n_outputs {
            return Err(TapeError::NotAllowed(format!("calling `{}`, which has no output", f.name)));
        }
        if self.calls.contains(&id) {
            return Err(TapeError::Recursive(f.name.clone()));
        }
        let regs = self.args(args)?;
        self.cached(Key::Call(id, regs.clone()), |c| c.inline(id, f, &regs))
    }

    /// The body of `f` with its inputs bound to `args`; the first output's register.
    fn inline(&mut self, id: FunctionId, f: &Function, args: &[Reg]) -> Result<Reg, TapeError> {
        let mut writes = Vec::new();
        collect_writes(&f.body, &mut writes);
        let zero = self.constant(0.0);
        let mut locals = Vec::with_capacity(f.locals.len());
        for k in 0..f.locals.len() {
            let written = writes.contains(&Write::Local(LocalId(k as u32)));
            let r = match args.get(k) {
                Some(&arg) if !written => arg,
                Some(&arg) => self.mutable_copy_of(arg),
                // Outputs and body locals start at zero on every call.
                None => self.mutable_copy_of(zero),
            };
            locals.push(r);
        }
        let result = locals[f.n_inputs];
        let outer = std::mem::replace(&mut self.frame, Frame { locals, in_function: true, ..Frame::default() });
        self.calls.push(id);
        let mark = self.scope();
        let compiled = self.statements(&f.body);
        self.end_scope(mark);
        self.calls.pop();
        let frame = std::mem::replace(&mut self.frame, outer);
        compiled?;
        frame.returns.into_iter().for_each(|at| self.patch(at));
        Ok(result)
    }

    /// Compiles a block; statements after a `break` or `return` are unreachable and skipped.
    fn statements(&mut self, statements: &[Statement]) -> Result<(), TapeError> {
        for s in statements {
            self.statement(s)?;
            if matches!(s, Statement::Break { .. } | Statement::Return { .. }) {
                break;
            }
        }
        Ok(())
    }

    fn write_reg(&self, w: Write) -> Result<Reg, TapeError> {
        let found = match w {
            Write::Local(l) => self.frame.locals.get(l.index()).copied(),
            Write::Var(v) if !self.frame.in_function => self.var_regs.get(&v).copied(),
            Write::Reinit(v) if !self.frame.in_function => self.reinit_regs.get(&v).copied(),
            Write::Var(_) | Write::Reinit(_) => return Err(TapeError::NotAllowed("a function writing a model variable".into())),
        };
        found.ok_or_else(|| TapeError::Missing("assignment target".into()))
    }

    /// Forgets what was cached about every register `body` writes (before a loop: their values
    /// change from one iteration to the next).
    fn invalidate_writes(&mut self, body: &[Statement]) -> Result<(), TapeError> {
        let mut writes = Vec::new();
        collect_writes(body, &mut writes);
        for w in writes {
            let r = self.write_reg(w)?;
            self.invalidate(r);
        }
        Ok(())
    }

    fn statement(&mut self, s: &Statement) -> Result<(), TapeError> {
        match s {
            Statement::Assign { target, value, .. } => {
                let r = self.expr(value)?;
                let dst = self.write_reg(match target {
                    Target::Var(v) => Write::Var(*v),
                    Target::Local(l) => Write::Local(*l),
                })?;
                self.write(dst, r);
            }
            Statement::Reinit { var, value, .. } => {
                let r = self.expr(value)?;
                let dst = self.write_reg(Write::Reinit(*var))?;
                self.write(dst, r);
            }
            Statement::If { branches, otherwise, .. } => self.if_chain(branches, otherwise)?,
            Statement::When { branches, .. } => {
                if self.frame.in_function {
                    return Err(TapeError::NotAllowed("`when` in a function".into()));
                }
                self.if_chain(branches, &[])?
            }
            Statement::For { var, start, step, stop, body, .. } => self.for_loop(*var, start, step, stop, body)?,
            Statement::While { condition, body, .. } => self.while_loop(condition, body)?,
            Statement::Break { .. } => {
                let at = self.emit(Op::Jump { target: Label::MAX });
                match self.frame.loops.last_mut() {
                    Some(exits) => exits.push(at),
                    None => return Err(TapeError::NotAllowed("`break` outside a loop".into())),
                }
            }
            Statement::Return { .. } => {
                let at = self.emit(Op::Jump { target: Label::MAX });
                self.frame.returns.push(at);
            }
            Statement::Assert { condition, message, .. } => {
                let cond = self.expr(condition)?;
                if self.const_of(cond) != Some(1.0) {
                    self.messages.push(message.clone());
                    self.emit(Op::Assert { cond, message: (self.messages.len() - 1) as u32 });
                }
            }
        }
        Ok(())
    }

    /// `if c1 then b1 elseif c2 then b2 ... else otherwise`: the first true branch runs.
    fn if_chain(&mut self, branches: &[(Expr, Vec<Statement>)], otherwise: &[Statement]) -> Result<(), TapeError> {
        // Conditions after the first run only on the else path: they live in the chain's scope.
        let chain = self.scope();
        let mut to_end = Vec::new();
        let mut decided = false;
        for (condition, body) in branches {
            let c = self.expr(condition)?;
            match self.const_of(c) {
                Some(0.0) => continue,
                Some(_) => {
                    let mark = self.scope();
                    self.statements(body)?;
                    self.end_scope(mark);
                    decided = true;
                    break;
                }
                None => {}
            }
            let to_next = self.emit(Op::JumpIfFalse { cond: c, target: Label::MAX });
            let mark = self.scope();
            self.statements(body)?;
            self.end_scope(mark);
            to_end.push(self.emit(Op::Jump { target: Label::MAX }));
            self.patch(to_next);
        }
        if !decided {
            let mark = self.scope();
            self.statements(otherwise)?;
            self.end_scope(mark);
        }
        to_end.into_iter().for_each(|at| self.patch(at));
        self.end_scope(chain);
        Ok(())
    }

    /// A value that stays fixed through a loop: a mutable register is copied first.
    fn snapshot(&mut self, r: Reg) -> Reg {
        if self.mutable.contains(&r) {
            let t = self.fresh();
            self.emit(Op::Copy { dst: t, src: r });
            t
        } else {
            r
        }
    }

    /// `for var in start:step:stop` (inclusive); the range is evaluated once.
    fn for_loop(&mut self, var: LocalId, start: &Expr, step: &Expr, stop: &Expr, body: &[Statement]) -> Result<(), TapeError> {
        let first = self.expr(start)?;
        let step = self.expr(step)?;
        let stop = self.expr(stop)?;
        let first = self.snapshot(first);
        let step = self.snapshot(step);
        let stop = self.snapshot(stop);
        let var = self.write_reg(Write::Local(var))?;
        self.invalidate_writes(body)?;
        let check = self.emit(Op::ForCheck { step, exit: Label::MAX });
        self.write(var, first);
        let counter = self.loop_counter();
        let head = self.code.len() as Label;
        let test = self.emit(Op::ForTest { var, step, stop, exit: Label::MAX });
        let guard = self.emit(Op::LoopGuard { counter, exit: Label::MAX });
        self.frame.loops.push(Vec::new());
        let mark = self.scope();
        let compiled = self.statements(body);
        self.end_scope(mark);
        let exits = self.frame.loops.pop().unwrap_or_default();
        compiled?;
        self.emit(Op::Add { dst: var, a: var, b: step });
        self.emit(Op::Jump { target: head });
        for at in [check, test, guard].into_iter().chain(exits) {
            self.patch(at);
        }
        Ok(())
    }

    fn while_loop(&mut self, condition: &Expr, body: &[Statement]) -> Result<(), TapeError> {
        self.invalidate_writes(body)?;
        let counter = self.loop_counter();
        let head = self.code.len() as Label;
        // The condition runs before every iteration, so its cached values dominate the body.
        let mark = self.scope();
        let c = self.expr(condition)?;
        if self.const_of(c) == Some(0.0) {
            self.end_scope(mark);
            return Ok(());
        }
        let test = self.emit(Op::JumpIfFalse { cond: c, target: Label::MAX });
        let guard = self.emit(Op::LoopGuard { counter, exit: Label::MAX });
        self.frame.loops.push(Vec::new());
        let body_mark = self.scope();
        let compiled = self.statements(body);
        self.end_scope(body_mark);
        let exits = self.frame.loops.pop().unwrap_or_default();
        compiled?;
        self.emit(Op::Jump { target: head });
        self.end_scope(mark);
        for at in [test, guard].into_iter().chain(exits) {
            self.patch(at);
        }
        Ok(())
    }

    /// An iteration counter for [`Op::LoopGuard`], reset where the code is now.
    fn loop_counter(&mut self) -> Reg {
        let zero = self.constant(0.0);
        self.mutable_copy_of(zero)
    }
}

fn var_name(model: &FlatModel, v: VarId) -> String {
    model.variables.get(v.index()).map_or_else(|| v.to_string(), |x| x.name.clone())
}

fn binary_fn(op: BinaryOp) -> Fn2 {
    match op {
        BinaryOp::Add => Fn2::Add,
        BinaryOp::Sub => Fn2::Sub,
        BinaryOp::Mul => Fn2::Mul,
        BinaryOp::Div => Fn2::Div,
        BinaryOp::Pow => Fn2::Pow,
        BinaryOp::Lt => Fn2::Lt,
        BinaryOp::Le => Fn2::Le,
        BinaryOp::Gt => Fn2::Gt,
        BinaryOp::Ge => Fn2::Ge,
        BinaryOp::Eq => Fn2::Eq,
        BinaryOp::Ne => Fn2::Ne,
        BinaryOp::And => Fn2::And,
        BinaryOp::Or => Fn2::Or,
    }
}

/// How many jumps lead to each position (`ops.len() + 1` entries: a jump may target the end).
fn jump_counts(ops: &[Op]) -> Vec<u32> {
    let mut counts = vec![0u32; ops.len() + 1];
    for op in ops {
        if let Some(t) = op.clone().target_mut() {
            if let Some(n) = counts.get_mut(*t as usize) {
                *n += 1;
            }
        }
    }
    counts
}

/// How many instructions (and outputs) read each register.
fn read_counts(ops: &[Op], outputs: &[(Slot, Reg)], n_regs: usize) -> Vec<u32> {
    let mut reads = vec![0u32; n_regs];
    ops.iter().for_each(|op| op.for_each_read(|r| reads[r as usize] += 1));
    outputs.iter().for_each(|&(_, r)| reads[r as usize] += 1);
    reads
}

/// Rewrites `ops` front to back: at each position `rule` may replace the next `k` instructions
/// by `replacement` (`Some((replacement, k))`, an empty replacement deletes them). The rule sees
/// the jump counts, so it can refuse to merge across a jump target (a jump into the middle of
/// a merged group would skip its first part). Jump targets are relocated.
fn rewrite(ops: Vec<Op>, mut rule: impl FnMut(&[Op], usize, &[u32]) -> Option<(Option<Op>, usize)>) -> Vec<Op> {
    let targets = jump_counts(&ops);
    let mut out = Vec::with_capacity(ops.len());
    // Position of each old instruction in the new code, for the jump targets.
    let mut moved = vec![0 as Label; ops.len() + 1];
    let mut i = 0;
    while i < ops.len() {
        moved[i] = out.len() as Label;
        match rule(&ops, i, &targets) {
            Some((replacement, k)) if k >= 1 && i + k <= ops.len() => {
                for m in &mut moved[i..i + k] {
                    *m = out.len() as Label;
                }
                out.extend(replacement);
                i += k;
            }
            _ => {
                out.push(ops[i]);
                i += 1;
            }
        }
    }
    moved[ops.len()] = out.len() as Label;
    for op in &mut out {
        if let Some(t) = op.target_mut() {
            *t = moved.get(*t as usize).copied().unwrap_or(*t);
        }
    }
    out
}

/// The peephole passes, in order: copies into the instructions that compute their source,
/// `if` expressions over ready registers into [`Op::IfSelect`], dead copies away, arithmetic
/// pairs fused. Each keeps every value bit for bit (no reassociation, no fused multiply-add).
fn optimize(ops: Vec<Op>, outputs: &[(Slot, Reg)], mutable: &HashSet<Reg>, n_regs: usize) -> Vec<Op> {
    let ops = coalesce_copies(ops, outputs, mutable, n_regs);
    let ops = select_ifs(ops);
    let ops = drop_dead_copies(ops);
    fuse(ops, outputs, mutable, n_regs)
}

/// `m = f(...); d = m` becomes `d = f(...)` where `m` is a temporary written and read only
/// there (inlined functions and `if` branches end in such copies into their result register).
fn coalesce_copies(ops: Vec<Op>, outputs: &[(Slot, Reg)], mutable: &HashSet<Reg>, n_regs: usize) -> Vec<Op> {
    let reads = read_counts(&ops, outputs, n_regs);
    let mut writes = vec![0u32; n_regs];
    ops.iter().for_each(|op| op.written().into_iter().for_each(|r| writes[r as usize] += 1));
    rewrite(ops, |ops, i, targets| {
        let (first, Some(&Op::Copy { dst, src })) = (ops[i], ops.get(i + 1)) else { return None };
        let single = first.written() == Some(src) && writes[src as usize] == 1 && reads[src as usize] == 1 && !mutable.contains(&src);
        let mut reads_dst = false;
        first.for_each_read(|r| reads_dst |= r == dst);
        if !single || reads_dst || targets[i + 1] != 0 || matches!(first, Op::LoopGuard { .. }) {
            return None;
        }
        let mut merged = first;
        *merged.written_mut()? = dst;
        Some((Some(merged), 2))
    })
}

/// `if c then a else b` over registers already computed, compiled as `jump-if-false; d = a;
/// jump; d = b`, becomes one [`Op::IfSelect`]. Only where no other jump enters the pattern.
fn select_ifs(ops: Vec<Op>) -> Vec<Op> {
    rewrite(ops, |ops, i, targets| {
        let [Op::JumpIfFalse { cond, target }, Op::Copy { dst, src: a }, Op::Jump { target: end }, Op::Copy { dst: d2, src: b }] = *ops.get(i..i + 4)? else {
            return None;
        };
        let shape = target as usize == i + 3 && end as usize == i + 4 && dst == d2;
        let entered = targets[i + 1] != 0 || targets[i + 2] != 0 || targets[i + 3] != 1;
        (shape && !entered).then_some((Some(Op::IfSelect { dst, cond, a, b }), 4))
    })
}

/// A copy whose register is written again further on in the same straight-line code, with no
/// read and no jump between, is never seen (a function's output reset to zero before the body
/// assigns it): it is dropped.
fn drop_dead_copies(ops: Vec<Op>) -> Vec<Op> {
    /// How far to look ahead for the overwrite.
    const WINDOW: usize = 64;
    rewrite(ops, |ops, i, _| {
        let Op::Copy { dst, .. } = ops[i] else { return None };
        for later in ops.iter().skip(i + 1).take(WINDOW) {
            let mut read = false;
            later.for_each_read(|r| read |= r == dst);
            if read || later.is_jump() {
                return None;
            }
            if later.written() == Some(dst) {
                return Some((None, 1));
            }
        }
        None
    })
}

/// Peephole fusion of two adjacent arithmetic instructions into one fused instruction (see
/// [`Op::fusion`]), where the first one's result is a temporary read only by the second: one
/// dispatch instead of two for the `a - b * c`, `(a - b) * c` chains that residuals are made
/// of. Not across a jump target (a jump into the pair would skip its first half).
fn fuse(ops: Vec<Op>, outputs: &[(Slot, Reg)], mutable: &HashSet<Reg>, n_regs: usize) -> Vec<Op> {
    let reads = read_counts(&ops, outputs, n_regs);
    rewrite(ops, |ops, i, targets| {
        let next = ops.get(i + 1).filter(|_| targets[i + 1] == 0)?;
        let ((inner, m, a, b), (outer, dst, x, y)) = (ops[i].arithmetic()?, next.arithmetic()?);
        let (swap, c) = if x == m { (false, y) } else { (true, x) };
        let op = Op::fused(inner, outer, swap, dst, a, b, c).filter(|_| reads[m as usize] == 1 && !mutable.contains(&m) && (x == m) != (y == m))?;
        Some((Some(op), 2))
    })
}

/// For each output slot, the input slots its value can depend on: a flow-insensitive data-flow
/// fixpoint over the registers (the union over all paths; loops are covered by iterating until
/// nothing changes).
fn dependencies(ops: &[Op], inputs: &[(Reg, Slot)], outputs: &[(Slot, Reg)], n_regs: usize, n_outputs: usize) -> Vec<Vec<Slot>> {
    let mut deps: Vec<BTreeSet<Slot>> = vec![BTreeSet::new(); n_regs];
    for &(r, slot) in inputs {
        deps[r as usize].insert(slot);
    }
    let mut changed = true;
    while changed {
        changed = false;
        for op in ops {
            let Some(dst) = op.written() else { continue };
            let mut incoming = BTreeSet::new();
            op.for_each_data_input(|r| incoming.extend(deps[r as usize].iter().copied()));
            let set = &mut deps[dst as usize];
            let before = set.len();
            set.extend(incoming);
            changed |= set.len() != before;
        }
    }
    let mut result = vec![Vec::new(); n_outputs];
    for &(slot, r) in outputs {
        result[slot as usize] = deps[r as usize].iter().copied().collect();
    }
    result
}
