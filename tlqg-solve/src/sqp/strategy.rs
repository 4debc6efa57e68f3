//! Several attempts of one solve: the default guess, the detour guesses
//! around the keep-out zones, the open-loop round and multistart, and the
//! ranking of their plans.

use super::termination::{closest_on_segment, segment_distance};
use super::{InitialGuess, attempt, solve_with};
use crate::error::SolveError;
use crate::observer::Observer;
use crate::plan::{Plan, Status};
use crate::problem::{Problem, StageConstraints};
use crate::qp::ConicBackend;
use crate::settings::Settings;
use crate::transcription::Layout;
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
    // Retries (or, with `multistart`, further starts): the detour guesses
    // and the via-beacon guesses, then, if none converges, the default and
    // those guesses again with open-loop trial steps (where the feedback
    // trials crawl, at large noise, those often converge). A guess whose
    // path class (its side of every zone, the beacons it visits) is that
    // of a plan already converged is skipped: it would most likely end in
    // the same local optimum. Each round keeps the best plan; all share
    // the wall-time limit.
    let classes = PathClasses::new(problem);
    let guesses: Vec<(Vec<i8>, Vec<SVector<f64, NU>>)> = [1.0, -1.0]
        .into_iter()
        .map_while(|side| detour_guess(problem, side))
        .chain(
            classes
                .beacons
                .iter()
                .filter_map(|&(b, _)| via_guess(problem, b)),
        )
        .filter_map(|path| Some((classes.of(&path), track(problem, &path)?)))
        .collect();
    let mut found: Vec<Vec<i8>> = Vec::new();
    if first.status.is_converged() {
        found.push(classes.of(&first.states));
    }
    let (mut attempts, mut total_iterations) = (1, first.iterations);
    let mut best = first;
    for feedback in [true, false] {
        let mut round: Vec<InitialGuess<'_, NX, NU>> = Vec::new();
        if !feedback {
            round.push(InitialGuess::Default);
        }
        round.extend(
            guesses
                .iter()
                .filter(|(class, _)| !found.contains(class))
                .filter(|(_, c)| {
                    // Screening: once a plan has converged, only guesses
                    // that start below SCREEN times its objective.
                    !best.status.is_converged()
                        || guess_objective(problem, c).is_some_and(|j| j < SCREEN * best.objective)
                })
                .map(|(_, c)| InitialGuess::Controls(c)),
        );
        for guess in round {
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
            if plan.status.is_converged() {
                found.push(classes.of(&plan.states));
            }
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

/// Planar position indices `(ix, iy)`, start and goal positions.
type Frame = ((usize, usize), [f64; 2], [f64; 2]);

/// The homotopy classes of state paths among the keep-out zones and the
/// sensor's beacons: for every zone, the side of the straight start-goal
/// line on which the path passes it (at its closest approach), and for
/// every beacon off that line, whether the path comes within half the
/// beacon's distance from the line.
struct PathClasses {
    /// Planar position indices, start and goal positions (`None` without
    /// a goal or a planar position: every path is then in one class).
    frame: Option<Frame>,
    zones: Vec<[f64; 2]>,
    /// The beacons and their distance from the straight segment.
    beacons: Vec<([f64; 2], f64)>,
}

impl PathClasses {
    fn new<M, S, C, G, const NX: usize, const NU: usize>(
        problem: &Problem<M, S, C, G, NX, NU>,
    ) -> Self
    where
        S: Observation<NX>,
    {
        let frame = problem
            .goal()
            .zip(problem.position_indices())
            .map(|(g, (ix, iy))| {
                let x0 = problem.start();
                ((ix, iy), [x0[ix], x0[iy]], [g.center[ix], g.center[iy]])
            });
        let beacons = match frame {
            Some((_, p0, pg)) => problem
                .model()
                .sensor()
                .beacons()
                .into_iter()
                .filter(|b| b[0].is_finite() && b[1].is_finite())
                .map(|b| (b, segment_distance(b, p0, pg)))
                .collect(),
            None => Vec::new(),
        };
        Self {
            frame,
            zones: problem.keep_out().iter().map(|z| z.center).collect(),
            beacons,
        }
    }

    /// The class of `path`.
    fn of<const NX: usize>(&self, path: &[SVector<f64, NX>]) -> Vec<i8> {
        let Some(((ix, iy), p0, pg)) = self.frame else {
            return Vec::new();
        };
        let (dx, dy) = (pg[0] - p0[0], pg[1] - p0[1]);
        let pos = || path.iter().map(|x| [x[ix], x[iy]]);
        let dist = |p: [f64; 2], c: [f64; 2]| (p[0] - c[0]).hypot(p[1] - c[1]);
        let mut class = Vec::with_capacity(self.zones.len() + self.beacons.len());
        for &c in &self.zones {
            let closest = pos().min_by(|a, b| dist(*a, c).total_cmp(&dist(*b, c)));
            class.push(closest.map_or(0, |p| {
                let cross = dx * (p[1] - c[1]) - dy * (p[0] - c[0]);
                if cross >= 0.0 { 1 } else { -1 }
            }));
        }
        for &(b, off) in &self.beacons {
            class.push(i8::from(pos().any(|p| dist(p, b) < 0.5 * off)));
        }
        class
    }
}

/// The objective of the controls `u` rolled out (states and covariances),
/// `None` where the rollout fails.
fn guess_objective<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    u: &[SVector<f64, NU>],
) -> Option<f64>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let it = super::state::initial_iterate(problem, u.to_vec(), None).ok()?;
    let j = super::rollout::measure(problem, &Layout::new(problem), &it).objective;
    j.is_finite().then_some(j)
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

/// Controls that make the model follow `path`: time-varying LQR around the
/// path, relinearised [`TRACK_PASSES`] times about the previous pass's
/// controls (linearised about `u = 0`, a nonholonomic model cannot steer
/// sideways, and the first pass runs straight), saturated at the control
/// ball and bounds; the planar position weighs a thousand times the other
/// states, whose guesses (heading, speeds) are only interpolated. `None`
/// where the model is not finite.
pub(super) fn track<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    path: &[SVector<f64, NX>],
) -> Option<Vec<SVector<f64, NU>>>
where
    M: Dynamics<NX, NU>,
{
    let f = problem.model().dynamics();
    let mut wx = SMatrix::<f64, NX, NX>::identity();
    if let Some((ix, iy)) = problem.position_indices() {
        wx *= 1e-3;
        wx[(ix, ix)] = 1.0;
        wx[(iy, iy)] = 1.0;
    }
    let mut us = vec![SVector::<f64, NU>::zeros(); path.len() - 1];
    for _ in 0..TRACK_PASSES {
        let policy = crate::Policy::lqr(f, path, &us, &wx, &(SMatrix::identity() * 1e-2)).ok()?;
        let mut x = *problem.start();
        for (t, u) in us.iter_mut().enumerate() {
            *u = problem.saturate(policy.control(t, &x));
            x = f.step(&x, u);
            if !x.iter().chain(u.iter()).all(|v| v.is_finite()) {
                return None;
            }
        }
    }
    Some(us)
}

/// Multistart's screen: a guess is solved only if its rollout's objective
/// is below this multiple of the best converged one (tracked guesses spend
/// more effort than the optima they lead to).
const SCREEN: f64 = 1.5;

/// Linearisations of [`track`].
const TRACK_PASSES: usize = 4;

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

/// A state path from the start to the goal centre through the
/// neighbourhood of `beacon` (a point where the sensor measures best, see
/// [`Observation::beacons`]): piecewise linear in the planar position (the
/// two legs' durations in proportion to their lengths), linear in every
/// other component, the positions inside a (planned) keep-out zone pushed
/// out radially. The via point is a tenth of the way from the beacon to the
/// straight start-goal segment (not on a landmark itself, where a range
/// sensor is singular). `None` without a goal or a planar position, or
/// where the beacon is within a twentieth of the segment's length of the
/// segment (the straight path already passes it).
pub fn via_guess<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    beacon: [f64; 2],
) -> Option<Vec<SVector<f64, NX>>> {
    let g = problem.goal()?;
    let (ix, iy) = problem.position_indices()?;
    let k = problem.horizon();
    let x0 = *problem.start();
    let (p0, pg) = ([x0[ix], x0[iy]], [g.center[ix], g.center[iy]]);
    let c = closest_on_segment(beacon, p0, pg);
    let off = (c[0] - beacon[0]).hypot(c[1] - beacon[1]);
    let len = (pg[0] - p0[0]).hypot(pg[1] - p0[1]);
    if !(beacon[0].is_finite() && beacon[1].is_finite()) || off <= 0.05 * len {
        return None;
    }
    let via = [
        beacon[0] + 0.1 * (c[0] - beacon[0]),
        beacon[1] + 0.1 * (c[1] - beacon[1]),
    ];
    let (l1, l2) = (
        (via[0] - p0[0]).hypot(via[1] - p0[1]),
        (pg[0] - via[0]).hypot(pg[1] - via[1]),
    );
    let split = l1 / (l1 + l2);
    let path = (0..=k)
        .map(|t| {
            let s = t as f64 / k as f64;
            let mut x = x0 + (g.center - x0) * s;
            let (a, b, f) = if s <= split {
                (p0, via, s / split)
            } else {
                (via, pg, (s - split) / (1.0 - split))
            };
            x[ix] = a[0] + (b[0] - a[0]) * f;
            x[iy] = a[1] + (b[1] - a[1]) * f;
            for z in problem.keep_out() {
                let r = z.planned_radius() * 1.05;
                let (px, py) = (x[ix] - z.center[0], x[iy] - z.center[1]);
                let d = px.hypot(py);
                if d < r && d > 0.0 {
                    x[ix] = z.center[0] + px * r / d;
                    x[iy] = z.center[1] + py * r / d;
                }
            }
            x
        })
        .collect();
    Some(path)
}
