//! Building flat models by hand, for the tape tests and the tape benchmark (included by both
//! with `#[path]`, so that there is one builder).
#![allow(dead_code)]

use hyb_lang::flat::*;
use hyb_lang::source::{FileId, Span};
use hyb_lang::tables::{Table1D, Table2D, TableData};
use hyb_lang::tape::{compile_outputs, SlotLayout, Tape};
use std::ops;

pub fn span() -> Span {
    Span::new(FileId(0), 0, 0)
}

/// A flat model under construction.
#[derive(Default)]
pub struct ModelBuilder {
    pub model: FlatModel,
}

impl ModelBuilder {
    pub fn new() -> ModelBuilder {
        ModelBuilder::default()
    }

    pub fn variable(&mut self, name: &str, kind: VarKind, binding: Option<Expr>) -> VarId {
        self.model.variables.push(Variable {
            name: name.into(),
            kind,
            causality: Causality::Internal,
            ty: ScalarType::Real,
            is_flow: false,
            unit: None,
            display_unit: None,
            binding,
            start: None,
            fixed: None,
            min: None,
            max: None,
            nominal: None,
            state_select: StateSelect::Default,
            doc: None,
            span: span(),
        });
        VarId(self.model.variables.len() as u32 - 1)
    }

    /// A continuous variable.
    pub fn var(&mut self, name: &str) -> VarId {
        self.variable(name, VarKind::Continuous, None)
    }

    /// Continuous variables named `prefix1 .. prefixN`.
    pub fn vars(&mut self, prefix: &str, n: usize) -> Vec<VarId> {
        (1..=n).map(|k| self.var(&format!("{prefix}{k}"))).collect()
    }

    pub fn table(&mut self, name: &str, data: TableData) -> TableId {
        self.model.tables.push(Table { name: name.into(), data, input_units: vec![], unit: None, span: span() });
        TableId(self.model.tables.len() as u32 - 1)
    }

    pub fn table1d(&mut self, name: &str, x: Vec<f64>, y: Vec<f64>) -> TableId {
        self.table(name, TableData::OneD(Table1D::new(x, y).expect("valid 1-D table")))
    }

    pub fn table2d(&mut self, name: &str, u1: Vec<f64>, u2: Vec<f64>, y: Vec<f64>) -> TableId {
        self.table(name, TableData::TwoD(Table2D::new(u1, u2, y).expect("valid 2-D table")))
    }

    /// A function with locals `inputs ++ outputs ++ locals` (Real), numbered in that order.
    pub fn function(&mut self, name: &str, inputs: &[&str], outputs: &[&str], locals: &[&str], body: Vec<Statement>) -> FunctionId {
        self.model.functions.push(Function {
            name: name.into(),
            n_inputs: inputs.len(),
            n_outputs: outputs.len(),
            locals: local_list(inputs.iter().chain(outputs).chain(locals)),
            body,
            span: span(),
        });
        FunctionId(self.model.functions.len() as u32 - 1)
    }

    pub fn equation(&mut self, lhs: E, rhs: E) {
        self.model.equations.push(Equation { lhs: lhs.0, rhs: rhs.0, origin: Origin::Equation { instance: String::new() }, span: span() });
    }
}

pub fn local_list<'a>(names: impl IntoIterator<Item = &'a &'a str>) -> Vec<Local> {
    names.into_iter().map(|n| Local { name: n.to_string(), ty: ScalarType::Real, unit: None, span: span() }).collect()
}

pub fn algorithm(locals: &[&str], body: Vec<Statement>) -> Algorithm {
    Algorithm { instance: String::new(), locals: local_list(locals), body, span: span() }
}

/// An expression with arithmetic operators, so that model equations read like equations.
#[derive(Clone, Debug, PartialEq)]
pub struct E(pub Expr);

pub fn c(x: f64) -> E {
    E(Expr::Const(x))
}
pub fn v(id: VarId) -> E {
    E(Expr::Var(id))
}
pub fn der(id: VarId) -> E {
    E(Expr::Der(id))
}
pub fn pre(id: VarId) -> E {
    E(Expr::Pre(id))
}
pub fn local(k: u32) -> E {
    E(Expr::Local(LocalId(k)))
}
pub fn time() -> E {
    E(Expr::Time)
}
pub fn bin(op: BinaryOp, a: E, b: E) -> E {
    E(Expr::binary(op, a.0, b.0))
}
pub fn builtin(b: Builtin, args: Vec<E>) -> E {
    E(Expr::Builtin(b, args.into_iter().map(|a| a.0).collect()))
}
pub fn f1(b: Builtin, a: E) -> E {
    builtin(b, vec![a])
}
pub fn f2(b: Builtin, a: E, x: E) -> E {
    builtin(b, vec![a, x])
}
pub fn exp(a: E) -> E {
    f1(Builtin::Exp, a)
}
pub fn sqrt(a: E) -> E {
    f1(Builtin::Sqrt, a)
}
pub fn call(f: FunctionId, args: Vec<E>) -> E {
    E(Expr::Call(f, args.into_iter().map(|a| a.0).collect()))
}
pub fn table(t: TableId, args: Vec<E>) -> E {
    E(Expr::Table(t, args.into_iter().map(|a| a.0).collect()))
}
pub fn select(elements: Vec<E>, index: E) -> E {
    E(Expr::Select { elements: elements.into_iter().map(|a| a.0).collect(), index: Box::new(index.0) })
}
pub fn if_(cond: E, then: E, otherwise: E) -> E {
    E(Expr::If(Box::new(cond.0), Box::new(then.0), Box::new(otherwise.0)))
}

impl E {
    pub fn pow(self, e: E) -> E {
        bin(BinaryOp::Pow, self, e)
    }
    pub fn powf(self, e: f64) -> E {
        self.pow(c(e))
    }
    pub fn lt(self, e: E) -> E {
        bin(BinaryOp::Lt, self, e)
    }
    pub fn gt(self, e: E) -> E {
        bin(BinaryOp::Gt, self, e)
    }
    pub fn le(self, e: E) -> E {
        bin(BinaryOp::Le, self, e)
    }
    pub fn ge(self, e: E) -> E {
        bin(BinaryOp::Ge, self, e)
    }
    pub fn and(self, e: E) -> E {
        bin(BinaryOp::And, self, e)
    }
    pub fn or(self, e: E) -> E {
        bin(BinaryOp::Or, self, e)
    }
    pub fn not(self) -> E {
        E(Expr::Not(Box::new(self.0)))
    }
}

macro_rules! operator {
    ($trait:ident, $method:ident, $op:ident) => {
        impl ops::$trait for E {
            type Output = E;
            fn $method(self, rhs: E) -> E {
                bin(BinaryOp::$op, self, rhs)
            }
        }
        impl ops::$trait<f64> for E {
            type Output = E;
            fn $method(self, rhs: f64) -> E {
                bin(BinaryOp::$op, self, c(rhs))
            }
        }
        impl ops::$trait<E> for f64 {
            type Output = E;
            fn $method(self, rhs: E) -> E {
                bin(BinaryOp::$op, c(self), rhs)
            }
        }
    };
}
operator!(Add, add, Add);
operator!(Sub, sub, Sub);
operator!(Mul, mul, Mul);
operator!(Div, div, Div);

impl ops::Neg for E {
    type Output = E;
    fn neg(self) -> E {
        E(Expr::Neg(Box::new(self.0)))
    }
}

// Statements.
pub fn set_local(k: u32, value: E) -> Statement {
    Statement::Assign { target: Target::Local(LocalId(k)), value: value.0, span: span() }
}
pub fn set_var(var: VarId, value: E) -> Statement {
    Statement::Assign { target: Target::Var(var), value: value.0, span: span() }
}
pub fn if_stmt(branches: Vec<(E, Vec<Statement>)>, otherwise: Vec<Statement>) -> Statement {
    Statement::If { branches: branches.into_iter().map(|(c, b)| (c.0, b)).collect(), otherwise, span: span() }
}
pub fn when_stmt(branches: Vec<(E, Vec<Statement>)>) -> Statement {
    Statement::When { branches: branches.into_iter().map(|(c, b)| (c.0, b)).collect(), span: span() }
}
pub fn for_stmt(var: u32, start: E, step: E, stop: E, body: Vec<Statement>) -> Statement {
    Statement::For { var: LocalId(var), start: start.0, step: step.0, stop: stop.0, body, span: span() }
}
pub fn while_stmt(condition: E, body: Vec<Statement>) -> Statement {
    Statement::While { condition: condition.0, body, span: span() }
}
pub fn assert_stmt(condition: E, message: &str) -> Statement {
    Statement::Assert { condition: condition.0, message: message.into(), span: span() }
}
pub fn reinit_stmt(var: VarId, value: E) -> Statement {
    Statement::Reinit { var, value: value.0, span: span() }
}
pub fn break_stmt() -> Statement {
    Statement::Break { span: span() }
}
pub fn return_stmt() -> Statement {
    Statement::Return { span: span() }
}

/// A model with variables `x` (slot 0) and `y` (slot 1).
pub fn xy() -> (ModelBuilder, VarId, VarId, SlotLayout) {
    let mut m = ModelBuilder::new();
    let x = m.var("x");
    let y = m.var("y");
    let slots = SlotLayout::new().with_vars(0, [x, y]);
    (m, x, y, slots)
}

/// The tape of `exprs` (a test failure if it does not compile).
pub fn compile(exprs: &[E], slots: &SlotLayout, model: &FlatModel) -> Tape {
    let exprs: Vec<Expr> = exprs.iter().map(|e| e.0.clone()).collect();
    compile_outputs(&exprs, slots, model).unwrap_or_else(|e| panic!("compiles: {e}"))
}
