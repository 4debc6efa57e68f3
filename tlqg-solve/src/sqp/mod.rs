//! The SQP solver of Problem 2: the public entry points.
//!
//! A solve is an [`attempt`] from one initial guess (the iteration loop in
//! `iterate.rs`) or, through [`solve`] and [`solve_observed`], several of
//! them (`strategy.rs`: the default guess, the detour and via guesses, the
//! open-loop round, the screened multistart, the ranking of their plans). Each
//! iteration evaluates the stage derivatives (`derivatives.rs`), convexifies
//! the exact Lagrangian Hessian by a Riccati sweep (`convexify.rs`, with the
//! activity-preserving terms of `augment.rs`), assembles and solves the
//! conic subproblem (`assemble.rs`), takes a step by the merit line search
//! and the trust region (`line_search.rs`, over the nonlinear rollouts of
//! `rollout.rs`) and decides whether to stop (`termination.rs`: the KKT
//! conditions, the statuses and their diagnosis). The solver's state and
//! its construction from a guess are in `state.rs`.

mod assemble;
mod augment;
mod convexify;
mod derivatives;
mod iterate;
mod line_search;
mod restoration;
mod rollout;
mod state;
mod strategy;
mod termination;

pub(crate) use state::Sqp;
pub use strategy::{detour_guess, solve_observed, via_guess};
#[cfg(test)]
pub(crate) use {convexify::Sweep, rollout::measure, strategy::rank};

use crate::error::SolveError;
use crate::ipm::IpmBackend;
use crate::observer::{Observer, TablePrinter};
use crate::plan::Plan;
use crate::problem::{Problem, StageConstraints};
use crate::qp::ConicBackend;
use crate::settings::Settings;
use nalgebra::SVector;
use tlqg_model::{Cost, Dynamics, Observation};

/// Where the iteration starts.
#[derive(Clone, Copy, Debug)]
pub enum InitialGuess<'a, const NX: usize, const NU: usize> {
    /// problem.md's default: `u = 0`, states and covariances rolled out.
    Default,
    /// These controls, states and covariances rolled out from them.
    Controls(&'a [SVector<f64, NU>]),
    /// A previous plan of the same horizon: its controls and states
    /// (primal) and its multipliers (dual).
    Warm(&'a Plan<NX, NU>),
    /// States `x_0..x_K` (the first is replaced by the start) with `u = 0`;
    /// they need not satisfy the dynamics (the solver closes the gaps), so
    /// a geometric path is a valid guess.
    States(&'a [SVector<f64, NX>]),
}

/// Solves `problem` from problem.md's default guess `u = 0`. If that does
/// not converge (other than by the time limit), it tries again, within the
/// same wall-time limit, from the detour guesses (with keep-out zones and a
/// goal: straight to the goal, bent around every zone in the way on one
/// side, then on the other; the default guess cannot choose a side of a
/// zone that lies across the straight path) and the via guesses (with a
/// goal and sensor beacons: a path past each beacon off the straight line,
/// see [`via_guess`]). If none of these converges, it tries the default
/// and those guesses once more with open-loop trial steps in the line
/// search instead of the Riccati feedback ones (at large noise, where the
/// feedback trials crawl, these often converge; they are the worse choice
/// in general): with `n` guesses up to `2 + 2 n` attempts, all within
/// `settings.max_time`. It returns the best plan: converged, then
/// feasible (both by the lowest objective), then the rest (by the
/// smallest constraint violation), with [`Plan::attempts`] and
/// [`Plan::total_iterations`] counting the starts. With
/// [`Settings::multistart`] it tries the guesses even when the default
/// guess converges (screened: see there), and returns the best of the
/// converged plans. The subproblems go to [`IpmBackend`] (with Clarabel
/// as its fallback); [`solve_observed`] takes any backend.
pub fn solve<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    settings: &Settings,
) -> Result<Plan<NX, NU>, SolveError>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let mut printer = TablePrinter::stderr();
    let obs: &mut dyn Observer = if settings.verbose {
        &mut printer
    } else {
        &mut ()
    };
    solve_observed(problem, settings, obs, &mut IpmBackend::default())
}

/// Solves `problem` from `guess`, reporting to `observer`, with the conic
/// subproblems solved by `backend`.
pub fn solve_with<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    settings: &Settings,
    guess: InitialGuess<'_, NX, NU>,
    observer: &mut dyn Observer,
    backend: &mut dyn ConicBackend,
) -> Result<Plan<NX, NU>, SolveError>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    attempt(problem, settings, guess, observer, backend, true)
}

/// [`solve_with`], with the line search's trial controls following the
/// Riccati feedback gains or (`feedback = false`) moving open loop.
pub(super) fn attempt<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    settings: &Settings,
    guess: InitialGuess<'_, NX, NU>,
    observer: &mut dyn Observer,
    backend: &mut dyn ConicBackend,
    feedback: bool,
) -> Result<Plan<NX, NU>, SolveError>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    settings.validate()?;
    let mut sqp = Sqp::new(problem, settings, guess)?;
    sqp.feedback_trials = feedback;
    Ok(sqp.run(observer, backend))
}
