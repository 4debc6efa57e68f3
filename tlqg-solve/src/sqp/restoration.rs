//! The feasibility restoration phase.
//!
//! Before the solve reports "locally infeasible", and whenever the
//! optimality phase is stuck infeasible (five accepted steps in a row
//! without a fall in the violation while the subproblem needs slacks), it
//! minimises the constraint violation alone, with a small proximity term
//! to the iterate where the phase started (as IPOPT's restoration phase
//! does): the problem's objective is replaced by
//! `zeta/2 sum_t |D (u_t - u_t^R)|^2` (`D` the inverse control scale), the
//! elastic slacks keep the l1 penalty, and the same SQP iterations run on
//! that problem from a fresh trust region, shift and penalty. The phase
//! ends
//!
//! - at a feasible point: the solve continues from there with the
//!   problem's objective;
//! - at a point where the violation no longer falls, with the violation
//!   still positive: the status is then [`Status::LocallyInfeasible`] with
//!   the phase's evidence ([`Restoration`]), among them the best decrease
//!   of the linearised violation the last subproblem found;
//! - at a limit (iterations, time) or a non-finite evaluation: that status.

use super::iterate::{Exit, Progress};
use super::state::{Measures, Sqp};
use super::termination::violations;
use crate::observer::Observer;
use crate::plan::{Infeasibility, Restoration, Status};
use crate::problem::StageConstraints;
use crate::qp::ConicBackend;
use nalgebra::SVector;
use tlqg_model::{Cost, Dynamics, Observation};

/// Weight of the proximity term, in units of the control scale squared.
const ZETA: f64 = 1e-4;
/// The l1 penalty the phase starts with (its objective is the small
/// proximity term, so the multipliers of the violated rows stay far below).
const PENALTY: f64 = 1.0;
/// Restoration phases per attempt; a solve that needs more goes on to
/// report what the last one found.
pub(super) const MAX_PHASES: usize = 3;
/// Iterations in a row without a 0.1% fall of the violation after which
/// the phase has found a stationary point of the violation.
pub(super) const STATIONARY_WINDOW: usize = 15;

/// The restoration phase's objective: the proximity term to the controls
/// where it started.
#[derive(Clone, Debug)]
pub(super) struct Proximity<const NU: usize> {
    /// The controls where the phase started.
    pub(super) u_ref: Vec<SVector<f64, NU>>,
    /// `zeta / scale_i^2` per control component.
    pub(super) weight: [f64; NU],
}

impl<const NU: usize> Proximity<NU> {
    /// `sum_t sum_i weight_i / 2 (u_t,i - u^R_t,i)^2`.
    pub(super) fn value(&self, u: &[SVector<f64, NU>]) -> f64 {
        u.iter()
            .zip(&self.u_ref)
            .map(|(u, r)| {
                (0..NU)
                    .map(|i| 0.5 * self.weight[i] * (u[i] - r[i]).powi(2))
                    .sum::<f64>()
            })
            .sum()
    }

    /// The gradient's entry for control `i` of `u_t` (`t` 1-based).
    pub(super) fn gradient(&self, t: usize, i: usize, u: &SVector<f64, NU>) -> f64 {
        self.weight[i] * (u[i] - self.u_ref[t - 1][i])
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// The objective and violation of the current iterate, for the phase
    /// the solver is in (the problem's objective, or the restoration
    /// phase's proximity term).
    pub(super) fn measure_iterate(&self, it: &super::state::Iterate<NX, NU>) -> Measures {
        let mut ms = super::rollout::measure(self.prob, &self.lay, it);
        if let Some(prox) = &self.restoration {
            ms.objective = prox.value(&it.u);
        }
        ms
    }

    /// Whether a status is one the restoration phase should get a chance
    /// to overturn: local infeasibility in the optimality phase, with
    /// phases left.
    pub(super) fn restorable(&self, status: &Status) -> bool {
        matches!(status, Status::LocallyInfeasible(_)) && self.can_restore()
    }

    /// Whether a restoration phase may start: not in one, and fewer than
    /// [`MAX_PHASES`] so far.
    pub(super) fn can_restore(&self) -> bool {
        self.restoration.is_none() && self.restorations < MAX_PHASES
    }

    /// Runs the restoration phase from the current iterate (see the module
    /// documentation). `Ok` at a feasible point, with the optimality phase
    /// set up to continue from it; otherwise the status the solve ends
    /// with.
    pub(super) fn restore_feasibility(
        &mut self,
        pr: &mut Progress<NX, NU>,
        observer: &mut dyn Observer,
        backend: &mut dyn ConicBackend,
    ) -> Result<(), Status> {
        let set = self.set;
        let start_iter = pr.iters;
        let theta0 = self.meas.viol;
        self.restorations += 1;
        let mut weight = [0.0; NU];
        for (w, s) in weight.iter_mut().zip(&self.control_scale) {
            *w = ZETA / (s * s);
        }
        self.restoration = Some(Proximity {
            u_ref: self.it.u.clone(),
            weight,
        });
        self.reset_phase(PENALTY);
        let mut rp = Progress::starting_at(pr.iters);
        let outcome = loop {
            match self.iteration(&mut rp, observer, backend) {
                Ok(()) | Err(Exit::Next) => {
                    if self.meas.primal_inf <= set.tol_primal {
                        break Ok(());
                    }
                }
                Err(Exit::Stop(Status::Converged)) => break Ok(()),
                Err(Exit::Stop(Status::LocallyInfeasible(inf))) => break Err(inf.violations),
                Err(Exit::Stop(other)) => {
                    pr.iters = rp.iters;
                    self.leave_restoration();
                    return Err(other);
                }
            }
        };
        pr.iters = rp.iters;
        match outcome {
            Ok(()) => {
                self.leave_restoration();
                Ok(())
            }
            Err(violated) => {
                let evidence = Restoration {
                    iterations: pr.iters - start_iter,
                    violation_start: theta0,
                    violation: self.meas.viol,
                    stalled_for: rp.since_best,
                };
                self.leave_restoration();
                let violations = if violated.is_empty() {
                    violations(self.prob, &self.lay, &self.it)
                } else {
                    violated
                };
                Err(Status::LocallyInfeasible(Infeasibility {
                    violations,
                    restoration: Some(evidence),
                }))
            }
        }
    }

    /// Back to the problem's objective at the current iterate, with a fresh
    /// penalty, trust region, shift and multipliers.
    fn leave_restoration(&mut self) {
        self.restoration = None;
        self.reset_phase(self.set.penalty_init);
    }

    /// A fresh start of a phase at the current iterate: the penalty, the
    /// trust region, the shift, the regularisation and the multipliers
    /// reset, the measures of the phase's objective.
    fn reset_phase(&mut self, penalty: f64) {
        self.penalty = penalty;
        self.radius = self.set.trust_region_init;
        self.mu = 0.0;
        self.reg = self.set.regularization;
        self.skip_aug.clear();
        self.y.fill(0.0);
        self.meas = self.measure_iterate(&self.it);
    }
}
