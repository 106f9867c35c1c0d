//! Sorting into blocks (block lower triangular form) and tearing of algebraic loops.
//!
//! Each equation is solved for its matched unknown; equation `i` depends on equation `j` when
//! it uses the unknown solved by `j`. The strongly connected components of that graph, in
//! topological order, are the blocks: one equation (solved explicitly when it can be solved for
//! its unknown symbolically and uniquely, see [`super::tearing::solve_for`], else numerically),
//! or an algebraic loop, torn ([`super::tearing`]): a few tearing variables are guessed, the
//! other equations of the loop are solved one after the other, and the remaining residual
//! equations are what a Newton iteration drives to zero.

use super::diff::{partial_derivative, DerivedSymbols, Quantity};
use super::expr::{any_node, div, is_zero, neg, rewrite, simplify};
use super::system::SysEquation;
use super::tearing::{solve_for, tear_loop};
use crate::flat::{BinaryOp, Builtin, Expr};
use petgraph::graph::{DiGraph, NodeIndex};
use serde::Serialize;

/// An equation solved explicitly for one unknown: `unknown = solution`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SolvedEquation {
    pub equation: usize,
    pub unknown: Quantity,
    pub solution: Expr,
}

/// A torn algebraic loop.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TornLoop {
    /// Guessed by the iteration.
    pub tearing_vars: Vec<Quantity>,
    /// Solved in this order given the tearing variables.
    pub inner: Vec<SolvedEquation>,
    /// Equations whose residuals the iteration drives to zero (as many as tearing variables).
    pub residual_equations: Vec<usize>,
    /// `(equation, unknown, d residual / d unknown)` for every equation of the loop and every
    /// unknown of the loop it contains: the sparse Jacobian a Newton iteration needs (by the
    /// chain rule through the inner equations, or on the whole loop). `None` entries could
    /// not be formed (user functions).
    pub jacobian: Vec<(usize, Quantity, Option<Expr>)>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum BlockKind {
    /// One equation solved symbolically for its unknown: `unknown = solution`.
    Explicit(SolvedEquation),
    /// One equation solved numerically for its unknown: `residual = 0`, with `d residual /
    /// d unknown` when it could be formed.
    Implicit { equation: usize, unknown: Quantity, residual: Expr, jacobian: Option<Expr> },
    /// An algebraic loop.
    Torn(TornLoop),
}

/// One block of the sorted system.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Block {
    /// Sorted.
    pub equations: Vec<usize>,
    /// The unknowns the block determines, sorted.
    pub unknowns: Vec<Quantity>,
    pub kind: BlockKind,
}

/// The blocks in evaluation order, for equations `rows` (unknowns each uses) and the unknown
/// `solves[i]` equation `i` is matched to.
pub fn sort_blocks(equations: &[SysEquation], rows: &[Vec<Quantity>], solves: &[Quantity], symbols: &mut DerivedSymbols) -> Vec<Block> {
    let mut graph = DiGraph::<usize, ()>::new();
    let nodes: Vec<NodeIndex> = (0..equations.len()).map(|i| graph.add_node(i)).collect();
    let solver_of: std::collections::BTreeMap<Quantity, usize> = solves.iter().enumerate().map(|(i, q)| (*q, i)).collect();
    for (i, row) in rows.iter().enumerate() {
        for q in row {
            if let Some(&j) = solver_of.get(q) {
                if j != i {
                    // i needs j: in the reverse topological order Tarjan returns, j comes first.
                    graph.add_edge(nodes[i], nodes[j], ());
                }
            }
        }
    }
    petgraph::algo::tarjan_scc(&graph)
        .into_iter()
        .map(|component| {
            let mut eqs: Vec<usize> = component.into_iter().map(|n| graph[n]).collect();
            eqs.sort_unstable();
            let mut unknowns: Vec<Quantity> = eqs.iter().map(|e| solves[*e]).collect();
            unknowns.sort();
            let kind = if let [e] = eqs[..] {
                let residual = equations[e].residual();
                match solve_for(&residual, solves[e], symbols) {
                    Some(solution) => BlockKind::Explicit(SolvedEquation { equation: e, unknown: solves[e], solution }),
                    None => {
                        let jacobian = partial_derivative(&residual, solves[e], symbols).ok();
                        BlockKind::Implicit { equation: e, unknown: solves[e], residual, jacobian }
                    }
                }
            } else {
                BlockKind::Torn(tear_loop(equations, rows, &eqs, &unknowns, symbols))
            };
            Block { equations: eqs, unknowns, kind }
        })
        .collect()
}

/// Whether `q` occurs where `e` is not differentiable in it (conditions, indices, piecewise
/// constant functions), so that a zero derivative there does not mean independence.
fn occurs_discontinuously(e: &Expr, q: Quantity, symbols: &DerivedSymbols) -> bool {
    let has_q = |x: &Expr| any_node(x, &mut |y| symbols.leaf_quantity(y) == Some(q));
    any_node(e, &mut |x| match x {
        Expr::If(c, _, _) => has_q(c),
        Expr::Select { index, .. } => has_q(index),
        Expr::Not(a) => has_q(a),
        Expr::Binary(op, a, b) if !matches!(op, BinaryOp::Add | BinaryOp::Sub | BinaryOp::Mul | BinaryOp::Div | BinaryOp::Pow) => has_q(a) || has_q(b),
        Expr::Builtin(Builtin::Sign | Builtin::Floor | Builtin::Ceil | Builtin::Integer | Builtin::Sample | Builtin::Edge, args) => args.iter().any(has_q),
        _ => false,
    })
}

/// `residual = 0` solved for `q` when the residual is linear in it: `q = -r(0) / (dr/dq)`.
pub fn solve_linear(residual: &Expr, q: Quantity, symbols: &mut DerivedSymbols) -> Option<Expr> {
    if occurs_discontinuously(residual, q, symbols) {
        return None;
    }
    let coefficient = partial_derivative(residual, q, symbols).ok()?;
    let mentions_q = any_node(&coefficient, &mut |y| symbols.leaf_quantity(y) == Some(q));
    if is_zero(&coefficient) || mentions_q {
        return None;
    }
    let rest = rewrite(residual, &mut |x| (symbols.leaf_quantity(x) == Some(q)).then_some(Expr::Const(0.0)));
    Some(simplify(&neg(div(rest, coefficient))))
}
