//! # tlqg-solve: the T-LQG trajectory optimiser and its LQR policy
//!
//! **Where it sits:** [`tlqg_ad`] -> [`tlqg_model`] -> `tlqg-solve` -> the
//! `tlqg` command line. It takes a [`Problem`] (a
//! [`BeliefModel`](tlqg_model::BeliefModel), a [`Cost`](tlqg_model::Cost),
//! the goal, control limits and keep-out zones), returns a [`Plan`] from
//! [`solve`] with its [`Status`], wraps the [`Policy`] around it and
//! executes it with the [`Ekf`] ([`simulate`], [`monte_carlo`]). How the
//! solver works is in `docs/solver.md` of the repository.
//!
//! Problem 2 of the paper (problem.md): over the controls `u_0..u_{K-1}`,
//! nominal states `x_1..x_K` and posterior covariances `P+_1..P+_K`,
//!
//! ```text
//! minimise   sum_{t=1..K} [ tr(P+_t) + u_{t-1}^T W_u u_{t-1} ]  (+ user costs)
//! subject to x_t = f(x_{t-1}, u_{t-1}),  P+_t = Phi(x_{t-1}, u_{t-1}, P+_{t-1}, x_t),
//!            |x_K - x_g| <= r_g,  |u_t| <= r_u,  |p(x_t) - o_j| >= rho_j,
//! ```
//!
//! solved by sequential conic programming: each iteration solves a convex
//! QP (by [`IpmBackend`], an interior point that reuses the analysis of the
//! fixed sparsity pattern; any [`ConicBackend`] will do) with the goal and
//! control balls as exact second-order cones, the
//! keep-out zones linearised with elastic slacks, and the exact Lagrangian
//! Hessian made convex by a backward Riccati sweep in the augmented state
//! `(x, P)` (exact on the linearised dynamics). An l1 merit line search over
//! nonlinear rollouts with the sweep's feedback, and a trust region on the
//! controls, globalise the iteration; the rollouts recompute the
//! covariances from the states and controls, so every iterate carries true,
//! positive definite Kalman covariances and `tr(P)` cannot run off to minus
//! infinity. Then [`Policy`] wraps LQR feedback around the plan and
//! [`simulate`] / [`monte_carlo`] execute it with an extended Kalman filter.
//!
//! ```
//! use tlqg_solve::{Problem, Settings, solve};
//! use tlqg_model::{BeliefModel, CostSum, Noise, RangeBearing, Unicycle};
//! use nalgebra::{Matrix2, Vector3};
//!
//! let model = BeliefModel::new(
//!     Unicycle { dt: 0.2 },
//!     RangeBearing::new(vec![[1.2, 0.4], [4.0, 0.6]], 0.01, 0.1),
//!     Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
//! )?;
//! let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
//!     .horizon(20)
//!     .start(Vector3::new(2.0, -1.0, 0.0))
//!     .goal(Vector3::new(3.0, 1.0, 0.0), 0.1)
//!     .control_radius(1.5)
//!     .build()?;
//! let plan = solve(&problem, &Settings::default())?;
//! assert!(plan.status.is_converged());
//! assert!(plan.residuals.goal_margin.unwrap() >= -1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(unsafe_code)]
#![warn(missing_docs)]
#![allow(clippy::needless_range_loop)]

mod error;
mod exec;
mod ipm;
// The modules with `unsafe`: unchecked indexing in the factorisation's
// and the sparse products' inner loops, over indices checked or built in
// range once per pattern.
#[allow(unsafe_code)]
mod ldl;
mod observer;
mod plan;
mod policy;
mod problem;
mod qp;
mod settings;
#[allow(unsafe_code)]
mod sparse;
mod sqp;
mod supernodal;
mod transcription;

pub use error::SolveError;
pub use exec::{
    Belief, Ekf, ExecError, Kick, McSettings, McStats, ReplanRule, Run, SeparationRow, SimSettings,
    monte_carlo, monte_carlo_observed, run_seed, separation, simulate, summarise, wrap_angle,
};
pub use ipm::{IpmBackend, IpmSettings};
pub use observer::{IterationRecord, Observer, TablePrinter};
pub use plan::{
    Infeasibility, Multipliers, Plan, Residuals, Restoration, Status, Timings, Violation,
};
pub use policy::Policy;
pub use problem::{
    BoxBounds, GoalBall, KeepOut, NoConstraints, Problem, ProblemBuilder, StageConstraints,
};
pub use qp::{ClarabelBackend, Cone, ConicBackend, ConicQp, QpSolution, QpStatus};
pub use settings::{HessianMode, Settings};
pub use sqp::{InitialGuess, detour_guess, solve, solve_observed, solve_with, via_guess};

#[cfg(test)]
mod tests;
