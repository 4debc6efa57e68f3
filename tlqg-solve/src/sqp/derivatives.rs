//! Stage derivatives at the iterate: the first derivatives of the
//! dynamics, the covariance step, the costs and constraints (with the
//! model's Taylor data the Hessians reuse), and the exact Lagrangian
//! Hessian, one window per stage.

use super::state::Sqp;
use crate::plan::Status;
use crate::problem::StageConstraints;
use crate::settings::HessianMode;
use crate::transcription::{ObjFn, ObjXuFn, StageFn};
use nalgebra::DMatrix;
use std::time::Instant;
use tlqg_ad::{hessian_weighted, jacobian};
use tlqg_model::check::DynamicsFn;
use tlqg_model::sym::{pack, sym_len, unpack};
use tlqg_model::{Cost, Dynamics, Observation, jacobian_except_prior};

/// Window positions (see [`Layout::wmap`] and [`Layout::vmap`]) of the
/// entries of the stage vector `w` (`w`), of the cost and constraint
/// vector `v` (`v`), and of the dynamics' `(x_{t-1}, u_{t-1})`, which lead
/// `w` (`d`, positions in `w`).
pub(super) struct WindowMaps {
    pub(super) w: Vec<usize>,
    pub(super) v: Vec<usize>,
    pub(super) d: Vec<usize>,
}

/// Adds the column-major `n x n` matrix `src` (`n = map.len()`) into the
/// column-major `nwin x nwin` window `dst`, entry `(a, b)` at
/// `(map[a], map[b])`.
pub(super) fn scatter_add(src: &[f64], map: &[usize], dst: &mut [f64], nwin: usize) {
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

pub(super) fn non_finite(what: &str, step: usize) -> Status {
    Status::NonFiniteEvaluation {
        step,
        what: what.into(),
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// Stage inputs `w` and `v` of the current iterate.
    pub(super) fn fill_inputs(&mut self) {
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

    pub(super) fn first_derivatives(&mut self) -> Result<(), Status> {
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
            match self.taylors.get(t - 1) {
                // The covariance rows' P+_{t-1} columns in closed form,
                // the other columns by dual passes in their directions
                // only (the dynamics' P columns stay zero).
                Some(tay) => {
                    jacobian_except_prior::<_, NX, NU>(
                        &StageFn::new(&prob.model, Some(tay)),
                        &c.w,
                        &mut c.sval,
                        &mut c.sjac,
                        &mut self.jws,
                    );
                    let blocks = prob.model.prior_blocks(tay);
                    let (sj, p0) = (&mut c.sjac, NX + NU);
                    blocks.jacobian_into(|r, col, v| sj[(NX + r, p0 + col)] = v);
                    match self.prior.get_mut(t - 1) {
                        Some(b) => *b = blocks,
                        None => self.prior.push(blocks),
                    }
                }
                None => jacobian(
                    &StageFn::new(&prob.model, None),
                    &c.w,
                    &mut c.sval,
                    &mut c.sjac,
                    &mut self.jws,
                ),
            }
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

    /// Exact second derivatives of the Lagrangian, one window
    /// `[x_{t-1}, P_{t-1}, u_{t-1}, x_t, P_t]` per stage.
    pub(crate) fn eval_hessians(&mut self) -> Result<Vec<DMatrix<f64>>, Status> {
        let l = self.lay.clone();
        let nwin = l.nwin();
        let exact = self.set.hessian == HessianMode::Exact;
        // (The buffers of the previous iteration's windows, when returned.)
        let mut windows = std::mem::take(&mut self.windows);
        windows.resize_with(l.k, || DMatrix::zeros(nwin, nwin));
        let mut wd = [0.0; NX];
        let mut wc = vec![0.0; l.m];
        let mut wts = vec![0.0; 1 + l.nk + l.ng];
        for t in 1..=l.k {
            // (Owned while it is filled: the compiler then keeps its shape
            // in registers.)
            let mut hw = std::mem::take(&mut windows[t - 1]);
            hw.as_mut_slice().fill(0.0);
            if exact {
                self.equality_hessian(t, &mut wd, &mut wc, &mut hw)?;
            }
            self.objective_hessian(t, exact, &mut wts, &mut hw)?;
            windows[t - 1] = hw;
        }
        Ok(windows)
    }

    /// Adds stage `t`'s curvature of the dynamics and covariance rows,
    /// `-lambda_dyn . f - lambda_cov . Phi`, to its window `hw` (`wd`, `wc`:
    /// the multipliers' buffers).
    fn equality_hessian(
        &mut self,
        t: usize,
        wd: &mut [f64; NX],
        wc: &mut [f64],
        hw: &mut DMatrix<f64>,
    ) -> Result<(), Status> {
        let prob = self.prob;
        let l = &self.lay;
        let c = &mut self.stages[t - 1];
        let hs = &mut self.hs;
        // Dynamics: -lambda_dyn . f over (x_{t-1}, u_{t-1}), second-order forward.
        for (i, v) in wd.iter_mut().enumerate() {
            *v = -self.y[l.dyn_row(t) + i];
        }
        hessian_weighted(
            &DynamicsFn::<M, NX, NU>(prob.model.dynamics()),
            &c.w[..NX + NU],
            &wd[..],
            &mut hs.dval,
            &mut hs.djac,
            &mut hs.dhess,
            &mut self.hws,
        );
        // Covariance: -lambda_cov . Phi over w, forward over reverse,
        // with the model's derivatives taken by `eval_first` here.
        for (i, v) in wc.iter_mut().enumerate() {
            *v = -self.y[l.cov_row(t) + i];
        }
        debug_assert_eq!(self.taylors[t - 1].point(), &c.w[..]);
        prob.model.covariance_step_hessian_structured(
            &self.taylors[t - 1],
            &self.prior[t - 1],
            wc,
            &mut hs.cgrad,
            &mut hs.shess,
            &mut self.jws,
        );
        if hs
            .shess
            .as_slice()
            .iter()
            .chain(hs.dhess.as_slice())
            .any(|v| !v.is_finite())
        {
            return Err(non_finite("Hessian of the dynamics or covariance step", t));
        }
        // (x_{t-1}, u_{t-1}) lead the stage vector `w`.
        let (wm, dm) = (&self.win_maps.w, &self.win_maps.d);
        scatter_add(hs.dhess.as_slice(), dm, hs.shess.as_mut_slice(), l.nw());
        scatter_add(hs.shess.as_slice(), wm, hw.as_mut_slice(), l.nwin());
        Ok(())
    }

    /// Adds stage `t`'s curvature of the cost and, with `exact`, of the
    /// keep-out and user constraints weighted by their multipliers, to its
    /// window `hw` (`wts`: the weights' buffer).
    fn objective_hessian(
        &mut self,
        t: usize,
        exact: bool,
        wts: &mut [f64],
        hw: &mut DMatrix<f64>,
    ) -> Result<(), Status> {
        let l = &self.lay;
        let c = &mut self.stages[t - 1];
        wts.fill(0.0);
        // (The restoration phase's objective is its proximity term alone.)
        wts[0] = if self.restoration.is_some() { 0.0 } else { 1.0 };
        if exact {
            // The keep-out zones' curvature only once the iterate is
            // feasible: while it is not, their (elastic) multipliers reach
            // the penalty, and `y (d^2 g)`, negative along the zone's
            // boundary, made the shift `mu` and the steps crawl into the
            // zones (measured over the corpus: 238 instead of 234 of 250
            // converge, 205 instead of 199 of 228 as good as IPOPT; dropping
            // it only for the rows inside a zone: 202).
            let feasible = self.meas.primal_inf <= self.set.tol_primal;
            for j in 0..l.nk {
                wts[1 + j] = if feasible {
                    self.y[l.keep_row(t, j)]
                } else {
                    0.0
                };
            }
            for i in 0..l.ng {
                wts[1 + l.nk + i] = self.y[l.user_row(t, i)];
            }
        }
        let f = ObjFn { p: self.prob, t };
        if let Some(xu) = &mut self.xu {
            // A cost affine in the covariance (and constraints that never
            // depend on it): the Hessian over (x_t, u_{t-1}) alone, the
            // P rows being zero (for 12 states 3 instead of 78 passes).
            let m = l.m;
            xu.v[..NX].copy_from_slice(&c.v[..NX]);
            xu.v[NX..].copy_from_slice(&c.v[NX + m..]);
            let g = ObjXuFn {
                f,
                pm: unpack(&c.v[NX..NX + m]),
            };
            hessian_weighted(
                &g,
                &xu.v,
                wts,
                &mut xu.val,
                &mut xu.jac,
                &mut xu.hess,
                &mut self.hws,
            );
            if xu.hess.as_slice().iter().any(|v| !v.is_finite()) {
                return Err(non_finite("Hessian of the cost or constraints", t));
            }
            scatter_add(xu.hess.as_slice(), &xu.map, hw.as_mut_slice(), l.nwin());
        } else {
            hessian_weighted(
                &f,
                &c.v,
                wts,
                &mut c.oval,
                &mut c.ojac,
                &mut self.hs.ohess,
                &mut self.hws,
            );
            if self.hs.ohess.as_slice().iter().any(|v| !v.is_finite()) {
                return Err(non_finite("Hessian of the cost or constraints", t));
            }
            scatter_add(
                self.hs.ohess.as_slice(),
                &self.win_maps.v,
                hw.as_mut_slice(),
                l.nwin(),
            );
        }
        if let Some(prox) = &self.restoration {
            let uo = NX + l.m; // window offset of u_{t-1}
            for i in 0..NU {
                hw[(uo + i, uo + i)] += prox.weight[i];
            }
        }
        Ok(())
    }
}
