//! Problem 2 transcribed: variables, rows, fixed sparsity, stage functions.
//!
//! Variables, stage by stage: `[u_{t-1}, x_t, P+_t (packed)]` for
//! `t = 1..K`, then the elastic slacks (goal, keep-out, user constraints).
//! Rows: per stage, the dynamics and covariance equalities (zero cone);
//! then the keep-out, user, slack and box inequalities (non-negative cone);
//! then the goal cone and one control cone per stage. Every stage touches
//! only its neighbours, so the KKT system is block-banded.

use crate::problem::{Problem, StageConstraints};
use crate::qp::Cone;
use nalgebra::{SMatrix, SVector};
use tlqg_ad::VectorFunction;
use tlqg_model::sym::{pack, sym_len, unpack};
use tlqg_model::{
    BeliefModel, Cost, CovarianceStep, Dynamics, Observation, Scalar, StageTaylor, split_stage,
};

/// Where everything sits in the variable vector and the rows.
#[derive(Clone, Debug)]
pub(crate) struct Layout {
    pub k: usize,
    pub nx: usize,
    pub nu: usize,
    pub m: usize,
    pub nb: usize,
    pub nk: usize,
    pub ng: usize,
    pub has_goal: bool,
    pub has_ctrl: bool,
    /// Finite state bounds: `(index, is_upper, bound)`.
    pub bx: Vec<(usize, bool, f64)>,
    /// Finite control bounds: `(index, is_upper, bound)`.
    pub bu: Vec<(usize, bool, f64)>,
    pub n_main: usize,
    pub n: usize,
    pub n_eq: usize,
    pub n_nonneg: usize,
    pub rows: usize,
    pub cones: Vec<Cone>,
}

impl Layout {
    pub fn new<M, S, C, G, const NX: usize, const NU: usize>(
        p: &Problem<M, S, C, G, NX, NU>,
    ) -> Self
    where
        G: StageConstraints<NX, NU>,
    {
        let (k, nx, nu, m) = (p.horizon, NX, NU, sym_len(NX));
        let nb = nu + nx + m;
        let nk = p.keep_out.len();
        let ng = p.constraints.count();
        let mut bx = Vec::new();
        if let Some(b) = &p.state_bounds {
            for i in 0..NX {
                if b.upper[i].is_finite() {
                    bx.push((i, true, b.upper[i]));
                }
                if b.lower[i].is_finite() {
                    bx.push((i, false, b.lower[i]));
                }
            }
        }
        let mut bu = Vec::new();
        if let Some(b) = &p.control_bounds {
            for i in 0..NU {
                if b.upper[i].is_finite() {
                    bu.push((i, true, b.upper[i]));
                }
                if b.lower[i].is_finite() {
                    bu.push((i, false, b.lower[i]));
                }
            }
        }
        let has_goal = p.goal.is_some();
        let has_ctrl = p.control_radius.is_some();
        let n_main = k * nb;
        let n_slack = usize::from(has_goal) + k * (nk + ng);
        let n = n_main + n_slack;
        let n_eq = k * (nx + m);
        // ... plus the trust-region box |du| <= Delta (two rows per control).
        let n_nonneg = k * (nk + ng) + n_slack + k * (bx.len() + bu.len()) + 2 * k * nu;
        let mut rows = n_eq + n_nonneg;
        let mut cones = vec![Cone::Zero(n_eq)];
        if n_nonneg > 0 {
            cones.push(Cone::Nonneg(n_nonneg));
        }
        if has_goal {
            cones.push(Cone::SecondOrder(1 + nx));
            rows += 1 + nx;
        }
        if has_ctrl {
            for _ in 0..k {
                cones.push(Cone::SecondOrder(1 + nu));
            }
            rows += k * (1 + nu);
        }
        Self {
            k,
            nx,
            nu,
            m,
            nb,
            nk,
            ng,
            has_goal,
            has_ctrl,
            bx,
            bu,
            n_main,
            n,
            n_eq,
            n_nonneg,
            rows,
            cones,
        }
    }

    // Columns (stages t = 1..K).
    pub fn col_u(&self, t: usize) -> usize {
        (t - 1) * self.nb
    }
    pub fn col_x(&self, t: usize) -> usize {
        (t - 1) * self.nb + self.nu
    }
    pub fn col_p(&self, t: usize) -> usize {
        (t - 1) * self.nb + self.nu + self.nx
    }
    pub fn goal_slack(&self) -> usize {
        self.n_main
    }
    pub fn keep_slack(&self, t: usize, j: usize) -> usize {
        self.n_main + usize::from(self.has_goal) + (t - 1) * self.nk + j
    }
    pub fn user_slack(&self, t: usize, i: usize) -> usize {
        self.n_main + usize::from(self.has_goal) + self.k * self.nk + (t - 1) * self.ng + i
    }

    // Rows.
    pub fn dyn_row(&self, t: usize) -> usize {
        (t - 1) * (self.nx + self.m)
    }
    pub fn cov_row(&self, t: usize) -> usize {
        self.dyn_row(t) + self.nx
    }
    pub fn keep_row(&self, t: usize, j: usize) -> usize {
        self.n_eq + (t - 1) * self.nk + j
    }
    pub fn user_row(&self, t: usize, i: usize) -> usize {
        self.n_eq + self.k * self.nk + (t - 1) * self.ng + i
    }
    pub fn slack_row(&self, col: usize) -> usize {
        self.n_eq + self.k * (self.nk + self.ng) + (col - self.n_main)
    }
    pub fn bx_row(&self, t: usize, idx: usize) -> usize {
        self.n_eq
            + self.k * (self.nk + self.ng)
            + (self.n - self.n_main)
            + (t - 1) * self.bx.len()
            + idx
    }
    pub fn bu_row(&self, t: usize, idx: usize) -> usize {
        self.n_eq
            + self.k * (self.nk + self.ng)
            + (self.n - self.n_main)
            + self.k * self.bx.len()
            + (t - 1) * self.bu.len()
            + idx
    }
    /// Trust-region rows of control `i` at stage `t`: `+du <= Delta` then `-du <= Delta`.
    pub fn tr_row(&self, t: usize, i: usize) -> usize {
        self.bu_row(self.k + 1, 0) + 2 * ((t - 1) * self.nu + i)
    }
    /// The trust-region rows: artificial, so never part of a KKT check or
    /// of the multiplier estimate.
    pub fn tr_rows(&self) -> std::ops::Range<usize> {
        let r0 = self.tr_row(1, 0);
        r0..r0 + 2 * self.k * self.nu
    }
    pub fn goal_row(&self) -> usize {
        self.n_eq + self.n_nonneg
    }
    pub fn ctrl_row(&self, t: usize) -> usize {
        self.n_eq
            + self.n_nonneg
            + if self.has_goal { 1 + self.nx } else { 0 }
            + (t - 1) * (1 + self.nu)
    }

    /// Length of the stage-function input `w = [x_{t-1}, u_{t-1}, P+_{t-1}, x_t]`.
    pub fn nw(&self) -> usize {
        2 * self.nx + self.nu + self.m
    }
    /// Length of the objective-function input `v = [x_t, P+_t, u_{t-1}]`.
    pub fn nv(&self) -> usize {
        self.nx + self.m + self.nu
    }
    /// Size of a stage's Hessian window `[x_{t-1}, P_{t-1}, u_{t-1}, x_t, P_t]`.
    pub fn nwin(&self) -> usize {
        self.nx + self.m + self.nb
    }
    /// Window index of `w` entry `i`.
    pub fn wmap(&self, i: usize) -> usize {
        let (nx, nu, m) = (self.nx, self.nu, self.m);
        if i < nx {
            i
        } else if i < nx + nu {
            nx + m + (i - nx)
        } else if i < nx + nu + m {
            nx + (i - nx - nu)
        } else {
            nx + m + nu + (i - nx - nu - m)
        }
    }
    /// Window index of `v` entry `i`.
    pub fn vmap(&self, i: usize) -> usize {
        let (nx, nu, m) = (self.nx, self.nu, self.m);
        if i < nx {
            nx + m + nu + i
        } else if i < nx + m {
            nx + m + nu + nx + (i - nx)
        } else {
            nx + m + (i - nx - m)
        }
    }
}

/// The dynamics and covariance step of one stage as one vector function:
/// `w = [x_{t-1}, u_{t-1}, P+_{t-1}, x_t] -> [f(x_{t-1}, u_{t-1}); Phi(w)]`.
/// With a stage Taylor, only for `f64` and first-order duals at its point
/// (the covariance step's inner derivatives are lifted from it); without,
/// by nested duals, for any scalar type.
pub(crate) struct StageFn<'a, M, S, const NX: usize, const NU: usize> {
    model: &'a BeliefModel<M, S, NX, NU>,
    step: CovarianceStep<'a, M, S, NX, NU>,
}

impl<'a, M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize>
    StageFn<'a, M, S, NX, NU>
{
    /// The stage function of `model`, lifted from `taylor` if given.
    pub(crate) fn new(
        model: &'a BeliefModel<M, S, NX, NU>,
        taylor: Option<&'a StageTaylor<NX, NU>>,
    ) -> Self {
        let step = match taylor {
            Some(t) => model.covariance_step_lifted_fn(t),
            None => model.covariance_step_fn(),
        };
        Self { model, step }
    }
}

impl<M, S, const NX: usize, const NU: usize> VectorFunction for StageFn<'_, M, S, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    fn n_in(&self) -> usize {
        2 * NX + NU + sym_len(NX)
    }
    fn n_out(&self) -> usize {
        NX + sym_len(NX)
    }
    fn eval<D: Scalar>(&self, w: &[D], y: &mut [D]) {
        let (xp, u, p, xn) = split_stage::<D, NX, NU>(w);
        let f = self.model.dynamics().step(&xp, &u);
        y[..NX].copy_from_slice(f.as_slice());
        pack(&self.step.posterior(&xp, &u, &p, &xn), &mut y[NX..]);
    }
}

/// One stage's cost and inequality constraints as one vector function:
/// `v = [x_t, P+_t, u_{t-1}] -> [cost_t (+ terminal at K); keep-out g_j; user g_i]`
/// with `g <= 0` feasible and keep-out `g_j = rho_j - |p(x_t) - o_j|`.
pub(crate) struct ObjFn<'a, M, S, C, G, const NX: usize, const NU: usize> {
    pub p: &'a Problem<M, S, C, G, NX, NU>,
    pub t: usize,
}

impl<M, S, C, G, const NX: usize, const NU: usize> VectorFunction for ObjFn<'_, M, S, C, G, NX, NU>
where
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    fn n_in(&self) -> usize {
        NX + sym_len(NX) + NU
    }
    fn n_out(&self) -> usize {
        1 + self.p.keep_out.len() + self.p.constraints.count()
    }
    fn eval<D: Scalar>(&self, v: &[D], y: &mut [D]) {
        let m = sym_len(NX);
        let x = SVector::<D, NX>::from_fn(|i, _| v[i]);
        let pm: SMatrix<D, NX, NX> = unpack(&v[NX..NX + m]);
        let u = SVector::<D, NU>::from_fn(|i, _| v[NX + m + i]);
        self.eval_parts(&x, &pm, &u, y);
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> ObjFn<'_, M, S, C, G, NX, NU>
where
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// [`ObjFn`]'s outputs at `(x, P, u)`.
    fn eval_parts<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        pm: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
        y: &mut [D],
    ) {
        let mut c = self.p.cost.stage(self.t, x, pm, u);
        if self.t == self.p.horizon {
            c += self.p.cost.terminal(x, pm);
        }
        y[0] = c;
        let nk = self.p.keep_out.len();
        if let Some((ix, iy)) = self.p.position {
            for (j, z) in self.p.keep_out.iter().enumerate() {
                let dx = x[ix] - z.center[0];
                let dy = x[iy] - z.center[1];
                y[1 + j] = -(dx * dx + dy * dy).sqrt() + z.planned_radius();
            }
        }
        for i in 0..self.p.constraints.count() {
            y[1 + nk + i] = self.p.constraints.eval(i, self.t, x, u);
        }
    }
}

/// [`ObjFn`] over `[x_t, u_{t-1}]` alone, with `P+_t` held at `pm`: for
/// costs [affine in the covariance](Cost::affine_in_covariance), whose
/// Hessian has no `P` rows (the constraints never depend on `P`).
pub(crate) struct ObjXuFn<'a, M, S, C, G, const NX: usize, const NU: usize> {
    pub f: ObjFn<'a, M, S, C, G, NX, NU>,
    pub pm: SMatrix<f64, NX, NX>,
}

impl<M, S, C, G, const NX: usize, const NU: usize> VectorFunction
    for ObjXuFn<'_, M, S, C, G, NX, NU>
where
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    fn n_in(&self) -> usize {
        NX + NU
    }
    fn n_out(&self) -> usize {
        self.f.n_out()
    }
    fn eval<D: Scalar>(&self, v: &[D], y: &mut [D]) {
        let x = SVector::<D, NX>::from_fn(|i, _| v[i]);
        let u = SVector::<D, NU>::from_fn(|i, _| v[NX + i]);
        let pm = self.pm.map(D::from);
        self.f.eval_parts(&x, &pm, &u, y);
    }
}
