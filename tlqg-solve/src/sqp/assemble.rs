//! The conic subproblem at the iterate: the fixed sparsity patterns of
//! `A` and `P`, their values in that order, the vectors `b` and `q`, and
//! the subproblem assembled from the convexified blocks and solved.

use super::augment::Aug;
use super::state::{Iterate, Sqp};
use crate::plan::Status;
use crate::problem::StageConstraints;
use crate::qp::{ConicBackend, ConicQp};
use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
use nalgebra::DMatrix;
use std::time::Instant;
use tlqg_model::sym::pack;
use tlqg_model::{Cost, Dynamics, Observation};

/// Growth of the control-block shift `mu` when the Riccati sweep fails
/// while the iterate is infeasible.
const MU_GROWTH: f64 = 10.0;

/// The same once the iterate is feasible (see [`Sqp::subproblem`]).
const MU_GROWTH_FEASIBLE: f64 = 2.0;

/// Collects `(row, col)` pairs or values in one fixed order.
pub(super) enum Emit<'v> {
    Pattern(Vec<Pair<usize, usize>>),
    Values(&'v mut Vec<f64>),
}

impl Emit<'_> {
    #[inline]
    pub(super) fn push(&mut self, row: usize, col: usize, val: f64) {
        match self {
            Emit::Pattern(p) => p.push(Pair { row, col }),
            Emit::Values(v) => v.push(val),
        }
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// Fixes the sparsity patterns of `A` and `P` once.
    pub(super) fn build_patterns(&mut self) {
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

    /// Emits the constraint matrix in its fixed order: the equality rows,
    /// then the inequality and cone rows.
    pub(super) fn emit_a(&self, e: &mut Emit<'_>) {
        self.emit_equalities(e);
        self.emit_inequalities(e);
    }

    /// The dynamics and covariance rows, stage by stage: `x_t - f = 0`
    /// and `vech P_t - Phi = 0`, linearised.
    fn emit_equalities(&self, e: &mut Emit<'_>) {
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
    }

    /// The keep-out and user rows with their slacks, the slack bounds, the
    /// state and control bounds, the trust-region rows, the goal cone and
    /// the control cones.
    fn emit_inequalities(&self, e: &mut Emit<'_>) {
        let l = &self.lay;
        let m = l.m;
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
    pub(super) fn emit_p(&self, blocks: &[DMatrix<f64>], e: &mut Emit<'_>) {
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
            for i in 0..NU {
                let delta = self.radius * self.control_scale[i];
                self.b[l.tr_row(t, i)] = delta;
                self.b[l.tr_row(t, i) + 1] = delta;
            }
            // Gradient of the objective (in the restoration phase, of the
            // proximity term alone).
            if let Some(prox) = &self.restoration {
                for i in 0..NU {
                    self.q[l.col_u(t) + i] += prox.gradient(t, i, &it.u[t - 1]);
                }
                continue;
            }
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
        let mut b = std::mem::take(&mut self.b);
        self.bound_rhs(&self.it, &mut b);
        self.b = b;
    }

    /// The right-hand sides of the rows that are explicit in the iterate
    /// `it` (the state and control boxes, the control balls, the goal
    /// ball) into `b`.
    pub(super) fn bound_rhs(&self, it: &Iterate<NX, NU>, b: &mut [f64]) {
        let l = &self.lay;
        for t in 1..=l.k {
            for (idx, &(i, upper, bound)) in l.bx.iter().enumerate() {
                b[l.bx_row(t, idx)] = if upper {
                    bound - it.x[t][i]
                } else {
                    it.x[t][i] - bound
                };
            }
            for (idx, &(i, upper, bound)) in l.bu.iter().enumerate() {
                b[l.bu_row(t, idx)] = if upper {
                    bound - it.u[t - 1][i]
                } else {
                    it.u[t - 1][i] - bound
                };
            }
            if l.has_ctrl {
                let r = l.ctrl_row(t);
                b[r] = self.prob.control_radius.unwrap_or(0.0);
                for i in 0..NU {
                    b[r + 1 + i] = it.u[t - 1][i];
                }
            }
        }
        if let Some(g) = &self.prob.goal {
            let r = l.goal_row();
            b[r] = g.planned_radius();
            for i in 0..NX {
                b[r + 1 + i] = it.x[l.k][i] - g.center[i];
            }
        }
    }

    /// The right-hand side of the second-order correction after the trial
    /// iterate `trial` of the step `d` (the main columns): every
    /// inequality and cone row linearised at `trial` and shifted back by
    /// the step, `b_row(trial) + (A d)_row`, so that the corrected
    /// subproblem's step meets the constraints to second order where the
    /// trial met them to first order only (the curvature of the keep-out
    /// zones, and the rollout's departure from the linearised dynamics at
    /// the goal ball). The dynamics, covariance, trust-region and slack
    /// rows keep the subproblem's own right-hand side.
    pub(crate) fn correction_rhs(
        &self,
        trial: &Iterate<NX, NU>,
        d: &[f64],
        a: &SparseColMat<usize, f64>,
    ) -> Vec<f64> {
        let l = &self.lay;
        let mut ad = vec![0.0; self.b.len()];
        for (col, &dc) in d.iter().enumerate().take(l.n_main) {
            if dc == 0.0 {
                continue;
            }
            let rows = a.symbolic().row_idx_of_col_raw(col);
            let vals = a.val_of_col(col);
            for (&r, &v) in rows.iter().zip(vals) {
                ad[r] += v * dc;
            }
        }
        let mut bs = self.b.clone();
        self.bound_rhs(trial, &mut bs);
        let mut shifted = |r: usize, value: f64| bs[r] = value + ad[r];
        for t in 1..=l.k {
            let (x, u) = (&trial.x[t], &trial.u[t - 1]);
            if let Some((ix, iy)) = self.prob.position {
                for (j, z) in self.prob.keep_out.iter().enumerate() {
                    shifted(l.keep_row(t, j), -z.value([x[ix], x[iy]]));
                }
            }
            for i in 0..l.ng {
                shifted(l.user_row(t, i), -self.prob.constraints.eval(i, t, x, u));
            }
        }
        // The rows `bound_rhs` wrote at the trial, shifted back by the step.
        let mut shift = |r: usize| bs[r] += ad[r];
        for t in 1..=l.k {
            (0..l.bx.len()).for_each(|idx| shift(l.bx_row(t, idx)));
            (0..l.bu.len()).for_each(|idx| shift(l.bu_row(t, idx)));
            if l.has_ctrl {
                (0..=NU).for_each(|i| shift(l.ctrl_row(t) + i));
            }
        }
        if self.prob.goal.is_some() {
            (0..=NX).for_each(|i| shift(l.goal_row() + i));
        }
        bs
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

    pub(super) fn assemble_p(&mut self, windows: &[DMatrix<f64>]) -> SparseColMat<usize, f64> {
        let mut vals = std::mem::take(&mut self.p_vals);
        vals.clear();
        self.emit_p(windows, &mut Emit::Values(&mut vals));
        let p = SparseColMat::new_from_argsort(self.p_sym.clone(), &self.p_ord, &vals)
            .expect("P values");
        self.p_vals = vals;
        p
    }

    /// Assembles and solves the subproblem at the current iterate, with or
    /// without the convexifying augmentation (raising the shift `mu` until
    /// the Riccati sweep succeeds).
    pub(super) fn subproblem(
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
        let has_normals = self.set_ball_normals(augs, &mut sweep);
        loop {
            let mut gains = std::mem::take(&mut self.gains);
            // The balls' normal shifts only where the sweep needs more
            // than this `mu` without them (they slow the steps that leave
            // a ball: on the nx sweep's point masses, whose balls the
            // sweep never needs, 11 instead of 7 iterations at nx = 12).
            sweep.use_normals = false;
            let mut ok = self.convexify(self.mu, &mut qcorr, &mut gains, &mut sweep);
            if !ok && has_normals {
                sweep.use_normals = true;
                ok = self.convexify(self.mu, &mut qcorr, &mut gains, &mut sweep);
            }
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
        self.last_qp = Some((p, qqp));
        Ok(sol)
    }
}
