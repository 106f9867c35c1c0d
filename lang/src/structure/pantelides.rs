//! Index reduction: Pantelides' algorithm finds the equations to differentiate; dummy
//! derivatives (Mattsson-Söderlind) then choose which differentiated quantities become
//! algebraic so that the result is an index-1 system, honouring `stateSelect`. The choice is
//! checked numerically: the Jacobian of the differentiated equations with respect to the
//! candidates is evaluated at the start values and candidates that would make it singular
//! there are skipped ([`DummyLevel`], [`NumericCheck`]). Finally the differentiated equations
//! read a state's derivative through its defining equation (`vx` for `der(x)`), so that no
//! algebraic unknown depends on a solver's difference quotient of a state.
//!
//! Discrete unknowns (`engaged = w > 10`) and the equations matched to them in the structural
//! check are left out: their time derivative is zero, so differentiating them adds nothing.

use super::diff::{partial_derivative, time_derivative, DerivedSymbols, Quantity};
use super::eval::{eval, Env};
use super::expr::{any_node, rewrite};
use super::simplify::warning;
use super::system::{incidence, EquationSource, SysEquation, VarRole};
use crate::diagnostic::{Diagnostic, Diagnostics, ErrorCode};
use crate::flat::{Expr, FlatModel, StateSelect, VarId};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// The result of index reduction.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct IndexReduction {
    /// The given equations, then the differentiated ones.
    pub equations: Vec<SysEquation>,
    /// For each equation, the equation that is its time derivative, if it was differentiated.
    pub derivative_equation: Vec<Option<usize>>,
    /// Every continuous quantity of the system (sorted): states, their derivatives, algebraic
    /// variables and dummy derivatives.
    pub quantities: Vec<Quantity>,
    /// Integrated quantities (`(x, k)` with `(x, k + 1)` in the system and not a dummy).
    pub states: Vec<Quantity>,
    /// Differentiated quantities that are algebraic unknowns.
    pub dummy_derivatives: Vec<Quantity>,
    /// How the dummy derivatives were chosen, level by level (highest derivatives first).
    pub dummy_levels: Vec<DummyLevel>,
    /// Structural (differentiation) index: 0 for an ODE, 1 for a DAE without differentiated
    /// equations, 1 + the most times an equation was differentiated otherwise.
    pub index: u32,
    pub warnings: Diagnostics,
}

/// Pantelides' algorithm on `equations` (all of them matched to continuous unknowns, the
/// structural check having passed), then dummy-derivative selection.
pub fn reduce_index(
    model: &FlatModel,
    roles: &[VarRole],
    equations: Vec<SysEquation>,
    symbols: &mut DerivedSymbols,
    start: &StartValues,
) -> Result<IndexReduction, Diagnostics> {
    let continuous = |q: Quantity| roles.get(q.var.index()) == Some(&VarRole::Continuous);
    let mut sys = Pantelides { equations, rows: Vec::new(), quantities: Vec::new(), index_of: BTreeMap::new(), assign: Vec::new() };
    for (v, role) in roles.iter().enumerate() {
        if *role == VarRole::Continuous {
            sys.add_quantity(Quantity::new(VarId(v as u32), 0));
        }
    }
    for i in 0..sys.equations.len() {
        let qs = incidence(&sys.equations[i], symbols, continuous);
        let row = qs.into_iter().map(|q| sys.add_quantity(q)).collect();
        sys.rows.push(row);
    }
    let mut derivative_equation = vec![None; sys.equations.len()];
    let n_given = sys.equations.len();
    for k in 0..n_given {
        let mut i = k;
        loop {
            let mut colored_eqs = BTreeSet::new();
            let mut colored_vars = BTreeSet::new();
            if sys.augment(i, &mut colored_eqs, &mut colored_vars) {
                break;
            }
            // Unmatched: differentiate the equations and quantities on the failed search.
            for &j in &colored_vars {
                let q = sys.quantities[j].derivative();
                sys.add_quantity(q);
            }
            let mut new_of = BTreeMap::new();
            for &l in &colored_eqs {
                let eq = &sys.equations[l];
                if eq.order as usize > n_given {
                    return Err(vec![index_error(model, eq, "index reduction does not terminate: the equations are structurally singular")]);
                }
                let lhs = time_derivative(&eq.lhs, model, symbols);
                let rhs = time_derivative(&eq.rhs, model, symbols);
                let (lhs, rhs) = match (lhs, rhs) {
                    (Ok(l), Ok(r)) => (l, r),
                    (Err(e), _) | (_, Err(e)) => {
                        let span = eq.flat_equation(model).map(|e| e.span);
                        let mut diag = Diagnostic::error(ErrorCode::NotDifferentiable, format!("index reduction must differentiate this equation, but {e}"));
                        if let Some(span) = span {
                            diag = diag.at(span, "this equation is part of a higher-index subsystem");
                        }
                        if let super::diff::DiffError::Function { span, .. } = &e {
                            diag = diag.also(*span, "this statement has no derivative");
                        }
                        return Err(vec![diag.help("functions are differentiated through assignments, `if`, `for` and `while`; write the function without the statement, or avoid the constraint between states")]);
                    }
                };
                let new = SysEquation { lhs, rhs, source: EquationSource::Derivative(l), flat: eq.flat, order: eq.order + 1 };
                let qs = incidence(&new, symbols, continuous);
                let row = qs.into_iter().map(|q| sys.add_quantity(q)).collect();
                sys.equations.push(new);
                sys.rows.push(row);
                derivative_equation.push(None);
                let id = sys.equations.len() - 1;
                derivative_equation[l] = Some(id);
                new_of.insert(l, id);
            }
            for &j in &colored_vars {
                let dj = sys.index_of[&sys.quantities[j].derivative()];
                sys.assign[dj] = sys.assign[j].and_then(|e| new_of.get(&e).copied());
            }
            match new_of.get(&i) {
                Some(&next) => i = next,
                None => return Err(vec![index_error(model, &sys.equations[i], "index reduction failed")]),
            }
        }
    }
    let Selection { states, dummies: dummy_derivatives, levels: dummy_levels, warnings } = select_dummy_derivatives(model, &sys, &derivative_equation, symbols, start)?;
    substitute_state_derivatives(&mut sys.equations, &states, symbols);
    let max_order = sys.equations.iter().map(|e| e.order).max().unwrap_or(0);
    let has_algebraic = sys.quantities.iter().any(|q| !states.contains(q) && !states.iter().any(|s| s.derivative() == *q));
    let index = if max_order > 0 { max_order + 1 } else { u32::from(has_algebraic) };
    let mut quantities = sys.quantities.clone();
    quantities.sort();
    Ok(IndexReduction { equations: sys.equations, derivative_equation, quantities, states, dummy_derivatives, dummy_levels, index, warnings })
}

impl IndexReduction {
    /// Checks the invariants: each differentiated equation is the derivative of the one it
    /// names, one order higher; there are as many dummy derivatives as differentiated
    /// equations (Mattsson-Söderlind); states and dummy derivatives are quantities of the
    /// system, and the derivative of every state is one too.
    pub fn verify(&self) -> Result<(), String> {
        if self.derivative_equation.len() != self.equations.len() {
            return Err("derivative_equation does not cover the equations".into());
        }
        for (i, e) in self.equations.iter().enumerate() {
            if let EquationSource::Derivative(p) = e.source {
                if self.derivative_equation.get(p) != Some(&Some(i)) || self.equations[p].order + 1 != e.order {
                    return Err(format!("equation {i} is not recorded as the derivative of {p}"));
                }
            }
        }
        let differentiated = self.equations.iter().filter(|e| e.order > 0).count();
        if differentiated != self.dummy_derivatives.len() {
            return Err(format!("{differentiated} differentiated equations but {} dummy derivatives", self.dummy_derivatives.len()));
        }
        let known: BTreeSet<Quantity> = self.quantities.iter().copied().collect();
        for q in self.states.iter().chain(&self.dummy_derivatives) {
            if !known.contains(q) {
                return Err(format!("{q:?} is not a quantity of the system"));
            }
        }
        for s in &self.states {
            if !known.contains(&s.derivative()) || self.dummy_derivatives.contains(&s.derivative()) {
                return Err(format!("state {s:?} has no derivative unknown"));
            }
        }
        Ok(())
    }
}

fn index_error(model: &FlatModel, eq: &SysEquation, message: &str) -> Diagnostic {
    let d = Diagnostic::error(ErrorCode::IndexReduction, message);
    match eq.flat_equation(model) {
        Some(e) => d.at(e.span, "while differentiating this equation"),
        None => d,
    }
}

struct Pantelides {
    equations: Vec<SysEquation>,
    /// Quantity indices of each equation.
    rows: Vec<Vec<usize>>,
    quantities: Vec<Quantity>,
    index_of: BTreeMap<Quantity, usize>,
    /// The equation each quantity is matched to.
    assign: Vec<Option<usize>>,
}

impl Pantelides {
    /// The index of `q`, adding it (and its lower derivatives) if needed.
    fn add_quantity(&mut self, q: Quantity) -> usize {
        if let Some(i) = self.index_of.get(&q) {
            return *i;
        }
        if q.order > 0 {
            self.add_quantity(Quantity::new(q.var, q.order - 1));
        }
        self.quantities.push(q);
        self.assign.push(None);
        self.index_of.insert(q, self.quantities.len() - 1);
        self.quantities.len() - 1
    }

    /// Only the highest derivative of each variable is an unknown of the matching.
    fn is_highest(&self, j: usize) -> bool {
        !self.index_of.contains_key(&self.quantities[j].derivative())
    }

    /// Pantelides' augmenting path search from equation `i` (iterative depth-first search),
    /// colouring what it visits.
    fn augment(&mut self, i: usize, colored_eqs: &mut BTreeSet<usize>, colored_vars: &mut BTreeSet<usize>) -> bool {
        colored_eqs.insert(i);
        // Free highest-derivative quantity directly in the row?
        let mut stack: Vec<(usize, usize)> = vec![(i, 0)];
        let mut path: Vec<usize> = Vec::new();
        while let Some(&(e, pos)) = stack.last() {
            if pos == 0 {
                if let Some(&j) = self.rows[e].iter().find(|&&j| self.is_highest(j) && self.assign[j].is_none()) {
                    // Shift the matching along the path.
                    path.push(j);
                    for ((e, _), j) in stack.iter().zip(&path) {
                        self.assign[*j] = Some(*e);
                    }
                    return true;
                }
            }
            let Some(&j) = self.rows[e].get(pos) else {
                stack.pop();
                path.pop();
                continue;
            };
            if let Some(top) = stack.last_mut() {
                top.1 += 1;
            }
            if !self.is_highest(j) || colored_vars.contains(&j) {
                continue;
            }
            colored_vars.insert(j);
            if let Some(e2) = self.assign[j] {
                colored_eqs.insert(e2);
                path.push(j);
                stack.push((e2, 0));
            }
        }
        false
    }
}

/// Replaces the derivative of each state, where an equation gives it explicitly
/// (`der(x) = vx`, with no derivative on the other side), by that expression in the
/// differentiated equations. The system stays equivalent (each replacement is a row operation
/// with the defining equation), but the differentiated constraints then use `vx`, not `der(x)`.
///
/// Why: a solver reads `der(x)` from `z'`, which a BDF or backward-Euler step forms as
/// `(x_{n+1} - x_n) / h`. Its rounding error, `eps |x| / h`, then enters every algebraic
/// unknown computed from it: in the Cartesian pendulum `der(y) = -x der(x) / y` from the
/// differentiated constraint, and from it the dummy accelerations and `lambda`. The error test
/// on those unknowns then grows as the step shrinks, and the step-size control collapses (IDA
/// stopped at t = 0.29 s on examples/pendulum.hyb, at 0.036 s on the car axis, at 0.0043 s of
/// 0.03 on Andrews' squeezer; backward Euler on the pendulum after 2 ms). With `der(x)` replaced by `vx`, the
/// algebraic unknowns are functions of the states alone, as in a semi-explicit index-1 DAE.
fn substitute_state_derivatives(equations: &mut [SysEquation], states: &[Quantity], symbols: &DerivedSymbols) {
    let state_set: BTreeSet<Quantity> = states.iter().copied().collect();
    let has_derivative = |e: &Expr| any_node(e, &mut |x| symbols.leaf_quantity(x).is_some_and(|q| q.order > 0));
    let mut definitions: Vec<(Quantity, usize, Expr)> = Vec::new();
    for s in states {
        let d = s.derivative();
        if state_set.contains(&d) {
            continue; // a chain link: der(s) is itself integrated, not read from z'
        }
        let found = equations.iter().enumerate().find_map(|(i, eq)| {
            let is_d = |side: &Expr| matches!(side, Expr::Var(_) | Expr::Der(_)) && symbols.leaf_quantity(side) == Some(d);
            if is_d(&eq.lhs) && !has_derivative(&eq.rhs) {
                Some((i, eq.rhs.clone()))
            } else if is_d(&eq.rhs) && !has_derivative(&eq.lhs) {
                Some((i, eq.lhs.clone()))
            } else {
                None
            }
        });
        if let Some((i, value)) = found {
            definitions.push((d, i, value));
        }
    }
    for (d, defining, value) in &definitions {
        for (j, eq) in equations.iter_mut().enumerate() {
            // Only the equations index reduction made: a model without them keeps its
            // equations as written (the rounding problem needs a differentiated constraint).
            if j == *defining || eq.order == 0 {
                continue;
            }
            let mut replace = |x: &Expr| (matches!(x, Expr::Var(_) | Expr::Der(_)) && symbols.leaf_quantity(x) == Some(*d)).then(|| value.clone());
            if any_node(&eq.lhs, &mut |x| symbols.leaf_quantity(x) == Some(*d)) || any_node(&eq.rhs, &mut |x| symbols.leaf_quantity(x) == Some(*d)) {
                eq.lhs = rewrite(&eq.lhs, &mut replace);
                eq.rhs = rewrite(&eq.rhs, &mut replace);
            }
        }
    }
}

/// How much a variable should become a dummy (algebraic) rather than a state: lower first.
fn dummy_rank(model: &FlatModel, q: Quantity) -> (u8, std::cmp::Reverse<u32>, std::cmp::Reverse<VarId>) {
    let select = match model.variables.get(q.var.index()).map(|v| v.state_select) {
        Some(StateSelect::Never) => 0,
        Some(StateSelect::Avoid) => 1,
        Some(StateSelect::Prefer) => 3,
        Some(StateSelect::Always) => 4,
        _ => 2,
    };
    // Higher derivatives (new variables of index reduction) first; among equals the variable
    // declared later, so that the first declared stays a state.
    (select, std::cmp::Reverse(q.order), std::cmp::Reverse(q.var))
}

/// Start values of the model's variables, for the numerical check of the dummy-derivative
/// choice: the merged `start` of each alias class where there is one (see
/// [`super::simplify::Aliases::start`]), else the variable's own.
pub type StartValues = BTreeMap<VarId, Expr>;

/// A candidate column that is this close to zero or to the span of the columns already chosen
/// (see [`numeric_columns`]) counts as dependent: choosing it would make the constraint block
/// that determines the dummy derivatives singular at the start, up to rounding and to the
/// precision a solver works at. Only (near) singular choices are avoided: the start is one
/// point of the trajectory, and a pendulum released from rest close to the horizontal moves
/// away from it, so a merely ill-conditioned start says little about the run.
pub const PIVOT_TOLERANCE: f64 = 1e-6;

/// One level of the dummy-derivative selection: the differentiated equations `H`, the candidate
/// derivatives `Z` in preference order, and what was chosen.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DummyLevel {
    /// Equations (indices into [`IndexReduction::equations`]).
    pub equations: Vec<usize>,
    /// Candidates, most wanted as dummy first ([`dummy_rank`]: `stateSelect`, then higher
    /// derivatives, then later-declared variables).
    pub candidates: Vec<Quantity>,
    /// The structural choice alone: the first candidates that keep `dH/dZ` structurally
    /// nonsingular.
    pub structural: Vec<Quantity>,
    /// The choice made (sorted).
    pub chosen: Vec<Quantity>,
    /// How `dH/dZ` at the start values decided.
    pub numeric: NumericCheck,
}

/// The numerical check of a dummy-derivative level.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum NumericCheck {
    /// `dH/dZ` was evaluated at the start values and the candidates were taken in preference
    /// order, skipping those numerically zero or dependent on the ones before (figure below
    /// [`PIVOT_TOLERANCE`], see [`numeric_columns`]). `pivots`: the figure of each column
    /// taken, in the order taken (1 for a column orthogonal to those before and as large as
    /// the largest entries of its rows); `rejected`: those skipped.
    Evaluated { pivots: Vec<(Quantity, f64)>, rejected: Vec<(Quantity, f64)> },
    /// `dH/dZ` could not be evaluated (the reason); the structural choice stands.
    NotEvaluated(String),
    /// `dH/dZ` is numerically singular at the start values for every choice (for example
    /// because variables without a start value are 0); the structural choice stands.
    Singular,
}

/// What [`select_dummy_derivatives`] returns.
struct Selection {
    states: Vec<Quantity>,
    dummies: Vec<Quantity>,
    levels: Vec<DummyLevel>,
    warnings: Diagnostics,
}

/// Mattsson-Söderlind: level by level from the highest derivatives, choose for the
/// differentiated equations H as many dummy derivatives among the candidates Z as there are
/// equations, such that the Jacobian dH/dZ of the chosen columns is nonsingular.
///
/// The choice is greedy in [`dummy_rank`] order, so `stateSelect` hints come first. A choice
/// that is structurally nonsingular can still be numerically singular where the simulation
/// starts: in the car axis problem (Test Set for IVP Solvers) the structural choice makes the
/// y coordinates of both wheels dummies, but at t = 0 their columns of the constraint Jacobian
/// are zero. So dH/dZ is evaluated at the start values ([`NumericCheck`]) and a candidate is taken
/// only if it is numerically independent of those already taken. The choice is static: it is
/// right near the start. A state choice that becomes singular later (the Cartesian pendulum
/// with states x, vx passing the horizontal) would need dynamic state selection, which is not
/// done.
fn select_dummy_derivatives(
    model: &FlatModel,
    sys: &Pantelides,
    derivative_equation: &[Option<usize>],
    symbols: &mut DerivedSymbols,
    start: &StartValues,
) -> Result<Selection, Diagnostics> {
    let pred = |e: usize| match sys.equations[e].source {
        EquationSource::Derivative(p) => Some(p),
        EquationSource::Flat(_) => None,
    };
    // H_1: highest-derivative equations that are derivatives; Z_1: highest derivatives.
    let mut h: Vec<usize> = (0..sys.equations.len()).filter(|e| derivative_equation[*e].is_none() && pred(*e).is_some()).collect();
    let mut z: Vec<Quantity> = (0..sys.quantities.len()).filter(|j| sys.is_highest(*j)).map(|j| sys.quantities[j]).filter(|q| q.order > 0).collect();
    let mut dummies = BTreeSet::new();
    let mut levels = Vec::new();
    while !h.is_empty() {
        z.sort_by_key(|q| dummy_rank(model, *q));
        let rows: Vec<Vec<usize>> = h
            .iter()
            .map(|e| {
                let qs = incidence(&sys.equations[*e], symbols, |_| true);
                z.iter().enumerate().filter(|(_, q)| qs.contains(q)).map(|(k, _)| k).collect()
            })
            .collect();
        let Some(structural) = greedy_columns(&rows, z.len()) else {
            let eq = &sys.equations[h[0]];
            return Err(vec![index_error(model, eq, "no nonsingular choice of dummy derivatives: the differentiated constraints are structurally singular")]);
        };
        let (chosen, numeric) = match jacobian_at_start(model, sys, &h, &z, symbols, start) {
            Err(reason) => (structural.clone(), NumericCheck::NotEvaluated(reason)),
            Ok(a) => match numeric_columns(&a, h.len()) {
                Some((cols, pivots, rejected)) => {
                    let named = |v: Vec<(usize, f64)>| v.into_iter().map(|(k, p)| (z[k], p)).collect();
                    let mut cols = cols;
                    cols.sort_unstable();
                    (cols, NumericCheck::Evaluated { pivots: named(pivots), rejected: named(rejected) })
                }
                None => (structural.clone(), NumericCheck::Singular),
            },
        };
        let selected: Vec<Quantity> = chosen.iter().map(|k| z[*k]).collect();
        levels.push(DummyLevel {
            equations: h.clone(),
            candidates: z.clone(),
            structural: structural.iter().map(|k| z[*k]).collect(),
            chosen: selected.clone(),
            numeric,
        });
        dummies.extend(selected.iter().copied());
        h = h.iter().filter_map(|e| pred(*e)).filter(|p| pred(*p).is_some()).collect();
        z = selected.iter().filter(|q| q.order > 1).map(|q| Quantity::new(q.var, q.order - 1)).collect();
    }
    let states: Vec<Quantity> = {
        let mut s: Vec<Quantity> = sys
            .quantities
            .iter()
            .filter(|q| sys.index_of.contains_key(&q.derivative()) && !dummies.contains(&q.derivative()))
            .copied()
            .collect();
        s.sort();
        s
    };
    let mut warnings = Vec::new();
    let state_vars: BTreeSet<VarId> = states.iter().filter(|q| q.order == 0).map(|q| q.var).collect();
    // Every continuous variable of the system, in order (quantities of order 0 are all there).
    let variables: BTreeSet<VarId> = sys.quantities.iter().map(|q| q.var).collect();
    for v in variables {
        let Some(var) = model.variables.get(v.index()) else { continue };
        let differentiated = sys.index_of.contains_key(&Quantity::new(v, 1));
        let problem = match var.state_select {
            StateSelect::Always if !state_vars.contains(&v) && differentiated => Some("`stateSelect = always`, but it cannot be a state"),
            // Choosing states among variables that are never differentiated would need
            // equations to be differentiated for them; that is not done.
            StateSelect::Always if !state_vars.contains(&v) => Some("`stateSelect = always`, but it does not appear differentiated"),
            StateSelect::Never if state_vars.contains(&v) => Some("`stateSelect = never`, but it must be a state"),
            _ => None,
        };
        if let Some(p) = problem {
            warnings.push(warning(ErrorCode::IndexReduction, format!("`{}` has {p}", var.name)).at(var.span, "declared here"));
        }
    }
    Ok(Selection { states, dummies: dummies.into_iter().collect(), levels, warnings })
}

/// `dH_i/dZ_k` at the start values: order-0 quantities at their start value, else at the
/// value of an equation that defines them explicitly, else 0; derivatives 0, parameters at
/// their binding, time 0. Row-major, `h.len() x z.len()`.
fn jacobian_at_start(
    model: &FlatModel,
    sys: &Pantelides,
    h: &[usize],
    z: &[Quantity],
    symbols: &mut DerivedSymbols,
    start: &StartValues,
) -> Result<Vec<Vec<f64>>, String> {
    let mut partials = Vec::with_capacity(h.len());
    for &e in h {
        let residual = sys.equations[e].residual();
        let named = |err: super::diff::DiffError, symbols: &DerivedSymbols| match err {
            super::diff::DiffError::UserFunction(f) => {
                let name = symbols.function(model, f).map_or_else(|| f.to_string(), |x| x.name.clone());
                format!("partial derivatives are not taken through the call of user function `{name}`")
            }
            other => other.to_string(),
        };
        let row = z.iter().map(|q| partial_derivative(&residual, *q, symbols)).collect::<Result<Vec<_>, _>>().map_err(|err| named(err, symbols))?;
        partials.push(row);
    }
    let mut env = Env::new(model).with_symbols(&*symbols);
    // Start values (they may refer to parameters, which `eval` reads from their bindings);
    // derivatives 0.
    let mut missing = Vec::new();
    let mut values = Vec::new();
    for q in &sys.quantities {
        match start.get(&q.var).or(model.variables.get(q.var.index()).and_then(|v| v.start.as_ref())) {
            Some(e) if q.order == 0 => {
                let x = eval(e, &env).map_err(|err| format!("the start value of `{}`: {err:?}", symbols.quantity_name(model, *q)))?;
                values.push((*q, x));
            }
            None if q.order == 0 => missing.push(*q),
            _ => values.push((*q, 0.0)),
        }
    }
    for (q, v) in values {
        env.set(q, v);
    }
    // A variable without a start value that a given equation defines explicitly (`xb =
    // sqrt(L^2 - yb^2)`) takes that value, in dependency order (a sweep until nothing changes);
    // the rest are 0. Without this, `xb` would be 0 in the car axis problem and its column
    // of the constraint Jacobian would look zero.
    let explicit: Vec<(Quantity, &Expr)> = sys
        .equations
        .iter()
        .filter(|eq| eq.order == 0)
        .filter_map(|eq| {
            let leaf = |side: &Expr| matches!(side, Expr::Var(_)).then(|| symbols.leaf_quantity(side)).flatten();
            match (leaf(&eq.lhs), leaf(&eq.rhs)) {
                (Some(q), _) if missing.contains(&q) => Some((q, &eq.rhs)),
                (_, Some(q)) if missing.contains(&q) => Some((q, &eq.lhs)),
                _ => None,
            }
        })
        .collect();
    let mut progress = true;
    while progress {
        progress = false;
        for (q, value) in &explicit {
            if env.values.contains_key(q) {
                continue;
            }
            if let Ok(x) = eval(value, &env) {
                if x.is_finite() {
                    env.set(*q, x);
                    progress = true;
                }
            }
        }
    }
    for q in missing {
        env.values.entry(q).or_insert(0.0);
    }
    partials
        .iter()
        .map(|row| {
            row.iter()
                .map(|p| match eval(p, &env) {
                    Ok(x) if x.is_finite() => Ok(x),
                    Ok(x) => Err(format!("a partial derivative is {x} at the start values")),
                    Err(err) => Err(format!("{err:?}")),
                })
                .collect()
        })
        .collect()
}

/// Greedy numerical column choice of the `m x n` matrix `a`. The rows are first divided by
/// their largest entry (equations have arbitrary units and scales). Then the columns are taken
/// in index (preference) order, each when (1) its size, relative to the rows' largest entries,
/// and (2) the sine of its angle to the span of the columns taken before (Gram-Schmidt, done
/// twice) are both at least [`PIVOT_TOLERANCE`]. (2) does not depend on the column's own
/// scale, so quantities in different units (a speed against a dimensionless ratio) compete
/// fairly; (1) catches columns that vanish up to rounding, such as `2 y` with
/// `y = -L cos(pi / 2)`. Returns the columns taken with their figure (the smaller of the two),
/// and the columns skipped before the last one was taken; `None` if fewer than `m` qualify.
#[allow(clippy::type_complexity)]
fn numeric_columns(a: &[Vec<f64>], m: usize) -> Option<(Vec<usize>, Vec<(usize, f64)>, Vec<(usize, f64)>)> {
    let n = a.first().map_or(0, |r| r.len());
    let mut scaled = a.to_vec();
    for row in &mut scaled {
        let big = row.iter().fold(0.0f64, |b, x| b.max(x.abs()));
        if big == 0.0 || !big.is_finite() {
            return None;
        }
        row.iter_mut().for_each(|x| *x /= big);
    }
    let column = |k: usize| -> Vec<f64> { scaled.iter().map(|r| r[k]).collect() };
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let (mut taken, mut pivots, mut rejected) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..n {
        if taken.len() == m {
            break;
        }
        let mut v = column(k);
        let size = norm(&v);
        for _ in 0..2 {
            for q in &basis {
                let d: f64 = q.iter().zip(&v).map(|(x, y)| x * y).sum();
                v.iter_mut().zip(q).for_each(|(x, y)| *x -= d * y);
            }
        }
        let rest = norm(&v);
        let figure = if size > 0.0 { size.min(rest / size) } else { 0.0 };
        if figure >= PIVOT_TOLERANCE {
            basis.push(v.iter().map(|x| x / rest).collect());
            taken.push(k);
            pivots.push((k, figure));
        } else {
            rejected.push((k, figure));
        }
    }
    (taken.len() == m).then_some((taken, pivots, rejected))
}

/// Columns chosen greedily in index order such that every row is matched to a distinct chosen
/// column; `None` if the rows cannot all be matched.
fn greedy_columns(rows: &[Vec<usize>], n_cols: usize) -> Option<Vec<usize>> {
    let mut cols: Vec<Vec<usize>> = vec![Vec::new(); n_cols];
    for (r, row) in rows.iter().enumerate() {
        for c in row {
            cols[*c].push(r);
        }
    }
    let mut row_of_col: Vec<Option<usize>> = vec![None; n_cols];
    let mut col_of_row: Vec<Option<usize>> = vec![None; rows.len()];
    let mut chosen = Vec::new();
    for c in 0..n_cols {
        if chosen.len() == rows.len() {
            break;
        }
        let mut visited = vec![false; rows.len()];
        if augment_from_column(c, &cols, &mut row_of_col, &mut col_of_row, &mut visited) {
            chosen.push(c);
        }
    }
    (chosen.len() == rows.len()).then(|| {
        chosen.sort_unstable();
        chosen
    })
}

fn augment_from_column(c: usize, cols: &[Vec<usize>], row_of_col: &mut [Option<usize>], col_of_row: &mut [Option<usize>], visited: &mut [bool]) -> bool {
    for &r in &cols[c] {
        if visited[r] {
            continue;
        }
        visited[r] = true;
        let free = match col_of_row[r] {
            None => true,
            Some(c2) => augment_from_column(c2, cols, row_of_col, col_of_row, visited),
        };
        if free {
            col_of_row[r] = Some(c);
            row_of_col[c] = Some(r);
            return true;
        }
    }
    false
}
