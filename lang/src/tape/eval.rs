//! The interpreter: values, and forward-mode tangents over the same instructions.
//!
//! One loop serves three modes, chosen at compile time by the number `K` of tangent lanes:
//! `K = 0` values only ([`Tape::eval`]), `K = 1` one directional derivative
//! ([`Tape::eval_with_tangent`]), `K = LANES` that many directions at once
//! ([`Tape::eval_with_tangents`]: the values and every derivative factor computed once per
//! instruction, then applied to each lane; the lanes of a register are adjacent in memory, so
//! the per-lane loops are short vector loops). Each lane follows the same arithmetic as the
//! single tangent, so all modes give the same numbers bit for bit.

use super::op::{powi, Fn1, Fn2, Fusion, Op, Reg, Slot};
use crate::tables::TableData;
use super::{EvalStatus, Tape, Workspace, BAD_LENGTH, LANES, LOOP_LIMIT, LOOP_LIMIT_HIT, SELECT_OUT_OF_RANGE, ZERO_STEP};

impl Tape {
    /// Evaluates the tape: reads `inputs`, writes `outputs`. Allocates nothing.
    pub fn eval(&self, inputs: &[f64], outputs: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs || outputs.len() < self.n_outputs || !self.prepare(ws) {
            return bad_length();
        }
        #[cfg(feature = "jit")]
        if let Some(code) = self.native.code(self) {
            return code.eval(inputs, outputs, &self.tables);
        }
        self.run::<0>(inputs, &[], outputs, &mut [], &mut ws.values, &mut [])
    }

    /// [`Tape::eval`] by the interpreter even where the tape has native code: the reference the
    /// native code is tested and measured against.
    pub fn eval_interpreted(&self, inputs: &[f64], outputs: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs || outputs.len() < self.n_outputs || !self.prepare(ws) {
            return bad_length();
        }
        self.run::<0>(inputs, &[], outputs, &mut [], &mut ws.values, &mut [])
    }

    /// Evaluates the tape and its directional derivative: `tangents[k]` is
    /// `sum_j d outputs[k] / d inputs[j] * seeds[j]`. Allocates nothing.
    pub fn eval_with_tangent(&self, inputs: &[f64], seeds: &[f64], outputs: &mut [f64], tangents: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs
            || seeds.len() < self.n_inputs
            || outputs.len() < self.n_outputs
            || tangents.len() < self.n_outputs
            || !self.prepare(ws)
        {
            return bad_length();
        }
        let seeds = seeds.as_chunks::<1>().0;
        let tangents = tangents.as_chunks_mut::<1>().0;
        self.run::<1>(inputs, seeds, outputs, tangents, &mut ws.values, &mut ws.tangents)
    }

    /// Evaluates the tape and [`LANES`] directional derivatives in one pass: `tangents[k][l]`
    /// is `sum_j d outputs[k] / d inputs[j] * seeds[j][l]`. Lane `l` is bit for bit what
    /// [`Tape::eval_with_tangent`] gives for the seeds `seeds[..][l]`, at a fraction of the cost
    /// of `LANES` separate calls (the values, the dispatch and the derivative factors are
    /// shared). Allocates nothing.
    pub fn eval_with_tangents(&self, inputs: &[f64], seeds: &[[f64; LANES]], outputs: &mut [f64], tangents: &mut [[f64; LANES]], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs
            || seeds.len() < self.n_inputs
            || outputs.len() < self.n_outputs
            || tangents.len() < self.n_outputs
            || !self.prepare(ws)
        {
            return bad_length();
        }
        #[cfg(feature = "jit")]
        if let Some(code) = self.native.lane_code(self) {
            return code.eval_with_tangents(inputs, seeds, outputs, tangents, &self.tables);
        }
        self.run::<LANES>(inputs, seeds, outputs, tangents, &mut ws.values, &mut ws.lanes)
    }

    /// [`Tape::eval_with_tangents`] by the interpreter even where the tape has native code.
    pub fn eval_with_tangents_interpreted(&self, inputs: &[f64], seeds: &[[f64; LANES]], outputs: &mut [f64], tangents: &mut [[f64; LANES]], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs
            || seeds.len() < self.n_inputs
            || outputs.len() < self.n_outputs
            || tangents.len() < self.n_outputs
            || !self.prepare(ws)
        {
            return bad_length();
        }
        self.run::<LANES>(inputs, seeds, outputs, tangents, &mut ws.values, &mut ws.lanes)
    }

    /// Dense Jacobian columns: `jacobian[c * n_outputs + k]` is `d outputs[k] / d inputs[columns[c]]`
    /// (column-major, `n_outputs` = [`Tape::n_outputs`]), one tangent sweep per column. Columns
    /// outside the inputs are zero. Allocates nothing; the statuses of the sweeps are combined.
    pub fn jacobian(&self, inputs: &[f64], columns: &[Slot], jacobian: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        let n = self.n_outputs;
        if inputs.len() < self.n_inputs || jacobian.len() < n * columns.len() || !self.prepare(ws) {
            return bad_length();
        }
        let mut status = EvalStatus::default();
        let Workspace { values, tangents, seeds, outputs, .. } = ws;
        seeds.iter_mut().for_each(|s| *s = 0.0);
        for (c, &col) in columns.iter().enumerate() {
            let column = &mut jacobian[c * n..(c + 1) * n];
            let Some(seed) = seeds.get_mut(col as usize) else {
                column.iter_mut().for_each(|d| *d = 0.0);
                continue;
            };
            *seed = 1.0;
            let s = self.run::<1>(inputs, seeds.as_chunks::<1>().0, outputs, column.as_chunks_mut::<1>().0, values, tangents);
            seeds[col as usize] = 0.0;
            status = status.combine(s);
        }
        status
    }

    /// Makes `ws` fit this tape (its constants in place); false when it was made for a tape of
    /// another size.
    fn prepare(&self, ws: &mut Workspace) -> bool {
        let n = self.n_regs;
        if ws.values.len() != n || ws.tangents.len() != n || ws.lanes.len() != n || ws.seeds.len() != self.n_inputs || ws.outputs.len() != self.n_outputs {
            return false;
        }
        if ws.tape != self.id {
            self.write_constants(ws);
        }
        true
    }

    /// The interpreter; with `K > 0` it also carries `t[r]`, the `K` tangents of each register.
    ///
    /// The callers have checked that `inputs` (and `seeds`) hold at least [`Tape::n_inputs`]
    /// entries, `outputs` (and `tangents`) at least [`Tape::n_outputs`], and that `v` (and
    /// `t`, when `K > 0`) hold exactly `n_regs`; [`Tape::validate`] has checked every register,
    /// slot and jump target of the tape against those sizes and that the tape ends with
    /// [`Op::End`]. Together they make the unchecked accesses below stay in bounds.
    #[inline(always)]
    fn run<const K: usize>(&self, inputs: &[f64], seeds: &[[f64; K]], outputs: &mut [f64], tangents: &mut [[f64; K]], v: &mut [f64], t: &mut [[f64; K]]) -> EvalStatus {
        debug_assert!(inputs.len() >= self.n_inputs && outputs.len() >= self.n_outputs && v.len() == self.n_regs);
        debug_assert!(K == 0 || (seeds.len() >= self.n_inputs && tangents.len() >= self.n_outputs && t.len() == self.n_regs));
        let mut status = EvalStatus::default();
        if K > 0 {
            // Constants have zero tangents; every other register is written before it is read.
            for &(r, _) in &self.constants {
                set(t, r, [0.0; K]);
            }
        }
        for &(r, slot) in &self.inputs {
            set(v, r, read(inputs, slot));
            if K > 0 {
                set(t, r, read(seeds, slot));
            }
        }
        let ops = &self.ops[..];
        let mut pc = 0usize;
        loop {
            debug_assert!(pc < ops.len());
            // SAFETY: `pc` is 0 or one past an instruction other than `End` (the loop stops
            // there), or a jump target; `validate` checked that the last instruction is `End` and
            // every jump target is below `ops.len()`.
            let op = unsafe { *ops.get_unchecked(pc) };
            pc += 1;
            match op {
                Op::Copy { dst, src } => {
                    set(v, dst, get(v, src));
                    if K > 0 {
                        set(t, dst, get(t, src));
                    }
                }
                Op::Add { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if K > 0 {
                        let (ta, tb) = (get(t, a), get(t, b));
                        set(t, dst, lanes(|l| ta[l] + tb[l]));
                    }
                    set(v, dst, x + y);
                }
                Op::Sub { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if K > 0 {
                        let (ta, tb) = (get(t, a), get(t, b));
                        set(t, dst, lanes(|l| ta[l] - tb[l]));
                    }
                    set(v, dst, x - y);
                }
                Op::Mul { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if K > 0 {
                        let (ta, tb) = (get(t, a), get(t, b));
                        set(t, dst, lanes(|l| chain(ta[l], y) + chain(tb[l], x)));
                    }
                    set(v, dst, x * y);
                }
                Op::Div { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    let q = x / y;
                    if K > 0 {
                        let (ta, tb) = (get(t, a), get(t, b));
                        set(t, dst, lanes(|l| (ta[l] - chain(tb[l], q)) / y));
                    }
                    set(v, dst, q);
                }
                Op::SubMul { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, c) - get(v, a) * get(v, b)),
                Op::SubDiv { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, c) - get(v, a) / get(v, b)),
                Op::SubSub { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, c) - (get(v, a) - get(v, b))),
                Op::MulSub { dst, a, b, c } => fused::<K>(&op, dst, v, t, (get(v, a) - get(v, b)) * get(v, c)),
                Op::MulMul { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, a) * get(v, b) * get(v, c)),
                Op::DivMul { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, a) * get(v, b) / get(v, c)),
                Op::AddMul { dst, a, b, c } => fused::<K>(&op, dst, v, t, get(v, a) * get(v, b) + get(v, c)),
                Op::PowI { dst, a, n } => {
                    let x = get(v, a);
                    if K > 0 {
                        let ta = get(t, a);
                        let d = n as f64 * powi(x, n - 1);
                        set(t, dst, lanes(|l| chain(ta[l], d)));
                    }
                    set(v, dst, powi(x, n));
                }
                Op::Neg { dst, a } => unary::<K>(Fn1::Neg, dst, a, v, t),
                Op::Sqrt { dst, a } => unary::<K>(Fn1::Sqrt, dst, a, v, t),
                Op::Exp { dst, a } => unary::<K>(Fn1::Exp, dst, a, v, t),
                Op::Abs { dst, a } => unary::<K>(Fn1::Abs, dst, a, v, t),
                Op::Unary { f, dst, a } => unary::<K>(f, dst, a, v, t),
                Op::Pow { dst, a, b } => binary::<K>(Fn2::Pow, dst, a, b, v, t),
                Op::Min { dst, a, b } => binary::<K>(Fn2::Min, dst, a, b, v, t),
                Op::Max { dst, a, b } => binary::<K>(Fn2::Max, dst, a, b, v, t),
                Op::Binary { f, dst, a, b } => binary::<K>(f, dst, a, b, v, t),
                Op::IfSelect { dst, cond, a, b } => {
                    let src = if get(v, cond) != 0.0 { a } else { b };
                    set(v, dst, get(v, src));
                    if K > 0 {
                        set(t, dst, get(t, src));
                    }
                }
                Op::Select { dst, index, args, n } => {
                    let k = get(v, index).round();
                    let chosen = if k >= 1.0 && k <= n as f64 {
                        k as u32 - 1
                    } else {
                        status.set(SELECT_OUT_OF_RANGE);
                        if k > n as f64 { n.saturating_sub(1) } else { 0 }
                    };
                    let src = (args + chosen) as usize;
                    set(v, dst, v[src]);
                    if K > 0 {
                        set(t, dst, t[src]);
                    }
                }
                Op::Table { dst, table, args, n } => {
                    let (args, n) = (args as usize, n as usize);
                    let data = &self.tables[table as usize];
                    let x = &v[args..args + n];
                    let y = data.eval(x);
                    if K > 0 {
                        let dy = table_tangents(data, x, &t[args..args + n]);
                        set(t, dst, dy);
                    }
                    set(v, dst, y);
                }
                Op::Jump { target } => pc = target as usize,
                Op::JumpIfFalse { cond, target } => {
                    if get(v, cond) == 0.0 {
                        pc = target as usize;
                    }
                }
                Op::LoopGuard { counter, exit } => {
                    let count = get(v, counter) + 1.0;
                    set(v, counter, count);
                    if count > LOOP_LIMIT as f64 {
                        status.set(LOOP_LIMIT_HIT);
                        pc = exit as usize;
                    }
                }
                Op::ForCheck { step, exit } => {
                    let s = get(v, step);
                    if s == 0.0 || !s.is_finite() {
                        status.set(ZERO_STEP);
                        pc = exit as usize;
                    }
                }
                Op::ForTest { var, step, stop, exit } => {
                    let (x, s, e) = (get(v, var), get(v, step), get(v, stop));
                    // A NaN variable or bound ends the loop.
                    let past = x.is_nan() || e.is_nan() || if s > 0.0 { x > e } else { x < e };
                    if past {
                        pc = exit as usize;
                    }
                }
                Op::Assert { cond, message } => {
                    if get(v, cond) == 0.0 {
                        status.assert_failed(message);
                    }
                }
                Op::End => break,
            }
        }
        for &(slot, r) in &self.outputs {
            write(outputs, slot, get(v, r));
            if K > 0 {
                write(tangents, slot, get(t, r));
            }
        }
        status
    }
}

/// The tangents of a table call at `x` whose arguments have tangents `ta` (the native code
/// calls it too, so both give the same sums).
#[inline(always)]
pub(super) fn table_tangents<const K: usize>(data: &TableData, x: &[f64], ta: &[[f64; K]]) -> [f64; K] {
    // Tables have one or two inputs (checked by the compiler).
    let mut gradient = [0.0; 2];
    data.gradient(x, &mut gradient);
    lanes(|l| ta.iter().zip(gradient).map(|(ta, d)| chain(ta[l], d)).sum())
}

/// `[f(0), ..., f(K - 1)]`: one value per tangent lane.
#[inline(always)]
fn lanes<const K: usize>(f: impl FnMut(usize) -> f64) -> [f64; K] {
    std::array::from_fn(f)
}

/// Whether every lane is zero: the input does not vary in any direction.
#[inline(always)]
fn all_zero<const K: usize>(x: &[f64; K]) -> bool {
    x.iter().all(|&d| d == 0.0)
}

/// `r[dst] = f(r[a])`, with `f` a constant where the instruction is dedicated to it.
#[inline(always)]
fn unary<const K: usize>(f: Fn1, dst: Reg, a: Reg, v: &mut [f64], t: &mut [[f64; K]]) {
    let x = get(v, a);
    let y = f.apply(x);
    if K > 0 {
        let ta = get(t, a);
        // The derivative only where some lane needs it (it may cost a library call).
        let dy = if all_zero(&ta) {
            [0.0; K]
        } else {
            let d = f.derivative(x, y);
            lanes(|l| if ta[l] == 0.0 { 0.0 } else { ta[l] * d })
        };
        set(t, dst, dy);
    }
    set(v, dst, y);
}

/// `r[dst] = f(r[a], r[b])`, with `f` a constant where the instruction is dedicated to it.
#[inline(always)]
fn binary<const K: usize>(f: Fn2, dst: Reg, a: Reg, b: Reg, v: &mut [f64], t: &mut [[f64; K]]) {
    let (x, w) = (get(v, a), get(v, b));
    let y = f.apply(x, w);
    if K > 0 {
        let (ta, tb) = (get(t, a), get(t, b));
        let dy = if all_zero(&ta) && all_zero(&tb) {
            // What the chain rule gives (`0 + 0`) without the derivative's library calls.
            [0.0; K]
        } else {
            // `db_zero` only drops the `log(a)` factor of `a ^ b`, which a zero lane of `tb`
            // ignores anyway (`chain(0, _) = 0`): so one factor serves every lane.
            let (da, db) = f.derivative(x, w, y, all_zero(&tb));
            lanes(|l| chain(ta[l], da) + chain(tb[l], db))
        };
        set(t, dst, dy);
    }
    set(v, dst, y);
}

/// Finishes a fused instruction whose value is `value`: writes it, and with tangents their
/// chain rule through both steps (one generic rule serves every fusion; its factors are
/// computed once per instruction, whatever the number of lanes).
#[inline(always)]
fn fused<const K: usize>(op: &Op, dst: Reg, v: &mut [f64], t: &mut [[f64; K]], value: f64) {
    if K > 0 {
        let Some(Fusion { inner, outer, swap, a, b, c, .. }) = op.fusion() else { return };
        let (x, y, z) = (get(v, a), get(v, b), get(v, c));
        let (ta, tb, tc) = (get(t, a), get(t, b), get(t, c));
        let m = inner.apply(x, y);
        // Both steps are arithmetic: `db_zero` matters only to `pow`.
        let (dx, dy) = inner.derivative(x, y, m, false);
        let (l, r) = if swap { (z, m) } else { (m, z) };
        let (dl, dr) = outer.derivative(l, r, value, false);
        let tangent = lanes(|k| {
            let tm = chain(ta[k], dx) + chain(tb[k], dy);
            let (tl, tr) = if swap { (tc[k], tm) } else { (tm, tc[k]) };
            chain(tl, dl) + chain(tr, dr)
        });
        set(t, dst, tangent);
    }
    set(v, dst, value);
}

/// `tangent * derivative`, but 0 for a zero tangent even where the derivative is infinite or NaN
/// (`sqrt` at 0, `log` of a constant 0): an input that does not vary contributes nothing.
#[inline(always)]
fn chain(tangent: f64, derivative: f64) -> f64 {
    if tangent == 0.0 { 0.0 } else { tangent * derivative }
}

fn bad_length() -> EvalStatus {
    let mut s = EvalStatus::default();
    s.set(BAD_LENGTH);
    s
}

// Register and slot access in the interpreter without bounds checks. Sound because every
// register index in a tape is below `n_regs` and every input (output) slot below `n_inputs`
// (`n_outputs`), established by the compiler and re-checked by `Tape::validate` before a tape
// is handed out, and the entry points check that the register files have exactly `n_regs`
// entries and the slices at least `n_inputs` / `n_outputs` (see `Tape::run`). Debug builds
// check anyway.
#[inline(always)]
fn get<T: Copy>(regs: &[T], r: Reg) -> T {
    debug_assert!((r as usize) < regs.len());
    // SAFETY: see above.
    unsafe { *regs.get_unchecked(r as usize) }
}

#[inline(always)]
fn set<T>(regs: &mut [T], r: Reg, value: T) {
    debug_assert!((r as usize) < regs.len());
    // SAFETY: see above.
    unsafe { *regs.get_unchecked_mut(r as usize) = value }
}

#[inline(always)]
fn read<T: Copy>(slice: &[T], slot: Slot) -> T {
    get(slice, slot)
}

#[inline(always)]
fn write<T>(slice: &mut [T], slot: Slot, value: T) {
    set(slice, slot, value)
}
