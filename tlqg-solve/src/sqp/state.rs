//! The solver's state (the iterate, its multipliers, the per-stage caches,
//! the penalty, shifts and trust region) and its construction from an
//! initial guess.

use super::InitialGuess;
use super::convexify::Sweep;
use super::derivatives::WindowMaps;
use super::restoration::Proximity;
use super::rollout::{measure, rollout_cov};
use crate::error::SolveError;
use crate::observer::{IterationRecord, Observer};
use crate::plan::{Multipliers, Timings};
use crate::problem::{Problem, StageConstraints};
use crate::settings::Settings;
use crate::transcription::Layout;
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use nalgebra::{DMatrix, SMatrix, SVector};
use std::time::Instant;
use tlqg_ad::{HessianWorkspace, JacobianWorkspace};
use tlqg_model::sym::sym_len;
use tlqg_model::{Cost, Dynamics, ModelError, Observation, PriorBlocks, StageTaylor};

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
    pub(super) it: Iterate<NX, NU>,
    pub(super) meas: Measures,
    pub(super) y: Vec<f64>,
    pub(super) iters: usize,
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
    pub(super) sval: Vec<f64>,
    pub(super) sjac: DMatrix<f64>,
    pub(super) oval: Vec<f64>,
    pub(super) ojac: DMatrix<f64>,
    pub(super) w: Vec<f64>,
    pub(super) v: Vec<f64>,
}

/// The buffers of one stage's Hessians while they are summed into its
/// window (the dynamics', the covariance step's and the cost's), shared by
/// the stages.
pub(crate) struct HessianScratch {
    pub(super) dval: Vec<f64>,
    pub(super) djac: DMatrix<f64>,
    pub(super) dhess: DMatrix<f64>,
    pub(super) cgrad: Vec<f64>,
    pub(super) shess: DMatrix<f64>,
    pub(super) ohess: DMatrix<f64>,
}

impl HessianScratch {
    /// The buffers for a stage of `lay` (`nx` states, `nu` controls).
    fn new(lay: &Layout, nx: usize, nu: usize) -> Self {
        let (nw, nv) = (lay.nw(), lay.nv());
        Self {
            dval: vec![0.0; nx],
            djac: DMatrix::zeros(nx, nx + nu),
            dhess: DMatrix::zeros(nx + nu, nx + nu),
            cgrad: vec![0.0; nw],
            shess: DMatrix::zeros(nw, nw),
            ohess: DMatrix::zeros(nv, nv),
        }
    }
}

/// Buffers of the cost's Hessian over `(x_t, u_{t-1})` alone: the input,
/// the outputs' values and Jacobian, the Hessian, and its entries' window
/// positions.
pub(crate) struct XuHessian {
    pub(super) v: Vec<f64>,
    pub(super) val: Vec<f64>,
    pub(super) jac: DMatrix<f64>,
    pub(super) hess: DMatrix<f64>,
    pub(super) map: Vec<usize>,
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
    /// The Hessians' per-stage buffers (see [`HessianScratch`]).
    pub(crate) hs: HessianScratch,
    /// Every stage's model derivatives at the iterate (from
    /// [`Sqp::eval_first`]; the Hessians reuse them).
    pub(crate) taylors: Vec<StageTaylor<NX, NU>>,
    /// Every stage's closed-form `P+_{t-1}` blocks of the covariance step
    /// at the iterate (with the model's derivatives in `taylors`).
    pub(crate) prior: Vec<PriorBlocks<NX>>,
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
    /// Per-component control scale ([`Problem::control_scale`]).
    pub(crate) control_scale: [f64; NU],
    /// The convexification shift's weight per control, `mean(s^2) / s_i^2`
    /// for the control scale `s`: the shift `mu/2 sum_i sw_i du_i^2` is
    /// then the same in every component's natural units (all ones for
    /// equal scales).
    pub(crate) shift_weight: [f64; NU],

    /// Feedback gains `du = -K ds` of the last convexification sweep.
    pub(crate) gains: Vec<DMatrix<f64>>,
    /// The convexification sweep's buffers.
    pub(crate) sweep: Sweep,
    /// Buffers for the stage windows of [`Sqp::eval_hessians`] and their
    /// augmented copies in [`Sqp::subproblem`], reused across iterations.
    pub(crate) windows: Vec<DMatrix<f64>>,
    pub(crate) aug_windows: Vec<DMatrix<f64>>,
    /// Where the stage vectors' entries sit in a window.
    pub(super) win_maps: WindowMaps,
    /// The cost's Hessian over `(x_t, u_{t-1})` alone, when the cost is
    /// affine in the covariance (see `Sqp::objective_hessian`).
    pub(crate) xu: Option<XuHessian>,
    /// The restoration phase's objective while it runs (see
    /// `restoration.rs`), and the phases run so far.
    pub(super) restoration: Option<Proximity<NU>>,
    pub(super) restorations: usize,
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
    /// The latest subproblem's objective (`P`, and `q` with the
    /// convexification's and augmentation's terms), for the second-order
    /// correction.
    pub(crate) last_qp: Option<(SparseColMat<usize, f64>, Vec<f64>)>,
    pub(crate) start: Instant,
    pub(crate) timings: Timings,
    pub(crate) history: Vec<IterationRecord>,
}

impl<'a, M, S, C, G, const NX: usize, const NU: usize> Sqp<'a, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// The solver at the initial guess: the guess checked, the states (unless
    /// given) and covariances rolled out, the per-stage storage allocated
    /// once, the sparsity patterns fixed.
    pub(crate) fn new(
        prob: &'a Problem<M, S, C, G, NX, NU>,
        set: &'a Settings,
        guess: InitialGuess<'_, NX, NU>,
    ) -> Result<Self, SolveError> {
        let lay = Layout::new(prob);
        let (u, x_guess, y_guess) = checked_guess(guess, lay.k)?;
        let it = initial_iterate(prob, u, x_guess)?;
        let stages = (0..lay.k).map(|_| StageCache::new(&lay, NX)).collect();
        let hs = HessianScratch::new(&lay, NX, NU);
        let (a_sym, a_ord) = empty_pattern();
        let (p_sym, p_ord) = empty_pattern();
        let control_scale: [f64; NU] = prob.control_scale().into();
        let mut s = Self {
            prob,
            set,
            y: vec![0.0; lay.rows],
            it,
            meas: Measures::default(),
            stages,
            hs,
            taylors: Vec::new(),
            prior: Vec::new(),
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
            xu: prob.cost.affine_in_covariance().then(|| {
                let nout = 1 + prob.keep_out.len() + prob.constraints.count();
                let m = lay.m;
                XuHessian {
                    v: vec![0.0; NX + NU],
                    val: vec![0.0; nout],
                    jac: DMatrix::zeros(nout, NX + NU),
                    hess: DMatrix::zeros(NX + NU, NX + NU),
                    map: (0..NX)
                        .map(|a| lay.vmap(a))
                        .chain((0..NU).map(|a| lay.vmap(NX + m + a)))
                        .collect(),
                }
            }),
            feedback_trials: true,
            restoration: None,
            restorations: 0,
            gaps: 0.0,
            skip_aug: Vec::new(),
            radius: set.trust_region_init,
            control_scale,
            shift_weight: shift_weight(&control_scale),
            a_sym,
            a_ord,
            p_sym,
            p_ord,
            a_vals: Vec::new(),
            p_vals: Vec::new(),
            q: vec![0.0; lay.n],
            b: vec![0.0; lay.rows],
            last_qp: None,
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

    pub(super) fn warm_duals(&mut self, mult: &Multipliers<NX>) {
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

    /// The current iterate, its multipliers and the iteration count, saved.
    pub(super) fn certified(&self, iters: usize) -> Certified<NX, NU> {
        Certified {
            it: self.it.clone(),
            meas: self.meas,
            y: self.y.clone(),
            iters,
        }
    }

    /// Returns to a saved (certified) iterate; its iteration count.
    pub(super) fn restore(&mut self, saved: Certified<NX, NU>) -> usize {
        self.it = saved.it;
        self.meas = saved.meas;
        // The iterate was evaluated before: this cannot fail.
        let _ = self.eval_first();
        self.y = saved.y;
        saved.iters
    }

    pub(super) fn push_record(&mut self, rec: IterationRecord, observer: &mut dyn Observer) {
        observer.iter(&rec);
        self.history.push(rec);
    }
}

/// `mean(s^2) / s_i^2` (see `Sqp::shift_weight`).
fn shift_weight<const NU: usize>(s: &[f64; NU]) -> [f64; NU] {
    if s.iter().all(|&v| v == s[0]) {
        return [1.0; NU];
    }
    let mean = s.iter().map(|v| v * v).sum::<f64>() / NU as f64;
    s.map(|v| mean / (v * v))
}

/// The parts of an initial guess for horizon `k`, checked: the controls,
/// the states (if given) and the multipliers (if warm).
#[allow(clippy::type_complexity)]
fn checked_guess<const NX: usize, const NU: usize>(
    guess: InitialGuess<'_, NX, NU>,
    k: usize,
) -> Result<
    (
        Vec<SVector<f64, NU>>,
        Option<Vec<SVector<f64, NX>>>,
        Option<Multipliers<NX>>,
    ),
    SolveError,
> {
    let out = match guess {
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
                finite_guess("initial state x", t, xt.as_slice())?;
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
    for (t, ut) in out.0.iter().enumerate() {
        finite_guess("initial control u", t, ut.as_slice())?;
    }
    Ok(out)
}

/// An error naming the first non-finite entry of `v`, the guess's `what`
/// at step `t` (as `what[t][i]`).
fn finite_guess(what: &str, t: usize, v: &[f64]) -> Result<(), SolveError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(SolveError::InitialGuess(ModelError::NonFinite {
            what: format!("{what}[{t}][{i}]"),
            value: v[i],
        })),
        None => Ok(()),
    }
}

/// The iterate of the controls `u`: the states `x_guess` (their first
/// replaced by the start) or, without them, rolled out from the start;
/// the covariances rolled out from the states and controls.
pub(super) fn initial_iterate<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    u: Vec<SVector<f64, NU>>,
    x_guess: Option<Vec<SVector<f64, NX>>>,
) -> Result<Iterate<NX, NU>, SolveError>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    let k = u.len();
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
    Ok(it)
}

/// A placeholder pattern until [`Sqp::build_patterns`] fixes the real one.
fn empty_pattern() -> (SymbolicSparseColMat<usize>, faer::sparse::Argsort<usize>) {
    SymbolicSparseColMat::try_new_from_indices(1, 1, &[]).expect("a 1 x 1 pattern without entries")
}

impl StageCache {
    /// The buffers of one stage of `lay` (`nx` states).
    fn new(lay: &Layout, nx: usize) -> Self {
        let (nw, nv) = (lay.nw(), lay.nv());
        let no = 1 + lay.nk + lay.ng;
        let ns = nx + sym_len(nx);
        Self {
            sval: vec![0.0; ns],
            sjac: DMatrix::zeros(ns, nw),
            oval: vec![0.0; no],
            ojac: DMatrix::zeros(no, nv),
            w: vec![0.0; nw],
            v: vec![0.0; nv],
        }
    }
}
