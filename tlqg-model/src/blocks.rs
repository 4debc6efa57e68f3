//! The covariance step's derivatives with respect to the previous
//! posterior, in closed form.
//!
//! The step is `P+_t = U(M)` with the prior `M = A P A^T + Q`, linear in
//! `P = P+_{t-1}`, and the measurement updates `U` one component at a time.
//! Each scalar update `P' = P - P h h^T P / s` has the exact first
//! derivative `dP' = L_i dP L_i^T` (`L_i = I - k_i h_i^T`, the optimal gain
//! makes the gain's own variation vanish) and the second derivative
//! `-L_i (E W_i F + F W_i E) L_i^T` with `W_i = h_i h_i^T / s_i`. Composed
//! over the updates, with `C_i = L_i ... L_1` (`C_0 = I`) and `L = C_nz`:
//!
//! ```text
//! dP+ = (L A) dP (L A)^T,
//! d^2 <Lambda, P+> [E, F] = -2 tr(G^ E W^ F),   G^ = (L A)^T Lambda (L A),
//!                                               W^ = A^T (sum_i C_{i-1}^T W_i C_{i-1}) A,
//! ```
//!
//! so the `P`-`P` blocks of the step's Jacobian and of its Lagrangian
//! Hessian cost `O(sym_len(nx)^2)` once `L A` and `W^` are known
//! (`O(nz nx^2 + nx^3)`), instead of one dual direction per entry of `P`
//! through the whole recursion. [`BeliefModel::covariance_step_jacobian_structured`]
//! and [`BeliefModel::covariance_step_hessian_structured`] use them; the
//! tests hold them to the dual-number passes over every input.

use crate::belief::{BeliefModel, LiftedGradient, StageLayout, StageTaylor};
use crate::sym::sym_len;
use crate::{Dynamics, Observation, small};
use nalgebra::{DMatrix, SMatrix};
use tlqg_ad::{JacobianWorkspace, VectorFunction, jacobian_seeded};

/// The closed-form blocks of one covariance step at a stage point (see the
/// module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct PriorBlocks<const NX: usize> {
    /// `L A`: `dP+ = (L A) dP (L A)^T`.
    pub gain: SMatrix<f64, NX, NX>,
    /// `W^ = A^T (sum_i C_{i-1}^T h_i h_i^T C_{i-1} / s_i) A`.
    pub curvature: SMatrix<f64, NX, NX>,
}

/// The `(row, column)` pairs a packed symmetric entry `k = (i, j)` stands
/// for: one on the diagonal, both orders off it.
fn pairs(i: usize, j: usize) -> ([(usize, usize); 2], usize) {
    ([(i, j), (j, i)], if i == j { 1 } else { 2 })
}

/// The packed entries `(i, j)`, `i >= j`, in [`crate::sym::pack`]'s order.
fn packed<const NX: usize>() -> impl Iterator<Item = (usize, usize)> {
    (0..NX).flat_map(|j| (j..NX).map(move |i| (i, j)))
}

impl<const NX: usize> PriorBlocks<NX> {
    /// `d vech(P+) / d vech(P)` (`sym_len(NX)` square, rows and columns in
    /// packed order), each entry handed to `put(row, column, value)`.
    pub fn jacobian_into(&self, mut put: impl FnMut(usize, usize, f64)) {
        let b = &self.gain;
        for (row, (i, j)) in packed::<NX>().enumerate() {
            for (col, (a, c)) in packed::<NX>().enumerate() {
                // (B E_ac B^T)_ij for the symmetric unit E_ac.
                let v = if a == c {
                    b[(i, a)] * b[(j, a)]
                } else {
                    b[(i, a)] * b[(j, c)] + b[(i, c)] * b[(j, a)]
                };
                put(row, col, v);
            }
        }
    }

    /// The `P`-`P` block of the Hessian of `lambda . vech(P+)` (packed
    /// weights, as [`BeliefModel::covariance_step_hessian`] takes them),
    /// each entry handed to `put(row, column, value)`.
    pub fn hessian_into(&self, lambda: &[f64], mut put: impl FnMut(usize, usize, f64)) {
        let m = sym_len(NX);
        assert_eq!(lambda.len(), m, "hessian_into: lambda is not packed");
        // <Lambda, P> = lambda . pack(P): off-diagonal weights split in two.
        let lam = SMatrix::<f64, NX, NX>::from_fn(|i, j| {
            let v = lambda[crate::sym::sym_index(NX, i, j)];
            if i == j { v } else { 0.5 * v }
        });
        let g = small::sandwich_t(&self.gain, &lam);
        let w = &self.curvature;
        for (row, (a, b)) in packed::<NX>().enumerate() {
            let (pab, nab) = pairs(a, b);
            for (col, (c, d)) in packed::<NX>().enumerate() {
                let (pcd, ncd) = pairs(c, d);
                // -2 tr(G E_ab W E_cd) = -2 sum G_sp W_qr over the pairs
                // (p, q) of E_ab and (r, s) of E_cd.
                let mut acc = 0.0;
                for &(p, q) in &pab[..nab] {
                    for &(r, s) in &pcd[..ncd] {
                        acc += g[(s, p)] * w[(q, r)];
                    }
                }
                put(row, col, -2.0 * acc);
            }
        }
    }
}

impl<M, S, const NX: usize, const NU: usize> BeliefModel<M, S, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    /// The closed-form blocks at `taylor`'s point, from the model's
    /// derivatives taken there.
    pub fn prior_blocks(&self, taylor: &StageTaylor<NX, NU>) -> PriorBlocks<NX> {
        let l = StageLayout { nx: NX, nu: NU };
        let w = taylor.point();
        let a = taylor.state_jacobian_value();
        let p_prev: SMatrix<f64, NX, NX> =
            crate::sym::unpack(&w[l.p_prev()..l.p_prev() + sym_len(NX)]);
        let mut p = self.prior_from(&a, &p_prev);
        let e2 = self.noise().eps * self.noise().eps;
        let mut c = SMatrix::<f64, NX, NX>::identity();
        let mut wsum = SMatrix::<f64, NX, NX>::zeros();
        for i in 0..self.sensor().nz() {
            let (h, var) = taylor.measurement_value(i);
            let ph = small::mul_vec(&p, &h);
            let s = h.dot(&ph) + var * e2;
            let k = ph / s;
            // W += (C^T h)(C^T h)^T / s, then C <- (I - k h^T) C.
            let v = c.tr_mul(&h);
            wsum += v * v.transpose() / s;
            c -= k * v.transpose();
            small::sym_rank1(&mut p, -1.0, &k, &ph);
        }
        PriorBlocks {
            gain: c * a,
            curvature: small::sandwich_t(&a, &wsum),
        }
    }

    /// [`Self::covariance_step_jacobian`]'s Jacobian with the model's
    /// derivatives from `taylor`, the `P` columns in closed form
    /// ([`PriorBlocks::jacobian_into`]) and the others by dual passes over
    /// `(x_{t-1}, u_{t-1}, x_t)` only ([`tlqg_ad::jacobian_seeded`]).
    pub fn covariance_step_jacobian_structured(
        &self,
        taylor: &StageTaylor<NX, NU>,
        value: &mut [f64],
        jac: &mut DMatrix<f64>,
        ws: &mut JacobianWorkspace,
    ) {
        let l = StageLayout { nx: NX, nu: NU };
        let f = self.covariance_step_lifted_fn(taylor);
        jacobian_except_prior::<_, NX, NU>(&f, taylor.point(), value, jac, ws);
        let p0 = l.p_prev();
        self.prior_blocks(taylor)
            .jacobian_into(|r, c, v| jac[(r, p0 + c)] = v);
    }

    /// [`Self::covariance_step_hessian_at`] with the `P`-`P` block in closed
    /// form ([`PriorBlocks::hessian_into`], `blocks` from
    /// [`Self::prior_blocks`] at `taylor`) and the rest by forward over
    /// reverse in the directions of `(x_{t-1}, u_{t-1}, x_t)` only (the
    /// `P` rows of those columns are the mixed blocks), symmetrised.
    pub fn covariance_step_hessian_structured(
        &self,
        taylor: &StageTaylor<NX, NU>,
        blocks: &PriorBlocks<NX>,
        lambda: &[f64],
        grad: &mut [f64],
        hess: &mut DMatrix<f64>,
        ws: &mut JacobianWorkspace,
    ) {
        let l = StageLayout { nx: NX, nu: NU };
        let f = LiftedGradient {
            model: self,
            lambda,
            taylor,
        };
        jacobian_except_prior::<_, NX, NU>(&f, taylor.point(), grad, hess, ws);
        let (p0, m) = (l.p_prev(), sym_len(NX));
        // The mixed blocks from the passes' P rows, mirrored.
        for r in (0..l.len()).filter(|r| !(p0..p0 + m).contains(r)) {
            for c in p0..p0 + m {
                hess[(r, c)] = hess[(c, r)];
            }
        }
        blocks.hessian_into(lambda, |r, c, v| hess[(p0 + r, p0 + c)] = v);
        let n = hess.nrows();
        for i in 0..n {
            for j in 0..i {
                let v = 0.5 * (hess[(i, j)] + hess[(j, i)]);
                hess[(i, j)] = v;
                hess[(j, i)] = v;
            }
        }
    }
}

/// The Jacobian of `f` (a function of the stage vector, see
/// [`StageLayout`]) at `point` in the directions of `(x_{t-1}, u_{t-1},
/// x_t)` only, into those columns of `jac`; the `P+_{t-1}` columns are
/// left as they are (for [`PriorBlocks`] to fill).
///
/// # Panics
/// If the sizes do not match, or `2 NX + NU > 128`.
pub fn jacobian_except_prior<F: VectorFunction, const NX: usize, const NU: usize>(
    f: &F,
    point: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    ws: &mut JacobianWorkspace,
) {
    let l = StageLayout { nx: NX, nu: NU };
    let mut seeds = [0usize; 128];
    let nr = 2 * NX + NU;
    assert!(nr <= seeds.len(), "more than 128 state and control entries");
    for (k, s) in (0..NX + NU)
        .chain(l.x_next()..l.len())
        .zip(seeds.iter_mut())
    {
        *s = k;
    }
    jacobian_seeded(f, point, &seeds[..nr], value, jac, ws);
}
