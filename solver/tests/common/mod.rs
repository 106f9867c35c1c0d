//! Hand-written test problems, shared by the integration tests and the
//! benchmarks (which include this file by path).
#![allow(dead_code)] // each includer uses a subset

use faer::MatMut;
use hyb_solver::{DaeProblem, Dims, Direction, EventKind, EventOutcome, HybridProblem};

/// `x' = −k x`, `x(0) = x0`: `x(t) = x0 e^{−kt}`. Jacobian by differences.
pub struct Decay {
    pub k: f64,
    pub x0: f64,
}

impl DaeProblem for Decay {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.x0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + self.k * z[0];
    }
}
impl HybridProblem for Decay {}

/// Spring–mass as a DAE, `z = [x, v, f]`:
/// `x' = v`, `m v' = f`, `0 = f + k x`, `x(0) = x0`, `v(0) = 0`:
/// `x = x0 cos(ωt)`, `ω = √(k/m)`. Root `g = x` marks the quarter periods.
/// Analytic Jacobian.
pub struct Oscillator {
    pub m: f64,
    pub k: f64,
    pub x0: f64,
}

impl Oscillator {
    pub fn energy(&self, z: &[f64]) -> f64 {
        0.5 * self.m * z[1] * z[1] + 0.5 * self.k * z[0] * z[0]
    }
}

impl DaeProblem for Oscillator {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 2,
            n_algebraic: 1,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.x0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - z[1];
        res[1] = self.m * zp[1] - z[2];
        res[2] = z[2] + self.k * z[0];
    }
    fn jacobian(
        &mut self,
        _t: f64,
        _z: &[f64],
        _zp: &[f64],
        cj: f64,
        mut jac: MatMut<'_, f64>,
    ) -> bool {
        jac[(0, 0)] = cj;
        jac[(0, 1)] = -1.0;
        jac[(1, 1)] = self.m * cj;
        jac[(1, 2)] = -1.0;
        jac[(2, 0)] = self.k;
        jac[(2, 2)] = 1.0;
        true
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = z[0];
    }
}
impl HybridProblem for Oscillator {}

/// Ball `h' = v`, `v' = −g`, from `(h0, 0)`; root `h`; on a falling crossing
/// `reinit(v, −e v)`. Terminates after `max_bounces` bounces.
pub struct BouncingBall {
    pub g: f64,
    pub e: f64,
    pub h0: f64,
    pub max_bounces: usize,
    pub bounces: Vec<f64>,
}

impl BouncingBall {
    pub fn new(e: f64, max_bounces: usize) -> Self {
        Self {
            g: 9.81,
            e,
            h0: 1.0,
            max_bounces,
            bounces: Vec::new(),
        }
    }

    /// Closed-form times of the first `n` impacts: `t1 = √(2 h0/g)`,
    /// `v1 = g t1`, `t_{k+1} = t_k + 2 e^k v1 / g`.
    pub fn exact_impacts(&self, n: usize) -> Vec<f64> {
        let t1 = (2.0 * self.h0 / self.g).sqrt();
        let v1 = self.g * t1;
        let mut exact = vec![t1];
        for k in 1..n {
            exact.push(exact[k - 1] + 2.0 * self.e.powi(k as i32) * v1 / self.g);
        }
        exact
    }
}

impl DaeProblem for BouncingBall {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 2,
            n_algebraic: 0,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.h0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - z[1];
        res[1] = zp[1] + self.g;
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = z[0];
    }
}

impl HybridProblem for BouncingBall {
    fn handle_event(&mut self, t: f64, event: EventKind, z: &mut [f64]) -> EventOutcome {
        if event == EventKind::Initial {
            return EventOutcome::Continue;
        }
        // `when h < 0`: only the falling crossing is an impact; the rising one
        // right after (the ball restarts marginally below 0) is not.
        if event
            != (EventKind::Root {
                index: 0,
                direction: Direction::Falling,
            })
        {
            return EventOutcome::Continue;
        }
        self.bounces.push(t);
        if self.bounces.len() >= self.max_bounces {
            return EventOutcome::Terminate;
        }
        z[1] *= -self.e;
        EventOutcome::Reinitialize
    }
}

/// A discrete counter sampled every `period` s drives a continuous state:
/// `x' = s`, `s := s + 1` at `t = k·period`, `k ≥ 1`. Exact:
/// `x(k·period) = period · k(k−1)/2`.
pub struct SampledCounter {
    pub period: f64,
    pub samples: usize,
    pub event_times: Vec<f64>,
}

impl SampledCounter {
    pub fn new(period: f64) -> Self {
        Self {
            period,
            samples: 0,
            event_times: Vec::new(),
        }
    }
}

impl DaeProblem for SampledCounter {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - self.samples as f64;
    }
}

impl HybridProblem for SampledCounter {
    fn handle_event(&mut self, t: f64, event: EventKind, _z: &mut [f64]) -> EventOutcome {
        if event == EventKind::Initial {
            return EventOutcome::Continue;
        }
        assert_eq!(event, EventKind::Time);
        self.samples += 1;
        self.event_times.push(t);
        EventOutcome::Reinitialize
    }
    fn next_time_event(&self, _t: f64) -> Option<f64> {
        Some((self.samples + 1) as f64 * self.period)
    }
}

/// Index-1 DAE with an algebraic loop, `z = [x, y]`:
/// `x' = −y`, `0 = y + sin(y) − x`, `x(0) = x0`, guess `y = y_guess`.
/// Eliminating `x`: `y' = −y / (1 + cos y)`.
pub struct AlgebraicLoop {
    pub x0: f64,
    pub y_guess: f64,
}

impl DaeProblem for AlgebraicLoop {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.x0;
        z[1] = self.y_guess;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + z[1];
        res[1] = z[1] + z[1].sin() - z[0];
    }
}
impl HybridProblem for AlgebraicLoop {}

impl AlgebraicLoop {
    /// Reference `y(t)` from `y(0) = y0`: RK4 with h = 1e-3 on
    /// `y' = −y/(1 + cos y)` (error ~1e-12); `t` a multiple of h.
    pub fn reference_y(y0: f64, t: f64) -> f64 {
        let f = |y: f64| -y / (1.0 + y.cos());
        let h = 1e-3;
        let mut y = y0;
        for _ in 0..(t / h).round() as usize {
            let k1 = f(y);
            let k2 = f(y + 0.5 * h * k1);
            let k3 = f(y + 0.5 * h * k2);
            let k4 = f(y + h * k3);
            y += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        y
    }
}

/// `x' = 1` with root `g = x − a`, `a = 1/2` at first; each event moves the
/// threshold `a` past `x` against the crossing, so the handler's own change
/// re-triggers the root at once (`when x > a then a := x ± 0.1`).
pub struct Toggle {
    pub a: f64,
}
impl DaeProblem for Toggle {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0;
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = z[0] - self.a;
    }
}
impl HybridProblem for Toggle {
    fn handle_event(&mut self, _t: f64, event: EventKind, z: &mut [f64]) -> EventOutcome {
        if event == EventKind::Initial {
            return EventOutcome::Continue;
        }
        let rising = event
            == (EventKind::Root {
                index: 0,
                direction: Direction::Rising,
            });
        self.a = if rising { z[0] + 0.1 } else { z[0] - 0.1 };
        EventOutcome::Reinitialize
    }
}

/// `x' = 1`, `0 = atan(y) − 2`: no real `y` (atan < π/2).
pub struct NoSolution;
impl DaeProblem for NoSolution {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0;
        res[1] = z[1].atan() - 2.0;
    }
}
impl HybridProblem for NoSolution {}

/// `x' = −x`, `0 = y − x` for `t < t_singular`, then `0 = x − 1`: from then
/// on `y` appears nowhere, so the matrix is singular in column 1.
pub struct LosesEquation {
    pub t_singular: f64,
}
impl DaeProblem for LosesEquation {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = 1.0;
    }
    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + z[0];
        res[1] = if t < self.t_singular {
            z[1] - z[0]
        } else {
            z[0] - 1.0
        };
    }
}
impl HybridProblem for LosesEquation {}

/// `x' = −√(0.7 − t)`: NaN once t > 0.7.
pub struct NanAfter;
impl DaeProblem for NanAfter {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + (0.7 - t).sqrt();
    }
}
impl HybridProblem for NanAfter {}

/// `x' = 1/(1 − t)`: `x = −ln(1 − t)` blows up at t = 1.
pub struct BlowUp;
impl DaeProblem for BlowUp {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0 / (1.0 - t);
    }
}
impl HybridProblem for BlowUp {}

/// Announces a time event at the current time: never later.
pub struct StuckClock;
impl DaeProblem for StuckClock {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0];
    }
}
impl HybridProblem for StuckClock {
    fn next_time_event(&self, t: f64) -> Option<f64> {
        Some(t)
    }
}

/// Spring–mass with a steep algebraic unknown and a root that changes nothing,
/// `z = [x, v, y]`: `x' = v`, `m v' = −k x`, `0 = y − e^{a x}`, from `(x0, 0)`:
/// `x = x0 cos(ωt)`, `v = −x0 ω sin(ωt)`, `y = e^{a x}`, `ω = √(k/m)`; root
/// `g = x − x0/5`, whose events continue unchanged. At a root the integrator
/// restarts from the step's linear interpolant, where `y` is off `e^{a x}` by
/// about `h² y''/8`; `y''/y ≈ a² x'²` is far above `x''/x`. With `y` tested
/// unscaled, its curvature set the step (14693 steps at tolerance 1e-6, 2607
/// with the estimate scaled by `h`, where x is 6.6e-3 off instead of 2.8e-3); it did
/// not make the step collapse, as the models' algebraic unknowns did.
/// Analytic Jacobian; every component in the error test (the default mask).
pub struct SteepAlgebraic {
    pub m: f64,
    pub k: f64,
    pub x0: f64,
    pub a: f64,
}

impl SteepAlgebraic {
    pub fn omega(&self) -> f64 {
        (self.k / self.m).sqrt()
    }
    /// The closed form `[x, v, y]` at `t`.
    pub fn exact(&self, t: f64) -> [f64; 3] {
        let w = self.omega();
        let (s, c) = (w * t).sin_cos();
        [self.x0 * c, -self.x0 * w * s, (self.a * self.x0 * c).exp()]
    }
}

impl DaeProblem for SteepAlgebraic {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 2,
            n_algebraic: 1,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = self.x0;
    }
    fn residual(&mut self, _t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - z[1];
        res[1] = self.m * zp[1] + self.k * z[0];
        res[2] = z[2] - (self.a * z[0]).exp();
    }
    fn jacobian(
        &mut self,
        _t: f64,
        z: &[f64],
        _zp: &[f64],
        cj: f64,
        mut jac: MatMut<'_, f64>,
    ) -> bool {
        jac[(0, 0)] = cj;
        jac[(0, 1)] = -1.0;
        jac[(1, 0)] = self.k;
        jac[(1, 1)] = self.m * cj;
        jac[(2, 0)] = -self.a * (self.a * z[0]).exp();
        jac[(2, 2)] = 1.0;
        true
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = z[0] - 0.2 * self.x0;
    }
}
impl HybridProblem for SteepAlgebraic {}

/// An algebraic unknown that follows an input with a jump no event marks,
/// `z = [x, y]`: `x' = −x`, `0 = atan(k (y − s(t)))`, `s = 0` before `t_jump`,
/// `s = s1` from it, `x(0) = 1`: `y = s(t)`. For `k |s1| ≫ 1` Newton's method from
/// a predictor on the other side of the jump diverges (`atan` is flat there: the
/// fresh-matrix correction overshoots by `(1 + k² s1²)/k`), whatever the step:
/// only a damped iteration solves the step that crosses `t_jump`. Analytic Jacobian.
pub struct JumpingInput {
    pub k: f64,
    pub s1: f64,
    pub t_jump: f64,
}

impl JumpingInput {
    fn s(&self, t: f64) -> f64 {
        if t < self.t_jump {
            0.0
        } else {
            self.s1
        }
    }
}

impl DaeProblem for JumpingInput {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 1,
            n_roots: 0,
        }
    }
    fn initial_values(&mut self, _t: f64, z: &mut [f64], _zp: &mut [f64]) {
        z[0] = 1.0;
    }
    fn residual(&mut self, t: f64, z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] + z[0];
        res[1] = (self.k * (z[1] - self.s(t))).atan();
    }
    fn jacobian(
        &mut self,
        t: f64,
        z: &[f64],
        _zp: &[f64],
        cj: f64,
        mut jac: MatMut<'_, f64>,
    ) -> bool {
        let u = self.k * (z[1] - self.s(t));
        jac[(0, 0)] = cj + 1.0;
        jac[(1, 1)] = self.k / (1.0 + u * u);
        true
    }
}
impl HybridProblem for JumpingInput {}

/// `x' = 1` with root function `g = ln(0.5 − x)`: NaN once x > 0.5.
pub struct BadRoot;
impl DaeProblem for BadRoot {
    fn dims(&self) -> Dims {
        Dims {
            n_states: 1,
            n_algebraic: 0,
            n_roots: 1,
        }
    }
    fn initial_values(&mut self, _t: f64, _z: &mut [f64], _zp: &mut [f64]) {}
    fn residual(&mut self, _t: f64, _z: &[f64], zp: &[f64], res: &mut [f64]) {
        res[0] = zp[0] - 1.0;
    }
    fn roots(&mut self, _t: f64, z: &[f64], _zp: &[f64], g: &mut [f64]) {
        g[0] = (0.5 - z[0]).ln();
    }
}
impl HybridProblem for BadRoot {}
