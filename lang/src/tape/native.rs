//! Native code for a tape through Cranelift: the values pass ([`Tape::eval`]) and the
//! [`LANES`] tangent pass ([`Tape::eval_with_tangents`], the Jacobian's) as one machine function
//! each per tape, bit for bit what the interpreter gives.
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
//! The tangent pass keeps two lanes per SIMD value (`F64X2`, four per register) and follows
//! `eval.rs`'s rules lane by lane: `chain(t, d)` (0 for a zero tangent) as the product masked
//! with `t != 0`, the same derivative factors (inline for the arithmetic, else the
//! interpreter's [`Fn1::derivative`] / [`Fn2::derivative`] by call, skipped where every lane is
//! zero as the interpreter skips them), tables through the interpreter's own tangent code. NaN
//! lanes may differ in sign or payload only (Rust leaves those unspecified; the two sides may
//! order a commutative operation's operands differently). `eval_with_tangent` (one direction)
//! and `jacobian` stay interpreted.
//!
//! A tape the translator does not handle (a `Select` over no registers, a table index outside
//! the tape's tables, slots too far for an address offset), or any failure inside Cranelift,
//! leaves the tape interpreted: native code is an optimization, never a new way to fail.
//!
//! # When
//! A tape is compiled on its [`COMPILE_AFTER`]-th evaluation (once, shared by every clone; the
//! tangent pass on its own count), so that tapes evaluated only a few times (initialization,
//! one-off sweeps) do not pay the compile time; [`Tape::compile_native`] and
//! [`Tape::compile_native_tangents`] compile at once. The environment variable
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
use super::{EvalStatus, Tape, ASSERT_FAILED, LANES, LOOP_LIMIT, LOOP_LIMIT_HIT, SELECT_OUT_OF_RANGE, ZERO_STEP};
use crate::tables::TableData;
use cranelift_codegen::ir::condcodes::{FloatCC, IntCC};
use cranelift_codegen::ir::{types, AbiParam, Block, BlockArg, Endianness, InstBuilder, MemFlagsData, SigRef, Signature, StackSlotData, StackSlotKind, Type, Value};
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

/// `fn(inputs, seeds, outputs, tangents, tables, status)`; the seeds and tangents (`LANES`
/// per slot) are null for the values pass.
type Entry = unsafe extern "C" fn(*const f64, *const [f64; LANES], *mut f64, *mut [f64; LANES], *const TableData, *mut NativeStatus);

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
        unsafe { (self.entry)(inputs.as_ptr(), std::ptr::null(), outputs.as_mut_ptr(), std::ptr::null_mut(), tables.as_ptr(), &mut status) };
        status.into()
    }

    /// Runs the code of the tangent pass; the caller has checked the lengths as for
    /// [`NativeCode::eval`], and `seeds` / `tangents` like `inputs` / `outputs`.
    pub(super) fn eval_with_tangents(&self, inputs: &[f64], seeds: &[[f64; LANES]], outputs: &mut [f64], tangents: &mut [[f64; LANES]], tables: &[TableData]) -> EvalStatus {
        let mut status = NativeStatus::default();
        // SAFETY: see the module docs (slots validated, lengths checked by the caller).
        unsafe { (self.entry)(inputs.as_ptr(), seeds.as_ptr(), outputs.as_mut_ptr(), tangents.as_mut_ptr(), tables.as_ptr(), &mut status) };
        status.into()
    }
}

impl From<NativeStatus> for EvalStatus {
    fn from(status: NativeStatus) -> EvalStatus {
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
    /// The same for the `LANES` tangent pass ([`Tape::eval_with_tangents`]).
    lane_calls: AtomicU32,
    lane_code: OnceLock<Option<NativeCode>>,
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
        self.0.code.get_or_init(|| if enabled() { compile(tape, 0) } else { None }).as_ref()
    }

    /// [`Native::code`] for the tangent pass of [`Tape::eval_with_tangents`].
    #[inline]
    pub(super) fn lane_code(&self, tape: &Tape) -> Option<&NativeCode> {
        if let Some(code) = self.0.lane_code.get() {
            return code.as_ref();
        }
        if self.0.lane_calls.fetch_add(1, Ordering::Relaxed) + 1 < COMPILE_AFTER {
            return None;
        }
        self.lanes_compiled(tape)
    }

    /// [`Native::compiled`] for the tangent pass.
    pub(super) fn lanes_compiled(&self, tape: &Tape) -> Option<&NativeCode> {
        self.0.lane_code.get_or_init(|| if enabled() { compile(tape, LANES) } else { None }).as_ref()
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
fn compile(tape: &Tape, lanes: usize) -> Option<NativeCode> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compile_unchecked(tape, lanes))).ok().flatten()
}

/// The values pass (`lanes` 0) or the values with `LANES` tangents.
fn compile_unchecked(tape: &Tape, lanes: usize) -> Option<NativeCode> {
    if !supported(tape) {
        return None;
    }
    let isa = isa()?;
    let mut module = JITModule::new(JITBuilder::with_isa(isa, default_libcall_names()));
    let ptr = module.target_config().pointer_type();
    let mut ctx = module.make_context();
    ctx.func.signature.params.extend([AbiParam::new(ptr); 6]);
    let mut fctx = FunctionBuilderContext::new();
    {
        let mut b = FunctionBuilder::new(&mut ctx.func, &mut fctx);
        Translator::new(tape, &mut b, ptr, module.isa().default_call_conv(), lanes).run();
        b.seal_all_blocks();
        b.finalize(module.target_config());
    }
    let id = module.declare_function("tape", Linkage::Local, &ctx.func.signature).ok()?;
    module.define_function(id, &mut ctx).ok()?;
    module.clear_context(&mut ctx);
    module.finalize_definitions().ok()?;
    let code = module.get_finalized_function(id);
    // SAFETY: the function was built with the signature of `Entry` (six pointers, no result)
    // in the platform's C calling convention.
    let entry = unsafe { std::mem::transmute::<*const u8, Entry>(code) };
    Some(NativeCode { module: Some(module), entry })
}

/// Whether the translator handles every instruction of `tape`.
fn supported(tape: &Tape) -> bool {
    let offset_ok = |slot: u32| (slot as u64) * 8 * (LANES as u64 + 1) < i32::MAX as u64;
    tape.inputs.iter().all(|&(_, s)| offset_ok(s))
        && tape.outputs.iter().all(|&(s, _)| offset_ok(s))
        && tape.ops.iter().all(|op| match *op {
            Op::Select { n, .. } => n > 0,
            Op::Table { table, n, .. } => (table as usize) < tape.tables.len() && n <= 1024,
            _ => true,
        })
}

/// Two tangent lanes in one SIMD value (SSE2 on x86-64: every lane operation is the scalar
/// IEEE operation).
const LANE_PAIR: Type = types::F64X2;

/// Flags of the tangent loads and stores: the slices of `[f64; LANES]` are 8-byte aligned only.
fn unaligned() -> MemFlagsData {
    MemFlagsData::new().with_notrap()
}

/// The signatures of the helper calls.
struct Sigs {
    f1: SigRef,
    f2: SigRef,
    powi: SigRef,
    select: SigRef,
    table: SigRef,
    assert: SigRef,
    /// `f(x, y) -> f'` of a one-argument function.
    d1: SigRef,
    /// `(a, b, y) -> d` of a two-argument function.
    f3: SigRef,
    /// `(table, args, n, tangents, out)` of a table's tangents.
    table_lanes: SigRef,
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
    /// Tangent lanes per register: 0 for the values pass, else `LANES`.
    lanes: usize,
    tangents: Value,
}

fn var(r: u32) -> Variable {
    Variable::from_u32(r)
}

impl<'a, 'b> Translator<'a, 'b> {
    fn new(tape: &'a Tape, b: &'a mut FunctionBuilder<'b>, ptr: Type, call_conv: cranelift_codegen::isa::CallConv, lanes: usize) -> Self {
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
            d1: b.import_signature(sig(&[f64t, f64t], &[f64t])),
            f3: b.import_signature(sig(&[f64t, f64t, f64t], &[f64t])),
            table_lanes: b.import_signature(sig(&[ptr, ptr, ptr, ptr, ptr], &[])),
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
        let mut t = Translator { tape, b, ptr, sigs, blocks, exit, outputs: params[2], tables: params[4], status: params[5], lanes, tangents: params[3] };
        t.prologue(params[0], params[1]);
        t
    }

    /// Every register gets a value before the first instruction: constants, inputs, and 0.0
    /// for the rest (which the compiler writes before reading them).
    /// With tangents, the constants' are zero and the inputs' are their seeds.
    fn prologue(&mut self, inputs: Value, seeds: Value) {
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
        if self.lanes > 0 {
            let zeros = self.b.ins().splat(LANE_PAIR, zero);
            let mut initial = vec![vec![zeros; self.pairs()]; self.tape.n_regs];
            let stride = (self.lanes * 8) as i32;
            for &(r, slot) in &self.tape.inputs {
                initial[r as usize] = (0..self.pairs()).map(|j| self.b.ins().load(LANE_PAIR, unaligned(), seeds, slot as i32 * stride + j as i32 * 16)).collect();
            }
            for (r, lanes) in initial.into_iter().enumerate() {
                for (l, value) in lanes.into_iter().enumerate() {
                    let v = self.b.declare_var(LANE_PAIR);
                    debug_assert_eq!(v, self.tvar(r as u32, l));
                    self.b.def_var(v, value);
                }
            }
        }
    }

    /// Tangent variables per register: each holds two lanes.
    fn pairs(&self) -> usize {
        self.lanes / 2
    }

    /// The variable of lanes `2 j, 2 j + 1` of register `r`'s tangent.
    fn tvar(&self, r: u32, j: usize) -> Variable {
        Variable::from_u32(self.tape.n_regs as u32 + r * self.pairs() as u32 + j as u32)
    }

    fn tget(&mut self, r: u32) -> Vec<Value> {
        (0..self.pairs()).map(|j| self.b.use_var(self.tvar(r, j))).collect()
    }

    fn splat(&mut self, x: Value) -> Value {
        self.b.ins().splat(LANE_PAIR, x)
    }

    /// All ones in the lanes of `t` that are nonzero (NaN included), as the `f64` bits.
    fn nonzero_mask(&mut self, t: Value) -> Value {
        let zero = self.f64(0.0);
        let zeros = self.splat(zero);
        self.b.ins().fcmp(FloatCC::NotEqual, t, zeros)
    }

    fn tset(&mut self, r: u32, lanes: Vec<Value>) {
        for (l, value) in lanes.into_iter().enumerate() {
            self.b.def_var(self.tvar(r, l), value);
        }
    }

    /// `chain(t, d)` of `eval.rs` on a pair of lanes `t` and a scalar `d`: `t * d`, but +0.0
    /// where `t` is 0 (the product masked with `t != 0`: the mask's zero bits are +0.0).
    fn chain(&mut self, t: Value, d: Value) -> Value {
        let d = self.splat(d);
        let product = self.b.ins().fmul(t, d);
        let mask = self.nonzero_mask(t);
        let mask = self.b.ins().bitcast(LANE_PAIR, MemFlagsData::new().with_endianness(Endianness::Little), mask);
        self.b.ins().band(product, mask)
    }

    /// `chain(ta, da) + chain(tb, db)` lane by lane.
    fn chain2(&mut self, ta: &[Value], da: Value, tb: &[Value], db: Value) -> Vec<Value> {
        (0..self.pairs())
            .map(|l| {
                let (x, y) = (self.chain(ta[l], da), self.chain(tb[l], db));
                self.b.ins().fadd(x, y)
            })
            .collect()
    }

    /// `(d f / d a, d f / d b)` as [`Fn2::derivative`] gives them for the arithmetic (inline).
    fn arithmetic_derivative(&mut self, f: Fn2, a: Value, b: Value, y: Value) -> (Value, Value) {
        match f {
            Fn2::Add => (self.f64(1.0), self.f64(1.0)),
            Fn2::Sub => (self.f64(1.0), self.f64(-1.0)),
            Fn2::Mul => (b, a),
            Fn2::Div => {
                let one = self.f64(1.0);
                let da = self.b.ins().fdiv(one, b);
                let minus_y = self.b.ins().fneg(y);
                (da, self.b.ins().fdiv(minus_y, b))
            }
            _ => {
                // `db_zero` only drops a factor that a zero lane ignores (`chain(0, _) = 0`).
                let da = self.call(self.sigs.f3, da_helper(f) as usize, &[a, b, y]).expect("one result");
                let db = self.call(self.sigs.f3, db_helper(f) as usize, &[a, b, y]).expect("one result");
                (da, db)
            }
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

    /// The tangent lanes of `y = f(x)`: `chain(t, f'(x))`, the derivative computed only when a
    /// lane is nonzero where it costs a call (as `eval.rs` skips it; the lanes are zero either way).
    fn lanes_unary(&mut self, f: Fn1, x: Value, y: Value, ta: Vec<Value>) -> Vec<Value> {
        let inline = match f {
            Fn1::Neg => Some(self.f64(-1.0)),
            Fn1::Not | Fn1::Sign | Fn1::Floor | Fn1::Ceil => Some(self.f64(0.0)),
            Fn1::Sqrt => {
                let half = self.f64(0.5);
                Some(self.b.ins().fdiv(half, y))
            }
            Fn1::Exp => Some(y),
            _ => None,
        };
        match inline {
            Some(d) => ta.into_iter().map(|t| self.chain(t, d)).collect(),
            None => self.guarded(&ta.clone(), |t| {
                let d = t.call(t.sigs.d1, d1_helper(f) as usize, &[x, y]).expect("one result");
                ta.into_iter().map(|l| t.chain(l, d)).collect()
            }),
        }
    }

    /// The tangent lanes of `z = f(x, y)` for the functions with a derivative call.
    fn lanes_binary(&mut self, f: Fn2, x: Value, y: Value, z: Value, ta: Vec<Value>, tb: Vec<Value>) -> Vec<Value> {
        let all: Vec<Value> = ta.iter().chain(&tb).copied().collect();
        self.guarded(&all, |t| {
            let (da, db) = t.arithmetic_derivative(f, x, y, z);
            t.chain2(&ta, da, &tb, db)
        })
    }

    /// `compute()` where some of `lanes` is nonzero (NaN included), else zeros, as `eval.rs`'s
    /// `all_zero` test.
    fn guarded(&mut self, lanes: &[Value], compute: impl FnOnce(&mut Self) -> Vec<Value>) -> Vec<Value> {
        let mut any = None;
        for &t in lanes {
            let nonzero = self.nonzero_mask(t);
            any = Some(match any {
                None => nonzero,
                Some(a) => self.b.ins().bor(a, nonzero),
            });
        }
        let Some(any) = any else { return compute(self) };
        let any = self.b.ins().vany_true(any);
        let (work, done) = (self.b.create_block(), self.b.create_block());
        for _ in 0..self.pairs() {
            self.b.append_block_param(done, LANE_PAIR);
        }
        let zero = self.f64(0.0);
        let zero = self.splat(zero);
        let zeros = vec![BlockArg::Value(zero); self.pairs()];
        self.b.ins().brif(any, work, &[], done, &zeros);
        self.b.switch_to_block(work);
        let result: Vec<BlockArg> = compute(self).into_iter().map(BlockArg::Value).collect();
        self.b.ins().jump(done, &result);
        self.b.switch_to_block(done);
        self.b.block_params(done).to_vec()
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
                    if self.lanes > 0 {
                        let t = self.tget(src);
                        self.tset(dst, t);
                    }
                    self.set(dst, x);
                }
                Op::Add { .. } | Op::Sub { .. } | Op::Mul { .. } | Op::Div { .. } => {
                    let Some((f, dst, a, b)) = op.arithmetic() else { unreachable!("arithmetic") };
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.binary(f, x, y);
                    if self.lanes > 0 {
                        let (ta, tb) = (self.tget(a), self.tget(b));
                        let t = (0..self.pairs())
                            .map(|l| match f {
                                Fn2::Add => self.b.ins().fadd(ta[l], tb[l]),
                                Fn2::Sub => self.b.ins().fsub(ta[l], tb[l]),
                                Fn2::Mul => {
                                    let (p, q) = (self.chain(ta[l], y), self.chain(tb[l], x));
                                    self.b.ins().fadd(p, q)
                                }
                                _ => {
                                    let q = self.chain(tb[l], z);
                                    let d = self.b.ins().fsub(ta[l], q);
                                    let y = self.splat(y);
                                    self.b.ins().fdiv(d, y)
                                }
                            })
                            .collect();
                        self.tset(dst, t);
                    }
                    self.set(dst, z);
                }
                Op::SubMul { .. } | Op::SubDiv { .. } | Op::SubSub { .. } | Op::MulSub { .. } | Op::MulMul { .. } | Op::DivMul { .. } | Op::AddMul { .. } => {
                    let Some(fusion) = op.fusion() else { unreachable!("fused") };
                    let (x, y, z) = (self.get(fusion.a), self.get(fusion.b), self.get(fusion.c));
                    let m = self.binary(fusion.inner, x, y);
                    let (l, r) = if fusion.swap { (z, m) } else { (m, z) };
                    let value = self.binary(fusion.outer, l, r);
                    if self.lanes > 0 {
                        let (ta, tb, tc) = (self.tget(fusion.a), self.tget(fusion.b), self.tget(fusion.c));
                        let (dx, dy) = self.arithmetic_derivative(fusion.inner, x, y, m);
                        let (dl, dr) = self.arithmetic_derivative(fusion.outer, l, r, value);
                        let tm = self.chain2(&ta, dx, &tb, dy);
                        let t = if fusion.swap { self.chain2(&tc, dl, &tm, dr) } else { self.chain2(&tm, dl, &tc, dr) };
                        self.tset(fusion.dst, t);
                    }
                    self.set(fusion.dst, value);
                }
                Op::PowI { dst, a, n } => {
                    let x = self.get(a);
                    let y = self.powi(x, n);
                    if self.lanes > 0 {
                        let ta = self.tget(a);
                        let factor = self.f64(n as f64);
                        let p = self.powi(x, n.wrapping_sub(1));
                        let d = self.b.ins().fmul(factor, p);
                        let t = ta.into_iter().map(|t| self.chain(t, d)).collect();
                        self.tset(dst, t);
                    }
                    self.set(dst, y);
                }
                Op::Neg { .. } | Op::Sqrt { .. } | Op::Exp { .. } | Op::Abs { .. } | Op::Unary { .. } => {
                    let Some((f, dst, a)) = op.as_unary() else { unreachable!("unary") };
                    let x = self.get(a);
                    let y = self.unary(f, x);
                    if self.lanes > 0 {
                        let ta = self.tget(a);
                        let t = self.lanes_unary(f, x, y, ta);
                        self.tset(dst, t);
                    }
                    self.set(dst, y);
                }
                Op::Pow { .. } | Op::Min { .. } | Op::Max { .. } | Op::Binary { .. } => {
                    let Some((f, dst, a, b)) = op.as_binary() else { unreachable!("binary") };
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.binary(f, x, y);
                    if self.lanes > 0 {
                        let (ta, tb) = (self.tget(a), self.tget(b));
                        let t = self.lanes_binary(f, x, y, z, ta, tb);
                        self.tset(dst, t);
                    }
                    self.set(dst, z);
                }
                Op::IfSelect { dst, cond, a, b } => {
                    let c = self.get(cond);
                    let c = self.is_nonzero(c);
                    let (x, y) = (self.get(a), self.get(b));
                    let z = self.b.ins().select(c, x, y);
                    if self.lanes > 0 {
                        let (ta, tb) = (self.tget(a), self.tget(b));
                        let t = (0..self.pairs()).map(|l| self.b.ins().select(c, ta[l], tb[l])).collect();
                        self.tset(dst, t);
                    }
                    self.set(dst, z);
                }
                Op::Select { dst, index, args, n } => {
                    let k = self.get(index);
                    let n_value = self.b.ins().iconst(types::I32, n as i64);
                    let status = self.status;
                    let chosen = self.call(self.sigs.select, select_helper as *const () as usize, &[k, n_value, status]).expect("one result");
                    let mut value = self.get(args);
                    let mut tangent = if self.lanes > 0 { self.tget(args) } else { Vec::new() };
                    for i in 1..n {
                        let is = self.b.ins().icmp_imm_u(IntCC::Equal, chosen, i as i64);
                        let candidate = self.get(args + i);
                        value = self.b.ins().select(is, candidate, value);
                        if self.lanes > 0 {
                            let t = self.tget(args + i);
                            tangent = (0..self.pairs()).map(|l| self.b.ins().select(is, t[l], tangent[l])).collect();
                        }
                    }
                    if self.lanes > 0 {
                        self.tset(dst, tangent);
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
                    if self.lanes > 0 {
                        // The tangents through the interpreter's own code (its sum's order and start).
                        let lanes = self.lanes as u32;
                        let seeds = self.b.create_sized_stack_slot(StackSlotData::new(StackSlotKind::ExplicitSlot, n.max(1) * lanes * 8, 4));
                        for i in 0..n {
                            let t = self.tget(args + i);
                            for (j, t) in t.into_iter().enumerate() {
                                self.b.ins().stack_store(self.ptr, t, seeds, ((i * lanes + 2 * j as u32) * 8) as i32);
                            }
                        }
                        let out = self.b.create_sized_stack_slot(StackSlotData::new(StackSlotKind::ExplicitSlot, lanes * 8, 4));
                        let (seeds_addr, out_addr) = (self.b.ins().stack_addr(self.ptr, seeds, 0), self.b.ins().stack_addr(self.ptr, out, 0));
                        self.call(self.sigs.table_lanes, table_lanes_helper as *const () as usize, &[data, x, n_value, seeds_addr, out_addr]);
                        let t = (0..lanes / 2).map(|j| self.b.ins().stack_load(self.ptr, LANE_PAIR, out, (j * 16) as i32)).collect();
                        self.tset(dst, t);
                    }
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
            if self.lanes > 0 {
                let stride = (self.lanes * 8) as i32;
                for (j, t) in self.tget(r).into_iter().enumerate() {
                    self.b.ins().store(unaligned(), t, self.tangents, slot as i32 * stride + j as i32 * 16);
                }
            }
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

/// `d f / d x` at `(x, y = f(x))`: one per function, calling [`Fn1::derivative`].
fn d1_helper(f: Fn1) -> extern "C" fn(f64, f64) -> f64 {
    macro_rules! helpers {
        ($($name:ident),*) => {
            match f {
                $(Fn1::$name => {
                    extern "C" fn helper(x: f64, y: f64) -> f64 {
                        Fn1::$name.derivative(x, y)
                    }
                    helper
                })*
            }
        };
    }
    helpers!(Neg, Not, Sqrt, Exp, Log, Log10, Sin, Cos, Tan, Asin, Acos, Atan, Sinh, Cosh, Tanh, Abs, Sign, Floor, Ceil)
}

/// `d f / d a` and `d f / d b` at `(a, b, y = f(a, b))`, calling [`Fn2::derivative`] (with
/// `db_zero` false: the factor it drops multiplies zero lanes only, which `chain` makes 0).
fn da_helper(f: Fn2) -> extern "C" fn(f64, f64, f64) -> f64 {
    macro_rules! helpers {
        ($($name:ident),*) => {
            match f {
                $(Fn2::$name => {
                    extern "C" fn helper(a: f64, b: f64, y: f64) -> f64 {
                        Fn2::$name.derivative(a, b, y, false).0
                    }
                    helper
                })*
            }
        };
    }
    helpers!(Add, Sub, Mul, Div, Pow, Lt, Le, Gt, Ge, Eq, Ne, And, Or, Atan2, Min, Max, Mod, Rem)
}

fn db_helper(f: Fn2) -> extern "C" fn(f64, f64, f64) -> f64 {
    macro_rules! helpers {
        ($($name:ident),*) => {
            match f {
                $(Fn2::$name => {
                    extern "C" fn helper(a: f64, b: f64, y: f64) -> f64 {
                        Fn2::$name.derivative(a, b, y, false).1
                    }
                    helper
                })*
            }
        };
    }
    helpers!(Add, Sub, Mul, Div, Pow, Lt, Le, Gt, Ge, Eq, Ne, And, Or, Atan2, Min, Max, Mod, Rem)
}

/// The tangent lanes of a table call, as `eval.rs` computes them: `out[l]` is the sum over the
/// arguments of `chain(seeds[i][l], gradient[i])`.
extern "C" fn table_lanes_helper(table: *const TableData, args: *const f64, n: usize, seeds: *const [f64; LANES], out: *mut [f64; LANES]) {
    // SAFETY: as `table_helper`; `seeds` points at the `n` lane arrays and `out` at one, on the
    // native code's stack.
    let (data, x, ta, out) = unsafe { (&*table, std::slice::from_raw_parts(args, n), std::slice::from_raw_parts(seeds, n), &mut *out) };
    *out = super::eval::table_tangents(data, x, ta);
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
