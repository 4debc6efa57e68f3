//! Several attempts of one solve: the default guess, the detour guesses
//! around the keep-out zones, the open-loop round and multistart, and the
//! ranking of their plans.

use super::{InitialGuess, attempt, solve_with};
use crate::error::SolveError;
use crate::observer::Observer;
use crate::plan::{Plan, Status};
use crate::problem::{Problem, StageConstraints};
use crate::qp::ConicBackend;
use crate::settings::Settings;
use nalgebra::{SMatrix, SVector};
use std::time::Instant;
use tlqg_model::{Cost, Dynamics, Observation};

/// [`solve`](super::solve) (the default guess, then the detour retries, then the
/// open-loop round) reporting to `observer`, with the conic subproblems
/// solved by `backend`.
pub fn solve_observed<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    settings: &Settings,
    observer: &mut dyn Observer,
    backend: &mut dyn ConicBackend,
) -> Result<Plan<NX, NU>, SolveError>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let t0 = Instant::now();
    let first = solve_with(problem, settings, InitialGuess::Default, observer, backend)?;
    if (first.status.is_converged() && !settings.multistart)
        || matches!(first.status, Status::TimeLimit)
    {
        return Ok(first);
    }
    // Retries (or, with `multistart`, further starts): the detour guesses,
    // then, if none converges, the default and the detour guesses again
    // with open-loop trial steps (where the feedback trials crawl, at large
    // noise, those often converge). Each round keeps the best plan; all
    // share the wall-time limit.
    let detours: Vec<Vec<SVector<f64, NU>>> = [1.0, -1.0]
        .into_iter()
        .map_while(|side| detour_guess(problem, side))
        .filter_map(|path| track(problem, &path))
        .collect();
    let (mut attempts, mut total_iterations) = (1, first.iterations);
    let mut best = first;
    for feedback in [true, false] {
        let mut guesses: Vec<InitialGuess<'_, NX, NU>> = Vec::new();
        if !feedback {
            guesses.push(InitialGuess::Default);
        }
        guesses.extend(detours.iter().map(|c| InitialGuess::Controls(c)));
        for guess in guesses {
            let Some(left) = settings.max_time.checked_sub(t0.elapsed()) else {
                break;
            };
            let settings = &Settings {
                max_time: left,
                ..settings.clone()
            };
            let Ok(plan) = attempt(problem, settings, guess, observer, backend, feedback) else {
                continue;
            };
            attempts += 1;
            total_iterations += plan.iterations;
            if rank(&plan, settings) > rank(&best, settings) {
                best = plan;
            }
        }
        if best.status.is_converged() {
            break;
        }
    }
    best.timings.total = t0.elapsed().as_secs_f64();
    best.attempts = attempts;
    best.total_iterations = total_iterations;
    Ok(best)
}

/// Orders plans: converged before feasible before the rest; converged and
/// feasible plans by objective, the rest by constraint violation (lower
/// first).
pub(crate) fn rank<const NX: usize, const NU: usize>(
    plan: &Plan<NX, NU>,
    settings: &Settings,
) -> (u8, f64) {
    let class = if plan.status.is_converged() {
        2
    } else if plan.residuals.primal_inf <= settings.tol_primal {
        1
    } else {
        0
    };
    let key = if class == 0 {
        plan.residuals.primal_inf
    } else {
        plan.objective
    };
    (class, -key)
}

/// Controls that make the model follow `path` (time-varying LQR around the
/// path with `u = 0`, saturated at the control ball and bounds), or `None`
/// where the model is not finite.
pub(super) fn track<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    path: &[SVector<f64, NX>],
) -> Option<Vec<SVector<f64, NU>>>
where
    M: Dynamics<NX, NU>,
{
    let f = problem.model().dynamics();
    let zeros = vec![SVector::<f64, NU>::zeros(); path.len() - 1];
    let policy = crate::Policy::lqr(
        f,
        path,
        &zeros,
        &SMatrix::identity(),
        &(SMatrix::identity() * 1e-2),
    )
    .ok()?;
    let mut x = *problem.start();
    let mut us = Vec::with_capacity(zeros.len());
    for t in 0..zeros.len() {
        let u = problem.saturate(policy.control(t, &x));
        x = f.step(&x, &u);
        if !x.iter().chain(u.iter()).all(|v| v.is_finite()) {
            return None;
        }
        us.push(u);
    }
    Some(us)
}

/// A state path from the start to the goal centre: linear in every
/// component, with the positions that fall inside a (planned) keep-out zone
/// pushed out sideways, on the `side` (+1 left, -1 right) of the straight
/// line. `None` without a goal, zones or a planar position.
pub fn detour_guess<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    side: f64,
) -> Option<Vec<SVector<f64, NX>>> {
    let g = problem.goal()?;
    let (ix, iy) = problem.position_indices()?;
    if problem.keep_out().is_empty() {
        return None;
    }
    let k = problem.horizon();
    let x0 = *problem.start();
    let (dx, dy) = (g.center[ix] - x0[ix], g.center[iy] - x0[iy]);
    let len = dx.hypot(dy);
    // Left normal of the straight line (any unit vector if start = goal).
    let (nx, ny) = if len > 0.0 {
        (-dy / len, dx / len)
    } else {
        (0.0, 1.0)
    };
    let path = (0..=k)
        .map(|t| {
            let s = t as f64 / k as f64;
            let mut x = x0 + (g.center - x0) * s;
            for z in problem.keep_out() {
                let r = z.planned_radius() * 1.05;
                let (px, py) = (x[ix] - z.center[0], x[iy] - z.center[1]);
                // Offset of the point from the centre across the line.
                let across = px * nx + py * ny;
                let along = px * ny - py * nx;
                if along.abs() < r {
                    let need = (r * r - along * along).sqrt();
                    let to = side * need;
                    if (side > 0.0 && across < to) || (side < 0.0 && across > to) {
                        let shift = to - across;
                        x[ix] += shift * nx;
                        x[iy] += shift * ny;
                    }
                }
            }
            x
        })
        .collect();
    Some(path)
}
