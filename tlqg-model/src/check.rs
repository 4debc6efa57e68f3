//! Finite-difference checks of every derivative the planner takes of a
//! model, for the built-in models and for yours.
//!
//! ```
//! use tlqg_model::{check, Unicycle};
//! use nalgebra::{Vector2, Vector3};
//! let summary = check::dynamics(&Unicycle { dt: 0.1 }, &Vector3::new(1.0, 2.0, 0.3),
//!                               &Vector2::new(0.5, -0.2), &Default::default());
//! summary.ensure(1e-6).unwrap();
//! ```

use crate::belief::{BeliefModel, CovarianceGradient};
use crate::cost::Cost;
use crate::dynamics::Dynamics;
use crate::error::ModelError;
use crate::sensor::Observation;
use crate::sym::{sym_len, unpack};
use nalgebra::{DMatrix, SMatrix, SVector};
use std::fmt;
use tlqg_ad::{
    FdError, FdOptions, FdReport, HessianWorkspace, JacobianWorkspace, Scalar, VectorFunction,
    fd_jacobian, jacobian, second_derivatives,
};

/// One compared derivative.
#[derive(Clone, Debug, PartialEq)]
pub struct DerivativeCheck {
    /// What was compared, e.g. `"dynamics Jacobian [A B]"`.
    pub what: String,
    /// The comparison, or why it could not be made.
    pub report: Result<FdReport, FdError>,
}

/// Every derivative compared by one check.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CheckSummary(pub Vec<DerivativeCheck>);

/// A derivative that failed its check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what}: {source}")]
pub struct CheckFailure {
    /// The derivative.
    pub what: String,
    /// How it failed.
    #[source]
    pub source: FdError,
}

impl CheckSummary {
    /// `Ok` when every derivative agrees with finite differences to `tol`
    /// (scaled error, see [`FdReport`]).
    pub fn ensure(&self, tol: f64) -> Result<(), CheckFailure> {
        for c in &self.0 {
            let r = c.report.clone().and_then(|r| r.ensure(tol));
            if let Err(source) = r {
                return Err(CheckFailure {
                    what: c.what.clone(),
                    source,
                });
            }
        }
        Ok(())
    }

    /// The largest scaled error over all compared derivatives.
    pub fn max_scaled_err(&self) -> f64 {
        self.0
            .iter()
            .map(|c| {
                c.report
                    .as_ref()
                    .map_or(f64::INFINITY, |r| r.max_scaled_err)
            })
            .fold(0.0, f64::max)
    }

    fn push(&mut self, what: impl Into<String>, exact: &DMatrix<f64>, numeric: &DMatrix<f64>) {
        self.0.push(DerivativeCheck {
            what: what.into(),
            report: FdReport::compare(exact, numeric),
        });
    }
}

impl fmt::Display for CheckSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in &self.0 {
            match &c.report {
                Ok(r) => writeln!(f, "{:<44} {r}", c.what)?,
                Err(e) => writeln!(f, "{:<44} {e}", c.what)?,
            }
        }
        Ok(())
    }
}

/// Exact first and second derivatives of a vector function against central
/// differences: the Jacobian against differences of the value, and the
/// per-output Hessians (stacked) against differences of the exact Jacobian.
pub fn vector_function<F: VectorFunction + ?Sized>(
    name: &str,
    f: &F,
    x: &[f64],
    opts: &FdOptions,
) -> CheckSummary {
    let (n, m) = (f.n_in(), f.n_out());
    let mut out = CheckSummary::default();
    let mut val = vec![0.0; m];
    let mut jac = DMatrix::zeros(m, n);
    let mut ws = JacobianWorkspace::new();
    jacobian(f, x, &mut val, &mut jac, &mut ws);
    let fd = fd_jacobian(|x, y| f.eval::<f64>(x, y), x, m, opts);
    out.push(format!("{name}: Jacobian"), &jac, &fd);

    let mut hess = vec![DMatrix::zeros(n, n); m];
    let mut jac2 = DMatrix::zeros(m, n);
    second_derivatives(
        f,
        x,
        &mut val,
        &mut jac2,
        &mut hess,
        &mut HessianWorkspace::new(),
    );
    out.push(
        format!("{name}: Jacobian from second-order pass"),
        &jac2,
        &jac,
    );
    let stacked = DMatrix::from_fn(m * n, n, |r, c| hess[r / n][(r % n, c)]);
    let fd2 = fd_jacobian(
        |x, y| {
            let (mut v, mut j) = (vec![0.0; m], DMatrix::zeros(m, n));
            jacobian(f, x, &mut v, &mut j, &mut JacobianWorkspace::new());
            for i in 0..m {
                for k in 0..n {
                    y[i * n + k] = j[(i, k)];
                }
            }
        },
        x,
        m * n,
        opts,
    );
    out.push(format!("{name}: second derivatives"), &stacked, &fd2);
    out
}

/// `f(x, u)` as a [`VectorFunction`] of `[x; u]`.
pub struct DynamicsFn<'a, M, const NX: usize, const NU: usize>(pub &'a M);

impl<M: Dynamics<NX, NU>, const NX: usize, const NU: usize> VectorFunction
    for DynamicsFn<'_, M, NX, NU>
{
    fn n_in(&self) -> usize {
        NX + NU
    }
    fn n_out(&self) -> usize {
        NX
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let x = SVector::<D, NX>::from_fn(|i, _| w[i]);
        let u = SVector::<D, NU>::from_fn(|i, _| w[NX + i]);
        y.copy_from_slice(self.0.step(&x, &u).as_slice());
    }
}

/// `(h(x), Sigma_v(x) diagonal)` as a [`VectorFunction`] of `x`.
pub struct SensorFn<'a, S, const NX: usize>(pub &'a S);

impl<S: Observation<NX>, const NX: usize> VectorFunction for SensorFn<'_, S, NX> {
    fn n_in(&self) -> usize {
        NX
    }
    fn n_out(&self) -> usize {
        2 * self.0.nz()
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let x = SVector::<D, NX>::from_fn(|i, _| w[i]);
        let nz = self.0.nz();
        for i in 0..nz {
            y[i] = self.0.measure(i, &x);
            y[nz + i] = self.0.noise_var(i, &x);
        }
    }
}

/// A stage cost as a [`VectorFunction`] of `[x_t; P+_t (packed); u_{t-1}]`.
pub struct StageCostFn<'a, C, const NX: usize, const NU: usize> {
    /// The cost.
    pub cost: &'a C,
    /// The stage `t`.
    pub t: usize,
}

impl<C: Cost<NX, NU>, const NX: usize, const NU: usize> VectorFunction
    for StageCostFn<'_, C, NX, NU>
{
    fn n_in(&self) -> usize {
        NX + sym_len(NX) + NU
    }
    fn n_out(&self) -> usize {
        1
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let (x, p, u) = cost_inputs::<D, NX, NU>(w);
        y[0] = self.cost.stage(self.t, &x, &p, &u);
    }
}

/// `(x, P, u)` from a cost's input `[x; P (packed); u]`.
fn cost_inputs<D: Scalar, const NX: usize, const NU: usize>(
    w: &[D],
) -> (SVector<D, NX>, SMatrix<D, NX, NX>, SVector<D, NU>) {
    let m = sym_len(NX);
    (
        SVector::from_fn(|i, _| w[i]),
        unpack(&w[NX..NX + m]),
        SVector::from_fn(|i, _| w[NX + m + i]),
    )
}

/// Checks `A`, `B` and the second derivatives of `f` at `(x, u)`.
pub fn dynamics<M: Dynamics<NX, NU>, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    opts: &FdOptions,
) -> CheckSummary {
    let w: Vec<f64> = x.iter().chain(u.iter()).copied().collect();
    let mut s = vector_function("dynamics", &DynamicsFn::<M, NX, NU>(model), &w, opts);
    // The one-pass linearisation the planner uses.
    let (_, a, b) = crate::linearize(model, x, u);
    let ab = DMatrix::from_fn(
        NX,
        NX + NU,
        |i, j| if j < NX { a[(i, j)] } else { b[(i, j - NX)] },
    );
    let fd = fd_jacobian(
        |w, y| DynamicsFn::<M, NX, NU>(model).eval::<f64>(w, y),
        &w,
        NX,
        opts,
    );
    s.push("dynamics: [A B] from linearize", &ab, &fd);
    s
}

/// Checks `H`, the gradient of the noise variances and the second
/// derivatives of `h` at `x`.
pub fn sensor<S: Observation<NX>, const NX: usize>(
    sensor: &S,
    x: &SVector<f64, NX>,
    opts: &FdOptions,
) -> CheckSummary {
    let mut s = vector_function("sensor", &SensorFn::<S, NX>(sensor), x.as_slice(), opts);
    let (_, h, _) = crate::linearize_sensor(sensor, x);
    let nz = sensor.nz();
    let fd = fd_jacobian(
        |w, y| SensorFn::<S, NX>(sensor).eval::<f64>(w, y),
        x.as_slice(),
        2 * nz,
        opts,
    );
    s.push(
        "sensor: H from linearize_sensor",
        &h,
        &fd.rows(0, nz).into_owned(),
    );
    s
}

/// Checks the covariance step's Jacobian and second derivatives with respect
/// to the packed stage vector `w = [x_{t-1}; u_{t-1}; P+_{t-1}; x_t]`
/// against finite differences; the planner's Hessian of a weighted sum of
/// its outputs ([`BeliefModel::covariance_step_hessian`]) against the
/// second-order forward pass and against differences of the reverse-sweep
/// gradient; and the planner's first derivatives (the step with lifted
/// inner derivatives, [`BeliefModel::covariance_step_lifted`]) against the
/// nested-dual value and Jacobian.
pub fn covariance_step<M, S, const NX: usize, const NU: usize>(
    model: &BeliefModel<M, S, NX, NU>,
    w: &[f64],
    opts: &FdOptions,
) -> CheckSummary
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    let mut out = vector_function("covariance step", &model.covariance_step_fn(), w, opts);
    // The Hessian the planner uses (forward over the reverse sweep, with
    // the model's derivatives lifted from f64) for a fixed weighting of
    // the packed outputs, against the second-order forward pass and
    // against differences of the gradient of the reverse sweep.
    let (n, m) = (w.len(), sym_len(NX));
    let lambda: Vec<f64> = (0..m).map(|i| 1.0 - 0.37 * i as f64).collect();
    let (mut grad, mut hess) = (vec![0.0; n], DMatrix::zeros(n, n));
    model.covariance_step_hessian(
        w,
        &lambda,
        &mut grad,
        &mut hess,
        &mut JacobianWorkspace::new(),
    );
    let f = model.covariance_step_fn();
    let (mut val, mut jac) = (vec![0.0; m], DMatrix::zeros(m, n));
    let mut h2 = DMatrix::zeros(n, n);
    tlqg_ad::hessian_weighted(
        &f,
        w,
        &lambda,
        &mut val,
        &mut jac,
        &mut h2,
        &mut HessianWorkspace::new(),
    );
    let jtl = jac.transpose() * nalgebra::DVector::from_column_slice(&lambda);
    out.push(
        "covariance step: reverse-sweep gradient",
        &DMatrix::from_column_slice(n, 1, &grad),
        &DMatrix::from_column_slice(n, 1, jtl.as_slice()),
    );
    out.push("covariance step: Hessian (lifted) vs forward", &hess, &h2);
    // The planner's first derivatives: the step with its inner derivatives
    // lifted from `f64` (`covariance_step_lifted`), differentiated by
    // first-order duals, against the nested-dual Jacobian.
    let taylor = model.stage_taylor(w);
    let lifted = model.covariance_step_lifted_fn(&taylor);
    let (mut lval, mut ljac) = (vec![0.0; m], DMatrix::zeros(m, n));
    jacobian(
        &lifted,
        w,
        &mut lval,
        &mut ljac,
        &mut JacobianWorkspace::new(),
    );
    out.push(
        "covariance step: value (lifted)",
        &DMatrix::from_column_slice(m, 1, &lval),
        &DMatrix::from_column_slice(m, 1, &val),
    );
    out.push("covariance step: Jacobian (lifted) vs nested", &ljac, &jac);
    // That pass kept its forward sweeps in `taylor`; the Hessian's
    // reverse sweeps start from them.
    let (mut rgrad, mut rhess) = (vec![0.0; n], DMatrix::zeros(n, n));
    model.covariance_step_hessian_at(
        &taylor,
        &lambda,
        &mut rgrad,
        &mut rhess,
        &mut JacobianWorkspace::new(),
    );
    out.push(
        "covariance step: Hessian on the recorded sweeps",
        &rhess,
        &hess,
    );
    let g = CovarianceGradient {
        model,
        lambda: &lambda,
    };
    let fd = fd_jacobian(|x, y| g.eval::<f64>(x, y), w, n, opts);
    out.push("covariance step: Hessian (lifted)", &hess, &fd);
    // The planner's structured derivatives: the P+_{t-1} blocks in closed
    // form, the rest by dual passes in the other directions only.
    let fresh = model.stage_taylor(w);
    let (mut sval, mut sjac) = (vec![0.0; m], DMatrix::zeros(m, n));
    let mut ws = JacobianWorkspace::new();
    model.covariance_step_jacobian_structured(&fresh, &mut sval, &mut sjac, &mut ws);
    out.push(
        "covariance step: Jacobian (structured) vs nested",
        &sjac,
        &jac,
    );
    let blocks = model.prior_blocks(&fresh);
    let (mut sgrad, mut shess) = (vec![0.0; n], DMatrix::zeros(n, n));
    model.covariance_step_hessian_structured(
        &fresh, &blocks, &lambda, &mut sgrad, &mut shess, &mut ws,
    );
    out.push(
        "covariance step: Hessian (structured) vs lifted",
        &shess,
        &hess,
    );
    out.push("covariance step: Hessian (structured)", &shess, &fd);
    out
}

/// Checks a stage cost's gradient and Hessian at `[x_t; P+_t (packed); u_{t-1}]`.
pub fn stage_cost<C: Cost<NX, NU>, const NX: usize, const NU: usize>(
    cost: &C,
    t: usize,
    w: &[f64],
    opts: &FdOptions,
) -> CheckSummary {
    vector_function("stage cost", &StageCostFn::<C, NX, NU> { cost, t }, w, opts)
}

/// A cost's stage `t` (with the terminal cost when `terminal`) over
/// `[x; P (packed); u]`, for [`covariance_affine`].
struct CostWithTerminal<'a, C, const NX: usize, const NU: usize> {
    cost: &'a C,
    t: usize,
    terminal: bool,
}

impl<C: Cost<NX, NU>, const NX: usize, const NU: usize> VectorFunction
    for CostWithTerminal<'_, C, NX, NU>
{
    fn n_in(&self) -> usize {
        NX + sym_len(NX) + NU
    }
    fn n_out(&self) -> usize {
        1
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let (x, p, u) = cost_inputs::<D, NX, NU>(w);
        y[0] = self.cost.stage(self.t, &x, &p, &u);
        if self.terminal {
            y[0] += self.cost.terminal(&x, &p);
        }
    }
}

/// If the cost declares [`Cost::affine_in_covariance`], probes it: the
/// exact Hessian of the first and the last stage's cost (the terminal cost
/// included) at three points (states and controls of magnitude about 1,
/// positive definite covariances) must have no entry in a covariance row.
/// `Ok` when it has none or when the cost does not declare it; otherwise
/// the entry, its step and its value.
pub fn covariance_affine<C: Cost<NX, NU>, const NX: usize, const NU: usize>(
    cost: &C,
    horizon: usize,
) -> Result<(), ModelError> {
    if !cost.affine_in_covariance() {
        return Ok(());
    }
    let m = sym_len(NX);
    let n = NX + m + NU;
    let mut ws = HessianWorkspace::new();
    let (mut val, mut jac, mut hess) = ([0.0], DMatrix::zeros(1, n), DMatrix::zeros(n, n));
    let steps = [1, horizon.max(1)];
    for (probe, &t) in (0..3).flat_map(|p| steps.iter().map(move |t| (p, t))) {
        let f = CostWithTerminal::<C, NX, NU> {
            cost,
            t,
            terminal: t == horizon,
        };
        let w = affinity_probe::<NX, NU>(probe);
        tlqg_ad::hessian_weighted(&f, &w, &[1.0], &mut val, &mut jac, &mut hess, &mut ws);
        let scale = 1.0 + hess.amax();
        let bad = (NX..NX + m)
            .flat_map(|a| (0..n).map(move |b| (a, b)))
            .find(|&(a, b)| {
                let h = hess[(a, b)];
                h.abs() > 1e-12 * scale || !h.is_finite()
            });
        if let Some((a, b)) = bad {
            return Err(ModelError::FalseDeclaration {
                what: "the cost".into(),
                declaration: "affine_in_covariance".into(),
                evidence: format!(
                    "its second derivative in {} and {} is {:e} at step {t} (probe point {probe})",
                    cost_input_name::<NX>(a),
                    cost_input_name::<NX>(b),
                    hess[(a, b)]
                ),
            });
        }
    }
    Ok(())
}

/// The name of entry `i` of a cost's input `[x; P (packed); u]`:
/// `x[i]`, `P[r,c]` or `u[i]`.
fn cost_input_name<const NX: usize>(i: usize) -> String {
    let m = sym_len(NX);
    if i < NX {
        format!("x[{i}]")
    } else if i < NX + m {
        let (r, c) = crate::sym::sym_entry(NX, i - NX);
        format!("P[{r},{c}]")
    } else {
        format!("u[{}]", i - NX - m)
    }
}

/// Probe point `k` of [`covariance_affine`]: `[x; P (packed); u]` with
/// entries of `x` and `u` between -1.5 and 1.5 and a diagonally dominant
/// `P`.
fn affinity_probe<const NX: usize, const NU: usize>(k: usize) -> Vec<f64> {
    let m = sym_len(NX);
    let wave = |i: usize| (1.7 * i as f64 + 2.3 * k as f64 + 0.4).sin();
    let mut w: Vec<f64> = (0..NX + m + NU).map(|i| 1.5 * wave(i)).collect();
    let p = SMatrix::<f64, NX, NX>::from_fn(|i, j| {
        if i == j {
            1.0 + 0.5 * wave(3 * NX + i).abs() + 0.1 * NX as f64
        } else {
            0.5 * (0.1 * wave(NX + i * NX + j) + 0.1 * wave(NX + j * NX + i))
        }
    });
    crate::sym::pack(&p, &mut w[NX..NX + m]);
    w
}
