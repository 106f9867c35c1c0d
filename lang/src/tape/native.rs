//! Native code for a tape through Cranelift: the values pass ([`Tape::eval`]) as one machine
//! function per tape, bit for bit what the interpreter gives.
//!
//! # What is compiled, and how
//! Each register is a Cranelift variable, so the register allocator keeps values in machine
//! registers and the instructions become straight-line code between the tape's jumps (no
//! dispatch, no round trip through memory). Constants are immediates; inputs are loaded from the
//! input slice at the start and outputs stored at the end, as the interpreter copies them.
//! Arithmetic (`+ - * /`, the fused pairs as their two steps in the same order, small integer
//! powers as the same products as [`powi`]), `neg`, `sqrt`, `abs`, `floor`, `ceil`, comparisons,
//! `and`, `or`, `not` and the `if` select are Cranelift instructions: each is IEEE-exact, and
//! Cranelift neither reassociates nor fuses multiply-adds, so the results are the interpreter's.
//! Every other function (`exp`, `pow`, `log`, trigonometry, `atan2`, `min` / `max` with Rust's
//! NaN rule, `mod`, `rem`, `sign`, other powers), tables and `Select` are calls of small
//! `extern "C"` functions below that call exactly what the interpreter calls ([`Fn1::apply`],
//! [`Fn2::apply`], [`TableData::eval`]), so they give the same bits. Jumps, loop guards (with
//! [`LOOP_LIMIT`]), `for` checks, asserts and the status flags follow `eval.rs` case by case.
//!
//! A tape the translator does not handle (a `Select` over no registers, a table index outside
//! the tape's tables, slots too far for an address offset), or any failure inside Cranelift,
//! leaves the tape interpreted: native code is an optimization, never a new way to fail.
//!
//! # When
//! A tape is compiled on its [`COMPILE_AFTER`]-th evaluation (once, shared by every clone),
//! so that tapes evaluated only a few times (initialization, one-off sweeps) do not pay the
//! compile time; [`Tape::compile_native`] compiles at once. The environment variable
//! `HYB_JIT=0` (read once per process) keeps every tape interpreted, for comparison and
//! debugging; the cargo feature `jit` (on by default) builds this module at all.
//!
//! # Safety
//! The generated function reads `inputs[slot]` for the tape's input slots and writes
//! `outputs[slot]` for its output slots: [`Tape::validate`] checked them against
//! `n_inputs` / `n_outputs`, and the entry points check the slices' lengths before calling.
//! Registers are variables, not memory, so no register index is ever dereferenced. Table calls
//! point into the tape's own table slice (indices checked when compiling). The code is
//! finalized (immutable, executable) before it is handed out and the [`JITModule`] owning it
//! is only touched again when the last clone of the tape drops it: calling the code from
//! several threads at once is sound (it keeps no state; each call has its own status), hence
//! the `Send` / `Sync` of [`NativeCode`].

use super::op::{powi, Fn1, Fn2, Op};
use super::{EvalStatus, Tape, ASSERT_FAILED, LOOP_LIMIT, LOOP_LIMIT_HIT, SELECT_OUT_OF_RANGE, ZERO_STEP};
use crate::tables::TableData;
use cranelift_codegen::ir::condcodes::{FloatCC, IntCC};
use cranelift_codegen::ir::{types, AbiParam, Block, InstBuilder, MemFlagsData, SigRef, Signature, StackSlotData, StackSlotKind, Type, Value};
use cranelift_codegen::isa::OwnedTargetIsa;
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext, Variable};
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, Linkage, Module};
use std::fmt;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, OnceLock};

/// Evaluations of a tape by the interpreter before it is compiled to native code.
pub const COMPILE_AFTER: u32 = 4;

/// The status as the native code writes it: the interpreter's flags, and the message of the
/// first failed assertion (meaningful once `ASSERT_FAILED` is set).
#[repr(C)]
#[derive(Default)]
struct NativeStatus {
    flags: u32,
    assert: u32,
}

/// `fn(inputs, outputs, tables, status)`.
type Entry = unsafe extern "C" fn(*const f64, *mut f64, *const TableData, *mut NativeStatus);

/// A tape's machine code and the module that owns its memory.
pub(super) struct NativeCode {
    module: Option<JITModule>,
    entry: Entry,
}

// SAFETY: see the module docs: the code is immutable once finalized and keeps no state, and the
// module is used again only by `Drop`, which has the last reference.
unsafe impl Send for NativeCode {}
unsafe impl Sync for NativeCode {}

impl Drop for NativeCode {
    fn drop(&mut self) {
        if let Some(module) = self.module.take() {
            // SAFETY: `entry` is dropped with `self`; no clone of the tape can call it any more.
            unsafe { module.free_memory() };
        }
    }
}

impl NativeCode {
    /// Runs the code. The caller has checked `inputs.len() >= n_inputs` and
    /// `outputs.len() >= n_outputs` of the tape the code was made from, and passes its tables.
    pub(super) fn eval(&self, inputs: &[f64], outputs: &mut [f64], tables: &[TableData]) -> EvalStatus {
        let mut status = NativeStatus::default();
        // SAFETY: see the module docs (slots validated, lengths checked by the caller).
        unsafe { (self.entry)(inputs.as_ptr(), outputs.as_mut_ptr(), tables.as_ptr(), &mut status) };
        EvalStatus {
            flags: status.flags as u8,
            assert: (status.flags as u8 & ASSERT_FAILED != 0).then_some(status.assert),
        }
    }
}

/// The native code of a tape, made on demand; shared by the tape's clones (same instructions).
#[derive(Clone, Default)]
pub(super) struct Native(Arc<NativeSlot>);

#[derive(Default)]
struct NativeSlot {
    calls: AtomicU32,
    code: OnceLock<Option<NativeCode>>,
}

impl fmt::Debug for Native {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = match self.0.code.get() {
            None => "not compiled",
            Some(None) => "interpreted",
            Some(Some(_)) => "native",
        };
        f.write_str(state)
    }
}

impl Native {
    /// The code to run for this evaluation of `tape`, compiling it on the
    /// [`COMPILE_AFTER`]-th call; `None`: interpret.
    #[inline]
    pub(super) fn code(&self, tape: &Tape) -> Option<&NativeCode> {
        if let Some(code) = self.0.code.get() {
            return code.as_ref();
        }
        if self.0.calls.fetch_add(1, Ordering::Relaxed) + 1 < COMPILE_AFTER {
            return None;
        }
        self.compiled(tape)
    }

    /// The code of `tape`, compiled now if it was not yet.
    pub(super) fn compiled(&self, tape: &Tape) -> Option<&NativeCode> {
        self.0.code.get_or_init(|| if enabled() { compile(tape) } else { None }).as_ref()
    }
}

/// False when `HYB_JIT=0` (read once).
pub(super) fn enabled() -> bool {
    static ENABLED: OnceLock<bool> = OnceLock::new();
    *ENABLED.get_or_init(|| std::env::var("HYB_JIT").map_or(true, |v| v.trim() != "0"))
}

/// The host's instruction set, made once per process.
fn isa() -> Option<OwnedTargetIsa> {
    static ISA: OnceLock<Option<OwnedTargetIsa>> = OnceLock::new();
    ISA.get_or_init(|| {
        let mut flags = settings::builder();
        flags.set("opt_level", "speed").ok()?;
        flags.set("is_pic", "false").ok()?;
        cranelift_native::builder().ok()?.finish(settings::Flags::new(flags)).ok()
    })
    .clone()
}

/// Native code for `tape`, or `None` where it stays interpreted. Cranelift panics only on
/// misuse of its builder, i.e. a bug here; that too leaves the tape interpreted.
fn compile(tape: &Tape) -> Option<NativeCode> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compile_unchecked(tape))).ok().flatten()
}

fn compile_unchecked(tape: &Tape) -> Option<NativeCode> {
    if !supported(tape) {
        return None;
    }
    let isa = isa()?;
    let mut module = JITModule::new(JITBuilder::with_isa(isa, default_libcall_names()));
    let ptr = module.target_config().pointer_type();
    let mut ctx = module.make_context();
    ctx.func.signature.params.extend([AbiParam::new(ptr); 4]);
    let mut fctx = FunctionBuilderContext::new();
    {
        let mut b = FunctionBuilder::new(&mut ctx.func, &mut fctx);
        Translator::new(tape, &mut b, ptr, module.isa().default_call_conv()).run();
        b.seal_all_blocks();
        b.finalize(module.target_config());
    }
    let id = module.declare_function("tape", Linkage::Local, &ctx.func.signature).ok()?;
    module.define_function(id, &mut ctx).ok()?;
    module.clear_context(&mut ctx);
    module.finalize_definitions().ok()?;
    let code = module.get_finalized_function(id);
    // SAFETY: the function was built with the signature of `Entry` (four pointers, no result)
    // in the platform's C calling convention.
    let entry = unsafe { std::mem::transmute::<*const u8, Entry>(code) };
    Some(NativeCode { module: Some(module), entry })
}

/// Whether the translator handles every instruction of `tape`.
fn supported(tape: &Tape) -> bool {
    let offset_ok = |slot: u32| (slot as u64) * 8 < i32::MAX as u64;
    tape.inputs.iter().all(|&(_, s)| offset_ok(s))
        && tape.outputs.iter().all(|&(s, _)| offset_ok(s))
        && tape.ops.iter().all(|op| match *op {
            Op::Select { n, .. } => n > 0,
            Op::Table { table, n, .. } => (table as usize) < tape.tables.len() && n <= 1024,
            _ => true,
        })
}

/// The signatures of the helper calls.
struct Sigs {
    f1: SigRef,
    f2: SigRef,
    powi: SigRef,
    select: SigRef,
    table: SigRef,
    assert: SigRef,
}

struct Translator<'a, 'b> {
    tape: &'a Tape,
    b: &'a mut FunctionBuilder<'b>,
    ptr: Type,
    sigs: Sigs,
    /// The block starting at each instruction that begins one (jump targets, instructions
    /// after a jump).
    blocks: Vec<Option<Block>>,
    exit: Block,
    outputs: Value,
    tables: Value,
    status: Value,
}

fn var(r: u32) -> Variable {
    Variable::from_u32(r)
}

impl<'a, 'b> Translator<'a, 'b> {
    fn new(tape: &'a Tape, b: &'a mut FunctionBuilder<'b>, ptr: Type, call_conv: cranelift_codegen::isa::CallConv) -> Self {
        let sig = |params: &[Type], returns: &[Type]| {
            let mut s = Signature::new(call_conv);
            s.params.extend(params.iter().map(|&t| AbiParam::new(t)));
            s.returns.extend(returns.iter().map(|&t| AbiParam::new(t)));
            s
        };
        let f64t = types::F64;
        let sigs = Sigs {
            f1: b.import_signature(sig(&[f64t], &[f64t])),
            f2: b.import_signature(sig(&[f64t, f64t], &[f64t])),
            powi: b.import_signature(sig(&[f64t, types::I32], &[f64t])),
            select: b.import_signature(sig(&[f64t, types::I32, ptr], &[types::I32])),
            table: b.import_signature(sig(&[ptr, ptr, ptr], &[f64t])),
            assert: b.import_signature(sig(&[ptr, types::I32], &[])),
        };
        let n = tape.ops.len();
        let mut leader = vec![false; n + 1];
        leader[0] = true;
        for (pc, op) in tape.ops.iter().enumerate() {
            if let Some(t) = op.clone().target_mut() {
                leader[*t as usize] = true;
            }
            if op.is_jump() {
                leader[pc + 1] = true;
            }
        }
        let blocks = leader[..n].iter().map(|&l| l.then(|| b.create_block())).collect();
        let entry = b.create_block();
        b.append_block_params_for_function_params(entry);
        b.switch_to_block(entry);
        let params = b.block_params(entry).to_vec();
        let exit = b.create_block();
        let mut t = Translator { tape, b, ptr, sigs, blocks, exit, outputs: params[1], tables: params[2], status: params[3] };
        t.prologue(params[0]);
        t
    }

    /// Every register gets a value before the first instruction: constants, inputs, and 0.0
    /// for the rest (which the compiler writes before reading them).
    fn prologue(&mut self, inputs: Value) {
        let zero = self.b.ins().f64const(0.0);
        let mut initial = vec![zero; self.tape.n_regs];
        for &(r, c) in &self.tape.constants {
            initial[r as usize] = self.b.ins().f64const(c);
        }
        for &(r, slot) in &self.tape.inputs {
            initial[r as usize] = self.b.ins().load(types::F64, MemFlagsData::trusted(), inputs, slot as i32 * 8);
        }
        for (r, value) in initial.into_iter().enumerate() {
            let v = self.b.declare_var(types::F64);
            debug_assert_eq!(v, var(r as u32));
            self.b.def_var(v, value);
        }
    }

    fn get(&mut self, r: u32) -> Value {
        self.b.use_var(var(r))
    }

    fn set(&mut self, r: u32, value: Value) {
        self.b.def_var(var(r), value)
    }

    fn block(&self, pc: u32) -> Block {
        self.blocks[pc as usize].expect("every jump target and every instruction after a jump starts a block")
    }

    fn f64(&mut self, x: f64) -> Value {
        self.b.ins().f64const(x)
    }

    /// 1.0 where the `fcmp` result `c` is true, else 0.0.
    fn truth(&mut self, c: Value) -> Value {
        let (one, zero) = (self.f64(1.0), self.f64(0.0));
        self.b.ins().select(c, one, zero)
    }

    fn is_zero(&mut self, x: Value) -> Value {
        let zero = self.f64(0.0);
        self.b.ins().fcmp(FloatCC::Equal, x, zero)
    }

    fn is_nonzero(&mut self, x: Value) -> Value {
        let zero = self.f64(0.0);
        // `!=`: true for NaN, as Rust's.
        self.b.ins().fcmp(FloatCC::NotEqual, x, zero)
    }

    fn call(&mut self, sig: SigRef, f: usize, args: &[Value]) -> Option<Value> {
        let callee = self.b.ins().iconst(self.ptr, f as i64);
        let call = self.b.ins().call_indirect(sig, callee, args);
        self.b.inst_results(call).first().copied()
    }

    fn call_f1(&mut self, f: Fn1, x: Value) -> Value {
        let helper = fn1_helper(f) as usize;
        self.call(self.sigs.f1, helper, &[x]).expect("one result")
    }

    fn call_f2(&mut self, f: Fn2, x: Value, y: Value) -> Value {
        let helper = fn2_helper(f) as usize;
        self.call(self.sigs.f2, helper, &[x, y]).expect("one result")
    }

    fn set_flag(&mut self, flag: u8) {
        let flags = self.b.ins().load(types::I32, MemFlagsData::trusted(), self.status, 0);
        let flags = self.b.ins().bor_imm_u(flags, flag as i64);
        self.b.ins().store(MemFlagsData::trusted(), flags, self.status, 0);
    }

    /// `f(x)` as the interpreter's [`Fn1::apply`] computes it.
    fn unary(&mut self, f: Fn1, x: Value) -> Value {
        match f {
            Fn1::Neg => self.b.ins().fneg(x),
            Fn1::Sqrt => self.b.ins().sqrt(x),
            Fn1::Abs => self.b.ins().fabs(x),
            Fn1::Floor => self.b.ins().floor(x),
            Fn1::Ceil => self.b.ins().ceil(x),
            Fn1::Not => {
                let c = self.is_zero(x);
                self.truth(c)
            }
            _ => self.call_f1(f, x),
        }
    }

    /// `f(x, y)` as the interpreter's [`Fn2::apply`] computes it.
    fn binary(&mut self, f: Fn2, x: Value, y: Value) -> Value {
        let compare = |t: &mut Self, cc: FloatCC| {
            let c = t.b.ins().fcmp(cc, x, y);
            t.truth(c)
        };
        match f {
            Fn2::Add => self.b.ins().fadd(x, y),
            Fn2::Sub => self.b.ins().fsub(x, y),
            Fn2::Mul => self.b.ins().fmul(x, y),
            Fn2::Div => self.b.ins().fdiv(x, y),
            Fn2::Lt => compare(self, FloatCC::LessThan),
            Fn2::Le => compare(self, FloatCC::LessThanOrEqual),
            Fn2::Gt => compare(self, FloatCC::GreaterThan),
            Fn2::Ge => compare(self, FloatCC::GreaterThanOrEqual),
            Fn2::Eq => compare(self, FloatCC::Equal),
            Fn2::Ne => compare(self, FloatCC::NotEqual),
            Fn2::And | Fn2::Or => {
                let (a, b) = (self.is_nonzero(x), self.is_nonzero(y));
                let c = if f == Fn2::And { self.b.ins().band(a, b) } else { self.b.ins().bor(a, b) };
                self.truth(c)
            }
            _ => self.call_f2(f, x, y),
        }
    }

    /// [`powi`], step by step.
    fn powi(&mut self, x: Value, n: i32) -> Value {
        let mul = |t: &mut Self, a, b| t.b.ins().fmul(a, b);
        match n {
            2 => mul(self, x, x),
            3 => {
                let x2 = mul(self, x, x);
                mul(self, x2, x)
            }
            4 => {
                let x2 = mul(self, x, x);
                mul(self, x2, x2)
            }
            -1 => {
                let one = self.f64(1.0);
                self.b.ins().fdiv(one, x)
            }
            -2 => {
                let one = self.f64(1.0);
                let x2 = mul(self, x, x);
                self.b.ins().fdiv(one, x2)
            }
            _ => {
                let n = self.b.ins().iconst(types::I32, n as i64);
                self.call(self.sigs.powi, powi_helper as *const () as usize, &[x, n]).expect("one result")
            }
        }
    }

    /// Ends the current block with a jump to `pc`'s block if it starts one and control falls
    /// through to it.
    fn enter(&mut self, pc: usize, open: &mut bool) {
        if let Some(block) = self.blocks[pc] {
            if *open {
                self.b.ins().jump(block, &[]);
            }
            self.b.switch_to_block(block);
            *open = true;
        }
    }

    /// A cold block that sets `flag` and jumps to `exit`; control goes there when `cond` holds,
    /// else to the next instruction (`next`).
    fn branch_flagged(&mut self, cond: Value, flag: u8, exit: Block, next: Block) {
        let hit = self.b.create_block();
        self.b.set_cold_block(hit);
        self.b.ins().brif(cond, hit, &[], next, &[]);
        self.b.switch_to_block(hit);
        self.set_flag(flag);
        self.b.ins().jump(exit, &[]);
    }

    fn run(mut self) {
        let tape = self.tape;
        let mut open = true;
        for (pc, &op) in tape.ops.iter().enumerate() {
            self.enter(pc, &mut open);
            let next = self.blocks.get(pc + 1).copied().flatten();
            let next = || next;
            match op {
                Op::Copy { dst, src } => {
                    let x = self.get(src);
                    self.set(dst, x);
                }
                Op::Add { .. } | Op::Sub { .. } | Op::Mul { .. } | Op::Div { .. } => {
                    let Some((f, dst, a, b)) = op.arithmetic() else { unreachable!("arithmetic") };
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.binary(f, x, y);
                    self.set(dst, z);
                }
                Op::SubMul { .. } | Op::SubDiv { .. } | Op::SubSub { .. } | Op::MulSub { .. } | Op::MulMul { .. } | Op::DivMul { .. } | Op::AddMul { .. } => {
                    let Some(fusion) = op.fusion() else { unreachable!("fused") };
                    let (x, y, z) = (self.get(fusion.a), self.get(fusion.b), self.get(fusion.c));
                    let m = self.binary(fusion.inner, x, y);
                    let value = if fusion.swap { self.binary(fusion.outer, z, m) } else { self.binary(fusion.outer, m, z) };
                    self.set(fusion.dst, value);
                }
                Op::PowI { dst, a, n } => {
                    let x = self.get(a);
                    let y = self.powi(x, n);
                    self.set(dst, y);
                }
                Op::Neg { .. } | Op::Sqrt { .. } | Op::Exp { .. } | Op::Abs { .. } | Op::Unary { .. } => {
                    let Some((f, dst, a)) = op.as_unary() else { unreachable!("unary") };
                    let x = self.get(a);
                    let y = self.unary(f, x);
                    self.set(dst, y);
                }
                Op::Pow { .. } | Op::Min { .. } | Op::Max { .. } | Op::Binary { .. } => {
                    let Some((f, dst, a, b)) = op.as_binary() else { unreachable!("binary") };
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.binary(f, x, y);
                    self.set(dst, z);
                }
                Op::IfSelect { dst, cond, a, b } => {
                    let c = self.get(cond);
                    let c = self.is_nonzero(c);
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.b.ins().select(c, x, y);
                    self.set(dst, z);
                }
                Op::Select { dst, index, args, n } => {
                    let k = self.get(index);
                    let n_value = self.b.ins().iconst(types::I32, n as i64);
                    let status = self.status;
                    let chosen = self.call(self.sigs.select, select_helper as *const () as usize, &[k, n_value, status]).expect("one result");
                    let mut value = self.get(args);
                    for i in 1..n {
                        let is = self.b.ins().icmp_imm_u(IntCC::Equal, chosen, i as i64);
                        let candidate = self.get(args + i);
                        value = self.b.ins().select(is, candidate, value);
                    }
                    self.set(dst, value);
                }
                Op::Table { dst, table, args, n } => {
                    let slot = self.b.create_sized_stack_slot(StackSlotData::new(StackSlotKind::ExplicitSlot, n.max(1) * 8, 3));
                    for i in 0..n {
                        let x = self.get(args + i);
                        self.b.ins().stack_store(self.ptr, x, slot, (i * 8) as i32);
                    }
                    let x = self.b.ins().stack_addr(self.ptr, slot, 0);
                    let data = self.b.ins().iadd_imm_u(self.tables, (table as usize * size_of::<TableData>()) as i64);
                    let n_value = self.b.ins().iconst(self.ptr, n as i64);
                    let y = self.call(self.sigs.table, table_helper as *const () as usize, &[data, x, n_value]).expect("one result");
                    self.set(dst, y);
                }
                Op::Jump { target } => {
                    let block = self.block(target);
                    self.b.ins().jump(block, &[]);
                    open = false;
                }
                Op::JumpIfFalse { cond, target } => {
                    let c = self.get(cond);
                    let c = self.is_zero(c);
                    let (taken, next) = (self.block(target), next().expect("a block after a jump"));
                    self.b.ins().brif(c, taken, &[], next, &[]);
                    open = false;
                }
                Op::LoopGuard { counter, exit } => {
                    let x = self.get(counter);
                    let one = self.f64(1.0);
                    let count = self.b.ins().fadd(x, one);
                    self.set(counter, count);
                    let limit = self.f64(LOOP_LIMIT as f64);
                    let over = self.b.ins().fcmp(FloatCC::GreaterThan, count, limit);
                    let (exit, next) = (self.block(exit), next().expect("a block after a jump"));
                    self.branch_flagged(over, LOOP_LIMIT_HIT, exit, next);
                    open = false;
                }
                Op::ForCheck { step, exit } => {
                    let s = self.get(step);
                    let zero = self.is_zero(s);
                    let magnitude = self.b.ins().fabs(s);
                    let inf = self.f64(f64::INFINITY);
                    // `!s.is_finite()`, i.e. not `|s| < inf` (NaN included).
                    let not_finite = self.b.ins().fcmp(FloatCC::UnorderedOrGreaterThanOrEqual, magnitude, inf);
                    let bad = self.b.ins().bor(zero, not_finite);
                    let (exit, next) = (self.block(exit), next().expect("a block after a jump"));
                    self.branch_flagged(bad, ZERO_STEP, exit, next);
                    open = false;
                }
                Op::ForTest { var, step, stop, exit } => {
                    let (x, s, e) = (self.get(var), self.get(step), self.get(stop));
                    let x_nan = self.b.ins().fcmp(FloatCC::Unordered, x, x);
                    let e_nan = self.b.ins().fcmp(FloatCC::Unordered, e, e);
                    let zero = self.f64(0.0);
                    let up = self.b.ins().fcmp(FloatCC::GreaterThan, s, zero);
                    let above = self.b.ins().fcmp(FloatCC::GreaterThan, x, e);
                    let below = self.b.ins().fcmp(FloatCC::LessThan, x, e);
                    let beyond = self.b.ins().select(up, above, below);
                    let nan = self.b.ins().bor(x_nan, e_nan);
                    let past = self.b.ins().bor(nan, beyond);
                    let (exit, next) = (self.block(exit), next().expect("a block after a jump"));
                    self.b.ins().brif(past, exit, &[], next, &[]);
                    open = false;
                }
                Op::Assert { cond, message } => {
                    let c = self.get(cond);
                    let failed = self.is_zero(c);
                    let (fail, cont) = (self.b.create_block(), self.b.create_block());
                    self.b.set_cold_block(fail);
                    self.b.ins().brif(failed, fail, &[], cont, &[]);
                    self.b.switch_to_block(fail);
                    let message = self.b.ins().iconst(types::I32, message as i64);
                    let status = self.status;
                    self.call(self.sigs.assert, assert_helper as *const () as usize, &[status, message]);
                    self.b.ins().jump(cont, &[]);
                    self.b.switch_to_block(cont);
                }
                Op::End => {
                    self.b.ins().jump(self.exit, &[]);
                    open = false;
                }
            }
        }
        self.b.switch_to_block(self.exit);
        for &(slot, r) in &self.tape.outputs {
            let x = self.get(r);
            self.b.ins().store(MemFlagsData::trusted(), x, self.outputs, slot as i32 * 8);
        }
        self.b.ins().return_(&[]);
    }
}

/// The `extern "C"` function computing `f`: one per function, calling [`Fn1::apply`].
fn fn1_helper(f: Fn1) -> extern "C" fn(f64) -> f64 {
    macro_rules! helpers {
        ($($name:ident),*) => {
            match f {
                $(Fn1::$name => {
                    extern "C" fn helper(x: f64) -> f64 {
                        Fn1::$name.apply(x)
                    }
                    helper
                })*
            }
        };
    }
    helpers!(Neg, Not, Sqrt, Exp, Log, Log10, Sin, Cos, Tan, Asin, Acos, Atan, Sinh, Cosh, Tanh, Abs, Sign, Floor, Ceil)
}

/// The `extern "C"` function computing `f`: one per function, calling [`Fn2::apply`].
fn fn2_helper(f: Fn2) -> extern "C" fn(f64, f64) -> f64 {
    macro_rules! helpers {
        ($($name:ident),*) => {
            match f {
                $(Fn2::$name => {
                    extern "C" fn helper(x: f64, y: f64) -> f64 {
                        Fn2::$name.apply(x, y)
                    }
                    helper
                })*
            }
        };
    }
    helpers!(Add, Sub, Mul, Div, Pow, Lt, Le, Gt, Ge, Eq, Ne, And, Or, Atan2, Min, Max, Mod, Rem)
}

extern "C" fn powi_helper(x: f64, n: i32) -> f64 {
    powi(x, n)
}

/// The register offset `Select` reads (as `eval.rs` chooses it), flagging an index out of range.
extern "C" fn select_helper(x: f64, n: u32, status: *mut NativeStatus) -> u32 {
    let k = x.round();
    if k >= 1.0 && k <= n as f64 {
        k as u32 - 1
    } else {
        // SAFETY: the native code passes its own status pointer, valid for the call.
        unsafe { (*status).flags |= SELECT_OUT_OF_RANGE as u32 };
        if k > n as f64 { n.saturating_sub(1) } else { 0 }
    }
}

/// `table.eval(args[..n])`.
extern "C" fn table_helper(table: *const TableData, args: *const f64, n: usize) -> f64 {
    // SAFETY: `table` points into the tape's tables (index checked by `supported`), `args` at
    // the `n` values the native code stored on its stack.
    unsafe { (*table).eval(std::slice::from_raw_parts(args, n)) }
}

/// Records a failed assertion: the first message is kept, as `EvalStatus::assert_failed` does.
extern "C" fn assert_helper(status: *mut NativeStatus, message: u32) {
    // SAFETY: the native code passes its own status pointer, valid for the call.
    let status = unsafe { &mut *status };
    if status.flags & ASSERT_FAILED as u32 == 0 {
        status.assert = message;
    }
    status.flags |= ASSERT_FAILED as u32;
}
