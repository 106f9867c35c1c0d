//! The readable text form of a flat model (`hybc flatten` prints it).

use crate::flat::{
    Causality, Equation, FlatModel, Local, Origin, ScalarType, StateSelect, Statement, Target, VarKind, Variable, WhenAction,
};
use crate::source::{SourceMap, Span};
use crate::tables::TableData;
use std::fmt::Write as _;

impl FlatModel {
    /// The model as text, each equation with the instance it comes from; with the sources at
    /// hand, [`FlatModel::dump_with_sources`] adds `file:line:col`.
    pub fn dump(&self) -> String {
        Dumper { model: self, sources: None }.dump()
    }

    /// The model as text, with `file:line:col` for each equation.
    pub fn dump_with_sources(&self, sources: &SourceMap) -> String {
        Dumper { model: self, sources: Some(sources) }.dump()
    }
}

struct Dumper<'a> {
    model: &'a FlatModel,
    sources: Option<&'a SourceMap>,
}

fn scalar_type(t: ScalarType) -> &'static str {
    match t {
        ScalarType::Real => "Real",
        ScalarType::Integer => "Integer",
        ScalarType::Boolean => "Boolean",
    }
}

fn instance_label(instance: &str) -> String {
    if instance.is_empty() {
        "top".to_string()
    } else {
        format!("`{instance}`")
    }
}

impl Dumper<'_> {
    /// `  [file:line:col]` when the sources are known.
    fn bracketed_place(&self, span: Span) -> String {
        self.sources.map(|s| format!("  [{}]", s.location(span))).unwrap_or_default()
    }

    /// `, file:line:col` when the sources are known.
    fn place(&self, span: Span) -> String {
        self.sources.map(|s| format!(", {}", s.location(span))).unwrap_or_default()
    }

    fn expr(&self, e: &crate::flat::Expr, locals: &[Local]) -> String {
        self.model.expr_to_string(e, locals)
    }

    fn dump(&self) -> String {
        let m = self.model;
        let mut s = String::new();
        let _ = writeln!(s, "model {}", m.name);
        let (params, vars): (Vec<&Variable>, Vec<&Variable>) =
            m.variables.iter().partition(|v| matches!(v.kind, VarKind::Parameter | VarKind::Constant));
        if !params.is_empty() {
            let _ = writeln!(s, "\nparameters ({}):", params.len());
            for v in params {
                self.variable(&mut s, v);
            }
        }
        if !vars.is_empty() {
            let _ = writeln!(s, "\nvariables ({}):", vars.len());
            for v in vars {
                self.variable(&mut s, v);
            }
        }
        self.equations(&mut s, "equations", &m.equations);
        self.equations(&mut s, "initial equations", &m.initial_equations);
        if !m.whens.is_empty() {
            let _ = writeln!(s, "\nwhen clauses ({}):", m.whens.len());
            for w in &m.whens {
                for (i, b) in w.branches.iter().enumerate() {
                    let keyword = if i == 0 { "when" } else { "elsewhen" };
                    let _ = writeln!(s, "  {keyword} {} then", self.expr(&b.condition, &[]));
                    for a in &b.actions {
                        let _ = match a {
                            WhenAction::Assign { var, value, .. } => writeln!(s, "    {} = {}", m.var(*var).name, self.expr(value, &[])),
                            WhenAction::Reinit { var, value, .. } => {
                                writeln!(s, "    reinit({}, {})", m.var(*var).name, self.expr(value, &[]))
                            }
                            WhenAction::Assert { condition, message, .. } => {
                                writeln!(s, "    assert({}, {message:?})", self.expr(condition, &[]))
                            }
                        };
                    }
                }
                let _ = writeln!(s, "  end when{}", self.bracketed_place(w.span));
            }
        }
        for (title, algs) in [("algorithms", &m.algorithms), ("initial algorithms", &m.initial_algorithms)] {
            if algs.is_empty() {
                continue;
            }
            let _ = writeln!(s, "\n{title} ({}):", algs.len());
            for a in algs {
                let _ =
                    writeln!(s, "  algorithm in {}{}{}", instance_label(&a.instance), locals_text(&a.locals), self.bracketed_place(a.span));
                self.statements(&mut s, &a.body, &a.locals, 2);
            }
        }
        if !m.functions.is_empty() {
            let _ = writeln!(s, "\nfunctions ({}):", m.functions.len());
            for f in &m.functions {
                let sig = |r: std::ops::Range<usize>| {
                    f.locals
                        .get(r)
                        .unwrap_or(&[])
                        .iter()
                        .map(|l| format!("{}: {}", l.name, scalar_type(l.ty)))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let rest = f.n_inputs + f.n_outputs;
                let _ = writeln!(
                    s,
                    "  function {}({}) -> ({}){}",
                    f.name,
                    sig(0..f.n_inputs),
                    sig(f.n_inputs..rest),
                    locals_text(f.locals.get(rest..).unwrap_or(&[]))
                );
                self.statements(&mut s, &f.body, &f.locals, 2);
            }
        }
        if !m.tables.is_empty() {
            let _ = writeln!(s, "\ntables ({}):", m.tables.len());
            for t in &m.tables {
                let shape = match &t.data {
                    TableData::OneD(d) => format!("1-D, {} points", d.x.len()),
                    TableData::TwoD(d) => format!("2-D, {}x{} points", d.u1.len(), d.u2.len()),
                    TableData::Partial { wrt, .. } => format!("partial derivative along {wrt:?}"),
                };
                let units: Vec<String> = t.input_units.iter().map(|u| u.clone().unwrap_or_else(|| "?".to_string())).collect();
                let _ =
                    writeln!(s, "  table {}: {shape}, inputs ({}), unit {}", t.name, units.join(", "), t.unit.as_deref().unwrap_or("?"));
            }
        }
        s
    }

    fn variable(&self, s: &mut String, v: &Variable) {
        let kind = match v.kind {
            VarKind::Constant => "constant",
            VarKind::Parameter => "parameter",
            VarKind::Discrete => "discrete",
            VarKind::Continuous => "continuous",
        };
        let causality = match v.causality {
            Causality::Internal => "",
            Causality::Input => "input ",
            Causality::Output => "output ",
        };
        let flow = if v.is_flow { "flow " } else { "" };
        let _ = write!(s, "  {kind} {causality}{flow}{}: {}", v.name, scalar_type(v.ty));
        if let Some(b) = &v.binding {
            let _ = write!(s, " = {}", self.expr(b, &[]));
        }
        let mut attrs: Vec<String> = Vec::new();
        if let Some(u) = &v.unit {
            attrs.push(format!("unit {u:?}"));
        }
        if let Some(u) = &v.display_unit {
            attrs.push(format!("displayUnit {u:?}"));
        }
        for (name, value) in [("start", &v.start), ("min", &v.min), ("max", &v.max), ("nominal", &v.nominal)] {
            if let Some(e) = value {
                attrs.push(format!("{name} {}", self.expr(e, &[])));
            }
        }
        if let Some(f) = v.fixed {
            attrs.push(format!("fixed {f}"));
        }
        if v.state_select != StateSelect::Default {
            attrs.push(format!("stateSelect {}", format!("{:?}", v.state_select).to_lowercase()));
        }
        if !attrs.is_empty() {
            let _ = write!(s, "  ({})", attrs.join(", "));
        }
        if let Some(d) = &v.doc {
            let _ = write!(s, "  // {}", d.lines().next().unwrap_or("").trim());
        }
        s.push('\n');
    }

    fn equations(&self, s: &mut String, title: &str, eqs: &[Equation]) {
        if eqs.is_empty() {
            return;
        }
        let _ = writeln!(s, "\n{title} ({}):", eqs.len());
        for e in eqs {
            let origin = match &e.origin {
                Origin::Equation { instance } => format!("equation in {}", instance_label(instance)),
                Origin::Binding { instance } => format!("binding in {}", instance_label(instance)),
                Origin::ConnectPotential => "connect: potential".to_string(),
                Origin::ConnectFlow => "connect: flow sum".to_string(),
                Origin::UnconnectedFlow => "unconnected flow".to_string(),
            };
            let _ = writeln!(s, "  {} = {}  [{origin}{}]", self.expr(&e.lhs, &[]), self.expr(&e.rhs, &[]), self.place(e.span));
        }
    }

    fn statements(&self, s: &mut String, body: &[Statement], locals: &[Local], depth: usize) {
        let pad = "  ".repeat(depth);
        let name = |t: &Target| match t {
            Target::Var(v) => self.model.var(*v).name.clone(),
            Target::Local(l) => locals.get(l.index()).map_or_else(|| l.to_string(), |x| x.name.clone()),
        };
        for st in body {
            match st {
                Statement::Assign { target, value, .. } => {
                    let _ = writeln!(s, "{pad}{} := {}", name(target), self.expr(value, locals));
                }
                Statement::If { branches, otherwise, .. } => {
                    for (i, (c, b)) in branches.iter().enumerate() {
                        let keyword = if i == 0 { "if" } else { "elseif" };
                        let _ = writeln!(s, "{pad}{keyword} {} then", self.expr(c, locals));
                        self.statements(s, b, locals, depth + 1);
                    }
                    if !otherwise.is_empty() {
                        let _ = writeln!(s, "{pad}else");
                        self.statements(s, otherwise, locals, depth + 1);
                    }
                    let _ = writeln!(s, "{pad}end if");
                }
                Statement::For { var, start, step, stop, body, .. } => {
                    let _ = writeln!(
                        s,
                        "{pad}for {} in {}:{}:{} loop",
                        name(&Target::Local(*var)),
                        self.expr(start, locals),
                        self.expr(step, locals),
                        self.expr(stop, locals)
                    );
                    self.statements(s, body, locals, depth + 1);
                    let _ = writeln!(s, "{pad}end for");
                }
                Statement::While { condition, body, .. } => {
                    let _ = writeln!(s, "{pad}while {} loop", self.expr(condition, locals));
                    self.statements(s, body, locals, depth + 1);
                    let _ = writeln!(s, "{pad}end while");
                }
                Statement::When { branches, .. } => {
                    for (i, (c, b)) in branches.iter().enumerate() {
                        let keyword = if i == 0 { "when" } else { "elsewhen" };
                        let _ = writeln!(s, "{pad}{keyword} {} then", self.expr(c, locals));
                        self.statements(s, b, locals, depth + 1);
                    }
                    let _ = writeln!(s, "{pad}end when");
                }
                Statement::Reinit { var, value, .. } => {
                    let _ = writeln!(s, "{pad}reinit({}, {})", self.model.var(*var).name, self.expr(value, locals));
                }
                Statement::Assert { condition, message, .. } => {
                    let _ = writeln!(s, "{pad}assert({}, {message:?})", self.expr(condition, locals));
                }
                Statement::Break { .. } => {
                    let _ = writeln!(s, "{pad}break");
                }
                Statement::Return { .. } => {
                    let _ = writeln!(s, "{pad}return");
                }
            }
        }
    }
}

fn locals_text(locals: &[Local]) -> String {
    if locals.is_empty() {
        return String::new();
    }
    let list: Vec<String> = locals.iter().map(|l| format!("{}: {}", l.name, scalar_type(l.ty))).collect();
    format!(" (locals {})", list.join(", "))
}
