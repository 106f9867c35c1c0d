//! Integration settings and the error-weighted norm they define.

use crate::error::FailureKind;

/// How the step size is chosen.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum StepControl {
    /// Constant step `h` (shortened only to land on events and `t_stop`);
    /// no error test.
    Fixed {
        /// Step size, > 0.
        h: f64,
    },
    /// Step size adapted to keep the estimated local error within
    /// `rtol`/`atol` (see [`Options`]).
    Adaptive {
        /// First step; `None` picks `min(10⁻³ (t_stop − t_start), 0.5 / ‖z'₀‖)`.
        h_init: Option<f64>,
        /// Smallest step before [`FailureKind::StepSizeUnderflow`]; the
        /// effective floor is never below `100 ε |t|`.
        h_min: f64,
        /// Largest step.
        h_max: f64,
    },
}

/// The linear solver of IDA's Newton iterations (the iteration matrix
/// `∂F/∂z + cj ∂F/∂z'`). Backward Euler chooses its own LU by the rule of
/// `Automatic` (sparse from 40 unknowns when the problem states a pattern).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum LinearSolver {
    /// Sparse when the problem states its Jacobian pattern
    /// ([`DaeProblem::jacobian_pattern`](crate::DaeProblem::jacobian_pattern))
    /// and an analytic Jacobian, has at least 40 unknowns and at most 15 % of
    /// the matrix structurally nonzero; dense otherwise.
    #[default]
    Automatic,
    /// SUNDIALS' dense LU (with IDA's difference quotients when the problem
    /// has no analytic Jacobian).
    Dense,
    /// faer's sparse LU over the problem's pattern, at any size; the problem
    /// must state the pattern and an analytic Jacobian, otherwise
    /// [`FailureKind::InvalidInput`].
    Sparse,
}

/// Settings of [`simulate`](crate::simulate) and
/// [`BackwardEuler`](crate::BackwardEuler). Integration runs forward only.
///
/// Tolerances define the weighted RMS norm used by the error test, the
/// Newton convergence test and the initialization:
///
/// ```text
///     ‖v‖ = sqrt( (1/n) Σ_i (v_i w_i)² ),   w_i = 1 / (rtol |z_i| + atol)
/// ```
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Options {
    /// Start time.
    pub t_start: f64,
    /// End time, > `t_start`.
    pub t_stop: f64,
    /// Relative tolerance, ≥ 0.
    pub rtol: f64,
    /// Absolute tolerance, > 0.
    pub atol: f64,
    /// Step-size selection.
    pub step: StepControl,
    /// Limit on accepted steps ([`FailureKind::TooManySteps`]).
    pub max_steps: usize,
    /// Newton iterations per attempt before the attempt fails.
    pub max_newton_iterations: usize,
    /// Consecutive failed attempts of one step before giving up.
    pub max_step_failures: usize,
    /// Events allowed at one instant before [`FailureKind::EventChattering`].
    pub max_event_iterations: usize,
    /// Leave the algebraic variables out of the local error test (IDA's
    /// `IDASetSuppressAlg`): their accuracy then follows from the states',
    /// as for an index-1 system it does. Off by default: the test on `y` also
    /// catches a system that becomes singular and lets `y` drift.
    pub suppress_algebraic_error: bool,
    /// IDA's linear solver (see [`LinearSolver`]); the other backends ignore it.
    pub linear_solver: LinearSolver,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            t_start: 0.0,
            t_stop: 1.0,
            rtol: 1e-6,
            atol: 1e-8,
            step: StepControl::Adaptive {
                h_init: None,
                h_min: 0.0,
                h_max: f64::INFINITY,
            },
            max_steps: 10_000_000,
            max_newton_iterations: 4,
            max_step_failures: 10,
            max_event_iterations: 20,
            suppress_algebraic_error: false,
            linear_solver: LinearSolver::Automatic,
        }
    }
}

impl Options {
    /// Checks ranges; every later computation relies on them.
    pub(crate) fn validate(&self) -> Result<(), FailureKind> {
        let bad = |ok: bool, what| {
            if ok {
                Ok(())
            } else {
                Err(FailureKind::InvalidInput(what))
            }
        };
        bad(
            self.t_start.is_finite() && self.t_stop.is_finite(),
            "t_start and t_stop must be finite",
        )?;
        bad(self.t_stop > self.t_start, "t_stop must be after t_start")?;
        bad(
            self.rtol >= 0.0 && self.rtol.is_finite(),
            "rtol must be finite and >= 0",
        )?;
        bad(
            self.atol > 0.0 && self.atol.is_finite(),
            "atol must be finite and > 0",
        )?;
        bad(
            self.max_newton_iterations > 0,
            "max_newton_iterations must be > 0",
        )?;
        bad(self.max_step_failures > 0, "max_step_failures must be > 0")?;
        match self.step {
            StepControl::Fixed { h } => bad(
                h > 0.0 && h.is_finite(),
                "fixed step must be finite and > 0",
            ),
            StepControl::Adaptive {
                h_init,
                h_min,
                h_max,
            } => {
                bad(
                    h_init.is_none_or(|h| h > 0.0 && h.is_finite()),
                    "h_init must be finite and > 0",
                )?;
                bad(
                    h_min >= 0.0 && h_min.is_finite(),
                    "h_min must be finite and >= 0",
                )?;
                bad(h_max > h_min, "h_max must exceed h_min")
            }
        }
    }

    /// Error weights `w_i = 1 / (rtol |z_i| + atol nominal_i)` into `w`: the
    /// absolute tolerance scaled by each component's nominal size
    /// ([`DaeProblem::nominal`](crate::DaeProblem::nominal)), so that `atol`
    /// means the same for a pressure of 10⁷ Pa and a flow of 10⁻⁴ m³/s.
    pub(crate) fn weights(&self, z: &[f64], nominal: &[f64], w: &mut [f64]) {
        for ((w, z), nominal) in w.iter_mut().zip(z).zip(nominal) {
            *w = 1.0 / (self.rtol * z.abs() + self.atol * nominal);
        }
    }
}

/// Weighted RMS norm `‖v‖` and the index of the largest weighted entry.
pub(crate) fn wrms(v: &[f64], w: &[f64]) -> (f64, usize) {
    (wrms_norm(v, w), largest_weighted(v, w))
}

/// The norm of [`wrms`] alone, for the hot loops (Newton iterations): the squares summed in four
/// lanes, which the compiler vectorizes, without the search for the largest component.
pub(crate) fn wrms_norm(v: &[f64], w: &[f64]) -> f64 {
    let n = v.len().min(w.len());
    let (v, w) = (&v[..n], &w[..n]);
    let mut lanes = [0.0f64; 4];
    let (vc, wc) = (v.chunks_exact(4), w.chunks_exact(4));
    let mut sum = 0.0;
    for (a, b) in vc.remainder().iter().zip(wc.remainder()) {
        sum += (a * b) * (a * b);
    }
    for (a, b) in vc.zip(wc) {
        for k in 0..4 {
            let x = a[k] * b[k];
            lanes[k] += x * x;
        }
    }
    sum += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
    (sum / v.len().max(1) as f64).sqrt()
}

/// The component with the largest weighted size `|v_i w_i|` (the last NaN if there is one),
/// which errors name.
pub(crate) fn largest_weighted(v: &[f64], w: &[f64]) -> usize {
    let (mut imax, mut vmax) = (0, -1.0);
    for (i, (v, w)) in v.iter().zip(w).enumerate() {
        let x = (v * w).abs();
        if x > vmax || x.is_nan() {
            (imax, vmax) = (i, x);
        }
    }
    imax
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-lane sum agrees with the plain one to rounding, for lengths with and without a
    /// remainder; a NaN makes the norm NaN and is the component named.
    #[test]
    fn wrms_norm_is_the_weighted_rms() {
        for n in [0, 1, 3, 4, 7, 64, 101] {
            let v: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() * 1e3).collect();
            let w: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + i as f64)).collect();
            let plain = (v.iter().zip(&w).map(|(a, b)| (a * b) * (a * b)).sum::<f64>() / n.max(1) as f64).sqrt();
            let fast = wrms_norm(&v, &w);
            assert!((fast - plain).abs() <= 4.0 * f64::EPSILON * plain, "n = {n}: {fast} vs {plain}");
        }
        let (v, w) = ([1.0, f64::NAN, 3.0, 100.0, 2.0], [1.0; 5]);
        assert!(wrms_norm(&v, &w).is_nan());
        let (norm, worst) = wrms(&v, &w);
        assert!(norm.is_nan() && worst == 1, "{norm} {worst}");
        assert_eq!(largest_weighted(&[1.0, -5.0, 3.0], &[1.0, 1.0, 2.0]), 2, "|v w| = 1, 5, 6");
    }
}
