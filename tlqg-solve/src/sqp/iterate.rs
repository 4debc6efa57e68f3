//! The SQP iteration loop, as a sequence of named phases: the KKT test at
//! the iterate, the step direction (Hessians, convexification, subproblem),
//! the KKT test with the subproblem's multipliers, the penalty and the line
//! search, the step's acceptance or rejection, and the progress checks
//! (stall, local infeasibility).

use super::augment::Aug;
use super::line_search::NEAR_FEASIBLE;
use super::restoration::STATIONARY_WINDOW;
use super::state::{Certified, Iterate, Measures, Sqp};
use crate::observer::{IterationRecord, Observer};
use crate::plan::{Plan, Status};
use crate::problem::StageConstraints;
use crate::qp::{ConicBackend, QpSolution, QpStatus};
use faer::sparse::SparseColMat;
use std::time::Instant;
use tlqg_model::{Cost, Dynamics, Observation};

/// Feasible iterations without progress before the solve reports a stall.
const STALL_ITERATIONS: usize = 10;

/// The largest magnitude of a step (the iteration table's `|d|`).
fn step_norm(d: &[f64]) -> f64 {
    d.iter().fold(0.0f64, |a, v| a.max(v.abs()))
}

/// Why an iteration ends before its last phase.
pub(super) enum Exit {
    /// The next iteration starts at the same iterate (already evaluated).
    Next,
    /// The solve stops with this status.
    Stop(Status),
}

/// What the loop carries from one iteration to the next, besides the
/// solver's state.
pub(super) struct Progress<const NX: usize, const NU: usize> {
    /// The iteration count.
    pub(super) iters: usize,
    /// Infeasible iterations in a row in which the violation did not fall
    /// while the subproblem needed slacks.
    stall: usize,
    /// The largest violation at the previous iterate.
    last_primal: f64,
    /// Consecutive feasible iterations without progress, and the best dual
    /// residual among them.
    pub(super) settled: usize,
    pub(super) settled_dual: f64,
    /// Whether the trust region and the shifts were restarted once after a
    /// stall.
    restarted: bool,
    /// A certified iterate whose last (small) step is being taken to
    /// polish it; restored if the step does not certify again.
    polish: Option<Certified<NX, NU>>,
    polished_once: bool,
    /// Feasible iterations in a row whose steps were cut or held at the
    /// trust radius (see [`Sqp::reset_excess_penalty`]).
    pub(super) crawl: usize,
    /// The latest line search that met a non-finite model output:
    /// (iteration, step, what).
    last_nonfinite: Option<(usize, usize, String)>,
    /// In the restoration phase: the least violation so far, and the
    /// iterations since it last fell by 0.1%.
    best_viol: f64,
    pub(super) since_best: usize,
}

impl<const NX: usize, const NU: usize> Progress<NX, NU> {
    /// A phase's progress from iteration `iters` on.
    pub(super) fn starting_at(iters: usize) -> Self {
        Self {
            iters,
            stall: 0,
            last_primal: f64::INFINITY,
            settled: 0,
            settled_dual: f64::INFINITY,
            restarted: false,
            polish: None,
            polished_once: false,
            crawl: 0,
            last_nonfinite: None,
            best_viol: f64::INFINITY,
            since_best: 0,
        }
    }
}

/// The line search's outcome: the accepted trial iterate and its step
/// length, and the latest non-finite model output it met (step, what).
pub(super) struct Search<const NX: usize, const NU: usize> {
    pub(super) accepted: Option<(Iterate<NX, NU>, Measures)>,
    pub(super) alpha: f64,
    pub(super) nonfinite: Option<(usize, String)>,
    /// The rejected full step's trial, left for the second-order
    /// correction (see [`Sqp::line_search`]).
    pub(super) full: Option<Iterate<NX, NU>>,
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// Iterates from the initial guess until a status is reached; the plan
    /// at the last (or the restored certified) iterate.
    pub(super) fn run(
        &mut self,
        observer: &mut dyn Observer,
        backend: &mut dyn ConicBackend,
    ) -> Plan<NX, NU> {
        observer.init(self.lay.n, self.lay.rows);
        let mut pr = Progress::starting_at(0);
        if let Err(s) = self.eval_first() {
            return self.finish(s, 0, observer);
        }
        let mut status = loop {
            match self.iteration(&mut pr, observer, backend) {
                Ok(()) | Err(Exit::Next) => {}
                // Before "locally infeasible": the restoration phase, and
                // from the feasible point it finds, a fresh optimality phase.
                Err(Exit::Stop(s)) if self.restorable(&s) => {
                    match self.restore_feasibility(&mut pr, observer, backend) {
                        Ok(()) => pr = Progress::starting_at(pr.iters),
                        Err(s) => break s,
                    }
                }
                Err(Exit::Stop(s)) => break s,
            }
        };
        let mut iters = pr.iters;
        if let Some(saved) = pr.polish.take() {
            // Whatever stopped the polishing step, the saved point is certified.
            iters = self.restore(saved);
            status = Status::Converged;
        }
        self.finish(status, iters, observer)
    }

    /// One iteration at an evaluated iterate: `Ok` once it has moved to the
    /// next (evaluated) iterate.
    pub(super) fn iteration(
        &mut self,
        pr: &mut Progress<NX, NU>,
        observer: &mut dyn Observer,
        backend: &mut dyn ConicBackend,
    ) -> Result<(), Exit> {
        let te = Instant::now();
        self.fill_vectors();
        let a = self.assemble_a();
        self.multipliers(&a);
        let (dual_inf, compl) = self.kkt(&a);
        let mut rec = IterationRecord {
            iter: pr.iters,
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
        self.check_iterate(pr, &rec, dual_inf, compl, observer)?;
        let (sol, augs) = self.direction(te, &a, pr, &mut rec, observer, backend)?;
        self.check_subproblem_multipliers(&sol, &a, pr, &mut rec, observer)?;
        let d = &sol.x[..self.lay.n_main];
        let slack: f64 = sol.x[self.lay.n_main..].iter().map(|s| s.max(0.0)).sum();
        rec.step_norm = step_norm(d);
        let pred = self.update_penalty(&sol.z, d, slack);
        if pred < -1e-12 * self.meas.objective.abs().max(1.0)
            && self.meas.primal_inf <= self.set.tol_primal
            && self.restoration.is_none()
            && !augs.is_empty()
            && self.skip_aug.is_empty()
        {
            // At a feasible iterate, not a descent direction of the
            // objective: the terms of rows that bind only nearly (within
            // `NEAR` of their bound) pull them onto it at the objective's
            // expense, however short the step. Solve again from here
            // without any of them.
            self.skip_aug = augs.iter().map(Aug::row).collect();
            return Err(self.next_iteration(pr, &rec, observer));
        }
        // (The correction only where the iterate is (nearly) feasible: there a
        // full step's second-order violation is what the merit rejects.)
        let correctable = self.set.second_order_correction
            && self.meas.primal_inf <= NEAR_FEASIBLE * self.set.tol_primal;
        let mut search = self.line_search(d, pred, 1.0, correctable);
        let mut sol = sol;
        if let Some(trial) = search.full.take() {
            // The full step did not lower the violation: the second-order
            // correction first, then the backtracking as without it.
            match self.second_order_correction(&trial, &sol, &a, &augs, pred, backend) {
                Some((corrected, it, ms)) => {
                    sol = corrected;
                    rec.step_norm = step_norm(&sol.x[..self.lay.n_main]);
                    search.accepted = Some((it, ms));
                    search.alpha = 1.0;
                }
                None => {
                    let d = &sol.x[..self.lay.n_main];
                    search = self.line_search(d, pred, 0.5, false);
                }
            }
        }
        if let Some((step, what)) = &search.nonfinite {
            pr.last_nonfinite = Some((pr.iters, *step, what.clone()));
        }
        match search.accepted {
            Some((it, ms)) => {
                rec.step = search.alpha;
                self.accept(pr, &rec, it, ms, search.alpha, &sol, dual_inf);
            }
            None => self.reject(pr, &rec, &sol, &augs, slack, search.nonfinite, observer)?,
        }
        self.push_record(rec, observer);
        pr.iters += 1;
        self.check_progress(pr, slack)?;
        pr.last_primal = self.meas.primal_inf;
        self.eval_first().map_err(Exit::Stop)
    }

    /// Ends the iteration (the record kept, the count advanced): the next
    /// one starts at the same iterate.
    fn next_iteration(
        &mut self,
        pr: &mut Progress<NX, NU>,
        rec: &IterationRecord,
        observer: &mut dyn Observer,
    ) -> Exit {
        self.push_record(rec.clone(), observer);
        pr.iters += 1;
        Exit::Next
    }

    /// Stops the solve with `status`, the record kept.
    fn stop(&mut self, status: Status, rec: &IterationRecord, observer: &mut dyn Observer) -> Exit {
        self.push_record(rec.clone(), observer);
        Exit::Stop(status)
    }

    /// The KKT test at the iterate with its own multipliers, the polishing
    /// step of a certified point, and the iteration and time limits.
    fn check_iterate(
        &mut self,
        pr: &mut Progress<NX, NU>,
        rec: &IterationRecord,
        dual_inf: f64,
        compl: f64,
        observer: &mut dyn Observer,
    ) -> Result<(), Exit> {
        let set = self.set;
        if self.meas.primal_inf <= set.tol_primal
            && dual_inf <= set.tol_dual
            && compl <= set.tol_compl
        {
            if pr.polished_once || pr.iters >= set.max_iter || self.start.elapsed() >= set.max_time
            {
                // (Polished or not: this point is certified.)
                pr.polish = None;
                return Err(self.stop(Status::Converged, rec, observer));
            }
            // Certified: take one more (small) step, and keep the
            // better-converged point if it certifies again.
            pr.polished_once = true;
            pr.polish = Some(self.certified(pr.iters));
        } else if pr.polish.is_some() {
            // The polishing step did not certify: the saved point is
            // restored after the loop.
            return Err(Exit::Stop(Status::Converged));
        }
        if pr.iters >= set.max_iter {
            return Err(self.stop(Status::IterationLimit, rec, observer));
        }
        if self.start.elapsed() >= set.max_time {
            return Err(self.stop(Status::TimeLimit, rec, observer));
        }
        Ok(())
    }

    /// The step direction: the exact Hessians, the activity-preserving
    /// terms, the convexified subproblem and its solution (its duals
    /// shifted back to the true objective's), with the augmentation terms
    /// it used. A subproblem that fails raises the regularisation and
    /// starts the next iteration, until the regularisation is large.
    fn direction(
        &mut self,
        te: Instant,
        a: &SparseColMat<usize, f64>,
        pr: &mut Progress<NX, NU>,
        rec: &mut IterationRecord,
        observer: &mut dyn Observer,
        backend: &mut dyn ConicBackend,
    ) -> Result<(QpSolution, Vec<Aug>), Exit> {
        let windows = match self.eval_hessians() {
            Ok(w) => w,
            Err(s) => return Err(self.stop(s, rec, observer)),
        };
        self.timings.evaluation += te.elapsed().as_secs_f64();
        // The augmentation leaves the subproblem's solution unchanged only
        // if its constraints stay active; where the solution leaves one,
        // solve again without it.
        let augs = self.augmentation(&windows);
        let solved = self.subproblem(&windows, a, &augs, backend);
        self.windows = windows;
        let mut sol = match solved {
            Ok(v) => v,
            Err(s) => {
                let status = self.diagnose(s, self.set);
                return Err(self.stop(status, rec, observer));
            }
        };
        rec.regularization = self.mu;
        rec.qp_iterations = sol.iterations;
        match &sol.status {
            QpStatus::Solved | QpStatus::AlmostSolved => {}
            QpStatus::Infeasible => {
                let status = self.diagnose(
                    Status::SubproblemFailed(
                        "the conic subproblem is infeasible or unbounded".into(),
                    ),
                    self.set,
                );
                return Err(self.stop(status, rec, observer));
            }
            QpStatus::Failed(why) => {
                if self.reg < 1e2 {
                    self.reg = (self.reg * 100.0).max(1e-6);
                    return Err(self.next_iteration(pr, rec, observer));
                }
                let status = self.diagnose(Status::SubproblemFailed(why.clone()), self.set);
                return Err(self.stop(status, rec, observer));
            }
        }
        Self::unaugment_duals(&mut sol.z, &sol.x, &augs);
        Ok((sol, augs))
    }

    /// The subproblem's multipliers are the best estimate at this iterate:
    /// if they satisfy the KKT conditions here, stop (or, the first time,
    /// take the step to polish the point).
    fn check_subproblem_multipliers(
        &mut self,
        sol: &QpSolution,
        a: &SparseColMat<usize, f64>,
        pr: &mut Progress<NX, NU>,
        rec: &mut IterationRecord,
        observer: &mut dyn Observer,
    ) -> Result<(), Exit> {
        let set = self.set;
        if self.meas.primal_inf <= set.tol_primal && pr.polish.is_none() {
            let keep = std::mem::replace(&mut self.y, sol.z.clone());
            self.multipliers(a);
            let (dual_now, compl_now) = self.kkt(a);
            if dual_now <= set.tol_dual && compl_now <= set.tol_compl {
                rec.dual_inf = dual_now;
                rec.compl = compl_now;
                if pr.polished_once || pr.iters + 1 >= set.max_iter {
                    return Err(self.stop(Status::Converged, rec, observer));
                }
                // Certified: take this step too (see `check_iterate`).
                pr.polished_once = true;
                pr.polish = Some(self.certified(pr.iters));
            }
            self.y = keep;
        }
        Ok(())
    }

    /// Moves to the accepted trial iterate: the multipliers of the
    /// subproblem, the regularisation and shift relaxed, the trust region
    /// and the penalty updated, the stall counter advanced.
    #[allow(clippy::too_many_arguments)]
    fn accept(
        &mut self,
        pr: &mut Progress<NX, NU>,
        rec: &IterationRecord,
        it: Iterate<NX, NU>,
        ms: Measures,
        alpha: f64,
        sol: &QpSolution,
        dual_inf: f64,
    ) {
        let set = self.set;
        let d = &sol.x[..self.lay.n_main];
        let moved = alpha * rec.step_norm;
        let fell = self.meas.objective - ms.objective;
        if self.meas.primal_inf <= set.tol_primal
            && ms.primal_inf <= set.tol_primal
            && fell.abs() <= 1e-12 * self.meas.objective.abs().max(1.0)
            && moved <= 1e-9
        {
            pr.settled += 1;
            pr.settled_dual = pr.settled_dual.min(dual_inf);
        } else {
            pr.settled = 0;
            pr.settled_dual = f64::INFINITY;
        }
        self.skip_aug.clear();
        self.it = it;
        self.meas = ms;
        self.y.copy_from_slice(&sol.z);
        self.reg = (self.reg * 0.1).max(set.regularization);
        self.mu = if self.mu <= 1e-6 { 0.0 } else { self.mu * 0.1 };
        // Trust region: grow after a full step that used it, shrink to a cut step.
        let used = self.trust_region_use(d);
        let at_radius = used >= 0.9 * self.radius;
        self.reset_excess_penalty(&mut pr.crawl, alpha, at_radius);
        self.update_trust_region(alpha, used, at_radius);
    }

    /// No acceptable step: solve again without augmentation terms that
    /// outlived their constraints' activity, or end a polishing step, or
    /// shrink the trust region (weighing feasibility more while the
    /// subproblem needs slacks); once the radius is at its floor, stop with
    /// what holds the iterate back.
    #[allow(clippy::too_many_arguments)]
    fn reject(
        &mut self,
        pr: &mut Progress<NX, NU>,
        rec: &IterationRecord,
        sol: &QpSolution,
        augs: &[Aug],
        slack: f64,
        nonfinite: Option<(usize, String)>,
        observer: &mut dyn Observer,
    ) -> Result<(), Exit> {
        let set = self.set;
        if self.skip_aug.is_empty() && augs.iter().any(|g| !Self::augmentation_holds(&sol.x, g)) {
            // The augmentation outlived some constraint's activity and
            // biased the step: try again from here without those terms.
            self.skip_aug = augs
                .iter()
                .filter(|g| !Self::augmentation_holds(&sol.x, g))
                .map(Aug::row)
                .collect();
            return Err(self.next_iteration(pr, rec, observer));
        }
        if pr.polish.is_some() {
            return Err(self.stop(Status::Converged, rec, observer));
        }
        // Damp harder; while constraints are violated and the subproblem
        // needs slacks, also weigh feasibility more.
        if self.meas.primal_inf > set.tol_primal && slack > 1e-9 && self.penalty < 1e9 {
            self.penalty = (self.penalty * 10.0).min(1e10);
        }
        if self.shrink_trust_region() {
            return Err(self.next_iteration(pr, rec, observer));
        }
        let status = match nonfinite {
            Some((step, what)) => Status::NonFiniteEvaluation { step, what },
            None if self.meas.primal_inf > set.tol_primal => self.infeasible(),
            None => Status::LineSearchFailed,
        };
        Err(self.stop(status, rec, observer))
    }

    /// After a step: a feasible iterate that no longer moves restarts the
    /// trust region and shifts once, then stops as stalled; an infeasible
    /// one whose violation no longer falls while the subproblem needs
    /// slacks hands over to the restoration phase while one may run, else
    /// raises the penalty, and at the largest penalty stops as locally
    /// infeasible (or non-finite, if the steps towards feasibility kept
    /// meeting NaN or infinity).
    fn check_progress(&mut self, pr: &mut Progress<NX, NU>, slack: f64) -> Result<(), Exit> {
        let set = self.set;
        // In the restoration phase the violation is the objective: when it
        // no longer falls, the point is stationary for it.
        if self.restoration.is_some() {
            if self.meas.viol < (1.0 - 1e-3) * pr.best_viol {
                pr.best_viol = self.meas.viol;
                pr.since_best = 0;
            } else {
                pr.since_best += 1;
            }
            if pr.since_best >= STATIONARY_WINDOW {
                let _ = self.eval_first();
                return Err(Exit::Stop(self.infeasible()));
            }
        }
        if pr.settled >= STALL_ITERATIONS && !pr.restarted {
            // Once: restart the trust region and the regularisation, in
            // case they, not the problem, hold the iterate back.
            pr.restarted = true;
            pr.settled = 0;
            self.radius = set.trust_region_init;
            self.mu = 0.0;
            self.reg = set.regularization;
        } else if pr.settled >= STALL_ITERATIONS {
            let status = Status::Stalled {
                dual_inf: pr.settled_dual,
            };
            let _ = self.eval_first();
            return Err(Exit::Stop(status));
        }
        // Infeasibility: the violation no longer falls while the subproblem needs slacks.
        if self.meas.primal_inf > set.tol_primal && slack > 1e-9 {
            if self.meas.primal_inf > 0.999 * pr.last_primal {
                pr.stall += 1;
            } else {
                pr.stall = 0;
            }
            if pr.stall >= 5 {
                // Stuck: the restoration phase (while one may run) rather
                // than raising the penalty, which leaves the iterate where
                // it is while the multipliers and shifts grow until the
                // largest penalty (on the corpus, pc-036 spent 30 of its
                // 55 iterations so; 32 of the 250 cases are faster now,
                // every converged one at the same optimum: docs/solver.md).
                if self.can_restore() {
                    let _ = self.eval_first();
                    return Err(Exit::Stop(self.infeasible()));
                }
                if self.penalty >= 1e9 {
                    let status = match &pr.last_nonfinite {
                        // Steps towards feasibility kept meeting NaN or infinity.
                        Some((i, step, what)) if i + 5 >= pr.iters => Status::NonFiniteEvaluation {
                            step: *step,
                            what: what.clone(),
                        },
                        _ => self.infeasible(),
                    };
                    let _ = self.eval_first();
                    return Err(Exit::Stop(status));
                }
                self.penalty = (self.penalty * 10.0).min(1e10);
                pr.stall = 0;
            }
        } else {
            pr.stall = 0;
        }
        Ok(())
    }
}
