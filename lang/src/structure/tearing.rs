//! Tearing of algebraic loops, and the symbolic solution of one equation for one unknown.
//!
//! # Solving an equation for an unknown
//! [`solve_for`] gives `q = solution` for `residual = 0` when the solution is unique and
//! symbolic: the residual is linear in `q` (`a q + b` with `a` free of `q`, wherever `q`
//! occurs), or `q` occurs once, under invertible operations only: `+`, `-`, negation, `*` and
//! `/` by (or of) an expression free of `q`, `exp`, `log`, `log10`, `sqrt` (inverted by
//! squaring: `sqrt` is one-to-one), `atan`, a constant non-integer power (`u ^ c` is finite only
//! for `u >= 0`, where it is one-to-one), a constant positive base (`c ^ u`), `noEvent`,
//! `smooth`, and `if` whose condition is free of `q` (each branch solved on its own). Dividing
//! by the factor of `q` (or by the right-hand side, for `q` in a denominator) is safe wherever
//! the equation determines `q` at all: that factor is the residual's derivative in `q` up to a
//! nonzero factor, so it vanishes only where a Newton iteration would be singular as well.
//! Within a loop that argument fails (the loop may determine `q` where this one equation does
//! not), so there a divisor with another unknown of the loop is refused
//! ([`solve_for_dividing`]): `P = v i` is not solved for `v` as `P / i`. Everything else (user functions and tables of `q`, `min`/`max`/`abs`, periodic functions,
//! even powers) stays iterative.
//!
//! # Tearing
//! [`tear_loop`] follows Cellier's heuristics (Cellier & Kofman, *Continuous System
//! Simulation*, ch. 7; Elmqvist & Otter 1994): make causal every equation that has one unknown
//! left and can be solved for it; assign every unknown that occurs in one remaining equation
//! only to that equation (evaluated last); when neither applies, tear the unknown that occurs
//! in the most remaining equations, then the one that makes the most equations causal at once,
//! then the one with the most positions where it could not be solved anyway (and, as a second
//! try, the first two rules in the other order; the smaller tear set wins). For loops small
//! enough, an exhaustive search over smaller tear sets (in increasing size) then looks for a
//! smaller set. Every result is checked: the residual equations' Jacobian in the tearing
//! variables (through the inner equations) must have a perfect structural matching, else the
//! loop is solved as a whole (every unknown a tearing variable), which is never singular when
//! the loop is not.

use super::blt::{solve_linear, SolvedEquation, TornLoop};
use super::diff::{partial_derivative, DerivedSymbols, Quantity};
use super::expr::{add, any_node, builtin, constant, div, if_then_else, is_zero, mul, neg, pow, simplify, sub};
use super::matching::{maximum_matching, Bipartite};
use super::system::SysEquation;
use crate::flat::{BinaryOp, Builtin, Expr};
use std::collections::{BTreeMap, BTreeSet};

/// At most this many candidate tear sets are tried by the exhaustive search of a loop; beyond
/// it the heuristic's set stands (the search is exponential in the loop size).
const EXHAUSTIVE_BUDGET: usize = 50_000;

/// `residual = 0` solved for `q`, when the solution is unique and symbolic (see the module
/// documentation); `None` leaves the equation to a numerical iteration.
pub fn solve_for(residual: &Expr, q: Quantity, symbols: &mut DerivedSymbols) -> Option<Expr> {
    solve_for_dividing(residual, q, symbols, &|_| true)
}

/// [`solve_for`], where every divisor the solution introduces (the factor of `q`, or the
/// right-hand side for `q` in a denominator) satisfies `divisor_ok`. Within a loop a divisor
/// with another unknown of the loop is refused: `P = v i` solved for `v` as `P / i` is 0 / 0
/// wherever `i` passes through zero, although the loop as a whole determines `v` there.
pub fn solve_for_dividing(residual: &Expr, q: Quantity, symbols: &mut DerivedSymbols, divisor_ok: &dyn Fn(&Expr) -> bool) -> Option<Expr> {
    // The established linear solution first, so that equations it handles keep their form.
    if let Some(s) = solve_linear(residual, q, symbols) {
        let coefficient = partial_derivative(residual, q, symbols).ok()?;
        if divisor_ok(&coefficient) {
            return Some(s);
        }
    }
    let has_q = |x: &Expr| any_node(x, &mut |y| symbols.leaf_quantity(y) == Some(q));
    if !has_q(residual) {
        return None;
    }
    if let Some((coefficient, rest)) = linear_parts(residual, &has_q) {
        if !is_zero(&coefficient) && !has_zero_branch(&coefficient) && divisor_ok(&coefficient) {
            return Some(simplify(&neg(div(rest, coefficient))));
        }
    }
    invert(residual, Expr::Const(0.0), &has_q, divisor_ok).map(|s| simplify(&s))
}

/// Whether an `if` coefficient is zero in one of its branches: there the equation would not
/// determine the unknown, and dividing by it would not be safe.
fn has_zero_branch(e: &Expr) -> bool {
    match e {
        Expr::If(_, a, b) => is_zero(a) || is_zero(b) || has_zero_branch(a) || has_zero_branch(b),
        _ => false,
    }
}

/// `e = a q + b` with `a`, `b` free of `q` (`has_q` tells where `q` occurs): `(a, b)`. Unlike the
/// partial derivative, this looks into no subexpression free of `q` (so user functions of other
/// unknowns do not matter).
fn linear_parts(e: &Expr, has_q: &dyn Fn(&Expr) -> bool) -> Option<(Expr, Expr)> {
    if !has_q(e) {
        return Some((Expr::Const(0.0), e.clone()));
    }
    match e {
        Expr::Var(_) | Expr::Der(_) => Some((Expr::Const(1.0), Expr::Const(0.0))),
        Expr::Neg(a) => linear_parts(a, has_q).map(|(c, d)| (neg(c), neg(d))),
        Expr::Binary(op @ (BinaryOp::Add | BinaryOp::Sub), a, b) => {
            let (ca, da) = linear_parts(a, has_q)?;
            let (cb, db) = linear_parts(b, has_q)?;
            Some(if *op == BinaryOp::Add { (add(ca, cb), add(da, db)) } else { (sub(ca, cb), sub(da, db)) })
        }
        Expr::Binary(BinaryOp::Mul, a, b) if !has_q(a) => linear_parts(b, has_q).map(|(c, d)| (mul((**a).clone(), c), mul((**a).clone(), d))),
        Expr::Binary(BinaryOp::Mul, a, b) if !has_q(b) => linear_parts(a, has_q).map(|(c, d)| (mul(c, (**b).clone()), mul(d, (**b).clone()))),
        Expr::Binary(BinaryOp::Div, a, b) if !has_q(b) => linear_parts(a, has_q).map(|(c, d)| (div(c, (**b).clone()), div(d, (**b).clone()))),
        Expr::If(cond, a, b) if !has_q(cond) => {
            let (ca, da) = linear_parts(a, has_q)?;
            let (cb, db) = linear_parts(b, has_q)?;
            Some((if_then_else((**cond).clone(), ca, cb), if_then_else((**cond).clone(), da, db)))
        }
        Expr::Builtin(Builtin::NoEvent, args) if args.len() == 1 => linear_parts(&args[0], has_q),
        _ => None,
    }
}

/// Whether a leaf for which `hit` holds occurs in `e` where the value of `e` varies with it:
/// not only in conditions, relations, indices or piecewise constant functions (`1 / eta` or
/// `eta` by the sign of a power is a factor that never vanishes, whatever the power).
fn varies_with(e: &Expr, hit: &dyn Fn(&Expr) -> bool) -> bool {
    use BinaryOp::*;
    match e {
        Expr::Const(_) | Expr::Bool(_) | Expr::Time | Expr::Local(_) | Expr::Pre(_) | Expr::Not(_) => false,
        Expr::Var(_) | Expr::Der(_) => hit(e),
        Expr::Neg(a) => varies_with(a, hit),
        Expr::Binary(Add | Sub | Mul | Div | Pow, a, b) => varies_with(a, hit) || varies_with(b, hit),
        Expr::Binary(..) => false,
        Expr::If(_, a, b) => varies_with(a, hit) || varies_with(b, hit),
        Expr::Select { elements, .. } => elements.iter().any(|x| varies_with(x, hit)),
        Expr::Builtin(Builtin::Sign | Builtin::Floor | Builtin::Ceil | Builtin::Integer | Builtin::Sample | Builtin::Edge | Builtin::Initial, _) => false,
        Expr::Builtin(_, args) | Expr::Call(_, args) | Expr::Table(_, args) => args.iter().any(|x| varies_with(x, hit)),
    }
}

/// Solves `e = r` for the one occurrence of `q` in `e` by inverting the operations on its path.
fn invert(e: &Expr, r: Expr, has_q: &dyn Fn(&Expr) -> bool, divisor_ok: &dyn Fn(&Expr) -> bool) -> Option<Expr> {
    use BinaryOp::*;
    let one = |a: &Expr, b: &Expr| match (has_q(a), has_q(b)) {
        (true, false) => Some(true),
        (false, true) => Some(false),
        _ => None,
    };
    match e {
        Expr::Var(_) | Expr::Der(_) if has_q(e) => Some(r),
        Expr::Neg(a) => invert(a, neg(r), has_q, divisor_ok),
        Expr::Binary(op, a, b) => {
            let in_a = one(a, b)?;
            let (a, b) = ((**a).clone(), (**b).clone());
            match (op, in_a) {
                (Add, true) => invert(&a, sub(r, b), has_q, divisor_ok),
                (Add, false) => invert(&b, sub(r, a), has_q, divisor_ok),
                (Sub, true) => invert(&a, add(r, b), has_q, divisor_ok),
                (Sub, false) => invert(&b, sub(a, r), has_q, divisor_ok),
                (Mul, true) if divisor_ok(&b) => invert(&a, div(r, b), has_q, divisor_ok),
                (Mul, false) if divisor_ok(&a) => invert(&b, div(r, a), has_q, divisor_ok),
                (Div, true) => invert(&a, mul(r, b), has_q, divisor_ok),
                (Div, false) if divisor_ok(&r) => invert(&b, div(a, r), has_q, divisor_ok),
                (Pow, true) => {
                    let c = constant(&b)?;
                    // Finite only for a >= 0 (a non-integer exponent), where it is one-to-one.
                    (c.fract() != 0.0 && c.is_finite()).then_some(())?;
                    invert(&a, pow(r, Expr::Const(1.0 / c)), has_q, divisor_ok)
                }
                (Pow, false) => {
                    let c = constant(&a)?;
                    (c > 0.0 && c != 1.0 && c.is_finite()).then_some(())?;
                    invert(&b, div(builtin(Builtin::Log, vec![r]), Expr::Const(c.ln())), has_q, divisor_ok)
                }
                _ => None,
            }
        }
        Expr::If(cond, a, b) if !has_q(cond) && has_q(a) && has_q(b) => {
            let sa = invert(a, r.clone(), has_q, divisor_ok)?;
            let sb = invert(b, r, has_q, divisor_ok)?;
            Some(if_then_else((**cond).clone(), sa, sb))
        }
        Expr::Builtin(f, args) => {
            let x = match (f, &args[..]) {
                (Builtin::Smooth, [_, x]) => return invert(x, r, has_q, divisor_ok),
                (_, [x]) => x,
                _ => return None,
            };
            let inverse = match f {
                Builtin::Exp => builtin(Builtin::Log, vec![r]),
                Builtin::Log => builtin(Builtin::Exp, vec![r]),
                Builtin::Log10 => pow(Expr::Const(10.0), r),
                Builtin::Sqrt => pow(r, Expr::Const(2.0)),
                // atan maps onto (-pi/2, pi/2), where tan is its inverse.
                Builtin::Atan => builtin(Builtin::Tan, vec![r]),
                Builtin::NoEvent => builtin(Builtin::NoEvent, vec![r]),
                _ => return None,
            };
            invert(x, inverse, has_q, divisor_ok)
        }
        _ => None,
    }
}

/// The loop's equations and unknowns in local numbering, with what each equation can be
/// solved for.
struct LoopGraph {
    /// Unknowns of the loop each equation contains (local indices).
    vars_of: Vec<Vec<usize>>,
    /// Equations each unknown occurs in (local indices).
    eqs_of: Vec<Vec<usize>>,
    /// `(equation, unknown)` -> solution, where the equation solves for the unknown.
    solutions: BTreeMap<(usize, usize), Expr>,
}

impl LoopGraph {
    fn solvable(&self, e: usize, v: usize) -> bool {
        self.solutions.contains_key(&(e, v))
    }
}

/// An assignment of the loop: tearing variables, equations solved in evaluation order
/// `(equation, unknown)` (local indices), residual equations.
#[derive(Clone, Debug)]
struct Tearing {
    tears: Vec<usize>,
    order: Vec<(usize, usize)>,
    residuals: Vec<usize>,
}

/// Cellier's heuristic (see the module documentation); with `backward`, unknowns that occur in
/// one remaining equation only are assigned to it; with `causal_first`, the tearing variable is
/// the one that makes the most equations causal, then the most frequent (the two rules of thumb
/// in the other order: neither order wins on every loop).
fn cellier(g: &LoopGraph, backward: bool, causal_first: bool) -> Tearing {
    let (n_eq, n_var) = (g.vars_of.len(), g.eqs_of.len());
    let mut known = vec![false; n_var];
    let mut used = vec![false; n_eq];
    let mut forward = Vec::new();
    let mut tail = Vec::new();
    let mut tears = Vec::new();
    let open = |e: usize, known: &[bool]| g.vars_of[e].iter().copied().filter(|v| !known[*v]).collect::<Vec<usize>>();
    loop {
        let mut progress = true;
        while progress {
            progress = false;
            for e in 0..n_eq {
                if used[e] {
                    continue;
                }
                if let [v] = open(e, &known)[..] {
                    if g.solvable(e, v) {
                        used[e] = true;
                        known[v] = true;
                        forward.push((e, v));
                        progress = true;
                    }
                }
            }
            if !backward {
                continue;
            }
            for v in 0..n_var {
                if known[v] {
                    continue;
                }
                let mut remaining = g.eqs_of[v].iter().copied().filter(|e| !used[*e]);
                if let (Some(e), None) = (remaining.next(), remaining.next()) {
                    if g.solvable(e, v) {
                        used[e] = true;
                        known[v] = true;
                        tail.push((e, v));
                        progress = true;
                    }
                }
            }
        }
        let score = |v: usize| {
            let remaining: Vec<usize> = g.eqs_of[v].iter().copied().filter(|e| !used[*e]).collect();
            let causal = remaining
                .iter()
                .filter(|&&e| match open(e, &known)[..] {
                    [a, b] => g.solvable(e, if a == v { b } else { a }),
                    _ => false,
                })
                .count();
            let unsolvable = remaining.iter().filter(|&&e| !g.solvable(e, v)).count();
            let (first, second) = if causal_first { (causal, remaining.len()) } else { (remaining.len(), causal) };
            (first, second, unsolvable, std::cmp::Reverse(v))
        };
        let Some(v) = (0..n_var).filter(|v| !known[*v]).max_by_key(|v| score(*v)) else { break };
        known[v] = true;
        tears.push(v);
    }
    tail.reverse();
    forward.extend(tail);
    let residuals = (0..n_eq).filter(|e| !used[*e]).collect();
    Tearing { tears, order: forward, residuals }
}

/// With `tears` known, the loop solved forward (an equation with one unknown left that it can
/// be solved for, one after the other), if every unknown is reached that way.
fn causalize(g: &LoopGraph, tears: &[usize]) -> Option<Tearing> {
    let (n_eq, n_var) = (g.vars_of.len(), g.eqs_of.len());
    let mut known = vec![false; n_var];
    let mut n_open: Vec<usize> = g.vars_of.iter().map(|vs| vs.len()).collect();
    let mut used = vec![false; n_eq];
    let mut order = Vec::with_capacity(n_var);
    let mut queue: Vec<usize> = Vec::new();
    let mark = |v: usize, known: &mut [bool], n_open: &mut [usize], queue: &mut Vec<usize>| {
        known[v] = true;
        for &e in &g.eqs_of[v] {
            n_open[e] -= 1;
            if n_open[e] == 1 {
                queue.push(e);
            }
        }
    };
    for &v in tears {
        mark(v, &mut known, &mut n_open, &mut queue);
    }
    queue.extend((0..n_eq).filter(|e| n_open[*e] == 1));
    queue.sort_unstable();
    queue.dedup();
    // A stack keeps this linear; any order reaches the same set (an equation with one open
    // unknown stays so until that unknown is known).
    while let Some(e) = queue.pop() {
        if used[e] || n_open[e] != 1 {
            continue;
        }
        let Some(&v) = g.vars_of[e].iter().find(|v| !known[**v]) else { continue };
        if !g.solvable(e, v) {
            continue;
        }
        used[e] = true;
        order.push((e, v));
        mark(v, &mut known, &mut n_open, &mut queue);
    }
    if order.len() + tears.len() != n_var {
        return None;
    }
    Some(Tearing { tears: tears.to_vec(), order, residuals: (0..n_eq).filter(|e| !used[*e]).collect() })
}

/// Whether the residual equations' Jacobian in the tearing variables, through the solved
/// equations, has a perfect structural matching.
fn nonsingular(g: &LoopGraph, t: &Tearing) -> bool {
    if t.tears.len() != t.residuals.len() {
        return false;
    }
    let n_var = g.eqs_of.len();
    let column: BTreeMap<usize, usize> = t.tears.iter().enumerate().map(|(c, v)| (*v, c)).collect();
    let mut depends: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n_var];
    for (&v, &c) in &column {
        depends[v].insert(c);
    }
    for &(e, v) in &t.order {
        let d: BTreeSet<usize> = g.vars_of[e].iter().filter(|u| **u != v).flat_map(|u| depends[*u].iter().copied()).collect();
        depends[v] = d;
    }
    let rows: Vec<Vec<usize>> =
        t.residuals.iter().map(|&e| g.vars_of[e].iter().flat_map(|u| depends[*u].iter().copied()).collect::<BTreeSet<usize>>().into_iter().collect()).collect();
    maximum_matching(&Bipartite::new(t.tears.len(), rows)).is_perfect()
}

/// The smallest tear set with fewer than `bound` variables, found by trying sets in increasing
/// size (candidates in the order of `preference`), within [`EXHAUSTIVE_BUDGET`] tries.
fn exhaustive(g: &LoopGraph, bound: usize, preference: &[usize]) -> Option<Tearing> {
    let n = preference.len();
    let mut tries = 0usize;
    for k in 1..bound {
        // Skip a size whose subsets would not fit the budget left.
        if binomial(n, k).is_none_or(|c| tries + c > EXHAUSTIVE_BUDGET) {
            return None;
        }
        let mut pick: Vec<usize> = (0..k).collect();
        loop {
            tries += 1;
            let tears: Vec<usize> = pick.iter().map(|&i| preference[i]).collect();
            if let Some(t) = causalize(g, &tears).filter(|t| nonsingular(g, t)) {
                return Some(t);
            }
            // Next k-subset in lexicographic order.
            let Some(i) = (0..k).rev().find(|&i| pick[i] < n - k + i) else { break };
            pick[i] += 1;
            for j in i + 1..k {
                pick[j] = pick[j - 1] + 1;
            }
        }
    }
    None
}

/// `n choose k`, `None` on overflow.
fn binomial(n: usize, k: usize) -> Option<usize> {
    if k > n {
        return Some(0);
    }
    let mut c: usize = 1;
    for i in 0..k.min(n - k) {
        c = c.checked_mul(n - i)? / (i + 1);
    }
    Some(c)
}

/// Tears the loop of equations `eqs` (indices into `equations`, with their unknowns `rows`)
/// in `unknowns`; see the module documentation.
pub fn tear_loop(equations: &[SysEquation], rows: &[Vec<Quantity>], eqs: &[usize], unknowns: &[Quantity], symbols: &mut DerivedSymbols) -> TornLoop {
    let local: BTreeMap<Quantity, usize> = unknowns.iter().enumerate().map(|(i, q)| (*q, i)).collect();
    let vars_of: Vec<Vec<usize>> = eqs.iter().map(|&e| rows[e].iter().filter_map(|q| local.get(q).copied()).collect()).collect();
    let mut eqs_of = vec![Vec::new(); unknowns.len()];
    for (e, vs) in vars_of.iter().enumerate() {
        for &v in vs {
            eqs_of[v].push(e);
        }
    }
    let mut solutions = BTreeMap::new();
    // The divisor test reads the symbols while the solver may add derivative variables.
    let reader = symbols.clone();
    let divisor_ok = |x: &Expr| !varies_with(x, &|y| reader.leaf_quantity(y).is_some_and(|q| local.contains_key(&q)));
    for (e, vs) in vars_of.iter().enumerate() {
        let residual = equations[eqs[e]].residual();
        for &v in vs {
            if let Some(s) = solve_for_dividing(&residual, unknowns[v], symbols, &divisor_ok) {
                solutions.insert((e, v), s);
            }
        }
    }
    let g = LoopGraph { vars_of, eqs_of, solutions };
    let mut best: Option<Tearing> = None;
    for (backward, causal_first) in [(true, false), (true, true), (false, false), (false, true)] {
        let t = cellier(&g, backward, causal_first);
        if nonsingular(&g, &t) && best.as_ref().is_none_or(|b| t.tears.len() < b.tears.len()) {
            best = Some(t);
        }
    }
    // Candidates for the search: the most frequent unknowns first.
    let mut preference: Vec<usize> = (0..unknowns.len()).collect();
    preference.sort_by_key(|&v| (std::cmp::Reverse(g.eqs_of[v].len()), v));
    let bound = best.as_ref().map_or(unknowns.len(), |b| b.tears.len());
    if let Some(t) = exhaustive(&g, bound, &preference) {
        best = Some(t);
    }
    // Solving the loop as a whole: every unknown guessed, every equation a residual.
    let t = best.unwrap_or_else(|| Tearing { tears: (0..unknowns.len()).collect(), order: Vec::new(), residuals: (0..eqs.len()).collect() });

    let inner = t.order.iter().map(|&(e, v)| SolvedEquation { equation: eqs[e], unknown: unknowns[v], solution: g.solutions[&(e, v)].clone() }).collect();
    let mut jacobian = Vec::new();
    for &e in eqs {
        let residual = equations[e].residual();
        for q in rows[e].iter().filter(|q| local.contains_key(q)) {
            jacobian.push((e, *q, partial_derivative(&residual, *q, symbols).ok()));
        }
    }
    TornLoop {
        tearing_vars: t.tears.iter().map(|&v| unknowns[v]).collect(),
        inner,
        residual_equations: t.residuals.iter().map(|&e| eqs[e]).collect(),
        jacobian,
    }
}

/// Whether the torn loop's residual Jacobian in its tearing variables (through the inner
/// equations, by the incidence `rows`) has a perfect structural matching; for
/// [`super::Structure::verify`].
pub fn torn_loop_nonsingular(t: &TornLoop, rows: &[Vec<Quantity>]) -> bool {
    let mut depends: BTreeMap<Quantity, BTreeSet<usize>> = BTreeMap::new();
    for (c, q) in t.tearing_vars.iter().enumerate() {
        depends.insert(*q, BTreeSet::from([c]));
    }
    let in_loop: BTreeSet<Quantity> = t.tearing_vars.iter().chain(t.inner.iter().map(|s| &s.unknown)).copied().collect();
    let through = |e: usize, skip: Option<Quantity>, depends: &BTreeMap<Quantity, BTreeSet<usize>>| -> Vec<usize> {
        let set: BTreeSet<usize> =
            rows.get(e).into_iter().flatten().filter(|q| in_loop.contains(q) && Some(**q) != skip).flat_map(|q| depends.get(q).into_iter().flatten().copied()).collect();
        set.into_iter().collect()
    };
    for s in &t.inner {
        let d = through(s.equation, Some(s.unknown), &depends);
        depends.insert(s.unknown, d.into_iter().collect());
    }
    let residual_rows: Vec<Vec<usize>> = t.residual_equations.iter().map(|&e| through(e, None, &depends)).collect();
    t.tearing_vars.len() == t.residual_equations.len() && maximum_matching(&Bipartite::new(t.tearing_vars.len(), residual_rows)).is_perfect()
}

/// The first block that keeps the structure from an ODE form `x' = f(t, x)` evaluated block by
/// block, with the reason: a torn loop or implicit equation whose iteration variable is a
/// discrete unknown (Newton's method needs continuous ones). `None` when every block is an
/// explicit assignment, a torn loop or a scalar implicit equation in continuous unknowns.
pub fn ode_form_obstacle(s: &super::Structure, model: &crate::flat::FlatModel) -> Option<(usize, String)> {
    for (b, block) in s.blocks.iter().enumerate() {
        let iterated: &[Quantity] = match &block.kind {
            super::blt::BlockKind::Explicit(_) => continue,
            super::blt::BlockKind::Implicit { unknown, .. } => std::slice::from_ref(unknown),
            super::blt::BlockKind::Torn(t) => &t.tearing_vars,
        };
        let discrete = |q: &&Quantity| s.roles.get(q.var.index()) == Some(&super::system::VarRole::Discrete);
        if let Some(q) = iterated.iter().find(discrete) {
            return Some((b, format!("the discrete unknown `{}` would be an iteration variable of Newton's method", s.name(model, *q))));
        }
    }
    None
}
