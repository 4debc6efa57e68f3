//! Motion models `x_{t+1} = f(x_t, u_t)` and the built-in robots.

use crate::error::{ModelError, positive};
use nalgebra::{SMatrix, SVector};
use tlqg_ad::{Dual1, Scalar, jacobian2};

/// A discrete-time motion model `x_{t+1} = f(x_t, u_t) + w_t` with
/// `w_t ~ N(0, eps^2 G Sigma_w G^T)`.
///
/// `NX` and `NU` are the state and control sizes. Write [`step`](Self::step)
/// once, generic over the scalar: the library evaluates it on dual numbers
/// to get `A = df/dx`, `B = df/du` and the second derivatives it needs.
/// The dual passes whose derivatives are zero at a few probe points
/// (spread over magnitudes 1 to 100) are skipped from then on: a linear
/// model pays for its Jacobian only. A model defined piecewise, with
/// curvature only away from those points, should be checked with
/// `tlqg check` (or [`crate::check`]) at its own states.
///
/// ```
/// use tlqg_model::{Dynamics, linearize};
/// use tlqg_ad::Scalar;
/// use nalgebra::{SVector, Vector1};
///
/// /// A damped pendulum, x = (angle, rate), u = torque.
/// struct Pendulum { dt: f64 }
/// impl Dynamics<2, 1> for Pendulum {
///     fn step<D: Scalar>(&self, x: &SVector<D, 2>, u: &SVector<D, 1>) -> SVector<D, 2> {
///         let dt = self.dt;
///         SVector::from([x[0] + x[1] * dt, x[1] + (u[0] - x[0].sin() - x[1] * 0.1) * dt])
///     }
///     fn dt(&self) -> f64 { self.dt }
/// }
///
/// let (_, a, b) = linearize(&Pendulum { dt: 0.05 }, &SVector::from([0.0, 0.0]), &Vector1::new(0.0));
/// assert!((a[(1, 0)] + 0.05).abs() < 1e-15 && (b[(1, 0)] - 0.05).abs() < 1e-15);
/// ```
pub trait Dynamics<const NX: usize, const NU: usize> {
    /// The deterministic step `f(x, u)`.
    fn step<D: Scalar>(&self, x: &SVector<D, NX>, u: &SVector<D, NU>) -> SVector<D, NX>;

    /// The time step `dt` in seconds.
    fn dt(&self) -> f64;

    /// The noise input matrix `G` of the per-step process noise
    /// `Q = eps^2 G Sigma_w G^T`. Default: `sqrt(dt) I` (a Wiener process
    /// sampled every `dt`, as in problem.md).
    fn noise_input(&self) -> SMatrix<f64, NX, NX> {
        SMatrix::identity() * self.dt().sqrt()
    }

    /// The state indices of the planar position `(px, py)`, used by keep-out
    /// zones, position sensors and plots. Default: `(0, 1)` when `NX >= 2`.
    fn position_indices(&self) -> Option<(usize, usize)> {
        (NX >= 2).then_some((0, 1))
    }

    /// The state index of the heading angle, if the model has one (used by
    /// range-bearing sensors). Default: none.
    fn heading_index(&self) -> Option<usize> {
        None
    }

    /// Whether state component `i` is an angle (differences wrapped to
    /// `(-pi, pi]` when comparing states). Default: the heading only.
    fn is_angle(&self, i: usize) -> bool {
        self.heading_index() == Some(i)
    }

    /// Checks the model's parameters. Default: `dt` positive and finite.
    fn validate(&self) -> Result<(), ModelError> {
        positive(|| "dt".into(), self.dt())
    }

    /// A short name for messages and output files.
    fn name(&self) -> &str {
        "model"
    }

    /// An upper bound on how far the position can travel in `horizon` steps
    /// from `x0` with controls in the ball `|u| <= control_radius`, if the
    /// model knows one. The planner rejects a goal beyond it before solving.
    /// Default: unknown.
    fn max_travel(
        &self,
        _x0: &SVector<f64, NX>,
        _horizon: usize,
        _control_radius: f64,
    ) -> Option<f64> {
        None
    }
}

/// Value `f(x, u)`, `A = df/dx` and `B = df/du`, from one chunked dual pass
/// over `[x; u]` (exactly one pass when `NX + NU <= 8`).
#[allow(clippy::type_complexity)]
pub fn linearize<M: Dynamics<NX, NU> + ?Sized, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    jacobian2(
        |x: &SVector<Dual1, NX>, u: &SVector<Dual1, NU>| model.step(x, u),
        x,
        u,
    )
}

/// The unicycle of problem.md: `x = (px, py, theta)`, `u = (v, omega)`,
/// `f = (px + dt v cos theta, py + dt v sin theta, theta + dt omega)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unicycle {
    /// Time step (s).
    pub dt: f64,
}

impl Dynamics<3, 2> for Unicycle {
    fn step<D: Scalar>(&self, x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
        let (s, c) = x[2].sin_cos();
        let dt = self.dt;
        SVector::from([x[0] + u[0] * c * dt, x[1] + u[0] * s * dt, x[2] + u[1] * dt])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn heading_index(&self) -> Option<usize> {
        Some(2)
    }
    fn name(&self) -> &str {
        "unicycle"
    }
    /// The speed is at most `|u| <= r_u`, so the path is at most `K dt r_u` long.
    fn max_travel(
        &self,
        _x0: &SVector<f64, 3>,
        horizon: usize,
        control_radius: f64,
    ) -> Option<f64> {
        Some(horizon as f64 * self.dt * control_radius)
    }
}

/// A kinematic car (bicycle model) with the steering angle as a state:
/// `x = (px, py, theta, delta)`, `u = (v, steering rate)`,
/// `theta' = v tan(delta) / wheelbase`, `delta' = steering rate`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bicycle {
    /// Time step (s).
    pub dt: f64,
    /// Distance between the axles (m).
    pub wheelbase: f64,
}

impl Dynamics<4, 2> for Bicycle {
    fn step<D: Scalar>(&self, x: &SVector<D, 4>, u: &SVector<D, 2>) -> SVector<D, 4> {
        let (s, c) = x[2].sin_cos();
        let dt = self.dt;
        SVector::from([
            x[0] + u[0] * c * dt,
            x[1] + u[0] * s * dt,
            x[2] + u[0] * x[3].tan() * (dt / self.wheelbase),
            x[3] + u[1] * dt,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn heading_index(&self) -> Option<usize> {
        Some(2)
    }
    fn is_angle(&self, i: usize) -> bool {
        i == 2 || i == 3
    }
    fn validate(&self) -> Result<(), ModelError> {
        positive(|| "dt".into(), self.dt)?;
        positive(|| "wheelbase".into(), self.wheelbase)
    }
    fn name(&self) -> &str {
        "bicycle"
    }
    /// The speed is at most `|u| <= r_u`, so the path is at most `K dt r_u` long.
    fn max_travel(
        &self,
        _x0: &SVector<f64, 4>,
        horizon: usize,
        control_radius: f64,
    ) -> Option<f64> {
        Some(horizon as f64 * self.dt * control_radius)
    }
}

/// A planar point (single integrator): `x_{t+1} = x_t + dt u`, `x, u` in R^2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Time step (s).
    pub dt: f64,
}

impl Dynamics<2, 2> for Point {
    fn step<D: Scalar>(&self, x: &SVector<D, 2>, u: &SVector<D, 2>) -> SVector<D, 2> {
        x + u * D::from(self.dt)
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn name(&self) -> &str {
        "point"
    }
    /// The speed is at most `|u| <= r_u`, so the path is at most `K dt r_u` long.
    fn max_travel(
        &self,
        _x0: &SVector<f64, 2>,
        horizon: usize,
        control_radius: f64,
    ) -> Option<f64> {
        Some(horizon as f64 * self.dt * control_radius)
    }
}

/// A planar double integrator, linear: `x = (px, py, vx, vy)`, `u = (ax, ay)`,
/// `p += dt v + dt^2/2 a`, `v += dt a`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DoubleIntegrator {
    /// Time step (s).
    pub dt: f64,
}

impl DoubleIntegrator {
    /// The matrices `(A, B)` of `x_{t+1} = A x_t + B u_t`.
    pub fn matrices(&self) -> (SMatrix<f64, 4, 4>, SMatrix<f64, 4, 2>) {
        let dt = self.dt;
        let mut a = SMatrix::<f64, 4, 4>::identity();
        a[(0, 2)] = dt;
        a[(1, 3)] = dt;
        let mut b = SMatrix::<f64, 4, 2>::zeros();
        b[(0, 0)] = 0.5 * dt * dt;
        b[(1, 1)] = 0.5 * dt * dt;
        b[(2, 0)] = dt;
        b[(3, 1)] = dt;
        (a, b)
    }
}

impl Dynamics<4, 2> for DoubleIntegrator {
    fn step<D: Scalar>(&self, x: &SVector<D, 4>, u: &SVector<D, 2>) -> SVector<D, 4> {
        let dt = self.dt;
        let h = 0.5 * dt * dt;
        SVector::from([
            x[0] + x[2] * dt + u[0] * h,
            x[1] + x[3] * dt + u[1] * h,
            x[2] + u[0] * dt,
            x[3] + u[1] * dt,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn name(&self) -> &str {
        "double_integrator"
    }
    /// `p_K = p_0 + K dt v_0 + sum_t dt^2 (K - t - 1/2) a_t`, so the travel is at
    /// most `K dt |v_0| + r_u (K dt)^2 / 2`.
    fn max_travel(&self, x0: &SVector<f64, 4>, horizon: usize, control_radius: f64) -> Option<f64> {
        let kt = horizon as f64 * self.dt;
        Some(kt * x0[2].hypot(x0[3]) + 0.5 * control_radius * kt * kt)
    }
}
