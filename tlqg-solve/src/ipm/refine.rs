//! One Newton direction: the complementarity right-hand side through the
//! scaling, the block elimination, and iterative refinement against the
//! full (unreduced) Newton system.

use super::cones::{jordan_div, per_block, scale_w, w2_mul};
use super::inf_norm;
use super::setup::Setup;

impl Setup {
    /// One Newton solve (see [`IpmBackend`]): residuals in `w.rx/ry/rz`,
    /// the complementarity right-hand side in `w.ds_rhs`; the direction
    /// lands in `w.dx/dy/dz/ds`.
    pub(super) fn newton(&mut self, refinement: usize) {
        let (n, ne) = (self.n, self.ne);
        // u = lambda \ d_s (into t1), then t2 = r_z + W u.
        let mut t1 = std::mem::take(&mut self.w.t1);
        let mut t2 = std::mem::take(&mut self.w.t2);
        let no = self.no;
        // Non-negative rows: W = eta, lambda o u = lambda u.
        for i in 0..no {
            t1[i] = self.w.ds_rhs[i] / self.w.lam[i];
            t2[i] = self.w.eta[i] * t1[i] + self.w.rz[i];
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(no) {
            let r = b.start..b.start + b.dim;
            jordan_div(
                &self.w.lam[r.clone()],
                &self.w.ds_rhs[r.clone()],
                &mut t1[r.clone()],
            );
            scale_w(
                &self.w.wbar[r.clone()],
                self.w.eta[bi],
                &t1[r.clone()],
                &mut t2[r.clone()],
            );
            for i in r {
                t2[i] += self.w.rz[i];
            }
        }
        // The full system [P A_e^T G^T; A_e 0 0; G 0 -W^2] [dx; dy; dz] =
        // [-r_x; -r_y; -t2], by the reduced elimination, refined on the full
        // system (the elimination alone loses accuracy in dz where W^-2 is
        // large).
        let mut f1 = std::mem::take(&mut self.w.f1);
        let mut f2 = std::mem::take(&mut self.w.f2);
        let mut f3 = std::mem::take(&mut self.w.f3);
        for i in 0..n {
            f1[i] = -self.w.rx[i];
        }
        for e in 0..ne {
            f2[e] = -self.w.ry[e];
        }
        for i in 0..self.ni {
            f3[i] = -t2[i];
        }
        let (mut dx, mut dy, mut dz) = (
            std::mem::take(&mut self.w.dx),
            std::mem::take(&mut self.w.dy),
            std::mem::take(&mut self.w.dz),
        );
        self.block_solve(&f1, &f2, &f3, &mut dx, &mut dy, &mut dz);
        let scale = 1.0 + inf_norm(&f1).max(inf_norm(&f2)).max(inf_norm(&f3));
        let mut gdx = std::mem::take(&mut self.w.ds);
        for _ in 0..refinement {
            // Residuals of the full system.
            self.p_full.mul(&dx, &mut f1);
            self.eq.t_mul_add(&dy, &mut f1);
            self.ineq.t_mul_add(&dz, &mut f1);
            for i in 0..n {
                f1[i] = -self.w.rx[i] - f1[i];
            }
            self.eq.mul(&dx, &mut f2);
            for e in 0..ne {
                f2[e] = -self.w.ry[e] - f2[e];
            }
            self.ineq.mul(&dx, &mut f3);
            per_block(
                &self.blocks,
                self.no,
                &self.w.wbar,
                &self.w.eta,
                w2_mul,
                |e, v| e * e * v,
                &dz,
                &mut gdx,
            );
            for i in 0..self.ni {
                f3[i] = -t2[i] - (f3[i] - gdx[i]);
            }
            let worst = inf_norm(&f1).max(inf_norm(&f2)).max(inf_norm(&f3));
            if worst <= (1e-15 * scale).max(self.w.ref_tol) {
                break;
            }
            let (mut cx, mut cy, mut cz) = (
                std::mem::take(&mut self.w.cx),
                std::mem::take(&mut self.w.cy),
                std::mem::take(&mut self.w.cz),
            );
            self.block_solve(&f1, &f2, &f3, &mut cx, &mut cy, &mut cz);
            dx.iter_mut().zip(&cx).for_each(|(a, b)| *a += b);
            dy.iter_mut().zip(&cy).for_each(|(a, b)| *a += b);
            dz.iter_mut().zip(&cz).for_each(|(a, b)| *a += b);
            self.w.cx = cx;
            self.w.cy = cy;
            self.w.cz = cz;
        }
        self.w.dx = dx;
        self.w.dy = dy;
        self.w.f1 = f1;
        self.w.f2 = f2;
        self.w.f3 = f3;
        // ds from the linearised primal rows (exact there, whatever the
        // conditioning of W): G dx + ds = -r_z.
        self.ineq.mul(&self.w.dx, &mut gdx);
        for i in 0..self.ni {
            gdx[i] = -self.w.rz[i] - gdx[i];
        }
        self.w.dz = dz;
        self.w.ds = gdx;
        self.w.t1 = t1;
        self.w.t2 = t2;
    }
}
