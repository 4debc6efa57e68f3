//! The result of a solve: trajectory, covariances, multipliers, status,
//! residuals in the user's terms, iteration log and timings.

use crate::observer::IterationRecord;
use nalgebra::{SMatrix, SVector};
use std::fmt;

/// A constraint that does not hold, in the user's terms.
#[derive(Clone, Debug, PartialEq)]
pub struct Violation {
    /// Which constraint, e.g. `"goal ball"`, `"keep-out zone 1"`.
    pub constraint: String,
    /// First and last step at which it is violated.
    pub steps: (usize, usize),
    /// Largest violation (same unit as the constraint).
    pub amount: f64,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (a, b) = self.steps;
        let at = if a == b {
            format!("at step {a}")
        } else {
            format!("at steps {a}-{b}")
        };
        if self.constraint.starts_with("keep-out") {
            write!(
                f,
                "{} entered {at} (by up to {:.3e})",
                self.constraint, self.amount
            )
        } else {
            write!(
                f,
                "{} violated by {:.3e} {at}",
                self.constraint, self.amount
            )
        }
    }
}

/// Why a solve ends locally infeasible: what stays violated, and what the
/// feasibility restoration phase found.
#[derive(Clone, Debug, PartialEq)]
pub struct Infeasibility {
    /// The violated constraints at the returned iterate.
    pub violations: Vec<Violation>,
    /// The restoration phase's evidence (`None` only when no phase could
    /// run, as after its limit per attempt).
    pub restoration: Option<Restoration>,
}

/// The evidence of a feasibility restoration phase that ended at a
/// stationary point of the constraint violation: minimising the violation
/// alone (see [`solve`](crate::solve)), no step reduced it any more.
#[derive(Clone, Debug, PartialEq)]
pub struct Restoration {
    /// Iterations of the phase.
    pub iterations: usize,
    /// The l1 constraint violation where the phase started.
    pub violation_start: f64,
    /// The l1 constraint violation where it ended (positive).
    pub violation: f64,
    /// The phase's last iterations in which the violation fell by less
    /// than 0.1% in all.
    pub stalled_for: usize,
}

impl fmt::Display for Restoration {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the feasibility restoration phase ({} iterations, minimising the violation alone) ended where no step reduces it: l1 violation {:.3e} (from {:.3e}), down by less than 0.1% over its last {} iterations",
            self.iterations, self.violation, self.violation_start, self.stalled_for
        )
    }
}

/// How a solve ended. The plan always holds the best iterate found.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Status {
    /// Every constraint holds and the KKT conditions hold to the tolerances.
    Converged,
    /// The iteration limit was reached first.
    IterationLimit,
    /// The wall-time limit was reached first.
    TimeLimit,
    /// The iterates settled at a point that violates constraints, and the
    /// feasibility restoration phase from there ended at a stationary point
    /// of the violation: the problem is (locally) infeasible. Lists what
    /// remains violated and the phase's evidence.
    LocallyInfeasible(Infeasibility),
    /// A model function returned NaN or infinity and no step back avoided it.
    NonFiniteEvaluation {
        /// The step at which it happened.
        step: usize,
        /// The quantity.
        what: String,
    },
    /// No step length gave enough decrease of the merit function.
    LineSearchFailed,
    /// The iterate is feasible and has stopped moving (the objective and the
    /// step settled for several iterations), but the multiplier estimates do
    /// not certify the KKT conditions: typically a degenerate active set
    /// (constraints active with non-unique multipliers) or a very flat or
    /// non-convex objective. The plan is usable; its optimality is not proven.
    Stalled {
        /// The smallest Lagrangian-gradient residual seen while stalled.
        dual_inf: f64,
    },
    /// The conic subproblem could not be solved.
    SubproblemFailed(String),
}

impl Status {
    /// Whether the solve converged.
    pub fn is_converged(&self) -> bool {
        matches!(self, Status::Converged)
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Status::Converged => write!(f, "converged"),
            Status::IterationLimit => write!(f, "iteration limit reached"),
            Status::TimeLimit => write!(f, "time limit reached"),
            Status::LocallyInfeasible(inf) => {
                write!(f, "locally infeasible")?;
                for (i, x) in inf.violations.iter().enumerate() {
                    write!(f, "{} {x}", if i == 0 { ":" } else { ";" })?;
                }
                if let Some(r) = &inf.restoration {
                    write!(f, "; {r}")?;
                }
                Ok(())
            }
            Status::NonFiniteEvaluation { step, what } => {
                write!(f, "non-finite evaluation: {what} at step {step}")
            }
            Status::LineSearchFailed => write!(f, "line search failed"),
            Status::Stalled { dual_inf } => write!(
                f,
                "stalled at a feasible point: the objective no longer falls but the multipliers do not certify optimality (dual infeasibility {dual_inf:.1e})"
            ),
            Status::SubproblemFailed(s) => write!(f, "subproblem failed: {s}"),
        }
    }
}

/// Constraint margins and KKT residuals of a plan. Margins are positive
/// when a constraint holds with room to spare, negative when violated.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Residuals {
    /// Largest `|x_t - f(x_{t-1}, u_{t-1})|`.
    pub dynamics: f64,
    /// Largest entry of `P+_t - Phi(x_{t-1}, u_{t-1}, P+_{t-1}, x_t)`.
    pub covariance: f64,
    /// `r_g - |x_K - x_g|`, if there is a goal.
    pub goal_margin: Option<f64>,
    /// `r_u - |u_t|` for `t = 0..K-1`, if there is a control radius.
    pub control_margin: Vec<f64>,
    /// `|p(x_t) - o_j| - rho_j` for zone `j`, `t = 1..K` (index `t - 1`).
    pub keep_out_margin: Vec<Vec<f64>>,
    /// Per zone `j`, the least `dist(o_j, segment) - rho_j` over the straight
    /// segments `p(x_{t-1}) -> p(x_t)`, `t = 1..K`, against the zone's true
    /// radius. Informational: zones are constraints at the planned
    /// positions only, so with a coarse `dt` a segment can cut a zone
    /// (negative) while every planned position keeps out of it.
    pub keep_out_segment_margin: Vec<f64>,
    /// Largest violation of any constraint (0 when all hold).
    pub primal_inf: f64,
    /// Largest entry of the Lagrangian gradient.
    pub dual_inf: f64,
    /// Largest complementarity product.
    pub compl: f64,
}

/// Lagrange multipliers of the plan's constraints (sign convention
/// `L = J + lambda^T c + mu^T g` with `c = 0`, `g <= 0`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Multipliers<const NX: usize> {
    /// Of `x_t - f(x_{t-1}, u_{t-1}) = 0`, `t = 1..K` (index `t - 1`).
    pub dynamics: Vec<SVector<f64, NX>>,
    /// Of `P+_t - Phi(..) = 0` in packed storage, `t = 1..K` (index `t - 1`).
    pub covariance: Vec<Vec<f64>>,
    /// Dual of the goal cone `(r_g, x_K - x_g)`, if there is a goal.
    pub goal: Option<Vec<f64>>,
    /// Duals of the control cones `(r_u, u_t)`.
    pub control: Vec<Vec<f64>>,
    /// Of the keep-out zones: `[t - 1][j]`.
    pub keep_out: Vec<Vec<f64>>,
}

/// Where the solve spent its time (seconds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timings {
    /// Whole solve, in seconds: with [`solve`](crate::solve)'s retries,
    /// all attempts (the other timings are those of the attempt that gave
    /// the plan).
    pub total: f64,
    /// Derivative evaluation and Hessian assembly.
    pub evaluation: f64,
    /// Conic subproblems.
    pub subproblem: f64,
    /// Line search (rollouts).
    pub line_search: f64,
}

/// A solved (or best-effort) nominal plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan<const NX: usize, const NU: usize> {
    /// How the solve ended.
    pub status: Status,
    /// Objective `J` at the returned iterate.
    pub objective: f64,
    /// SQP iterations of the attempt that gave this plan (see
    /// [`solve`](crate::solve) for its retries).
    pub iterations: usize,
    /// How many starts [`solve`](crate::solve) tried for this result: 1
    /// when the default guess converged (without
    /// [`Settings::multistart`](crate::Settings::multistart)), more with
    /// its retries (up to `2 + 2 n` for `n` detour and via guesses).
    pub attempts: usize,
    /// SQP iterations over all those attempts.
    pub total_iterations: usize,
    /// Feasibility restoration phases the returned attempt ran (see
    /// [`solve`](crate::solve)); their iterations count in `iterations`.
    pub restorations: usize,
    /// `x^p_0 .. x^p_K`.
    pub states: Vec<SVector<f64, NX>>,
    /// `u^p_0 .. u^p_{K-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// Posterior covariances `P+_0 .. P+_K`.
    pub covariances: Vec<SMatrix<f64, NX, NX>>,
    /// Prior covariances `P-_0 .. P-_K` (`P-_0 = P+_0`).
    pub priors: Vec<SMatrix<f64, NX, NX>>,
    /// Multipliers.
    pub multipliers: Multipliers<NX>,
    /// Constraint margins and KKT residuals.
    pub residuals: Residuals,
    /// The iteration log.
    pub history: Vec<IterationRecord>,
    /// Timings.
    pub timings: Timings,
}

impl<const NX: usize, const NU: usize> Plan<NX, NU> {
    /// Horizon `K`.
    pub fn horizon(&self) -> usize {
        self.controls.len()
    }
}
