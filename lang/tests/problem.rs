//! The compiled problem: residual at consistent points, the Jacobian against finite differences,
//! parameter overrides and the refusal of what the simulator does not handle yet.

mod common;
use common::*;
use hyb_lang::diagnostic::ErrorCode;
use hyb_lang::flat::FlatModel;
use hyb_lang::problem::{CompiledProblem, ParameterOverride};
use hyb_lang::structure::diff::Quantity;
use hyb_lang::structure::diagnostic_summary;


fn compiled(model: &FlatModel, overrides: &[ParameterOverride]) -> Result<CompiledProblem, String> {
    let s = analyze_checked(model).map_err(|e| e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n"))?;
    CompiledProblem::new(model, &s, overrides).map_err(|e| e.iter().map(diagnostic_summary).collect::<Vec<_>>().join("\n"))
}

/// `(z, z')` from the structure's block solution at the given states.
fn consistent_point(model: &FlatModel, p: &CompiledProblem, states: &[(Quantity, f64)]) -> (Vec<f64>, Vec<f64>) {
    let s = analyze_checked(model).expect("structure");
    let env = solve_blocks(&s, model, states, 0.0).expect("blocks");
    let value = |q: &Quantity| *env.values.get(q).unwrap_or_else(|| panic!("no value for {q:?}"));
    let z: Vec<f64> = p.z_quantities().iter().map(value).collect();
    let mut zp = vec![0.0; z.len()];
    for (i, q) in p.z_quantities().iter().take(p.n_states()).enumerate() {
        zp[i] = value(&q.derivative());
    }
    (z, zp)
}

#[test]
fn index_three_pendulum_residual_vanishes_at_a_consistent_point() {
    let m = pendulum(false);
    let mut p = compiled(&m, &[]).unwrap();
    assert_eq!(p.n_states(), 2);
    assert_eq!(&p.z_names()[..2], ["x", "vx"]);
    let x = Quantity::new(m.var_by_name("x").unwrap(), 0);
    let vx = Quantity::new(m.var_by_name("vx").unwrap(), 0);
    let (z, zp) = consistent_point(&m, &p, &[(x, 0.6), (vx, 0.3)]);
    let mut res = vec![f64::NAN; p.len()];
    p.residual(0.0, &z, &zp, &mut res);
    assert!(res.iter().all(|r| r.abs() < 1e-9), "{res:?}");
}

/// A chain of `n` tanks, `x_i' = x_{i-1}^2 - x_i` with `y_i = 2 x_i` beside each: a banded
/// pattern whose columns group into a few sweeps.
fn tank_chain(n: usize) -> FlatModel {
    let mut b = ModelBuilder::new("Chain");
    let xs: Vec<Ex> = (0..n).map(|i| b.var(&format!("x{i}"))).collect();
    for (i, x) in xs.iter().enumerate() {
        b.start(x, 1.0 + i as f64, true);
        let y = b.var(&format!("y{i}"));
        b.eq(y, c(2.0) * x.clone());
        let inflow = if i == 0 { c(1.0) } else { xs[i - 1].clone().pow(2.0) };
        b.eq(x.der(), inflow - x.clone());
    }
    b.build()
}

#[test]
fn jacobian_matches_finite_differences() {
    jacobian_matches_finite_differences_for(&pendulum(false));
    jacobian_matches_finite_differences_for(&tank_chain(12));
}

#[test]
fn sparse_columns_share_tangent_sweeps() {
    // Column j of the chain reaches rows of tanks j and j + 1 only: three groups suffice
    // (greedy distance-2 colouring of a bidiagonal pattern), against 24 sweeps column by column.
    let p = compiled(&tank_chain(12), &[]).unwrap();
    assert_eq!(p.len(), 24);
    assert!(p.jacobian_sweeps() <= 3, "{} sweeps", p.jacobian_sweeps());
}

/// The matrices as pattern entries (what the sparse LU takes) hold the dense matrices' values
/// bit for bit, a row listed twice in a column as two entries adding up to it, and the dense
/// matrices are zero off the pattern; the pendulum's state chain x' = vx gives such entries.
#[test]
fn jacobian_entries_are_the_dense_matrices_on_the_pattern() {
    for m in [pendulum(false), tank_chain(12)] {
        let mut p = compiled(&m, &[]).unwrap();
        let n = p.len();
        let z: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
        let zp: Vec<f64> = (0..n).map(|i| -0.2 + 0.05 * i as f64).collect();
        let pattern = p.jacobian_pattern();
        let n_entries: usize = pattern.iter().map(Vec::len).sum();
        for init in [false, true] {
            let mut dense = vec![0.0; n * n];
            assert!(if init { p.initialization_jacobian(0.0, &z, &zp, &mut dense) } else { p.jacobian(0.0, &z, &zp, 2.5, &mut dense) });
            let mut entries = vec![f64::NAN; n_entries];
            assert!(p.jacobian_entries(0.0, &z, &zp, 2.5, init, &mut entries));
            assert!(!p.jacobian_entries(0.0, &z, &zp, 2.5, init, &mut entries[1..]), "a buffer that does not fit is refused");
            let mut summed = vec![0.0; n * n];
            let mut k = 0;
            for (j, rows) in pattern.iter().enumerate() {
                for &i in rows {
                    summed[j * n + i] += entries[k];
                    k += 1;
                }
            }
            for (a, b) in summed.iter().zip(&dense) {
                assert_eq!(a.to_bits(), b.to_bits(), "init {init}: {a} vs {b}");
            }
        }
    }
}

fn jacobian_matches_finite_differences_for(m: &FlatModel) {
    let mut p = compiled(m, &[]).unwrap();
    let n = p.len();
    let z: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
    let zp: Vec<f64> = (0..n).map(|i| -0.2 + 0.05 * i as f64).collect();
    let cj = 2.5;
    let mut jac = vec![0.0; n * n];
    assert!(p.jacobian(0.0, &z, &zp, cj, &mut jac));
    let (mut r0, mut r1) = (vec![0.0; n], vec![0.0; n]);
    p.residual(0.0, &z, &zp, &mut r0);
    let h = 1e-7;
    for j in 0..n {
        let (mut zj, mut zpj) = (z.clone(), zp.clone());
        zj[j] += h;
        if j < p.n_states() {
            zpj[j] += cj * h;
        }
        p.residual(0.0, &zj, &zpj, &mut r1);
        for i in 0..n {
            let fd = (r1[i] - r0[i]) / h;
            assert!((fd - jac[j * n + i]).abs() < 1e-5 * (1.0 + fd.abs()), "J[{i},{j}] = {} vs {fd}", jac[j * n + i]);
        }
    }
}

#[test]
fn overrides_reach_dependent_parameters() {
    let mut b = ModelBuilder::new("Decay");
    let x = b.var("x");
    let tau = b.param("tau", 1.0);
    let k = b.add_var("k", hyb_lang::flat::VarKind::Parameter);
    // k = 1 / tau: an override of tau must reach k.
    b.model.variables[k.index()].binding = Some((1.0 / tau).0);
    b.start(&x, 1.0, true);
    b.eq(x.der(), -(&Ex(hyb_lang::flat::Expr::Var(k)) * &x));
    let m = b.build();
    let p = compiled(&m, &[ParameterOverride { name: "tau".into(), value: 4.0 }]).unwrap();
    let known: std::collections::BTreeMap<&str, f64> = p.known_values().iter().map(|(n, v)| (n.as_str(), *v)).collect();
    assert_eq!(known["tau"], 4.0);
    assert_eq!(known["k"], 0.25);
    assert_eq!(p.start_values(), [1.0]);

    let s = analyze_checked(&m).unwrap();
    let err = CompiledProblem::new(&m, &s, &[ParameterOverride { name: "x".into(), value: 1.0 }]).unwrap_err();
    assert!(err[0].message.contains("not a parameter"), "{:?}", err[0]);
    let err = CompiledProblem::new(&m, &s, &[ParameterOverride { name: "tua".into(), value: 1.0 }]).unwrap_err();
    assert_eq!(err[0].code, ErrorCode::UnknownName);
    assert_eq!(err[0].help.as_deref(), Some("did you mean `tau`?"));
}

#[test]
fn top_level_inputs_are_refused() {
    let mut b = ModelBuilder::new("Driven");
    let x = b.var("x");
    let u = b.input("u");
    b.eq(x.der(), -&x + &u);
    let m = b.build();
    let s = analyze_checked(&m).unwrap();
    let err = CompiledProblem::new(&m, &s, &[]).unwrap_err();
    assert_eq!(err[0].code, ErrorCode::NotSupported);
    assert!(err[0].message.contains("input `u`"), "{:?}", err[0]);
}
