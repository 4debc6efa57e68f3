//! The T-LQG feedback law: LQR gains from the backward Riccati recursion
//! around the nominal plan (problem.md, "Control policy").

use crate::error::{SolveError, invalid};
use crate::plan::Plan;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{SMatrix, SVector};
use tlqg_model::{Dynamics, check_covariance, linearize};

/// `u_t = u^p_t - L_t (xhat_t - x^p_t)` with
/// `L_t = (W_u + B_t^T Pf_{t+1} B_t)^{-1} B_t^T Pf_{t+1} A_t`,
/// `Pf_K = W_x`,
/// `Pf_t = A_t^T Pf_{t+1} A_t - A_t^T Pf_{t+1} B_t (W_u + B_t^T Pf_{t+1} B_t)^{-1} B_t^T Pf_{t+1} A_t + W_x`,
/// where `A_t, B_t` linearise the dynamics at `(x^p_t, u^p_t)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Policy<const NX: usize, const NU: usize> {
    /// Gains `L_0 .. L_{K-1}`.
    pub gains: Vec<SMatrix<f64, NU, NX>>,
    /// Riccati matrices `Pf_0 .. Pf_K`.
    pub cost_to_go: Vec<SMatrix<f64, NX, NX>>,
    /// Nominal states `x^p_0 .. x^p_K`.
    pub states: Vec<SVector<f64, NX>>,
    /// Nominal controls `u^p_0 .. u^p_{K-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// The state weight `W_x` the gains were computed with.
    pub w_x: SMatrix<f64, NX, NX>,
    /// The control weight `W_u` the gains were computed with.
    pub w_u: SMatrix<f64, NU, NU>,
}

fn to_faer<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Mat<f64> {
    Mat::from_fn(R, C, |i, j| m[(i, j)])
}

fn from_faer<const R: usize, const C: usize>(m: &Mat<f64>) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|i, j| m[(i, j)])
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> {
    /// LQR gains around the nominal trajectory `states`, `controls` (for
    /// instance a [`Plan`]'s), with weights `W_x` (symmetric positive
    /// semidefinite) and `W_u` (symmetric positive definite).
    pub fn lqr<M: Dynamics<NX, NU> + ?Sized>(
        model: &M,
        states: &[SVector<f64, NX>],
        controls: &[SVector<f64, NU>],
        w_x: &SMatrix<f64, NX, NX>,
        w_u: &SMatrix<f64, NU, NU>,
    ) -> Result<Self, SolveError> {
        let k = controls.len();
        if states.len() != k + 1 {
            return Err(SolveError::Guess {
                what: "states".into(),
                expected: k + 1,
                got: states.len(),
            });
        }
        check_covariance("state weight W_x", w_x, false)?;
        check_covariance("control weight W_u", w_u, true)?;
        for (t, x) in states.iter().enumerate() {
            if !x.iter().all(|v| v.is_finite()) {
                return Err(invalid(
                    format!("nominal state {t}"),
                    "not finite",
                    "finite",
                ));
            }
        }
        for (t, u) in controls.iter().enumerate() {
            if !u.iter().all(|v| v.is_finite()) {
                return Err(invalid(
                    format!("nominal control {t}"),
                    "not finite",
                    "finite",
                ));
            }
        }
        let mut gains = vec![SMatrix::<f64, NU, NX>::zeros(); k];
        let mut pf = vec![*w_x; k + 1];
        for t in (0..k).rev() {
            let (_, a, b) = linearize(model, &states[t], &controls[t]);
            let p = &pf[t + 1];
            let btp = b.transpose() * p;
            let s = w_u + btp * b;
            let s = (s + s.transpose()) * 0.5;
            let llt = to_faer(&s).llt(Side::Lower).map_err(|e| {
                invalid(
                    format!("W_u + B^T Pf B at step {t}"),
                    format!("{e:?}"),
                    "positive definite",
                )
            })?;
            let rhs = to_faer(&(btp * a));
            let l: SMatrix<f64, NU, NX> = from_faer(&llt.solve(&rhs));
            let atpb = a.transpose() * p * b;
            let next = a.transpose() * p * a - atpb * l + w_x;
            pf[t] = (next + next.transpose()) * 0.5;
            if !pf[t].iter().all(|v| v.is_finite()) {
                return Err(invalid(
                    format!("Riccati matrix at step {t}"),
                    "not finite",
                    "finite",
                ));
            }
            gains[t] = l;
        }
        Ok(Self {
            gains,
            cost_to_go: pf,
            states: states.to_vec(),
            controls: controls.to_vec(),
            w_x: *w_x,
            w_u: *w_u,
        })
    }

    /// LQR gains around a plan.
    pub fn for_plan<M: Dynamics<NX, NU> + ?Sized>(
        model: &M,
        plan: &Plan<NX, NU>,
        w_x: &SMatrix<f64, NX, NX>,
        w_u: &SMatrix<f64, NU, NU>,
    ) -> Result<Self, SolveError> {
        Self::lqr(model, &plan.states, &plan.controls, w_x, w_u)
    }

    /// Horizon `K`.
    pub fn horizon(&self) -> usize {
        self.gains.len()
    }

    /// The control `u^p_t - L_t (xhat - x^p_t)` at step `t < K`.
    ///
    /// # Panics
    /// If `t >= K` (a programming error).
    #[track_caller]
    pub fn control(&self, t: usize, xhat: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.controls[t] - self.gains[t] * (xhat - self.states[t])
    }
}
