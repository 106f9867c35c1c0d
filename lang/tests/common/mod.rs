//! Hand-built flat models for the structure and problem tests: a builder that adds variables and
//! equations `lhs = rhs`, an expression wrapper with arithmetic operators, and shared test models
//! (the Cartesian pendulum).
#![allow(dead_code, clippy::needless_range_loop)]

use hyb_lang::flat::*;
use hyb_lang::source::{FileId, Span};

pub struct ModelBuilder {
    pub model: FlatModel,
}

fn span(i: usize) -> Span {
    Span::new(FileId(0), i * 10, i * 10 + 5)
}

impl ModelBuilder {
    pub fn new(name: &str) -> ModelBuilder {
        ModelBuilder { model: FlatModel { name: name.into(), ..Default::default() } }
    }

    pub fn add_var(&mut self, name: &str, kind: VarKind) -> VarId {
        let id = VarId(self.model.variables.len() as u32);
        self.model.variables.push(Variable {
            name: name.into(),
            kind,
            causality: Causality::Internal,
            ty: ScalarType::Real,
            is_flow: false,
            unit: None,
            display_unit: None,
            binding: None,
            start: None,
            fixed: None,
            min: None,
            max: None,
            nominal: None,
            state_select: StateSelect::Default,
            doc: None,
            span: span(1000 + id.index()),
        });
        id
    }

    /// A continuous Real variable.
    pub fn var(&mut self, name: &str) -> Ex {
        Ex(Expr::Var(self.add_var(name, VarKind::Continuous)))
    }

    pub fn param(&mut self, name: &str, value: f64) -> Ex {
        let id = self.add_var(name, VarKind::Parameter);
        self.model.variables[id.index()].binding = Some(Expr::Const(value));
        Ex(Expr::Var(id))
    }

    pub fn constant(&mut self, name: &str, value: f64) -> Ex {
        let id = self.add_var(name, VarKind::Constant);
        self.model.variables[id.index()].binding = Some(Expr::Const(value));
        Ex(Expr::Var(id))
    }

    pub fn discrete(&mut self, name: &str) -> Ex {
        Ex(Expr::Var(self.add_var(name, VarKind::Discrete)))
    }

    pub fn input(&mut self, name: &str) -> Ex {
        let id = self.add_var(name, VarKind::Continuous);
        self.model.variables[id.index()].causality = Causality::Input;
        Ex(Expr::Var(id))
    }

    pub fn variable(&mut self, v: &Ex) -> &mut Variable {
        let id = v.id();
        &mut self.model.variables[id.index()]
    }

    pub fn start(&mut self, v: &Ex, value: f64, fixed: bool) {
        let var = self.variable(v);
        var.start = Some(Expr::Const(value));
        var.fixed = Some(fixed);
    }

    pub fn state_select(&mut self, v: &Ex, s: StateSelect) {
        self.variable(v).state_select = s;
    }

    /// `lhs = rhs` written in the class of `instance`.
    pub fn eq_in(&mut self, instance: &str, lhs: Ex, rhs: Ex) -> EqId {
        let id = EqId(self.model.equations.len() as u32);
        self.model.equations.push(Equation {
            lhs: lhs.0,
            rhs: rhs.0,
            origin: Origin::Equation { instance: instance.into() },
            span: span(id.index()),
        });
        id
    }

    pub fn eq(&mut self, lhs: Ex, rhs: Ex) -> EqId {
        self.eq_in("", lhs, rhs)
    }

    pub fn table1d(&mut self, name: &str, x: Vec<f64>, y: Vec<f64>) -> TableId {
        self.add_table(name, hyb_lang::tables::TableData::OneD(hyb_lang::tables::Table1D { x, y }))
    }

    pub fn table2d(&mut self, name: &str, u1: Vec<f64>, u2: Vec<f64>, y: Vec<f64>) -> TableId {
        self.add_table(name, hyb_lang::tables::TableData::TwoD(hyb_lang::tables::Table2D { u1, u2, y }))
    }

    fn add_table(&mut self, name: &str, data: hyb_lang::tables::TableData) -> TableId {
        let id = TableId(self.model.tables.len() as u32);
        self.model.tables.push(Table { name: name.into(), data, input_units: vec![], unit: None, span: span(2000 + id.index()) });
        id
    }

    pub fn build(self) -> FlatModel {
        self.model
    }
}

/// An expression with operators, for writing equations readably.
#[derive(Clone, Debug, PartialEq)]
pub struct Ex(pub Expr);

impl Ex {
    pub fn id(&self) -> VarId {
        match &self.0 {
            Expr::Var(v) | Expr::Der(v) => *v,
            e => panic!("not a variable: {e:?}"),
        }
    }
    pub fn der(&self) -> Ex {
        Ex(Expr::Der(self.id()))
    }
    pub fn pow(self, k: impl Into<Ex>) -> Ex {
        Ex(Expr::binary(BinaryOp::Pow, self.0, k.into().0))
    }
    pub fn call(self, f: Builtin) -> Ex {
        Ex(Expr::Builtin(f, vec![self.0]))
    }
    pub fn call2(self, f: Builtin, other: impl Into<Ex>) -> Ex {
        Ex(Expr::Builtin(f, vec![self.0, other.into().0]))
    }
    pub fn lt(self, other: impl Into<Ex>) -> Ex {
        Ex(Expr::binary(BinaryOp::Lt, self.0, other.into().0))
    }
}

pub fn c(x: f64) -> Ex {
    Ex(Expr::Const(x))
}

pub fn time() -> Ex {
    Ex(Expr::Time)
}

pub fn if_(cond: Ex, a: Ex, b: Ex) -> Ex {
    Ex(Expr::If(Box::new(cond.0), Box::new(a.0), Box::new(b.0)))
}

pub fn table(t: TableId, args: Vec<Ex>) -> Ex {
    Ex(Expr::Table(t, args.into_iter().map(|a| a.0).collect()))
}

impl From<f64> for Ex {
    fn from(x: f64) -> Ex {
        c(x)
    }
}

macro_rules! ops {
    ($($tr:ident $f:ident $op:ident),*) => {$(
        impl<T: Into<Ex>> std::ops::$tr<T> for Ex {
            type Output = Ex;
            fn $f(self, rhs: T) -> Ex {
                Ex(Expr::binary(BinaryOp::$op, self.0, rhs.into().0))
            }
        }
        impl std::ops::$tr<Ex> for f64 {
            type Output = Ex;
            fn $f(self, rhs: Ex) -> Ex {
                Ex(Expr::binary(BinaryOp::$op, Expr::Const(self), rhs.0))
            }
        }
        impl<T: Into<Ex>> std::ops::$tr<T> for &Ex {
            type Output = Ex;
            fn $f(self, rhs: T) -> Ex {
                Ex(Expr::binary(BinaryOp::$op, self.0.clone(), rhs.into().0))
            }
        }
    )*};
}
ops!(Add add Add, Sub sub Sub, Mul mul Mul, Div div Div);

impl From<&Ex> for Ex {
    fn from(x: &Ex) -> Ex {
        x.clone()
    }
}

impl std::ops::Neg for Ex {
    type Output = Ex;
    fn neg(self) -> Ex {
        Ex(Expr::Neg(Box::new(self.0)))
    }
}
impl std::ops::Neg for &Ex {
    type Output = Ex;
    fn neg(self) -> Ex {
        Ex(Expr::Neg(Box::new(self.0.clone())))
    }
}

use hyb_lang::structure::blt::BlockKind;
use hyb_lang::structure::diff::Quantity;
use hyb_lang::structure::eval::{eval, Env};
use hyb_lang::structure::Structure;

/// Solves `a x = b` by Gaussian elimination with partial pivoting.
pub fn gauss(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for k in 0..n {
        let p = (k..n).max_by(|i, j| a[*i][k].abs().total_cmp(&a[*j][k].abs()))?;
        if a[p][k].abs() < 1e-14 {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        for i in k + 1..n {
            let f = a[i][k] / a[k][k];
            for j in k..n {
                a[i][j] -= f * a[k][j];
            }
            b[i] -= f * b[k];
        }
    }
    let mut x = vec![0.0; n];
    for k in (0..n).rev() {
        let s: f64 = (k + 1..n).map(|j| a[k][j] * x[j]).sum();
        x[k] = (b[k] - s) / a[k][k];
    }
    Some(x)
}

/// Solves the sorted system block by block at `time` with the given state values (others 0):
/// explicit blocks by their solution, implicit and torn ones by Newton's method with a
/// finite-difference Jacobian. Then checks every equation's residual.
pub fn solve_blocks<'a>(s: &'a Structure, model: &'a FlatModel, states: &[(Quantity, f64)], time: f64) -> Result<Env<'a>, String> {
    let mut env = Env::new(model).with_symbols(&s.symbols);
    env.time = time;
    for (q, v) in states {
        env.set(*q, *v);
    }
    for q in &s.states {
        env.values.entry(*q).or_insert(0.3);
    }
    let err = |e| format!("{e:?}");
    for block in &s.blocks {
        match &block.kind {
            BlockKind::Explicit(x) => {
                let v = eval(&x.solution, &env).map_err(err)?;
                env.set(x.unknown, v);
            }
            BlockKind::Implicit { equation, unknown, .. } => {
                newton(&mut env, &[*unknown], &mut |env| {
                    Ok(vec![eval(&s.equations[*equation].residual(), env).map_err(err)?])
                })?;
            }
            BlockKind::Torn(t) => {
                newton(&mut env, &t.tearing_vars, &mut |env| {
                    for x in &t.inner {
                        let v = eval(&x.solution, env).map_err(err)?;
                        env.set(x.unknown, v);
                    }
                    t.residual_equations.iter().map(|r| eval(&s.equations[*r].residual(), env).map_err(err)).collect()
                })?;
            }
        }
    }
    for (i, e) in s.equations.iter().enumerate() {
        let r = eval(&e.residual(), &env).map_err(err)?;
        if r.abs() > 1e-6 {
            return Err(format!("equation #{i} has residual {r}"));
        }
    }
    Ok(env)
}

fn newton(env: &mut Env, vars: &[Quantity], f: &mut dyn FnMut(&mut Env) -> Result<Vec<f64>, String>) -> Result<(), String> {
    for v in vars {
        env.values.entry(*v).or_insert(0.5);
    }
    for _ in 0..50 {
        let r = f(env)?;
        if r.iter().all(|x| x.abs() < 1e-11) {
            return Ok(());
        }
        let mut jac = vec![vec![0.0; vars.len()]; r.len()];
        for (k, v) in vars.iter().enumerate() {
            let x0 = env.values[v];
            let h = 1e-7 * (1.0 + x0.abs());
            env.set(*v, x0 + h);
            let r2 = f(env)?;
            env.set(*v, x0);
            for i in 0..r.len() {
                jac[i][k] = (r2[i] - r[i]) / h;
            }
        }
        let dx = gauss(jac, r.iter().map(|x| -x).collect()).ok_or("singular Jacobian")?;
        for (k, v) in vars.iter().enumerate() {
            let x0 = env.values[v];
            env.set(*v, x0 + dx[k]);
        }
    }
    f(env)?;
    Ok(())
}

impl ModelBuilder {
    pub fn clone_model(&self) -> FlatModel {
        self.model.clone()
    }
}

/// `analyze`, checking the invariants of every pass on the way (panics with the first broken).
pub fn analyze_checked(model: &FlatModel) -> Result<Structure, hyb_lang::diagnostic::Diagnostics> {
    use hyb_lang::structure::PassResult;
    hyb_lang::structure::analyze_observed(model, &mut |pass| {
        let checked = match pass {
            PassResult::Aliases(s) => s.verify(model),
            PassResult::IndexReduction(r) => r.verify(),
            PassResult::Sorted(s) => s.verify(),
        };
        if let Err(e) = checked {
            panic!("invariant broken: {e}");
        }
    })
}

pub fn pendulum(select_y: bool) -> FlatModel {
    let mut b = ModelBuilder::new("Pendulum");
    let x = b.var("x");
    let y = b.var("y");
    let vx = b.var("vx");
    let vy = b.var("vy");
    let lambda = b.var("lambda");
    let m = b.param("m", 1.0);
    let g = b.param("g", 9.81);
    let l = b.param("L", 1.0);
    if select_y {
        b.state_select(&y, StateSelect::Prefer);
        b.state_select(&vy, StateSelect::Prefer);
    }
    b.eq(x.der(), vx.clone());
    b.eq(y.der(), vy.clone());
    b.eq(&m * vx.der(), -(&lambda * &x));
    b.eq(&m * vy.der(), -(&lambda * &y) - &m * &g);
    b.eq(x.clone().pow(2.0) + y.clone().pow(2.0), l.pow(2.0));
    b.build()
}

/// Two inertias joined by an ideal gear (ratio r): `J1 w1' = 10 sin t - r tau2`,
/// `J2 w2' = tau2 - 0.1 w2`, `w2 = r w1`. Index 2; one state `w1`.
pub fn gear() -> FlatModel {
    let mut b = ModelBuilder::new("Gear");
    let w1 = b.var("inertia1.w");
    let w2 = b.var("inertia2.w");
    let t1 = b.var("gear.flange_a.tau");
    let t2 = b.var("gear.flange_b.tau");
    let ratio = b.param("gear.ratio", 3.5);
    let j1 = b.param("inertia1.J", 0.2);
    let j2 = b.param("inertia2.J", 1.5);
    b.eq_in("inertia1", &j1 * w1.der(), time().call(Builtin::Sin) * 10.0 - &t1);
    b.eq_in("inertia2", &j2 * w2.der(), &t2 - &w2 * 0.1);
    b.eq_in("gear", w2.clone(), &ratio * &w1);
    b.eq_in("gear", t1.clone(), &ratio * &t2);
    b.build()
}
