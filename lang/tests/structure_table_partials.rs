//! Partial derivatives of tables as the simulator evaluates them (`TableData::Partial`, made by
//! `TableData::partial` and by the structure's `compilation_model`): slopes of the linear
//! interpolation against closed forms from the data, the breakpoint convention (an interior
//! breakpoint takes the segment to its left, the first breakpoint the first segment), zero
//! slope in the clamped regions, and second derivatives.

use hyb_lang::tables::{Table1D, Table2D, TableData};

fn one_d() -> TableData {
    // Slopes 5 on [0, 0.4], -1/0.6 on [0.4, 1].
    TableData::OneD(Table1D::new(vec![0.0, 0.4, 1.0], vec![1.0, 3.0, 2.0]).unwrap())
}

#[test]
fn one_d_slopes_follow_the_segments_with_breakpoints_on_the_left() {
    let d = one_d().partial(0);
    assert_eq!(d.arity(), 1);
    let slope_right = -1.0 / 0.6;
    let cases = [
        (-1.0, 0.0, "clamped below"),
        (0.0, 5.0, "the first breakpoint belongs to the first segment"),
        (0.2, 5.0, "inside the first segment"),
        (0.4, 5.0, "an interior breakpoint takes the segment to its left"),
        (0.4 + 1e-12, slope_right, "just past it, the next segment"),
        (0.7, slope_right, "inside the last segment"),
        (1.0, slope_right, "the last breakpoint ends the last segment"),
        (2.0, 0.0, "clamped above"),
    ];
    for (x, want, why) in cases {
        let got = d.eval(&[x]);
        assert!((got - want).abs() <= 1e-12, "d/dx at {x} ({why}): {got} vs {want}");
    }
    // The value of a plain table is unchanged and its own gradient keeps the right-hand
    // convention used for Jacobians (at 0.4: the segment to the right).
    let plain = one_d();
    assert!((plain.eval(&[0.2]) - 2.0).abs() < 1e-15);
    let mut g = [f64::NAN];
    plain.gradient(&[0.4], &mut g);
    assert!((g[0] - slope_right).abs() < 1e-12);
    // A piecewise-linear table has no second derivative inside a segment.
    let d2 = d.partial(0);
    assert_eq!(d2.eval(&[0.2]), 0.0);
    d.gradient(&[0.2], &mut g);
    assert_eq!(g[0], 0.0);
    assert!(d.eval(&[f64::NAN]).is_nan());
}

/// y = u1 u2 on the grid {0, 1, 2} x {0, 10}: bilinear interpolation reproduces it exactly, so
/// dy/du1 = u2, dy/du2 = u1 and d2y/du1du2 = 1 inside (closed form), 0 where an argument is
/// clamped.
#[test]
fn two_d_partials_match_the_closed_form_of_a_bilinear_function() {
    let u1 = vec![0.0, 1.0, 2.0];
    let u2 = vec![0.0, 10.0];
    let y: Vec<f64> = u1.iter().flat_map(|a| u2.iter().map(move |b| a * b)).collect();
    let t = TableData::TwoD(Table2D::new(u1, u2, y).unwrap());
    let (d1, d2, d12) = (t.partial(0), t.partial(1), t.partial(0).partial(1));
    assert_eq!(t.partial(1).partial(0), d12, "the order of differentiation does not matter");
    for (a, b) in [(0.5, 3.0), (1.5, 7.0), (1.0, 5.0)] {
        assert!((d1.eval(&[a, b]) - b).abs() < 1e-12, "d/du1 at ({a}, {b})");
        assert!((d2.eval(&[a, b]) - a).abs() < 1e-12, "d/du2 at ({a}, {b})");
        assert!((d12.eval(&[a, b]) - 1.0).abs() < 1e-12, "d2/du1du2 at ({a}, {b})");
        // The gradient of a partial: second derivatives (d2/du1^2 = 0, the mixed one 1).
        let mut g = [f64::NAN; 2];
        d1.gradient(&[a, b], &mut g);
        assert_eq!(g[0], 0.0);
        assert!((g[1] - 1.0).abs() < 1e-12);
    }
    assert_eq!(d1.eval(&[3.0, 5.0]), 0.0, "u1 clamped above");
    assert_eq!(d12.eval(&[0.5, -1.0]), 0.0, "u2 clamped below");
    assert!((d2.eval(&[3.0, 5.0]) - 2.0).abs() < 1e-12, "u2 inside, u1 clamped at 2");
}
