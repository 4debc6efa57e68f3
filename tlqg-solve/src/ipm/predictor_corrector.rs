//! The interior-point iterations: the cold or warm starting point, the
//! residuals and termination test, the Nesterov-Todd scaling, the
//! Mehrotra predictor and corrector, and the step to the cones' boundary.

use super::IpmSettings;
use super::cones::{
    cone_margin, cone_step, jordan_mul, nt_scaling, orthant_step, scale_w, scale_winv,
};
use super::inf_norm;
use super::setup::Setup;
use crate::qp::{ConicQp, QpSolution, QpStatus};

impl Setup {
    /// One subproblem; `warm`: from the previous solution's multipliers
    /// (see [`IpmSettings::warm_start`]). Leaves `w.solved` saying whether
    /// the iterate in `w` is a solution.
    pub(super) fn solve(
        &mut self,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        warm: bool,
    ) -> Result<QpSolution, String> {
        self.w.solved = false;
        self.prepare(qp, set.regularization);
        let (h, be) = (
            std::mem::take(&mut self.w.h),
            std::mem::take(&mut self.w.be),
        );
        self.w.active = None;
        let mut out = None;
        if warm && set.active_set {
            out = self.active_set(qp, set, &h, &be).map(Ok);
            self.w.active = Some(out.is_some());
        }
        let out = match out {
            Some(o) => o,
            None => self.iterate(qp, set, warm, &h, &be),
        };
        self.w.h = h;
        self.w.be = be;
        self.w.solved = out.is_ok();
        out
    }

    /// The interior-point iterations on the prepared subproblem, with its
    /// cone and equality right-hand sides `h` and `be`.
    pub(super) fn iterate(
        &mut self,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        warm: bool,
        h: &[f64],
        be: &[f64],
    ) -> Result<QpSolution, String> {
        let reg = set.regularization;
        let nu = self.blocks.len().max(1) as f64;
        let (nq, nb) = (inf_norm(qp.q), inf_norm(qp.b));
        if warm {
            self.warm_point(set.warm_margin, h)?;
        } else {
            self.cold_point(qp.q, h, be, reg)?;
        }
        for iter in 0..set.max_iter {
            let r = self.residuals(qp.q, h, be);
            let mu = r.gap / nu;
            if !(r.dres.is_finite() && r.pres.is_finite() && r.gap.is_finite()) {
                return Err("non-finite interior-point iterate".into());
            }
            if r.dres <= set.tol_feas * (1.0 + nq)
                && r.pres <= set.tol_feas * (1.0 + nb)
                && r.gap <= set.tol_gap * (1.0 + r.pobj.abs())
            {
                return Ok(self.solution(qp, iter));
            }
            // The Newton system needs solving only well below the residuals
            // this iteration reduces.
            self.w.ref_tol = set.refinement_ratio * r.dres.max(r.pres).max(mu);
            self.scaling()?;
            self.factor(false, reg)?;
            let sigma = self.predictor(r.gap);
            self.corrector(sigma, mu, set.refinement);
            self.take_step();
        }
        Err(format!(
            "no convergence in {} interior-point iterations",
            set.max_iter
        ))
    }

    /// The warm starting point: `x = 0`, `s = h`, `(y, z)` as left by the
    /// previous solution, every block moved inside its cone by at least
    /// `margin`.
    fn warm_point(&mut self, margin: f64, h: &[f64]) -> Result<(), String> {
        self.w.x.iter_mut().for_each(|v| *v = 0.0);
        self.w.s.copy_from_slice(h);
        let delta = margin;
        for blk in &self.blocks {
            for v in [&mut self.w.s, &mut self.w.z] {
                let m = cone_margin(&v[blk.start..blk.start + blk.dim]);
                if m.is_nan() || m < delta {
                    v[blk.start] += delta - m;
                }
            }
        }
        if self
            .w
            .s
            .iter()
            .chain(&self.w.z)
            .chain(&self.w.y)
            .any(|v| !v.is_finite())
        {
            return Err("non-finite warm start".into());
        }
        Ok(())
    }

    /// The cold starting point: the least-squares solve with `W = I`, then
    /// both `s = h - G x` and `z = G x - h` moved into their cones.
    fn cold_point(&mut self, q: &[f64], h: &[f64], be: &[f64], reg: f64) -> Result<(), String> {
        let (n, ni) = (self.n, self.ni);
        self.factor(true, reg)?;
        {
            let mut rhs = std::mem::take(&mut self.w.rhs);
            rhs[..n].iter_mut().for_each(|v| *v = 0.0);
            self.ineq.t_mul_add(h, &mut rhs[..n]);
            for i in 0..n {
                rhs[i] -= q[i];
            }
            rhs[n..].copy_from_slice(be);
            self.w.rhs = rhs;
        }
        self.reduced_solve();
        self.w.x.copy_from_slice(&self.w.sol[..n]);
        self.w.y.copy_from_slice(&self.w.sol[n..]);
        let mut gx = std::mem::take(&mut self.w.t1);
        self.ineq.mul(&self.w.x, &mut gx);
        for i in 0..ni {
            self.w.s[i] = h[i] - gx[i];
            self.w.z[i] = gx[i] - h[i];
        }
        self.w.t1 = gx;
        for v in [&mut self.w.s, &mut self.w.z] {
            let margin = self
                .blocks
                .iter()
                .map(|b| cone_margin(&v[b.start..b.start + b.dim]))
                .fold(f64::INFINITY, f64::min);
            if margin < 1.0 {
                for blk in &self.blocks {
                    v[blk.start] += 1.0 - margin;
                }
            }
        }
        Ok(())
    }

    /// The residuals of the iterate into `w.rx`, `w.ry`, `w.rz`, and its
    /// measures.
    fn residuals(&mut self, q: &[f64], h: &[f64], be: &[f64]) -> Residuals {
        let (n, ne, ni) = (self.n, self.ne, self.ni);
        let w = &mut self.w;
        let mut rx = std::mem::take(&mut w.rx);
        let mut ry = std::mem::take(&mut w.ry);
        let mut rz = std::mem::take(&mut w.rz);
        self.p_full.mul(&self.w.x, &mut rx);
        let pobj: f64 = (0..n).map(|i| (0.5 * rx[i] + q[i]) * self.w.x[i]).sum();
        for i in 0..n {
            rx[i] += q[i];
        }
        self.eq.t_mul_add(&self.w.y, &mut rx);
        self.ineq.t_mul_add(&self.w.z, &mut rx);
        self.eq.mul(&self.w.x, &mut ry);
        for e in 0..ne {
            ry[e] -= be[e];
        }
        self.ineq.mul(&self.w.x, &mut rz);
        for i in 0..ni {
            rz[i] += self.w.s[i] - h[i];
        }
        let gap: f64 = self.w.s.iter().zip(&self.w.z).map(|(a, b)| a * b).sum();
        let (dres, pres) = (inf_norm(&rx), inf_norm(&ry).max(inf_norm(&rz)));
        self.w.rx = rx;
        self.w.ry = ry;
        self.w.rz = rz;
        Residuals {
            pobj,
            gap,
            dres,
            pres,
        }
    }

    /// The iterate as the subproblem's solution after `iter` iterations,
    /// its multipliers in the subproblem's row order.
    fn solution(&self, qp: &ConicQp<'_>, iter: u32) -> QpSolution {
        let x = self.w.x.clone();
        let mut z = vec![0.0; qp.b.len()];
        for (e, &r) in self.eq_row.iter().enumerate() {
            z[r] = self.w.y[e];
        }
        for (i, &r) in self.in_row.iter().enumerate() {
            z[r] = self.w.z[i];
        }
        QpSolution {
            x,
            z,
            status: QpStatus::Solved,
            iterations: iter,
        }
    }

    /// The Nesterov-Todd scaling of every block at `(s, z)` into `w.wbar`
    /// and `w.eta`, and the scaled point `lambda = W z` into `w.lam`.
    fn scaling(&mut self) -> Result<(), String> {
        let no = self.no;
        for i in 0..no {
            let (si, zi) = (self.w.s[i], self.w.z[i]);
            if !(si > 0.0 && zi > 0.0) {
                return Err("iterate left its cone".into());
            }
            let eta = (si / zi).sqrt();
            self.w.wbar[i] = 1.0;
            self.w.eta[i] = eta;
            self.w.lam[i] = eta * zi;
        }
        for (bi, blk) in self.blocks.iter().enumerate().skip(no) {
            let r = blk.start..blk.start + blk.dim;
            let Some(eta) = nt_scaling(
                &self.w.s[r.clone()],
                &self.w.z[r.clone()],
                &mut self.w.wbar[r.clone()],
            ) else {
                return Err("iterate left its cone".into());
            };
            self.w.eta[bi] = eta;
            scale_w(
                &self.w.wbar[r.clone()],
                eta,
                &self.w.z[r.clone()],
                &mut self.w.lam[r],
            );
        }
        Ok(())
    }

    /// The affine (predictor) direction into `w.dxa`, `w.dya`, `w.dza`,
    /// `w.dsa`, on the factored system; returns the centring `sigma` from
    /// the gap its step would leave (`gap` now).
    fn predictor(&mut self, gap: f64) -> f64 {
        let no = self.no;
        let ni = self.ni;
        for i in 0..no {
            let l = self.w.lam[i];
            self.w.ds_rhs[i] = -l * l;
        }
        for blk in &self.blocks[no..] {
            let r = blk.start..blk.start + blk.dim;
            jordan_mul(
                &self.w.lam[r.clone()],
                &self.w.lam[r.clone()],
                &mut self.w.ds_rhs[r.clone()],
            );
            for i in r {
                self.w.ds_rhs[i] = -self.w.ds_rhs[i];
            }
        }
        // (Not refined: the predictor only sets the centring and the
        // second-order correction; refining it changes no iterate count
        // on paper-car.)
        self.newton(0);
        std::mem::swap(&mut self.w.dx, &mut self.w.dxa);
        std::mem::swap(&mut self.w.dy, &mut self.w.dya);
        std::mem::swap(&mut self.w.dz, &mut self.w.dza);
        std::mem::swap(&mut self.w.ds, &mut self.w.dsa);
        let alpha_a = self
            .max_step(&self.w.s, &self.w.dsa)
            .min(self.max_step(&self.w.z, &self.w.dza))
            .min(1.0);
        let gap_a: f64 = (0..ni)
            .map(|i| {
                (self.w.s[i] + alpha_a * self.w.dsa[i]) * (self.w.z[i] + alpha_a * self.w.dza[i])
            })
            .sum();
        if gap > 0.0 {
            (gap_a / gap).clamp(0.0, 1.0).powi(3)
        } else {
            0.0
        }
    }

    /// The combined (corrector) direction into `w.dx`, `w.dy`, `w.dz`,
    /// `w.ds`: `d_s = -lambda o lambda - (W^-1 ds_a) o (W dz_a) + sigma mu e`,
    /// refined `refinement` times at most.
    fn corrector(&mut self, sigma: f64, mu: f64, refinement: usize) {
        let no = self.no;
        for i in 0..no {
            let eta = self.w.eta[i];
            let (l, ds, dz) = (self.w.lam[i], self.w.dsa[i], self.w.dza[i]);
            self.w.ds_rhs[i] = -l * l - (ds / eta) * (dz * eta) + sigma * mu;
        }
        for (bi, blk) in self.blocks.iter().enumerate().skip(no) {
            let eta = self.w.eta[bi];
            let r = blk.start..blk.start + blk.dim;
            scale_winv(
                &self.w.wbar[r.clone()],
                eta,
                &self.w.dsa[r.clone()],
                &mut self.w.t1[r.clone()],
            );
            scale_w(
                &self.w.wbar[r.clone()],
                eta,
                &self.w.dza[r.clone()],
                &mut self.w.t2[r.clone()],
            );
            let corr = &mut self.w.corr[..blk.dim];
            jordan_mul(&self.w.t1[r.clone()], &self.w.t2[r.clone()], corr);
            jordan_mul(
                &self.w.lam[r.clone()],
                &self.w.lam[r.clone()],
                &mut self.w.ds_rhs[r.clone()],
            );
            for (k, i) in r.enumerate() {
                self.w.ds_rhs[i] = -self.w.ds_rhs[i] - corr[k];
            }
            self.w.ds_rhs[blk.start] += sigma * mu;
        }
        self.newton(refinement);
    }

    /// The step along the combined direction: 0.99 of the way to the
    /// cones' boundary, at most 1.
    fn take_step(&mut self) {
        let (n, ne, ni) = (self.n, self.ne, self.ni);
        let alpha = (0.99
            * self
                .max_step(&self.w.s, &self.w.ds)
                .min(self.max_step(&self.w.z, &self.w.dz)))
        .min(1.0);
        let w = &mut self.w;
        for i in 0..n {
            w.x[i] += alpha * w.dx[i];
        }
        for e in 0..ne {
            w.y[e] += alpha * w.dy[e];
        }
        for i in 0..ni {
            w.s[i] += alpha * w.ds[i];
            w.z[i] += alpha * w.dz[i];
        }
    }

    /// Largest `alpha` with `v + alpha dv` in every cone.
    pub(super) fn max_step(&self, v: &[f64], dv: &[f64]) -> f64 {
        let no = self.no;
        let mut alpha = f64::INFINITY;
        for (&v, &dv) in v[..no].iter().zip(&dv[..no]) {
            alpha = alpha.min(orthant_step(v, dv));
        }
        for b in &self.blocks[no..] {
            let r = b.start..b.start + b.dim;
            alpha = alpha.min(cone_step(&v[r.clone()], &dv[r]));
        }
        alpha
    }
}

/// The measures of an interior-point iterate.
struct Residuals {
    /// The primal objective `x^T P x / 2 + q^T x`.
    pobj: f64,
    /// The duality gap `s^T z`.
    gap: f64,
    /// The dual residual's and the primal residuals' largest magnitudes.
    dres: f64,
    pres: f64,
}
