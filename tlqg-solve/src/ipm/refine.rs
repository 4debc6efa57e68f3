//! One Newton direction: the complementarity right-hand side through the
//! scaling, the block elimination, and iterative refinement against the
//! full (unreduced) Newton system.

use super::cones::{jordan_div, per_block, scale_w, w2_mul};
use super::inf_norm;
use super::setup::Setup;

impl Setup {
    /// One Newton solve (see [`IpmBackend`](super::IpmBackend)): residuals
    /// in `w.rx/ry/rz`, the complementarity right-hand side in `w.ds_rhs`;
    /// the direction lands in `w.dx/dy/dz/ds`.
    pub(super) fn newton(&mut self, refinement: usize) {
        let (n, ne) = (self.n, self.ne);
        let mut t2 = std::mem::take(&mut self.w.t2);
        self.complementarity_rhs(&mut t2);
        // The full system [P A_e^T G^T; A_e 0 0; G 0 -W^2] [dx; dy; dz] =
        // [-r_x; -r_y; -t2], by the reduced elimination, refined on the full
        // system (the elimination alone loses accuracy in dz where W^-2 is
        // large).
        let mut f = Full {
            x: std::mem::take(&mut self.w.f1),
            y: std::mem::take(&mut self.w.f2),
            z: std::mem::take(&mut self.w.f3),
        };
        for i in 0..n {
            f.x[i] = -self.w.rx[i];
        }
        for e in 0..ne {
            f.y[e] = -self.w.ry[e];
        }
        for i in 0..self.ni {
            f.z[i] = -t2[i];
        }
        let mut d = Full {
            x: std::mem::take(&mut self.w.dx),
            y: std::mem::take(&mut self.w.dy),
            z: std::mem::take(&mut self.w.dz),
        };
        self.block_solve(&f.x, &f.y, &f.z, &mut d.x, &mut d.y, &mut d.z);
        let scale = 1.0 + inf_norm(&f.x).max(inf_norm(&f.y)).max(inf_norm(&f.z));
        let mut gdx = std::mem::take(&mut self.w.ds);
        self.refine(refinement, scale, &t2, &mut f, &mut d, &mut gdx);
        self.w.dx = d.x;
        self.w.dy = d.y;
        self.w.f1 = f.x;
        self.w.f2 = f.y;
        self.w.f3 = f.z;
        // ds from the linearised primal rows (exact there, whatever the
        // conditioning of W): G dx + ds = -r_z.
        self.ineq.mul(&self.w.dx, &mut gdx);
        for i in 0..self.ni {
            gdx[i] = -self.w.rz[i] - gdx[i];
        }
        self.w.dz = d.z;
        self.w.ds = gdx;
        self.w.t2 = t2;
    }

    /// The cone rows' right-hand side `t2 = r_z + W (lambda \ d_s)` (with
    /// `lambda \ d_s` in `w.t1`).
    fn complementarity_rhs(&mut self, t2: &mut [f64]) {
        let mut t1 = std::mem::take(&mut self.w.t1);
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
        self.w.t1 = t1;
    }

    /// Up to `refinement` steps of iterative refinement of the direction
    /// `d` against the full system with right-hand side `(-r_x, -r_y,
    /// -t2)`, stopping once its residual `f` is below `1e-15 scale` or the
    /// iteration's refinement target (`gdx`: work space).
    fn refine(
        &mut self,
        refinement: usize,
        scale: f64,
        t2: &[f64],
        f: &mut Full,
        d: &mut Full,
        gdx: &mut [f64],
    ) {
        let (n, ne) = (self.n, self.ne);
        for _ in 0..refinement {
            // Residuals of the full system.
            self.p_full.mul(&d.x, &mut f.x);
            self.eq.t_mul_add(&d.y, &mut f.x);
            self.ineq.t_mul_add(&d.z, &mut f.x);
            for i in 0..n {
                f.x[i] = -self.w.rx[i] - f.x[i];
            }
            self.eq.mul(&d.x, &mut f.y);
            for e in 0..ne {
                f.y[e] = -self.w.ry[e] - f.y[e];
            }
            self.ineq.mul(&d.x, &mut f.z);
            per_block(
                &self.blocks,
                self.no,
                &self.w.wbar,
                &self.w.eta,
                w2_mul,
                |e, v| e * e * v,
                &d.z,
                gdx,
            );
            for i in 0..self.ni {
                f.z[i] = -t2[i] - (f.z[i] - gdx[i]);
            }
            let worst = inf_norm(&f.x).max(inf_norm(&f.y)).max(inf_norm(&f.z));
            if worst <= (1e-15 * scale).max(self.w.ref_tol) {
                break;
            }
            let (mut cx, mut cy, mut cz) = (
                std::mem::take(&mut self.w.cx),
                std::mem::take(&mut self.w.cy),
                std::mem::take(&mut self.w.cz),
            );
            self.block_solve(&f.x, &f.y, &f.z, &mut cx, &mut cy, &mut cz);
            d.x.iter_mut().zip(&cx).for_each(|(a, b)| *a += b);
            d.y.iter_mut().zip(&cy).for_each(|(a, b)| *a += b);
            d.z.iter_mut().zip(&cz).for_each(|(a, b)| *a += b);
            self.w.cx = cx;
            self.w.cy = cy;
            self.w.cz = cz;
        }
    }
}

/// A vector of the full Newton system, in its three parts: the unknowns,
/// the equality rows and the cone rows.
struct Full {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}
