//! Symbolic differentiation: with respect to time (index reduction) and partially with respect
//! to one unknown (Jacobians, linearity tests, Newton iterations of torn loops).
//!
//! # Higher derivatives
//! [`Expr::Der`] holds a variable, so `der(der(x))` needs a variable that stands for `der(x)`.
//! [`DerivedSymbols`] hands out such *derivative variables*: ids past the model's variables,
//! `D = derivative_var(x)` standing for `der(x)`, so that `Der(D)` is `der(der(x))`. The
//! canonical form of the k-th derivative of `x` is `Der(x)` for k = 1 and `Der(D_{k-1})` for
//! k >= 2 ([`DerivedSymbols::expr_of`]); `Var(D)` is never built. Every such leaf names a
//! [`Quantity`] `(x, k)`, which is what matching and index reduction work on.
//!
//! # Tables
//! The derivative of `t(u1, u2)` is `dt/du1(u1, u2) * der(u1) + dt/du2(u1, u2) * der(u2)`. A
//! partial derivative of a table is again a table call, with a table id past the model's tables
//! that [`DerivedSymbols::table_partial`] resolves to the base table and the arguments
//! differentiated (`flat::Expr` needs no new variant for it).

use super::expr::{add, builtin, div, if_then_else, mul, neg, pow, sub};
use crate::flat::{BinaryOp, Builtin, Expr, FlatModel, FunctionId, ScalarType, Statement, TableId, Target, VarId, VarKind};
use serde::Serialize;

/// A variable or one of its time derivatives: `order` 0 is the variable itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Quantity {
    /// A variable of the model (never a derivative variable).
    pub var: VarId,
    pub order: u32,
}

impl Quantity {
    pub fn new(var: VarId, order: u32) -> Quantity {
        Quantity { var, order }
    }

    pub fn derivative(self) -> Quantity {
        Quantity { var: self.var, order: self.order + 1 }
    }
}

/// A variable added by the structure phase that stands for `der^order(base)`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DerivativeVar {
    pub base: VarId,
    pub order: u32,
}

/// A partial derivative of a model table: `d^n table / d arg[wrt[0]] ... d arg[wrt[n-1]]`
/// (argument positions 0-based, sorted).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TablePartial {
    pub table: TableId,
    pub wrt: Vec<usize>,
}

/// The variables and tables the structure phase adds to those of the model.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DerivedSymbols {
    model_vars: usize,
    model_tables: usize,
    /// Variable `VarId(model_vars + i)`.
    pub derivative_vars: Vec<DerivativeVar>,
    /// Table `TableId(model_tables + i)`.
    pub table_partials: Vec<TablePartial>,
}

/// Why an expression could not be differentiated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum DiffError {
    /// A user function whose body cannot be inlined (branches, loops, or an unassigned output);
    /// straight-line bodies are differentiated through.
    UserFunction(FunctionId),
    /// A local of an algorithm or function outside its body.
    Local,
}

impl std::fmt::Display for DiffError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DiffError::UserFunction(id) => write!(f, "cannot differentiate a call of user function {id}: only bodies of straight-line assignments are differentiated through"),
            DiffError::Local => f.write_str("cannot differentiate a local variable outside its algorithm"),
        }
    }
}

impl DerivedSymbols {
    pub fn new(model: &FlatModel) -> DerivedSymbols {
        DerivedSymbols { model_vars: model.variables.len(), model_tables: model.tables.len(), ..Default::default() }
    }

    /// The derivative variable of `v`, if `v` is one.
    pub fn derivative_var(&self, v: VarId) -> Option<&DerivativeVar> {
        v.index().checked_sub(self.model_vars).and_then(|i| self.derivative_vars.get(i))
    }

    /// The quantity `Var(v)` stands for.
    pub fn quantity_of_var(&self, v: VarId) -> Quantity {
        match self.derivative_var(v) {
            Some(d) => Quantity::new(d.base, d.order),
            None => Quantity::new(v, 0),
        }
    }

    /// The quantity `Der(v)` stands for.
    pub fn quantity_of_der(&self, v: VarId) -> Quantity {
        self.quantity_of_var(v).derivative()
    }

    /// The quantity a `Var` or `Der` leaf stands for.
    pub fn leaf_quantity(&self, e: &Expr) -> Option<Quantity> {
        match e {
            Expr::Var(v) => Some(self.quantity_of_var(*v)),
            Expr::Der(v) => Some(self.quantity_of_der(*v)),
            _ => None,
        }
    }

    /// The variable that stands for `q` (a model variable for order 0), adding it if needed.
    pub fn var_of(&mut self, q: Quantity) -> VarId {
        if q.order == 0 {
            return q.var;
        }
        let found = self.derivative_vars.iter().position(|d| d.base == q.var && d.order == q.order);
        let i = found.unwrap_or_else(|| {
            self.derivative_vars.push(DerivativeVar { base: q.var, order: q.order });
            self.derivative_vars.len() - 1
        });
        VarId((self.model_vars + i) as u32)
    }

    /// The canonical expression of `q`: `x`, `der(x)`, `Der(D)` with `D` standing for `der(x)`, ...
    pub fn expr_of(&mut self, q: Quantity) -> Expr {
        match q.order {
            0 => Expr::Var(q.var),
            k => Expr::Der(self.var_of(Quantity::new(q.var, k - 1))),
        }
    }

    /// The base table of `t` and the argument positions it is differentiated by.
    pub fn resolve_table(&self, t: TableId) -> (TableId, &[usize]) {
        match t.index().checked_sub(self.model_tables).and_then(|i| self.table_partials.get(i)) {
            Some(p) => (p.table, &p.wrt),
            None => (t, &[]),
        }
    }

    /// The table that is the partial derivative of `t` with respect to argument `arg` (0-based).
    pub fn table_partial(&mut self, t: TableId, arg: usize) -> TableId {
        let (table, wrt) = self.resolve_table(t);
        let mut wrt = wrt.to_vec();
        wrt.push(arg);
        wrt.sort_unstable();
        let found = self.table_partials.iter().position(|p| p.table == table && p.wrt == wrt);
        let i = found.unwrap_or_else(|| {
            self.table_partials.push(TablePartial { table, wrt });
            self.table_partials.len() - 1
        });
        TableId((self.model_tables + i) as u32)
    }

    /// A readable name of a quantity: `x`, `der(x)`, `der(der(x))`.
    pub fn quantity_name(&self, model: &FlatModel, q: Quantity) -> String {
        let base = model.variables.get(q.var.index()).map_or_else(|| q.var.to_string(), |v| v.name.clone());
        (0..q.order).fold(base, |s, _| format!("der({s})"))
    }

    /// A readable name of a table, partial derivatives written `d(engine.fuel)/du1`.
    pub fn table_name(&self, model: &FlatModel, t: TableId) -> String {
        let (base, wrt) = self.resolve_table(t);
        let name = model.tables.get(base.index()).map_or_else(|| base.to_string(), |x| x.name.clone());
        if wrt.is_empty() {
            return name;
        }
        let by: Vec<String> = wrt.iter().map(|a| format!("du{}", a + 1)).collect();
        format!("d{}({name})/{}", if wrt.len() > 1 { wrt.len().to_string() } else { String::new() }, by.join(" "))
    }

    /// The model extended by the derivative variables and table partials (named as above), for
    /// printing expressions with [`FlatModel::expr_to_string`].
    pub fn printing_model(&self, model: &FlatModel) -> FlatModel {
        let mut m = FlatModel { name: model.name.clone(), variables: model.variables.clone(), functions: model.functions.clone(), ..Default::default() };
        for d in &self.derivative_vars {
            if let Some(base) = model.variables.get(d.base.index()) {
                let mut v = base.clone();
                v.name = self.quantity_name(model, Quantity::new(d.base, d.order));
                m.variables.push(v);
            }
        }
        let n_tables = self.model_tables + self.table_partials.len();
        for i in 0..n_tables {
            let id = TableId(i as u32);
            let (base, _) = self.resolve_table(id);
            if let Some(t) = model.tables.get(base.index()) {
                // The data is not needed for printing; keep the table small.
                m.tables.push(crate::flat::Table {
                    name: self.table_name(model, id),
                    data: crate::tables::TableData::OneD(crate::tables::Table1D { x: Vec::new(), y: Vec::new() }),
                    input_units: t.input_units.clone(),
                    unit: t.unit.clone(),
                    span: t.span,
                });
            }
        }
        m
    }
}

/// What a derivative is taken with respect to.
#[derive(Clone, Copy, Debug)]
enum Wrt<'m> {
    Time(&'m FlatModel),
    Quantity(Quantity),
}

/// `d e / dt`. Continuous Real variables get `der`; parameters, constants, discrete variables,
/// `pre(...)`, Integer and Boolean values are piecewise constant and give 0.
pub fn time_derivative(e: &Expr, model: &FlatModel, symbols: &mut DerivedSymbols) -> Result<Expr, DiffError> {
    derive(e, Wrt::Time(model), symbols)
}

/// `d e / d q`, treating every other quantity (and time) as independent.
pub fn partial_derivative(e: &Expr, q: Quantity, symbols: &mut DerivedSymbols) -> Result<Expr, DiffError> {
    derive(e, Wrt::Quantity(q), symbols)
}

/// The value of a call of user function `f` whose body is straight-line assignments to its
/// locals (an expression function `output y = ...`, or an algorithm without branches or loops),
/// with the arguments put in for the inputs: index reduction differentiates this in place of the
/// call. `None` for a body with control flow, or one that leaves its first output unassigned.
fn inline_call(model: &FlatModel, f: FunctionId, args: &[Expr]) -> Option<Expr> {
    let function = model.functions.get(f.index())?;
    if args.len() != function.n_inputs {
        return None;
    }
    let mut values: Vec<Option<Expr>> = vec![None; function.locals.len().max(function.n_inputs + 1)];
    for (value, arg) in values.iter_mut().zip(args) {
        *value = Some(arg.clone());
    }
    for statement in &function.body {
        let Statement::Assign { target: Target::Local(l), value, .. } = statement else { return None };
        let mut unassigned = false;
        let inlined = super::expr::rewrite(value, &mut |x| match x {
            Expr::Local(k) => {
                let known = values.get(k.index()).cloned().flatten();
                unassigned |= known.is_none();
                Some(known.unwrap_or(Expr::Const(f64::NAN)))
            }
            _ => None,
        });
        if unassigned {
            return None;
        }
        *values.get_mut(l.index())? = Some(inlined);
    }
    values.get(function.n_inputs).cloned().flatten()
}

fn derive(e: &Expr, wrt: Wrt, s: &mut DerivedSymbols) -> Result<Expr, DiffError> {
    use BinaryOp::*;
    let d = |x: &Expr, s: &mut DerivedSymbols| derive(x, wrt, s);
    Ok(match e {
        Expr::Const(_) | Expr::Bool(_) | Expr::Pre(_) | Expr::Not(_) => Expr::Const(0.0),
        Expr::Local(_) => return Err(DiffError::Local),
        Expr::Time => Expr::Const(if matches!(wrt, Wrt::Time(_)) { 1.0 } else { 0.0 }),
        Expr::Var(_) | Expr::Der(_) => {
            let q = s.leaf_quantity(e).unwrap_or(Quantity::new(VarId(0), 0));
            match wrt {
                Wrt::Quantity(target) => Expr::Const(if q == target { 1.0 } else { 0.0 }),
                Wrt::Time(model) => {
                    let continuous = model
                        .variables
                        .get(q.var.index())
                        .is_some_and(|v| v.kind == VarKind::Continuous && v.ty == ScalarType::Real);
                    if continuous {
                        s.expr_of(q.derivative())
                    } else {
                        Expr::Const(0.0)
                    }
                }
            }
        }
        Expr::Neg(x) => neg(d(x, s)?),
        Expr::Binary(op, a, b) => match op {
            Add => add(d(a, s)?, d(b, s)?),
            Sub => sub(d(a, s)?, d(b, s)?),
            Mul => {
                let (da, db) = (d(a, s)?, d(b, s)?);
                add(mul(da, (**b).clone()), mul((**a).clone(), db))
            }
            Div => {
                // (a/b)' = a'/b - a b' / b^2
                let (da, db) = (d(a, s)?, d(b, s)?);
                let (a, b) = ((**a).clone(), (**b).clone());
                sub(div(da, b.clone()), div(mul(a, db), pow(b, Expr::Const(2.0))))
            }
            Pow => {
                let (da, db) = (d(a, s)?, d(b, s)?);
                let (a, b) = ((**a).clone(), (**b).clone());
                // (a^b)' = b a^(b-1) a' + a^b log(a) b'; each term only where needed, so a
                // constant exponent never brings in log(a) (a may be negative).
                let by_base = if super::expr::is_zero(&da) {
                    Expr::Const(0.0)
                } else {
                    mul(mul(b.clone(), pow(a.clone(), sub(b.clone(), Expr::Const(1.0)))), da)
                };
                let by_exponent = if super::expr::is_zero(&db) {
                    Expr::Const(0.0)
                } else {
                    mul(mul(pow(a.clone(), b), builtin(Builtin::Log, vec![a])), db)
                };
                add(by_base, by_exponent)
            }
            // Booleans are piecewise constant.
            Lt | Le | Gt | Ge | Eq | Ne | And | Or => Expr::Const(0.0),
        },
        Expr::If(c, a, b) => if_then_else((**c).clone(), d(a, s)?, d(b, s)?),
        Expr::Builtin(f, args) => derive_builtin(*f, args, wrt, s)?,
        Expr::Call(f, args) => match wrt {
            Wrt::Time(model) => match inline_call(model, *f, args) {
                Some(value) => d(&value, s)?,
                None => return Err(DiffError::UserFunction(*f)),
            },
            Wrt::Quantity(_) => return Err(DiffError::UserFunction(*f)),
        },
        Expr::Table(t, args) => {
            let mut sum = Expr::Const(0.0);
            for (k, arg) in args.iter().enumerate() {
                let da = d(arg, s)?;
                if !super::expr::is_zero(&da) {
                    let partial = Expr::Table(s.table_partial(*t, k), args.clone());
                    sum = add(sum, mul(partial, da));
                }
            }
            sum
        }
        Expr::Select { elements, index } => {
            let elements = elements.iter().map(|x| d(x, s)).collect::<Result<Vec<_>, _>>()?;
            super::expr::rewrite(&Expr::Select { elements, index: index.clone() }, &mut |_| None)
        }
    })
}

fn derive_builtin(f: Builtin, args: &[Expr], wrt: Wrt, s: &mut DerivedSymbols) -> Result<Expr, DiffError> {
    use Builtin::*;
    let c = |x: f64| Expr::Const(x);
    let call = |f: Builtin, x: &Expr| builtin(f, vec![x.clone()]);
    let x = args.first().cloned().unwrap_or(c(0.0));
    let y = args.get(1).cloned().unwrap_or(c(0.0));
    let dx = derive(&x, wrt, s)?;
    // Built-ins of one argument: f(x)' = f'(x) x'.
    let outer = match f {
        Sqrt => Some(div(c(0.5), call(Sqrt, &x))),
        Exp => Some(call(Exp, &x)),
        Log => Some(div(c(1.0), x.clone())),
        Log10 => Some(div(c(1.0), mul(c(std::f64::consts::LN_10), x.clone()))),
        Sin => Some(call(Cos, &x)),
        Cos => Some(neg(call(Sin, &x))),
        Tan => Some(div(c(1.0), pow(call(Cos, &x), c(2.0)))),
        Asin => Some(div(c(1.0), call(Sqrt, &sub(c(1.0), pow(x.clone(), c(2.0)))))),
        Acos => Some(neg(div(c(1.0), call(Sqrt, &sub(c(1.0), pow(x.clone(), c(2.0))))))),
        Atan => Some(div(c(1.0), add(c(1.0), pow(x.clone(), c(2.0))))),
        Sinh => Some(call(Cosh, &x)),
        Cosh => Some(call(Sinh, &x)),
        Tanh => Some(sub(c(1.0), pow(call(Tanh, &x), c(2.0)))),
        Abs => Some(call(Sign, &x)),
        // Piecewise constant, or Boolean.
        Sign | Floor | Ceil | Integer | Initial | Sample | Edge => Some(c(0.0)),
        NoEvent => return Ok(builtin(NoEvent, vec![dx])),
        Atan2 | Min | Max | Mod | Rem | Smooth => None,
    };
    if let Some(outer) = outer {
        return Ok(if super::expr::is_zero(&dx) { c(0.0) } else { mul(outer, dx) });
    }
    // Two arguments (`smooth(order, e)` differentiates its second).
    let dy = derive(&y, wrt, s)?;
    Ok(match f {
        // atan2(u1, u2) = atan(u1 / u2): (u2 u1' - u1 u2') / (u1^2 + u2^2); here u1 is `x`.
        Atan2 => div(sub(mul(y.clone(), dx), mul(x.clone(), dy)), add(pow(x, c(2.0)), pow(y, c(2.0)))),
        Min => if_then_else(Expr::binary(BinaryOp::Lt, x, y), dx, dy),
        Max => if_then_else(Expr::binary(BinaryOp::Gt, x, y), dx, dy),
        // mod(x, y) = x - floor(x / y) * y, with floor piecewise constant.
        Mod => sub(dx, mul(builtin(Floor, vec![div(x, y)]), dy)),
        Rem => sub(dx, mul(builtin(Integer, vec![div(x, y)]), dy)),
        Smooth => {
            let order = super::expr::constant(&x).map_or(0.0, |o| (o - 1.0).max(0.0));
            builtin(Smooth, vec![c(order), dy])
        }
        _ => c(0.0),
    })
}
