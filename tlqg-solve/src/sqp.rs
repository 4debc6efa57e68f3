//! The SQP loop: evaluation, subproblem assembly, merit line search,
//! termination.

use crate::error::SolveError;
use crate::ipm::IpmBackend;
use crate::observer::{IterationRecord, Observer, TablePrinter};
use crate::plan::{Multipliers, Plan, Residuals, Status, Timings, Violation};
use crate::problem::{Problem, StageConstraints};
use crate::qp::{ConicBackend, ConicQp, QpStatus};
use crate::settings::{HessianMode, Settings};
use crate::transcription::{Layout, ObjFn, StageFn};
use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
use nalgebra::{DMatrix, SMatrix, SVector};
use std::time::Instant;
use tlqg_ad::{HessianWorkspace, JacobianWorkspace, hessian_weighted, jacobian};
use tlqg_model::check::DynamicsFn;
use tlqg_model::sym::{pack, sym_len};
use tlqg_model::{Cost, Dynamics, ModelError, Observation, StageTaylor};

/// Iterations without a fall in the violation after which a failed
/// subproblem means local infeasibility (see `Sqp::diagnose`).
const INFEASIBLE_WINDOW: usize = 5;
/// Growth of the control-block shift `mu` when the Riccati sweep fails
/// while the iterate is infeasible.
const MU_GROWTH: f64 = 10.0;
/// The same once the iterate is feasible (see [`Sqp::subproblem`]).
const MU_GROWTH_FEASIBLE: f64 = 2.0;

/// Feasible iterations in a row whose steps were cut or held at the trust
/// radius after which an excessive penalty is reset (see `Sqp::run`).
const CRAWL_ITERATIONS: usize = 10;
/// A penalty above this multiple of `max(multipliers, penalty_init)` is
/// excessive.
const PENALTY_EXCESS: f64 = 10.0;

/// The trust region never shrinks below this (in units of the control scale).
const MIN_RADIUS: f64 = 1e-8;
/// Feasible iterations without progress before the solve reports a stall.
const STALL_ITERATIONS: usize = 10;
/// Bound on the curvature scale of the activity-preserving augmentation.
const RHO_CAP: f64 = 1e4;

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
/// not converge (other than by the time limit) and the problem has keep-out
/// zones and a goal, it tries again, within the same wall-time limit, from
/// two detour guesses (straight to the goal, bent around
/// every zone in the way on one side, then on the other: the default guess
/// cannot choose a side of a zone that lies across the straight path). If
/// none of these converges, for every problem (with zones or without), it
/// tries the default and the detour guesses once more with open-loop trial
/// steps in the line search instead of the Riccati feedback ones (at large
/// noise, where the feedback trials crawl, these often converge; they are
/// the worse choice in general): up to six attempts, all within
/// `settings.max_time`. It returns the best plan: converged, then
/// feasible (both by the lowest objective), then the rest (by the
/// smallest constraint violation), with [`Plan::attempts`] and
/// [`Plan::total_iterations`] counting the starts. With [`Settings::multistart`] it tries
/// the detour guesses even when the default guess converges, and returns
/// the best of the converged plans. The subproblems go to [`IpmBackend`] (with Clarabel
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

/// [`solve`] (the default guess, then the detour retries, then the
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
fn track<M, S, C, G, const NX: usize, const NU: usize>(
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
fn attempt<M, S, C, G, const NX: usize, const NU: usize>(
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

/// The primal iterate: states and controls are free, covariances always
/// the exact recursion of the states and controls.
#[derive(Clone, Debug)]
pub(crate) struct Iterate<const NX: usize, const NU: usize> {
    pub(crate) x: Vec<SVector<f64, NX>>,
    pub(crate) u: Vec<SVector<f64, NU>>,
    pub(crate) p: Vec<SMatrix<f64, NX, NX>>,
    pub(crate) prior: Vec<SMatrix<f64, NX, NX>>,
}

/// A certified iterate kept while the solver takes one more step.
pub(crate) struct Certified<const NX: usize, const NU: usize> {
    it: Iterate<NX, NU>,
    meas: Measures,
    y: Vec<f64>,
    iters: usize,
}

/// Objective and constraint measures of an iterate.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Measures {
    pub(crate) objective: f64,
    /// l1 sum of violations (the merit function's penalty term).
    pub(crate) viol: f64,
    /// Largest violation.
    pub(crate) primal_inf: f64,
}

/// Per-stage derivative caches, allocated once.
pub(crate) struct StageCache {
    dval: Vec<f64>,
    djac: DMatrix<f64>,
    dhess: DMatrix<f64>,
    cgrad: Vec<f64>,
    sval: Vec<f64>,
    sjac: DMatrix<f64>,
    shess: DMatrix<f64>,
    oval: Vec<f64>,
    ojac: DMatrix<f64>,
    ohess: DMatrix<f64>,
    w: Vec<f64>,
    v: Vec<f64>,
}

pub(crate) struct Sqp<'a, M, S, C, G, const NX: usize, const NU: usize> {
    pub(crate) prob: &'a Problem<M, S, C, G, NX, NU>,
    pub(crate) set: &'a Settings,
    pub(crate) lay: Layout,
    pub(crate) it: Iterate<NX, NU>,
    pub(crate) meas: Measures,
    /// Multipliers in row order (covariance rows from the adjoint).
    pub(crate) y: Vec<f64>,
    pub(crate) stages: Vec<StageCache>,
    /// Every stage's model derivatives at the iterate (from
    /// [`Sqp::eval_first`]; the Hessians reuse them).
    pub(crate) taylors: Vec<StageTaylor<NX, NU>>,
    pub(crate) jws: JacobianWorkspace,
    pub(crate) hws: HessianWorkspace,
    pub(crate) penalty: f64,
    pub(crate) reg: f64,
    /// Levenberg-Marquardt shift of the reduced control Hessian.
    pub(crate) mu: f64,
    /// l1 norm of the dynamics gaps of the current iterate.
    pub(crate) gaps: f64,
    /// Rows whose augmentation biased the last (rejected) step.
    pub(crate) skip_aug: Vec<usize>,
    /// Trust-region radius on the controls, in units of `control_scale`.
    pub(crate) radius: f64,
    /// Per-component control scale: `r_u / sqrt(NU)`, else half the box
    /// width, else 1.
    pub(crate) control_scale: [f64; NU],

    /// Feedback gains `du = -K ds` of the last convexification sweep.
    pub(crate) gains: Vec<DMatrix<f64>>,
    /// The convexification sweep's buffers.
    pub(crate) sweep: Sweep,
    /// Buffers for the stage windows of [`Sqp::eval_hessians`] and their
    /// augmented copies in [`Sqp::subproblem`], reused across iterations.
    pub(crate) windows: Vec<DMatrix<f64>>,
    pub(crate) aug_windows: Vec<DMatrix<f64>>,
    /// Where the stage vectors' entries sit in a window.
    win_maps: WindowMaps,
    /// Whether the line search's trial controls follow the gains (the
    /// default) or move open loop.
    pub(crate) feedback_trials: bool,
    pub(crate) a_sym: SymbolicSparseColMat<usize>,
    pub(crate) a_ord: faer::sparse::Argsort<usize>,
    pub(crate) p_sym: SymbolicSparseColMat<usize>,
    pub(crate) p_ord: faer::sparse::Argsort<usize>,
    pub(crate) a_vals: Vec<f64>,
    pub(crate) p_vals: Vec<f64>,
    pub(crate) q: Vec<f64>,
    pub(crate) b: Vec<f64>,
    pub(crate) start: Instant,
    pub(crate) timings: Timings,
    pub(crate) history: Vec<IterationRecord>,
}

/// A convexifying term added to a subproblem (see `Sqp::augment`). Its
/// entries are `(column, window index in stage t's window, value)`.
#[derive(Clone, Debug)]
pub(crate) enum Aug {
    /// `rho/2 (g + a^T d)^2` for the non-negative row `row`.
    Row {
        row: usize,
        t: usize,
        rho: f64,
        g: f64,
        a: Vec<(usize, usize, f64)>,
    },
    /// `kappa/2 (|v + dv|^2 - r^2)` for the cone starting at `row`.
    Ball {
        row: usize,
        t: usize,
        kappa: f64,
        radius: f64,
        v: Vec<(usize, usize, f64)>,
    },
}

impl Aug {
    /// The first row of the term's constraint.
    fn row(&self) -> usize {
        match self {
            Aug::Row { row, .. } | Aug::Ball { row, .. } => *row,
        }
    }
}

/// Collects `(row, col)` pairs or values in one fixed order.
enum Emit<'v> {
    Pattern(Vec<Pair<usize, usize>>),
    Values(&'v mut Vec<f64>),
}

impl Emit<'_> {
    #[inline]
    fn push(&mut self, row: usize, col: usize, val: f64) {
        match self {
            Emit::Pattern(p) => p.push(Pair { row, col }),
            Emit::Values(v) => v.push(val),
        }
    }
}

/// Adds the column-major `n x n` matrix `src` (`n = map.len()`) into the
/// column-major `nwin x nwin` window `dst`, entry `(a, b)` at
/// `(map[a], map[b])`.
fn scatter_add(src: &[f64], map: &[usize], dst: &mut [f64], nwin: usize) {
    let n = map.len();
    for (b, &wb) in map.iter().enumerate() {
        let (col, out) = (
            &src[b * n..(b + 1) * n],
            &mut dst[wb * nwin..(wb + 1) * nwin],
        );
        for (&v, &wa) in col.iter().zip(map) {
            out[wa] += v;
        }
    }
}

fn non_finite(what: &str, step: usize) -> Status {
    Status::NonFiniteEvaluation {
        step,
        what: what.into(),
    }
}

impl<'a, M, S, C, G, const NX: usize, const NU: usize> Sqp<'a, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    pub(crate) fn new(
        prob: &'a Problem<M, S, C, G, NX, NU>,
        set: &'a Settings,
        guess: InitialGuess<'_, NX, NU>,
    ) -> Result<Self, SolveError> {
        let lay = Layout::new(prob);
        let k = lay.k;
        let (u, x_guess, y_guess) = match guess {
            InitialGuess::Default => (vec![SVector::zeros(); k], None, None),
            InitialGuess::Controls(c) => {
                if c.len() != k {
                    return Err(SolveError::Guess {
                        what: "controls".into(),
                        expected: k,
                        got: c.len(),
                    });
                }
                (c.to_vec(), None, None)
            }
            InitialGuess::States(xs) => {
                if xs.len() != k + 1 {
                    return Err(SolveError::Guess {
                        what: "states".into(),
                        expected: k + 1,
                        got: xs.len(),
                    });
                }
                for (t, xt) in xs.iter().enumerate() {
                    for i in 0..NX {
                        if !xt[i].is_finite() {
                            return Err(SolveError::InitialGuess(ModelError::NonFinite {
                                what: format!("initial state x[{t}][{i}]"),
                                value: xt[i],
                            }));
                        }
                    }
                }
                (vec![SVector::zeros(); k], Some(xs.to_vec()), None)
            }
            InitialGuess::Warm(plan) => {
                if plan.controls.len() != k || plan.states.len() != k + 1 {
                    return Err(SolveError::Guess {
                        what: "controls".into(),
                        expected: k,
                        got: plan.controls.len(),
                    });
                }
                (
                    plan.controls.clone(),
                    Some(plan.states.clone()),
                    Some(plan.multipliers.clone()),
                )
            }
        };
        for (t, ut) in u.iter().enumerate() {
            for i in 0..NU {
                if !ut[i].is_finite() {
                    return Err(SolveError::InitialGuess(ModelError::NonFinite {
                        what: format!("initial control u[{t}][{i}]"),
                        value: ut[i],
                    }));
                }
            }
        }
        // States: rolled out from the controls unless warm-started.
        let x = match x_guess {
            Some(mut xs) => {
                xs[0] = prob.start;
                xs
            }
            None => {
                let traj = prob
                    .model
                    .rollout(&prob.start, &u)
                    .map_err(SolveError::InitialGuess)?;
                traj.states
            }
        };
        let p0 = *prob.model.initial_covariance();
        let mut it = Iterate {
            x,
            u,
            p: vec![p0; k + 1],
            prior: vec![p0; k + 1],
        };
        rollout_cov(prob, &mut it).map_err(|(step, what)| {
            SolveError::InitialGuess(ModelError::NonFiniteEvaluation {
                what,
                step,
                value: f64::NAN,
            })
        })?;
        let (nw, nv) = (lay.nw(), lay.nv());
        let no = 1 + lay.nk + lay.ng;
        let ns = NX + sym_len(NX);
        let stages = (0..k)
            .map(|_| StageCache {
                dval: vec![0.0; NX],
                djac: DMatrix::zeros(NX, NX + NU),
                dhess: DMatrix::zeros(NX + NU, NX + NU),
                cgrad: vec![0.0; nw],
                sval: vec![0.0; ns],
                sjac: DMatrix::zeros(ns, nw),
                shess: DMatrix::zeros(nw, nw),
                oval: vec![0.0; no],
                ojac: DMatrix::zeros(no, nv),
                ohess: DMatrix::zeros(nv, nv),
                w: vec![0.0; nw],
                v: vec![0.0; nv],
            })
            .collect();
        let mut s = Self {
            prob,
            set,
            y: vec![0.0; lay.rows],
            it,
            meas: Measures::default(),
            stages,
            taylors: Vec::new(),
            jws: JacobianWorkspace::new(),
            hws: HessianWorkspace::new(),
            penalty: set.penalty_init,
            reg: set.regularization,
            mu: 0.0,
            gains: vec![DMatrix::zeros(NU, NX + sym_len(NX)); lay.k],
            sweep: Sweep::default(),
            windows: Vec::new(),
            aug_windows: Vec::new(),
            win_maps: WindowMaps {
                w: (0..lay.nw()).map(|a| lay.wmap(a)).collect(),
                v: (0..lay.nv()).map(|a| lay.vmap(a)).collect(),
                d: (0..NX + NU).collect(),
            },
            feedback_trials: true,
            gaps: 0.0,
            skip_aug: Vec::new(),
            radius: set.trust_region_init,
            control_scale: control_scale(prob),

            a_sym: SymbolicSparseColMat::try_new_from_indices(1, 1, &[])
                .expect("empty")
                .0,
            a_ord: SymbolicSparseColMat::try_new_from_indices(1, 1, &[])
                .expect("empty")
                .1,
            p_sym: SymbolicSparseColMat::try_new_from_indices(1, 1, &[])
                .expect("empty")
                .0,
            p_ord: SymbolicSparseColMat::try_new_from_indices(1, 1, &[])
                .expect("empty")
                .1,
            a_vals: Vec::new(),
            p_vals: Vec::new(),
            q: vec![0.0; lay.n],
            b: vec![0.0; lay.rows],
            lay,
            start: Instant::now(),
            timings: Timings::default(),
            history: Vec::new(),
        };
        s.build_patterns();
        if let Some(mult) = y_guess {
            s.warm_duals(&mult);
        }
        s.meas = measure(prob, &s.lay, &s.it);
        Ok(s)
    }

    /// Fixes the sparsity patterns of `A` and `P` once.
    fn build_patterns(&mut self) {
        let mut e = Emit::Pattern(Vec::new());
        self.emit_a(&mut e);
        let Emit::Pattern(pairs) = e else {
            unreachable!()
        };
        let (sym, ord) =
            SymbolicSparseColMat::try_new_from_indices(self.lay.rows, self.lay.n, &pairs)
                .expect("A pattern");
        self.a_sym = sym;
        self.a_ord = ord;
        let mut e = Emit::Pattern(Vec::new());
        let nz = NX + self.lay.m + NU;
        let blocks = vec![DMatrix::zeros(nz, nz); self.lay.k];
        self.emit_p(&blocks, &mut e);
        let Emit::Pattern(pairs) = e else {
            unreachable!()
        };
        let (sym, ord) = SymbolicSparseColMat::try_new_from_indices(self.lay.n, self.lay.n, &pairs)
            .expect("P pattern");
        self.p_sym = sym;
        self.p_ord = ord;
    }

    fn warm_duals(&mut self, mult: &Multipliers<NX>) {
        let l = &self.lay;
        for t in 1..=l.k {
            if let Some(d) = mult.dynamics.get(t - 1) {
                for i in 0..NX {
                    self.y[l.dyn_row(t) + i] = d[i];
                }
            }
            if let Some(z) = mult.keep_out.get(t - 1) {
                for (j, zj) in z.iter().enumerate().take(l.nk) {
                    self.y[l.keep_row(t, j)] = *zj;
                }
            }
            if l.has_ctrl
                && let Some(c) = mult.control.get(t - 1)
            {
                for (i, ci) in c.iter().enumerate().take(1 + NU) {
                    self.y[l.ctrl_row(t) + i] = *ci;
                }
            }
        }
        if let (true, Some(g)) = (l.has_goal, &mult.goal) {
            for (i, gi) in g.iter().enumerate().take(1 + NX) {
                self.y[l.goal_row() + i] = *gi;
            }
        }
    }

    /// Stage inputs `w` and `v` of the current iterate.
    fn fill_inputs(&mut self) {
        let m = sym_len(NX);
        for t in 1..=self.lay.k {
            let c = &mut self.stages[t - 1];
            c.w[..NX].copy_from_slice(self.it.x[t - 1].as_slice());
            c.w[NX..NX + NU].copy_from_slice(self.it.u[t - 1].as_slice());
            pack(&self.it.p[t - 1], &mut c.w[NX + NU..NX + NU + m]);
            c.w[NX + NU + m..].copy_from_slice(self.it.x[t].as_slice());
            c.v[..NX].copy_from_slice(self.it.x[t].as_slice());
            pack(&self.it.p[t], &mut c.v[NX..NX + m]);
            c.v[NX + m..].copy_from_slice(self.it.u[t - 1].as_slice());
        }
    }

    /// First derivatives of every stage (timed into the evaluation time).
    /// Returns a status if anything is not finite.
    pub(crate) fn eval_first(&mut self) -> Result<(), Status> {
        let te = Instant::now();
        let out = self.first_derivatives();
        self.timings.evaluation += te.elapsed().as_secs_f64();
        out
    }

    fn first_derivatives(&mut self) -> Result<(), Status> {
        self.fill_inputs();
        let prob = self.prob;
        // The model's derivatives to third order serve the exact Hessian
        // too; without it, nested duals are cheaper.
        let lifted = self.set.hessian == HessianMode::Exact;
        if !lifted {
            self.taylors.clear();
        }
        for t in 1..=self.lay.k {
            let c = &mut self.stages[t - 1];
            if lifted {
                // (In place: the storage, also of the forward sweeps the
                // Hessian reuses, is kept from one iterate to the next.)
                match self.taylors.get_mut(t - 1) {
                    Some(tay) => prob.model.refresh_stage_taylor(&c.w, tay),
                    None => self.taylors.push(prob.model.stage_taylor(&c.w)),
                }
            }
            jacobian(
                &StageFn::new(&prob.model, self.taylors.get(t - 1)),
                &c.w,
                &mut c.sval,
                &mut c.sjac,
                &mut self.jws,
            );
            jacobian(
                &ObjFn { p: prob, t },
                &c.v,
                &mut c.oval,
                &mut c.ojac,
                &mut self.jws,
            );
            if c.sjac.as_slice().iter().any(|v| !v.is_finite()) {
                return Err(non_finite("Jacobian of the dynamics or covariance step", t));
            }
            if c.ojac.as_slice().iter().any(|v| !v.is_finite())
                || c.oval.iter().any(|v| !v.is_finite())
            {
                return Err(non_finite("cost or constraint gradient", t));
            }
        }
        Ok(())
    }

    /// Multipliers of the equality rows (dynamics and covariance) at the
    /// current iterate, by the adjoint (costate) recursion: given the
    /// inequality and cone multipliers, they make the Lagrangian gradient
    /// vanish in every state and covariance variable.
    pub(crate) fn multipliers(&mut self, a: &SparseColMat<usize, f64>) {
        let l = &self.lay;
        let (k, m) = (l.k, l.m);
        let ar = a.as_ref();
        let sym = ar.symbolic();
        let (cp, ri, vals) = (sym.col_ptr(), sym.row_idx(), ar.val());
        let tr = l.tr_rows();
        let mut r = self.q[..l.n_main].to_vec();
        for j in 0..l.n_main {
            for kk in cp[j]..cp[j + 1] {
                if ri[kk] >= l.n_eq && !tr.contains(&ri[kk]) {
                    r[j] += vals[kk] * self.y[ri[kk]];
                }
            }
        }
        let mut lx_next = [0.0; NX];
        let mut lp_next = vec![0.0; m];
        let (mut rp, mut lp) = (vec![0.0; m], vec![0.0; m]);
        let mut rx = [0.0; NX];
        let mut lx = [0.0; NX];
        for t in (1..=k).rev() {
            rp.copy_from_slice(&r[l.col_p(t)..l.col_p(t) + m]);
            rx.copy_from_slice(&r[l.col_x(t)..l.col_x(t) + NX]);
            if t < k {
                let sj = &self.stages[t].sjac;
                for i in 0..m {
                    for rr in 0..m {
                        rp[i] -= sj[(NX + rr, NX + NU + i)] * lp_next[rr];
                    }
                }
                for i in 0..NX {
                    for rr in 0..NX {
                        rx[i] -= sj[(rr, i)] * lx_next[rr];
                    }
                    for rr in 0..m {
                        rx[i] -= sj[(NX + rr, i)] * lp_next[rr];
                    }
                }
            }
            for (o, v) in lp.iter_mut().zip(&rp) {
                *o = -v;
            }
            let sj = &self.stages[t - 1].sjac;
            for i in 0..NX {
                for rr in 0..m {
                    rx[i] -= sj[(NX + rr, NX + NU + m + i)] * lp[rr];
                }
            }
            for (o, v) in lx.iter_mut().zip(&rx) {
                *o = -v;
            }
            let (dr, cr) = (l.dyn_row(t), l.cov_row(t));
            self.y[dr..dr + NX].copy_from_slice(&lx);
            self.y[cr..cr + m].copy_from_slice(&lp);
            lx_next = lx;
            std::mem::swap(&mut lp_next, &mut lp);
        }
    }

    /// Exact second derivatives of the Lagrangian, one window
    /// `[x_{t-1}, P_{t-1}, u_{t-1}, x_t, P_t]` per stage.
    pub(crate) fn eval_hessians(&mut self) -> Result<Vec<DMatrix<f64>>, Status> {
        let prob = self.prob;
        let l = self.lay.clone();
        let nwin = l.nwin();
        let exact = self.set.hessian == HessianMode::Exact;
        // (The buffers of the previous iteration's windows, when returned.)
        let mut windows = std::mem::take(&mut self.windows);
        windows.resize_with(l.k, || DMatrix::zeros(nwin, nwin));
        let (wm, vm, dm) = (&self.win_maps.w, &self.win_maps.v, &self.win_maps.d);
        let mut wd = [0.0; NX];
        let mut wc = vec![0.0; l.m];
        let mut wts = vec![0.0; 1 + l.nk + l.ng];
        for t in 1..=l.k {
            // (Owned while it is filled: the compiler then keeps its shape
            // in registers.)
            let mut hw = std::mem::take(&mut windows[t - 1]);
            hw.as_mut_slice().fill(0.0);
            let c = &mut self.stages[t - 1];
            if exact {
                // Dynamics: -lambda_dyn . f over (x_{t-1}, u_{t-1}), second-order forward.
                for (i, v) in wd.iter_mut().enumerate() {
                    *v = -self.y[l.dyn_row(t) + i];
                }
                hessian_weighted(
                    &DynamicsFn::<M, NX, NU>(prob.model.dynamics()),
                    &c.w[..NX + NU],
                    &wd,
                    &mut c.dval,
                    &mut c.djac,
                    &mut c.dhess,
                    &mut self.hws,
                );
                // Covariance: -lambda_cov . Phi over w, forward over reverse,
                // with the model's derivatives taken by `eval_first` here.
                for (i, v) in wc.iter_mut().enumerate() {
                    *v = -self.y[l.cov_row(t) + i];
                }
                debug_assert_eq!(self.taylors[t - 1].point(), &c.w[..]);
                prob.model.covariance_step_hessian_at(
                    &self.taylors[t - 1],
                    &wc,
                    &mut c.cgrad,
                    &mut c.shess,
                    &mut self.jws,
                );
                if c.shess
                    .as_slice()
                    .iter()
                    .chain(c.dhess.as_slice())
                    .any(|v| !v.is_finite())
                {
                    return Err(non_finite("Hessian of the dynamics or covariance step", t));
                }
                // (x_{t-1}, u_{t-1}) lead the stage vector `w`.
                scatter_add(c.dhess.as_slice(), dm, c.shess.as_mut_slice(), l.nw());
                scatter_add(c.shess.as_slice(), wm, hw.as_mut_slice(), nwin);
            }
            wts.fill(0.0);
            wts[0] = 1.0;
            if exact {
                for j in 0..l.nk {
                    wts[1 + j] = self.y[l.keep_row(t, j)];
                }
                for i in 0..l.ng {
                    wts[1 + l.nk + i] = self.y[l.user_row(t, i)];
                }
            }
            hessian_weighted(
                &ObjFn { p: prob, t },
                &c.v,
                &wts,
                &mut c.oval,
                &mut c.ojac,
                &mut c.ohess,
                &mut self.hws,
            );
            if c.ohess.as_slice().iter().any(|v| !v.is_finite()) {
                return Err(non_finite("Hessian of the cost or constraints", t));
            }
            scatter_add(c.ohess.as_slice(), vm, hw.as_mut_slice(), nwin);
            windows[t - 1] = hw;
        }
        Ok(windows)
    }

    /// Convexifying terms that leave the subproblem's solution unchanged
    /// as long as their constraints stay active: for every active linearised
    /// inequality `g + a^T d <= 0`, the square `rho/2 (g + a^T d)^2` (zero,
    /// with zero gradient, while active); for every active ball
    /// `|v + dv| <= r` with cone dual `z0`, `kappa/2 (|v + dv|^2 - r^2)` with
    /// `kappa = 0.9 z0 / r` (zero on the sphere, its gradient normal to it,
    /// so only the cone's dual moves). Active: a positive multiplier and
    /// (nearly) binding at the iterate.
    pub(crate) fn augmentation(&self, windows: &[DMatrix<f64>]) -> Vec<Aug> {
        let l = &self.lay;
        let m = l.m;
        let mut augs = Vec::new();
        let xo = NX + m + NU; // window offset of x_t
        let uo = NX + m; // window offset of u_{t-1}
        let active = |z: f64| z > 1e-10 * self.penalty.max(1.0);
        const NEAR: f64 = 1e-2;
        for t in 1..=l.k {
            let c = &self.stages[t - 1];
            // Above the stage's curvature, but bounded: a weight of the
            // covariance Hessians' size (1e6 at eps = 0.01) makes the
            // subproblem so ill-conditioned that its multipliers no longer
            // certify the KKT conditions (measured: eps 1e-3 and 1e-2 stalled
            // uncapped, converge capped).
            // (Computed at the stage's first active row only: the scan of
            // the window is the costly part of this loop.)
            let mut rho_cell = None;
            let mut rho = || {
                *rho_cell.get_or_insert_with(|| 10.0 * (1.0 + windows[t - 1].amax()).min(RHO_CAP))
            };
            for j in 0..l.nk {
                let g = c.oval[1 + j];
                if active(self.y[l.keep_row(t, j)]) && g >= -NEAR {
                    let a = (0..NX)
                        .map(|i| (l.col_x(t) + i, xo + i, c.ojac[(1 + j, i)]))
                        .collect();
                    augs.push(Aug::Row {
                        row: l.keep_row(t, j),
                        t,
                        rho: rho(),
                        g,
                        a,
                    });
                }
            }
            for i in 0..l.ng {
                let r = 1 + l.nk + i;
                let g = c.oval[r];
                if active(self.y[l.user_row(t, i)]) && g >= -NEAR {
                    // v = [x_t, P_t, u_{t-1}]; user constraints use x_t and u_{t-1}.
                    let a = (0..NX)
                        .map(|j| (l.col_x(t) + j, xo + j, c.ojac[(r, j)]))
                        .chain((0..NU).map(|j| (l.col_u(t) + j, uo + j, c.ojac[(r, NX + m + j)])))
                        .collect();
                    augs.push(Aug::Row {
                        row: l.user_row(t, i),
                        t,
                        rho: rho(),
                        g,
                        a,
                    });
                }
            }
            for (idx, &(i, upper, bound)) in l.bx.iter().enumerate() {
                let (g, s) = if upper {
                    (self.it.x[t][i] - bound, 1.0)
                } else {
                    (bound - self.it.x[t][i], -1.0)
                };
                if active(self.y[l.bx_row(t, idx)]) && g >= -NEAR {
                    augs.push(Aug::Row {
                        row: l.bx_row(t, idx),
                        t,
                        rho: rho(),
                        g,
                        a: vec![(l.col_x(t) + i, xo + i, s)],
                    });
                }
            }
            for (idx, &(i, upper, bound)) in l.bu.iter().enumerate() {
                let u = self.it.u[t - 1][i];
                let (g, s) = if upper {
                    (u - bound, 1.0)
                } else {
                    (bound - u, -1.0)
                };
                if active(self.y[l.bu_row(t, idx)]) && g >= -NEAR {
                    augs.push(Aug::Row {
                        row: l.bu_row(t, idx),
                        t,
                        rho: rho(),
                        g,
                        a: vec![(l.col_u(t) + i, uo + i, s)],
                    });
                }
            }
            if let (true, Some(r)) = (l.has_ctrl, self.prob.control_radius) {
                let z0 = self.y[l.ctrl_row(t)];
                if active(z0) && self.it.u[t - 1].norm() >= r * (1.0 - NEAR) {
                    let v = (0..NU)
                        .map(|i| (l.col_u(t) + i, uo + i, self.it.u[t - 1][i]))
                        .collect();
                    augs.push(Aug::Ball {
                        row: l.ctrl_row(t),
                        t,
                        kappa: 0.9 * z0 / r,
                        radius: r,
                        v,
                    });
                }
            }
        }
        if let Some(g) = &self.prob.goal {
            let z0 = self.y[l.goal_row()];
            let k = l.k;
            if active(z0) && (self.it.x[k] - g.center).norm() >= g.planned_radius() * (1.0 - NEAR) {
                let v = (0..NX)
                    .map(|i| (l.col_x(k) + i, xo + i, self.it.x[k][i] - g.center[i]))
                    .collect();
                augs.push(Aug::Ball {
                    row: l.goal_row(),
                    t: k,
                    kappa: 0.9 * z0 / g.planned_radius(),
                    radius: g.planned_radius(),
                    v,
                });
            }
        }
        augs.retain(|g| !self.skip_aug.contains(&g.row()));
        augs
    }

    /// Adds the terms' curvature to the windows; returns their linear part.
    pub(crate) fn apply_augmentation(
        &self,
        augs: &[Aug],
        windows: &mut [DMatrix<f64>],
    ) -> Vec<f64> {
        let mut lin = vec![0.0; self.lay.n];
        for aug in augs {
            match aug {
                Aug::Row { t, rho, g, a, .. } => {
                    let hw = &mut windows[t - 1];
                    for &(ci, wi, vi) in a {
                        for &(_, wj, vj) in a {
                            hw[(wi, wj)] += rho * vi * vj;
                        }
                        lin[ci] += rho * g * vi;
                    }
                }
                Aug::Ball { t, kappa, v, .. } => {
                    let hw = &mut windows[t - 1];
                    for &(ci, wi, vi) in v {
                        hw[(wi, wi)] += kappa;
                        lin[ci] += kappa * vi;
                    }
                }
            }
        }
        lin
    }

    /// Assembles and solves the subproblem at the current iterate, with or
    /// without the convexifying augmentation (raising the shift `mu` until
    /// the Riccati sweep succeeds).
    fn subproblem(
        &mut self,
        windows: &[DMatrix<f64>],
        a: &SparseColMat<usize, f64>,
        augs: &[Aug],
        backend: &mut dyn ConicBackend,
    ) -> Result<crate::qp::QpSolution, Status> {
        let te = Instant::now();
        let mut aw = std::mem::take(&mut self.aug_windows);
        aw.resize_with(windows.len(), || DMatrix::zeros(0, 0));
        for (d, w) in aw.iter_mut().zip(windows) {
            if d.shape() == w.shape() {
                d.copy_from(w);
            } else {
                *d = w.clone();
            }
        }
        let mut windows = aw;
        let aug = self.apply_augmentation(augs, &mut windows);
        let mut qcorr = vec![0.0; self.lay.n];
        let mut sweep = std::mem::take(&mut self.sweep);
        self.prepare_sweep(&windows, &mut sweep);
        loop {
            let mut gains = std::mem::take(&mut self.gains);
            let ok = self.convexify(self.mu, &mut qcorr, &mut gains, &mut sweep);
            self.gains = gains;
            if ok {
                break;
            }
            if self.mu >= 1e10 {
                // Typically multipliers grown without bound while the
                // iterate is stuck infeasible.
                return Err(Status::SubproblemFailed(
                    "the reduced Hessian is not positive definite for any regularisation up to 1e10 (multipliers have grown without bound)".into(),
                ));
            }
            // Tenfold while infeasible (robust from the guess); twofold once
            // feasible, so that the shift stays near the least the sweep
            // needs: a shift several times too large damps every step like
            // a proximal term and made the feasible phase crawl (paper-car
            // K = 20, 80, 320: 38, 34, 37 iterations with tenfold, 31, 26,
            // 27 with twofold; 620 against 510 over 17 cases of K and eps).
            let growth = if self.meas.primal_inf <= self.set.tol_primal {
                MU_GROWTH_FEASIBLE
            } else {
                MU_GROWTH
            };
            self.mu = (self.mu * growth).max(1e-6);
        }
        let p = self.assemble_p(&sweep.blocks);
        self.sweep = sweep;
        self.aug_windows = windows;
        let qqp: Vec<f64> = (0..self.lay.n)
            .map(|i| self.q[i] + qcorr[i] + aug[i])
            .collect();
        self.timings.evaluation += te.elapsed().as_secs_f64();
        let tq = Instant::now();
        let qp = ConicQp {
            p: p.as_ref(),
            q: &qqp,
            a: a.as_ref(),
            b: &self.b,
            cones: &self.lay.cones,
        };
        let sol = backend.solve(&qp);
        self.timings.subproblem += tq.elapsed().as_secs_f64();
        Ok(sol)
    }

    /// Whether an augmented constraint is still active at the step `d`.
    fn augmentation_holds(d: &[f64], aug: &Aug) -> bool {
        match aug {
            Aug::Row { g, a, .. } => g + a.iter().map(|&(c, _, v)| v * d[c]).sum::<f64>() > -1e-7,
            Aug::Ball { radius, v, .. } => {
                v.iter()
                    .map(|&(c, _, vi)| (vi + d[c]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    > radius - 1e-7
            }
        }
    }

    /// The subproblem's duals belong to the augmented objective; shift
    /// them back to the multipliers of the true one (see [`Sqp::augment`]).
    fn unaugment_duals(z: &mut [f64], d: &[f64], augs: &[Aug]) {
        for a in augs {
            match a {
                Aug::Row { row, rho, g, a, .. } => {
                    let lin: f64 = g + a.iter().map(|&(c, _, v)| v * d[c]).sum::<f64>();
                    z[*row] = (z[*row] + rho * lin).max(0.0);
                }
                Aug::Ball {
                    row,
                    kappa,
                    radius,
                    v,
                    ..
                } => {
                    z[*row] += kappa * radius;
                    for (i, &(c, _, vi)) in v.iter().enumerate() {
                        z[row + 1 + i] -= kappa * (vi + d[c]);
                    }
                }
            }
        }
    }

    /// The part of the convexification sweep (see [`Sqp::convexify`]) that
    /// does not depend on the shift `mu`, once per subproblem: per stage
    /// the linearised augmented dynamics `s_t = F z + cbar` (`z =
    /// (x_{t-1}, P_{t-1}, u_{t-1})`), the window's blocks symmetrised, `Q0
    /// = W11 + W12 F + F^T W21` and `lin0 = W12 cbar`.
    pub(crate) fn prepare_sweep(&self, windows: &[DMatrix<f64>], sweep: &mut Sweep) {
        let l = &self.lay;
        // (A constant once monomorphised, so the small loops below are
        // unrolled and vectorised for their fixed lengths.)
        let m = sym_len(NX);
        debug_assert_eq!(m, l.m);
        let ns = NX + m;
        let nz = ns + NU;
        sweep.fit(l.k, ns, nz);
        let Sweep { prep, work: ws, .. } = sweep;
        for t in 1..=l.k {
            let sj = &self.stages[t - 1].sjac;
            // F (column-major, `ns x nz`; its zero block, the first NX rows
            // of the P columns, is never written) and cbar.
            let f = &mut prep.f[(t - 1) * ns * nz..t * ns * nz];
            for i in 0..NX {
                for j in 0..NX {
                    f[i + j * ns] = sj[(i, j)];
                }
                for j in 0..NU {
                    f[i + (ns + j) * ns] = sj[(i, NX + j)];
                }
            }
            let cbar = &mut prep.cbar[(t - 1) * ns..t * ns];
            for i in 0..NX {
                cbar[i] = self.b[l.dyn_row(t) + i];
            }
            for r in 0..m {
                let row = NX + r;
                let jxn = |i: usize| sj[(row, NX + NU + m + i)];
                for j in 0..NX {
                    let mut acc = sj[(row, j)];
                    for i in 0..NX {
                        acc += jxn(i) * sj[(i, j)];
                    }
                    f[row + j * ns] = acc;
                }
                for j in 0..m {
                    f[row + (NX + j) * ns] = sj[(row, NX + NU + j)];
                }
                for j in 0..NU {
                    let mut acc = sj[(row, NX + j)];
                    for i in 0..NX {
                        acc += jxn(i) * sj[(i, NX + j)];
                    }
                    f[row + (ns + j) * ns] = acc;
                }
                let mut acc = self.b[l.cov_row(t) + r];
                for i in 0..NX {
                    acc += jxn(i) * cbar[i];
                }
                cbar[row] = acc;
            }
            // The window's blocks over z (W11), z and s (W12) and s (W22),
            // symmetrised.
            let w = &windows[t - 1];
            let w22 = &mut prep.w22[(t - 1) * ns * ns..t * ns * ns];
            for j in 0..ns {
                for i in 0..ns {
                    w22[i + j * ns] = 0.5 * (w[(nz + i, nz + j)] + w[(nz + j, nz + i)]);
                }
            }
            let w12 = &mut ws.w12;
            for k in 0..ns {
                for i in 0..nz {
                    w12[i + k * nz] = 0.5 * (w[(i, nz + k)] + w[(nz + k, i)]);
                }
            }
            // S = W12 F (`nz x nz`), then Q0 = W11 + S + S^T.
            let s = &mut ws.s;
            times_f(w12, nz, f, NX, ns, s);
            let q0 = &mut prep.q0[(t - 1) * nz * nz..t * nz * nz];
            for j in 0..nz {
                for i in 0..=j {
                    let v = 0.5 * (w[(i, j)] + w[(j, i)]) + s[i + j * nz] + s[j + i * nz];
                    q0[i + j * nz] = v;
                    q0[j + i * nz] = v;
                }
            }
            cols_times(w12, nz, cbar, 0..ns, &mut prep.lin0[(t - 1) * nz..t * nz]);
        }
    }

    /// Structure-preserving convexification (a backward Riccati sweep in the
    /// augmented state `s = (x, P)`), on the stages [`Sqp::prepare_sweep`]
    /// left in `sweep`: returns, per stage, a positive semidefinite
    /// Hessian block over `(x_{t-1}, P_{t-1}, u_{t-1})` and a linear
    /// correction, such that on the linearised dynamics the QP objective
    /// equals the exact one plus `mu/2 |du|^2`. Fails when, with this
    /// `mu`, a stage's reduced Hessian in the controls is not safely
    /// positive definite (the caller raises `mu`).
    pub(crate) fn convexify(
        &self,
        mu: f64,
        qcorr: &mut [f64],
        gains: &mut [DMatrix<f64>],
        sweep_out: &mut Sweep,
    ) -> bool {
        let l = &self.lay;
        // (A constant once monomorphised, as in `prepare_sweep`.)
        let m = sym_len(NX);
        debug_assert_eq!(m, l.m);
        let ns = NX + m;
        let nz = ns + NU;
        debug_assert_eq!(sweep_out.prep.cbar.len(), l.k * ns, "prepare_sweep first");
        // The buffers as locals for the sweep (as owned values the
        // compiler keeps their shapes in registers), put back after it.
        let Sweep {
            mut blocks,
            mut v,
            prep,
            work: mut ws,
        } = std::mem::take(sweep_out);
        v.fill(0.0);
        qcorr.fill(0.0);
        let ok = 'sweep: {
            for t in (1..=l.k).rev() {
                let f = &prep.f[(t - 1) * ns * nz..t * ns * nz];
                let cbar = &prep.cbar[(t - 1) * ns..t * ns];
                let w22 = &prep.w22[(t - 1) * ns * ns..t * ns * ns];
                // Q = Q0 + F^T M F and lin = lin0 + F^T M cbar with M = W22 + V.
                let (mm, mf, mc, q, lin) = (
                    &mut ws.m[..],
                    &mut ws.mf[..],
                    &mut ws.mc[..],
                    &mut ws.q[..],
                    &mut ws.lin[..],
                );
                for ((o, &a), &b) in mm.iter_mut().zip(w22).zip(&v[..]) {
                    *o = a + b;
                }
                times_f(mm, ns, f, NX, ns, mf);
                cols_times(mm, ns, cbar, 0..ns, mc);
                // Q's upper triangle (dot products of F's and MF's
                // columns), mirrored.
                let q0 = &prep.q0[(t - 1) * nz * nz..t * nz * nz];
                for j in 0..nz {
                    let mfj = &mf[j * ns..(j + 1) * ns];
                    for i in 0..=j {
                        let qv = q0[i + j * nz] + f_col_dot(f, i, NX, ns, mfj);
                        q[i + j * nz] = qv;
                        q[j + i * nz] = qv;
                    }
                }
                let lin0 = &prep.lin0[(t - 1) * nz..t * nz];
                for (i, (o, &a)) in lin.iter_mut().zip(lin0).enumerate() {
                    *o = a + f_col_dot(f, i, NX, ns, mc);
                }
                let qa = |i: usize, j: usize| q[i + j * nz];
                // The reduced Hessian in the controls must be safely positive definite.
                let quu = SMatrix::<f64, NU, NU>::from_fn(|i, j| {
                    qa(ns + i, ns + j) + if i == j { mu } else { 0.0 }
                });
                // Smallest eigenvalue above the margin: Quu - margin I has a
                // Cholesky factor.
                if !quu.iter().all(|v| v.is_finite()) {
                    break 'sweep false;
                }
                let margin = 1e-8 * quu.amax().max(1e-8);
                if (quu - SMatrix::<f64, NU, NU>::identity() * margin)
                    .cholesky()
                    .is_none()
                {
                    break 'sweep false;
                }
                let Some(chol) = quu.cholesky() else {
                    break 'sweep false;
                };
                // K = Quu^-1 Qus, column by column.
                let kg = &mut gains[t - 1];
                for j in 0..ns {
                    let col = chol.solve(&SVector::<f64, NU>::from_fn(|i, _| qa(ns + i, j)));
                    for i in 0..NU {
                        kg[(i, j)] = col[i];
                    }
                }
                // V_{t-1} = Qss - Qus^T K (symmetrised) and the stage's block.
                let blk = &mut blocks[t - 1];
                for j in 0..ns {
                    for i in 0..=j {
                        let mut top = 0.0;
                        let mut top_t = 0.0;
                        for r in 0..NU {
                            top += qa(ns + r, i) * kg[(r, j)];
                            top_t += qa(ns + r, j) * kg[(r, i)];
                        }
                        let tsym = 0.5 * (top + top_t);
                        let vs = qa(i, j) - tsym;
                        v[i + j * ns] = vs;
                        v[j + i * ns] = vs;
                        blk[(i, j)] = tsym;
                        blk[(j, i)] = tsym;
                    }
                    for r in 0..NU {
                        blk[(j, ns + r)] = qa(ns + r, j);
                        blk[(ns + r, j)] = qa(ns + r, j);
                    }
                }
                for j in 0..NU {
                    for i in 0..NU {
                        blk[(ns + i, ns + j)] = quu[(i, j)];
                    }
                }
                // Linear correction on this stage's variables.
                if t == 1 {
                    for i in 0..NU {
                        qcorr[l.col_u(1) + i] += lin[ns + i];
                    }
                } else {
                    for a in 0..nz {
                        qcorr[l.col_x(t - 1) + a] += lin[a];
                    }
                }
                if !v.iter().all(|x| x.is_finite()) {
                    break 'sweep false;
                }
            }
            true
        };
        *sweep_out = Sweep {
            blocks,
            v,
            prep,
            work: ws,
        };
        ok
    }

    /// Emits the constraint matrix in its fixed order.
    fn emit_a(&self, e: &mut Emit<'_>) {
        let l = &self.lay;
        let m = l.m;
        for t in 1..=l.k {
            let sj = &self.stages[t - 1].sjac;
            for i in 0..NX {
                let r = l.dyn_row(t) + i;
                if t >= 2 {
                    for j in 0..NX {
                        e.push(r, l.col_x(t - 1) + j, -sj[(i, j)]);
                    }
                }
                for j in 0..NU {
                    e.push(r, l.col_u(t) + j, -sj[(i, NX + j)]);
                }
                e.push(r, l.col_x(t) + i, 1.0);
            }
            for i in 0..m {
                let r = l.cov_row(t) + i;
                let ri = NX + i;
                if t >= 2 {
                    for j in 0..NX {
                        e.push(r, l.col_x(t - 1) + j, -sj[(ri, j)]);
                    }
                    for j in 0..m {
                        e.push(r, l.col_p(t - 1) + j, -sj[(ri, NX + NU + j)]);
                    }
                }
                for j in 0..NU {
                    e.push(r, l.col_u(t) + j, -sj[(ri, NX + j)]);
                }
                for j in 0..NX {
                    e.push(r, l.col_x(t) + j, -sj[(ri, NX + NU + m + j)]);
                }
                e.push(r, l.col_p(t) + i, 1.0);
            }
        }
        for t in 1..=l.k {
            let oj = &self.stages[t - 1].ojac;
            for j in 0..l.nk {
                let r = l.keep_row(t, j);
                for jj in 0..NX {
                    e.push(r, l.col_x(t) + jj, oj[(1 + j, jj)]);
                }
                e.push(r, l.keep_slack(t, j), -1.0);
            }
            for i in 0..l.ng {
                let r = l.user_row(t, i);
                for jj in 0..NX {
                    e.push(r, l.col_x(t) + jj, oj[(1 + l.nk + i, jj)]);
                }
                for jj in 0..NU {
                    e.push(r, l.col_u(t) + jj, oj[(1 + l.nk + i, NX + m + jj)]);
                }
                e.push(r, l.user_slack(t, i), -1.0);
            }
        }
        for col in l.n_main..l.n {
            e.push(l.slack_row(col), col, -1.0);
        }
        for t in 1..=l.k {
            for (idx, &(i, upper, _)) in l.bx.iter().enumerate() {
                e.push(
                    l.bx_row(t, idx),
                    l.col_x(t) + i,
                    if upper { 1.0 } else { -1.0 },
                );
            }
            for (idx, &(i, upper, _)) in l.bu.iter().enumerate() {
                e.push(
                    l.bu_row(t, idx),
                    l.col_u(t) + i,
                    if upper { 1.0 } else { -1.0 },
                );
            }
        }
        for t in 1..=l.k {
            for i in 0..NU {
                e.push(l.tr_row(t, i), l.col_u(t) + i, 1.0);
                e.push(l.tr_row(t, i) + 1, l.col_u(t) + i, -1.0);
            }
        }
        if l.has_goal {
            e.push(l.goal_row(), l.goal_slack(), -1.0);
            for i in 0..NX {
                e.push(l.goal_row() + 1 + i, l.col_x(l.k) + i, -1.0);
            }
        }
        if l.has_ctrl {
            for t in 1..=l.k {
                for i in 0..NU {
                    e.push(l.ctrl_row(t) + 1 + i, l.col_u(t) + i, -1.0);
                }
            }
        }
    }

    /// Emits the upper triangle of the Hessian in its fixed order: one
    /// block per stage over `(x_{t-1}, P_{t-1}, u_{t-1})` (contiguous
    /// columns; stage 1 only `u_0`), plus the diagonal regularisation.
    fn emit_p(&self, blocks: &[DMatrix<f64>], e: &mut Emit<'_>) {
        let l = &self.lay;
        let ns = NX + l.m;
        let nz = ns + NU;
        for t in 1..=l.k {
            let blk = &blocks[t - 1];
            let (first, base) = if t == 1 {
                (ns, l.col_u(1))
            } else {
                (0, l.col_x(t - 1))
            };
            for a in first..nz {
                for b2 in a..nz {
                    e.push(base + a - first, base + b2 - first, blk[(a, b2)]);
                }
            }
        }
        for c in 0..l.n {
            e.push(c, c, self.reg);
        }
    }

    /// Right-hand side `b` and linear term `q` at the current iterate.
    pub(crate) fn fill_vectors(&mut self) {
        let l = &self.lay;
        let m = l.m;
        let it = &self.it;
        let mut pk = vec![0.0; m];
        self.q.fill(0.0);
        let mut gaps = 0.0;
        for t in 1..=l.k {
            let c = &self.stages[t - 1];
            for i in 0..NX {
                self.b[l.dyn_row(t) + i] = -(it.x[t][i] - c.sval[i]);
                gaps += (it.x[t][i] - c.sval[i]).abs();
            }
            pack(&it.p[t], &mut pk);
            for i in 0..m {
                self.b[l.cov_row(t) + i] = -(pk[i] - c.sval[NX + i]);
            }
            for j in 0..l.nk {
                self.b[l.keep_row(t, j)] = -c.oval[1 + j];
            }
            for i in 0..l.ng {
                self.b[l.user_row(t, i)] = -c.oval[1 + l.nk + i];
            }
            for (idx, &(i, upper, bound)) in l.bx.iter().enumerate() {
                self.b[l.bx_row(t, idx)] = if upper {
                    bound - it.x[t][i]
                } else {
                    it.x[t][i] - bound
                };
            }
            for (idx, &(i, upper, bound)) in l.bu.iter().enumerate() {
                self.b[l.bu_row(t, idx)] = if upper {
                    bound - it.u[t - 1][i]
                } else {
                    it.u[t - 1][i] - bound
                };
            }
            for i in 0..NU {
                let delta = self.radius * self.control_scale[i];
                self.b[l.tr_row(t, i)] = delta;
                self.b[l.tr_row(t, i) + 1] = delta;
            }
            if l.has_ctrl {
                let r = l.ctrl_row(t);
                self.b[r] = self.prob.control_radius.unwrap_or(0.0);
                for i in 0..NU {
                    self.b[r + 1 + i] = it.u[t - 1][i];
                }
            }
            // Gradient of the objective.
            for i in 0..NX {
                self.q[l.col_x(t) + i] += c.ojac[(0, i)];
            }
            for i in 0..m {
                self.q[l.col_p(t) + i] += c.ojac[(0, NX + i)];
            }
            for i in 0..NU {
                self.q[l.col_u(t) + i] += c.ojac[(0, NX + m + i)];
            }
        }
        for col in l.n_main..l.n {
            self.b[l.slack_row(col)] = 0.0;
            self.q[col] = self.penalty;
        }
        self.gaps = gaps;
        if let Some(g) = &self.prob.goal {
            let r = l.goal_row();
            self.b[r] = g.planned_radius();
            for i in 0..NX {
                self.b[r + 1 + i] = it.x[l.k][i] - g.center[i];
            }
        }
    }

    pub(crate) fn assemble_a(&mut self) -> SparseColMat<usize, f64> {
        let mut vals = std::mem::take(&mut self.a_vals);
        vals.clear();
        self.emit_a(&mut Emit::Values(&mut vals));
        let a = SparseColMat::new_from_argsort(self.a_sym.clone(), &self.a_ord, &vals)
            .expect("A values");
        self.a_vals = vals;
        a
    }

    fn assemble_p(&mut self, windows: &[DMatrix<f64>]) -> SparseColMat<usize, f64> {
        let mut vals = std::mem::take(&mut self.p_vals);
        vals.clear();
        self.emit_p(windows, &mut Emit::Values(&mut vals));
        let p = SparseColMat::new_from_argsort(self.p_sym.clone(), &self.p_ord, &vals)
            .expect("P values");
        self.p_vals = vals;
        p
    }

    /// Dual infeasibility `|grad J + A^T y|_inf` over the primal variables,
    /// and the complementarity of the inequalities and cones.
    fn kkt(&self, a: &SparseColMat<usize, f64>) -> (f64, f64) {
        let l = &self.lay;
        let ar = a.as_ref();
        let sym = ar.symbolic();
        let (cp, ri, vals) = (sym.col_ptr(), sym.row_idx(), ar.val());
        // The trust-region rows are artificial: their multipliers never
        // count towards stationarity.
        let tr = l.tr_rows();
        let mut dual = 0.0f64;
        for j in 0..l.n_main {
            let mut g = self.q[j];
            for k in cp[j]..cp[j + 1] {
                if !tr.contains(&ri[k]) {
                    g += vals[k] * self.y[ri[k]];
                }
            }
            dual = dual.max(g.abs());
        }
        let mut compl = 0.0f64;
        // Non-negative rows (except the slack bounds): s = b at d = 0.
        for t in 1..=l.k {
            for j in 0..l.nk {
                let r = l.keep_row(t, j);
                compl = compl.max((self.y[r] * self.b[r]).abs());
            }
            for i in 0..l.ng {
                let r = l.user_row(t, i);
                compl = compl.max((self.y[r] * self.b[r]).abs());
            }
            for idx in 0..l.bx.len() {
                let r = l.bx_row(t, idx);
                compl = compl.max((self.y[r] * self.b[r]).abs());
            }
            for idx in 0..l.bu.len() {
                let r = l.bu_row(t, idx);
                compl = compl.max((self.y[r] * self.b[r]).abs());
            }
            if l.has_ctrl {
                let r = l.ctrl_row(t);
                let s: f64 = (0..=NU).map(|i| self.y[r + i] * self.b[r + i]).sum();
                compl = compl.max(s.abs());
            }
        }
        if l.has_goal {
            let r = l.goal_row();
            let s: f64 = (0..=NX).map(|i| self.y[r + i] * self.b[r + i]).sum();
            compl = compl.max(s.abs());
        }
        (dual, compl)
    }

    fn run(&mut self, observer: &mut dyn Observer, backend: &mut dyn ConicBackend) -> Plan<NX, NU> {
        let set = self.set;
        let (tol_dual, tol_compl, max_iter) = (set.tol_dual, set.tol_compl, set.max_iter);
        observer.init(self.lay.n, self.lay.rows);
        let mut status;
        let mut iters = 0;
        let mut stall = 0usize;
        let mut last_primal = f64::INFINITY;
        // Consecutive feasible iterations without progress, and the best
        // dual residual among them.
        let mut settled = 0usize;
        let mut settled_dual = f64::INFINITY;
        let mut restarted = false;
        // A certified iterate whose last (small) step is being taken to
        // polish it; restored if the step does not certify again.
        let mut polish: Option<Certified<NX, NU>> = None;
        let mut polished_once = false;
        let mut crawl = 0usize;
        // The latest line search that met a non-finite model output: (iteration, step, what).
        let mut last_nonfinite: Option<(usize, usize, String)> = None;
        if let Err(s) = self.eval_first() {
            return self.finish(s, 0, observer);
        }
        loop {
            let te = Instant::now();
            self.fill_vectors();
            let a = self.assemble_a();
            self.multipliers(&a);
            let (dual_inf, compl) = self.kkt(&a);
            let mut rec = IterationRecord {
                iter: iters,
                objective: self.meas.objective,
                primal_inf: self.meas.primal_inf,
                dual_inf,
                compl,
                penalty: self.penalty,
                step: 0.0,
                step_norm: 0.0,
                regularization: self.reg,
                qp_iterations: 0,
                time_s: self.start.elapsed().as_secs_f64(),
            };
            if self.meas.primal_inf <= set.tol_primal && dual_inf <= tol_dual && compl <= tol_compl
            {
                if polished_once || iters >= max_iter || self.start.elapsed() >= set.max_time {
                    // (Polished or not: this point is certified.)
                    polish = None;
                    status = Status::Converged;
                    self.push_record(rec, observer);
                    break;
                }
                // Certified: take one more (small) step, and keep the
                // better-converged point if it certifies again.
                polished_once = true;
                polish = Some(self.certified(iters));
            } else if polish.is_some() {
                // The polishing step did not certify: the saved point is
                // restored after the loop.
                status = Status::Converged;
                break;
            }
            if iters >= max_iter {
                status = Status::IterationLimit;
                self.push_record(rec, observer);
                break;
            }
            if self.start.elapsed() >= set.max_time {
                status = Status::TimeLimit;
                self.push_record(rec, observer);
                break;
            }
            let windows = match self.eval_hessians() {
                Ok(w) => w,
                Err(s) => {
                    status = s;
                    self.push_record(rec, observer);
                    break;
                }
            };
            self.timings.evaluation += te.elapsed().as_secs_f64();
            // The augmentation leaves the subproblem's solution unchanged only
            // if its constraints stay active; where the solution leaves one,
            // solve again without it.
            let augs = self.augmentation(&windows);
            let solved = self.subproblem(&windows, &a, &augs, backend);
            self.windows = windows;
            let sol = match solved {
                Ok(v) => v,
                Err(s) => {
                    status = self.diagnose(s, set);
                    self.push_record(rec, observer);
                    break;
                }
            };
            rec.regularization = self.mu;
            rec.qp_iterations = sol.iterations;
            match &sol.status {
                QpStatus::Solved | QpStatus::AlmostSolved => {}
                QpStatus::Infeasible => {
                    status = self.diagnose(
                        Status::SubproblemFailed(
                            "the conic subproblem is infeasible or unbounded".into(),
                        ),
                        set,
                    );
                    self.push_record(rec, observer);
                    break;
                }
                QpStatus::Failed(why) => {
                    if self.reg < 1e2 {
                        self.reg = (self.reg * 100.0).max(1e-6);
                        self.push_record(rec, observer);
                        iters += 1;
                        continue;
                    }
                    status = self.diagnose(Status::SubproblemFailed(why.clone()), set);
                    self.push_record(rec, observer);
                    break;
                }
            }
            let mut sol = sol;
            Self::unaugment_duals(&mut sol.z, &sol.x, &augs);
            // The subproblem's multipliers are the best estimate at this
            // iterate: if they satisfy the KKT conditions here, stop.
            if self.meas.primal_inf <= set.tol_primal && polish.is_none() {
                let keep = std::mem::replace(&mut self.y, sol.z.clone());
                self.multipliers(&a);
                let (dual_now, compl_now) = self.kkt(&a);
                if dual_now <= tol_dual && compl_now <= tol_compl {
                    rec.dual_inf = dual_now;
                    rec.compl = compl_now;
                    if polished_once || iters + 1 >= max_iter {
                        status = Status::Converged;
                        self.push_record(rec, observer);
                        break;
                    }
                    // Certified: take this step too (see above).
                    polished_once = true;
                    polish = Some(self.certified(iters));
                }
                self.y = keep;
            }
            let d = &sol.x[..self.lay.n_main];
            let slack: f64 = sol.x[self.lay.n_main..].iter().map(|s| s.max(0.0)).sum();
            rec.step_norm = d.iter().fold(0.0f64, |a, v| a.max(v.abs()));

            // Penalty: above the largest multiplier of the hard rows (exactness
            // of the l1 merit; the equality multipliers are the adjoint ones of
            // this iterate). The elastic rows' multipliers are bounded by the
            // penalty itself and do not count.
            let ymax = self.hard_multiplier_max(&sol.z);
            if self.penalty < 1.1 * ymax {
                self.penalty = (2.0 * ymax).min(1e10);
            }
            // Predicted (first-order) decrease of the merit function.
            let qd: f64 = d.iter().zip(&self.q).map(|(a, b)| a * b).sum();
            let mut pred = -qd + self.penalty * (self.meas.viol - slack);
            let gain = self.meas.viol - slack;
            if pred <= 0.0 && gain > 1e-12 {
                // Raise the penalty until the step is a descent direction.
                self.penalty = ((qd + 1e-12) / (0.5 * gain))
                    .max(2.0 * self.penalty)
                    .min(1e10);
                pred = -qd + self.penalty * gain;
            }

            let tl = Instant::now();
            let merit0 = self.meas.objective + self.penalty * self.meas.viol;
            let mut alpha = 1.0;
            let mut accepted = None;
            let mut nonfinite = None;
            while alpha >= set.min_step {
                let trial = self.trial(d, alpha);
                if let Err(e) = &trial {
                    nonfinite = Some(e.clone());
                }
                if let Ok((it, ms)) = trial {
                    let merit = ms.objective + self.penalty * ms.viol;
                    let tol = 1e-12 * merit0.abs().max(1.0);
                    if merit
                        <= merit0 - set.armijo * alpha * pred.max(0.0)
                            + if pred <= 0.0 { tol } else { 0.0 }
                    {
                        accepted = Some((it, ms));
                        break;
                    }
                }
                alpha *= 0.5;
            }
            self.timings.line_search += tl.elapsed().as_secs_f64();
            if let Some((step, what)) = &nonfinite {
                last_nonfinite = Some((iters, *step, what.clone()));
            }
            match accepted {
                Some((it, ms)) => {
                    let moved = alpha * rec.step_norm;
                    let fell = self.meas.objective - ms.objective;
                    if self.meas.primal_inf <= set.tol_primal
                        && ms.primal_inf <= set.tol_primal
                        && fell.abs() <= 1e-12 * self.meas.objective.abs().max(1.0)
                        && moved <= 1e-9
                    {
                        settled += 1;
                        settled_dual = settled_dual.min(dual_inf);
                    } else {
                        settled = 0;
                        settled_dual = f64::INFINITY;
                    }
                    self.skip_aug.clear();
                    rec.step = alpha;
                    self.it = it;
                    self.meas = ms;
                    self.y.copy_from_slice(&sol.z);
                    self.reg = (self.reg * 0.1).max(set.regularization);
                    self.mu = if self.mu <= 1e-6 { 0.0 } else { self.mu * 0.1 };
                    // Trust region: grow after a full step that used it, shrink to a cut step.
                    let used = (0..self.lay.k)
                        .flat_map(|t| (0..NU).map(move |i| (t, i)))
                        .map(|(t, i)| d[self.lay.col_u(t + 1) + i].abs() / self.control_scale[i])
                        .fold(0.0f64, f64::max);
                    // A penalty left far above the multipliers by the
                    // infeasible phase makes every feasible step pay for its
                    // second-order violation many times over: the line
                    // search and the trust region then cut the steps to
                    // ~1e-4 for hundreds of iterations (Maratos-like). After
                    // CRAWL_ITERATIONS feasible steps in a row that were cut
                    // or held at the radius, bring the penalty back to twice
                    // the multipliers (or the initial weight); the usual
                    // rules raise it again if it is then too small.
                    let at_radius = used >= 0.9 * self.radius;
                    if (alpha < 1.0 || at_radius) && self.meas.primal_inf <= set.tol_primal {
                        crawl += 1;
                    } else {
                        crawl = 0;
                    }
                    if crawl >= CRAWL_ITERATIONS {
                        crawl = 0;
                        let floor = self.hard_multiplier_max(&self.y).max(set.penalty_init);
                        if self.penalty > PENALTY_EXCESS * floor {
                            self.penalty = 2.0 * floor;
                        }
                    }
                    if alpha >= 1.0 {
                        if at_radius {
                            self.radius = (2.0 * self.radius).min(1e6);
                        }
                    } else {
                        self.radius = (alpha * used).max(MIN_RADIUS);
                    }
                }
                None if self.skip_aug.is_empty()
                    && augs.iter().any(|g| !Self::augmentation_holds(&sol.x, g)) =>
                {
                    // The augmentation outlived some constraint's activity and
                    // biased the step: try again from here without those terms.
                    self.skip_aug = augs
                        .iter()
                        .filter(|g| !Self::augmentation_holds(&sol.x, g))
                        .map(Aug::row)
                        .collect();
                    self.push_record(rec, observer);
                    iters += 1;
                    continue;
                }
                None if polish.is_some() => {
                    status = Status::Converged;
                    self.push_record(rec, observer);
                    break;
                }
                None => {
                    // No acceptable step: damp harder; while constraints are
                    // violated and the subproblem needs slacks, also weigh
                    // feasibility more.
                    if self.meas.primal_inf > set.tol_primal && slack > 1e-9 && self.penalty < 1e9 {
                        self.penalty = (self.penalty * 10.0).min(1e10);
                    }
                    if self.radius > MIN_RADIUS {
                        self.radius = (self.radius * 0.1).max(MIN_RADIUS);
                        self.push_record(rec, observer);
                        iters += 1;
                        continue;
                    }
                    status = match nonfinite {
                        Some((step, what)) => Status::NonFiniteEvaluation { step, what },
                        None if self.meas.primal_inf > set.tol_primal => {
                            Status::LocallyInfeasible(violations(self.prob, &self.lay, &self.it))
                        }
                        None => Status::LineSearchFailed,
                    };
                    self.push_record(rec, observer);
                    break;
                }
            }
            self.push_record(rec, observer);
            iters += 1;
            if settled >= STALL_ITERATIONS && !restarted {
                // Once: restart the trust region and the regularisation, in
                // case they, not the problem, hold the iterate back.
                restarted = true;
                settled = 0;
                self.radius = set.trust_region_init;
                self.mu = 0.0;
                self.reg = set.regularization;
            } else if settled >= STALL_ITERATIONS {
                status = Status::Stalled {
                    dual_inf: settled_dual,
                };
                let _ = self.eval_first();
                break;
            }
            // Infeasibility: the violation no longer falls while the subproblem needs slacks.
            if self.meas.primal_inf > set.tol_primal && slack > 1e-9 {
                if self.meas.primal_inf > 0.999 * last_primal {
                    stall += 1;
                } else {
                    stall = 0;
                }
                if stall >= 5 {
                    if self.penalty >= 1e9 {
                        status = match &last_nonfinite {
                            // Steps towards feasibility kept meeting NaN or infinity.
                            Some((i, step, what)) if i + 5 >= iters => {
                                Status::NonFiniteEvaluation {
                                    step: *step,
                                    what: what.clone(),
                                }
                            }
                            _ => Status::LocallyInfeasible(violations(
                                self.prob, &self.lay, &self.it,
                            )),
                        };
                        let _ = self.eval_first();
                        break;
                    }
                    self.penalty = (self.penalty * 10.0).min(1e10);
                    stall = 0;
                }
            } else {
                stall = 0;
            }
            last_primal = self.meas.primal_inf;
            if let Err(s) = self.eval_first() {
                status = s;
                break;
            }
        }
        if let Some(saved) = polish.take() {
            // Whatever stopped the polishing step, the saved point is certified.
            iters = self.restore(saved);
            status = Status::Converged;
        }
        self.finish(status, iters, observer)
    }

    /// A failed subproblem at an infeasible point where the violation has
    /// not fallen over the last [`INFEASIBLE_WINDOW`] iterations is the
    /// symptom, not the cause: the multipliers grow without bound at a
    /// local minimiser of the violation, and the subproblems degrade with
    /// them. That is reported as [`Status::LocallyInfeasible`], with the
    /// violated constraints; any other failure stays as it is.
    fn diagnose(&self, failure: Status, set: &Settings) -> Status {
        let h = &self.history;
        let stuck = self.meas.primal_inf > set.tol_primal
            && h.len() >= INFEASIBLE_WINDOW
            && self.meas.primal_inf > 0.999 * h[h.len() - INFEASIBLE_WINDOW].primal_inf;
        if stuck && matches!(failure, Status::SubproblemFailed(_)) {
            Status::LocallyInfeasible(violations(self.prob, &self.lay, &self.it))
        } else {
            failure
        }
    }

    /// The current iterate, its multipliers and the iteration count, saved.
    fn certified(&self, iters: usize) -> Certified<NX, NU> {
        Certified {
            it: self.it.clone(),
            meas: self.meas,
            y: self.y.clone(),
            iters,
        }
    }

    /// Returns to a saved (certified) iterate; its iteration count.
    fn restore(&mut self, saved: Certified<NX, NU>) -> usize {
        self.it = saved.it;
        self.meas = saved.meas;
        // The iterate was evaluated before: this cannot fail.
        let _ = self.eval_first();
        self.y = saved.y;
        saved.iters
    }

    fn hard_multiplier_max(&self, z: &[f64]) -> f64 {
        let l = &self.lay;
        // The QP's own equality duals belong to the convexified objective;
        // the adjoint ones of the current iterate are the true ones. They
        // matter only while the dynamics have gaps: the trial rollout closes
        // them, and without gaps the merit never sees the dynamics.
        let mut mx = if self.gaps > 0.0 {
            self.y[..l.n_eq].iter().fold(0.0f64, |a, v| a.max(v.abs()))
        } else {
            0.0
        };
        for t in 1..=l.k {
            for idx in 0..l.bx.len() {
                mx = mx.max(z[l.bx_row(t, idx)].abs());
            }
            for idx in 0..l.bu.len() {
                mx = mx.max(z[l.bu_row(t, idx)].abs());
            }
            if l.has_ctrl {
                mx = mx.max(z[l.ctrl_row(t)].abs());
            }
        }
        mx
    }

    fn push_record(&mut self, rec: IterationRecord, observer: &mut dyn Observer) {
        observer.iter(&rec);
        self.history.push(rec);
    }

    /// The trial iterate for step length `alpha`: a nonlinear rollout with
    /// the sweep's feedback, `u' = u + alpha du - K (s' - s - alpha ds)`
    /// (`u' = u + alpha du` when `feedback_trials` is off),
    /// `x'_t = f(x'_{t-1}, u'_{t-1}) - (1 - alpha) gap_t`, covariances by
    /// the recursion. It closes the dynamics gaps exactly (no Maratos
    /// effect from the dynamics) and agrees with the linear step to first
    /// order. `None` if the model is not finite there.
    fn trial(&self, d: &[f64], alpha: f64) -> Result<(Iterate<NX, NU>, Measures), (usize, String)> {
        let l = &self.lay;
        let m = l.m;
        let model = &self.prob.model;
        let cur = &self.it;
        let mut it = cur.clone();
        let mut ds = vec![0.0; NX + m];
        let mut pk = vec![0.0; m];
        let mut pk0 = vec![0.0; m];
        // Feedback acts from the second stage on.
        let feedback = |t: usize| self.feedback_trials && t >= 2;
        for t in 1..=l.k {
            // Deviation of the rolled-out augmented state from the linear prediction.
            if feedback(t) {
                pack(&it.p[t - 1], &mut pk);
                pack(&cur.p[t - 1], &mut pk0);
                for i in 0..NX {
                    ds[i] = it.x[t - 1][i] - cur.x[t - 1][i] - alpha * d[l.col_x(t - 1) + i];
                }
                for i in 0..m {
                    ds[NX + i] = pk[i] - pk0[i] - alpha * d[l.col_p(t - 1) + i];
                }
            }
            let kg = &self.gains[t - 1];
            let mut u = cur.u[t - 1];
            for i in 0..NU {
                let fb: f64 = if feedback(t) {
                    (0..NX + m).map(|j| kg[(i, j)] * ds[j]).sum()
                } else {
                    0.0
                };
                u[i] += alpha * d[l.col_u(t) + i] - fb;
            }
            u = self.prob.saturate(u);
            let gap = model.dynamics().step(&cur.x[t - 1], &cur.u[t - 1]) - cur.x[t];
            let x = model.dynamics().step(&it.x[t - 1], &u) - gap * (1.0 - alpha);
            if !x.iter().all(|v| v.is_finite()) {
                return Err((t, "state (motion model output)".into()));
            }
            let (prior, post) =
                checked_covariance_step(model, t, &it.x[t - 1], &u, &it.p[t - 1], &x)?;
            it.u[t - 1] = u;
            it.x[t] = x;
            it.prior[t] = prior;
            it.p[t] = post;
        }
        let ms = measure(self.prob, l, &it);
        if !ms.objective.is_finite() {
            return Err((l.k, "objective".into()));
        }
        if !ms.viol.is_finite() {
            return Err((l.k, "constraint violation".into()));
        }
        Ok((it, ms))
    }

    fn finish(
        &mut self,
        status: Status,
        iterations: usize,
        observer: &mut dyn Observer,
    ) -> Plan<NX, NU> {
        self.fill_vectors();
        let a = self.assemble_a();
        self.multipliers(&a);
        let (dual_inf, compl) = self.kkt(&a);
        let l = &self.lay;
        let prob = self.prob;
        let m = l.m;
        let mut res = residuals(prob, l, &self.it);
        res.dual_inf = dual_inf;
        res.compl = compl;
        let mut mult = Multipliers::default();
        for t in 1..=l.k {
            mult.dynamics
                .push(SVector::from_fn(|i, _| self.y[l.dyn_row(t) + i]));
            mult.covariance
                .push(self.y[l.cov_row(t)..l.cov_row(t) + m].to_vec());
            mult.keep_out
                .push((0..l.nk).map(|j| self.y[l.keep_row(t, j)]).collect());
            if l.has_ctrl {
                mult.control
                    .push(self.y[l.ctrl_row(t)..l.ctrl_row(t) + 1 + NU].to_vec());
            }
        }
        if l.has_goal {
            mult.goal = Some(self.y[l.goal_row()..l.goal_row() + 1 + NX].to_vec());
        }
        self.timings.total = self.start.elapsed().as_secs_f64();
        observer.finish(&status.to_string(), iterations, self.timings.total);
        Plan {
            status,
            objective: self.meas.objective,
            iterations,
            attempts: 1,
            total_iterations: iterations,
            states: self.it.x.clone(),
            controls: self.it.u.clone(),
            covariances: self.it.p.clone(),
            priors: self.it.prior.clone(),
            multipliers: mult,
            residuals: res,
            history: std::mem::take(&mut self.history),
            timings: self.timings.clone(),
        }
    }
}

/// Distance from `o` to the segment `a -> b` in the plane.
fn segment_distance(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let s = if len2 > 0.0 {
        (((o[0] - a[0]) * dx + (o[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a[0] + s * dx - o[0]).hypot(a[1] + s * dy - o[1])
}

/// The natural size of each control component (see `Sqp::control_scale`).
fn control_scale<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
) -> [f64; NU] {
    let mut s = [1.0; NU];
    for i in 0..NU {
        if let Some(r) = prob.control_radius {
            s[i] = r / (NU as f64).sqrt();
        } else if let Some(b) = &prob.control_bounds {
            let w = b.upper[i] - b.lower[i];
            if w.is_finite() {
                s[i] = 0.5 * w;
            }
        }
    }
    s
}

/// Recomputes every covariance from the states and controls.
fn rollout_cov<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    it: &mut Iterate<NX, NU>,
) -> Result<(), (usize, String)>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    for t in 1..it.x.len() {
        let (prior, post) = checked_covariance_step(
            &prob.model,
            t,
            &it.x[t - 1],
            &it.u[t - 1],
            &it.p[t - 1],
            &it.x[t],
        )?;
        it.prior[t] = prior;
        it.p[t] = post;
    }
    Ok(())
}

/// One covariance step `(P-_t, P+_t)`, or the step and quantity that is not finite.
#[allow(clippy::type_complexity)]
fn checked_covariance_step<M, S, const NX: usize, const NU: usize>(
    model: &tlqg_model::BeliefModel<M, S, NX, NU>,
    t: usize,
    x_prev: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p_prev: &SMatrix<f64, NX, NX>,
    x: &SVector<f64, NX>,
) -> Result<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NX>), (usize, String)>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    if let Some(why) = model.sensor().singularity(x) {
        return Err((t, why));
    }
    let prior = model.predict(x_prev, u, p_prev);
    if !prior.iter().all(|v| v.is_finite()) {
        return Err((t, "prior covariance".into()));
    }
    let (post, (min_s, comp)) = model.update(&prior, x);
    if min_s.is_nan() || min_s <= 0.0 {
        return Err((t, format!("innovation variance of measurement {comp}")));
    }
    if !post.iter().all(|v| v.is_finite()) {
        return Err((t, "posterior covariance".into()));
    }
    Ok((prior, post))
}

/// Objective and violations of an iterate (covariances already rolled out).
pub(crate) fn measure<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    lay: &Layout,
    it: &Iterate<NX, NU>,
) -> Measures
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let mut j = 0.0;
    let mut viol = 0.0;
    let mut worst = 0.0f64;
    let k = lay.k;
    for t in 1..=k {
        j += prob.cost.stage(t, &it.x[t], &it.p[t], &it.u[t - 1]);
        let f = prob.model.dynamics().step(&it.x[t - 1], &it.u[t - 1]);
        for i in 0..NX {
            let r = (it.x[t][i] - f[i]).abs();
            viol += r;
            worst = worst.max(r);
        }
        for (jz, z) in prob.keep_out.iter().enumerate() {
            let _ = jz;
            let (ix, iy) = prob.position.expect("validated");
            let d = (it.x[t][ix] - z.center[0]).hypot(it.x[t][iy] - z.center[1]);
            let g = (z.planned_radius() - d).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for i in 0..prob.constraints.count() {
            let g = prob.constraints.eval(i, t, &it.x[t], &it.u[t - 1]).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for &(i, upper, bound) in &lay.bx {
            let g = if upper {
                it.x[t][i] - bound
            } else {
                bound - it.x[t][i]
            }
            .max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for &(i, upper, bound) in &lay.bu {
            let g = if upper {
                it.u[t - 1][i] - bound
            } else {
                bound - it.u[t - 1][i]
            }
            .max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        if let Some(r) = prob.control_radius {
            let g = (it.u[t - 1].norm() - r).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
    }
    j += prob.cost.terminal(&it.x[k], &it.p[k]);
    if let Some(g) = &prob.goal {
        let v = ((it.x[k] - g.center).norm() - g.planned_radius()).max(0.0);
        viol += v;
        worst = worst.max(v);
    }
    Measures {
        objective: j,
        viol,
        primal_inf: worst,
    }
}

/// Margins of every constraint, recomputed from scratch.
fn residuals<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    lay: &Layout,
    it: &Iterate<NX, NU>,
) -> Residuals
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let k = lay.k;
    let mut r = Residuals::default();
    for t in 1..=k {
        let f = prob.model.dynamics().step(&it.x[t - 1], &it.u[t - 1]);
        r.dynamics = r.dynamics.max((it.x[t] - f).amax());
        let (_, post) =
            prob.model
                .covariance_step(&it.x[t - 1], &it.u[t - 1], &it.p[t - 1], &it.x[t]);
        r.covariance = r.covariance.max((post - it.p[t]).amax());
    }
    if let Some(g) = &prob.goal {
        r.goal_margin = Some(g.planned_radius() - (it.x[k] - g.center).norm());
    }
    if let Some(ru) = prob.control_radius {
        r.control_margin = it.u.iter().map(|u| ru - u.norm()).collect();
    }
    if let Some((ix, iy)) = prob.position {
        let pos: Vec<[f64; 2]> = it.x.iter().map(|x| [x[ix], x[iy]]).collect();
        for z in &prob.keep_out {
            r.keep_out_margin.push(
                pos[1..]
                    .iter()
                    .map(|p| (p[0] - z.center[0]).hypot(p[1] - z.center[1]) - z.planned_radius())
                    .collect(),
            );
            r.keep_out_segment_margin.push(
                pos.windows(2)
                    .map(|w| segment_distance(z.center, w[0], w[1]) - z.radius)
                    .fold(f64::INFINITY, f64::min),
            );
        }
    }
    r.primal_inf = measure(prob, lay, it).primal_inf.max(r.covariance);
    r
}

/// The violated constraints of an iterate, in the user's terms.
fn violations<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    lay: &Layout,
    it: &Iterate<NX, NU>,
) -> Vec<Violation>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let tol = 1e-6;
    let res = residuals(prob, lay, it);
    let mut out = Vec::new();
    if let Some(m) = res.goal_margin
        && m < -tol
    {
        out.push(Violation {
            constraint: "goal ball".into(),
            steps: (lay.k, lay.k),
            amount: -m,
        });
    }
    for (j, margins) in res.keep_out_margin.iter().enumerate() {
        let bad: Vec<usize> = (0..margins.len()).filter(|&i| margins[i] < -tol).collect();
        if let (Some(&a), Some(&b)) = (bad.first(), bad.last()) {
            let amount = bad.iter().map(|&i| -margins[i]).fold(0.0, f64::max);
            out.push(Violation {
                constraint: format!("keep-out zone {j}"),
                steps: (a + 1, b + 1),
                amount,
            });
        }
    }
    if res.dynamics > tol {
        out.push(Violation {
            constraint: "dynamics".into(),
            steps: (1, lay.k),
            amount: res.dynamics,
        });
    }
    for i in 0..prob.constraints.count() {
        let bad: Vec<(usize, f64)> = (1..=lay.k)
            .map(|t| (t, prob.constraints.eval(i, t, &it.x[t], &it.u[t - 1])))
            .filter(|&(_, g)| g > tol)
            .collect();
        if let (Some(a), Some(b)) = (bad.first(), bad.last()) {
            let amount = bad.iter().map(|&(_, g)| g).fold(0.0, f64::max);
            out.push(Violation {
                constraint: prob.constraints.name(i),
                steps: (a.0, b.0),
                amount,
            });
        }
    }
    out
}

/// Window positions (see [`Layout::wmap`] and [`Layout::vmap`]) of the
/// entries of the stage vector `w` (`w`), of the cost and constraint
/// vector `v` (`v`), and of the dynamics' `(x_{t-1}, u_{t-1})`, which lead
/// `w` (`d`, positions in `w`).
struct WindowMaps {
    w: Vec<usize>,
    v: Vec<usize>,
    d: Vec<usize>,
}

/// The convexification sweep's result and buffers (see [`Sqp::convexify`]),
/// kept across sweeps so that a sweep allocates nothing.
#[derive(Default)]
pub(crate) struct Sweep {
    /// Per stage, the positive semidefinite block over
    /// `(x_{t-1}, P_{t-1}, u_{t-1})` of the last sweep (all of them only
    /// when it succeeded; a failed sweep leaves the stages it did not
    /// reach as they were).
    pub(crate) blocks: Vec<DMatrix<f64>>,
    /// The cost-to-go Hessian `V` (`ns x ns`, column-major).
    v: Vec<f64>,
    /// What [`Sqp::prepare_sweep`] computes per stage.
    prep: SweepStages,
    /// The per-stage work buffers.
    work: SweepWork,
}

/// The stages' `mu`-independent parts of the sweep, stage after stage,
/// each matrix column-major.
#[derive(Default)]
struct SweepStages {
    /// The linearised augmented dynamics `F` (`ns x nz` per stage; the
    /// first `NX` rows of its `P` columns are zero) and offsets `cbar`.
    f: Vec<f64>,
    cbar: Vec<f64>,
    /// The window's `s` block `W22`, symmetrised (`ns x ns`).
    w22: Vec<f64>,
    /// `Q0 = W11 + W12 F + F^T W21` (`nz x nz`) and `lin0 = W12 cbar`.
    q0: Vec<f64>,
    lin0: Vec<f64>,
}

/// [`Sweep`]'s per-stage work buffers (column-major).
#[derive(Default)]
struct SweepWork {
    /// `W12`, symmetrised (`nz x ns`), and `W12 F` (`nz x nz`), for
    /// [`Sqp::prepare_sweep`].
    w12: Vec<f64>,
    s: Vec<f64>,
    /// `M = W22 + V` (`ns x ns`).
    m: Vec<f64>,
    /// `M F` (`ns x nz`).
    mf: Vec<f64>,
    /// `M cbar`.
    mc: Vec<f64>,
    /// The stage's `Q` (`nz x nz`).
    q: Vec<f64>,
    /// The stage's linear term.
    lin: Vec<f64>,
}

impl Sweep {
    /// Sizes the buffers for `k` stages, `ns` augmented states and `nz =
    /// ns + NU` stage variables (a no-op when they already are).
    fn fit(&mut self, k: usize, ns: usize, nz: usize) {
        if self.blocks.len() == k && self.v.len() == ns * ns && self.prep.lin0.len() == k * nz {
            return;
        }
        *self = Self {
            blocks: vec![DMatrix::zeros(nz, nz); k],
            v: vec![0.0; ns * ns],
            prep: SweepStages {
                f: vec![0.0; k * ns * nz],
                cbar: vec![0.0; k * ns],
                w22: vec![0.0; k * ns * ns],
                q0: vec![0.0; k * nz * nz],
                lin0: vec![0.0; k * nz],
            },
            work: SweepWork {
                w12: vec![0.0; nz * ns],
                s: vec![0.0; nz * nz],
                m: vec![0.0; ns * ns],
                mf: vec![0.0; ns * nz],
                mc: vec![0.0; ns],
                q: vec![0.0; nz * nz],
                lin: vec![0.0; nz],
            },
        };
    }
}

/// The rows of column `j` of the sweep's `F` that can be nonzero: all but
/// the first `nx` for a `P` column (the dynamics do not depend on `P`).
fn f_rows(j: usize, nx: usize, ns: usize) -> std::ops::Range<usize> {
    if (nx..ns).contains(&j) { nx..ns } else { 0..ns }
}

/// Column `i` of the sweep's `F` (`ns` rows, its zero block skipped; see
/// [`f_rows`]) dotted with `v`, summed in ascending rows.
#[inline(always)]
fn f_col_dot(f: &[f64], i: usize, nx: usize, ns: usize, v: &[f64]) -> f64 {
    let r = f_rows(i, nx, ns);
    f[r.start + i * ns..(i + 1) * ns]
        .iter()
        .zip(&v[r])
        .map(|(a, b)| a * b)
        .sum()
}

/// `out = X F` for the sweep's `F` (`ns x nz`, `nz = out.len() / rows`,
/// its zero block skipped; see [`f_rows`]) and `X` (`rows x ns`), all
/// column-major: column by column, each a sum over `X`'s columns in
/// ascending order. (Inlined, so that constant dimensions stay constant.)
#[inline(always)]
fn times_f(x: &[f64], rows: usize, f: &[f64], nx: usize, ns: usize, out: &mut [f64]) {
    let nz = out.len() / rows;
    for j in 0..nz {
        cols_times(
            x,
            rows,
            &f[j * ns..(j + 1) * ns],
            f_rows(j, nx, ns),
            &mut out[j * rows..(j + 1) * rows],
        );
    }
}

/// `out = sum_{k in ks} X[:, k] c[k]` for a column-major `X` of `rows`
/// rows, summed in ascending `k` (the columns of `X` outside `ks` are
/// skipped, as `c` is zero there).
#[inline(always)]
fn cols_times(x: &[f64], rows: usize, c: &[f64], ks: std::ops::Range<usize>, out: &mut [f64]) {
    out.fill(0.0);
    for k in ks {
        let ck = c[k];
        for (o, &xik) in out.iter_mut().zip(&x[k * rows..(k + 1) * rows]) {
            *o += xik * ck;
        }
    }
}
