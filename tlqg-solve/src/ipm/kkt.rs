//! The reduced Newton system `[P + G^T W^-2 G + d I, A_e^T; A_e, -d I]`:
//! its fixed part per subproblem, the cone blocks' `W^-2` terms, its
//! factorisation and solves, and the elimination of the cone rows.

use super::cones::{omega, omega_blocks};
use super::setup::Setup;
use crate::qp::ConicQp;

impl Setup {
    /// What stays fixed during one subproblem: the values of `A_e` and `G`,
    /// the right-hand sides `h` and `be`, and the fixed part of the reduced
    /// matrix: `P`, `A_e`, the regularisation (`kv_base`), and each cone
    /// block's rows of `G` as a dense matrix over its columns (`gdense`).
    pub(super) fn prepare(&mut self, qp: &ConicQp<'_>, reg: f64) {
        let (n, ne) = (self.n, self.ne);
        self.eq.gather(qp.a.val());
        self.ineq.gather(qp.a.val());
        self.p_full.gather(qp.p.val());
        for (v, &r) in self.w.h.iter_mut().zip(&self.in_row) {
            *v = qp.b[r];
        }
        for (v, &r) in self.w.be.iter_mut().zip(&self.eq_row) {
            *v = qp.b[r];
        }
        let kb = &mut self.kv_base;
        kb.iter_mut().for_each(|v| *v = 0.0);
        for (k, &v) in qp.p.val().iter().enumerate() {
            kb[self.p_pos[k]] += v;
        }
        for (k, &v) in self.eq.val.iter().enumerate() {
            kb[self.e_pos[k]] += v;
        }
        for i in 0..n {
            kb[self.diag_pos[i]] += reg;
        }
        for e in 0..ne {
            kb[self.diag_pos[n + e]] -= reg;
        }
        self.base_finite = kb.iter().all(|v| v.is_finite());
        self.kv.copy_from_slice(&self.kv_base);
        self.gdense.iter_mut().for_each(|v| *v = 0.0);
        for (bi, b) in self.blocks.iter().enumerate() {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let gb = &mut self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            for r in 0..b.dim {
                let row = b.start + r;
                for k in self.ineq.pat.ptr()[row]..self.ineq.pat.ptr()[row + 1] {
                    gb[r * nc + self.g_loc[k]] += self.ineq.val[k];
                }
            }
        }
    }

    /// Fills the reduced matrix with `Omega = W^-2` (identity when
    /// `identity`) over [`Setup::prepare`]'s fixed part, and factors it.
    pub(super) fn factor(&mut self, identity: bool, reg: f64) -> Result<(), String> {
        let no = self.no;
        // Non-negative rows: Omega = z / s.
        for bi in 0..no {
            self.w.omx[bi] = if identity {
                1.0
            } else {
                let e = self.w.eta[bi];
                1.0 / (e * e)
            };
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(no) {
            let d = b.dim;
            let om = &mut self.w.omx[self.om_ptr[bi]..self.om_ptr[bi] + d * d];
            if identity {
                om.iter_mut().for_each(|v| *v = 0.0);
                for r in 0..d {
                    om[r * d + r] = 1.0;
                }
            } else {
                omega(&self.w.wbar[b.start..b.start + d], self.w.eta[bi], om);
            }
        }
        self.factor_omega(reg)
    }

    /// Fills the reduced matrix with the cone blocks' `Omega` as left in
    /// `w.omx` (block `bi`'s `dim x dim` matrix, row-major, from
    /// `om_ptr[bi]`) over [`Setup::prepare`]'s fixed part, and factors it.
    pub(super) fn factor_omega(&mut self, reg: f64) -> Result<(), String> {
        let kv = &mut self.kv;
        // Only the cone terms' positions differ from `kv_base`.
        for &p in &self.bp_distinct {
            kv[p] = self.kv_base[p];
        }
        // Non-negative rows: a rank-one term each.
        for bi in 0..self.no {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let gb = &self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            let mut slot = self.bp_ptr[bi];
            let om = self.w.omx[bi];
            for ca in 0..nc {
                let ga = om * gb[ca];
                for &gc in &gb[ca..nc] {
                    kv[self.bp[slot]] += ga * gc;
                    slot += 1;
                }
            }
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(self.no) {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let d = b.dim;
            let gb = &self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            let mut slot = self.bp_ptr[bi];
            let om = &self.w.omx[self.om_ptr[bi]..self.om_ptr[bi] + d * d];
            // og = Omega G_b, then G_b^T og into the upper pairs.
            let og = &mut self.w.og[..d * nc];
            for r in 0..d {
                for c in 0..nc {
                    let mut acc = 0.0;
                    for q in 0..d {
                        acc += om[r * d + q] * gb[q * nc + c];
                    }
                    og[r * nc + c] = acc;
                }
            }
            for ca in 0..nc {
                for cb in ca..nc {
                    let mut acc = 0.0;
                    for r in 0..d {
                        acc += gb[r * nc + ca] * og[r * nc + cb];
                    }
                    kv[self.bp[slot]] += acc;
                    slot += 1;
                }
            }
        }
        if !self.base_finite || self.bp_distinct.iter().any(|&p| !kv[p].is_finite()) {
            return Err("non-finite reduced system".into());
        }
        self.w.factorizations += 1;
        self.ldl
            .factor(&self.kv, &self.signs, reg.max(1e-12), 1e-13)
            .map_err(|e| format!("LDL^T factorisation failed: {e}"))?;
        Ok(())
    }

    /// Solves the reduced system for `w.rhs` into `w.sol`.
    pub(super) fn reduced_solve(&mut self) {
        let mut sol = std::mem::take(&mut self.w.sol);
        for (i, &pi) in self.perm_inv.iter().enumerate() {
            sol[pi] = self.w.rhs[i];
        }
        self.ldl.solve(&mut sol);
        for (i, &pi) in self.perm_inv.iter().enumerate() {
            self.w.rhs[i] = sol[pi];
        }
        sol.copy_from_slice(&self.w.rhs);
        self.w.sol = sol;
    }

    /// Solves `[P A_e^T G^T; A_e 0 0; G 0 -W^2] [x; y; z] = [r1; r2; r3]` by
    /// eliminating `z = W^-2 (G x - r3)`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn block_solve(
        &mut self,
        r1: &[f64],
        r2: &[f64],
        r3: &[f64],
        x: &mut [f64],
        y: &mut [f64],
        z: &mut [f64],
    ) {
        let n = self.n;
        omega_blocks(&self.blocks, self.no, &self.w.wbar, &self.w.eta, r3, z);
        let mut rhs = std::mem::take(&mut self.w.rhs);
        rhs[..n].copy_from_slice(r1);
        self.ineq.t_mul_add(z, &mut rhs[..n]);
        rhs[n..].copy_from_slice(r2);
        self.w.rhs = rhs;
        self.reduced_solve();
        x.copy_from_slice(&self.w.sol[..n]);
        y.copy_from_slice(&self.w.sol[n..]);
        self.ineq.mul(x, z);
        for i in 0..self.ni {
            z[i] -= r3[i];
        }
        let mut t = std::mem::take(&mut self.w.om_t);
        omega_blocks(&self.blocks, self.no, &self.w.wbar, &self.w.eta, z, &mut t);
        z.copy_from_slice(&t);
        self.w.om_t = t;
    }
}
