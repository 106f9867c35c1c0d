//! The interpreter: values, and forward-mode tangents over the same instructions.

use super::op::{powi, Fusion, Op, Reg, Slot};
use super::{EvalStatus, Tape, Workspace, BAD_LENGTH, LOOP_LIMIT, SELECT_OUT_OF_RANGE, ZERO_STEP, LOOP_LIMIT_HIT};

impl Tape {
    /// Evaluates the tape: reads `inputs`, writes `outputs`. Allocates nothing.
    pub fn eval(&self, inputs: &[f64], outputs: &mut [f64], ws: &mut Workspace) -> EvalStatus {
        if inputs.len() < self.n_inputs || outputs.len() < self.n_outputs || !self.prepare(ws) {
            return bad_length();
        }
        self.run::<false>(inputs, &[], outputs, &mut [], &mut ws.values, &mut [])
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
        self.run::<true>(inputs, seeds, outputs, tangents, &mut ws.values, &mut ws.tangents)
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
            let s = self.run::<true>(inputs, seeds, outputs, column, values, tangents);
            seeds[col as usize] = 0.0;
            status = status.combine(s);
        }
        status
    }

    /// Makes `ws` fit this tape (its constants in place); false when it was made for a tape of
    /// another size.
    fn prepare(&self, ws: &mut Workspace) -> bool {
        if ws.values.len() != self.n_regs || ws.seeds.len() != self.n_inputs || ws.outputs.len() != self.n_outputs {
            return false;
        }
        if ws.tape != self.id {
            self.write_constants(ws);
        }
        true
    }

    /// The interpreter; with `TANGENT` it also carries `t[r]`, the tangent of each register.
    /// Lengths were checked by the callers, and every register and slot index by the compiler.
    #[inline(always)]
    fn run<const TANGENT: bool>(
        &self,
        inputs: &[f64],
        seeds: &[f64],
        outputs: &mut [f64],
        tangents: &mut [f64],
        v: &mut [f64],
        t: &mut [f64],
    ) -> EvalStatus {
        let mut status = EvalStatus::default();
        if TANGENT {
            // Constants have zero tangents; every other register is written before it is read.
            for &(r, _) in &self.constants {
                t[r as usize] = 0.0;
            }
        }
        for &(r, slot) in &self.inputs {
            v[r as usize] = inputs[slot as usize];
            if TANGENT {
                t[r as usize] = seeds[slot as usize];
            }
        }
        let ops = &self.ops[..];
        let mut pc = 0usize;
        while let Some(op) = ops.get(pc) {
            pc += 1;
            match *op {
                Op::Copy { dst, src } => {
                    set(v, dst, get(v, src));
                    if TANGENT {
                        set(t, dst, get(t, src));
                    }
                }
                Op::Add { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if TANGENT {
                        set(t, dst, get(t, a) + get(t, b));
                    }
                    set(v, dst, x + y);
                }
                Op::Sub { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if TANGENT {
                        set(t, dst, get(t, a) - get(t, b));
                    }
                    set(v, dst, x - y);
                }
                Op::Mul { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    if TANGENT {
                        set(t, dst, chain(get(t, a), y) + chain(get(t, b), x));
                    }
                    set(v, dst, x * y);
                }
                Op::Div { dst, a, b } => {
                    let (x, y) = (get(v, a), get(v, b));
                    let q = x / y;
                    if TANGENT {
                        set(t, dst, (get(t, a) - chain(get(t, b), q)) / y);
                    }
                    set(v, dst, q);
                }
                Op::SubMul { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, c) - get(v, a) * get(v, b)),
                Op::SubDiv { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, c) - get(v, a) / get(v, b)),
                Op::SubSub { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, c) - (get(v, a) - get(v, b))),
                Op::MulSub { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, (get(v, a) - get(v, b)) * get(v, c)),
                Op::MulMul { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, a) * get(v, b) * get(v, c)),
                Op::DivMul { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, a) * get(v, b) / get(v, c)),
                Op::AddMul { dst, a, b, c } => fused::<TANGENT>(op, dst, v, t, get(v, a) * get(v, b) + get(v, c)),
                Op::PowI { dst, a, n } => {
                    let x = get(v, a);
                    if TANGENT {
                        set(t, dst, chain(get(t, a), n as f64 * powi(x, n - 1)));
                    }
                    set(v, dst, powi(x, n));
                }
                Op::Unary { f, dst, a } => {
                    let x = get(v, a);
                    let y = f.apply(x);
                    if TANGENT {
                        let ta = get(t, a);
                        set(t, dst, if ta == 0.0 { 0.0 } else { ta * f.derivative(x, y) });
                    }
                    set(v, dst, y);
                }
                Op::Binary { f, dst, a, b } => {
                    let (x, w) = (get(v, a), get(v, b));
                    let y = f.apply(x, w);
                    if TANGENT {
                        let (ta, tb) = (get(t, a), get(t, b));
                        let (da, db) = f.derivative(x, w, y, tb == 0.0);
                        set(t, dst, chain(ta, da) + chain(tb, db));
                    }
                    set(v, dst, y);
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
                    if TANGENT {
                        set(t, dst, t[src]);
                    }
                }
                Op::Table { dst, table, args, n } => {
                    let (args, n) = (args as usize, n as usize);
                    let data = &self.tables[table as usize];
                    let x = &v[args..args + n];
                    let y = data.eval(x);
                    if TANGENT {
                        // Tables have one or two inputs (checked by the compiler).
                        let mut gradient = [0.0; 2];
                        data.gradient(x, &mut gradient);
                        let dy = t[args..args + n].iter().zip(gradient).map(|(&ta, d)| chain(ta, d)).sum();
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
            }
        }
        for &(slot, r) in &self.outputs {
            outputs[slot as usize] = v[r as usize];
            if TANGENT {
                tangents[slot as usize] = t[r as usize];
            }
        }
        status
    }
}

/// Finishes a fused instruction whose value is `value`: writes it, and in tangent mode the
/// tangent by the chain rule through both steps (tangent mode is not the hot path, so one
/// generic rule serves every fusion).
#[inline(always)]
fn fused<const TANGENT: bool>(op: &Op, dst: Reg, v: &mut [f64], t: &mut [f64], value: f64) {
    if TANGENT {
        let Some(Fusion { inner, outer, swap, a, b, c, .. }) = op.fusion() else { return };
        let (x, y, z) = (get(v, a), get(v, b), get(v, c));
        let (ta, tb, tc) = (get(t, a), get(t, b), get(t, c));
        let m = inner.apply(x, y);
        let (dx, dy) = inner.derivative(x, y, m, tb == 0.0);
        let tm = chain(ta, dx) + chain(tb, dy);
        let (l, r, tl, tr) = if swap { (z, m, tc, tm) } else { (m, z, tm, tc) };
        let (dl, dr) = outer.derivative(l, r, value, tr == 0.0);
        set(t, dst, chain(tl, dl) + chain(tr, dr));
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

// Register access in the instruction loop without bounds checks. Sound because every register
// index in a tape is below `n_regs` (established by the compiler and re-checked by
// `Tape::validate` before a tape is handed out) and `prepare` has checked that the register
// files have exactly `n_regs` entries. Debug builds check anyway.
#[inline(always)]
fn get(regs: &[f64], r: Reg) -> f64 {
    debug_assert!((r as usize) < regs.len());
    // SAFETY: see above.
    unsafe { *regs.get_unchecked(r as usize) }
}

#[inline(always)]
fn set(regs: &mut [f64], r: Reg, value: f64) {
    debug_assert!((r as usize) < regs.len());
    // SAFETY: see above.
    unsafe { *regs.get_unchecked_mut(r as usize) = value }
}
