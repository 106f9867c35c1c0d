//! The equations the structure phase works on, and which variables are unknowns.

use super::expr::sub;
use crate::flat::{Causality, EqId, Equation, Expr, FlatModel, ScalarType, Statement, VarId, VarKind, WhenAction};
use serde::Serialize;

/// What a variable is for the equation system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum VarRole {
    /// A continuous Real unknown: a state or an algebraic variable.
    Continuous,
    /// A discrete (Integer, Boolean or discrete Real) unknown given by an equation, such as
    /// `engaged = w > 10`: solved like an algebraic variable, never differentiated.
    Discrete,
    /// Known to the equation system: parameters, constants, top-level inputs, discrete
    /// variables assigned in `when` clauses, variables assigned in algorithm sections (computed
    /// by the algorithm, which a later phase schedules), discrete variables assigned in initial
    /// algorithms (their initial value).
    Known,
    /// Removed by alias elimination (see [`super::simplify::Aliases`]).
    Eliminated,
}

impl VarRole {
    /// Whether the variable is an unknown of the equation system.
    pub fn is_unknown(self) -> bool {
        matches!(self, VarRole::Continuous | VarRole::Discrete)
    }
}

/// The role of every model variable.
pub fn classify_variables(model: &FlatModel) -> Vec<VarRole> {
    let mut assigned = vec![false; model.variables.len()];
    let mut mark = |v: VarId| {
        if let Some(a) = assigned.get_mut(v.index()) {
            *a = true;
        }
    };
    for w in &model.whens {
        for b in &w.branches {
            for a in &b.actions {
                if let WhenAction::Assign { var, .. } = a {
                    mark(*var);
                }
            }
        }
    }
    for alg in model.algorithms.iter() {
        mark_assigned(&alg.body, &mut mark);
    }
    // A discrete variable (or an Integer or Boolean) that an initial algorithm sets is known
    // too: the simulator gives it that initial value. Continuous Reals it sets are states
    // whose initial equations it gives.
    let discrete = |v: VarId| model.variables.get(v.index()).is_some_and(|x| x.kind == VarKind::Discrete || x.ty != ScalarType::Real);
    for alg in &model.initial_algorithms {
        let mut marked = Vec::new();
        mark_assigned(&alg.body, &mut |v| marked.push(v));
        marked.into_iter().filter(|v| discrete(*v)).for_each(&mut mark);
    }
    model
        .variables
        .iter()
        .zip(&assigned)
        .map(|(v, assigned)| match v.kind {
            VarKind::Constant | VarKind::Parameter => VarRole::Known,
            _ if v.causality == Causality::Input || *assigned => VarRole::Known,
            VarKind::Continuous if v.ty == ScalarType::Real => VarRole::Continuous,
            VarKind::Continuous | VarKind::Discrete => VarRole::Discrete,
        })
        .collect()
}

fn mark_assigned(body: &[Statement], mark: &mut impl FnMut(VarId)) {
    for s in body {
        match s {
            Statement::Assign { target: crate::flat::Target::Var(v), .. } => mark(*v),
            Statement::If { branches, otherwise, .. } => {
                branches.iter().for_each(|(_, b)| mark_assigned(b, mark));
                mark_assigned(otherwise, mark);
            }
            Statement::When { branches, .. } => branches.iter().for_each(|(_, b)| mark_assigned(b, mark)),
            Statement::For { body, .. } | Statement::While { body, .. } => mark_assigned(body, mark),
            _ => {}
        }
    }
}

/// Where an equation of the structure comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum EquationSource {
    /// A flat equation (after alias substitution and folding).
    Flat(EqId),
    /// The time derivative of equation `i` of the structure.
    Derivative(usize),
}

/// One equation `lhs = rhs` of the structure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SysEquation {
    pub lhs: Expr,
    pub rhs: Expr,
    pub source: EquationSource,
    /// The flat equation it was made from (for its span and origin).
    pub flat: EqId,
    /// How many times the flat equation was differentiated.
    pub order: u32,
}

impl SysEquation {
    /// `lhs - rhs`, simplified.
    pub fn residual(&self) -> Expr {
        sub(self.lhs.clone(), self.rhs.clone())
    }

    pub fn flat_equation<'m>(&self, model: &'m FlatModel) -> Option<&'m Equation> {
        model.equations.get(self.flat.index())
    }
}

/// The quantities (variables and derivatives) of `eq` for which `keep` holds, sorted.
pub fn incidence(
    eq: &SysEquation,
    symbols: &super::diff::DerivedSymbols,
    keep: impl Fn(super::diff::Quantity) -> bool,
) -> Vec<super::diff::Quantity> {
    let mut qs = std::collections::BTreeSet::new();
    for side in [&eq.lhs, &eq.rhs] {
        side.visit(&mut |x| {
            if let Some(q) = symbols.leaf_quantity(x) {
                if keep(q) {
                    qs.insert(q);
                }
            }
        });
    }
    qs.into_iter().collect()
}
