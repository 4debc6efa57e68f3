//! The structure-preserving convexification: a backward Riccati sweep in
//! the augmented state `(x, P)` that turns the stage windows of the exact
//! Lagrangian Hessian into positive semidefinite blocks (with the shift
//! `mu` on the controls where needed) and feedback gains.

use super::augment::Aug;
use super::state::Sqp;
use crate::problem::StageConstraints;
use nalgebra::{Cholesky, Const, DMatrix, SMatrix, SVector};
use tlqg_model::sym::sym_len;
use tlqg_model::{Cost, Dynamics, Observation};

/// The convexification sweep's result and buffers (see [`Sqp::convexify`]),
/// kept across sweeps so that a sweep allocates nothing.
#[derive(Default)]
pub(crate) struct Sweep {
    /// Per stage, the positive semidefinite block over
    /// `(x_{t-1}, P_{t-1}, u_{t-1})` of the last sweep (all of them only
    /// when it succeeded; a failed sweep leaves the stages it did not
    /// reach as they were).
    pub(crate) blocks: Vec<DMatrix<f64>>,
    /// The cost-to-go Hessian `V` (`ns x ns`, column-major).
    pub(super) v: Vec<f64>,
    /// What [`Sqp::prepare_sweep`] computes per stage.
    pub(super) prep: SweepStages,
    /// The per-stage work buffers.
    pub(super) work: SweepWork,
    /// Per stage (`NU` entries each), the unit outward normal of its
    /// control ball where the ball is active (see
    /// [`Sqp::set_ball_normals`]), zero elsewhere; empty: none.
    pub(crate) normals: Vec<f64>,
    /// Whether [`Sqp::convexify`] uses `normals` (the subproblem first
    /// sweeps without them, see `Sqp::subproblem`).
    pub(crate) use_normals: bool,
    /// Per stage, the shift `sigma` the last sweep added along that
    /// normal (zero without one).
    pub(crate) normal_shifts: Vec<f64>,
}

/// The stages' `mu`-independent parts of the sweep, stage after stage,
/// each matrix column-major.
#[derive(Default)]
pub(super) struct SweepStages {
    /// The linearised augmented dynamics `F` (`ns x nz` per stage; the
    /// first `NX` rows of its `P` columns are zero) and offsets `cbar`.
    pub(super) f: Vec<f64>,
    pub(super) cbar: Vec<f64>,
    /// The window's `s` block `W22`, symmetrised (`ns x ns`).
    pub(super) w22: Vec<f64>,
    /// `Q0 = W11 + W12 F + F^T W21` (`nz x nz`) and `lin0 = W12 cbar`.
    pub(super) q0: Vec<f64>,
    pub(super) lin0: Vec<f64>,
}

/// [`Sweep`]'s per-stage work buffers (column-major).
#[derive(Default)]
pub(super) struct SweepWork {
    /// `W12`, symmetrised (`nz x ns`), and `W12 F` (`nz x nz`), for
    /// [`Sqp::prepare_sweep`].
    pub(super) w12: Vec<f64>,
    pub(super) s: Vec<f64>,
    /// `M = W22 + V` (`ns x ns`).
    pub(super) m: Vec<f64>,
    /// `M F` (`ns x nz`).
    pub(super) mf: Vec<f64>,
    /// `M cbar`.
    pub(super) mc: Vec<f64>,
    /// The stage's `Q` (`nz x nz`).
    pub(super) q: Vec<f64>,
    /// The stage's linear term.
    pub(super) lin: Vec<f64>,
}

impl Sweep {
    /// Sizes the buffers for `k` stages, `ns` augmented states and `nz =
    /// ns + NU` stage variables (a no-op when they already are).
    pub(super) fn fit(&mut self, k: usize, ns: usize, nz: usize) {
        if self.blocks.len() == k && self.v.len() == ns * ns && self.prep.lin0.len() == k * nz {
            return;
        }
        *self = Self {
            normals: Vec::new(),
            use_normals: true,
            normal_shifts: vec![0.0; k],
            blocks: vec![DMatrix::zeros(nz, nz); k],
            v: vec![0.0; ns * ns],
            prep: SweepStages {
                f: vec![0.0; k * ns * nz],
                cbar: vec![0.0; k * ns],
                w22: vec![0.0; k * ns * ns],
                q0: vec![0.0; k * nz * nz],
                lin0: vec![0.0; k * nz],
            },
            work: SweepWork {
                w12: vec![0.0; nz * ns],
                s: vec![0.0; nz * nz],
                m: vec![0.0; ns * ns],
                mf: vec![0.0; ns * nz],
                mc: vec![0.0; ns],
                q: vec![0.0; nz * nz],
                lin: vec![0.0; nz],
            },
        };
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// The part of the convexification sweep (see [`Sqp::convexify`]) that
    /// does not depend on the shift `mu`, once per subproblem: per stage
    /// the linearised augmented dynamics `s_t = F z + cbar` (`z =
    /// (x_{t-1}, P_{t-1}, u_{t-1})`), the window's blocks symmetrised, `Q0
    /// = W11 + W12 F + F^T W21` and `lin0 = W12 cbar`.
    pub(crate) fn prepare_sweep(&self, windows: &[DMatrix<f64>], sweep: &mut Sweep) {
        let l = &self.lay;
        // (A constant once monomorphised, so the small loops below are
        // unrolled and vectorised for their fixed lengths.)
        let ns = NX + sym_len(NX);
        debug_assert_eq!(ns, NX + l.m);
        let nz = ns + NU;
        sweep.fit(l.k, ns, nz);
        let Sweep { prep, work: ws, .. } = sweep;
        for t in 1..=l.k {
            let f = &mut prep.f[(t - 1) * ns * nz..t * ns * nz];
            let cbar = &mut prep.cbar[(t - 1) * ns..t * ns];
            let b_dyn = &self.b[l.dyn_row(t)..l.dyn_row(t) + NX];
            let b_cov = &self.b[l.cov_row(t)..l.cov_row(t) + l.m];
            augmented_dynamics::<NX, NU>(&self.stages[t - 1].sjac, b_dyn, b_cov, f, cbar);
            let w = &windows[t - 1];
            let w22 = &mut prep.w22[(t - 1) * ns * ns..t * ns * ns];
            let q0 = &mut prep.q0[(t - 1) * nz * nz..t * nz * nz];
            let lin0 = &mut prep.lin0[(t - 1) * nz..t * nz];
            window_terms::<NX, NU>(w, f, cbar, w22, q0, lin0, ws, blocked(ns));
        }
    }

    /// The unit normals `u_{t-1} / |u_{t-1}|` of the active control balls
    /// among `augs` into `sweep` (see [`Sweep::normals`]): along them the
    /// subproblem's cone, not curvature, bounds the step, and the sweep
    /// stiffens the reduced control Hessian there alone (see
    /// [`Sqp::convexify`]). Returns whether there is any.
    pub(crate) fn set_ball_normals(&self, augs: &[Aug], sweep: &mut Sweep) -> bool {
        let l = &self.lay;
        sweep.normals.clear();
        sweep.normals.resize(l.k * NU, 0.0);
        let mut any = false;
        for aug in augs {
            if let Aug::Ball { row, t, v, .. } = aug
                && l.has_ctrl
                && *row == l.ctrl_row(*t)
            {
                let norm = v.iter().map(|e| e.2 * e.2).sum::<f64>().sqrt();
                if norm > 0.0 {
                    any = true;
                    for (i, e) in v.iter().enumerate() {
                        sweep.normals[(t - 1) * NU + i] = e.2 / norm;
                    }
                }
            }
        }
        any
    }

    /// Structure-preserving convexification (a backward Riccati sweep in the
    /// augmented state `s = (x, P)`), on the stages [`Sqp::prepare_sweep`]
    /// left in `sweep`: returns, per stage, a positive semidefinite
    /// Hessian block over `(x_{t-1}, P_{t-1}, u_{t-1})` and a linear
    /// correction, such that on the linearised dynamics the QP objective
    /// equals the exact one plus `mu/2 sum_i sw_i du_i^2` (`sw`:
    /// `Sqp::shift_weight`, one for equal control scales). Fails when, with this
    /// `mu`, a stage's reduced Hessian in the controls is not safely
    /// positive definite (the caller raises `mu`).
    pub(crate) fn convexify(
        &self,
        mu: f64,
        qcorr: &mut [f64],
        gains: &mut [DMatrix<f64>],
        sweep_out: &mut Sweep,
    ) -> bool {
        let l = &self.lay;
        // (A constant once monomorphised, as in `prepare_sweep`.)
        let ns = NX + sym_len(NX);
        debug_assert_eq!(ns, NX + l.m);
        debug_assert_eq!(sweep_out.prep.cbar.len(), l.k * ns, "prepare_sweep first");
        // The buffers as locals for the sweep (as owned values the
        // compiler keeps their shapes in registers), put back after it.
        let Sweep {
            mut blocks,
            mut v,
            prep,
            work: mut ws,
            normals,
            use_normals,
            mut normal_shifts,
        } = std::mem::take(sweep_out);
        normal_shifts.resize(l.k, 0.0);
        v.fill(0.0);
        qcorr.fill(0.0);
        let mut ok = true;
        for t in (1..=l.k).rev() {
            stage_quadratic::<NX, NU>(&prep, t, &v, &mut ws, blocked(ns));
            let normal = normals
                .get((t - 1) * NU..t * NU)
                .filter(|_| use_normals)
                .map(SVector::<f64, NU>::from_column_slice)
                .filter(|n| n.norm_squared() > 0.0);
            let Some((quu, chol, sigma)) =
                reduced_control_hessian::<NU>(&ws.q, ns, mu, &self.shift_weight, normal)
            else {
                ok = false;
                break;
            };
            normal_shifts[t - 1] = sigma;
            stage_gains_and_block::<NX, NU>(
                &ws.q,
                &quu,
                &chol,
                &mut gains[t - 1],
                &mut blocks[t - 1],
                &mut v,
            );
            // Linear correction on this stage's variables.
            if t == 1 {
                for i in 0..NU {
                    qcorr[l.col_u(1) + i] += ws.lin[ns + i];
                }
            } else {
                for (a, lin) in ws.lin.iter().enumerate() {
                    qcorr[l.col_x(t - 1) + a] += lin;
                }
            }
            if !v.iter().all(|x| x.is_finite()) {
                ok = false;
                break;
            }
        }
        *sweep_out = Sweep {
            blocks,
            v,
            prep,
            work: ws,
            normals,
            use_normals,
            normal_shifts,
        };
        ok
    }
}

/// The linearised augmented dynamics `s_t = F z + cbar` of one stage (`z =
/// (x_{t-1}, P_{t-1}, u_{t-1})`, `s = (x, P)`) from the stage Jacobian `sj`
/// of the dynamics and the covariance step (whose `P_t` also depends on
/// `x_t`, substituted) and the rows' right-hand sides `b_dyn`, `b_cov`:
/// `F` column-major, `ns x nz` (its zero block, the first `NX` rows of the
/// `P` columns, never written).
#[inline(always)]
fn augmented_dynamics<const NX: usize, const NU: usize>(
    sj: &DMatrix<f64>,
    b_dyn: &[f64],
    b_cov: &[f64],
    f: &mut [f64],
    cbar: &mut [f64],
) {
    let m = sym_len(NX);
    let ns = NX + m;
    for i in 0..NX {
        for j in 0..NX {
            f[i + j * ns] = sj[(i, j)];
        }
        for j in 0..NU {
            f[i + (ns + j) * ns] = sj[(i, NX + j)];
        }
    }
    cbar[..NX].copy_from_slice(b_dyn);
    for r in 0..m {
        let row = NX + r;
        let jxn = |i: usize| sj[(row, NX + NU + m + i)];
        for j in 0..NX {
            let mut acc = sj[(row, j)];
            for i in 0..NX {
                acc += jxn(i) * sj[(i, j)];
            }
            f[row + j * ns] = acc;
        }
        for j in 0..m {
            f[row + (NX + j) * ns] = sj[(row, NX + NU + j)];
        }
        for j in 0..NU {
            let mut acc = sj[(row, NX + j)];
            for i in 0..NX {
                acc += jxn(i) * sj[(i, NX + j)];
            }
            f[row + (ns + j) * ns] = acc;
        }
        let mut acc = b_cov[r];
        for i in 0..NX {
            acc += jxn(i) * cbar[i];
        }
        cbar[row] = acc;
    }
}

/// The stage window `w`'s blocks over `z` (`W11`), `z` and `s` (`W12`) and
/// `s` (`W22`), symmetrised, and the `mu`-independent part of the stage's
/// quadratic: `w22`, `Q0 = W11 + W12 F + F^T W21` and `lin0 = W12 cbar`
/// (`dense`: the product by [`gemm`], see [`blocked`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn window_terms<const NX: usize, const NU: usize>(
    w: &DMatrix<f64>,
    f: &[f64],
    cbar: &[f64],
    w22: &mut [f64],
    q0: &mut [f64],
    lin0: &mut [f64],
    ws: &mut SweepWork,
    dense: bool,
) {
    let ns = NX + sym_len(NX);
    let nz = ns + NU;
    for j in 0..ns {
        for i in 0..ns {
            w22[i + j * ns] = 0.5 * (w[(nz + i, nz + j)] + w[(nz + j, nz + i)]);
        }
    }
    let w12 = &mut ws.w12;
    for k in 0..ns {
        for i in 0..nz {
            w12[i + k * nz] = 0.5 * (w[(i, nz + k)] + w[(nz + k, i)]);
        }
    }
    // S = W12 F (`nz x nz`), then Q0 = W11 + S + S^T.
    let s = &mut ws.s;
    if dense {
        gemm(s, nz, nz, w12, false, f, ns, 0.0);
    } else {
        times_f(w12, nz, f, NX, ns, s);
    }
    for j in 0..nz {
        for i in 0..=j {
            let v = 0.5 * (w[(i, j)] + w[(j, i)]) + s[i + j * nz] + s[j + i * nz];
            q0[i + j * nz] = v;
            q0[j + i * nz] = v;
        }
    }
    cols_times(w12, nz, cbar, 0..ns, lin0);
}

/// Stage `t`'s quadratic model over `z = (x_{t-1}, P_{t-1}, u_{t-1})` with
/// the cost-to-go Hessian `v` of the stages after it: `Q = Q0 + F^T M F`
/// and `lin = lin0 + F^T M cbar` with `M = W22 + V`, into `ws.q` (`nz x nz`,
/// column-major) and `ws.lin` (`dense`: the products by [`gemm`], see
/// [`blocked`]).
#[inline(always)]
fn stage_quadratic<const NX: usize, const NU: usize>(
    prep: &SweepStages,
    t: usize,
    v: &[f64],
    ws: &mut SweepWork,
    dense: bool,
) {
    let ns = NX + sym_len(NX);
    let nz = ns + NU;
    let f = &prep.f[(t - 1) * ns * nz..t * ns * nz];
    let cbar = &prep.cbar[(t - 1) * ns..t * ns];
    let w22 = &prep.w22[(t - 1) * ns * ns..t * ns * ns];
    let (mm, mf, mc, q, lin) = (
        &mut ws.m[..],
        &mut ws.mf[..],
        &mut ws.mc[..],
        &mut ws.q[..],
        &mut ws.lin[..],
    );
    for ((o, &a), &b) in mm.iter_mut().zip(w22).zip(v) {
        *o = a + b;
    }
    cols_times(mm, ns, cbar, 0..ns, mc);
    let q0 = &prep.q0[(t - 1) * nz * nz..t * nz * nz];
    if dense {
        // MF = M F, Q = Q0 + F^T MF by blocked products, the upper
        // triangle mirrored.
        gemm(mf, ns, nz, mm, false, f, ns, 0.0);
        q.copy_from_slice(q0);
        gemm(q, nz, nz, f, true, mf, ns, 1.0);
        for j in 0..nz {
            for i in 0..j {
                q[j + i * nz] = q[i + j * nz];
            }
        }
    } else {
        times_f(mm, ns, f, NX, ns, mf);
        // Q's upper triangle (dot products of F's and MF's columns), mirrored.
        for j in 0..nz {
            let mfj = &mf[j * ns..(j + 1) * ns];
            for i in 0..=j {
                let qv = q0[i + j * nz] + f_col_dot(f, i, NX, ns, mfj);
                q[i + j * nz] = qv;
                q[j + i * nz] = qv;
            }
        }
    }
    let lin0 = &prep.lin0[(t - 1) * nz..t * nz];
    for (i, (o, &a)) in lin.iter_mut().zip(lin0).enumerate() {
        *o = a + f_col_dot(f, i, NX, ns, mc);
    }
}

/// The reduced Hessian in the controls, `Q_uu + mu diag(sw)` of the stage's `q`
/// (`ns` augmented states, then the controls), plus `sigma n n^T` where the
/// stage's control ball is active with unit normal `n`, and its Cholesky
/// factor, if it is safely positive definite: finite, and its smallest
/// eigenvalue above a margin (`Q_uu - margin I` has a Cholesky factor too).
/// Returns `sigma` too (zero without a normal).
///
/// `sigma` is the block's own scale, `1 + max |Q_uu + mu diag(sw)|`, or
/// more where the tangent block is positive definite but the whole is not
/// (then twice the least that makes it so). The term `sigma/2 (n^T du)^2`
/// it adds to the subproblem's objective is of fourth order in the step
/// while the ball stays active (on the sphere `n^T du = -|du|^2 / (2 r)`
/// to leading order), so it does not slow the local convergence the way
/// `mu` does; without it, the negative curvature the ball blocks travels
/// back through the cost-to-go to stages without an active constraint and
/// holds `mu` away from zero (corpus case g101, a bicycle with its control
/// ball active at eleven consecutive stages: the iteration limit without
/// it, converged in 152 iterations with it).
#[inline(always)]
fn reduced_control_hessian<const NU: usize>(
    q: &[f64],
    ns: usize,
    mu: f64,
    sw: &[f64; NU],
    normal: Option<SVector<f64, NU>>,
) -> Option<(SMatrix<f64, NU, NU>, Cholesky<f64, Const<NU>>, f64)> {
    let nz = ns + NU;
    let mut quu = SMatrix::<f64, NU, NU>::from_fn(|i, j| {
        q[ns + i + (ns + j) * nz] + if i == j { mu * sw[i] } else { 0.0 }
    });
    if !quu.iter().all(|v| v.is_finite()) {
        return None;
    }
    let margin = 1e-8 * quu.amax().max(1e-8);
    let safe = |m: &SMatrix<f64, NU, NU>| {
        (m - SMatrix::<f64, NU, NU>::identity() * margin)
            .cholesky()
            .is_some()
    };
    let mut sigma = 0.0;
    if let Some(n) = normal {
        let nn = n * n.transpose();
        let base = quu;
        sigma = 1.0 + base.amax();
        quu = base + nn * sigma;
        if !safe(&quu) {
            sigma = sigma.max(normal_shift(&base, &n, margin)?);
            quu = base + nn * sigma;
            if !safe(&quu) {
                return None;
            }
        }
    } else if !safe(&quu) {
        return None;
    }
    let chol = quu.cholesky()?;
    Some((quu, chol, sigma))
}

/// The shift `sigma` along the unit vector `n` that makes `q + sigma n n^T`
/// safely positive definite, if `q` is so on the hyperplane `n^T du = 0`:
/// twice the least (the Schur complement of that tangent block, from a
/// Householder basis whose first vector is `n`), plus twice the margin.
fn normal_shift<const NU: usize>(
    q: &SMatrix<f64, NU, NU>,
    n: &SVector<f64, NU>,
    margin: f64,
) -> Option<f64> {
    // H = I - 2 w w^T / |w|^2 with w = n - e_0 (H = I where n = e_0):
    // H n = e_0, and H's other columns span the tangent space.
    let mut w = *n;
    w[0] -= 1.0;
    let w2 = w.norm_squared();
    let h = if w2 > 1e-30 {
        SMatrix::<f64, NU, NU>::identity() - w * w.transpose() * (2.0 / w2)
    } else {
        SMatrix::<f64, NU, NU>::identity()
    };
    let b = h * q * h;
    // The tangent block b[1.., 1..] less the margin, bordered by a unit
    // first row and column, so that one Cholesky factor tests and solves it.
    let mut a = b - SMatrix::<f64, NU, NU>::identity() * margin;
    for k in 0..NU {
        a[(0, k)] = 0.0;
        a[(k, 0)] = 0.0;
    }
    a[(0, 0)] = 1.0;
    let tangent = a.cholesky()?;
    let mut coupling = b.column(0).into_owned();
    coupling[0] = 0.0;
    let least = coupling.dot(&tangent.solve(&coupling)) - b[(0, 0)];
    let sigma = 2.0 * least.max(0.0) + 2.0 * margin;
    sigma.is_finite().then_some(sigma)
}

/// The stage's feedback gains `K = Quu^-1 Qus` into `kg`, its positive
/// semidefinite block over `z` into `blk`, and the cost-to-go Hessian
/// `V = Qss - Qus^T K` (symmetrised) for the stage before into `v`.
#[inline(always)]
fn stage_gains_and_block<const NX: usize, const NU: usize>(
    q: &[f64],
    quu: &SMatrix<f64, NU, NU>,
    chol: &Cholesky<f64, Const<NU>>,
    kg: &mut DMatrix<f64>,
    blk: &mut DMatrix<f64>,
    v: &mut [f64],
) {
    let ns = NX + sym_len(NX);
    let nz = ns + NU;
    let qa = |i: usize, j: usize| q[i + j * nz];
    // K = Quu^-1 Qus, column by column.
    for j in 0..ns {
        let col = chol.solve(&SVector::<f64, NU>::from_fn(|i, _| qa(ns + i, j)));
        for i in 0..NU {
            kg[(i, j)] = col[i];
        }
    }
    // V_{t-1} = Qss - Qus^T K (symmetrised) and the stage's block.
    for j in 0..ns {
        for i in 0..=j {
            let mut top = 0.0;
            let mut top_t = 0.0;
            for r in 0..NU {
                top += qa(ns + r, i) * kg[(r, j)];
                top_t += qa(ns + r, j) * kg[(r, i)];
            }
            let tsym = 0.5 * (top + top_t);
            let vs = qa(i, j) - tsym;
            v[i + j * ns] = vs;
            v[j + i * ns] = vs;
            blk[(i, j)] = tsym;
            blk[(j, i)] = tsym;
        }
        for r in 0..NU {
            blk[(j, ns + r)] = qa(ns + r, j);
            blk[(ns + r, j)] = qa(ns + r, j);
        }
    }
    for j in 0..NU {
        for i in 0..NU {
            blk[(ns + i, ns + j)] = quu[(i, j)];
        }
    }
}

/// Augmented states from which the sweep's dense products go to faer's
/// blocked kernels: below (paper-car's 9), fixed-size loops that skip
/// `F`'s zero block are faster; from 4 states (14) on the kernels are
/// (evaluation time 10% less at nx = 4, 20% at nx = 8).
const BLOCKED_FROM: usize = 12;

/// Whether the sweep with `ns` augmented states uses [`gemm`].
#[inline(always)]
fn blocked(ns: usize) -> bool {
    ns >= BLOCKED_FROM
}

/// `out = beta out + op(X) Y` for column-major `X` (`k x rows` when
/// `x_t`, else `rows x k`), `Y` (`k x cols`) and `out` (`rows x cols`), by
/// faer's blocked kernels on one thread (`beta` is 0 or 1).
#[allow(clippy::too_many_arguments)]
fn gemm(
    out: &mut [f64],
    rows: usize,
    cols: usize,
    x: &[f64],
    x_t: bool,
    y: &[f64],
    k: usize,
    beta: f64,
) {
    use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
    let dst = MatMut::from_column_major_slice_mut(out, rows, cols);
    let lhs = if x_t {
        MatRef::from_column_major_slice(x, k, rows).transpose()
    } else {
        MatRef::from_column_major_slice(x, rows, k)
    };
    let rhs = MatRef::from_column_major_slice(y, k, cols);
    let acc = if beta == 0.0 {
        Accum::Replace
    } else {
        Accum::Add
    };
    matmul(dst, acc, lhs, rhs, 1.0, Par::Seq);
}

/// The rows of column `j` of the sweep's `F` that can be nonzero: all but
/// the first `nx` for a `P` column (the dynamics do not depend on `P`).
pub(super) fn f_rows(j: usize, nx: usize, ns: usize) -> std::ops::Range<usize> {
    if (nx..ns).contains(&j) { nx..ns } else { 0..ns }
}

/// Column `i` of the sweep's `F` (`ns` rows, its zero block skipped; see
/// [`f_rows`]) dotted with `v`, summed in ascending rows.
#[inline(always)]
pub(super) fn f_col_dot(f: &[f64], i: usize, nx: usize, ns: usize, v: &[f64]) -> f64 {
    let r = f_rows(i, nx, ns);
    f[r.start + i * ns..(i + 1) * ns]
        .iter()
        .zip(&v[r])
        .map(|(a, b)| a * b)
        .sum()
}

/// `out = X F` for the sweep's `F` (`ns x nz`, `nz = out.len() / rows`,
/// its zero block skipped; see [`f_rows`]) and `X` (`rows x ns`), all
/// column-major: column by column, each a sum over `X`'s columns in
/// ascending order. (Inlined, so that constant dimensions stay constant.)
#[inline(always)]
pub(super) fn times_f(x: &[f64], rows: usize, f: &[f64], nx: usize, ns: usize, out: &mut [f64]) {
    let nz = out.len() / rows;
    for j in 0..nz {
        cols_times(
            x,
            rows,
            &f[j * ns..(j + 1) * ns],
            f_rows(j, nx, ns),
            &mut out[j * rows..(j + 1) * rows],
        );
    }
}

/// `out = sum_{k in ks} X[:, k] c[k]` for a column-major `X` of `rows`
/// rows, summed in ascending `k` (the columns of `X` outside `ks` are
/// skipped, as `c` is zero there).
#[inline(always)]
pub(super) fn cols_times(
    x: &[f64],
    rows: usize,
    c: &[f64],
    ks: std::ops::Range<usize>,
    out: &mut [f64],
) {
    out.fill(0.0);
    for k in ks {
        let ck = c[k];
        for (o, &xik) in out.iter_mut().zip(&x[k * rows..(k + 1) * rows]) {
            *o += xik * ck;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocked products and the fixed-size loops give the same stage
    /// quadratic (to rounding) on a 12-state window.
    #[test]
    fn blocked_and_looped_stage_quadratics_agree() {
        const NX: usize = 12;
        const NU: usize = 6;
        let ns = NX + sym_len(NX);
        let nz = ns + NU;
        let mut out = Vec::new();
        for dense in [false, true] {
            let mut sw = Sweep::default();
            sw.fit(1, ns, nz);
            // (The same pseudo-random data for both.)
            let mut seed = 11u64;
            let mut rr = move || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            };
            // F with its structural zero block, as `augmented_dynamics`
            // leaves it.
            for j in 0..nz {
                for i in f_rows(j, NX, ns) {
                    sw.prep.f[i + j * ns] = rr();
                }
            }
            sw.prep.cbar.iter_mut().for_each(|v| *v = rr());
            let w = DMatrix::from_fn(nz + ns, nz + ns, |_, _| rr());
            let v: Vec<f64> = (0..ns * ns).map(|_| rr()).collect();
            let Sweep { prep, work, .. } = &mut sw;
            let (w22, q0, lin0) = (&mut prep.w22, &mut prep.q0, &mut prep.lin0);
            window_terms::<NX, NU>(&w, &prep.f, &prep.cbar, w22, q0, lin0, work, dense);
            stage_quadratic::<NX, NU>(prep, 1, &v, work, dense);
            out.push((work.q.clone(), work.lin.clone()));
        }
        let scale = out[0].0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (a, b) in out[0].0.iter().zip(&out[1].0) {
            assert!((a - b).abs() <= 1e-12 * scale, "Q: {a} vs {b}");
        }
        for (a, b) in out[0].1.iter().zip(&out[1].1) {
            assert!((a - b).abs() <= 1e-12 * scale, "lin: {a} vs {b}");
        }
        // Q is symmetric either way.
        let q = &out[1].0;
        for j in 0..nz {
            for i in 0..j {
                assert_eq!(q[i + j * nz], q[j + i * nz]);
            }
        }
    }
}
