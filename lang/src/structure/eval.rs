//! Numerical evaluation of expressions, for tests of every pass (finite differences, residuals
//! at a solution) and for checks at start values.
//!
//! Booleans evaluate to 1 and 0. Tables interpolate linearly (bilinearly in 2-D) with the end
//! values held outside the breakpoints, and evaluate their partial derivatives
//! ([`super::diff::TablePartial`]) consistently (a piecewise-constant slope, 0 outside).

use super::diff::{DerivedSymbols, Quantity};
use crate::flat::{apply_binary, Builtin, Expr, FlatModel, TableId, VarId, VarKind};
use std::collections::BTreeMap;

/// Values for evaluation: quantities (a variable and its derivatives), `pre` values, time.
/// A parameter or constant without a value evaluates its binding.
#[derive(Clone, Debug)]
pub struct Env<'a> {
    pub model: &'a FlatModel,
    pub symbols: Option<&'a DerivedSymbols>,
    pub time: f64,
    pub values: BTreeMap<Quantity, f64>,
    /// `pre(x)`; when absent, the value of `x`.
    pub pre: BTreeMap<VarId, f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum EvalError {
    /// No value for this quantity (its name).
    Unbound(String),
    /// Calls of user functions are not evaluated here.
    UserFunction(String),
    /// A local of an algorithm outside it.
    Local,
    /// `{...}[i]` with `i` out of range.
    Index(f64),
    /// A table id that names no table.
    UnknownTable(TableId),
    /// Parameter bindings that refer to each other.
    BindingCycle(String),
}

impl<'a> Env<'a> {
    pub fn new(model: &'a FlatModel) -> Env<'a> {
        Env { model, symbols: None, time: 0.0, values: BTreeMap::new(), pre: BTreeMap::new() }
    }

    pub fn with_symbols(mut self, symbols: &'a DerivedSymbols) -> Env<'a> {
        self.symbols = Some(symbols);
        self
    }

    pub fn set(&mut self, q: Quantity, value: f64) {
        self.values.insert(q, value);
    }

    fn quantity(&self, e: &Expr) -> Option<Quantity> {
        match (self.symbols, e) {
            (Some(s), _) => s.leaf_quantity(e),
            (None, Expr::Var(v)) => Some(Quantity::new(*v, 0)),
            (None, Expr::Der(v)) => Some(Quantity::new(*v, 1)),
            _ => None,
        }
    }

    fn name(&self, q: Quantity) -> String {
        DerivedSymbols::default().quantity_name(self.model, q)
    }
}

/// The value of `e`.
pub fn eval(e: &Expr, env: &Env) -> Result<f64, EvalError> {
    eval_depth(e, env, 0)
}

/// Bindings may refer to other parameters; a chain longer than this is taken as a cycle.
const MAX_BINDING_DEPTH: usize = 64;

fn eval_depth(e: &Expr, env: &Env, depth: usize) -> Result<f64, EvalError> {
    let ev = |x: &Expr| eval_depth(x, env, depth);
    let b = |x: bool| if x { 1.0 } else { 0.0 };
    Ok(match e {
        Expr::Const(c) => *c,
        Expr::Bool(x) => b(*x),
        Expr::Time => env.time,
        Expr::Local(_) => return Err(EvalError::Local),
        Expr::Var(_) | Expr::Der(_) => {
            let q = env.quantity(e).ok_or(EvalError::Local)?;
            if let Some(v) = env.values.get(&q) {
                return Ok(*v);
            }
            // Only parameters and constants are evaluated from their binding: the binding of
            // another variable is an equation of the model.
            let binding = env
                .model
                .variables
                .get(q.var.index())
                .filter(|v| q.order == 0 && matches!(v.kind, VarKind::Parameter | VarKind::Constant))
                .and_then(|v| v.binding.as_ref());
            match binding {
                Some(_) if depth >= MAX_BINDING_DEPTH => return Err(EvalError::BindingCycle(env.name(q))),
                Some(binding) => eval_depth(binding, env, depth + 1)?,
                None => return Err(EvalError::Unbound(env.name(q))),
            }
        }
        Expr::Pre(v) => match env.pre.get(v) {
            Some(x) => *x,
            None => ev(&Expr::Var(*v))?,
        },
        Expr::Neg(x) => -ev(x)?,
        Expr::Not(x) => b(ev(x)? == 0.0),
        Expr::Binary(op, l, r) => apply_binary(*op, ev(l)?, ev(r)?),
        Expr::If(c, x, y) => {
            if ev(c)? != 0.0 {
                ev(x)?
            } else {
                ev(y)?
            }
        }
        Expr::Builtin(f, args) => {
            let vals = args.iter().map(ev).collect::<Result<Vec<_>, _>>()?;
            eval_builtin(*f, &vals)
        }
        Expr::Call(f, _) => {
            let name = env.model.functions.get(f.index()).map_or_else(|| f.to_string(), |x| x.name.clone());
            return Err(EvalError::UserFunction(name));
        }
        Expr::Table(t, args) => {
            let vals = args.iter().map(ev).collect::<Result<Vec<_>, _>>()?;
            let (base, wrt) = env.symbols.map_or((*t, &[][..]), |s| s.resolve_table(*t));
            let table = env.model.tables.get(base.index()).ok_or(EvalError::UnknownTable(*t))?;
            table.data.eval_partial(&vals, wrt)
        }
        Expr::Select { elements, index } => {
            let i = ev(index)?;
            let k = i.round();
            if k < 1.0 || k as usize > elements.len() {
                return Err(EvalError::Index(i));
            }
            ev(&elements[k as usize - 1])?
        }
    })
}

fn eval_builtin(f: Builtin, a: &[f64]) -> f64 {
    use Builtin::*;
    let arg = |k: usize| a.get(k).copied().unwrap_or(0.0);
    f.apply(a).unwrap_or(match f {
        NoEvent => arg(0),
        Smooth => arg(1),
        // Continuous-time evaluation: no event is active (`initial`, `sample`, `edge`).
        _ => 0.0,
    })
}
