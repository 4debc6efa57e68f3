//! Globalisation: the l1 merit function and its penalty, the trial
//! rollouts of the line search, and the trust region on the controls.

use super::augment::Aug;
use super::iterate::Search;
use super::rollout::checked_covariance_step;
use super::state::{Iterate, Measures, Sqp};
use crate::problem::StageConstraints;
use crate::qp::{ConicBackend, ConicQp, QpSolution, QpStatus};
use faer::sparse::SparseColMat;
use std::time::Instant;
use tlqg_model::sym::pack;
use tlqg_model::{Cost, Dynamics, Observation};

/// Feasible iterations in a row whose steps were cut or held at the trust
/// radius after which an excessive penalty is reset (see `Sqp::run`).
const CRAWL_ITERATIONS: usize = 10;

/// A penalty above this multiple of `max(multipliers, penalty_init)` is
/// excessive.
const PENALTY_EXCESS: f64 = 10.0;

/// Iterates within this multiple of the primal tolerance count as feasible
/// for the crawl test of `Sqp::reset_excess_penalty`: the second-order
/// violation that the rollouts leave on curved constraints keeps an iterate
/// just above the tolerance while it crawls.
pub(super) const NEAR_FEASIBLE: f64 = 100.0;

/// The trust region never shrinks below this (in units of the control scale).
const MIN_RADIUS: f64 = 1e-8;

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    pub(super) fn hard_multiplier_max(&self, z: &[f64]) -> f64 {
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

    /// The trial iterate for step length `alpha`: a nonlinear rollout with
    /// the sweep's feedback, `u' = u + alpha du - K (s' - s - alpha ds)`
    /// (`u' = u + alpha du` when `feedback_trials` is off),
    /// `x'_t = f(x'_{t-1}, u'_{t-1}) - (1 - alpha) gap_t`, covariances by
    /// the recursion. It closes the dynamics gaps exactly (no Maratos
    /// effect from the dynamics) and agrees with the linear step to first
    /// order. `None` if the model is not finite there.
    pub(super) fn trial(
        &self,
        d: &[f64],
        alpha: f64,
    ) -> Result<(Iterate<NX, NU>, Measures), (usize, String)> {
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
        let ms = self.measure_iterate(&it);
        if !ms.objective.is_finite() {
            return Err((l.k, "objective".into()));
        }
        if !ms.viol.is_finite() {
            return Err((l.k, "constraint violation".into()));
        }
        Ok((it, ms))
    }

    /// The penalty of the l1 merit function before the line search: above
    /// the largest multiplier of the hard rows in the subproblem's duals
    /// `z` (exactness of the merit; the equality multipliers are the
    /// adjoint ones of this iterate; the elastic rows' multipliers are
    /// bounded by the penalty itself and do not count), and raised further
    /// until the step `d` (with `slack` the sum of the subproblem's elastic
    /// slacks) is a descent direction. Returns the predicted
    /// (first-order) decrease of the merit function.
    pub(super) fn update_penalty(&mut self, z: &[f64], d: &[f64], slack: f64) -> f64 {
        let ymax = self.hard_multiplier_max(z);
        if self.penalty < 1.1 * ymax {
            self.penalty = (2.0 * ymax).min(1e10);
        }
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
        pred
    }

    /// Backtracking from the step length `alpha0` of the step `d` (halving
    /// down to `min_step`) until a trial rollout meets the Armijo condition
    /// on the merit function with the predicted decrease `pred`. With
    /// `correctable`, a rejected full step whose violation is not below the
    /// iterate's ends the search at once, its trial iterate in
    /// [`Search::full`], for the second-order correction to try first.
    pub(super) fn line_search(
        &mut self,
        d: &[f64],
        pred: f64,
        alpha0: f64,
        correctable: bool,
    ) -> Search<NX, NU> {
        let set = self.set;
        let tl = Instant::now();
        let mut alpha = alpha0;
        let mut accepted = None;
        let mut nonfinite = None;
        let mut full = None;
        while alpha >= set.min_step {
            let trial = self.trial(d, alpha);
            if let Err(e) = &trial {
                nonfinite = Some(e.clone());
            }
            if let Ok((it, ms)) = trial {
                if self.acceptable(&ms, alpha, pred) {
                    accepted = Some((it, ms));
                    break;
                }
                if correctable && alpha >= 1.0 && ms.viol >= self.meas.viol {
                    full = Some(it);
                    break;
                }
            }
            alpha *= 0.5;
        }
        self.timings.line_search += tl.elapsed().as_secs_f64();
        Search {
            accepted,
            alpha,
            nonfinite,
            full,
        }
    }

    /// Whether a trial with measures `ms` at step length `alpha` meets the
    /// Armijo condition on the merit function with the predicted decrease
    /// `pred`.
    pub(super) fn acceptable(&self, ms: &Measures, alpha: f64, pred: f64) -> bool {
        let merit0 = self.meas.objective + self.penalty * self.meas.viol;
        let merit = ms.objective + self.penalty * ms.viol;
        let tol = 1e-12 * merit0.abs().max(1.0);
        merit
            <= merit0 - self.set.armijo * alpha * pred.max(0.0)
                + if pred <= 0.0 { tol } else { 0.0 }
    }

    /// The second-order correction after a rejected full step whose trial
    /// iterate `trial` did not lower the violation: the subproblem of `sol`
    /// solved again with its rows linearised at the trial (see
    /// `Sqp::correction_rhs`), and that step's full trial, kept if it meets
    /// the Armijo condition with the first step's predicted decrease
    /// `pred`. Returns the corrected subproblem's solution (its duals
    /// shifted back past the augmentation `augs`) and the accepted trial.
    pub(super) fn second_order_correction(
        &mut self,
        trial: &Iterate<NX, NU>,
        sol: &QpSolution,
        a: &SparseColMat<usize, f64>,
        augs: &[Aug],
        pred: f64,
        backend: &mut dyn ConicBackend,
    ) -> Option<(QpSolution, Iterate<NX, NU>, Measures)> {
        let n_main = self.lay.n_main;
        let (p, q) = self.last_qp.take()?;
        let b = self.correction_rhs(trial, &sol.x[..n_main], a);
        let tq = Instant::now();
        let mut corrected = backend.solve(&ConicQp {
            p: p.as_ref(),
            q: &q,
            a: a.as_ref(),
            b: &b,
            cones: &self.lay.cones,
        });
        self.timings.subproblem += tq.elapsed().as_secs_f64();
        self.last_qp = Some((p, q));
        if !matches!(corrected.status, QpStatus::Solved | QpStatus::AlmostSolved) {
            return None;
        }
        Self::unaugment_duals(&mut corrected.z, &corrected.x, augs);
        let tl = Instant::now();
        let out = self.trial(&corrected.x[..n_main], 1.0);
        self.timings.line_search += tl.elapsed().as_secs_f64();
        let (it, ms) = out.ok()?;
        self.acceptable(&ms, 1.0, pred)
            .then_some((corrected, it, ms))
    }

    /// The largest control step of `d` in units of the trust radius's
    /// scale.
    pub(super) fn trust_region_use(&self, d: &[f64]) -> f64 {
        (0..self.lay.k)
            .flat_map(|t| (0..NU).map(move |i| (t, i)))
            .map(|(t, i)| d[self.lay.col_u(t + 1) + i].abs() / self.control_scale[i])
            .fold(0.0f64, f64::max)
    }

    /// A penalty left far above the multipliers by the infeasible phase
    /// makes every feasible step pay for its second-order violation many
    /// times over: the line search and the trust region then cut the steps
    /// to ~1e-4 for hundreds of iterations (Maratos-like). After
    /// [`CRAWL_ITERATIONS`] (near-)feasible steps in a row (counted in `crawl`)
    /// that were cut (`alpha < 1`) or held at the radius, the penalty comes
    /// back to twice the multipliers (or the initial weight); the usual
    /// rules raise it again if it is then too small.
    pub(super) fn reset_excess_penalty(&mut self, crawl: &mut usize, alpha: f64, at_radius: bool) {
        let set = self.set;
        if (alpha < 1.0 || at_radius) && self.meas.primal_inf <= NEAR_FEASIBLE * set.tol_primal {
            *crawl += 1;
        } else {
            *crawl = 0;
        }
        if *crawl >= CRAWL_ITERATIONS {
            *crawl = 0;
            let floor = self.hard_multiplier_max(&self.y).max(set.penalty_init);
            if self.penalty > PENALTY_EXCESS * floor {
                self.penalty = 2.0 * floor;
            }
        }
    }

    /// After an accepted step of length `alpha` that used `used` of the
    /// trust region: grow the radius after a full step that reached it,
    /// shrink it to a cut step.
    pub(super) fn update_trust_region(&mut self, alpha: f64, used: f64, at_radius: bool) {
        if alpha >= 1.0 {
            if at_radius {
                self.radius = (2.0 * self.radius).min(1e6);
            }
        } else {
            self.radius = (alpha * used).max(MIN_RADIUS);
        }
    }

    /// After a rejected step: a tenth of the radius; `false` if it is
    /// already at its floor.
    pub(super) fn shrink_trust_region(&mut self) -> bool {
        if self.radius > MIN_RADIUS {
            self.radius = (self.radius * 0.1).max(MIN_RADIUS);
            true
        } else {
            false
        }
    }
}
