//! The text report of a structure (`hybc flatten --structure`).

use super::blt::BlockKind;
use super::pantelides::NumericCheck;
use super::simplify::AliasValue;
use super::system::EquationSource;
use super::Structure;
use crate::flat::FlatModel;
use std::fmt::Write as _;

/// Matching, blocks, torn loops, differentiated equations, dummy derivatives, states and index.
pub fn describe(s: &Structure, model: &FlatModel) -> String {
    let pm = s.symbols.printing_model(model);
    let ex = |e: &crate::flat::Expr| pm.expr_to_string(e, &[]);
    let q = |q: super::diff::Quantity| s.name(model, q);
    let list = |qs: &[super::diff::Quantity]| if qs.is_empty() { "(none)".to_string() } else { qs.iter().map(|x| q(*x)).collect::<Vec<_>>().join(", ") };
    let eq_label = |i: usize| format!("#{i}");
    let mut out = String::new();
    let _ = writeln!(out, "structure of `{}`", model.name);
    let _ = writeln!(out, "index: {}", s.index);
    let _ = writeln!(out, "{} equations, {} unknowns, {} states", s.equations.len(), s.unknowns.len(), s.states.len());
    let _ = writeln!(out, "states: {}", list(&s.states));
    let _ = writeln!(out, "dummy derivatives: {}", list(&s.dummy_derivatives));
    for (k, level) in s.dummy_levels.iter().enumerate() {
        let eqs: Vec<String> = level.equations.iter().map(|e| eq_label(*e)).collect();
        let _ = writeln!(out, "dummy selection, level {}: equations {}; candidates {}", k + 1, eqs.join(", "), list(&level.candidates));
        let pivots = |xs: &[(super::diff::Quantity, f64)]| xs.iter().map(|(x, p)| format!("{} {:.3e}", q(*x), p)).collect::<Vec<_>>().join(", ");
        let how = match &level.numeric {
            NumericCheck::Evaluated { pivots: taken, rejected } if rejected.is_empty() => format!("at the start values, relative pivots {}", pivots(taken)),
            NumericCheck::Evaluated { pivots: taken, rejected } => {
                format!("at the start values, relative pivots {}; skipped as numerically dependent: {}", pivots(taken), pivots(rejected))
            }
            NumericCheck::NotEvaluated(why) => format!("structural choice; not checked at the start values: {why}"),
            NumericCheck::Singular => "structural choice; the Jacobian is numerically singular at the start values".to_string(),
        };
        let _ = writeln!(out, "  chosen {} ({how})", list(&level.chosen));
        if level.structural.iter().collect::<std::collections::BTreeSet<_>>() != level.chosen.iter().collect() {
            let _ = writeln!(out, "  the structural choice alone would be {}", list(&level.structural));
        }
    }
    if !s.symbols.derivative_functions.is_empty() {
        let _ = writeln!(out, "derivative functions (generated for index reduction):");
        for d in &s.symbols.derivative_functions {
            let f = &d.function;
            let inputs: Vec<&str> = f.locals.iter().take(f.n_inputs).map(|l| l.name.as_str()).collect();
            let output = f.locals.get(f.n_inputs).map_or("?", |l| l.name.as_str());
            let of = s.symbols.function(model, d.of).map_or("?", |x| x.name.as_str());
            let _ = writeln!(out, "  {}({}) -> {output}: the derivative of `{of}` along the last {} inputs, {} statements", f.name, inputs.join(", "), f.n_inputs / 2, f.body.len());
        }
    }
    if !s.known_derivatives.is_empty() {
        let _ = writeln!(out, "derivatives of known variables needed: {}", list(&s.known_derivatives));
    }

    if !s.aliases.eliminated.is_empty() {
        let _ = writeln!(out, "aliases:");
        for (v, a) in &s.aliases.eliminated {
            let value = match a {
                AliasValue::Alias { sign, of } => format!("{}{}", if *sign < 0.0 { "-" } else { "" }, model.var(*of).name),
                AliasValue::Known(k) => ex(k),
            };
            let _ = writeln!(out, "  {} = {}", model.var(*v).name, value);
        }
    }
    for (v, st) in &s.aliases.start {
        let _ = writeln!(out, "  start of {} = {}{} (from {})", model.var(*v).name, ex(&st.value), if st.fixed { ", fixed" } else { "" }, model.var(st.from).name);
    }
    if !s.aliases.trivial_equations.is_empty() {
        let ids: Vec<String> = s.aliases.trivial_equations.iter().map(|e| e.to_string()).collect();
        let _ = writeln!(out, "removed trivial equations: {}", ids.join(", "));
    }

    let _ = writeln!(out, "equations:");
    for (i, e) in s.equations.iter().enumerate() {
        let from = match e.source {
            EquationSource::Flat(id) => format!("{id}"),
            EquationSource::Derivative(p) => format!("der of {}", eq_label(p)),
        };
        let _ = writeln!(out, "  {} [{}] {} = {}   solves {}", eq_label(i), from, ex(&e.lhs), ex(&e.rhs), q(s.matching[i]));
    }
    let differentiated: Vec<String> =
        s.derivative_equation.iter().enumerate().filter_map(|(i, d)| d.map(|d| format!("{} -> {}", eq_label(i), eq_label(d)))).collect();
    if !differentiated.is_empty() {
        let _ = writeln!(out, "differentiated: {}", differentiated.join(", "));
    }

    let _ = writeln!(out, "blocks:");
    for (b, block) in s.blocks.iter().enumerate() {
        match &block.kind {
            BlockKind::Explicit(x) => {
                let _ = writeln!(out, "  {}. {} := {}   ({})", b + 1, q(x.unknown), ex(&x.solution), eq_label(x.equation));
            }
            BlockKind::Implicit { equation, unknown, residual, .. } => {
                let _ = writeln!(out, "  {}. solve 0 = {} for {}   ({})", b + 1, ex(residual), q(*unknown), eq_label(*equation));
            }
            BlockKind::Torn(t) => {
                let eqs: Vec<String> = block.equations.iter().map(|e| eq_label(*e)).collect();
                let _ = writeln!(out, "  {}. loop of {} equations ({}), tearing {}", b + 1, block.equations.len(), eqs.join(", "), list(&t.tearing_vars));
                for x in &t.inner {
                    let _ = writeln!(out, "       {} := {}   ({})", q(x.unknown), ex(&x.solution), eq_label(x.equation));
                }
                for r in &t.residual_equations {
                    let _ = writeln!(out, "       residual 0 = {}   ({})", ex(&s.equations[*r].residual()), eq_label(*r));
                }
            }
        }
    }
    let loops: Vec<usize> = s.blocks.iter().filter_map(|b| matches!(b.kind, BlockKind::Torn(_)).then_some(b.equations.len())).collect();
    let tearing_vars: usize = s.blocks.iter().map(|b| if let BlockKind::Torn(t) = &b.kind { t.tearing_vars.len() } else { 0 }).sum();
    let implicit = s.blocks.iter().filter(|b| matches!(b.kind, BlockKind::Implicit { .. })).count();
    let sizes: Vec<String> = loops.iter().map(|n| n.to_string()).collect();
    let _ = writeln!(
        out,
        "tearing: {} loops ({} equations), {tearing_vars} tearing variables; {implicit} scalar implicit equations",
        loops.len(),
        if sizes.is_empty() { "none".to_string() } else { sizes.join(" + ") }
    );
    match super::tearing::ode_form_obstacle(s, model) {
        None => {
            let _ = writeln!(out, "ODE form x' = f(t, x): available ({} Newton blocks, {} iteration variables)", loops.len() + implicit, tearing_vars + implicit);
        }
        Some((b, why)) => {
            let _ = writeln!(out, "ODE form x' = f(t, x): not available: block {}: {why}", b + 1);
        }
    }
    out
}
