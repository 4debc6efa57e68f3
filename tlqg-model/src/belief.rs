//! Gaussian belief propagation along a nominal trajectory (problem.md,
//! "Nominal belief and covariance recursion").

use crate::dynamics::Dynamics;
use crate::error::{ModelError, finite, positive};
use crate::sensor::Observation;
use crate::small;
use crate::sym::{pack, sym_len, symmetrize, unpack};
use nalgebra::{SMatrix, SVector};
use std::any::Any;
use std::cell::{Ref, RefCell};
use tlqg_ad::{
    BlockFn, JacobianTaylor, JacobianWorkspace, Scalar, ScalarTaylor, TaylorPasses, VectorFunction,
    contracted_jacobian_gradient, gradient_nested, hessian_vector_nested, jacobian,
    jacobian_nested, jacobian_taylor_passes, jacobian_taylor_with, lanes, lift, lift_first,
    same_dual, scalar_taylor2, scalar_taylor3_passes, scalar_taylor3_with,
};

/// The noise of a belief model: `x_0 ~ N(xbar_0, eps^2 Sigma_x0)`,
/// `w_t ~ N(0, eps^2 G Sigma_w G^T)`, `v_t ~ N(0, eps^2 Sigma_v(x))`.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise<const NX: usize> {
    /// Noise scale `eps` (problem.md; 1 for the paper's scenario).
    pub eps: f64,
    /// `Sigma_x0`, symmetric positive definite.
    pub initial_cov: SMatrix<f64, NX, NX>,
    /// `Sigma_w`, symmetric positive semidefinite.
    pub process_cov: SMatrix<f64, NX, NX>,
}

impl<const NX: usize> Noise<NX> {
    /// Diagonal `Sigma_x0` and `Sigma_w`.
    pub fn diagonal(eps: f64, initial_cov: [f64; NX], process_cov: [f64; NX]) -> Self {
        Self {
            eps,
            initial_cov: SMatrix::from_diagonal(&SVector::from(initial_cov)),
            process_cov: SMatrix::from_diagonal(&SVector::from(process_cov)),
        }
    }

    /// Checks `eps > 0`, `Sigma_x0` symmetric positive definite and
    /// `Sigma_w` symmetric positive semidefinite.
    pub fn validate(&self) -> Result<(), ModelError> {
        positive(|| "eps".into(), self.eps)?;
        check_covariance("initial covariance", &self.initial_cov, true)?;
        check_covariance("process covariance", &self.process_cov, false)
    }
}

/// Checks that `p` is finite, symmetric (to `1e-12` relative) and positive
/// definite (`strict`) or semidefinite.
pub fn check_covariance<const N: usize>(
    what: &str,
    p: &SMatrix<f64, N, N>,
    strict: bool,
) -> Result<(), ModelError> {
    for j in 0..N {
        for i in 0..N {
            finite(|| format!("{what} entry ({i}, {j})"), p[(i, j)])?;
        }
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    for j in 0..N {
        for i in 0..j {
            if (p[(i, j)] - p[(j, i)]).abs() > 1e-12 * scale {
                return Err(ModelError::NotPositiveDefinite {
                    what: what.into(),
                    reason: format!(
                        "entry ({i}, {j}) is {} but ({j}, {i}) is {}",
                        p[(i, j)],
                        p[(j, i)]
                    ),
                });
            }
        }
    }
    let sym = symmetrize(p);
    let eig = nalgebra::DMatrix::from_fn(N, N, |i, j| sym[(i, j)]).symmetric_eigenvalues();
    let min = eig.min();
    if (strict && min <= 0.0) || min < -1e-12 * scale {
        return Err(ModelError::NotPositiveDefinite {
            what: what.into(),
            reason: format!("its smallest eigenvalue is {min:e}"),
        });
    }
    Ok(())
}

/// A motion model, a sensor and their noise: everything the covariance
/// recursion of problem.md needs. Built only through [`BeliefModel::new`],
/// which validates every part.
#[derive(Clone, Debug)]
pub struct BeliefModel<M, S, const NX: usize, const NU: usize> {
    dynamics: M,
    sensor: S,
    noise: Noise<NX>,
    q: SMatrix<f64, NX, NX>,
    p0: SMatrix<f64, NX, NX>,
    /// The passes of the dynamics' and each measurement's Taylor data
    /// ([`Self::stage_taylor`]) that are not structurally zero, probed once.
    dynamics_passes: TaylorPasses,
    sensor_passes: Vec<TaylorPasses>,
}

impl<M, S, const NX: usize, const NU: usize> BeliefModel<M, S, NX, NU> {
    /// The motion model.
    pub fn dynamics(&self) -> &M {
        &self.dynamics
    }
    /// The sensor.
    pub fn sensor(&self) -> &S {
        &self.sensor
    }
    /// The noise description.
    pub fn noise(&self) -> &Noise<NX> {
        &self.noise
    }
    /// Per-step process noise covariance `Q = eps^2 G Sigma_w G^T`.
    pub fn process_noise(&self) -> &SMatrix<f64, NX, NX> {
        &self.q
    }
    /// Initial covariance `P+_0 = eps^2 Sigma_x0`.
    pub fn initial_covariance(&self) -> &SMatrix<f64, NX, NX> {
        &self.p0
    }
}

impl<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize>
    BeliefModel<M, S, NX, NU>
{
    /// Validates the parts and precomputes `Q = eps^2 G Sigma_w G^T` and
    /// `P+_0 = eps^2 Sigma_x0`.
    pub fn new(dynamics: M, sensor: S, noise: Noise<NX>) -> Result<Self, ModelError> {
        dynamics.validate()?;
        sensor.validate()?;
        if sensor.nz() == 0 {
            return Err(ModelError::EmptySensor {
                what: "sensor".into(),
            });
        }
        noise.validate()?;
        let g = dynamics.noise_input();
        for j in 0..NX {
            for i in 0..NX {
                finite(|| format!("noise input G entry ({i}, {j})"), g[(i, j)])?;
            }
        }
        let e2 = noise.eps * noise.eps;
        let q = symmetrize(&(g * noise.process_cov * g.transpose() * e2));
        let p0 = noise.initial_cov * e2;
        let (dynamics_passes, sensor_passes) = probe_passes(&dynamics, &sensor);
        Ok(Self {
            dynamics,
            sensor,
            noise,
            q,
            p0,
            dynamics_passes,
            sensor_passes,
        })
    }

    /// A copy with another noise scale `eps` (validated).
    pub fn with_eps(&self, eps: f64) -> Result<Self, ModelError>
    where
        M: Clone,
        S: Clone,
    {
        Self::new(
            self.dynamics.clone(),
            self.sensor.clone(),
            Noise {
                eps,
                ..self.noise.clone()
            },
        )
    }

    /// The prior `P-_t = A P+_{t-1} A^T + Q` with `A = df/dx(x_{t-1}, u_{t-1})`.
    pub fn predict<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
    ) -> SMatrix<D, NX, NX> {
        self.prior_and_jacobian(x_prev, u_prev, p_prev).0
    }

    /// The prior `P-_t` and `A = df/dx(x_{t-1}, u_{t-1})`.
    fn prior_and_jacobian<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
    ) -> (SMatrix<D, NX, NX>, SMatrix<D, NX, NX>) {
        let ud = lift::<D, NX, NU>(u_prev);
        let (_, a) = jacobian_nested(|x| self.dynamics.step(x, &ud), x_prev);
        (self.prior_from(&a, p_prev), a)
    }

    /// `A P+_{t-1} A^T + Q`, exactly symmetric (`Q` is symmetrised in `new`).
    pub(crate) fn prior_from<D: Scalar>(
        &self,
        a: &SMatrix<D, NX, NX>,
        p_prev: &SMatrix<D, NX, NX>,
    ) -> SMatrix<D, NX, NX> {
        let mut prior = small::sandwich(a, p_prev);
        for j in 0..NX {
            for i in 0..NX {
                prior[(i, j)] += D::from(self.q[(i, j)]);
            }
        }
        prior
    }

    /// The posterior `P+_t = P-_t - P-_t H^T S^{-1} H P-_t` at `x_t`, with
    /// `H = dh/dx(x_t)`, `S = H P- H^T + eps^2 Sigma_v(x_t)`, computed one
    /// measurement component at a time (exact for the diagonal
    /// `Sigma_v`). Also returns the smallest innovation variance seen and
    /// the component it belongs to.
    pub fn update<D: Scalar>(
        &self,
        p_prior: &SMatrix<D, NX, NX>,
        x: &SVector<D, NX>,
    ) -> (SMatrix<D, NX, NX>, (f64, usize)) {
        self.update_with(&Nested(self), p_prior, x)
    }

    /// [`Self::update`] with `H` and the noise variances from `md`.
    fn update_with<D: Scalar>(
        &self,
        md: &impl ModelDerivatives<D, NX, NU>,
        p_prior: &SMatrix<D, NX, NX>,
        x: &SVector<D, NX>,
    ) -> (SMatrix<D, NX, NX>, (f64, usize)) {
        let mut p = *p_prior;
        let min_s = self.update_in_place(md, &mut p, x, |_| {});
        (p, min_s)
    }

    /// The measurement updates of [`Self::update`] on `p`, in place, handing
    /// each measurement's `(h, P h, P h / s, s)` (with `P` before its
    /// update) to `keep`; returns the smallest innovation variance and its
    /// component. The one loop behind both [`Self::update_with`] and the
    /// reverse sweep's [`Self::forward`].
    #[allow(clippy::type_complexity)]
    fn update_in_place<D: Scalar>(
        &self,
        md: &impl ModelDerivatives<D, NX, NU>,
        p: &mut SMatrix<D, NX, NX>,
        x: &SVector<D, NX>,
        mut keep: impl FnMut((SVector<D, NX>, SVector<D, NX>, SVector<D, NX>, D)),
    ) -> (f64, usize) {
        let e2 = self.noise.eps * self.noise.eps;
        let mut min_s = (f64::INFINITY, 0);
        for i in 0..self.sensor.nz() {
            let h = md.sensor_gradient(i, x);
            let r = md.noise_var(i, x) * e2;
            let ph = small::mul_vec(p, &h);
            let s = h.dot(&ph) + r;
            // `!(a >= b)` also catches NaN.
            if s.re().is_nan() || s.re() < min_s.0 {
                min_s = (s.re(), i);
            }
            let k = ph / s;
            small::sym_rank1(p, -1.0, &k, &ph);
            keep((h, ph, k, s));
        }
        min_s
    }

    /// One step of the covariance recursion: `(P-_t, P+_t)` from
    /// `(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)`, for any scalar type.
    pub fn covariance_step<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> (SMatrix<D, NX, NX>, SMatrix<D, NX, NX>) {
        let prior = self.predict(x_prev, u_prev, p_prev);
        let (post, _) = self.update(&prior, x_next);
        (prior, post)
    }

    /// The model's derivatives at one stage's point `w` (the packed stage
    /// vector of [`StageLayout`]), in `f64` and one order above what the
    /// covariance step's reverse sweep uses (enough for its Hessian): the
    /// Jacobian `A` of the dynamics to second order, every measurement to
    /// third and every noise variance to second order. [`Self::covariance_step_lifted`] and
    /// [`Self::covariance_step_hessian_at`] take their inner derivatives
    /// from it instead of nesting duals.
    ///
    /// # Panics
    /// If `w` is not a stage vector (`w.len() != StageLayout::len`).
    pub fn stage_taylor(&self, w: &[f64]) -> StageTaylor<NX, NU> {
        let l = StageLayout { nx: NX, nu: NU };
        assert_eq!(w.len(), l.len(), "stage_taylor: w is not a stage vector");
        let (xp, u, _, _) = split_stage::<f64, NX, NU>(w);
        let mut taylor = StageTaylor {
            point: Vec::new(),
            dynamics: jacobian_taylor_with(&Step(&self.dynamics), &xp, &u, &self.dynamics_passes),
            sensor: Vec::new(),
            tapes: RefCell::default(),
        };
        self.refresh_stage_taylor(w, &mut taylor);
        taylor
    }

    /// [`Self::stage_taylor`] into `taylor`, reusing its storage (also that
    /// of the forward sweeps it recorded, which are dropped).
    ///
    /// # Panics
    /// If `w` is not a stage vector (`w.len() != StageLayout::len`).
    pub fn refresh_stage_taylor(&self, w: &[f64], taylor: &mut StageTaylor<NX, NU>) {
        let l = StageLayout { nx: NX, nu: NU };
        assert_eq!(w.len(), l.len(), "stage_taylor: w is not a stage vector");
        let (xp, u, _, xn) = split_stage::<f64, NX, NU>(w);
        taylor.point.clear();
        taylor.point.extend_from_slice(w);
        taylor.dynamics =
            jacobian_taylor_with(&Step(&self.dynamics), &xp, &u, &self.dynamics_passes);
        taylor.sensor.clear();
        taylor.sensor.extend((0..self.sensor.nz()).map(|i| {
            (
                scalar_taylor3_with(|x| self.sensor.measure(i, x), &xn, &self.sensor_passes[i]),
                scalar_taylor2(|x| self.sensor.noise_var(i, x), &xn),
            )
        }));
        for (valid, _) in taylor.tapes.get_mut().iter_mut() {
            *valid = false;
        }
    }

    /// [`Self::covariance_step`]'s posterior `P+_t`, with `A`, `H` and the
    /// noise variances lifted from `taylor` (see [`tlqg_ad::lift_first`])
    /// instead of nested duals: the same value and first derivatives,
    /// cheaper. Valid only for `f64` and first-order duals whose real parts
    /// are `taylor`'s point.
    ///
    /// # Panics
    /// If `D` carries second or higher derivatives, or the real parts are
    /// not `taylor`'s point.
    pub fn covariance_step_lifted<D: Scalar>(
        &self,
        taylor: &StageTaylor<NX, NU>,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> SMatrix<D, NX, NX> {
        assert!(
            D::NDERIV <= 1,
            "covariance_step_lifted: only for f64 and first-order duals"
        );
        let l = StageLayout { nx: NX, nu: NU };
        let at = |off: usize, v: &[D]| {
            v.iter().enumerate().all(|(i, d)| {
                let (a, b) = (d.re(), taylor.point[off + i]);
                a == b || (a.is_nan() && b.is_nan())
            })
        };
        assert!(
            at(l.x_prev(), x_prev.as_slice())
                && at(l.u_prev(), u_prev.as_slice())
                && at(l.x_next(), x_next.as_slice()),
            "covariance_step_lifted: not at the stage point of `taylor`"
        );
        let md = Lifted(taylor);
        if D::NDERIV == 0 {
            // (No derivatives: nothing for a Hessian pass to reuse.)
            let prior = self.prior_from(&md.state_jacobian(x_prev, u_prev), p_prev);
            return self.update_with(&md, &prior, x_next).0;
        }
        // The forward half of `vjp_with`, kept for `covariance_step_hessian_at`.
        taylor.record(x_prev, u_prev, p_prev, x_next, self.sensor.nz(), |tape| {
            self.forward(&md, x_prev, u_prev, p_prev, x_next, tape)
        })
    }

    /// Reverse mode through one covariance step: the gradients of
    /// `<Lambda, P+_t>` (for a symmetric weight `Lambda`) with respect to
    /// `(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)`, with `P+_{t-1}`'s as a full
    /// symmetric matrix. Written for any scalar type, so that its forward
    /// derivative gives exact second derivatives (forward over reverse).
    #[allow(clippy::type_complexity)]
    pub fn covariance_step_vjp<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
        lambda: &SMatrix<D, NX, NX>,
    ) -> Vjp<D, NX, NU> {
        self.vjp_with(&Nested(self), x_prev, u_prev, p_prev, x_next, lambda, None)
    }

    /// The forward sweep of [`Self::vjp_with`] into `tape`: `A`, the
    /// prior `A P A^T + Q` ([`Self::prior_from`]), then the measurement
    /// updates ([`Self::update_in_place`]), keeping `(h, P h, P h / s, s)`
    /// and ending with the posterior.
    fn forward<D: Scalar>(
        &self,
        md: &impl ModelDerivatives<D, NX, NU>,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
        tape: &mut Tape<D, NX>,
    ) {
        tape.a = md.state_jacobian(x_prev, u_prev);
        let mut p = self.prior_from(&tape.a, p_prev);
        tape.meas.clear();
        self.update_in_place(md, &mut p, x_next, |m| tape.meas.push(m));
        tape.post = p;
    }

    /// The reverse sweep of [`Self::covariance_step_vjp`], with the model's
    /// own derivatives (`A`, `H`, the noise variances, their derivatives)
    /// from `md`, after the forward sweep, or on `recorded` (the forward
    /// sweep of these very inputs, as [`Self::forward`] left it).
    #[allow(clippy::too_many_arguments)]
    fn vjp_with<D: Scalar>(
        &self,
        md: &impl ModelDerivatives<D, NX, NU>,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
        lambda: &SMatrix<D, NX, NX>,
        recorded: Option<&Tape<D, NX>>,
    ) -> Vjp<D, NX, NU> {
        let e2 = self.noise.eps * self.noise.eps;
        let own;
        let Tape { a, post, meas } = match recorded {
            Some(t) => t,
            None => {
                let mut t = Tape::with_capacity(self.sensor.nz());
                self.forward(md, x_prev, u_prev, p_prev, x_next, &mut t);
                own = t;
                &own
            }
        };
        let (mut p, tape, nz) = (*post, meas, meas.len());
        // Reverse.
        let mut pbar = symmetrize(lambda);
        let mut xbar_next = SVector::<D, NX>::from_element(D::from(0.0));
        // (`p` is restored in place to the covariance before each update;
        // the tape is read by reference: both save copies of whole dual
        // matrices.)
        for i in (0..nz).rev() {
            let (h, k, ks, s) = &tape[i];
            let s = *s;
            small::sym_rank1(&mut p, 1.0, ks, k);
            let g = small::mul_vec(&pbar, k);
            let c = k.dot(&g) / (s * s);
            let hbar = small::mul_vec(&p, &g) * (D::from(-2.0) / s) + k * (c * 2.0);
            let hv = md.sensor_hessian_vector(i, x_next, &hbar);
            let gvar = md.noise_var_gradient(i, x_next);
            xbar_next += hv + gvar * (c * e2);
            let gs = g / s;
            small::sym_rank2(&mut pbar, -2.0, &gs, h);
            let hc = h * c;
            small::sym_rank1(&mut pbar, 1.0, h, &hc);
        }
        // Prediction P- = A P A^T + Q.
        let pbar_prev = small::sandwich_t(a, &pbar);
        let abar = small::mul(&small::mul(&pbar, a), p_prev).map(|v| v * 2.0);
        let (xbar_prev, ubar) = md.contracted_gradient(x_prev, u_prev, &abar);
        (xbar_prev, ubar, pbar_prev, xbar_next)
    }

    /// The nominal belief rollout of problem.md from `x0` under `controls`:
    /// `x^p_{t+1} = f(x^p_t, u^p_t)`, `P+_0 = eps^2 Sigma_x0` and the
    /// covariance recursion for `t = 1..K`.
    ///
    /// Errors name the step and the quantity that is not finite, and the
    /// measurement whose innovation variance is not positive.
    pub fn rollout(
        &self,
        x0: &SVector<f64, NX>,
        controls: &[SVector<f64, NU>],
    ) -> Result<BeliefTrajectory<NX, NU>, ModelError> {
        for i in 0..NX {
            finite(|| format!("initial state x0[{i}]"), x0[i])?;
        }
        let k = controls.len();
        let mut tr = BeliefTrajectory {
            states: Vec::with_capacity(k + 1),
            controls: controls.to_vec(),
            priors: Vec::with_capacity(k + 1),
            posteriors: Vec::with_capacity(k + 1),
        };
        tr.states.push(*x0);
        tr.priors.push(self.p0);
        tr.posteriors.push(self.p0);
        for (t, u) in controls.iter().enumerate() {
            for i in 0..NU {
                finite(|| format!("control u[{t}][{i}]"), u[i])?;
            }
            let (x, p) = (tr.states[t], tr.posteriors[t]);
            let xn = self.dynamics.step(&x, u);
            check_vector("state", t + 1, &xn)?;
            if let Some(why) = self.sensor.singularity(&xn) {
                return Err(ModelError::SingularMeasurement { why, step: t + 1 });
            }
            let prior = self.predict(&x, u, &p);
            check_matrix("prior covariance", t + 1, &prior)?;
            let (post, (min_s, component)) = self.update(&prior, &xn);
            if min_s.is_nan() || min_s <= 0.0 {
                return Err(ModelError::DegenerateMeasurement {
                    component,
                    step: t + 1,
                    value: min_s,
                });
            }
            check_matrix("posterior covariance", t + 1, &post)?;
            tr.states.push(xn);
            tr.priors.push(prior);
            tr.posteriors.push(post);
        }
        Ok(tr)
    }

    /// The covariance step as a [`VectorFunction`] of the packed stage
    /// vector `[x_{t-1}; u_{t-1}; P+_{t-1} (packed); x_t]` with the packed
    /// `P+_t` as output, for the derivative engines of `tlqg-ad`.
    pub fn covariance_step_fn(&self) -> CovarianceStep<'_, M, S, NX, NU> {
        CovarianceStep(self, None)
    }

    /// [`Self::covariance_step_fn`] by [`Self::covariance_step_lifted`]:
    /// the planner's first derivatives, for `f64` and first-order duals at
    /// `taylor`'s point only.
    pub fn covariance_step_lifted_fn<'a>(
        &'a self,
        taylor: &'a StageTaylor<NX, NU>,
    ) -> CovarianceStep<'a, M, S, NX, NU> {
        CovarianceStep(self, Some(taylor))
    }

    /// Packed `P+_t` and its Jacobian (`sym_len(NX) x stage_len`) with
    /// respect to the packed stage vector `w` (see [`StageLayout`]).
    pub fn covariance_step_jacobian(
        &self,
        w: &[f64],
        value: &mut [f64],
        jac: &mut nalgebra::DMatrix<f64>,
        ws: &mut JacobianWorkspace,
    ) {
        jacobian(&CovarianceStep(self, None), w, value, jac, ws);
    }

    /// The Hessian of `lambda . P+_t` (packed) with respect to the packed
    /// stage vector `w`, by forward mode over [`Self::covariance_step_vjp`]
    /// (two chunked passes for the unicycle's 14 inputs), symmetrised.
    /// The derivatives of `f`, `h` and `Sigma_v` that the reverse sweep
    /// needs are taken once, in `f64` and one order higher, and enter the
    /// passes as first-order duals (see [`tlqg_ad::lift_first`]); the
    /// result equals forward mode over the nested-dual sweep
    /// ([`CovarianceGradient`]) up to rounding.
    pub fn covariance_step_hessian(
        &self,
        w: &[f64],
        lambda: &[f64],
        grad: &mut [f64],
        hess: &mut nalgebra::DMatrix<f64>,
        ws: &mut JacobianWorkspace,
    ) {
        let taylor = self.stage_taylor(w);
        self.covariance_step_hessian_at(&taylor, lambda, grad, hess, ws);
    }

    /// [`Self::covariance_step_hessian`] at `taylor`'s point, with the
    /// model's derivatives already taken there (by [`Self::stage_taylor`]).
    pub fn covariance_step_hessian_at(
        &self,
        taylor: &StageTaylor<NX, NU>,
        lambda: &[f64],
        grad: &mut [f64],
        hess: &mut nalgebra::DMatrix<f64>,
        ws: &mut JacobianWorkspace,
    ) {
        let f = LiftedGradient {
            model: self,
            lambda,
            taylor,
        };
        let w = &taylor.point;
        jacobian(&f, w, grad, hess, ws);
        let n = hess.nrows();
        for i in 0..n {
            for j in 0..i {
                let v = 0.5 * (hess[(i, j)] + hess[(j, i)]);
                hess[(i, j)] = v;
                hess[(j, i)] = v;
            }
        }
    }
}

/// Points at which [`probe_passes`] looks for structurally zero
/// derivatives: deterministic, irregular values of magnitude up to
/// `scale`.
fn probe_point<const N: usize>(seed: usize, scale: f64) -> SVector<f64, N> {
    SVector::from_fn(|i, _| {
        (0.7548776662 * (i + 1) as f64 + 0.5698402910 * seed as f64).sin() * scale
    })
}

/// The passes of [`BeliefModel::stage_taylor`]'s Taylor data of `dynamics`
/// and of each measurement of `sensor` that are not zero at six probe
/// points (two at each of the scales 1, 10 and 100): a linear model pays
/// for its Jacobian only, a model nonlinear in few inputs for the passes
/// of those. A model whose curvature vanishes on all of them (a piecewise
/// model linear near the probes) would lose it: `tlqg check` compares the
/// covariance step's Hessian with finite differences at the scenario's
/// own points.
fn probe_passes<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize>(
    dynamics: &M,
    sensor: &S,
) -> (TaylorPasses, Vec<TaylorPasses>) {
    // Two points at each of three scales, so that a nonlinearity confined
    // to a region far from the origin is still seen.
    let points: Vec<(SVector<f64, NX>, SVector<f64, NU>)> = [0.9, 9.0, 90.0]
        .iter()
        .flat_map(|&scale| {
            (1..=2).map(move |s| (probe_point::<NX>(s, scale), probe_point::<NU>(s + 7, scale)))
        })
        .collect();
    let dyn_passes = jacobian_taylor_passes(&Step(dynamics), &points);
    let xs: Vec<SVector<f64, NX>> = points.iter().map(|p| p.0).collect();
    let sensor_passes = (0..sensor.nz())
        .map(|i| scalar_taylor3_passes(|x| sensor.measure(i, x), &xs))
        .collect();
    (dyn_passes, sensor_passes)
}

fn check_vector<const N: usize>(
    what: &str,
    step: usize,
    v: &SVector<f64, N>,
) -> Result<(), ModelError> {
    for i in 0..N {
        if !v[i].is_finite() {
            return Err(ModelError::NonFiniteEvaluation {
                what: format!("{what} x[{i}]"),
                step,
                value: v[i],
            });
        }
    }
    Ok(())
}

fn check_matrix<const N: usize>(
    what: &str,
    step: usize,
    p: &SMatrix<f64, N, N>,
) -> Result<(), ModelError> {
    for j in 0..N {
        for i in 0..N {
            if !p[(i, j)].is_finite() {
                return Err(ModelError::NonFiniteEvaluation {
                    what: format!("{what} entry ({i}, {j})"),
                    step,
                    value: p[(i, j)],
                });
            }
        }
    }
    Ok(())
}

/// The dynamics as a [`BlockFn`] of `(x, u)`.
struct Step<'a, M>(&'a M);

impl<M: Dynamics<NX, NU>, const NX: usize, const NU: usize> BlockFn<NX, NU, NX> for Step<'_, M> {
    fn eval<D: Scalar>(&self, x: &SVector<D, NX>, u: &SVector<D, NU>) -> SVector<D, NX> {
        self.0.step(x, u)
    }
}

/// Where each block sits in the packed stage vector
/// `w = [x_{t-1}; u_{t-1}; P+_{t-1} (packed); x_t]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StageLayout {
    /// State size.
    pub nx: usize,
    /// Control size.
    pub nu: usize,
}

impl StageLayout {
    /// Offset of `x_{t-1}`.
    pub const fn x_prev(&self) -> usize {
        0
    }
    /// Offset of `u_{t-1}`.
    pub const fn u_prev(&self) -> usize {
        self.nx
    }
    /// Offset of the packed `P+_{t-1}`.
    pub const fn p_prev(&self) -> usize {
        self.nx + self.nu
    }
    /// Offset of `x_t`.
    pub const fn x_next(&self) -> usize {
        self.nx + self.nu + sym_len(self.nx)
    }
    /// Length of `w`.
    pub const fn len(&self) -> usize {
        2 * self.nx + self.nu + sym_len(self.nx)
    }
    /// Never empty (kept for the `len` convention).
    pub const fn is_empty(&self) -> bool {
        false
    }
}

/// The parts `(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)` of a packed stage vector
/// `w` (see [`StageLayout`]), `P+_{t-1}` unpacked to a symmetric matrix.
///
/// # Panics
/// If `w` is shorter than a stage vector.
#[allow(clippy::type_complexity)]
pub fn split_stage<D: Scalar, const NX: usize, const NU: usize>(
    w: &[D],
) -> (
    SVector<D, NX>,
    SVector<D, NU>,
    SMatrix<D, NX, NX>,
    SVector<D, NX>,
) {
    let l = StageLayout { nx: NX, nu: NU };
    (
        SVector::from_fn(|i, _| w[l.x_prev() + i]),
        SVector::from_fn(|i, _| w[l.u_prev() + i]),
        unpack(&w[l.p_prev()..l.x_next()]),
        SVector::from_fn(|i, _| w[l.x_next() + i]),
    )
}

/// The covariance step as a [`VectorFunction`]; see
/// [`BeliefModel::covariance_step_fn`] and
/// [`BeliefModel::covariance_step_lifted_fn`].
pub struct CovarianceStep<'a, M, S, const NX: usize, const NU: usize>(
    &'a BeliefModel<M, S, NX, NU>,
    Option<&'a StageTaylor<NX, NU>>,
);

impl<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize> VectorFunction
    for CovarianceStep<'_, M, S, NX, NU>
{
    fn n_in(&self) -> usize {
        StageLayout { nx: NX, nu: NU }.len()
    }
    fn n_out(&self) -> usize {
        sym_len(NX)
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let (xp, u, p, xn) = split_stage::<D, NX, NU>(w);
        pack(&self.posterior(&xp, &u, &p, &xn), y);
    }
}

impl<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize>
    CovarianceStep<'_, M, S, NX, NU>
{
    /// `P+_t` from the parts of the stage vector (see [`split_stage`]): by
    /// [`BeliefModel::covariance_step_lifted`] when built by
    /// [`BeliefModel::covariance_step_lifted_fn`], else by
    /// [`BeliefModel::covariance_step`].
    pub fn posterior<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> SMatrix<D, NX, NX> {
        match self.1 {
            Some(t) => self
                .0
                .covariance_step_lifted(t, x_prev, u_prev, p_prev, x_next),
            None => self.0.covariance_step(x_prev, u_prev, p_prev, x_next).1,
        }
    }
}

/// The gradient of `lambda . P+_t` (packed weights) with respect to the
/// packed stage vector `w`, as a [`VectorFunction`] (its Jacobian is the
/// Hessian); see [`BeliefModel::covariance_step_hessian`].
pub struct CovarianceGradient<'a, M, S, const NX: usize, const NU: usize> {
    /// The model.
    pub model: &'a BeliefModel<M, S, NX, NU>,
    /// Packed weights on `P+_t`.
    pub lambda: &'a [f64],
}

impl<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize> VectorFunction
    for CovarianceGradient<'_, M, S, NX, NU>
{
    fn n_in(&self) -> usize {
        StageLayout { nx: NX, nu: NU }.len()
    }
    fn n_out(&self) -> usize {
        self.n_in()
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        stage_gradient(self.model, &Nested(self.model), None, self.lambda, w, y);
    }
}

/// [`CovarianceGradient`] with the model's derivatives lifted from
/// [`StageTaylor`]: exact for `f64` and first-order duals only (how
/// [`BeliefModel::covariance_step_hessian`] uses it).
pub(crate) struct LiftedGradient<'a, M, S, const NX: usize, const NU: usize> {
    pub(crate) model: &'a BeliefModel<M, S, NX, NU>,
    pub(crate) lambda: &'a [f64],
    pub(crate) taylor: &'a StageTaylor<NX, NU>,
}

impl<M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize> VectorFunction
    for LiftedGradient<'_, M, S, NX, NU>
{
    fn n_in(&self) -> usize {
        StageLayout { nx: NX, nu: NU }.len()
    }
    fn n_out(&self) -> usize {
        self.n_in()
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        stage_gradient(
            self.model,
            &Lifted(self.taylor),
            Some(self.taylor),
            self.lambda,
            w,
            y,
        );
    }
}

/// The gradient of `lambda . P+_t` (packed weights) with respect to the
/// packed stage vector `w`, with the model's derivatives from `md`, on the
/// forward sweep `recorded` holds for these inputs if it holds one.
fn stage_gradient<M, S, D, const NX: usize, const NU: usize>(
    model: &BeliefModel<M, S, NX, NU>,
    md: &impl ModelDerivatives<D, NX, NU>,
    recorded: Option<&StageTaylor<NX, NU>>,
    lambda: &[f64],
    w: &[D],
    y: &mut [D],
) where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    D: Scalar,
{
    let l = StageLayout { nx: NX, nu: NU };
    let (xp, u, p, xn) = split_stage::<D, NX, NU>(w);
    // <Lambda, P> = lambda . pack(P): off-diagonal weights split in two.
    let lam = SMatrix::<D, NX, NX>::from_fn(|i, j| {
        let v = lambda[crate::sym::sym_index(NX, i, j)];
        D::from(if i == j { v } else { 0.5 * v })
    });
    let tape = recorded.and_then(|t| t.recorded(&xp, &u, &p, &xn));
    let (gx, gu, gp, gxn) = model.vjp_with(md, &xp, &u, &p, &xn, &lam, tape.as_deref());
    y[l.x_prev()..l.x_prev() + NX].copy_from_slice(gx.as_slice());
    y[l.u_prev()..l.u_prev() + NU].copy_from_slice(gu.as_slice());
    // A packed off-diagonal entry stands for both (i, j) and (j, i).
    let mut k = l.p_prev();
    for j in 0..NX {
        for i in j..NX {
            y[k] = if i == j {
                gp[(i, i)]
            } else {
                gp[(i, j)] + gp[(j, i)]
            };
            k += 1;
        }
    }
    y[l.x_next()..l.x_next() + NX].copy_from_slice(gxn.as_slice());
}

/// The gradients [`BeliefModel::covariance_step_vjp`] returns:
/// `(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)`.
pub type Vjp<D, const NX: usize, const NU: usize> = (
    SVector<D, NX>,
    SVector<D, NU>,
    SMatrix<D, NX, NX>,
    SVector<D, NX>,
);

/// Where the covariance step's reverse sweep gets the model's own
/// derivatives at points of scalar type `D`.
trait ModelDerivatives<D: Scalar, const NX: usize, const NU: usize> {
    /// `A = df/dx`.
    fn state_jacobian(&self, x: &SVector<D, NX>, u: &SVector<D, NU>) -> SMatrix<D, NX, NX>;
    /// `dh_i/dx`.
    fn sensor_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX>;
    /// `(d^2 h_i / dx^2) v`.
    fn sensor_hessian_vector(
        &self,
        i: usize,
        x: &SVector<D, NX>,
        v: &SVector<D, NX>,
    ) -> SVector<D, NX>;
    /// `Sigma_v(x)_ii`.
    fn noise_var(&self, i: usize, x: &SVector<D, NX>) -> D;
    /// `d Sigma_v(x)_ii / dx`.
    fn noise_var_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX>;
    /// The gradients in `x` and `u` of `sum_ij w_ij A_ij(x, u)`.
    fn contracted_gradient(
        &self,
        x: &SVector<D, NX>,
        u: &SVector<D, NU>,
        w: &SMatrix<D, NX, NX>,
    ) -> (SVector<D, NX>, SVector<D, NU>);
}

/// The model's derivatives by nested duals over `D` (any scalar type).
struct Nested<'a, M, S, const NX: usize, const NU: usize>(&'a BeliefModel<M, S, NX, NU>);

impl<M, S, D, const NX: usize, const NU: usize> ModelDerivatives<D, NX, NU>
    for Nested<'_, M, S, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    D: Scalar,
{
    fn state_jacobian(&self, x: &SVector<D, NX>, u: &SVector<D, NU>) -> SMatrix<D, NX, NX> {
        let ud = lift::<D, NX, NU>(u);
        jacobian_nested(|x| self.0.dynamics.step(x, &ud), x).1
    }
    fn sensor_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX> {
        gradient_nested(|x| self.0.sensor.measure(i, x), x).1
    }
    fn sensor_hessian_vector(
        &self,
        i: usize,
        x: &SVector<D, NX>,
        v: &SVector<D, NX>,
    ) -> SVector<D, NX> {
        hessian_vector_nested(|x| self.0.sensor.measure(i, x), x, v).2
    }
    fn noise_var(&self, i: usize, x: &SVector<D, NX>) -> D {
        self.0.sensor.noise_var(i, x)
    }
    fn noise_var_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX> {
        gradient_nested(|x| self.0.sensor.noise_var(i, x), x).1
    }
    fn contracted_gradient(
        &self,
        x: &SVector<D, NX>,
        u: &SVector<D, NU>,
        w: &SMatrix<D, NX, NX>,
    ) -> (SVector<D, NX>, SVector<D, NU>) {
        let (_, gx, gu) = contracted_jacobian_gradient(&Step(&self.0.dynamics), x, u, w);
        (gx, gu)
    }
}

/// `f64` derivatives of the dynamics (the Jacobian `A` to second order)
/// and of every measurement (to third order) and noise variance (to second
/// order) at one stage's point; see [`BeliefModel::stage_taylor`].
///
/// It also keeps the forward sweeps that
/// [`BeliefModel::covariance_step_lifted`] computes in first-order duals
/// (the first-derivative passes of [`tlqg_ad::jacobian`]), and
/// [`BeliefModel::covariance_step_hessian_at`]'s passes start their
/// reverse sweeps from the one whose inputs are theirs, every lane equal
/// ([`tlqg_ad::same_dual`]): the same numbers, without computing the
/// forward sweep twice. (Hence not `Sync`: the record is a `RefCell`.)
#[derive(Debug)]
pub struct StageTaylor<const NX: usize, const NU: usize> {
    point: Vec<f64>,
    dynamics: JacobianTaylor<NX, NU, NX>,
    #[allow(clippy::type_complexity)]
    sensor: Vec<(
        ScalarTaylor<NX>,
        (f64, SVector<f64, NX>, SMatrix<f64, NX, NX>),
    )>,
    /// [`Recorded`] forward sweeps, of whichever dual type made them,
    /// each with whether it belongs to this point (kept storage otherwise).
    tapes: RefCell<Vec<Slot>>,
}

/// A kept forward sweep (a [`Recorded`] of some dual type) and whether it
/// belongs to the current point (its storage is kept either way).
type Slot = (bool, Box<dyn Any + Send>);

impl<const NX: usize, const NU: usize> Clone for StageTaylor<NX, NU> {
    /// A copy of the derivatives, without the recorded sweeps.
    fn clone(&self) -> Self {
        Self {
            point: self.point.clone(),
            dynamics: self.dynamics.clone(),
            sensor: self.sensor.clone(),
            tapes: RefCell::default(),
        }
    }
}

/// Forward sweeps a [`StageTaylor`] keeps at most (the passes of one
/// stage's Jacobian are two for the built-in models; more are dropped).
const MAX_TAPES: usize = 8;

impl<const NX: usize, const NU: usize> StageTaylor<NX, NU> {
    /// The packed stage vector the derivatives were taken at.
    pub fn point(&self) -> &[f64] {
        &self.point
    }

    /// `A = df/dx` at the point.
    pub(crate) fn state_jacobian_value(&self) -> SMatrix<f64, NX, NX> {
        self.dynamics.jac
    }

    /// Measurement `i`'s gradient `dh_i/dx` and noise variance `Sigma_v,i`
    /// at the point's `x_t`.
    pub(crate) fn measurement_value(&self, i: usize) -> (SVector<f64, NX>, f64) {
        let (h, (var, _, _)) = &self.sensor[i];
        (h.grad, *var)
    }

    /// Where in `tapes` the valid record of these inputs is, if any.
    fn matching<D: Scalar>(
        tapes: &[Slot],
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> Option<usize> {
        tapes.iter().position(|(valid, r)| {
            *valid
                && r.downcast_ref::<Recorded<D, NX, NU>>()
                    .is_some_and(|r| r.holds(x_prev, u_prev, p_prev, x_next))
        })
    }

    /// The kept forward sweep of these inputs, if there is one.
    fn recorded<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> Option<Ref<'_, Tape<D, NX>>> {
        Ref::filter_map(self.tapes.borrow(), |t| {
            let i = Self::matching(t, x_prev, u_prev, p_prev, x_next)?;
            t[i].1
                .downcast_ref::<Recorded<D, NX, NU>>()
                .map(|r| &r.tape)
        })
        .ok()
    }

    /// Runs the forward sweep `fill` of these inputs into a kept tape (one
    /// of the same inputs, else a stale one of the same type, else a new
    /// one) and returns its posterior.
    fn record<D: Scalar>(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
        nz: usize,
        fill: impl FnOnce(&mut Tape<D, NX>),
    ) -> SMatrix<D, NX, NX> {
        let mut tapes = self.tapes.borrow_mut();
        let same = Self::matching(&tapes, x_prev, u_prev, p_prev, x_next);
        let slot = same.or_else(|| {
            tapes
                .iter()
                .position(|(valid, r)| !*valid && r.is::<Recorded<D, NX, NU>>())
        });
        let slot = slot.unwrap_or_else(|| {
            if tapes.len() == MAX_TAPES {
                tapes.clear();
            }
            let zero = D::from(0.0);
            tapes.push((
                false,
                Box::new(Recorded::<D, NX, NU> {
                    input: (
                        SVector::from_element(zero),
                        SVector::from_element(zero),
                        SMatrix::from_element(zero),
                        SVector::from_element(zero),
                    ),
                    tape: Tape::with_capacity(nz),
                }),
            ));
            tapes.len() - 1
        });
        let (valid, r) = &mut tapes[slot];
        // (The slot holds this type, found or made so above.)
        match r.downcast_mut::<Recorded<D, NX, NU>>() {
            Some(r) => {
                r.input = (*x_prev, *u_prev, *p_prev, *x_next);
                fill(&mut r.tape);
                *valid = true;
                r.tape.post
            }
            None => {
                let mut tape = Tape::with_capacity(nz);
                fill(&mut tape);
                tape.post
            }
        }
    }
}

/// What the covariance step's forward sweep leaves for the reverse one:
/// `A`, the posterior, and per measurement `(h, P h, P h / s, s)` with the
/// covariance `P` before that measurement's update.
#[derive(Debug)]
struct Tape<D, const NX: usize> {
    a: SMatrix<D, NX, NX>,
    post: SMatrix<D, NX, NX>,
    #[allow(clippy::type_complexity)]
    meas: Vec<(SVector<D, NX>, SVector<D, NX>, SVector<D, NX>, D)>,
}

impl<D: Scalar, const NX: usize> Tape<D, NX> {
    fn with_capacity(nz: usize) -> Self {
        let zero = SMatrix::from_element(D::from(0.0));
        Self {
            a: zero,
            post: zero,
            meas: Vec::with_capacity(nz),
        }
    }
}

/// A [`Tape`] with the inputs `(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)` it was
/// computed from.
#[derive(Debug)]
struct Recorded<D, const NX: usize, const NU: usize> {
    #[allow(clippy::type_complexity)]
    input: (
        SVector<D, NX>,
        SVector<D, NU>,
        SMatrix<D, NX, NX>,
        SVector<D, NX>,
    ),
    tape: Tape<D, NX>,
}

impl<D: Scalar, const NX: usize, const NU: usize> Recorded<D, NX, NU> {
    /// Whether these are the inputs, every lane of every entry.
    fn holds(
        &self,
        x_prev: &SVector<D, NX>,
        u_prev: &SVector<D, NU>,
        p_prev: &SMatrix<D, NX, NX>,
        x_next: &SVector<D, NX>,
    ) -> bool {
        let same = |a: &[D], b: &[D]| a.iter().zip(b).all(|(a, b)| same_dual(a, b));
        let (xp, u, p, xn) = &self.input;
        same(xp.as_slice(), x_prev.as_slice())
            && same(u.as_slice(), u_prev.as_slice())
            && same(p.as_slice(), p_prev.as_slice())
            && same(xn.as_slice(), x_next.as_slice())
    }
}

/// The model's derivatives as first-order duals lifted from [`StageTaylor`]
/// (exact for `f64` and first-order duals at the stage's point only).
struct Lifted<'a, const NX: usize, const NU: usize>(&'a StageTaylor<NX, NU>);

impl<D: Scalar, const NX: usize, const NU: usize> ModelDerivatives<D, NX, NU>
    for Lifted<'_, NX, NU>
{
    fn state_jacobian(&self, x: &SVector<D, NX>, u: &SVector<D, NU>) -> SMatrix<D, NX, NX> {
        let t = &self.0.dynamics;
        let (dx, du) = (lanes(x), lanes(u));
        SMatrix::from_fn(|i, j| {
            let mut v = D::from(t.jac[(i, j)]);
            for k in 0..NX {
                v += dx[k] * t.da[k][(i, j)];
            }
            for k in 0..NU {
                v += du[k] * t.db[k][(i, j)];
            }
            v
        })
    }
    fn sensor_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX> {
        let t = &self.0.sensor[i].0;
        let dx = lanes(x);
        SVector::from_fn(|j, _| lift_first(t.grad[j], &t.hess.column(j).into_owned(), &dx))
    }
    fn sensor_hessian_vector(
        &self,
        i: usize,
        x: &SVector<D, NX>,
        v: &SVector<D, NX>,
    ) -> SVector<D, NX> {
        let t = &self.0.sensor[i].0;
        let dx = lanes(x);
        SVector::from_fn(|j, _| {
            let mut acc = D::from(0.0);
            for l in 0..NX {
                // (d^2 h)_jl at x, as a first-order dual.
                let mut hjl = D::from(t.hess[(j, l)]);
                for k in 0..NX {
                    hjl += dx[k] * t.third[k][(j, l)];
                }
                acc += hjl * v[l];
            }
            acc
        })
    }
    fn noise_var(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (value, grad, _) = &self.0.sensor[i].1;
        lift_first(*value, grad, &lanes(x))
    }
    fn noise_var_gradient(&self, i: usize, x: &SVector<D, NX>) -> SVector<D, NX> {
        let (_, grad, hess) = &self.0.sensor[i].1;
        let dx = lanes(x);
        SVector::from_fn(|j, _| lift_first(grad[j], &hess.column(j).into_owned(), &dx))
    }
    fn contracted_gradient(
        &self,
        x: &SVector<D, NX>,
        u: &SVector<D, NU>,
        w: &SMatrix<D, NX, NX>,
    ) -> (SVector<D, NX>, SVector<D, NU>) {
        let t = &self.0.dynamics;
        let (dx, du) = (lanes(x), lanes(u));
        // d/dz_k of sum_ij w_ij A_ij, with dA/dz_k lifted to first order.
        let gx = SVector::from_fn(|k, _| {
            contract_lifted(w, &t.da[k], |l| &t.daa[k][l], |l| &t.dab[k][l], &dx, &du)
        });
        let gu = SVector::from_fn(|k, _| {
            contract_lifted(w, &t.db[k], |l| &t.dab[l][k], |l| &t.dbb[k][l], &dx, &du)
        });
        (gx, gu)
    }
}

/// `sum_ij w_ij (first_ij + sum_l dx_l by_x(l)_ij + sum_l du_l by_u(l)_ij)`:
/// one entry of [`Lifted`]'s contracted gradient. (The second derivatives
/// are read by reference: a copy of each matrix per entry was most of the
/// covariance Hessian's time at 12 states.)
fn contract_lifted<'m, D: Scalar, const NX: usize, const NU: usize>(
    w: &SMatrix<D, NX, NX>,
    first: &SMatrix<f64, NX, NX>,
    by_x: impl Fn(usize) -> &'m SMatrix<f64, NX, NX>,
    by_u: impl Fn(usize) -> &'m SMatrix<f64, NX, NX>,
    dx: &SVector<D, NX>,
    du: &SVector<D, NU>,
) -> D {
    let mut acc = D::from(0.0);
    for j in 0..NX {
        for i in 0..NX {
            let mut a = D::from(first[(i, j)]);
            for l in 0..NX {
                a += dx[l] * by_x(l)[(i, j)];
            }
            for l in 0..NU {
                a += du[l] * by_u(l)[(i, j)];
            }
            acc += w[(i, j)] * a;
        }
    }
    acc
}

/// A nominal belief trajectory: `K + 1` states and covariances, `K` controls.
#[derive(Clone, Debug, PartialEq)]
pub struct BeliefTrajectory<const NX: usize, const NU: usize> {
    /// `x^p_0 .. x^p_K`.
    pub states: Vec<SVector<f64, NX>>,
    /// `u^p_0 .. u^p_{K-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// `P-_0 .. P-_K` (`P-_0 = P+_0`).
    pub priors: Vec<SMatrix<f64, NX, NX>>,
    /// `P+_0 .. P+_K`.
    pub posteriors: Vec<SMatrix<f64, NX, NX>>,
}

impl<const NX: usize, const NU: usize> BeliefTrajectory<NX, NU> {
    /// Horizon `K`.
    pub fn horizon(&self) -> usize {
        self.controls.len()
    }
    /// `sum_{t=1..K} tr(P+_t)`.
    pub fn trace_sum(&self) -> f64 {
        self.posteriors.iter().skip(1).map(|p| p.trace()).sum()
    }
}

#[cfg(test)]
mod tape_tests {
    use super::*;
    use crate::tests::paper_model as model;
    use crate::{RangeBearing, Unicycle};
    use nalgebra::DMatrix;
    use tlqg_ad::num_dual::DualSVec;

    fn stage(shift: f64) -> Vec<f64> {
        let m = model();
        let (xp, u) = (
            SVector::from([0.3 + shift, -0.2, 0.4]),
            SVector::from([0.8, -0.5]),
        );
        let xn = m.dynamics().step(&xp, &u);
        let mut w = xp.as_slice().to_vec();
        w.extend_from_slice(u.as_slice());
        w.extend_from_slice(&[0.02, 0.003, -0.001, 0.03, 0.002, 0.01]);
        w.extend_from_slice(xn.as_slice());
        w
    }

    fn hessian(
        m: &BeliefModel<Unicycle, RangeBearing, 3, 2>,
        t: &StageTaylor<3, 2>,
    ) -> DMatrix<f64> {
        let lambda = [1.0, -0.4, 0.3, 2.0, 0.1, -0.7];
        let (mut g, mut h) = (vec![0.0; 14], DMatrix::zeros(14, 14));
        m.covariance_step_hessian_at(t, &lambda, &mut g, &mut h, &mut JacobianWorkspace::new());
        h
    }

    fn first_derivatives(m: &BeliefModel<Unicycle, RangeBearing, 3, 2>, t: &StageTaylor<3, 2>) {
        let (mut v, mut j) = (vec![0.0; 6], DMatrix::zeros(6, 14));
        jacobian(
            &m.covariance_step_lifted_fn(t),
            t.point(),
            &mut v,
            &mut j,
            &mut JacobianWorkspace::new(),
        );
    }

    fn valid(t: &StageTaylor<3, 2>) -> usize {
        t.tapes.borrow().iter().filter(|(v, _)| *v).count()
    }

    /// The first-derivative passes record their forward sweeps, the
    /// Hessian's passes start from them, and the Hessian is the very same
    /// as without them; a refresh to another point drops them.
    #[test]
    fn the_hessian_reuses_the_recorded_forward_sweeps() {
        let m = model();
        let w = stage(0.0);
        let fresh = m.stage_taylor(&w);
        let want = hessian(&m, &fresh);
        assert_eq!(valid(&fresh), 0, "the Hessian records nothing");
        let mut t = m.stage_taylor(&w);
        first_derivatives(&m, &t);
        // 14 inputs: two passes of seven lanes.
        assert_eq!(valid(&t), 2);
        let got = hessian(&m, &t);
        assert!(
            got.iter()
                .zip(want.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "the replayed Hessian differs"
        );
        // Again: the passes overwrite their own tapes.
        first_derivatives(&m, &t);
        assert_eq!(valid(&t), 2);
        // Poisoned tapes poison the Hessian: they are what it reads.
        for (_, r) in t.tapes.borrow_mut().iter_mut() {
            let r = r
                .downcast_mut::<Recorded<DualSVec<f64, 7>, 3, 2>>()
                .unwrap();
            r.tape.post[(0, 0)] = DualSVec::from_re(f64::NAN);
        }
        assert!(hessian(&m, &t).iter().any(|v| v.is_nan()));
        // At another point the old tapes do not count.
        let w2 = stage(0.1);
        m.refresh_stage_taylor(&w2, &mut t);
        assert_eq!(valid(&t), 0);
        let want2 = hessian(&m, &m.stage_taylor(&w2));
        let got2 = hessian(&m, &t);
        assert!(
            got2.iter()
                .zip(want2.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        // And their storage is reused for the new point's sweeps.
        first_derivatives(&m, &t);
        assert_eq!((valid(&t), t.tapes.borrow().len()), (2, 2));
        assert!(
            hessian(&m, &t)
                .iter()
                .zip(want2.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        // A clone keeps the derivatives, not the sweeps.
        assert_eq!(valid(&t.clone()), 0);
    }
}
