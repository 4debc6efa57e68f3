//! Solver settings: a struct with documented defaults, validated once.

use crate::error::{SolveError, invalid, positive};
use std::time::Duration;

/// How the Lagrangian Hessian of the SQP subproblems is formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HessianMode {
    /// Exact second derivatives of every stage's dynamics, covariance step
    /// (forward over reverse), costs and constraints. The subproblem is made
    /// convex by a backward Riccati sweep that leaves it exact on the
    /// linearised dynamics (with a Levenberg-Marquardt shift of the control
    /// Hessian only where the reduced Hessian is not positive definite).
    Exact,
    /// Only the costs' exact Hessians, constraint curvature dropped (a
    /// Gauss-Newton-like, structure-preserving approximation).
    CostOnly,
}

/// Settings of [`solve`](crate::solve). Every field has a documented default
/// and [`Settings::validate`] checks them.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Iteration limit. Default 200.
    pub max_iter: usize,
    /// Wall-time limit. Default 60 s.
    pub max_time: Duration,
    /// Tolerance on the largest constraint violation (same unit as the
    /// constraint). Default `1e-8`.
    pub tol_primal: f64,
    /// Tolerance on the largest entry of the Lagrangian gradient. Default `1e-6`.
    pub tol_dual: f64,
    /// Tolerance on the largest complementarity product (multiplier times
    /// slack). Default `1e-6` (IPOPT's absolute `compl_inf_tol` is `1e-4`).
    pub tol_compl: f64,
    /// Hessian of the subproblems. Default [`HessianMode::Exact`].
    pub hessian: HessianMode,
    /// Initial exact-penalty weight of the l1 merit function and of the
    /// elastic slacks. Default 10.
    pub penalty_init: f64,
    /// Armijo constant of the backtracking line search. Default `1e-4`.
    pub armijo: f64,
    /// Smallest step length tried before the line search gives up. Default `1e-8`.
    pub min_step: f64,
    /// Regularisation added to the Hessian diagonal. Default `1e-8`.
    pub regularization: f64,
    /// Initial trust-region radius on the control steps, as a fraction of
    /// the control scale (`r_u / sqrt(nu)`, else half the control box, else
    /// 1). It grows after full steps that reach it and shrinks to cut
    /// steps. Default 0.25.
    pub trust_region_init: f64,
    /// Print the iteration table to standard error. Default false (use an
    /// [`Observer`](crate::Observer) for other destinations).
    pub verbose: bool,
    /// Also solve from the detour guesses (the straight path to the goal
    /// bent around every keep-out zone in the way, on one side, then on
    /// the other) and the via guesses (a path past each of the sensor's
    /// beacons off the straight line, see [`via_guess`](crate::via_guess))
    /// when the default guess converges, and return the best converged
    /// plan. The problem is nonconvex, so one start finds one local
    /// optimum: on paper-car at noise scale 0.1 and K = 40 the default
    /// guess ends at J = 0.9316 and a via guess at IPOPT's 0.7983. The
    /// guesses are screened: only those whose rollout starts below 1.5
    /// times the best converged objective, and none whose path class (its side of
    /// every zone, the beacons it passes) is a converged plan's (all of
    /// them and an open-loop round, as without this flag, when none
    /// converges: see [`solve`](crate::solve)); no effect on a problem without a goal or
    /// whose model has no planar position. Read by
    /// [`solve`](crate::solve) and [`solve_observed`](crate::solve_observed)
    /// only ([`solve_with`](crate::solve_with), and so replanning, solves
    /// from the one guess it is given). Default false (the guesses are
    /// then tried only when the default guess does not converge; on the
    /// corpus multistart makes 223 instead of 212 of 232 plans as good as
    /// IPOPT's, 2 instead of 10 worse by more than 1%, at a median about 2x
    /// the solve time, 1.26x in total; see docs/solver.md).
    pub multistart: bool,
    /// Second-order correction: when a full step from a (nearly) feasible
    /// iterate is rejected and its trial does not lower the constraint
    /// violation (the curvature of a keep-out zone, or the rollout's
    /// departure from the linearised dynamics at the goal ball), solve the
    /// subproblem once more with its rows linearised at the trial, and
    /// take that step if it passes the line search's test; otherwise
    /// backtrack as without it. Default true (see docs/solver.md for what
    /// it changes over the corpus).
    pub second_order_correction: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_iter: 200,
            max_time: Duration::from_secs(60),
            tol_primal: 1e-8,
            tol_dual: 1e-6,
            tol_compl: 1e-6,
            hessian: HessianMode::Exact,
            penalty_init: 10.0,
            armijo: 1e-4,
            min_step: 1e-8,
            regularization: 1e-8,
            trust_region_init: 0.25,
            verbose: false,
            multistart: false,
            second_order_correction: true,
        }
    }
}

impl Settings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SolveError> {
        if self.max_iter == 0 {
            return Err(invalid("settings.max_iter", 0, "at least 1"));
        }
        if self.max_time.is_zero() {
            return Err(invalid("settings.max_time", "0 s", "positive"));
        }
        positive("settings.tol_primal", self.tol_primal)?;
        positive("settings.tol_dual", self.tol_dual)?;
        positive("settings.tol_compl", self.tol_compl)?;
        positive("settings.penalty_init", self.penalty_init)?;
        positive("settings.min_step", self.min_step)?;
        positive("settings.trust_region_init", self.trust_region_init)?;
        if !(self.armijo > 0.0 && self.armijo < 0.5) {
            return Err(invalid("settings.armijo", self.armijo, "in (0, 0.5)"));
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return Err(invalid(
                "settings.regularization",
                self.regularization,
                "non-negative and finite",
            ));
        }
        Ok(())
    }
}
