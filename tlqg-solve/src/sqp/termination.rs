//! When to stop and what to report: the equality multipliers by the
//! adjoint recursion, the KKT residuals, the diagnosis of failures, the
//! constraint margins and violations, and the plan.

use super::rollout::measure;
use super::state::{Iterate, Sqp};
use crate::observer::Observer;
use crate::plan::{Infeasibility, Multipliers, Plan, Residuals, Status, Violation};
use crate::problem::{Problem, StageConstraints};
use crate::settings::Settings;
use crate::transcription::Layout;
use faer::sparse::SparseColMat;
use nalgebra::SVector;
use tlqg_model::{Cost, Dynamics, Observation};

/// Iterations without a fall in the violation after which a failed
/// subproblem means local infeasibility (see `Sqp::diagnose`).
const INFEASIBLE_WINDOW: usize = 5;

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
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

    /// Dual infeasibility `|grad J + A^T y|_inf` over the primal variables,
    /// and the complementarity of the inequalities and cones.
    pub(super) fn kkt(&self, a: &SparseColMat<usize, f64>) -> (f64, f64) {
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

    /// A failed subproblem at an infeasible point where the violation has
    /// not fallen over the last [`INFEASIBLE_WINDOW`] iterations is the
    /// symptom, not the cause: the multipliers grow without bound at a
    /// local minimiser of the violation, and the subproblems degrade with
    /// them. That is reported as [`Status::LocallyInfeasible`], with the
    /// violated constraints; any other failure stays as it is.
    pub(super) fn diagnose(&self, failure: Status, set: &Settings) -> Status {
        let h = &self.history;
        let stuck = self.meas.primal_inf > set.tol_primal
            && h.len() >= INFEASIBLE_WINDOW
            && self.meas.primal_inf > 0.999 * h[h.len() - INFEASIBLE_WINDOW].primal_inf;
        if stuck && matches!(failure, Status::SubproblemFailed(_)) {
            self.infeasible()
        } else {
            failure
        }
    }

    /// Local infeasibility at the current iterate, its violations listed
    /// (the restoration phase adds its evidence).
    pub(super) fn infeasible(&self) -> Status {
        Status::LocallyInfeasible(Infeasibility {
            violations: violations(self.prob, &self.lay, &self.it),
            restoration: None,
        })
    }

    /// The plan at the current iterate, with `status` and its residuals,
    /// margins and multipliers recomputed.
    pub(super) fn finish(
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
            restorations: self.restorations,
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

/// The point of the segment `a -> b` in the plane closest to `o`.
pub(super) fn closest_on_segment(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let s = if len2 > 0.0 {
        (((o[0] - a[0]) * dx + (o[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + s * dx, a[1] + s * dy]
}

/// Distance from `o` to the segment `a -> b` in the plane.
pub(super) fn segment_distance(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let c = closest_on_segment(o, a, b);
    (c[0] - o[0]).hypot(c[1] - o[1])
}

/// Margins of every constraint, recomputed from scratch.
pub(super) fn residuals<M, S, C, G, const NX: usize, const NU: usize>(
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
pub(super) fn violations<M, S, C, G, const NX: usize, const NU: usize>(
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
