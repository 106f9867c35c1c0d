//! The ODE form of a compiled problem: `x' = f(t, x)`, with parameters and the discrete state
//! taken from the [`CompiledProblem`](super::CompiledProblem).
//!
//! Available when every block of the structure is an explicit assignment, a torn loop or a
//! scalar implicit equation whose iteration variables are continuous (see
//! [`crate::structure::tearing::ode_form_obstacle`]). [`Ode::rhs`] runs the blocks in their
//! sorted order over the problem's input slice: runs of consecutive explicit blocks as one tape
//! (later solutions with the earlier ones of the run substituted, so the tape's common
//! subexpressions are computed once), torn loops and implicit equations by Newton's method on
//! their tearing variables (the residual equations as one tape with the loop's inner solutions
//! substituted, its Jacobian in the tearing variables by the tape's forward-mode derivatives;
//! halved steps while the residual does not decrease; warm-started from the last solution, and
//! once more from the start values when that fails). Only the blocks that the state
//! derivatives depend on run for [`Ode::rhs`]; [`Ode::unknowns`] runs all of them and fills
//! the full `z`. Evaluation allocates nothing.

use super::{Evaluator, QuantitySlots, TIME_SLOT, Z_START};
use crate::structure::diff::DerivedSymbols;
use crate::flat::{Expr, FlatModel};
use crate::structure::blt::BlockKind;
use crate::structure::diff::Quantity;
use crate::structure::Structure;
use crate::tape::{compile_outputs, Slot};
use std::collections::{BTreeSet, HashMap};

/// Newton iterations per solve of a loop before it counts as not converged.
const MAX_NEWTON_ITERATIONS: usize = 50;
/// Step halvings per Newton iteration while the residual does not decrease (down to 2^-64:
/// in the flat part of `exp` the full step can be that many times too long).
const MAX_HALVINGS: usize = 64;
/// Converged when every Newton step component is below this, relative to `1 + |value|` (the
/// Jacobian is exact, so the error after such a step is of the order of its square).
const STEP_TOLERANCE: f64 = 1e-10;
/// A run of explicit blocks starts a new tape when an inlined solution would exceed this many
/// expression nodes (substitution can grow trees that the tape's hash-consing shares again).
const MAX_INLINED_NODES: usize = 4000;

/// Why a problem has no ODE form.
#[derive(Clone, Debug, PartialEq)]
pub struct OdeUnavailable {
    /// The block (0-based, in the structure's order) that prevents it, if one does.
    pub block: Option<usize>,
    pub reason: String,
}

impl std::fmt::Display for OdeUnavailable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.block {
            Some(b) => write!(f, "block {}: {}", b + 1, self.reason),
            None => f.write_str(&self.reason),
        }
    }
}

/// A failed evaluation of the ODE form.
#[derive(Clone, Debug, PartialEq)]
pub struct OdeError {
    pub time: f64,
    /// The block that failed (0-based, in the structure's order), if a block did.
    pub block: Option<usize>,
    pub message: String,
}

impl std::fmt::Display for OdeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at t = {}: {}", self.time, self.message)
    }
}

/// One block (or run of explicit blocks) as planned before compilation: expressions with the
/// relations already held.
pub(super) enum Planned {
    Explicit { block: usize, unknown: Quantity, solution: Expr },
    Newton { block: usize, tears: Vec<Quantity>, inner: Vec<(Quantity, Expr)>, residuals: Vec<Expr>, description: String },
}

/// The blocks of a structure in evaluation order, those the state derivatives need first.
pub(super) struct Plan {
    blocks: Vec<Planned>,
    n_needed: usize,
}

/// Plans the ODE form of `structure`; `hold` replaces event-generating relations by their held
/// values (as in the residual).
pub(super) fn plan(model: &FlatModel, structure: &Structure, hold: &mut dyn FnMut(&Expr) -> Expr) -> Result<Plan, OdeUnavailable> {
    if let Some((block, reason)) = crate::structure::tearing::ode_form_obstacle(structure, model) {
        return Err(OdeUnavailable { block: Some(block), reason });
    }
    // Blocks the state derivatives depend on: from the blocks that solve them, backwards.
    let states: BTreeSet<Quantity> = structure.states.iter().copied().collect();
    let block_of: HashMap<Quantity, usize> = structure.blocks.iter().enumerate().flat_map(|(b, bl)| bl.unknowns.iter().map(move |q| (*q, b))).collect();
    let mut needed = vec![false; structure.blocks.len()];
    for s in &structure.states {
        if !states.contains(&s.derivative()) {
            if let Some(&b) = block_of.get(&s.derivative()) {
                needed[b] = true;
            }
        }
    }
    for b in (0..structure.blocks.len()).rev() {
        if !needed[b] {
            continue;
        }
        for &e in &structure.blocks[b].equations {
            for q in &structure.incidence[e] {
                if let Some(&d) = block_of.get(q) {
                    needed[d] = true;
                }
            }
        }
    }
    let label = |e: &usize| format!("#{e}");
    let mut first = Vec::new();
    let mut rest = Vec::new();
    for (b, block) in structure.blocks.iter().enumerate() {
        let planned = match &block.kind {
            BlockKind::Explicit(x) => Planned::Explicit { block: b, unknown: x.unknown, solution: hold(&x.solution) },
            BlockKind::Implicit { equation, unknown, residual, .. } => Planned::Newton {
                block: b,
                tears: vec![*unknown],
                inner: Vec::new(),
                residuals: vec![hold(residual)],
                description: format!("block {} (equation #{equation}, solved for {})", b + 1, structure.name(model, *unknown)),
            },
            BlockKind::Torn(t) => {
                let names: Vec<String> = t.tearing_vars.iter().map(|q| structure.name(model, *q)).collect();
                Planned::Newton {
                    block: b,
                    tears: t.tearing_vars.clone(),
                    inner: t.inner.iter().map(|s| (s.unknown, hold(&s.solution))).collect(),
                    residuals: t.residual_equations.iter().map(|&e| hold(&structure.equations[e].residual())).collect(),
                    description: format!(
                        "block {} (loop of equations {}, tearing {})",
                        b + 1,
                        block.equations.iter().map(label).collect::<Vec<_>>().join(", "),
                        names.join(", ")
                    ),
                }
            }
        };
        if needed[b] {
            first.push(planned);
        } else {
            rest.push(planned);
        }
    }
    let n_needed = first.len();
    first.extend(rest);
    Ok(Plan { blocks: first, n_needed })
}

/// Explicit blocks run as one tape writing `targets`, or a Newton block.
#[derive(Clone, Debug)]
enum Stage {
    Explicit { eval: Evaluator, targets: Vec<Slot>, out: Vec<f64>, first_block: usize },
    Newton(Box<NewtonStage>),
}

#[derive(Clone, Debug)]
struct NewtonStage {
    block: usize,
    description: String,
    tears: Vec<Slot>,
    /// The last solution (warm start) and the start values (second try).
    last: Vec<f64>,
    start: Vec<f64>,
    /// Residual equations with the inner solutions substituted, in the tearing variables.
    residual: Evaluator,
    /// The inner solutions (substituted likewise), written to `inner_targets`.
    inner: Option<(Evaluator, Vec<Slot>)>,
    /// Scratch: residual, trial residual, Jacobian (column-major), step, values, pivots.
    r: Vec<f64>,
    r_trial: Vec<f64>,
    jac: Vec<f64>,
    dx: Vec<f64>,
    x: Vec<f64>,
    pivots: Vec<usize>,
    inner_values: Vec<f64>,
}

/// The compiled ODE form (see the module documentation).
#[derive(Clone, Debug)]
pub struct OdeForm {
    n_states: usize,
    n: usize,
    stages: Vec<Stage>,
    /// Stages [`Ode::rhs`] runs (the first ones).
    n_rhs_stages: usize,
    /// Per state: the input slot its derivative is read from.
    derivative_slots: Vec<Slot>,
    n_newton_blocks: usize,
    n_tearing_vars: usize,
}

/// `e` with every unknown that has an entry in `solutions` (variables and derivatives alike)
/// replaced by its solution, recursively; memoized in `done`, so shared chains are built once.
fn inline_solutions(e: &Expr, solutions: &HashMap<Quantity, &Expr>, symbols: &DerivedSymbols, done: &mut HashMap<Quantity, Expr>) -> Expr {
    crate::structure::expr::rewrite(e, &mut |x| {
        let q = symbols.leaf_quantity(x)?;
        if let Some(d) = done.get(&q) {
            return Some(d.clone());
        }
        let solution = (*solutions.get(&q)?).clone();
        let value = inline_solutions(&solution, solutions, symbols, done);
        done.insert(q, value.clone());
        Some(value)
    })
}

fn node_count(e: &Expr) -> usize {
    let mut n = 0;
    e.visit(&mut |_| n += 1);
    n
}

fn compile_error(block: usize, e: crate::tape::TapeError) -> OdeUnavailable {
    OdeUnavailable { block: Some(block), reason: format!("cannot compile: {e}") }
}

impl OdeForm {
    /// Compiles `plan` over the problem's slots; `start` gives the start value of a quantity
    /// (the first guesses of the tearing variables).
    pub(super) fn compile(
        plan: Plan,
        model: &FlatModel,
        structure: &Structure,
        slots: &QuantitySlots<'_>,
        n_states: usize,
        n: usize,
        start: &dyn Fn(Quantity) -> f64,
    ) -> Result<OdeForm, OdeUnavailable> {
        let slot_of = |q: Quantity, block: usize| {
            slots.quantities.get(&q).copied().ok_or_else(|| OdeUnavailable { block: Some(block), reason: format!("`{}` has no place in the compiled problem", structure.name(model, q)) })
        };
        let mut stages = Vec::new();
        let mut n_rhs_stages = 0;
        let mut n_newton_blocks = 0;
        let mut n_tearing_vars = 0;
        // The run of explicit blocks being collected: solutions (inlined), targets, first block.
        let mut run: Vec<Expr> = Vec::new();
        let mut run_targets: Vec<Slot> = Vec::new();
        let mut run_solutions: HashMap<Quantity, Expr> = HashMap::new();
        let mut run_first = 0;
        let flush = |run: &mut Vec<Expr>, targets: &mut Vec<Slot>, solutions: &mut HashMap<Quantity, Expr>, first: usize, stages: &mut Vec<Stage>| -> Result<(), OdeUnavailable> {
            if run.is_empty() {
                return Ok(());
            }
            let tape = compile_outputs(run, slots, model).map_err(|e| compile_error(first, e))?;
            let out = vec![0.0; targets.len()];
            stages.push(Stage::Explicit { eval: Evaluator::new(tape), targets: std::mem::take(targets), out, first_block: first });
            run.clear();
            solutions.clear();
            Ok(())
        };
        let mut split = false;
        for (k, planned) in plan.blocks.into_iter().enumerate() {
            if k == plan.n_needed {
                flush(&mut run, &mut run_targets, &mut run_solutions, run_first, &mut stages)?;
                n_rhs_stages = stages.len();
                split = true;
            }
            match planned {
                Planned::Explicit { block, unknown, solution } => {
                    let refs: HashMap<Quantity, &Expr> = run_solutions.iter().map(|(q, e)| (*q, e)).collect();
                    let inlined = inline_solutions(&solution, &refs, &structure.symbols, &mut HashMap::new());
                    if node_count(&inlined) > MAX_INLINED_NODES {
                        flush(&mut run, &mut run_targets, &mut run_solutions, run_first, &mut stages)?;
                        run_first = block;
                        run.push(solution.clone());
                        run_solutions.insert(unknown, solution);
                    } else {
                        if run.is_empty() {
                            run_first = block;
                        }
                        run.push(inlined.clone());
                        run_solutions.insert(unknown, inlined);
                    }
                    run_targets.push(slot_of(unknown, block)?);
                }
                Planned::Newton { block, tears, inner, residuals, description } => {
                    flush(&mut run, &mut run_targets, &mut run_solutions, run_first, &mut stages)?;
                    let solutions: HashMap<Quantity, &Expr> = inner.iter().map(|(q, e)| (*q, e)).collect();
                    let mut done = HashMap::new();
                    let residuals: Vec<Expr> = residuals.iter().map(|r| inline_solutions(r, &solutions, &structure.symbols, &mut done)).collect();
                    let inner_exprs: Vec<Expr> = inner.iter().map(|(_, e)| inline_solutions(e, &solutions, &structure.symbols, &mut done)).collect();
                    let residual = Evaluator::new(compile_outputs(&residuals, slots, model).map_err(|e| compile_error(block, e))?);
                    let inner_stage = if inner.is_empty() {
                        None
                    } else {
                        let targets = inner.iter().map(|(q, _)| slot_of(*q, block)).collect::<Result<Vec<_>, _>>()?;
                        Some((Evaluator::new(compile_outputs(&inner_exprs, slots, model).map_err(|e| compile_error(block, e))?), targets))
                    };
                    let tear_slots = tears.iter().map(|q| slot_of(*q, block)).collect::<Result<Vec<_>, _>>()?;
                    let k = tears.len();
                    let start_values: Vec<f64> = tears.iter().map(|q| start(*q)).collect();
                    n_newton_blocks += 1;
                    n_tearing_vars += k;
                    stages.push(Stage::Newton(Box::new(NewtonStage {
                        block,
                        description,
                        tears: tear_slots,
                        last: start_values.clone(),
                        start: start_values,
                        residual,
                        inner_values: vec![0.0; inner.len()],
                        inner: inner_stage,
                        r: vec![0.0; k],
                        r_trial: vec![0.0; k],
                        jac: vec![0.0; k * k],
                        dx: vec![0.0; k],
                        x: vec![0.0; k],
                        pivots: vec![0; k],
                    })));
                }
            }
        }
        flush(&mut run, &mut run_targets, &mut run_solutions, run_first, &mut stages)?;
        if !split {
            // Every block is needed for the derivatives.
            n_rhs_stages = stages.len();
        }
        // The derivative of each state: its slot in z' or, for a chain, the next state.
        let mut derivative_slots = Vec::with_capacity(n_states);
        for (i, q) in structure.states.iter().enumerate() {
            let slot = match structure.states.iter().position(|s| *s == q.derivative()) {
                Some(next) => (Z_START + next) as Slot,
                None => slots.quantities.get(&q.derivative()).copied().ok_or_else(|| OdeUnavailable {
                    block: None,
                    reason: format!("the derivative of state {} (`{}`) is not solved by any block", i, structure.name(model, *q)),
                })?,
            };
            derivative_slots.push(slot);
        }
        Ok(OdeForm { n_states, n, stages, n_rhs_stages, derivative_slots, n_newton_blocks, n_tearing_vars })
    }

    /// Number of states (the length of `x` and `x'`).
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Length of the full unknown vector `z` of the compiled problem.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Torn loops and implicit equations solved by Newton's method, and their tearing
    /// variables in all.
    pub fn newton_blocks(&self) -> (usize, usize) {
        (self.n_newton_blocks, self.n_tearing_vars)
    }

    /// Number of tapes one [`Ode::rhs`] runs (explicit runs and Newton blocks), and in all.
    pub fn stages(&self) -> (usize, usize) {
        (self.n_rhs_stages, self.stages.len())
    }

    fn run(&mut self, stages: usize, t: f64, x: &[f64], inputs: &mut [f64]) -> Result<(), OdeError> {
        if x.len() < self.n_states {
            return Err(OdeError { time: t, block: None, message: format!("x has {} components, the problem {} states", x.len(), self.n_states) });
        }
        inputs[TIME_SLOT] = t;
        inputs[Z_START..Z_START + self.n_states].copy_from_slice(&x[..self.n_states]);
        for stage in &mut self.stages[..stages] {
            match stage {
                Stage::Explicit { eval, targets, out, first_block } => {
                    // Outputs go to the targets after the run; the tape reads none of them.
                    let status = eval.tape.eval(inputs, out, &mut eval.ws);
                    if !status.is_ok() {
                        return Err(OdeError { time: t, block: Some(*first_block), message: format!("the explicit equations from block {} failed to evaluate", *first_block + 1) });
                    }
                    for (slot, v) in targets.iter().zip(out.iter()) {
                        inputs[*slot as usize] = *v;
                    }
                }
                Stage::Newton(n) => n.solve(t, inputs)?,
            }
        }
        Ok(())
    }
}

/// Solves `a x = b` in place (`a` column-major `k x k`, overwritten by its LU factors, `b` by
/// `x`) with partial pivoting; false when a pivot is zero or not finite.
fn lu_solve(a: &mut [f64], b: &mut [f64], pivots: &mut [usize], k: usize) -> bool {
    for c in 0..k {
        let p = (c..k).max_by(|i, j| a[c * k + i].abs().total_cmp(&a[c * k + j].abs())).unwrap_or(c);
        let pivot = a[c * k + p];
        if pivot == 0.0 || !pivot.is_finite() {
            return false;
        }
        pivots[c] = p;
        if p != c {
            for col in 0..k {
                a.swap(col * k + c, col * k + p);
            }
            b.swap(c, p);
        }
        for i in c + 1..k {
            let f = a[c * k + i] / pivot;
            if f != 0.0 {
                for col in c..k {
                    a[col * k + i] -= f * a[col * k + c];
                }
                b[i] -= f * b[c];
            }
        }
    }
    for c in (0..k).rev() {
        let s: f64 = (c + 1..k).map(|j| a[j * k + c] * b[j]).sum();
        b[c] = (b[c] - s) / a[c * k + c];
    }
    b.iter().all(|v| v.is_finite())
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| if x.is_nan() { f64::NAN } else { m.max(x.abs()) })
}

impl NewtonStage {
    /// The residuals at the tearing values in `inputs` into `out`; false when not finite.
    fn residual_into(residual: &mut Evaluator, inputs: &[f64], out: &mut [f64]) -> bool {
        residual.tape.eval(inputs, out, &mut residual.ws).is_ok() && out.iter().all(|v| v.is_finite())
    }

    /// Newton from the last solution, then (if that fails) from the start values.
    fn solve(&mut self, t: f64, inputs: &mut [f64]) -> Result<(), OdeError> {
        self.x.copy_from_slice(&self.last);
        let first = self.iterate(inputs);
        let result = match first {
            Ok(()) => Ok(()),
            Err(_) if self.start != self.last => {
                self.x.copy_from_slice(&self.start);
                self.iterate(inputs)
            }
            Err(e) => Err(e),
        };
        match result {
            Ok(()) => {
                self.last.copy_from_slice(&self.x);
                if let Some((eval, targets)) = &mut self.inner {
                    let status = eval.tape.eval(inputs, &mut self.inner_values, &mut eval.ws);
                    if !status.is_ok() {
                        return Err(OdeError { time: t, block: Some(self.block), message: format!("the inner equations of {} failed to evaluate", self.description) });
                    }
                    for (slot, v) in targets.iter().zip(&self.inner_values) {
                        inputs[*slot as usize] = *v;
                    }
                }
                Ok(())
            }
            Err(why) => Err(OdeError { time: t, block: Some(self.block), message: format!("{} did not converge: {why}", self.description) }),
        }
    }

    /// Newton's method from `self.x`, leaving the solution in `self.x` and in the tearing slots.
    fn iterate(&mut self, inputs: &mut [f64]) -> Result<(), String> {
        let k = self.tears.len();
        for (slot, v) in self.tears.iter().zip(&self.x) {
            inputs[*slot as usize] = *v;
        }
        if !Self::residual_into(&mut self.residual, inputs, &mut self.r) {
            return Err("the residual is not finite at the first guess".into());
        }
        let mut norm = max_abs(&self.r);
        for _ in 0..MAX_NEWTON_ITERATIONS {
            if norm == 0.0 {
                return Ok(());
            }
            let status = self.residual.tape.jacobian(inputs, &self.tears, &mut self.jac, &mut self.residual.ws);
            if !status.is_ok() {
                return Err("the Jacobian could not be evaluated".into());
            }
            for (d, r) in self.dx.iter_mut().zip(&self.r) {
                *d = -r;
            }
            if !lu_solve(&mut self.jac, &mut self.dx, &mut self.pivots, k) {
                return Err(format!("the Jacobian in the tearing variables is singular (residual norm {norm:.3e})"));
            }
            // A step this small is converged: the error after it is of the order of its square,
            // and rounding may keep the residual from decreasing any further.
            if self.x.iter().zip(&self.dx).all(|(x, d)| d.abs() <= STEP_TOLERANCE * (1.0 + x.abs())) {
                for ((slot, x), d) in self.tears.iter().zip(self.x.iter_mut()).zip(&self.dx) {
                    *x += d;
                    inputs[*slot as usize] = *x;
                }
                return Ok(());
            }
            // Halve the step while the residual does not decrease (or is not finite).
            let mut lambda = 1.0;
            let mut accepted = false;
            for _ in 0..=MAX_HALVINGS {
                for ((slot, x), d) in self.tears.iter().zip(&self.x).zip(&self.dx) {
                    inputs[*slot as usize] = x + lambda * d;
                }
                if Self::residual_into(&mut self.residual, inputs, &mut self.r_trial) {
                    let trial = max_abs(&self.r_trial);
                    if trial < norm || (lambda == 1.0 && trial <= norm) {
                        norm = trial;
                        accepted = true;
                        break;
                    }
                }
                lambda *= 0.5;
            }
            if !accepted {
                return Err(format!("no step along the Newton direction gives a finite, smaller residual (residual norm {norm:.3e})"));
            }
            for (x, d) in self.x.iter_mut().zip(&self.dx) {
                *x += lambda * d;
            }
            std::mem::swap(&mut self.r, &mut self.r_trial);
        }
        Err(format!("{MAX_NEWTON_ITERATIONS} Newton iterations (residual norm {norm:.3e})"))
    }
}

/// The ODE form over a compiled problem's input slice (see [`super::CompiledProblem::ode`]).
pub struct Ode<'a> {
    pub(super) form: &'a mut OdeForm,
    pub(super) inputs: &'a mut [f64],
}

impl Ode<'_> {
    /// Number of states: the length of `x` and `x'`.
    pub fn n_states(&self) -> usize {
        self.form.n_states
    }

    /// Length of the full unknown vector `z` ([`super::CompiledProblem::len`]).
    pub fn len(&self) -> usize {
        self.form.n
    }

    pub fn is_empty(&self) -> bool {
        self.form.n == 0
    }

    /// Writes `x' = f(t, x)` into `xdot`, with the parameters and the discrete state of the
    /// problem. Allocates nothing.
    pub fn rhs(&mut self, t: f64, x: &[f64], xdot: &mut [f64]) -> Result<(), OdeError> {
        let stages = self.form.n_rhs_stages;
        self.form.run(stages, t, x, self.inputs)?;
        self.read_derivatives(t, xdot)
    }

    /// Writes the full `z` of the problem (`x` first, then every other unknown) and `x'` at
    /// `(t, x)`: a consistent point of the residual, for outputs and events.
    pub fn unknowns(&mut self, t: f64, x: &[f64], z: &mut [f64], xdot: &mut [f64]) -> Result<(), OdeError> {
        let stages = self.form.stages.len();
        self.form.run(stages, t, x, self.inputs)?;
        let n = self.form.n;
        if z.len() < n {
            return Err(OdeError { time: t, block: None, message: format!("z has {} components, the problem {n}", z.len()) });
        }
        z[..n].copy_from_slice(&self.inputs[Z_START..Z_START + n]);
        self.read_derivatives(t, xdot)
    }

    fn read_derivatives(&self, t: f64, xdot: &mut [f64]) -> Result<(), OdeError> {
        if xdot.len() < self.form.n_states {
            return Err(OdeError { time: t, block: None, message: format!("x' has {} components, the problem {} states", xdot.len(), self.form.n_states) });
        }
        for (d, slot) in xdot.iter_mut().zip(&self.form.derivative_slots) {
            *d = self.inputs[*slot as usize];
        }
        Ok(())
    }
}
