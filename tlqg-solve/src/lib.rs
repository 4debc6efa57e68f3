//! # tlqg-solve: the T-LQG trajectory optimiser and its LQR policy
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
//! QP with the goal and control balls as exact second-order cones, the
//! keep-out zones linearised with elastic slacks, and an exact (projected)
//! Lagrangian Hessian; an l1 merit line search globalises the iteration.
//! After every step the covariances are recomputed from the new states
//! and controls, so every iterate carries true, positive definite Kalman
//! covariances and `tr(P)` cannot run off to minus infinity.
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![allow(clippy::needless_range_loop)]

mod error;
mod exec;
mod observer;
mod plan;
mod policy;
mod problem;
mod qp;
mod settings;
mod sqp;
mod transcription;

pub use error::SolveError;
pub use exec::{
    Belief, Ekf, ExecError, Kick, McSettings, McStats, ReplanRule, Run, SeparationRow, SimSettings,
    monte_carlo, run_seed, separation, simulate, summarise, wrap_angle,
};
pub use observer::{IterationRecord, Observer, TablePrinter};
pub use plan::{Multipliers, Plan, Residuals, Status, Timings, Violation};
pub use policy::Policy;
pub use problem::{
    BoxBounds, GoalBall, KeepOut, NoConstraints, Problem, ProblemBuilder, StageConstraints,
};
pub use qp::{ClarabelBackend, Cone, ConicBackend, ConicQp, QpSolution, QpStatus};
pub use settings::{HessianMode, Settings};
pub use sqp::{InitialGuess, solve, solve_with};

#[cfg(test)]
mod tests;
