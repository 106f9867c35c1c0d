//! Whole structural analysis on small powertrain and textbook models.

mod common;
use common::*;
use hyb_lang::diagnostic::ErrorCode;
use hyb_lang::flat::{Builtin, FlatModel, StateSelect};
use hyb_lang::structure::blt::BlockKind;
use hyb_lang::structure::diff::Quantity;
use hyb_lang::structure::{analyze, describe, diagnostic_summary, Structure};

fn analyzed(model: &FlatModel) -> Structure {
    let s = match analyze_checked(model) {
        Ok(s) => s,
        Err(errors) => panic!("{}", errors.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n")),
    };
    if let Err(e) = s.verify() {
        panic!("{e}\n{}", describe(&s, model));
    }
    solve_blocks(&s, model, &[], 0.7).unwrap_or_else(|e| panic!("{e}\n{}", describe(&s, model)));
    s
}

fn state_names(s: &Structure, m: &FlatModel) -> Vec<String> {
    s.states.iter().map(|q| s.name(m, *q)).collect()
}


#[test]
fn cartesian_pendulum_is_reduced_from_index_three_to_two_states() {
    let m = pendulum(false);
    let s = analyzed(&m);
    assert_eq!(s.index, 3);
    assert_eq!(s.states.len(), 2, "{}", describe(&s, &m));
    assert_eq!(state_names(&s, &m), ["x", "vx"]);
    // The constraint is differentiated twice, der(x) = vx and der(y) = vy once.
    assert_eq!(s.equations.len(), 9);
    assert_eq!(s.equations.iter().map(|e| e.order).max(), Some(2));
    let dummies: Vec<String> = s.dummy_derivatives.iter().map(|q| s.name(&m, *q)).collect();
    assert_eq!(dummies, ["der(der(x))", "der(y)", "der(der(y))", "der(vy)"]);
}

#[test]
fn pendulum_honours_state_select() {
    let m = pendulum(true);
    let s = analyzed(&m);
    assert_eq!(state_names(&s, &m), ["y", "vy"]);
    assert!(s.warnings.is_empty());
}

#[test]
fn state_select_always_that_cannot_hold_is_reported() {
    let mut m = pendulum(false);
    m.variables[0].state_select = StateSelect::Always;
    m.variables[1].state_select = StateSelect::Always;
    let s = analyzed(&m);
    assert!(s.warnings.iter().any(|w| w.code == ErrorCode::IndexReduction && w.message.contains("`y`")), "{:?}", s.warnings);
}


#[test]
fn ideal_gear_leaves_one_state() {
    let m = gear();
    let s = analyzed(&m);
    assert_eq!(s.index, 2);
    assert_eq!(state_names(&s, &m), ["inertia1.w"]);
    assert_eq!(s.dummy_derivatives.iter().map(|q| s.name(&m, *q)).collect::<Vec<_>>(), ["der(inertia2.w)"]);
    // der(w1), der(w2) and the two torques form one linear loop.
    assert!(s.blocks.iter().any(|b| matches!(&b.kind, BlockKind::Torn(t) if b.equations.len() == 4 && t.tearing_vars.len() == 1)), "{}", describe(&s, &m));
}

#[test]
fn locked_clutch_is_an_alias_and_needs_no_differentiation() {
    let mut b = ModelBuilder::new("Locked");
    let w1 = b.var("engine.w");
    let w2 = b.var("gearbox.w");
    let w_rel = b.var("clutch.w_rel");
    let tau = b.var("clutch.tau");
    b.start(&w1, 100.0, true);
    b.start(&w2, 90.0, false);
    b.eq_in("engine", c(0.3) * w1.der(), c(50.0) - &tau);
    b.eq_in("gearbox", c(2.0) * w2.der(), &tau - &w2 * 0.05);
    b.eq_in("clutch", w_rel.clone(), &w1 - &w2);
    b.eq_in("clutch", w_rel.clone(), c(0.0));
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.index, 1);
    assert_eq!(state_names(&s, &m), ["engine.w"]);
    assert_eq!(s.aliases.eliminated.len(), 2);
    let start = &s.aliases.start[&w1.id()];
    assert!(start.fixed && start.value == hyb_lang::flat::Expr::Const(100.0));
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

#[test]
fn cvt_with_time_varying_ratio_differentiates_the_ratio() {
    let mut b = ModelBuilder::new("Cvt");
    let wa = b.var("primary.w");
    let wb = b.var("secondary.w");
    let ta = b.var("cvt.tau_a");
    let tb = b.var("cvt.tau_b");
    let ratio = b.var("cvt.ratio");
    b.eq_in("primary", c(0.25) * wa.der(), c(40.0) - &ta);
    b.eq_in("secondary", c(3.0) * wb.der(), &tb - &wb * 0.2);
    b.eq_in("cvt", wb.clone(), &ratio * &wa);
    b.eq_in("cvt", ta.clone(), &ratio * &tb);
    b.eq_in("cvt", ratio.clone(), c(0.5) + (time() * 0.3).call(Builtin::Sin) * 0.3);
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.index, 2);
    assert_eq!(s.states.len(), 1);
    let pm = s.symbols.printing_model(&m);
    let texts: Vec<String> = s.equations.iter().filter(|e| e.order == 1).map(|e| format!("{} = {}", pm.expr_to_string(&e.lhs, &[]), pm.expr_to_string(&e.rhs, &[]))).collect();
    assert!(texts.contains(&"der(secondary.w) = der(cvt.ratio) * primary.w + cvt.ratio * der(primary.w)".to_string()), "{texts:?}");
    assert!(texts.iter().any(|t| t.starts_with("der(cvt.ratio) = ")), "{texts:?}");
}

#[test]
fn rlc_circuit_is_index_one_without_reduction() {
    let mut b = ModelBuilder::new("Rlc");
    let vs = b.var("source.v");
    let i = b.var("i");
    let vl = b.var("inductor.v");
    let vc = b.var("capacitor.v");
    let vr = b.var("resistor.v");
    b.eq_in("source", vs.clone(), (time() * 50.0).call(Builtin::Sin) * 10.0);
    b.eq_in("inductor", c(1e-3) * i.der(), vl.clone());
    b.eq_in("capacitor", c(1e-6) * vc.der(), i.clone());
    b.eq_in("resistor", vr.clone(), c(10.0) * &i);
    b.eq(vs.clone(), &vr + &vl + &vc);
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.index, 1);
    assert_eq!(state_names(&s, &m), ["i", "capacitor.v"]);
    assert!(s.dummy_derivatives.is_empty());
    assert_eq!(s.equations.len(), 5);
    assert!(s.blocks.iter().all(|b| matches!(b.kind, BlockKind::Explicit(_))), "{}", describe(&s, &m));
}

/// Five shafts, each joined to the next by a gear of ratio `r_k` (or rigidly, `w_{k+1} = w_k`).
fn shaft_chain(rigid: bool) -> FlatModel {
    let mut b = ModelBuilder::new("Chain");
    let w: Vec<Ex> = (1..=5).map(|k| b.var(&format!("shaft{k}.w"))).collect();
    let ta: Vec<Ex> = (1..=4).map(|k| b.var(&format!("gear{k}.tau_a"))).collect();
    let tb: Vec<Ex> = (1..=4).map(|k| b.var(&format!("gear{k}.tau_b"))).collect();
    for k in 0..5 {
        let input = if k == 0 { time().call(Builtin::Cos) * 20.0 } else { tb[k - 1].clone() };
        let output = if k == 4 { &w[4] * 0.3 } else { ta[k].clone() };
        b.eq_in(&format!("shaft{}", k + 1), c(0.1 * (k + 1) as f64) * w[k].der(), input - output);
    }
    for k in 0..4 {
        let r = if rigid { 1.0 } else { 1.5 + 0.5 * k as f64 };
        b.eq_in(&format!("gear{}", k + 1), w[k + 1].clone(), c(r) * &w[k]);
        b.eq_in(&format!("gear{}", k + 1), ta[k].clone(), c(r) * &tb[k]);
    }
    b.build()
}

#[test]
fn chain_of_five_geared_shafts_has_one_state() {
    let m = shaft_chain(false);
    let s = analyzed(&m);
    assert_eq!(s.index, 2);
    assert_eq!(state_names(&s, &m), ["shaft1.w"]);
    assert_eq!(s.dummy_derivatives.len(), 4, "{}", describe(&s, &m));
    let torn: Vec<_> = s.blocks.iter().filter_map(|b| if let BlockKind::Torn(t) = &b.kind { Some(t) } else { None }).collect();
    assert_eq!(torn.len(), 1, "{}", describe(&s, &m));
    assert_eq!(torn[0].tearing_vars.len(), 1, "{}", describe(&s, &m));
}

#[test]
fn chain_of_five_rigid_shafts_collapses_by_aliases() {
    let m = shaft_chain(true);
    let s = analyzed(&m);
    assert_eq!(s.index, 1);
    assert_eq!(state_names(&s, &m), ["shaft1.w"]);
    // w2..w5 are aliases of w1, and each tau_a of its tau_b.
    assert_eq!(s.aliases.eliminated.len(), 8);
}

#[test]
fn report_lists_states_blocks_and_differentiated_equations() {
    let m = gear();
    let s = analyzed(&m);
    let text = describe(&s, &m);
    for part in ["index: 2", "states: inertia1.w", "dummy derivatives: der(inertia2.w)", "differentiated: #2 -> #4", "loop of 4 equations", "tearing"] {
        assert!(text.contains(part), "missing `{part}` in\n{text}");
    }
}

#[test]
fn results_are_deterministic() {
    let m = shaft_chain(false);
    assert_eq!(analyze(&m).unwrap(), analyze(&m).unwrap());
}

#[test]
fn duplicated_equation_is_over_determined_and_names_the_component() {
    let mut b = ModelBuilder::new("Dup");
    let w = b.var("inertia.w");
    let tau = b.var("damper.tau");
    b.eq_in("inertia", c(2.0) * w.der(), -tau.clone());
    b.eq_in("damper", tau.clone(), c(0.1) * &w);
    b.eq_in("damper", c(10.0) * &tau, &w * 1.0);
    let m = b.build();
    let errors = analyze(&m).unwrap_err();
    assert_eq!(errors.len(), 1, "{errors:?}");
    let e = &errors[0];
    assert_eq!(e.code, ErrorCode::OverDetermined);
    assert_eq!(e.message, "3 equations for 2 unknowns: the model is over-determined");
    assert!(e.help.as_deref().unwrap_or("").contains("component `damper` may duplicate an equation"), "{}", diagnostic_summary(e));
    assert_eq!(e.labels.len(), 3);
    assert!(e.notes[0].contains("`damper.tau`"));
}

#[test]
fn missing_equation_is_under_determined_and_names_the_variable() {
    let mut b = ModelBuilder::new("Missing");
    let w = b.var("inertia.w");
    let tau = b.var("brake.tau");
    let f = b.var("brake.f_n");
    b.eq_in("inertia", c(2.0) * w.der(), -tau.clone());
    b.eq_in("brake", tau.clone(), c(0.3) * &f * &w);
    let m = b.build();
    let errors = analyze(&m).unwrap_err();
    assert_eq!(errors.len(), 1, "{errors:?}");
    let e = &errors[0];
    assert_eq!(e.code, ErrorCode::UnderDetermined);
    assert!(e.labels[0].primary && e.labels[0].message.contains("brake"), "{}", diagnostic_summary(e));
    assert!(e.help.as_deref().unwrap_or("").contains("component `brake` may lack an equation"), "{}", diagnostic_summary(e));
}

#[test]
fn singular_subsystem_with_equal_counts_is_reported_once() {
    let mut b = ModelBuilder::new("Singular");
    let x = b.var("a.x");
    let y = b.var("a.y");
    let z = b.var("b.z");
    let u = b.var("b.u");
    b.eq_in("a", &x + &y, c(1.0));
    b.eq_in("a", &x * 2.0 + &y * 3.0, c(2.0));
    b.eq_in("a", x.clone() - &y * 2.0, time());
    b.eq_in("b", z.der(), &z * &u);
    let m = b.build();
    let errors = analyze(&m).unwrap_err();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!(errors[0].code, ErrorCode::StructurallySingular);
}

#[test]
fn inconsistent_and_trivial_equations() {
    let mut b = ModelBuilder::new("Trivial");
    let x = b.var("x");
    let k = b.constant("k", 2.0);
    b.eq(x.der(), -x.clone());
    b.eq(x.clone() * 1.0, x.clone());
    let m = b.clone_model();
    let s = analyze(&m).unwrap();
    assert_eq!(s.aliases.trivial_equations.len(), 1);
    assert!(s.warnings.iter().any(|w| w.code == ErrorCode::RedundantEquation));
    b.eq(k * 1.0, c(3.0));
    let errors = analyze(&b.build()).unwrap_err();
    assert_eq!(errors[0].code, ErrorCode::InconsistentEquation);
}

#[test]
fn conflicting_fixed_start_values_are_reported() {
    let mut b = ModelBuilder::new("Starts");
    let a = b.var("a");
    let bb = b.var("b");
    b.start(&a, 1.0, true);
    b.start(&bb, 2.0, true);
    b.eq(a.der(), -a.clone());
    b.eq(bb.clone(), -a.clone());
    let m = b.build();
    let s = analyzed(&m);
    // b = -a with b(0) = 2 means a(0) = -2, which conflicts with a(0) = 1.
    let w: Vec<_> = s.warnings.iter().filter(|w| w.code == ErrorCode::ConflictingStart).collect();
    assert_eq!(w.len(), 1, "{:?}", s.warnings);
    assert_eq!(s.aliases.eliminated.len(), 1);
}

#[test]
fn inputs_are_never_eliminated() {
    let mut b = ModelBuilder::new("Io");
    let u = b.input("u");
    let y = b.var("y");
    let x = b.var("x");
    b.eq(y.clone(), u.clone());
    b.eq(x.der(), &y - &x);
    let m = b.build();
    let s = analyzed_with_input(&m, u.id());
    assert!(matches!(s.aliases.eliminated.get(&y.id()), Some(hyb_lang::structure::simplify::AliasValue::Alias { of, .. }) if *of == u.id()));
}

fn analyzed_with_input(m: &FlatModel, u: hyb_lang::flat::VarId) -> Structure {
    let s = analyze(m).unwrap();
    s.verify().unwrap();
    solve_blocks(&s, m, &[(Quantity::new(u, 0), 1.5)], 0.0).unwrap();
    s
}

#[test]
fn discrete_unknowns_are_solved_but_not_differentiated() {
    let mut b = ModelBuilder::new("Clutch");
    let w = b.var("w");
    let tau = b.var("clutch.tau");
    let engaged = b.discrete("clutch.engaged");
    b.variable(&engaged).ty = hyb_lang::flat::ScalarType::Boolean;
    b.eq(c(0.5) * w.der(), c(20.0) - &tau);
    b.eq_in("clutch", tau.clone(), if_(engaged.clone(), &w * 2.0, c(0.0)));
    b.eq_in("clutch", engaged.clone(), Ex(hyb_lang::flat::Expr::binary(hyb_lang::flat::BinaryOp::Gt, w.0.clone(), c(10.0).0)));
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(state_names(&s, &m), ["w"]);
    assert!(s.unknowns.contains(&Quantity::new(engaged.id(), 0)));
    assert!(s.blocks.iter().any(|b| matches!(&b.kind, BlockKind::Explicit(x) if x.unknown.var == engaged.id())), "{}", describe(&s, &m));
}

#[test]
fn tabulated_ratio_is_differentiated_through_the_table() {
    let mut b = ModelBuilder::new("TableCvt");
    let wa = b.var("a.w");
    let wb = b.var("b.w");
    let ta = b.var("cvt.tau_a");
    let tb = b.var("cvt.tau_b");
    let tab = b.table1d("cvt.schedule", vec![0.0, 1.0, 2.0], vec![0.5, 0.8, 1.6]);
    b.eq_in("a", c(0.25) * wa.der(), c(40.0) - &ta);
    b.eq_in("b", c(3.0) * wb.der(), &tb - &wb * 0.2);
    b.eq_in("cvt", wb.clone(), table(tab, vec![time()]) * &wa);
    b.eq_in("cvt", ta.clone(), table(tab, vec![time()]) * &tb);
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.index, 2);
    assert_eq!(s.states.len(), 1);
    assert_eq!(s.symbols.table_partials.len(), 1);
    assert!(describe(&s, &m).contains("d(cvt.schedule)/du1(time) * a.w"), "{}", describe(&s, &m));
}

#[test]
fn alias_of_a_differentiated_variable_keeps_the_preferred_state() {
    let mut b = ModelBuilder::new("AliasDer");
    let a = b.var("a");
    let bb = b.var("sensor.b");
    b.state_select(&bb, StateSelect::Prefer);
    b.eq(a.der(), -a.clone() + 1.0);
    b.eq(bb.clone(), -a.clone());
    let m = b.build();
    let s = analyzed(&m);
    assert!(matches!(s.aliases.eliminated.get(&a.id()), Some(hyb_lang::structure::simplify::AliasValue::Alias { sign, of }) if *sign == -1.0 && *of == bb.id()));
    assert_eq!(state_names(&s, &m), ["sensor.b"]);
    let text = describe(&s, &m);
    assert!(text.contains("a = -sensor.b"), "{text}");
    assert!(text.contains("-der(sensor.b) = sensor.b + 1"), "{text}");
}

#[test]
fn input_derivatives_needed_by_index_reduction_are_listed() {
    let mut b = ModelBuilder::new("Follow");
    let u = b.input("u");
    let x = b.var("x");
    let y = b.var("y");
    b.eq(x.der(), y.clone());
    b.eq(x.clone(), &u * 2.0);
    let m = b.build();
    let s = analyze(&m).unwrap();
    s.verify().unwrap();
    assert_eq!(s.index, 2);
    assert_eq!(s.known_derivatives, [Quantity::new(u.id(), 1)]);
    assert!(s.states.is_empty());
}

#[test]
fn malformed_models_are_refused_without_panicking() {
    let mut b = ModelBuilder::new("Bad");
    let x = b.var("x");
    b.eq(x.der(), Ex(hyb_lang::flat::Expr::Var(hyb_lang::flat::VarId(42))));
    let errors = analyze(&b.build()).unwrap_err();
    assert!(errors[0].message.contains("v42"));
    assert!(analyze(&FlatModel::default()).unwrap().blocks.is_empty());
}

#[test]
fn long_geared_chain_is_fast_and_torn_into_one_loop() {
    let n = 60;
    let mut b = ModelBuilder::new("LongChain");
    let w: Vec<Ex> = (0..n).map(|k| b.var(&format!("s{k}.w"))).collect();
    let ta: Vec<Ex> = (0..n - 1).map(|k| b.var(&format!("g{k}.tau_a"))).collect();
    let tb: Vec<Ex> = (0..n - 1).map(|k| b.var(&format!("g{k}.tau_b"))).collect();
    for k in 0..n {
        let input = if k == 0 { c(5.0) } else { tb[k - 1].clone() };
        let output = if k == n - 1 { &w[k] * 0.2 } else { ta[k].clone() };
        b.eq(c(0.1) * w[k].der(), input - output);
    }
    for k in 0..n - 1 {
        b.eq(w[k + 1].clone(), c(1.01) * &w[k]);
        b.eq(ta[k].clone(), c(1.01) * &tb[k]);
    }
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.states.len(), 1);
    let torn: Vec<_> = s.blocks.iter().filter_map(|b| if let BlockKind::Torn(t) = &b.kind { Some(t) } else { None }).collect();
    assert_eq!(torn.len(), 1);
    assert_eq!(torn[0].tearing_vars.len(), 1);
}


#[test]
fn state_select_always_on_an_algebraic_variable_is_reported() {
    let mut b = ModelBuilder::new("Always");
    let x = b.var("x");
    let y = b.var("y");
    b.state_select(&y, StateSelect::Always);
    b.eq(x.der(), -x.clone());
    b.eq(y.clone(), &x * 2.0);
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(s.warnings.len(), 1);
    assert!(s.warnings[0].message.contains("`y` has `stateSelect = always`, but it does not appear differentiated"));
}

#[test]
fn state_select_never_on_a_necessary_state_is_reported() {
    let mut b = ModelBuilder::new("Never");
    let x = b.var("x");
    b.state_select(&x, StateSelect::Never);
    b.eq(x.der(), -x.clone());
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(state_names(&s, &m), ["x"]);
    assert!(s.warnings[0].message.contains("`stateSelect = never`, but it must be a state"));
}

#[test]
fn discrete_unknowns_are_matched_to_their_defining_equation() {
    // Declared and written so that a plain matching would solve the torque equation for
    // `engaged` (through its condition) and leave `engaged = w > 10` to the continuous part.
    let mut b = ModelBuilder::new("ClutchOrder");
    let engaged = b.discrete("clutch.engaged");
    b.variable(&engaged).ty = hyb_lang::flat::ScalarType::Boolean;
    let w = b.var("w");
    let tau = b.var("clutch.tau");
    b.eq_in("clutch", tau.clone(), if_(engaged.clone(), &w * 2.0, c(0.0)));
    b.eq_in("clutch", engaged.clone(), Ex(hyb_lang::flat::Expr::binary(hyb_lang::flat::BinaryOp::Gt, w.0.clone(), c(10.0).0)));
    b.eq(c(0.5) * w.der(), c(20.0) - &tau);
    let m = b.build();
    let s = analyzed(&m);
    assert_eq!(state_names(&s, &m), ["w"]);
    assert_eq!(s.index, 1);
    assert_eq!(s.matching[s.equations.iter().position(|e| e.flat.0 == 1).unwrap()], Quantity::new(engaged.id(), 0));
}

#[test]
fn constraint_through_a_user_function_cannot_be_differentiated() {
    let mut b = ModelBuilder::new("Fn");
    let x = b.var("x");
    let y = b.var("y");
    b.model.functions.push(hyb_lang::flat::Function {
        name: "Lib.shape".into(),
        n_inputs: 1,
        n_outputs: 1,
        locals: vec![],
        body: vec![],
        span: hyb_lang::source::Span::new(hyb_lang::source::FileId(0), 0, 1),
    });
    b.eq(x.der(), -x.clone());
    b.eq(y.der(), -y.clone());
    b.eq_in("link", Ex(hyb_lang::flat::Expr::Call(hyb_lang::flat::FunctionId(0), vec![x.0.clone()])), y.clone());
    let m = b.build();
    // Three equations for two unknowns x, y... plus the link: make it balanced with an
    // algebraic variable the link does not determine.
    let errors = analyze(&m).unwrap_err();
    assert_eq!(errors[0].code, ErrorCode::OverDetermined);

    let mut b = ModelBuilder::new("Fn2");
    let x = b.var("x");
    let y = b.var("y");
    let f = b.var("f");
    b.model.functions = m.functions.clone();
    b.eq(x.der(), f.clone());
    b.eq(y.der(), -f.clone());
    b.eq_in("link", Ex(hyb_lang::flat::Expr::Call(hyb_lang::flat::FunctionId(0), vec![x.0.clone()])), y.clone());
    let errors = analyze(&b.build()).unwrap_err();
    assert_eq!(errors[0].code, ErrorCode::NotDifferentiable);
    assert!(errors[0].message.contains("user function"), "{}", diagnostic_summary(&errors[0]));
    assert!(errors[0].labels[0].message.contains("higher-index"));
}

/// `y = shape(x)` with `shape(x) = t + x`, `t := x * x` (straight-line algorithm body), between
/// two integrators `x' = f`, `y' = 1 - f`: index 2. Index reduction differentiates the link
/// through the inlined body, `y' = (2 x + 1) x'`, so `f = 1 / (2 x + 2)` (closed form).
#[test]
fn index_reduction_differentiates_through_a_straight_line_user_function() {
    use hyb_lang::flat::{Expr, FunctionId, Local, ScalarType, Statement, Target};
    use hyb_lang::source::{FileId, Span};
    let span = Span::new(FileId(0), 0, 1);
    let local = |name: &str| Local { name: name.into(), ty: ScalarType::Real, unit: None, span };
    let l = |i: u32| Expr::Local(hyb_lang::flat::LocalId(i));
    let mut b = ModelBuilder::new("Inlined");
    let x = b.var("x");
    let y = b.var("y");
    let f = b.var("f");
    b.start(&x, 1.0, true);
    b.model.functions.push(hyb_lang::flat::Function {
        name: "Lib.shape".into(),
        n_inputs: 1,
        n_outputs: 1,
        locals: vec![local("x"), local("y"), local("t")],
        body: vec![
            Statement::Assign { target: Target::Local(hyb_lang::flat::LocalId(2)), value: Expr::binary(hyb_lang::flat::BinaryOp::Mul, l(0), l(0)), span },
            Statement::Assign { target: Target::Local(hyb_lang::flat::LocalId(1)), value: Expr::binary(hyb_lang::flat::BinaryOp::Add, l(2), l(0)), span },
        ],
        span,
    });
    b.eq(x.der(), f.clone());
    b.eq(y.der(), c(1.0) - f.clone());
    b.eq_in("link", y.clone(), Ex(Expr::Call(FunctionId(0), vec![x.0.clone()])));
    let m = b.build();
    let s = analyze(&m).unwrap_or_else(|e| panic!("{}", diagnostic_summary(&e[0])));
    assert_eq!(s.states.len(), 1, "one state after index reduction");
    // The compiled residual (the reference evaluator has no user functions) vanishes at the
    // closed-form point x = 1, y = 2, f = 1/4, der(y) = 3/4, and not at another f.
    let mut p = hyb_lang::problem::CompiledProblem::new(&m, &s, &[]).expect("compiled");
    let value = |name: &str, f: f64| match name {
        "x" => 1.0,
        "y" => 2.0,
        "f" => f,
        "der(y)" => 1.0 - f,
        other => panic!("unexpected unknown {other}"),
    };
    let residual = |p: &mut hyb_lang::problem::CompiledProblem, f: f64| {
        let z: Vec<f64> = p.z_names().iter().map(|n| value(n, f)).collect();
        let mut zp = vec![0.0; z.len()];
        zp[0] = f; // x' = f
        let mut res = vec![f64::NAN; z.len()];
        p.residual(0.0, &z, &zp, &mut res);
        res.iter().fold(0.0f64, |a, r| a.max(r.abs()))
    };
    assert!(residual(&mut p, 0.25) < 1e-12, "residual {}", residual(&mut p, 0.25));
    assert!(residual(&mut p, 0.3) > 1e-3);
}

#[test]
fn reports_of_reference_models() {
    insta::assert_snapshot!("pendulum", describe(&analyzed(&pendulum(false)), &pendulum(false)));
    insta::assert_snapshot!("gear", describe(&analyzed(&gear()), &gear()));
    let m = {
        let mut b = ModelBuilder::new("Locked");
        let w1 = b.var("engine.w");
        let w2 = b.var("gearbox.w");
        let tau = b.var("clutch.tau");
        b.start(&w1, 100.0, true);
        b.eq_in("engine", c(0.3) * w1.der(), c(50.0) - &tau);
        b.eq_in("gearbox", c(2.0) * w2.der(), &tau - &w2 * 0.05);
        b.eq_in("clutch", w1.clone(), -w2.clone());
        b.build()
    };
    insta::assert_snapshot!("locked_clutch", describe(&analyzed(&m), &m));
}

#[test]
fn torn_loop_jacobian_matches_finite_differences() {
    use hyb_lang::structure::eval::eval;
    let m = shaft_chain(false);
    let s = analyzed(&m);
    let env = solve_blocks(&s, &m, &[], 0.7).unwrap();
    let Some(t) = s.blocks.iter().find_map(|b| if let BlockKind::Torn(t) = &b.kind { Some(t) } else { None }) else { panic!("no loop") };
    assert!(t.jacobian.len() >= 2 * t.inner.len());
    for (e, q, d) in &t.jacobian {
        let residual = s.equations[*e].residual();
        let at = |dv: f64| {
            let mut env = env.clone();
            let v = env.values[q];
            env.set(*q, v + dv);
            eval(&residual, &env).unwrap()
        };
        let fd = (at(1e-6) - at(-1e-6)) / 2e-6;
        let exact = eval(d.as_ref().unwrap(), &env).unwrap();
        assert!((fd - exact).abs() < 1e-6 * (1.0 + fd.abs()), "d #{e} / d {}: {exact} vs {fd}", s.name(&m, *q));
    }
}
