//! Structural analysis: from the flat equations to an index-1, sorted and torn system.
//!
//! Passes, in order: alias elimination and constant folding ([`simplify`]), a structural check
//! of the equation count and matching ([`matching`]), index reduction by Pantelides' algorithm
//! with dummy derivatives ([`pantelides`]), sorting into blocks and tearing ([`blt`]).
//! The flat model is never changed: every result is a side table in [`Structure`], and new
//! equations (differentiated ones, equations after substitution) live there too.

pub mod diff;
pub mod eval;
pub mod expr;
pub mod simplify;
pub mod system;
pub mod matching;
pub mod pantelides;
pub mod blt;
pub mod tearing;
mod describe;

pub use describe::describe;

use crate::diagnostic::{Diagnostic, Diagnostics};
use crate::flat::{FlatModel, VarId};
use crate::source::Span;
use blt::{Block, BlockKind};
use diff::{DerivedSymbols, Quantity};
use matching::{maximum_matching, structural_errors, Bipartite, ColumnInfo};
use serde::Serialize;
use simplify::Aliases;
use std::collections::{BTreeMap, BTreeSet};
use system::{incidence, SysEquation, VarRole};

/// The structural analysis of a flat model: side tables over it, plus the equations it made
/// (substituted and differentiated ones). A later phase compiles from the flat model and this.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Structure {
    /// Derivative variables and table partials used by [`Structure::equations`].
    pub symbols: DerivedSymbols,
    pub roles: Vec<VarRole>,
    pub aliases: Aliases,
    /// The index-1 system: the flat equations after substitution, then differentiated ones.
    pub equations: Vec<SysEquation>,
    /// For each equation, its time derivative in `equations`, if it was differentiated.
    pub derivative_equation: Vec<Option<usize>>,
    /// Integrated quantities; the derivative of each is an unknown.
    pub states: Vec<Quantity>,
    pub dummy_derivatives: Vec<Quantity>,
    /// How the dummy derivatives were chosen (see [`pantelides::DummyLevel`]).
    pub dummy_levels: Vec<pantelides::DummyLevel>,
    /// Unknowns of the index-1 system (sorted): everything but states and known variables.
    pub unknowns: Vec<Quantity>,
    /// `matching[i]`: the unknown equation `i` is solved for.
    pub matching: Vec<Quantity>,
    /// Unknowns of each equation.
    pub incidence: Vec<Vec<Quantity>>,
    /// In evaluation order.
    pub blocks: Vec<Block>,
    /// Derivatives of known variables (top-level inputs, algorithm outputs) that the
    /// differentiated equations use: whoever provides the variable must provide these too.
    pub known_derivatives: Vec<Quantity>,
    /// Structural differentiation index of the given DAE (see
    /// [`pantelides::IndexReduction::index`]).
    pub index: u32,
    pub warnings: Diagnostics,
}

/// Runs every structural pass on `model`: alias elimination, the structural check, index
/// reduction with dummy derivatives, matching and sorting with tearing.
pub fn analyze(model: &FlatModel) -> Result<Structure, Diagnostics> {
    analyze_observed(model, &mut |_| {})
}

/// The result of one pass, handed to the observer of [`analyze_observed`].
pub enum PassResult<'a> {
    Aliases(&'a simplify::Simplified),
    IndexReduction(&'a pantelides::IndexReduction),
    Sorted(&'a Structure),
}

/// [`analyze`], calling `observe` after each pass (tests check each pass's invariants).
pub fn analyze_observed(model: &FlatModel, observe: &mut dyn FnMut(PassResult)) -> Result<Structure, Diagnostics> {
    check_references(model)?;
    let mut roles = system::classify_variables(model);
    let simplified = simplify::eliminate_aliases(model, &roles)?;
    observe(PassResult::Aliases(&simplified));
    for v in simplified.aliases.eliminated.keys() {
        roles[v.index()] = VarRole::Eliminated;
    }
    let mut warnings = simplified.warnings;
    let mut symbols = DerivedSymbols::new(model);

    // The structural check on variables (all derivatives of a variable as one): Pantelides'
    // algorithm terminates when this has a perfect matching.
    let unknown_vars: Vec<VarId> = (0..model.variables.len()).map(|v| VarId(v as u32)).filter(|v| roles[v.index()].is_unknown()).collect();
    let col_of: BTreeMap<VarId, usize> = unknown_vars.iter().enumerate().map(|(c, v)| (*v, c)).collect();
    let rows_with = |defining_only: bool| -> Vec<Vec<usize>> {
        simplified
            .equations
            .iter()
            .map(|e| {
                let discrete_ok = |v: VarId| !defining_only || e.lhs == crate::flat::Expr::Var(v) || e.rhs == crate::flat::Expr::Var(v);
                incidence(e, &symbols, |q| col_of.contains_key(&q.var) && (roles[q.var.index()] != VarRole::Discrete || discrete_ok(q.var)))
                    .into_iter()
                    .map(|q| col_of[&q.var])
                    .collect()
            })
            .collect()
    };
    // A discrete unknown is solved from an equation that defines it (`engaged = w > 10`), not
    // from one that only tests it (`tau = if engaged then ...`), else the continuous part would
    // get an equation it cannot use. Only when that is impossible are all equations tried.
    let mut g = Bipartite::new(unknown_vars.len(), rows_with(true));
    let mut m = maximum_matching(&g);
    if !m.is_perfect() {
        g = Bipartite::new(unknown_vars.len(), rows_with(false));
        m = maximum_matching(&g);
    }
    if !m.is_perfect() {
        let names: Vec<String> = unknown_vars.iter().map(|v| model.var(*v).name.clone()).collect();
        let spans: Vec<Span> = unknown_vars.iter().map(|v| model.var(*v).span).collect();
        return Err(structural_errors(model, model, &simplified.equations, &ColumnInfo { names: &names, spans: &spans }, &g, &m));
    }

    // Equations matched to discrete unknowns stay out of index reduction.
    let (mut continuous_eqs, mut discrete_eqs) = (Vec::new(), Vec::new());
    for (i, eq) in simplified.equations.into_iter().enumerate() {
        let col = m.row_to_col[i].unwrap_or(0);
        if roles[unknown_vars[col].index()] == VarRole::Discrete {
            discrete_eqs.push(eq);
        } else {
            continuous_eqs.push(eq);
        }
    }
    let merged_start: pantelides::StartValues = simplified.aliases.start.iter().map(|(v, m)| (*v, m.value.clone())).collect();
    let reduced = pantelides::reduce_index(model, &roles, continuous_eqs, &mut symbols, &merged_start)?;
    observe(PassResult::IndexReduction(&reduced));
    warnings.extend(reduced.warnings);
    let mut equations = reduced.equations;
    let mut derivative_equation = reduced.derivative_equation;
    derivative_equation.extend(discrete_eqs.iter().map(|_| None));
    equations.extend(discrete_eqs);

    // The index-1 system: states are known, everything else is solved for.
    let states: BTreeSet<Quantity> = reduced.states.iter().copied().collect();
    let mut unknowns: Vec<Quantity> = reduced.quantities.iter().filter(|q| !states.contains(q)).copied().collect();
    unknowns.extend(unknown_vars.iter().filter(|v| roles[v.index()] == VarRole::Discrete).map(|v| Quantity::new(*v, 0)));
    unknowns.sort();
    let unknown_set: BTreeSet<Quantity> = unknowns.iter().copied().collect();
    let incidence: Vec<Vec<Quantity>> = equations.iter().map(|e| incidence(e, &symbols, |q| unknown_set.contains(&q))).collect();
    let col_of: BTreeMap<Quantity, usize> = unknowns.iter().enumerate().map(|(c, q)| (*q, c)).collect();
    let g = Bipartite::new(unknowns.len(), incidence.iter().map(|r| r.iter().map(|q| col_of[q]).collect()).collect());
    let m = maximum_matching(&g);
    if !m.is_perfect() {
        let names: Vec<String> = unknowns.iter().map(|q| symbols.quantity_name(model, *q)).collect();
        let spans: Vec<Span> = unknowns.iter().map(|q| model.var(q.var).span).collect();
        let printer = symbols.printing_model(model);
        let mut errors = structural_errors(model, &printer, &equations, &ColumnInfo { names: &names, spans: &spans }, &g, &m);
        for e in &mut errors {
            e.notes.push("after index reduction: please report this model, the structural check before it passed".into());
        }
        return Err(errors);
    }
    let matching: Vec<Quantity> = m.row_to_col.iter().map(|c| unknowns[c.unwrap_or(0)]).collect();
    let known_derivatives: Vec<Quantity> = equations
        .iter()
        .flat_map(|e| system::incidence(e, &symbols, |q| q.order > 0 && roles.get(q.var.index()) == Some(&VarRole::Known)))
        .collect::<BTreeSet<Quantity>>()
        .into_iter()
        .collect();
    let blocks = blt::sort_blocks(&equations, &incidence, &matching, &mut symbols);
    let structure = Structure {
        symbols,
        roles,
        aliases: simplified.aliases,
        equations,
        derivative_equation,
        states: reduced.states,
        dummy_derivatives: reduced.dummy_derivatives,
        dummy_levels: reduced.dummy_levels,
        unknowns,
        matching,
        incidence,
        blocks,
        known_derivatives,
        index: reduced.index,
        warnings,
    };
    observe(PassResult::Sorted(&structure));
    Ok(structure)
}

/// Every variable, table and function an equation or attribute refers to exists: the passes index by
/// these ids, so a malformed model is refused here rather than making them fail.
fn check_references(model: &FlatModel) -> Result<(), Diagnostics> {
    let mut errors = Vec::new();
    let attributes = model.variables.iter().map(|v| (v.span, [&v.binding, &v.start, &v.min, &v.max, &v.nominal]));
    let attributes = attributes.map(|(span, xs)| (span, xs.into_iter().flatten().collect::<Vec<_>>()));
    let equations = model.equations.iter().map(|e| (e.span, vec![&e.lhs, &e.rhs]));
    for (span, exprs) in equations.chain(attributes) {
        let mut bad = None;
        for side in exprs {
            side.visit(&mut |x| {
                let missing = match x {
                    crate::flat::Expr::Var(v) | crate::flat::Expr::Der(v) | crate::flat::Expr::Pre(v) => {
                        (v.index() >= model.variables.len()).then(|| v.to_string())
                    }
                    crate::flat::Expr::Table(t, _) => (t.index() >= model.tables.len()).then(|| t.to_string()),
                    crate::flat::Expr::Call(f, _) => (f.index() >= model.functions.len()).then(|| f.to_string()),
                    crate::flat::Expr::Local(l) => Some(format!("local {l}")),
                    _ => None,
                };
                bad = bad.take().or(missing);
            });
        }
        if let Some(what) = bad {
            errors.push(
                Diagnostic::error(crate::diagnostic::ErrorCode::InvalidConstruct, format!("internal error: expression refers to `{what}`, which the flat model does not have"))
                    .at(span, "in this equation or declaration"),
            );
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors)
    }
}

impl Structure {
    /// Checks the invariants: a perfect matching on the incidence, every equation in exactly
    /// one block, blocks in topological order, torn loops solvable in their order.
    pub fn verify(&self) -> Result<(), String> {
        let n = self.equations.len();
        if self.matching.len() != n || self.incidence.len() != n || self.unknowns.len() != n {
            return Err(format!("{n} equations, {} matched, {} unknowns", self.matching.len(), self.unknowns.len()));
        }
        let matched: BTreeSet<Quantity> = self.matching.iter().copied().collect();
        if matched.len() != n || matched != self.unknowns.iter().copied().collect() {
            return Err("the matching is not a bijection onto the unknowns".into());
        }
        for (i, q) in self.matching.iter().enumerate() {
            if !self.incidence[i].contains(q) {
                return Err(format!("equation {i} is matched to {q:?}, which it does not contain"));
            }
        }
        let states: BTreeSet<Quantity> = self.states.iter().copied().collect();
        if states.iter().any(|s| matched.contains(s)) {
            return Err("a state is also an unknown".into());
        }
        let mut seen = vec![false; n];
        let mut solved: BTreeSet<Quantity> = BTreeSet::new();
        for (b, block) in self.blocks.iter().enumerate() {
            let own: BTreeSet<Quantity> = block.unknowns.iter().copied().collect();
            for &e in &block.equations {
                if e >= n || std::mem::replace(&mut seen[e], true) {
                    return Err(format!("equation {e} is in no or in two blocks"));
                }
                if let Some(q) = self.incidence[e].iter().find(|q| !solved.contains(q) && !own.contains(q)) {
                    return Err(format!("block {b} uses {q:?} before it is solved"));
                }
                if !own.contains(&self.matching[e]) {
                    return Err(format!("block {b} does not determine the unknown of its equation {e}"));
                }
            }
            let uses = |e: &crate::flat::Expr, q: Quantity| expr::any_node(e, &mut |x| self.symbols.leaf_quantity(x) == Some(q));
            let explicit: Vec<&blt::SolvedEquation> = match &block.kind {
                BlockKind::Explicit(x) => vec![x],
                BlockKind::Torn(t) => t.inner.iter().collect(),
                BlockKind::Implicit { .. } => vec![],
            };
            if let Some(x) = explicit.iter().find(|x| uses(&x.solution, x.unknown)) {
                return Err(format!("block {b}: the solution for {:?} refers to itself", x.unknown));
            }
            if let BlockKind::Torn(t) = &block.kind {
                if t.tearing_vars.len() != t.residual_equations.len() || t.tearing_vars.len() + t.inner.len() != own.len() {
                    return Err(format!("block {b}: {} tearing variables, {} residuals", t.tearing_vars.len(), t.residual_equations.len()));
                }
                if !tearing::torn_loop_nonsingular(t, &self.incidence) {
                    return Err(format!("block {b}: the residuals' Jacobian in the tearing variables is structurally singular"));
                }
                let mut known: BTreeSet<Quantity> = t.tearing_vars.iter().copied().collect();
                for s in &t.inner {
                    if let Some(q) = self.incidence[s.equation].iter().find(|q| own.contains(q) && !known.contains(q) && **q != s.unknown) {
                        return Err(format!("block {b}: equation {} uses {q:?} before it is solved", s.equation));
                    }
                    known.insert(s.unknown);
                }
            }
            solved.extend(own);
        }
        if seen.iter().any(|s| !s) {
            return Err("an equation is in no block".into());
        }
        Ok(())
    }

    /// A readable name of a quantity.
    pub fn name(&self, model: &FlatModel, q: Quantity) -> String {
        self.symbols.quantity_name(model, q)
    }
}

/// Renders a structure error as one line per label, for tests and logs without sources.
pub fn diagnostic_summary(d: &Diagnostic) -> String {
    let mut s = format!("[{}] {}", d.code, d.message);
    for l in &d.labels {
        s.push_str(&format!("\n  {} {}..{}: {}", if l.primary { "-->" } else { "   " }, l.span.start, l.span.end, l.message));
    }
    for n in &d.notes {
        s.push_str(&format!("\n  note: {n}"));
    }
    if let Some(h) = &d.help {
        s.push_str(&format!("\n  help: {h}"));
    }
    s
}
