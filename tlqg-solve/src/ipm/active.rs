//! The active-set step: a subproblem solved by Newton's method on the
//! optimality conditions of the previous subproblem's active set, accepted
//! only if the result passes the interior point's own termination test.
//!
//! Consecutive SQP subproblems usually share their active set (which
//! inequality rows hold with equality, which second-order cones sit on
//! their boundary). With the set known, the subproblem's optimality
//! conditions are a system of equations:
//!
//! ```text
//! P x + q + A_e^T y + G^T z = 0,   A_e x = b_e,
//! G_i x = h_i                      (active non-negative rows, z_i >= 0)
//! |s_1|^2 = s_0^2, s = h_b - G_b x (active cones, z_b = lambda (s_0, -s_1), lambda >= 0)
//! z = 0                            (the rest)
//! ```
//!
//! linear but for the cones' spheres. Newton's method on it starts from
//! the previous multipliers and from `x = 0` or the previous solution,
//! whichever has the smaller residuals; each iteration is one factorisation
//! of the interior point's reduced matrix with `Omega` a large penalty on
//! the active rows, `lambda D + rho (D s)(D s)^T` on the active cones (`D =
//! diag(-1, I)`) and zero on the rest, refined against the unpenalised
//! system. Without an active cone one iteration solves it; with one, a few.
//! Between iterations a primal-dual active-set update (once every sphere
//! is nearly met) lets a violated row or cone join the set and one whose
//! multiplier turned negative leave it. The point is returned only if it
//! meets the interior point's own test: residuals within the tolerances,
//! slacks in their cones, multipliers in theirs. Otherwise (the set changed
//! by more than a few rows, an apex, no convergence within a few
//! iterations) the interior point runs as it would without the step, so
//! the step changes the time, not the answer's quality.

use super::cones::cone_margin;
use super::setup::Setup;
use super::{IpmSettings, inf_norm};
use crate::qp::{ConicQp, QpSolution, QpStatus};

/// Newton iterations before the step gives up.
const MAX_NEWTON: usize = 8;
/// Changes to the active set in one update above which the step gives up.
const MAX_CHANGES: usize = 8;
/// Pending changes after a Newton step above which the step gives up
/// before the spheres are met (on paper-car, the misses count 35 and 95
/// after their first Newton step, the hits at most 7).
const EARLY_CHANGES: usize = 2 * MAX_CHANGES;
/// The active set is updated only once every active cone's sphere residual
/// `(|s_1|^2 - s_0^2) / 2` is within this fraction of `s_0^2`.
const SPHERE_NEAR: f64 = 1e-2;
/// A block whose slack margin and multiplier are both below this multiple
/// of `1 + max |z|` is weakly active, and the step is not tried.
const WEAK: f64 = 1e-8;
/// A solution is accepted only with multipliers at most this multiple of
/// the previous subproblem's largest.
const MULTIPLIER_GROWTH: f64 = 2.0;
/// Refinement steps per Newton iteration.
const MAX_REFINE: usize = 4;
/// The penalty on an active row, relative to the reduced matrix's diagonal
/// scale (rows normalised).
const PENALTY: f64 = 1e8;

/// The interior point's tolerances for one subproblem: dual and primal
/// residuals (absolute) and the gap (relative).
struct Tolerances {
    d: f64,
    p: f64,
    gap: f64,
}

impl Setup {
    /// The active-set step on the prepared subproblem (right-hand sides
    /// `h`, `be`), from the previous solution in `w.x`, `w.s`, `w.z`, `w.y`. On
    /// success leaves that solution in `w.x, w.y, w.z, w.s` and returns it;
    /// `None` leaves `w.x, w.y, w.z, w.s` as they were.
    pub(super) fn active_set(
        &mut self,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        h: &[f64],
        be: &[f64],
    ) -> Option<QpSolution> {
        let mut a = std::mem::take(&mut self.a);
        let out = self.active_set_newton(&mut a, qp, set, h, be);
        let sol = out.map(|iterations| self.active_solution(&a, qp, iterations));
        self.a = a;
        sol
    }

    /// Newton's method on the working set, tested against the interior
    /// point's criteria once the residuals are small, with an active-set
    /// update before each iteration; the Newton iterations it took, or
    /// `None` if it gave up.
    fn active_set_newton(
        &mut self,
        a: &mut ActiveWork,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        h: &[f64],
        be: &[f64],
    ) -> Option<u32> {
        let q = qp.q;
        let (nq, nb) = (inf_norm(q), inf_norm(qp.b));
        let tol = Tolerances {
            d: set.tol_feas * (1.0 + nq),
            p: set.tol_feas * (1.0 + nb),
            gap: set.tol_gap,
        };
        if !self.previous_active_set(a) {
            return None;
        }
        self.active_start(a, q, h, be, nq, nb);
        let scale = (0..self.n)
            .map(|i| self.kv_base[self.diag_pos[i]].abs())
            .fold(1.0f64, f64::max);
        // The previous subproblem's largest multiplier bounds the accepted ones.
        let zprev = inf_norm(&self.w.z).max(inf_norm(&self.w.y));
        let mut newton = 0u32;
        // (At the top of each pass `a` holds its point's residuals: from
        // `active_start`, then from the end of each Newton step.)
        loop {
            let dres = inf_norm(&a.f1);
            let pres = inf_norm(&a.f2).max(inf_norm(&a.fc));
            if !(dres.is_finite() && pres.is_finite()) {
                return None;
            }
            // The interior point's test, on the projected point (only near
            // a solution: the projection moves it by about the residuals).
            if dres <= 1e3 * tol.d && pres <= 1e3 * tol.p {
                a.save();
                self.active_point(a, q, h, be, true);
                if self.passes(a, &tol, zprev) {
                    return Some(newton);
                }
                // The unprojected point's residuals (`active_point` reads
                // only `x`, `y`, `lam` and the active set).
                a.restore();
            }
            if newton as usize == MAX_NEWTON {
                return None;
            }
            match self.update_active_set(a, &tol, newton) {
                None => return None,
                Some(0) => {}
                Some(_) => self.active_point(a, q, h, be, false),
            }
            newton += 1;
            self.active_newton_matrix(a, scale);
            if self.factor_omega(set.regularization).is_err() || !self.active_newton(a) {
                return None;
            }
            for i in 0..self.n {
                a.x[i] += a.dx[i];
            }
            for e in 0..self.ne {
                a.y[e] += a.dy[e];
            }
            for bi in 0..self.blocks.len() {
                a.lam[bi] += a.dw[bi];
            }
            self.active_point(a, q, h, be, false);
        }
    }

    /// The active set and the multipliers of the previous solution into
    /// `a`: a block is active if its multiplier exceeds its slack's distance
    /// to the cone's boundary (at a solution one of them is ~0). `false`
    /// where the step does not apply: a weakly active block, or an active
    /// cone's slack at its apex.
    fn previous_active_set(&self, a: &mut ActiveWork) -> bool {
        let zscale = inf_norm(&self.w.z);
        for (bi, b) in self.blocks.iter().enumerate() {
            let r = b.start..b.start + b.dim;
            let (s, z) = (&self.w.s[r.clone()], &self.w.z[r]);
            let active = z[0] > cone_margin(s);
            if z[0].max(cone_margin(s)) < WEAK * (1.0 + zscale) {
                // Weakly active (slack and multiplier both ~0): the
                // interior point's central solution, not a vertex, is the
                // one the SQP's iterates were measured with.
                return false;
            }
            if active && b.dim > 1 && s[0] <= cone_margin(z) {
                // The slack at the cone's apex: not covered.
                return false;
            }
            a.active[bi] = active;
            a.lam[bi] = match (active, b.dim) {
                (false, _) => 0.0,
                (true, 1) => z[0],
                (true, _) => z[0] / s[0],
            };
        }
        true
    }

    /// The starting point, with its residuals in `a`: `x = 0` (the SQP's
    /// subproblems: the step shrinks to zero) or the previous solution,
    /// whichever has the smaller residuals; the previous multipliers.
    fn active_start(&self, a: &mut ActiveWork, q: &[f64], h: &[f64], be: &[f64], nq: f64, nb: f64) {
        a.y.copy_from_slice(&self.w.y);
        let mut worst = [0.0; 2];
        for (k, w) in worst.iter_mut().enumerate() {
            if k == 0 {
                a.x.iter_mut().for_each(|v| *v = 0.0);
            } else {
                a.save();
                a.x.copy_from_slice(&self.w.x);
            }
            self.active_point(a, q, h, be, false);
            *w = (inf_norm(&a.f1) / (1.0 + nq))
                .max(inf_norm(&a.f2).max(inf_norm(&a.fc)) / (1.0 + nb));
        }
        let previous_better = worst[1] < worst[0];
        if !previous_better {
            // Back to x = 0 and its residuals.
            a.x.iter_mut().for_each(|v| *v = 0.0);
            a.restore();
        }
    }

    /// Whether the projected point in `a` passes the interior point's
    /// termination test, with the active multipliers non-negative and all
    /// of them at most [`MULTIPLIER_GROWTH`] times the previous
    /// subproblem's largest, `zprev`.
    fn passes(&self, a: &ActiveWork, tol: &Tolerances, zprev: f64) -> bool {
        let dres = inf_norm(&a.f1);
        let pres = inf_norm(&a.f2).max(a.viol);
        let gap: f64 = a.s.iter().zip(&a.z).map(|(s, z)| s * z).sum();
        let signs = (0..self.blocks.len()).all(|bi| !a.active[bi] || a.lam[bi] >= -tol.d);
        // (A jump in the multipliers means a degenerate active set, where
        // the step's are an extreme point of the multipliers' set and the
        // interior point's the central one the SQP's penalty rule expects.)
        let bounded = inf_norm(&a.z).max(inf_norm(&a.y)) <= MULTIPLIER_GROWTH * zprev.max(tol.d);
        bounded
            && dres <= tol.d
            && pres <= tol.p
            && gap.abs() <= tol.gap * (1.0 + a.pobj.abs())
            && signs
    }

    /// A primal-dual active-set update: a violated row or cone joins the
    /// set, one whose multiplier is negative leaves (once every sphere is
    /// nearly met: before, the multipliers say little). The number of
    /// changes, or `None` where the set is a different one (more than
    /// [`MAX_CHANGES`] changes, or after a Newton step more than
    /// [`EARLY_CHANGES`] pending): the interior point finds it faster.
    fn update_active_set(
        &self,
        a: &mut ActiveWork,
        tol: &Tolerances,
        newton: u32,
    ) -> Option<usize> {
        let near = self.blocks.iter().enumerate().all(|(bi, b)| {
            !a.active[bi] || b.dim == 1 || {
                let s0 = a.s_raw[b.start];
                a.fc[bi].abs() <= SPHERE_NEAR * s0 * s0
            }
        });
        // (`pending` counts the changes also before the spheres are met:
        // after a Newton step, a count far above `MAX_CHANGES` already says
        // the set is a different one.)
        let (mut changed, mut pending) = (0, 0);
        for (bi, b) in self.blocks.iter().enumerate() {
            let sv = &a.s_raw[b.start..b.start + b.dim];
            let leave = a.active[bi] && a.lam[bi] < -tol.d;
            let join = !a.active[bi] && cone_margin(sv) < -tol.p;
            pending += usize::from(leave || join);
            if !near {
                continue;
            }
            if leave {
                a.active[bi] = false;
                a.lam[bi] = 0.0;
                changed += 1;
            } else if join {
                a.active[bi] = true;
                a.lam[bi] = 0.0;
                changed += 1;
            }
        }
        if changed > MAX_CHANGES || (newton > 0 && pending > EARLY_CHANGES) {
            return None;
        }
        Some(changed)
    }

    /// The Newton matrix's cone terms into `w.omx`: `Omega = rho_i` on an
    /// active row; on an active cone `lambda D + rho_b (D s)(D s)^T` (`D =
    /// diag(-1, I)`), `rho` normalised by the row's (the sphere's
    /// gradient's) norm and the reduced matrix's diagonal `scale`; zero
    /// elsewhere.
    fn active_newton_matrix(&mut self, a: &mut ActiveWork, scale: f64) {
        for (bi, b) in self.blocks.iter().enumerate() {
            let d = b.dim;
            let om = &mut self.w.omx[self.om_ptr[bi]..self.om_ptr[bi] + d * d];
            if d == 1 {
                // (Not a `fill`: the compiler calls memset for it.)
                om[0] = 0.0;
            } else {
                om.fill(0.0);
            }
            a.rho[bi] = 0.0;
            if !a.active[bi] {
                continue;
            }
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let gb = &self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            if d == 1 {
                let g2: f64 = gb[..nc].iter().map(|v| v * v).sum();
                a.rho[bi] = PENALTY * scale / g2.max(f64::MIN_POSITIVE);
                om[0] = a.rho[bi];
                continue;
            }
            let s = &a.s_raw[b.start..b.start + d];
            let ds = |r: usize| if r == 0 { -s[0] } else { s[r] };
            // |(D s)^T G_b|^2, the squared norm of the sphere's gradient.
            let g2: f64 = (0..nc)
                .map(|c| {
                    let v: f64 = (0..d).map(|r| ds(r) * gb[r * nc + c]).sum();
                    v * v
                })
                .sum();
            let rho = PENALTY * scale / g2.max(f64::MIN_POSITIVE);
            a.rho[bi] = rho;
            let lam = a.lam[bi];
            for r in 0..d {
                for c in 0..d {
                    om[r * d + c] = rho * ds(r) * ds(c);
                }
                om[r * d + r] += if r == 0 { -lam } else { lam };
            }
        }
    }

    /// The accepted point: copied into `w` (the next warm start's) and
    /// returned with its multipliers in the subproblem's row order.
    fn active_solution(&mut self, a: &ActiveWork, qp: &ConicQp<'_>, iterations: u32) -> QpSolution {
        self.w.x.copy_from_slice(&a.x);
        self.w.y.copy_from_slice(&a.y);
        self.w.z.copy_from_slice(&a.z);
        self.w.s.copy_from_slice(&a.s);
        let mut z = vec![0.0; qp.b.len()];
        for (e, &r) in self.eq_row.iter().enumerate() {
            z[r] = a.y[e];
        }
        for (i, &r) in self.in_row.iter().enumerate() {
            z[r] = a.z[i];
        }
        QpSolution {
            x: a.x.clone(),
            z,
            status: QpStatus::Solved,
            iterations,
        }
    }

    /// The residuals at `a.x, a.y, a.lam`: `a.s_raw = h - G x`; the cone
    /// multipliers `a.z` (zero off the active set); `f1` (stationarity),
    /// `f2` (equalities), `fc` (the active rows' and spheres' values) and
    /// the objective. With `project`, the slacks are first moved into their
    /// cones (`a.s`, the distance moved in `a.viol`) and the multipliers
    /// into theirs, as a returned solution has them.
    fn active_point(&self, a: &mut ActiveWork, q: &[f64], h: &[f64], be: &[f64], project: bool) {
        let (n, ne) = (self.n, self.ne);
        self.ineq.mul(&a.x, &mut a.s_raw);
        for (s, &hi) in a.s_raw.iter_mut().zip(h) {
            *s = hi - *s;
        }
        a.s.copy_from_slice(&a.s_raw);
        a.viol = 0.0;
        for (bi, b) in self.blocks.iter().enumerate() {
            let r = b.start..b.start + b.dim;
            let lam = if project {
                a.lam[bi].max(0.0)
            } else {
                a.lam[bi]
            };
            a.fc[bi] = 0.0;
            if b.dim == 1 {
                let i = b.start;
                a.z[i] = if a.active[bi] { lam } else { 0.0 };
                if a.active[bi] {
                    a.fc[bi] = -a.s_raw[i];
                }
                if project && a.s[i] < 0.0 {
                    a.viol = a.viol.max(-a.s[i]);
                    a.s[i] = 0.0;
                }
                if project && a.active[bi] {
                    // Active: the slack is zero in a solution.
                    a.viol = a.viol.max(a.s[i].abs());
                    a.s[i] = 0.0;
                }
                continue;
            }
            let s = &mut a.s[r.clone()];
            let norm1 = s[1..].iter().map(|v| v * v).sum::<f64>().sqrt();
            if a.active[bi] {
                a.fc[bi] = 0.5 * (norm1 * norm1 - s[0] * s[0]);
                if project {
                    // On the boundary in a solution.
                    a.viol = a.viol.max((norm1 - s[0]).abs());
                    s[0] = norm1;
                }
                a.z[b.start] = lam * s[0];
                for k in 1..b.dim {
                    a.z[b.start + k] = -lam * s[k];
                }
            } else {
                a.z[r].iter_mut().for_each(|v| *v = 0.0);
                if project && norm1 > s[0] {
                    a.viol = a.viol.max(norm1 - s[0]);
                    s[0] = norm1;
                }
            }
        }
        self.p_full.mul(&a.x, &mut a.f1);
        a.pobj = (0..n).map(|i| (0.5 * a.f1[i] + q[i]) * a.x[i]).sum();
        for i in 0..n {
            a.f1[i] += q[i];
        }
        self.eq.t_mul_add(&a.y, &mut a.f1);
        self.ineq.t_mul_add(&a.z, &mut a.f1);
        self.eq.mul(&a.x, &mut a.f2);
        for e in 0..ne {
            a.f2[e] -= be[e];
        }
    }

    /// One Newton step for `(a.dx, a.dy, a.dw)` from the residuals left by
    /// [`Setup::active_point`], by the penalised factorisation, refined
    /// against the exact system. `false` if the refinement does not reach
    /// a tenth of the residuals.
    fn active_newton(&mut self, a: &mut ActiveWork) -> bool {
        let (n, ne) = (self.n, self.ne);
        let nbk = self.blocks.len();
        a.dx.iter_mut().for_each(|v| *v = 0.0);
        a.dy.iter_mut().for_each(|v| *v = 0.0);
        a.dw.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            a.r1[i] = -a.f1[i];
        }
        for e in 0..ne {
            a.r2[e] = -a.f2[e];
        }
        for bi in 0..nbk {
            a.r3[bi] = -a.fc[bi];
        }
        let size = inf_norm(&a.r1).max(inf_norm(&a.r2)).max(inf_norm(&a.r3));
        for pass in 0..=MAX_REFINE {
            self.active_correction(a);
            let res = self.active_residual(a, pass);
            if !res.is_finite() {
                return false;
            }
            if res <= 1e-3 * size || res <= 1e-15 * (1.0 + size) {
                return true;
            }
        }
        false
    }

    /// One correction of the Newton step from the residuals in `a.r1`,
    /// `a.r2`, `a.r3`, added to `a.dx`, `a.dy`, `a.dw`; leaves `G c_x` in
    /// `a.g`.
    fn active_correction(&mut self, a: &mut ActiveWork) {
        let (n, ne) = (self.n, self.ne);
        // Correction: (H + rho C^T C) c_x + A_e^T c_y = r1 + rho C^T r3,
        // A_e c_x - reg c_y = r2, c_w = rho (C c_x - r3).
        for (bi, b) in self.blocks.iter().enumerate() {
            let r = b.start..b.start + b.dim;
            if !a.active[bi] {
                a.u[r].iter_mut().for_each(|v| *v = 0.0);
                continue;
            }
            let t = a.rho[bi] * a.r3[bi];
            if b.dim == 1 {
                a.u[b.start] = t;
            } else {
                // C_b = -(D s)^T G_b: C_b^T t = G_b^T (-(D s) t).
                let s = &a.s_raw[r.clone()];
                a.u[b.start] = s[0] * t;
                for k in 1..b.dim {
                    a.u[b.start + k] = -s[k] * t;
                }
            }
        }
        let mut rhs = std::mem::take(&mut self.w.rhs);
        rhs[..n].copy_from_slice(&a.r1);
        self.ineq.t_mul_add(&a.u, &mut rhs[..n]);
        rhs[n..].copy_from_slice(&a.r2);
        self.w.rhs = rhs;
        self.reduced_solve();
        for i in 0..n {
            a.dx[i] += self.w.sol[i];
        }
        for e in 0..ne {
            a.dy[e] += self.w.sol[n + e];
        }
        self.ineq.mul(&self.w.sol[..n], &mut a.g);
        for (bi, b) in self.blocks.iter().enumerate() {
            if a.active[bi] {
                let cx = self.c_dot(a, b.start, b.dim);
                a.dw[bi] += a.rho[bi] * (cx - a.r3[bi]);
            }
        }
    }

    /// The exact system's residual at the step `(a.dx, a.dy, a.dw)` into
    /// `a.r1`, `a.r2`, `a.r3`, and its largest magnitude (on `pass` 0, `a.g`
    /// already holds `G dx`).
    fn active_residual(&mut self, a: &mut ActiveWork, pass: usize) -> f64 {
        let (n, ne) = (self.n, self.ne);
        // The exact system's residual at (dx, dy, dw). (On the first
        // pass `dx` is this correction, whose `G dx` is in `a.g`.)
        if pass > 0 {
            self.ineq.mul(&a.dx, &mut a.g);
        }
        for (bi, b) in self.blocks.iter().enumerate() {
            let r = b.start..b.start + b.dim;
            if !a.active[bi] {
                a.u[r].iter_mut().for_each(|v| *v = 0.0);
                a.r3[bi] = 0.0;
                continue;
            }
            let cx = self.c_dot(a, b.start, b.dim);
            a.r3[bi] = -a.fc[bi] - cx;
            if b.dim == 1 {
                a.u[b.start] = a.dw[bi];
            } else {
                // lambda D G_b dx + C_b^T dw.
                let (lam, dw) = (a.lam[bi], a.dw[bi]);
                let s = &a.s_raw[r.clone()];
                a.u[b.start] = -lam * a.g[b.start] + s[0] * dw;
                for k in 1..b.dim {
                    a.u[b.start + k] = lam * a.g[b.start + k] - s[k] * dw;
                }
            }
        }
        self.p_full.mul(&a.dx, &mut a.r1);
        self.eq.t_mul_add(&a.dy, &mut a.r1);
        self.ineq.t_mul_add(&a.u, &mut a.r1);
        for i in 0..n {
            a.r1[i] = -a.f1[i] - a.r1[i];
        }
        self.eq.mul(&a.dx, &mut a.r2);
        for e in 0..ne {
            a.r2[e] = -a.f2[e] - a.r2[e];
        }
        inf_norm(&a.r1).max(inf_norm(&a.r2)).max(inf_norm(&a.r3))
    }

    /// `C_b v` for the block of rows `start..start + dim` from `a.g = G v`: the row itself for a
    /// non-negative row, `-(D s)^T (G_b v)` for a cone.
    fn c_dot(&self, a: &ActiveWork, start: usize, dim: usize) -> f64 {
        if dim == 1 {
            return a.g[start];
        }
        let s = &a.s_raw[start..start + dim];
        s[0] * a.g[start] - (1..dim).map(|k| s[k] * a.g[start + k]).sum::<f64>()
    }
}

/// The active-set step's vectors, allocated once per pattern.
#[derive(Default)]
pub(super) struct ActiveWork {
    /// Per block: active or not, its multiplier (`z_i`, or the cone's
    /// `lambda`), its penalty, and the Newton step's part.
    active: Vec<bool>,
    lam: Vec<f64>,
    rho: Vec<f64>,
    dw: Vec<f64>,
    fc: Vec<f64>,
    r3: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    s: Vec<f64>,
    s_raw: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    r1: Vec<f64>,
    r2: Vec<f64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    g: Vec<f64>,
    u: Vec<f64>,
    viol: f64,
    pobj: f64,
    /// A copy of what [`Setup::active_point`] writes (see [`ActiveWork::save`]).
    saved: Saved,
}

/// What [`Setup::active_point`] writes, as [`ActiveWork::save`] keeps it.
#[derive(Default)]
struct Saved {
    s_raw: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    fc: Vec<f64>,
    viol: f64,
    pobj: f64,
}

impl ActiveWork {
    /// Saves the residuals and slacks [`Setup::active_point`] computed, so
    /// that [`ActiveWork::restore`] brings them back without recomputing.
    fn save(&mut self) {
        self.transfer(true);
    }

    /// Restores what [`ActiveWork::save`] saved.
    fn restore(&mut self) {
        self.transfer(false);
    }

    /// Copies [`Setup::active_point`]'s outputs into `saved` (`to_saved`)
    /// or back.
    fn transfer(&mut self, to_saved: bool) {
        let k = &mut self.saved;
        debug_assert!(
            to_saved || k.f1.len() == self.f1.len(),
            "restore without save"
        );
        for (live, kept) in [
            (&mut self.s_raw, &mut k.s_raw),
            (&mut self.s, &mut k.s),
            (&mut self.z, &mut k.z),
            (&mut self.f1, &mut k.f1),
            (&mut self.f2, &mut k.f2),
            (&mut self.fc, &mut k.fc),
        ] {
            if to_saved {
                kept.clone_from(live);
            } else {
                live.clone_from(kept);
            }
        }
        for (live, kept) in [(&mut self.viol, &mut k.viol), (&mut self.pobj, &mut k.pobj)] {
            if to_saved {
                *kept = *live;
            } else {
                *live = *kept;
            }
        }
    }

    pub(super) fn new(n: usize, ne: usize, ni: usize, blocks: usize) -> Self {
        Self {
            active: vec![false; blocks],
            lam: vec![0.0; blocks],
            rho: vec![0.0; blocks],
            dw: vec![0.0; blocks],
            fc: vec![0.0; blocks],
            r3: vec![0.0; blocks],
            x: vec![0.0; n],
            y: vec![0.0; ne],
            z: vec![0.0; ni],
            s: vec![0.0; ni],
            s_raw: vec![0.0; ni],
            f1: vec![0.0; n],
            f2: vec![0.0; ne],
            r1: vec![0.0; n],
            r2: vec![0.0; ne],
            dx: vec![0.0; n],
            dy: vec![0.0; ne],
            g: vec![0.0; ni],
            u: vec![0.0; ni],
            viol: 0.0,
            pobj: 0.0,
            saved: Saved::default(),
        }
    }
}
