//! The compiled problem: a flat model and its structure turned into the numerical DAE
//! `F(t, z, z') = 0` that the solvers integrate, with its start values and outputs.
//!
//! # The unknown vector
//! `z = [x; y]`: `x` are the structure's states (in [`Structure::states`] order), `y` every
//! unknown of the index-1 system ([`Structure::unknowns`]) except the derivatives of states,
//! which are read from `z'` instead. A state whose derivative is itself a state (a chain
//! `x, der(x)` both integrated) gets the extra row `x' - der(x) = 0`. So the system stays square:
//! one row per equation of the structure plus one per such chain link.
//!
//! Rows are ordered so that row `i` is the equation matched to component `i` (for a state, the
//! equation matched to its derivative): a solver failure that names "component `i`", whether it
//! means an unknown or a residual equation, then names the same variable ([`CompiledProblem::z_names`]).
//!
//! # Evaluation
//! The residual is one [`Tape`] compiled from `lhs - rhs` of [`Structure::equations`]; its input
//! slice is `[t, z, z', known values]`. The Jacobian `dF/dz + cj dF/dz'` comes from the tape's
//! forward-mode derivatives. Outputs (every flat variable, eliminated ones through their alias
//! value, parameters through their value) are a second tape over the same inputs.
//!
//! # Events
//! Held relations, `when` clauses, sampled algorithm sections, discrete variables and `pre`
//! values are in [`hybrid`]: the slice past the known values holds the discrete state, which
//! changes only in [`CompiledProblem::handle_event`]. [`CompiledProblem::roots`] gives the
//! zero-crossing functions, [`CompiledProblem::next_time_event`] the sample instants.
//!
//! # Initial equations
//! Initial equations are a second residual tape over the same inputs
//! ([`CompiledProblem::initial_residual`]) with the states they may determine
//! ([`CompiledProblem::free_states`]); the solver's initialization solves them. Initial
//! algorithms run once here, on the start values, with the algorithm compiler: a state they
//! assign gets the initial equation `x = value` on that tape, a discrete variable its initial
//! and `pre` value (`run_initial_algorithms`).
//!
//! # Generated functions and tables
//! The structure's equations may call derivative functions and table partials that index
//! reduction generated; every tape is compiled from the model extended by them
//! ([`DerivedSymbols::compilation_model`]), so the tape compiler reads them like the model's own.
//!
//! # Limits (today)
//! Top-level inputs are refused with [`ErrorCode::NotSupported`]; so are
//! continuous-time algorithm sections (see [`hybrid`]). Consistent initialization (of `y` and
//! `x'` for the given `x`) is the solver's job.

pub mod hybrid;
mod jacobian;
pub mod ode;

use crate::diagnostic::{did_you_mean, Diagnostic, Diagnostics, ErrorCode};
use crate::flat::{BinaryOp, Causality, Expr, FlatModel, VarId, VarKind};
use hybrid::{ActionTarget, ExtraSlots, RelationHolder, SampleClock, WhenTarget, MAX_EVENT_ITERATIONS};
use crate::structure::diff::{DerivedSymbols, Quantity};
use crate::structure::eval::{eval, Env, EvalError};
use crate::structure::system::VarRole;
use crate::structure::Structure;
use crate::tape::{compile_algorithm, compile_outputs, AlgorithmTape, Slot, SlotMap, Tape, TapeError, Workspace};
use std::collections::{BTreeMap, BTreeSet, HashMap};

pub use ode::{Ode, OdeError, OdeForm, OdeUnavailable};

/// Input slot of `t`; `z` follows at [`Z_START`].
const TIME_SLOT: usize = 0;
const Z_START: usize = 1;

/// A parameter value given on the command line (`--set name=value`), applied before the
/// parameters' bindings are evaluated (so parameters bound to it follow it).
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterOverride {
    pub name: String,
    pub value: f64,
}

/// What row `i` of the residual is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Row {
    /// Output `i` of the residual tape (equation `structure.equations[equation]`).
    Equation { equation: usize },
    /// `z'[state] - z[next] = 0`: state `next` is the derivative of state `state`.
    StateChain { state: usize, next: usize },
}

/// Where the matrices' entries lie in the list of [`CompiledProblem::jacobian_pattern`]: column
/// `j` from `start[j]` (the tape's rows, then the state-chain rows), and the two entries of each
/// state-chain row `z'[state] - z[next]`: `(entry in column state, entry in column next, state,
/// next)`.
#[derive(Clone, Debug)]
struct EntryLayout {
    start: Vec<usize>,
    chains: Vec<(usize, usize, usize, usize)>,
}

impl EntryLayout {
    fn new(tape_pattern: &[Vec<usize>], rows: &[Row]) -> Self {
        let mut len: Vec<usize> = tape_pattern.iter().map(Vec::len).collect();
        let mut chains = Vec::new();
        for row in rows {
            if let Row::StateChain { state, next } = *row {
                chains.push((len[state], len[next], state, next));
                len[state] += 1;
                len[next] += 1;
            }
        }
        let start: Vec<usize> = std::iter::once(0).chain(len.iter().scan(0, |sum, l| {
            *sum += l;
            Some(*sum)
        })).collect();
        let chains = chains.into_iter().map(|(a, b, state, next)| (start[state] + a, start[next] + b, state, next)).collect();
        EntryLayout { start, chains }
    }
}

/// The numerical DAE of a model; see the module documentation.
#[derive(Clone, Debug)]
pub struct CompiledProblem {
    model_name: String,
    n_states: usize,
    n_algebraic: usize,
    z_quantities: Vec<Quantity>,
    z_names: Vec<String>,
    rows: Vec<Row>,
    residual_tape: Tape,
    residual_ws: Workspace,
    output_tape: Tape,
    output_ws: Workspace,
    output_names: Vec<String>,
    /// Names and values of the known variables (parameters and constants), in slot order.
    known: Vec<(String, f64)>,
    start: Vec<f64>,
    /// `[t, z, z', known, discrete state]`; `t`, `z`, `z'` rewritten on every call (no
    /// allocation), the discrete state only by the event handler.
    inputs: Vec<f64>,
    jacobian: jacobian::ColoredJacobian,
    entry_layout: EntryLayout,
    events: Events,
    /// The explicitly solved equations of the sorted blocks, in block order, each with the slot
    /// of its unknown: evaluated in turn they give consistent guesses for everything but the
    /// tearing variables and implicit unknowns.
    /// `|nominal|` of each unknown (1 where none is given).
    nominal: Vec<f64>,
    sweep: Vec<SweepGroup>,
    /// The part of `sweep` the event handler needs ([`needed_by`]).
    event_sweep: Vec<SweepGroup>,
    /// Per component of `z`: whether the local error test should weigh it (see
    /// [`CompiledProblem::error_test_mask`]).
    error_test: Vec<bool>,
    /// Residuals of the initial equations (none: `None`), and the states whose start values
    /// they may replace.
    initial_tape: Option<Evaluator>,
    free_states: Vec<usize>,
    /// The ODE form `x' = f(t, x)` over the same inputs, or why there is none.
    ode: Result<OdeForm, OdeUnavailable>,
}

/// The compiled discrete part (see [`hybrid`]).
#[derive(Clone, Debug)]
struct Events {
    /// Discrete variables: name, value slot, `pre` slot.
    discrete: Vec<(String, Slot, Slot)>,
    /// `pre` slots of components of `z`: (component, slot).
    z_pre: Vec<(usize, Slot)>,
    /// Held relations: their slots, the tape of their live values, the tape of their
    /// zero-crossing functions, and a description of each for messages.
    relation_slots: Vec<Slot>,
    relation_ops: Vec<BinaryOp>,
    /// Relations whose zero crossing fired at `crossing_time`, with the value the direction of
    /// the crossing gives and the crossing function's value then: the solver stops on the
    /// root, where the operands are equal and evaluating `a > b` would still give the old value.
    crossings: Vec<(usize, f64, f64)>,
    crossing_time: f64,
    relation_tape: Evaluator,
    root_tape: Evaluator,
    /// `lhs - rhs` of each relation, without the bias of the zero-crossing functions.
    difference_tape: Evaluator,
    relation_text: Vec<String>,
    /// `when` conditions (equation clauses first, then algorithm `when` statements), each with
    /// its fired flag.
    condition_tape: Evaluator,
    fired_slots: Vec<Slot>,
    action_tape: Evaluator,
    clauses: Vec<hybrid::WhenClause>,
    messages: Vec<String>,
    /// Algorithm sections, with the slot each assigned variable's value goes to and the `z`
    /// component each reinit goes to.
    algorithms: Vec<(AlgorithmTape, Workspace, Vec<Option<Slot>>, Vec<Option<usize>>)>,
    samples: Vec<(SampleClock, Slot)>,
    /// Breakpoints of the tables read at `time` (drive cycles, schedules), sorted: time events,
    /// so that no step jumps over a feature of an input.
    breakpoints: Vec<f64>,
    initial_slot: Slot,
    scratch: EventScratch,
    /// The values the outputs read of the discrete state (discrete variables and held
    /// relations) after each event that changed them, for outputs at earlier times.
    history: DiscreteHistory,
}

/// The discrete state over time: `values[k * slots.len()..]` holds the values of `slots` from
/// `times[k]` on (the first entry, at minus infinity, the start values).
#[derive(Clone, Debug, Default)]
struct DiscreteHistory {
    slots: Vec<Slot>,
    times: Vec<f64>,
    values: Vec<f64>,
    /// The current values, and time, `z`, `z'`, while [`CompiledProblem::outputs_during_run`]
    /// uses others.
    saved: Vec<f64>,
    saved_point: Vec<f64>,
}

impl DiscreteHistory {
    fn record(&mut self, t: f64, inputs: &[f64]) {
        let n = self.slots.len();
        if n == 0 {
            return;
        }
        let unchanged = self.values.len() >= n && self.slots.iter().zip(&self.values[self.values.len() - n..]).all(|(s, v)| inputs[*s as usize].to_bits() == v.to_bits());
        if unchanged {
            return;
        }
        self.times.push(t);
        self.values.extend(self.slots.iter().map(|s| inputs[*s as usize]));
    }

    /// Writes into `inputs` the values valid at `t`: just before the events at `t`, or, with
    /// `after_events`, after them.
    fn restore(&self, t: f64, after_events: bool, inputs: &mut [f64]) {
        let n = self.slots.len();
        if n == 0 || self.times.is_empty() {
            return;
        }
        let k = if after_events { self.times.partition_point(|&x| x <= t) } else { self.times.partition_point(|&x| x < t) };
        let k = k.max(1) - 1;
        for (s, v) in self.slots.iter().zip(&self.values[k * n..(k + 1) * n]) {
            inputs[*s as usize] = *v;
        }
    }
}

/// A tape with its workspace.
#[derive(Clone, Debug)]
struct Evaluator {
    tape: Tape,
    ws: Workspace,
}

impl Evaluator {
    fn new(tape: Tape) -> Self {
        Evaluator { ws: tape.workspace(), tape }
    }

    fn eval(&mut self, inputs: &[f64], out: &mut [f64]) -> bool {
        self.tape.eval(inputs, out, &mut self.ws).is_ok()
    }
}

#[derive(Clone, Debug, Default)]
struct EventScratch {
    relations: Vec<f64>,
    roots: Vec<f64>,
    before: Vec<f64>,
    now: Vec<f64>,
    actions: Vec<f64>,
    algorithm: Vec<f64>,
}

/// What caused a call of [`CompiledProblem::handle_event`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventCause {
    /// The start of the simulation, after the consistent initialization: `initial()` is true,
    /// samples starting at the start time fire.
    Initial,
    /// A sample instant announced by [`CompiledProblem::next_time_event`].
    Time,
    /// A zero crossing of root function `index` (see [`CompiledProblem::roots`]); `rising`
    /// when it went from negative to positive.
    Root { index: usize, rising: bool },
}

/// A failure in the event handler.
#[derive(Clone, Debug, PartialEq)]
pub struct EventError {
    pub time: f64,
    pub message: String,
}

impl std::fmt::Display for EventError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at t = {}: {}", self.time, self.message)
    }
}


/// Maps the leaves of the structure's equations to input slots, by the quantity they stand
/// for (the structure's derivative variables lie past the model's ids; this resolves them).
struct QuantitySlots<'a> {
    symbols: &'a DerivedSymbols,
    quantities: HashMap<Quantity, Slot>,
    known: HashMap<VarId, Slot>,
    /// Discrete variables, held relations and fired flags.
    extra: ExtraSlots,
    pres: HashMap<VarId, Slot>,
    samples: Vec<(Expr, Expr, Slot)>,
    initial: Slot,
}

impl SlotMap for QuantitySlots<'_> {
    fn var(&self, v: VarId) -> Option<Slot> {
        if let Some(&s) = self.known.get(&v).or_else(|| self.extra.get(&v)) {
            return Some(s);
        }
        self.quantities.get(&self.symbols.quantity_of_var(v)).copied()
    }
    fn der(&self, v: VarId) -> Option<Slot> {
        self.quantities.get(&self.symbols.quantity_of_der(v)).copied()
    }
    fn pre(&self, v: VarId) -> Option<Slot> {
        self.pres.get(&v).copied()
    }
    fn time(&self) -> Option<Slot> {
        Some(TIME_SLOT as Slot)
    }
    fn initial(&self) -> Option<Slot> {
        Some(self.initial)
    }
    fn sample(&self, start: &Expr, period: &Expr) -> Option<Slot> {
        self.samples.iter().find(|(s, p, _)| s == start && p == period).map(|(_, _, slot)| *slot)
    }
}

fn not_supported(message: impl Into<String>) -> Diagnostic {
    Diagnostic::error(ErrorCode::NotSupported, message).note("see the limits in docs/language.md, \"Simulation\"")
}

fn eval_message(e: &EvalError) -> String {
    match e {
        EvalError::Unbound(name) => format!("`{name}` has no value here"),
        EvalError::UserFunction(name) => format!("calls of user function `{name}` are not evaluated in parameter values yet"),
        EvalError::Local => "a local variable outside its algorithm".into(),
        EvalError::Index(i) => format!("array index {i} out of range"),
        EvalError::UnknownTable(t) => format!("table {t} does not exist"),
        EvalError::BindingCycle(name) => format!("the value of `{name}` depends on itself"),
    }
}

fn tape_error(what: &str, e: TapeError) -> Diagnostic {
    let code = match e {
        TapeError::Unmapped(_) | TapeError::NotAllowed(_) | TapeError::Recursive(_) => ErrorCode::NotSupported,
        _ => ErrorCode::InvalidConstruct,
    };
    Diagnostic::error(code, format!("cannot compile the {what}: {e}"))
}

/// Refuses what the compiled problem does not handle yet (see the module documentation).
fn check_supported(model: &FlatModel, structure: &Structure) -> Result<(), Diagnostics> {
    let mut errors = Vec::new();
    for (i, v) in model.variables.iter().enumerate() {
        let unprovided = structure.roles[i] == VarRole::Known && !matches!(v.kind, VarKind::Parameter | VarKind::Constant);
        if unprovided && v.causality == Causality::Input {
            errors.push(not_supported(format!("top-level input `{}` has no value source in the simulator yet", v.name)).at(v.span, "declared here"));
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors)
    }
}

/// The values of all parameters and constants, with the overrides applied first.
fn known_values(model: &FlatModel, overrides: &[ParameterOverride]) -> Result<BTreeMap<VarId, f64>, Diagnostics> {
    let mut env = Env::new(model);
    let mut errors = Vec::new();
    for o in overrides {
        match model.var_by_name(&o.name) {
            Some(v) if model.var(v).kind == VarKind::Parameter => {
                let var = model.var(v);
                let fits = match var.ty {
                    crate::flat::ScalarType::Real => true,
                    crate::flat::ScalarType::Integer => o.value.fract() == 0.0,
                    crate::flat::ScalarType::Boolean => o.value == 0.0 || o.value == 1.0,
                };
                if fits {
                    env.set(Quantity::new(v, 0), o.value);
                } else {
                    let expected = if var.ty == crate::flat::ScalarType::Boolean { "true or false (1 or 0)" } else { "a whole number" };
                    errors.push(
                        Diagnostic::error(ErrorCode::InvalidModifier, format!("`{}` takes {expected}, not {}", o.name, o.value)).at(var.span, "declared here"),
                    );
                }
            }
            Some(v) => errors.push(
                Diagnostic::error(ErrorCode::InvalidModifier, format!("`{}` is not a parameter; only parameters can be set", o.name))
                    .at(model.var(v).span, "declared here"),
            ),
            None => {
                let parameters = model.variables.iter().filter(|v| v.kind == VarKind::Parameter).map(|v| v.name.as_str());
                let mut d = Diagnostic::error(ErrorCode::UnknownName, format!("the model has no parameter `{}`", o.name));
                if let Some(hint) = did_you_mean(&o.name, parameters) {
                    d = d.help(hint);
                }
                errors.push(d);
            }
        }
    }
    let mut values = BTreeMap::new();
    for (i, v) in model.variables.iter().enumerate() {
        if !matches!(v.kind, VarKind::Parameter | VarKind::Constant) {
            continue;
        }
        let id = VarId(i as u32);
        // Bindings may refer to other parameters: `eval` evaluates those on demand, and the
        // overrides set above take precedence over their bindings.
        match eval(&Expr::Var(id), &env) {
            Ok(x) => {
                values.insert(id, x);
                env.set(Quantity::new(id, 0), x);
            }
            Err(e) => errors.push(
                Diagnostic::error(ErrorCode::Evaluation, format!("cannot evaluate `{}`: {}", v.name, eval_message(&e))).at(v.span, "declared here"),
            ),
        }
    }
    if errors.is_empty() {
        Ok(values)
    } else {
        Err(errors)
    }
}

/// The input slots past the known values, handed out in order with their initial values.
struct DiscreteLayout {
    first: usize,
    values: Vec<f64>,
}

impl DiscreteLayout {
    fn new(first: usize) -> Self {
        DiscreteLayout { first, values: Vec::new() }
    }

    fn push(&mut self, value: f64) -> Slot {
        self.values.push(value);
        (self.first + self.values.len() - 1) as Slot
    }
}

/// For each of `quantities`: true for states and for unknowns that depend on a derivative (a
/// derivative themselves, or solved, through the sorted blocks, from an equation that uses one).
/// The others are functions of the states and time alone.
fn derivative_dependent<'q>(structure: &Structure, quantities: impl Iterator<Item = &'q Quantity>) -> Vec<bool> {
    let states: BTreeSet<Quantity> = structure.states.iter().copied().collect();
    let mut dependent: BTreeSet<Quantity> = structure.unknowns.iter().filter(|q| q.order > 0).copied().collect();
    for block in &structure.blocks {
        let uses_derivative = block.equations.iter().any(|&e| structure.incidence[e].iter().any(|q| dependent.contains(q)));
        if uses_derivative {
            dependent.extend(block.unknowns.iter().copied());
        }
    }
    quantities.map(|q| states.contains(q) || dependent.contains(q)).collect()
}

/// `e` with every unknown that has an entry in `solutions` replaced by its solution, recursively
/// (memoized in `done`, so shared chains are built once).
fn inline_solutions(e: &Expr, solutions: &HashMap<Quantity, &Expr>, symbols: &DerivedSymbols, done: &mut HashMap<Quantity, Expr>) -> Expr {
    crate::structure::expr::rewrite(e, &mut |x| {
        let Expr::Var(_) = x else { return None };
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

/// Consecutive explicitly solved equations of which none reads another's unknown, as one
/// tape: one evaluation per group instead of one per equation (the sweep runs in every
/// event iteration, and a controller sampled every 10 ms makes those most of a run).
#[derive(Clone, Debug)]
struct SweepGroup {
    tape: Evaluator,
    slots: Vec<Slot>,
    out: Vec<f64>,
    /// The equations one by one, for a group whose tape fails as a whole.
    single: Vec<Evaluator>,
}

impl SweepGroup {
    /// Groups the equations `(tape, slot)` in their order (each tape has one output).
    fn group(equations: Vec<(Expr, Tape, Slot)>, slots: &QuantitySlots<'_>, model: &FlatModel) -> Result<Vec<SweepGroup>, TapeError> {
        let mut groups = Vec::new();
        let mut current: Vec<(Expr, Tape, Slot)> = Vec::new();
        let close = |current: &mut Vec<(Expr, Tape, Slot)>, groups: &mut Vec<SweepGroup>| -> Result<(), TapeError> {
            if current.is_empty() {
                return Ok(());
            }
            let exprs: Vec<Expr> = current.iter().map(|(e, _, _)| e.clone()).collect();
            let tape = compile_outputs(&exprs, slots, model)?;
            let (slots, single): (Vec<Slot>, Vec<Evaluator>) = current.drain(..).map(|(_, tape, slot)| (slot, Evaluator::new(tape))).unzip();
            groups.push(SweepGroup { out: vec![0.0; slots.len()], tape: Evaluator::new(tape), slots, single });
            Ok(())
        };
        for (e, tape, slot) in equations {
            if tape.input_slots().any(|d| current.iter().any(|(_, _, s)| *s == d)) {
                close(&mut current, &mut groups)?;
            }
            current.push((e, tape, slot));
        }
        close(&mut current, &mut groups)?;
        Ok(groups)
    }
}

/// The explicit equations (in order) whose unknowns the `readers` read, directly or through
/// other explicit equations: all that an event handler needs swept (the report variables and
/// energy integrands of a vehicle model, most of its equations, are not).
fn needed_by<'a>(equations: &[(Expr, Tape, Slot)], readers: impl IntoIterator<Item = &'a Tape>) -> Vec<(Expr, Tape, Slot)> {
    let mut needed: BTreeSet<Slot> = readers.into_iter().flat_map(|t| t.input_slots()).collect();
    let mut kept: Vec<(Expr, Tape, Slot)> = Vec::new();
    for (e, tape, slot) in equations.iter().rev() {
        if needed.contains(slot) {
            needed.extend(tape.input_slots());
            kept.push((e.clone(), tape.clone(), *slot));
        }
    }
    kept.reverse();
    kept
}

/// Evaluates the explicitly solved equations in order, each writing its unknown's slot (see
/// [`CompiledProblem::sweep_explicit_equations`]); values that are not finite are not written.
fn sweep(groups: &mut [SweepGroup], inputs: &mut [f64]) {
    let mut value = [0.0];
    for group in groups {
        if group.tape.eval(inputs, &mut group.out) {
            for (&slot, &x) in group.slots.iter().zip(&group.out) {
                if x.is_finite() {
                    inputs[slot as usize] = x;
                }
            }
            continue;
        }
        for (evaluator, &slot) in group.single.iter_mut().zip(&group.slots) {
            if evaluator.eval(inputs, &mut value) && value[0].is_finite() {
                inputs[slot as usize] = value[0];
            }
        }
    }
}

/// `|nominal|` of each unknown (the attribute evaluated with the parameters; 1 where none is
/// given and for derivatives); a nominal that is zero or not finite is an error at the variable.
fn nominal_values<'q>(model: &FlatModel, quantities: impl Iterator<Item = &'q Quantity>, known: &BTreeMap<VarId, f64>) -> Result<Vec<f64>, Diagnostics> {
    let env = start_env(model, known);
    let mut errors = Vec::new();
    let mut nominal = Vec::new();
    for q in quantities {
        let var = model.var(q.var);
        let value = match &var.nominal {
            Some(e) if q.order == 0 => match eval(e, &env) {
                Ok(x) if x.is_finite() && x != 0.0 => x.abs(),
                Ok(x) => {
                    errors.push(Diagnostic::error(ErrorCode::Evaluation, format!("the nominal value of `{}` is {x}; it must be finite and nonzero", var.name)).at(var.span, "declared here"));
                    1.0
                }
                Err(err) => {
                    errors.push(Diagnostic::error(ErrorCode::Evaluation, format!("cannot evaluate the nominal value of `{}`: {}", var.name, eval_message(&err))).at(var.span, "declared here"));
                    1.0
                }
            },
            _ => 1.0,
        };
        nominal.push(value);
    }
    if errors.is_empty() {
        Ok(nominal)
    } else {
        Err(errors)
    }
}

/// An evaluation environment with the parameter values, for start values and sample clocks.
fn start_env<'m>(model: &'m FlatModel, known: &BTreeMap<VarId, f64>) -> Env<'m> {
    let mut env = Env::new(model);
    for (v, x) in known {
        env.set(Quantity::new(*v, 0), *x);
    }
    env
}

impl CompiledProblem {
    /// Compiles `model` with its `structure`; `overrides` replace parameter values.
    pub fn new(model: &FlatModel, structure: &Structure, overrides: &[ParameterOverride]) -> Result<CompiledProblem, Diagnostics> {
        check_supported(model, structure)?;
        // The structure's equations may call derivative functions and table partials it
        // generated: the tapes are compiled from the model extended by them.
        let extended = structure.symbols.compilation_model(model);
        let model = extended.as_ref().unwrap_or(model);
        let known = known_values(model, overrides)?;

        // z = [states; unknowns without the states' derivatives].
        let states = &structure.states;
        let state_index: HashMap<Quantity, usize> = states.iter().enumerate().map(|(i, q)| (*q, i)).collect();
        let state_derivatives: HashMap<Quantity, usize> =
            states.iter().enumerate().filter(|(_, q)| !state_index.contains_key(&q.derivative())).map(|(i, q)| (q.derivative(), i)).collect();
        let algebraic: Vec<Quantity> = structure.unknowns.iter().filter(|q| !state_derivatives.contains_key(q)).copied().collect();
        let n_states = states.len();
        let n = n_states + algebraic.len();
        let zp_start = Z_START + n;
        let known_start = zp_start + n;

        let mut quantities: HashMap<Quantity, Slot> = HashMap::new();
        for (i, q) in states.iter().chain(&algebraic).enumerate() {
            quantities.insert(*q, (Z_START + i) as Slot);
        }
        for (q, &i) in &state_derivatives {
            quantities.insert(*q, (zp_start + i) as Slot);
        }
        let known_slots: HashMap<VarId, Slot> = known.keys().enumerate().map(|(k, v)| (*v, (known_start + k) as Slot)).collect();
        let mut layout = DiscreteLayout::new(known_start + known.len());
        let zero_slot = layout.push(0.0);
        // Derivatives of discrete variables and parameters (from differentiated equations) are
        // zero between events.
        for q in &structure.known_derivatives {
            quantities.insert(*q, zero_slot);
        }

        // Discrete variables: assigned in `when` clauses or algorithms (known to the equations).
        let start_env = start_env(model, &known);
        let mut extra: ExtraSlots = HashMap::new();
        let mut discrete_vars = Vec::new();
        let mut errors = Vec::new();
        for (i, v) in model.variables.iter().enumerate() {
            if structure.roles[i] != VarRole::Known || matches!(v.kind, VarKind::Parameter | VarKind::Constant) {
                continue;
            }
            let id = VarId(i as u32);
            let value = match &v.start {
                Some(e) => eval(e, &start_env).unwrap_or_else(|err| {
                    errors.push(
                        Diagnostic::error(ErrorCode::Evaluation, format!("cannot evaluate the start value of `{}`: {}", v.name, eval_message(&err)))
                            .at(v.span, "declared here"),
                    );
                    0.0
                }),
                None => 0.0,
            };
            extra.insert(id, layout.push(value));
            discrete_vars.push(id);
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let z_index: HashMap<Quantity, usize> = states.iter().chain(&algebraic).enumerate().map(|(i, q)| (*q, i)).collect();
        let is_continuous = |v: VarId| v.0 < hybrid::SYNTHETIC_ID_BASE && !known_slots.contains_key(&v) && !extra.contains_key(&v);
        let substitute = |e: &Expr| structure.aliases.substitute(e);

        // Algorithms (run at events), with the conditions of their `when` statements replaced by
        // fired flags; the equations' `when` clauses.
        let whens = hybrid::when_exprs(model, &substitute);
        let mut holder = RelationHolder::new(&is_continuous);
        let mut conditions = whens.conditions.clone();
        let mut algorithms = Vec::new();
        let mut fired_ids = Vec::new();
        for alg in &model.algorithms {
            let mut alg = alg.clone();
            hybrid::map_statement_exprs(&mut alg.body, &mut |e| substitute(e));
            if let Some(span) = hybrid::continuous_read_outside_when(&alg, &is_continuous) {
                errors.push(
                    not_supported("this statement reads a continuous variable outside a `when` statement: algorithm sections run at events only")
                        .at(span, "continuous-time algorithm statement")
                        .help("put the statements inside `when sample(0, T) then ... end when`, or write them as equations"),
                );
                continue;
            }
            hybrid::rewrite_algorithm_whens(&mut alg.body, &mut |c| {
                conditions.push(c.clone());
                let id = holder.fresh_id();
                fired_ids.push((conditions.len() - 1, id));
                id
            });
            algorithms.push(alg);
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let conditions: Vec<Expr> = conditions.iter().map(|c| holder.hold(c)).collect();

        // Residual and outputs, with relations held.
        let equation_of: HashMap<Quantity, usize> = structure.matching.iter().enumerate().map(|(e, q)| (*q, e)).collect();
        let mut rows = Vec::with_capacity(n);
        for (i, q) in states.iter().enumerate() {
            let row = match state_index.get(&q.derivative()) {
                Some(&next) => Some(Row::StateChain { state: i, next }),
                None => equation_of.get(&q.derivative()).map(|&equation| Row::Equation { equation }),
            };
            rows.push(row);
        }
        rows.extend(algebraic.iter().map(|q| equation_of.get(q).map(|&equation| Row::Equation { equation })));
        let rows: Vec<Row> = rows.into_iter().collect::<Option<_>>().ok_or_else(|| {
            vec![Diagnostic::error(ErrorCode::InvalidConstruct, "internal error: the structure's matching does not cover every unknown of the simulation")]
        })?;
        if rows.iter().filter(|r| matches!(r, Row::Equation { .. })).count() != structure.equations.len() {
            return Err(vec![Diagnostic::error(ErrorCode::InvalidConstruct, "internal error: equations and simulation unknowns do not pair up")]);
        }
        // Chain rows are filled in by hand after the tape ran; they hold a zero on the tape.
        let residuals: Vec<Expr> = rows
            .iter()
            .map(|r| match r {
                Row::Equation { equation } => holder.hold(&structure.equations[*equation].residual()),
                Row::StateChain { .. } => Expr::Const(0.0),
            })
            .collect();
        let mut output_exprs = Vec::with_capacity(model.variables.len());
        let mut output_names = Vec::with_capacity(model.variables.len());
        for (i, v) in model.variables.iter().enumerate() {
            let id = VarId(i as u32);
            output_exprs.push(holder.hold(&structure.aliases.value_of(id).unwrap_or(Expr::Var(id))));
            output_names.push(v.name.clone());
        }
        let action_exprs: Vec<Expr> = whens.actions.iter().map(|(e, _)| holder.hold(e)).collect();
        let mut sweep_exprs = Vec::new();
        for block in &structure.blocks {
            let solved: Vec<&crate::structure::blt::SolvedEquation> = match &block.kind {
                crate::structure::blt::BlockKind::Explicit(s) => vec![s],
                crate::structure::blt::BlockKind::Torn(l) => l.inner.iter().collect(),
                crate::structure::blt::BlockKind::Implicit { .. } => Vec::new(),
            };
            for s in solved {
                sweep_exprs.push((holder.hold(&s.solution), s.unknown));
            }
        }
        let ode_plan = ode::plan(model, structure, &mut |e| holder.hold(e));
        let relations = std::mem::take(&mut holder.relations);

        // Slots of the discrete state: held relations, fired flags, `pre` values, samples.
        let relation_slots: Vec<Slot> = relations.iter().map(|_| layout.push(0.0)).collect();
        for (r, &slot) in relations.iter().zip(&relation_slots) {
            extra.insert(r.id, slot);
        }
        let mut fired_slots = vec![zero_slot; conditions.len()];
        for slot in fired_slots.iter_mut() {
            *slot = layout.push(0.0);
        }
        for &(k, id) in &fired_ids {
            extra.insert(id, fired_slots[k]);
        }
        let mut pre_reads = BTreeSet::new();
        let mut sample_calls = Vec::new();
        let every_expr = residuals.iter().chain(&output_exprs).chain(&conditions).chain(&action_exprs);
        for e in every_expr {
            hybrid::collect_pre_reads(e, &mut pre_reads);
            hybrid::collect_samples(e, &mut sample_calls);
        }
        for alg in &algorithms {
            let mut body = alg.body.clone();
            hybrid::map_statement_exprs(&mut body, &mut |e| {
                hybrid::collect_pre_reads(e, &mut pre_reads);
                hybrid::collect_samples(e, &mut sample_calls);
                e.clone()
            });
        }
        let mut pres: HashMap<VarId, Slot> = HashMap::new();
        let mut discrete = Vec::new();
        for &v in &discrete_vars {
            let slot = extra[&v];
            let pre = layout.push(layout.values[slot as usize - layout.first]);
            pres.insert(v, pre);
            discrete.push((model.var(v).name.clone(), slot, pre));
        }
        let mut z_pre = Vec::new();
        for v in pre_reads {
            if pres.contains_key(&v) {
                continue;
            }
            if let Some(&i) = z_index.get(&structure.symbols.quantity_of_var(v)) {
                let pre = layout.push(0.0);
                pres.insert(v, pre);
                z_pre.push((i, pre));
            }
        }
        let mut samples = Vec::new();
        let mut sample_slots = Vec::new();
        for (start, period) in sample_calls {
            let value = |e: &Expr| eval(e, &start_env).ok().filter(|x| x.is_finite());
            match (value(&start), value(&period)) {
                (Some(t0), Some(dt)) if dt > 0.0 => {
                    let slot = layout.push(0.0);
                    samples.push((SampleClock { start: t0, period: dt }, slot));
                    sample_slots.push((start, period, slot));
                }
                _ => errors.push(Diagnostic::error(
                    ErrorCode::Evaluation,
                    format!(
                        "`sample({}, {})` needs a start and a positive period known before the simulation",
                        model.expr_to_string(&start, &[]),
                        model.expr_to_string(&period, &[])
                    ),
                )),
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let initial_slot = layout.push(0.0);
        let mut breakpoints = Vec::new();
        for e in residuals.iter().chain(&conditions).chain(&action_exprs) {
            e.visit(&mut |x| {
                if let Expr::Table(t, args) = x {
                    if let (Some(table), [Expr::Time]) = (model.tables.get(t.index()), &args[..]) {
                        // A partial derivative of a table of time jumps at the same breakpoints.
                        let data = match &table.data {
                            crate::tables::TableData::Partial { base, .. } => &**base,
                            data => data,
                        };
                        if let crate::tables::TableData::OneD(d) = data {
                            breakpoints.extend(d.x.iter().copied().filter(|b| b.is_finite()));
                        }
                    }
                }
            });
        }
        breakpoints.sort_by(f64::total_cmp);
        breakpoints.dedup();
        let slots = QuantitySlots { symbols: &structure.symbols, quantities, known: known_slots, extra, pres, samples: sample_slots, initial: initial_slot };

        let residual_tape = compile_outputs(&residuals, &slots, model).map_err(|e| vec![tape_error("residual", e)])?;
        let output_tape = compile_outputs(&output_exprs, &slots, model).map_err(|e| vec![tape_error("outputs", e)])?;
        let relation_tape = compile_outputs(&relations.iter().map(|r| Expr::binary(r.op, r.lhs.clone(), r.rhs.clone())).collect::<Vec<_>>(), &slots, model)
            .map_err(|e| vec![tape_error("relations", e)])?;
        // The zero-crossing functions see algebraic unknowns that are functions of the states
        // and time through their explicit solutions: root location interpolates `z` linearly
        // over a step, which would bend `u = sin(time)` into a chord.
        let error_test = derivative_dependent(structure, states.iter().chain(&algebraic));
        let z_quantities: Vec<Quantity> = states.iter().chain(&algebraic).copied().collect();
        let follows_states: BTreeSet<Quantity> = z_quantities.iter().zip(&error_test).filter(|(_, t)| !**t).map(|(q, _)| *q).collect();
        let solutions: HashMap<Quantity, &Expr> = sweep_exprs.iter().filter(|(_, q)| follows_states.contains(q)).map(|(e, q)| (*q, e)).collect();
        let mut inlined = HashMap::new();
        let differences: Vec<Expr> = relations
            .iter()
            .map(|r| inline_solutions(&Expr::binary(BinaryOp::Sub, r.lhs.clone(), r.rhs.clone()), &solutions, &structure.symbols, &mut inlined))
            .collect();
        let difference_tape = compile_outputs(&differences, &slots, model).map_err(|e| vec![tape_error("relations", e)])?;
        let root_tape = compile_outputs(&relations.iter().zip(&differences).map(|(r, d)| hybrid::zero_crossing(r, d)).collect::<Vec<_>>(), &slots, model)
            .map_err(|e| vec![tape_error("zero-crossing functions", e)])?;
        let condition_tape = compile_outputs(&conditions, &slots, model).map_err(|e| vec![tape_error("`when` conditions", e)])?;
        let action_tape = compile_outputs(&action_exprs, &slots, model).map_err(|e| vec![tape_error("`when` actions", e)])?;
        // Initial algorithms run once, now, on the start values; what they assign to states
        // becomes initial equations, to discrete variables their initial values.
        let start = start_values(model, structure, states.iter().chain(&algebraic), &known)?;
        let mut initial_inputs = vec![0.0; layout.first];
        for (k, x) in known.values().enumerate() {
            initial_inputs[known_start + k] = *x;
        }
        for (i, x) in start.iter().enumerate() {
            initial_inputs[Z_START + i] = *x;
        }
        initial_inputs.extend_from_slice(&layout.values);
        initial_inputs[initial_slot as usize] = 1.0;
        let assignments = run_initial_algorithms(model, structure, &slots, &substitute, &initial_inputs)?;
        for &(v, value) in &assignments.discrete {
            for slot in [slots.extra.get(&v), slots.pres.get(&v)].into_iter().flatten() {
                layout.values[*slot as usize - layout.first] = value;
            }
        }
        let (initial_tape, free_states) = compile_initial_equations(model, structure, &slots, &substitute, &assignments.states)?;
        let mut sweep = Vec::new();
        for (e, q) in &sweep_exprs {
            let Some(&slot) = slots.quantities.get(q) else { continue };
            let tape = compile_outputs(std::slice::from_ref(e), &slots, model).map_err(|e| vec![tape_error("explicit solutions", e)])?;
            sweep.push((e.clone(), tape, slot));
        }
        let sweep_equations = sweep;
        let sweep = SweepGroup::group(sweep_equations.clone(), &slots, model).map_err(|e| vec![tape_error("explicit solutions", e)])?;

        let state_of = |v: VarId, span: crate::source::Span| -> Result<usize, Diagnostic> {
            let q = structure.symbols.quantity_of_var(v);
            state_index.get(&q).copied().ok_or_else(|| {
                hybrid::unsupported(format!("`reinit({}, ...)`: `{}` is not a state of the simulation", model.var(v).name, model.var(v).name), span, "this reinit")
            })
        };
        let mut clauses = Vec::new();
        for branches in &whens.clauses {
            let mut compiled = Vec::new();
            for (condition, actions) in branches {
                let mut targets = Vec::new();
                for &a in actions {
                    let target = match whens.actions[a].1 {
                        WhenTarget::Assign(v) => match slots.extra.get(&v) {
                            Some(&slot) => ActionTarget::Discrete(slot),
                            None => {
                                errors.push(Diagnostic::error(ErrorCode::InvalidConstruct, format!("internal error: `{}` has no discrete slot", model.var(v).name)));
                                continue;
                            }
                        },
                        WhenTarget::Reinit(v, span) => match state_of(v, span) {
                            Ok(i) => ActionTarget::State(i),
                            Err(d) => {
                                errors.push(d);
                                continue;
                            }
                        },
                        WhenTarget::Assert(m) => ActionTarget::Assert(m),
                    };
                    targets.push((a, target));
                }
                compiled.push((*condition, targets));
            }
            clauses.push(hybrid::WhenClause { branches: compiled });
        }
        let mut compiled_algorithms = Vec::new();
        for (alg, source) in algorithms.iter().zip(&model.algorithms) {
            let tape = compile_algorithm(alg, &slots, model).map_err(|e| vec![tape_error("algorithm", e)])?;
            let assigned = tape.assigned.iter().map(|v| slots.extra.get(v).copied()).collect();
            let mut reinits = Vec::new();
            for &v in &tape.reinits {
                match state_of(v, source.span) {
                    Ok(i) => reinits.push(Some(i)),
                    Err(d) => errors.push(d),
                }
            }
            let ws = tape.tape.workspace();
            compiled_algorithms.push((tape, ws, assigned, reinits));
        }
        if !errors.is_empty() {
            return Err(errors);
        }

        let z_names: Vec<String> = states.iter().chain(&algebraic).map(|q| structure.name(model, *q)).collect();
        let nominal = nominal_values(model, states.iter().chain(&algebraic), &known)?;

        let start_of = |q: Quantity| z_index.get(&q).map_or(0.0, |&i| start[i]);
        let ode = ode_plan.and_then(|plan| OdeForm::compile(plan, model, structure, &slots, n_states, n, &start_of));

        let mut inputs = vec![0.0; layout.first];
        for (k, x) in known.values().enumerate() {
            inputs[known_start + k] = *x;
        }
        inputs.extend_from_slice(&layout.values);
        let jacobian = jacobian::ColoredJacobian::new(&residual_tape, n, n_states, Z_START, zp_start);
        let entry_layout = EntryLayout::new(jacobian.pattern(), &rows);
        let relation_text = relations.iter().map(|r| model.expr_to_string(&Expr::binary(r.op, r.lhs.clone(), r.rhs.clone()), &[])).collect();
        let scratch = EventScratch {
            relations: vec![0.0; relations.len()],
            roots: vec![0.0; relations.len()],
            before: vec![0.0; conditions.len()],
            now: vec![0.0; conditions.len()],
            actions: vec![0.0; action_exprs.len()],
            algorithm: Vec::new(),
        };
        let readers = [&relation_tape, &difference_tape, &condition_tape, &action_tape].into_iter().chain(compiled_algorithms.iter().map(|(a, ..)| &a.tape));
        let event_sweep = SweepGroup::group(needed_by(&sweep_equations, readers), &slots, model).map_err(|e| vec![tape_error("explicit solutions", e)])?;
        let events = Events {
            discrete,
            z_pre,
            relation_slots,
            relation_ops: relations.iter().map(|r| r.op).collect(),
            crossings: Vec::new(),
            crossing_time: f64::NAN,
            relation_tape: Evaluator::new(relation_tape),
            root_tape: Evaluator::new(root_tape),
            difference_tape: Evaluator::new(difference_tape),
            relation_text,
            condition_tape: Evaluator::new(condition_tape),
            fired_slots,
            action_tape: Evaluator::new(action_tape),
            clauses,
            messages: whens.messages,
            algorithms: compiled_algorithms,
            samples,
            breakpoints,
            initial_slot,
            scratch,
            history: DiscreteHistory::default(),
        };
        let mut events = events;
        events.history.slots = events.discrete.iter().map(|(_, slot, _)| *slot).chain(events.relation_slots.iter().copied()).collect();
        events.history.record(f64::NEG_INFINITY, &inputs);
        Ok(CompiledProblem {
            model_name: model.name.clone(),
            n_states,
            n_algebraic: algebraic.len(),
            z_quantities: states.iter().chain(&algebraic).copied().collect(),
            z_names,
            rows,
            residual_ws: residual_tape.workspace(),
            residual_tape,
            output_ws: output_tape.workspace(),
            output_tape,
            output_names,
            known: known.iter().map(|(v, x)| (model.var(*v).name.clone(), *x)).collect(),
            start,
            nominal,
            inputs,
            entry_layout,
            jacobian,
            events,
            sweep,
            event_sweep,
            error_test,
            initial_tape,
            free_states,
            ode,
        })
    }

    pub fn model_name(&self) -> &str {
        &self.model_name
    }

    /// Number of differential states (the leading components of `z`).
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of algebraic components of `z`.
    pub fn n_algebraic(&self) -> usize {
        self.n_algebraic
    }

    /// Length of `z`, `z'` and the residual.
    pub fn len(&self) -> usize {
        self.n_states + self.n_algebraic
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The quantity each component of `z` stands for (the derivative of state `i` is `z'[i]`).
    pub fn z_quantities(&self) -> &[Quantity] {
        &self.z_quantities
    }

    /// The name of the quantity each component of `z` stands for (`C1.v`, `der(car.v)`, ...); also the
    /// variable of residual row `i` (see the module documentation).
    pub fn z_names(&self) -> &[String] {
        &self.z_names
    }

    /// Start values of `z`: `start` attributes (merged over alias classes), 0 where none is given.
    pub fn start_values(&self) -> &[f64] {
        &self.start
    }

    /// Nominal magnitudes of the unknowns `z` (the `nominal` attribute; 1 where none is given):
    /// the solvers scale their absolute tolerance by them.
    pub fn nominal_values(&self) -> &[f64] {
        &self.nominal
    }

    /// Values of the parameters and constants (after overrides), by name.
    pub fn known_values(&self) -> &[(String, f64)] {
        &self.known
    }

    fn load_inputs(&mut self, t: f64, z: &[f64], zp: &[f64]) -> bool {
        let n = self.len();
        if z.len() < n || zp.len() < n {
            return false;
        }
        self.inputs[TIME_SLOT] = t;
        self.inputs[Z_START..Z_START + n].copy_from_slice(&z[..n]);
        self.inputs[Z_START + n..Z_START + 2 * n].copy_from_slice(&zp[..n]);
        true
    }

    /// Writes `F(t, z, z')` into `res`. A failed evaluation (or slices of the wrong length)
    /// writes NaN, which the solvers take as "retry with a smaller step". Allocates nothing.
    pub fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        if !self.load_inputs(t, z, zp) || !self.residual_tape.eval(&self.inputs, res, &mut self.residual_ws).is_ok() {
            res.iter_mut().for_each(|r| *r = f64::NAN);
            return;
        }
        for (i, row) in self.rows.iter().enumerate() {
            if let Row::StateChain { state, next } = *row {
                res[i] = zp[state] - z[next];
            }
        }
    }

    /// Writes the iteration matrix `dF/dz + cj dF/dz'` into `jac`, column-major `n x n`.
    /// Returns false when the evaluation failed. Allocates nothing.
    pub fn jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, jac: &mut [f64]) -> bool {
        self.seeded_matrix(t, z, zp, |_| (1.0, cj), jac)
    }

    /// Writes the matrix of the consistent initialization, `[dF/dx' | dF/dy]` (the unknowns
    /// are the states' derivatives and the other unknowns), into `jac`, column-major `n x n`:
    /// one set of sweeps where `dF/dz` and `dF/dz'` separately took two.
    pub fn initialization_jacobian(&mut self, t: f64, z: &[f64], zp: &[f64], jac: &mut [f64]) -> bool {
        let ns = self.n_states();
        self.seeded_matrix(t, z, zp, |j| if j < ns { (0.0, 1.0) } else { (1.0, 0.0) }, jac)
    }

    /// The rows each column of the matrices above can reach (the tape's dependencies and the
    /// state-chain rows): the structural sparsity pattern.
    pub fn jacobian_pattern(&self) -> Vec<Vec<usize>> {
        let mut rows = self.jacobian.pattern().to_vec();
        for (i, row) in self.rows.iter().enumerate() {
            if let Row::StateChain { state, next } = *row {
                rows[state].push(i);
                rows[next].push(i);
            }
        }
        rows
    }

    /// The iteration matrix (`init` false) or the initialization matrix (`init` true) as the
    /// entries of [`jacobian_pattern`](Self::jacobian_pattern), column by column (the values of
    /// [`jacobian`](Self::jacobian) and [`initialization_jacobian`](Self::initialization_jacobian)
    /// at those places, bit for bit; a row listed twice has two entries that add up to it).
    /// False when the evaluation failed or `entries` does not fit the pattern.
    pub fn jacobian_entries(&mut self, t: f64, z: &[f64], zp: &[f64], cj: f64, init: bool, entries: &mut [f64]) -> bool {
        let ns = self.n_states();
        let seed = move |j: usize| match (init, j < ns) {
            (false, _) => (1.0, cj),
            (true, true) => (0.0, 1.0),
            (true, false) => (1.0, 0.0),
        };
        if self.entry_layout.start.last() != Some(&entries.len()) || !self.load_inputs(t, z, zp) {
            return false;
        }
        let layout = &self.entry_layout;
        if !self.jacobian.entries(&self.residual_tape, &self.inputs, seed, &layout.start, entries, &mut self.residual_ws).is_ok() {
            return false;
        }
        for &(a, b, state, next) in &layout.chains {
            entries[a] = seed(state).1;
            entries[b] = -seed(next).0;
        }
        true
    }

    /// Column `j` of `jac` = `a_j dF/dz_j + b_j dF/dz'_j` with `(a_j, b_j) = seed(j)`.
    fn seeded_matrix(&mut self, t: f64, z: &[f64], zp: &[f64], seed: impl Fn(usize) -> (f64, f64), jac: &mut [f64]) -> bool {
        let n = self.len();
        if jac.len() < n * n || !self.load_inputs(t, z, zp) {
            return false;
        }
        if !self.jacobian.matrix(&self.residual_tape, &self.inputs, &seed, jac, &mut self.residual_ws).is_ok() {
            return false;
        }
        for (i, row) in self.rows.iter().enumerate() {
            if let Row::StateChain { state, next } = *row {
                jac[state * n + i] += seed(state).1;
                jac[next * n + i] -= seed(next).0;
            }
        }
        true
    }

    /// The ODE form `x' = f(t, x)` over this problem's parameters and discrete state (see
    /// [`ode`]), or why the structure has none.
    pub fn ode(&mut self) -> Result<Ode<'_>, OdeUnavailable> {
        match &mut self.ode {
            Ok(form) => Ok(Ode { form, inputs: &mut self.inputs }),
            Err(e) => Err(e.clone()),
        }
    }

    /// The compiled ODE form (dimensions, Newton blocks), or why there is none.
    pub fn ode_form(&self) -> Result<&OdeForm, &OdeUnavailable> {
        self.ode.as_ref()
    }

    /// Number of initial equations (`initial equation` sections).
    pub fn n_initial_equations(&self) -> usize {
        self.initial_tape.as_ref().map_or(0, |e| e.tape.n_outputs())
    }

    /// The states (indices into `z`) whose start values are guesses: those without
    /// `fixed = true`, and the derivative states of chains. The initial equations determine as
    /// many of them as they number; the others keep their start values.
    pub fn free_states(&self) -> &[usize] {
        &self.free_states
    }

    /// Residuals `lhs - rhs` of the initial equations at `(t, z, z')` into `res`; false (and
    /// NaN) when the evaluation failed.
    pub fn initial_residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) -> bool {
        let ok = self.load_inputs(t, z, zp) && self.initial_tape.as_mut().is_some_and(|e| e.eval(&self.inputs, res));
        if !ok {
            res.iter_mut().for_each(|r| *r = f64::NAN);
        }
        ok
    }

    /// Tangent sweeps of the residual per iteration matrix (columns with disjoint rows share one).
    pub fn jacobian_sweeps(&self) -> usize {
        self.jacobian.sweeps()
    }

    /// Names of the outputs: every flat variable, in model order.
    pub fn output_names(&self) -> &[String] {
        &self.output_names
    }

    /// Values of every flat variable at `(t, z)` into `out` (same order as
    /// [`CompiledProblem::output_names`]): unknowns from `z`, eliminated variables through their
    /// alias values, parameters and constants their values. Returns false if the evaluation
    /// failed (then `out` holds NaN).
    pub fn outputs(&mut self, t: f64, z: &[f64], out: &mut [f64]) -> bool {
        let n = self.len();
        if z.len() < n {
            out.iter_mut().for_each(|o| *o = f64::NAN);
            return false;
        }
        self.inputs[TIME_SLOT] = t;
        self.inputs[Z_START..Z_START + n].copy_from_slice(&z[..n]);
        // Outputs never read z' (no flat variable is a derivative); zero it for determinism.
        self.inputs[Z_START + n..Z_START + 2 * n].iter_mut().for_each(|x| *x = 0.0);
        let ok = self.output_tape.eval(&self.inputs, out, &mut self.output_ws).is_ok();
        if !ok {
            out.iter_mut().for_each(|o| *o = f64::NAN);
        }
        ok
    }
}

impl CompiledProblem {
    /// [`outputs`](Self::outputs) at a point seen while the solver runs: the inputs it
    /// overwrites (time, `z`, `z'`, which the event handler reads from the last residual
    /// evaluation) are put back after. With `before_events` the outputs see the discrete state
    /// of just before the events at `t` (the handler has already changed it), as
    /// [`restore_discrete_state`](Self::restore_discrete_state) gives it to a stored solution.
    pub fn outputs_during_run(&mut self, t: f64, z: &[f64], before_events: bool, out: &mut [f64]) -> bool {
        let n = self.len();
        let history = &mut self.events.history;
        history.saved_point.clear();
        history.saved_point.push(self.inputs[TIME_SLOT]);
        history.saved_point.extend_from_slice(&self.inputs[Z_START..Z_START + 2 * n]);
        if before_events {
            history.saved.clear();
            history.saved.extend(history.slots.iter().map(|s| self.inputs[*s as usize]));
            history.restore(t, false, &mut self.inputs);
        }
        let ok = self.outputs(t, z, out);
        let history = &mut self.events.history;
        if before_events {
            for (s, v) in history.slots.iter().zip(&history.saved) {
                self.inputs[*s as usize] = *v;
            }
        }
        self.inputs[TIME_SLOT] = history.saved_point[0];
        self.inputs[Z_START..Z_START + 2 * n].copy_from_slice(&history.saved_point[1..]);
        ok
    }

    /// Number of zero-crossing functions: one per held relation.
    pub fn n_roots(&self) -> usize {
        self.events.relation_slots.len()
    }

    /// The relation whose zero-crossing function is root `i`, as text (`clutch.w_rel > 0`).
    pub fn root_description(&self, i: usize) -> Option<&str> {
        self.events.relation_text.get(i).map(String::as_str)
    }

    /// Writes the zero-crossing functions of the held relations into `g` (`lhs - rhs`, biased
    /// away from zero towards the held value's side; see [`hybrid::zero_crossing`]).
    /// Returns false (and writes NaN) when the evaluation failed. Allocates nothing.
    pub fn roots(&mut self, t: f64, z: &[f64], zp: &[f64], g: &mut [f64]) -> bool {
        let ok = self.load_inputs(t, z, zp) && self.events.root_tape.eval(&self.inputs, g);
        if !ok {
            g.iter_mut().for_each(|x| *x = f64::NAN);
        }
        ok
    }

    /// The first time event strictly after `t`: a sample instant or a breakpoint of a table
    /// read at `time`.
    pub fn next_time_event(&self, t: f64) -> Option<f64> {
        let b = &self.events.breakpoints;
        let breakpoint = b.get(b.partition_point(|&x| x <= t)).copied();
        self.events.samples.iter().map(|(clock, _)| clock.next_after(t)).chain(breakpoint).reduce(f64::min)
    }

    /// Sets the held relations from their operands at `(t, z, z')` (before the consistent
    /// initialization, so that the equations start in the right mode).
    pub fn initialize_relations(&mut self, t: f64, z: &[f64], zp: &[f64]) {
        if self.load_inputs(t, z, zp) {
            let ev = &mut self.events;
            if ev.relation_tape.eval(&self.inputs, &mut ev.scratch.relations) {
                for (&slot, &x) in ev.relation_slots.iter().zip(&ev.scratch.relations) {
                    self.inputs[slot as usize] = x;
                }
                ev.history.record(t, &self.inputs);
            }
        }
    }

    /// Sets the discrete state to its value at `t` as recorded by the event handler: the value
    /// just before the events at `t`, or with `after_events` the value after them. For outputs
    /// of a stored solution, which has two points at an event time (before and after).
    pub fn restore_discrete_state(&mut self, t: f64, after_events: bool) {
        self.events.history.restore(t, after_events, &mut self.inputs);
    }

    /// Improves the guesses `z` (all but the states) and `z'` (of the states) by evaluating the
    /// explicitly solved equations of the sorted blocks in order, from the states in `z`; the
    /// consistent initialization then starts with those equations satisfied. Values that do not
    /// evaluate to a finite number keep their guess.
    pub fn sweep_explicit_equations(&mut self, t: f64, z: &mut [f64], zp: &mut [f64]) {
        if !self.load_inputs(t, z, zp) {
            return;
        }
        sweep(&mut self.sweep, &mut self.inputs);
        let n = self.n_states + self.n_algebraic;
        z[self.n_states..n].copy_from_slice(&self.inputs[Z_START + self.n_states..Z_START + n]);
        zp[..self.n_states].copy_from_slice(&self.inputs[Z_START + n..Z_START + n + self.n_states]);
    }

    /// Which components of `z` need the local error test: the states, and the algebraic
    /// unknowns that depend on derivatives (accelerations, inertia torques), which are only as
    /// accurate as the steps. Algebraic unknowns that are functions of the states and time follow
    /// the states' accuracy; testing them only adds the Newton error of their differences.
    pub fn error_test_mask(&self) -> &[bool] {
        &self.error_test
    }

    /// Names and current values of the discrete variables.
    pub fn discrete_values(&self) -> impl Iterator<Item = (&str, f64)> + '_ {
        self.events.discrete.iter().map(|(name, slot, _)| (name.as_str(), self.inputs[*slot as usize]))
    }

    /// Handles an event at `t` (see [`hybrid`] for the semantics): updates the held
    /// relations, runs the firing `when` actions and the algorithm sections until the discrete
    /// variables settle, and applies `reinit`s to `z`; the algebraic part of `z` is updated by
    /// the explicit equations of the new mode (see
    /// [`CompiledProblem::sweep_explicit_equations`]) in every round, so conditions see it.
    /// `z'` is taken from the last residual evaluation. Returns whether anything changed (then
    /// the solver must re-initialize `y` and `x'`).
    pub fn handle_event(&mut self, t: f64, cause: EventCause, z: &mut [f64]) -> Result<bool, EventError> {
        let n = self.len();
        let fail = |message: String| EventError { time: t, message };
        if z.len() < n {
            return Err(fail("wrong length of z".into()));
        }
        let inputs = &mut self.inputs;
        let ev = &mut self.events;
        let sweep_equations = &mut self.event_sweep;
        let n_states = self.n_states;
        inputs[TIME_SLOT] = t;
        inputs[Z_START..Z_START + n].copy_from_slice(&z[..n]);
        for &(i, slot) in &ev.z_pre {
            inputs[slot as usize] = z[i];
        }
        for (_, slot, pre) in &ev.discrete {
            inputs[*pre as usize] = inputs[*slot as usize];
        }
        // The conditions just before the event: no sample ticks, not initial.
        if !ev.condition_tape.eval(inputs, &mut ev.scratch.before) {
            return Err(fail("cannot evaluate the `when` conditions".into()));
        }
        for (clock, slot) in &ev.samples {
            // A root at a sample instant is a separate event: the sample fires only once.
            let ticks = !matches!(cause, EventCause::Root { .. }) && clock.ticks_at(t);
            inputs[*slot as usize] = if ticks { 1.0 } else { 0.0 };
        }
        inputs[ev.initial_slot as usize] = if cause == EventCause::Initial { 1.0 } else { 0.0 };

        if ev.crossing_time.to_bits() != t.to_bits() {
            ev.crossings.clear();
            ev.crossing_time = t;
        }
        let n_roots = ev.relation_slots.len();
        ev.scratch.roots.resize(n_roots, 0.0);
        if let EventCause::Root { index, rising } = cause {
            if let Some(&op) = ev.relation_ops.get(index) {
                let greater = matches!(op, BinaryOp::Gt | BinaryOp::Ge);
                let g = if ev.difference_tape.eval(inputs, &mut ev.scratch.roots) { ev.scratch.roots[index] } else { f64::NAN };
                ev.crossings.push((index, if greater == rising { 1.0 } else { 0.0 }, g));
            }
        }

        // At a breakpoint of an input table the algebraic variables may jump (a derivative of
        // the input, a PID's D term): the solver restarts there as after any change.
        let mut changed = cause == EventCause::Time && ev.breakpoints.binary_search_by(|b| b.total_cmp(&t)).is_ok();
        let mut settled = false;
        for iteration in 0..MAX_EVENT_ITERATIONS {
            // Relations from their operands (or from the direction of their crossing), and the
            // algebraic unknowns in the new mode (discrete ones such as `u = if time < 1 then 0
            // else 1` among them, so that the conditions see them), until the two agree.
            let mut relations_changed = false;
            sweep(sweep_equations, inputs);
            for _ in 0..MAX_EVENT_ITERATIONS {
                if !ev.relation_tape.eval(inputs, &mut ev.scratch.relations) {
                    return Err(fail("cannot evaluate the relations of the equations".into()));
                }
                // The direction decides while the operands are those of the crossing; once the
                // event changed them (a new threshold, a reinit), the operands decide again.
                if !ev.crossings.is_empty() && ev.difference_tape.eval(inputs, &mut ev.scratch.roots) {
                    for &(i, value, g) in &ev.crossings {
                        if ev.scratch.roots[i].to_bits() == g.to_bits() {
                            ev.scratch.relations[i] = value;
                        }
                    }
                }
                let mut changed_now = false;
                for (&slot, &x) in ev.relation_slots.iter().zip(&ev.scratch.relations) {
                    if inputs[slot as usize] != x {
                        inputs[slot as usize] = x;
                        changed_now = true;
                    }
                }
                if !changed_now {
                    break;
                }
                relations_changed = true;
                sweep(sweep_equations, inputs);
            }
            // Conditions now; a condition fires when it became true.
            if !ev.condition_tape.eval(inputs, &mut ev.scratch.now) {
                return Err(fail("cannot evaluate the `when` conditions".into()));
            }
            for (k, &slot) in ev.fired_slots.iter().enumerate() {
                let fired = ev.scratch.now[k] != 0.0 && ev.scratch.before[k] == 0.0;
                inputs[slot as usize] = if fired { 1.0 } else { 0.0 };
            }
            let mut reinitialized = false;
            if !ev.action_tape.eval(inputs, &mut ev.scratch.actions) {
                return Err(fail("cannot evaluate the actions of the `when` clauses".into()));
            }
            for clause in &ev.clauses {
                let Some((_, actions)) = clause.branches.iter().find(|(c, _)| inputs[ev.fired_slots[*c] as usize] != 0.0) else { continue };
                for &(a, target) in actions {
                    let value = ev.scratch.actions[a];
                    match target {
                        ActionTarget::Discrete(slot) => inputs[slot as usize] = value,
                        ActionTarget::State(i) => {
                            z[i] = value;
                            inputs[Z_START + i] = value;
                            reinitialized = true;
                        }
                        ActionTarget::Assert(m) if value == 0.0 => return Err(fail(format!("assertion failed: {}", ev.messages[m]))),
                        ActionTarget::Assert(_) => {}
                    }
                }
            }
            for (alg, ws, assigned, reinits) in &mut ev.algorithms {
                let out = &mut ev.scratch.algorithm;
                out.resize(alg.tape.n_outputs(), 0.0);
                let status = alg.tape.eval(inputs, out, ws);
                if let Some(m) = status.failed_assert() {
                    let message = alg.tape.messages().get(m).cloned().unwrap_or_default();
                    return Err(fail(format!("assertion failed: {message}")));
                }
                if !status.is_ok() {
                    return Err(fail("an algorithm section failed (index out of range or loop limit)".into()));
                }
                for (k, slot) in assigned.iter().enumerate() {
                    if let Some(slot) = slot {
                        inputs[*slot as usize] = out[k];
                    }
                }
                for (k, i) in reinits.iter().enumerate() {
                    if let Some(i) = *i {
                        let value = out[assigned.len() + k];
                        if z[i] != value {
                            z[i] = value;
                            inputs[Z_START + i] = value;
                            reinitialized = true;
                        }
                    }
                }
            }
            let discrete_changed = ev.discrete.iter().any(|(_, slot, pre)| inputs[*slot as usize].to_bits() != inputs[*pre as usize].to_bits());
            changed |= relations_changed || discrete_changed || reinitialized;
            if !discrete_changed && !reinitialized && (iteration == 0 || !relations_changed) {
                settled = true;
                break;
            }
            for (_, slot, pre) in &ev.discrete {
                inputs[*pre as usize] = inputs[*slot as usize];
            }
            ev.scratch.before.copy_from_slice(&ev.scratch.now);
        }
        if !settled {
            let moving: Vec<&str> =
                ev.discrete.iter().filter(|(_, slot, pre)| inputs[*slot as usize].to_bits() != inputs[*pre as usize].to_bits()).map(|(n, _, _)| n.as_str()).collect();
            return Err(fail(format!(
                "the discrete variables did not settle after {MAX_EVENT_ITERATIONS} rounds of event iteration (still changing: {})",
                if moving.is_empty() { "relations only".to_string() } else { moving.join(", ") }
            )));
        }
        // Between events: no ticks, not initial, nothing fired, pre(v) = v.
        for (_, slot) in &ev.samples {
            inputs[*slot as usize] = 0.0;
        }
        inputs[ev.initial_slot as usize] = 0.0;
        for &slot in &ev.fired_slots {
            inputs[slot as usize] = 0.0;
        }
        for (_, slot, pre) in &ev.discrete {
            inputs[*pre as usize] = inputs[*slot as usize];
        }
        ev.history.record(t, inputs);
        // All explicit unknowns in the new mode: the start of the re-initialization.
        if changed {
            sweep(&mut self.sweep, inputs);
        }
        z[n_states..n].copy_from_slice(&inputs[Z_START + n_states..Z_START + n]);
        Ok(changed)
    }
}

/// The residual tape of the initial equations (after alias substitution) and the states they
/// may determine. An initial equation that reads something the simulation does not compute, or
/// more initial equations than free states, is an error at the equation.
fn compile_initial_equations(
    model: &FlatModel,
    structure: &Structure,
    slots: &QuantitySlots<'_>,
    substitute: &dyn Fn(&Expr) -> Expr,
    from_algorithms: &[(VarId, f64, crate::source::Span)],
) -> Result<(Option<Evaluator>, Vec<usize>), Diagnostics> {
    let free_states: Vec<usize> = structure
        .states
        .iter()
        .enumerate()
        .filter(|(_, q)| {
            let fixed = structure.aliases.start.get(&q.var).map_or(model.var(q.var).fixed == Some(true), |m| m.fixed);
            q.order > 0 || !fixed
        })
        .map(|(i, _)| i)
        .collect();
    if model.initial_equations.is_empty() && from_algorithms.is_empty() {
        return Ok((None, free_states));
    }
    let mut residuals: Vec<Expr> = model.initial_equations.iter().map(|e| substitute(&Expr::binary(BinaryOp::Sub, e.lhs.clone(), e.rhs.clone()))).collect();
    let mut spans: Vec<crate::source::Span> = model.initial_equations.iter().map(|e| e.span).collect();
    for &(v, value, span) in from_algorithms {
        residuals.push(Expr::binary(BinaryOp::Sub, Expr::Var(v), Expr::Const(value)));
        spans.push(span);
    }
    let mut errors = Vec::new();
    for (r, span) in residuals.iter().zip(&spans) {
        if let Err(e) = compile_outputs(std::slice::from_ref(r), slots, model) {
            errors.push(tape_error("initial equation", e).at(*span, "this initial equation"));
        }
    }
    let k = residuals.len();
    if k > free_states.len() {
        let names: Vec<String> = free_states.iter().map(|&i| format!("`{}`", structure.name(model, structure.states[i]))).collect();
        let mut d = Diagnostic::error(
            ErrorCode::InvalidConstruct,
            format!("{k} initial equations, but only {} states have a start value that is not fixed", free_states.len()),
        )
        .at(spans[free_states.len()], "one initial equation too many");
        d = d.note(if names.is_empty() { "every state has `fixed = true`".to_string() } else { format!("states without `fixed = true`: {}", names.join(", ")) });
        errors.push(d.help("remove `fixed = true` from the start value an initial equation should replace"));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let tape = compile_outputs(&residuals, slots, model).map_err(|e| vec![tape_error("initial equations", e)])?;
    Ok((Some(Evaluator::new(tape)), free_states))
}

/// What the initial algorithms determine: initial equations `x = value` of states (with the
/// span of the assignment) and the initial values of discrete variables.
struct InitialAssignments {
    states: Vec<(VarId, f64, crate::source::Span)>,
    discrete: Vec<(VarId, f64)>,
}

/// Assignments to eliminated aliases `v = sign * of` rewritten as assignments to `of`.
fn alias_targets(statements: &mut [crate::flat::Statement], structure: &Structure) {
    use crate::flat::{Statement, Target};
    use crate::structure::simplify::AliasValue;
    for st in statements {
        match st {
            Statement::Assign { target: Target::Var(v), value, .. } => {
                if let Some(AliasValue::Alias { sign, of }) = structure.aliases.eliminated.get(v) {
                    *v = *of;
                    if *sign < 0.0 {
                        *value = Expr::Neg(Box::new(value.clone()));
                    }
                }
            }
            Statement::If { branches, otherwise, .. } => {
                branches.iter_mut().for_each(|(_, body)| alias_targets(body, structure));
                alias_targets(otherwise, structure);
            }
            Statement::When { branches, .. } => branches.iter_mut().for_each(|(_, body)| alias_targets(body, structure)),
            Statement::For { body, .. } | Statement::While { body, .. } => alias_targets(body, structure),
            _ => {}
        }
    }
}

/// Every expression of `statements` with the span of its statement, and every assignment to a
/// model variable, recursively.
fn walk_statements(statements: &[crate::flat::Statement], exprs: &mut dyn FnMut(&Expr, crate::source::Span), targets: &mut dyn FnMut(VarId, crate::source::Span)) {
    use crate::flat::{Statement, Target};
    for st in statements {
        match st {
            Statement::Assign { target, value, span } => {
                exprs(value, *span);
                if let Target::Var(v) = target {
                    targets(*v, *span);
                }
            }
            Statement::If { branches, otherwise, span } => {
                for (c, body) in branches {
                    exprs(c, *span);
                    walk_statements(body, exprs, targets);
                }
                walk_statements(otherwise, exprs, targets);
            }
            Statement::When { branches, span } => {
                for (c, body) in branches {
                    exprs(c, *span);
                    walk_statements(body, exprs, targets);
                }
            }
            Statement::For { start, step, stop, body, span, .. } => {
                for e in [start, step, stop] {
                    exprs(e, *span);
                }
                walk_statements(body, exprs, targets);
            }
            Statement::While { condition, body, span } => {
                exprs(condition, *span);
                walk_statements(body, exprs, targets);
            }
            Statement::Reinit { value, span, .. } | Statement::Assert { condition: value, span, .. } => exprs(value, *span),
            Statement::Break { .. } | Statement::Return { .. } => {}
        }
    }
}

/// Runs each initial algorithm once on `inputs` (the parameter values, the start values as `z`,
/// `z' = 0`, `time = 0`, `initial()` true) with the algorithm compiler. Modelica's semantics in
/// causal form: an assigned state (not `fixed`) gets the initial equation `x = value`; an
/// assigned discrete variable starts at the value (and `pre` of it). Refused at the span: a
/// state that is also `fixed = true` or alone on one side of an initial equation (two initial
/// conditions), an assigned parameter (its binding is its value), an assigned algebraic
/// variable (the equations determine it), and reading a continuous variable that the
/// initialization solves for (a free state not assigned here, an algebraic variable, a
/// derivative): the algorithm runs before the initial equations are solved.
fn run_initial_algorithms(
    model: &FlatModel,
    structure: &Structure,
    slots: &QuantitySlots<'_>,
    substitute: &dyn Fn(&Expr) -> Expr,
    inputs: &[f64],
) -> Result<InitialAssignments, Diagnostics> {
    let mut result = InitialAssignments { states: Vec::new(), discrete: Vec::new() };
    let mut errors = Vec::new();
    let states: BTreeSet<VarId> = structure.states.iter().filter(|q| q.order == 0).map(|q| q.var).collect();
    let fixed = |v: VarId| structure.aliases.start.get(&v).map_or(model.var(v).fixed == Some(true), |m| m.fixed);
    let mut assigned_anywhere: BTreeMap<VarId, crate::source::Span> = BTreeMap::new();
    for source in &model.initial_algorithms {
        let mut alg = source.clone();
        hybrid::map_statement_exprs(&mut alg.body, &mut |e| substitute(e));
        // Reads of an eliminated alias were substituted by its representative: assignments to
        // it go to the representative too (negated for `v = -of`), so the two stay one.
        alias_targets(&mut alg.body, structure);
        let mut targets: Vec<(VarId, crate::source::Span)> = Vec::new();
        let mut reads: Vec<(Expr, crate::source::Span)> = Vec::new();
        walk_statements(
            &alg.body,
            &mut |e, span| {
                e.visit(&mut |x| {
                    if matches!(x, Expr::Var(_) | Expr::Der(_)) {
                        reads.push((x.clone(), span));
                    }
                })
            },
            &mut |v, span| {
                if !targets.iter().any(|(t, _)| *t == v) {
                    targets.push((v, span));
                }
            },
        );
        let assigns = |v: VarId| targets.iter().any(|(t, _)| *t == v);
        for (x, span) in &reads {
            let (Expr::Var(u) | Expr::Der(u)) = x else { continue };
            let Some(var) = model.variables.get(u.index()) else { continue };
            let continuous = matches!(structure.roles.get(u.index()), Some(VarRole::Continuous));
            let ok = match x {
                Expr::Der(_) => !continuous,
                _ => !continuous || assigns(*u) || (states.contains(u) && fixed(*u)),
            };
            if !ok {
                errors.push(
                    not_supported(format!("this initial algorithm reads `{}`, which the initialization solves for", model.expr_to_string(x, &[])))
                        .at(*span, "read here")
                        .also(var.span, "declared here")
                        .help("an initial algorithm runs once before the initial equations, on parameters, discrete variables and states with `fixed = true`; use an initial equation for this one"),
                );
            }
        }
        for &(v, span) in &targets {
            let var = model.var(v);
            let role = structure.roles.get(v.index()).copied();
            if let Some(earlier) = assigned_anywhere.insert(v, span) {
                errors.push(
                    Diagnostic::error(ErrorCode::ConflictingStart, format!("`{}` is assigned by two initial algorithms", var.name))
                        .at(span, "assigned again here")
                        .also(earlier, "first assigned here"),
                );
                continue;
            }
            if matches!(var.kind, VarKind::Parameter | VarKind::Constant) {
                errors.push(
                    Diagnostic::error(ErrorCode::InvalidConstruct, format!("an initial algorithm cannot assign the {} `{}`", if var.kind == VarKind::Parameter { "parameter" } else { "constant" }, var.name))
                        .at(span, "assigned here")
                        .also(var.span, "declared here")
                        .help("give the value in the parameter's binding"),
                );
            } else if states.contains(&v) {
                if fixed(v) {
                    errors.push(
                        Diagnostic::error(ErrorCode::ConflictingStart, format!("`{}` has `fixed = true` and is assigned by an initial algorithm: two initial conditions", var.name))
                            .at(span, "assigned here")
                            .also(var.span, "declared with `fixed = true`")
                            .help("remove `fixed = true` (the start value then is only a guess) or the assignment"),
                    );
                }
                for eq in &model.initial_equations {
                    if eq.lhs == Expr::Var(v) || eq.rhs == Expr::Var(v) {
                        errors.push(
                            Diagnostic::error(ErrorCode::ConflictingStart, format!("`{}` is determined by an initial equation and assigned by an initial algorithm", var.name))
                                .at(eq.span, "initial equation")
                                .also(span, "initial algorithm assignment")
                                .help("keep one of them"),
                        );
                    }
                }
            } else if role == Some(VarRole::Known) && slots.extra.contains_key(&v) {
                // A discrete variable: handled below.
            } else {
                errors.push(
                    not_supported(format!("an initial algorithm assigns `{}`, which is not a state or a discrete variable of the simulation", var.name))
                        .at(span, "assigned here")
                        .help("initial algorithms set states (without `fixed = true`) and discrete variables; the equations determine the other variables"),
                );
            }
        }
        if !errors.is_empty() {
            continue;
        }
        let tape = compile_algorithm(&alg, slots, model).map_err(|e| vec![tape_error("initial algorithm", e).at(source.span, "this initial algorithm")])?;
        let mut ws = tape.tape.workspace();
        let mut out = vec![0.0; tape.tape.n_outputs()];
        let status = tape.tape.eval(inputs, &mut out, &mut ws);
        if !status.is_ok() {
            let why = match status.failed_assert() {
                Some(k) => format!("the assertion \"{}\" failed", tape.tape.messages().get(k).map_or("?", String::as_str)),
                None if status.loop_limit() => "a loop ran into the iteration limit".to_string(),
                None => "an index was out of range".to_string(),
            };
            errors.push(Diagnostic::error(ErrorCode::Evaluation, format!("the initial algorithm failed at t = 0: {why}")).at(source.span, "this initial algorithm"));
            continue;
        }
        for (k, &v) in tape.assigned.iter().enumerate() {
            let value = out[k];
            let span = targets.iter().find(|(t, _)| *t == v).map_or(source.span, |(_, s)| *s);
            if !value.is_finite() {
                errors.push(Diagnostic::error(ErrorCode::Evaluation, format!("the initial algorithm gives `{}` the value {value}", model.var(v).name)).at(span, "assigned here"));
            } else if states.contains(&v) {
                result.states.push((v, value, span));
            } else {
                result.discrete.push((v, value));
            }
        }
    }
    if errors.is_empty() {
        Ok(result)
    } else {
        Err(errors)
    }
}

/// Start values of the components `quantities`: the merged start of the alias class, else the
/// variable's own `start`, evaluated with the parameter values; 0 for derivatives and where no
/// start is given.
fn start_values<'q>(
    model: &FlatModel,
    structure: &Structure,
    quantities: impl Iterator<Item = &'q Quantity>,
    known: &BTreeMap<VarId, f64>,
) -> Result<Vec<f64>, Diagnostics> {
    let env = start_env(model, known);
    let mut errors = Vec::new();
    let mut start = Vec::new();
    for q in quantities {
        let var = model.var(q.var);
        let expr = match structure.aliases.start.get(&q.var) {
            Some(merged) => Some(&merged.value),
            None => var.start.as_ref(),
        };
        let value = match expr {
            Some(e) if q.order == 0 => eval(e, &env).unwrap_or_else(|err| {
                errors.push(
                    Diagnostic::error(ErrorCode::Evaluation, format!("cannot evaluate the start value of `{}`: {}", var.name, eval_message(&err)))
                        .at(var.span, "declared here"),
                );
                0.0
            }),
            _ => 0.0,
        };
        start.push(value);
    }
    if errors.is_empty() {
        Ok(start)
    } else {
        Err(errors)
    }
}
