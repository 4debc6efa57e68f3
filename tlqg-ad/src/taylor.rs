//! Derivatives to third order at an `f64` point, and their use as the
//! first-order dual numbers of derivative functions.
//!
//! A first-order dual evaluation of any smooth `g` at `x0 + dx` (with `dx`
//! carrying only derivative lanes) is exactly `g(x0) + g'(x0) dx`. So when
//! a function differentiated with first-order duals itself needs
//! derivatives of a model function (the Jacobian `A = df/dx` inside the
//! covariance step, the Hessian-vector products of a sensor inside its
//! reverse sweep), those inner derivatives can be formed from `f64`
//! derivatives one order higher, taken once at the point, instead of by
//! nested duals over the chunk dual in every pass. [`ScalarTaylor`] and
//! [`JacobianTaylor`] hold such derivatives; [`lift_first`] builds the
//! first-order dual of a value from them.

use crate::{BlockFn, Scalar};
use nalgebra::{Const, SMatrix, SVector, U1};
use num_dual::{DualSVec, HyperDualVec, HyperHyperDual64};

/// A hyper-dual over a dual: second derivatives in `(M, N)` directions
/// whose entries carry `K` further directions (third order).
pub type Third<const M: usize, const N: usize, const K: usize> =
    HyperDualVec<DualSVec<f64, K>, Const<M>, Const<N>>;

/// Value, gradient, Hessian and third derivatives of a scalar function at
/// an `f64` point: `third[k][(i, j)] = d^3 g / dx_i dx_j dx_k`.
#[derive(Clone, Debug, PartialEq)]
pub struct ScalarTaylor<const N: usize> {
    /// `g(x)`.
    pub value: f64,
    /// `dg/dx`.
    pub grad: SVector<f64, N>,
    /// `d^2 g / dx^2`.
    pub hess: SMatrix<f64, N, N>,
    /// `third[k] = d/dx_k (d^2 g / dx^2)`.
    pub third: [SMatrix<f64, N, N>; N],
}

/// Value, gradient and Hessian of a scalar function at an `f64` point, in
/// one hyper-dual pass.
pub fn scalar_taylor2<const N: usize>(
    g: impl Fn(
        &SVector<HyperDualVec<f64, Const<N>, Const<N>>, N>,
    ) -> HyperDualVec<f64, Const<N>, Const<N>>,
    x: &SVector<f64, N>,
) -> (f64, SVector<f64, N>, SMatrix<f64, N, N>) {
    let xd = SVector::from_fn(|i, _| {
        HyperDualVec::<f64, Const<N>, Const<N>>::from_re(x[i])
            .derivative1(i)
            .derivative2(i)
    });
    let y = g(&xd);
    let grad = y.eps1.unwrap_generic(Const::<N>, U1);
    let hess = y.eps1eps2.unwrap_generic(Const::<N>, Const::<N>);
    (y.re, grad, hess)
}

/// Sets seed direction `lane` (0, 1, 2: `eps1`, `eps2`, `eps3`) of `x` to `v`.
fn set_lane(x: &mut HyperHyperDual64, lane: usize, v: f64) {
    match lane {
        0 => x.eps1 = v,
        1 => x.eps2 = v,
        _ => x.eps3 = v,
    }
}

/// The six orderings of an index triple (a third derivative's symmetric
/// copies).
fn orderings(i: usize, j: usize, k: usize) -> [(usize, usize, usize); 6] {
    [
        (i, j, k),
        (i, k, j),
        (j, i, k),
        (j, k, i),
        (k, i, j),
        (k, j, i),
    ]
}

/// [`ScalarTaylor`] of `g` at `x`: one hyper-hyper-dual pass (three
/// seeded directions, eight `f64` lanes) per index triple `i <= j <= k`,
/// `(N + 2)(N + 1)N / 6` passes in all; each gives `d^3 g / dx_i dx_j dx_k`
/// with the lower derivatives along the way. Flat `f64` lanes make this
/// several times cheaper than [`scalar_taylor3_nested`]'s single pass,
/// whose hyper-dual over a dual carries `(1 + N)^3` lanes through
/// optional derivative parts; the two agree to rounding.
pub fn scalar_taylor3<const N: usize>(
    g: impl Fn(&SVector<HyperHyperDual64, N>) -> HyperHyperDual64,
    x: &SVector<f64, N>,
) -> ScalarTaylor<N> {
    scalar_taylor3_engine(g, x, |_| true, |_, _| {})
}

/// [`scalar_taylor3`] running only the passes `passes` keeps (see
/// [`TaylorPasses`]); the derivatives of the skipped passes are zero.
pub fn scalar_taylor3_with<const N: usize>(
    g: impl Fn(&SVector<HyperHyperDual64, N>) -> HyperHyperDual64,
    x: &SVector<f64, N>,
    passes: &TaylorPasses,
) -> ScalarTaylor<N> {
    scalar_taylor3_engine(g, x, |k| passes.runs(k), |_, _| {})
}

/// The passes of [`scalar_taylor3`] that `g` needs: those whose
/// derivatives are not zero at every one of `points` (a NaN counts as
/// not zero). At points drawn at random, a derivative that is zero at all
/// of them is zero everywhere for the functions models are made of
/// (analytic in their domain), so probing once finds the structurally zero
/// ones.
pub fn scalar_taylor3_passes<const N: usize>(
    g: impl Fn(&SVector<HyperHyperDual64, N>) -> HyperHyperDual64,
    points: &[SVector<f64, N>],
) -> TaylorPasses {
    let mut run = Vec::new();
    for x in points {
        scalar_taylor3_engine(
            &g,
            x,
            |_| true,
            |k, used| {
                if run.len() <= k {
                    run.resize(k + 1, false);
                }
                run[k] |= used;
            },
        );
    }
    TaylorPasses { run }
}

/// [`scalar_taylor3`]'s passes, those `keep` admits (by pass index), each
/// reported to `record` with whether any derivative it gives is not zero.
fn scalar_taylor3_engine<const N: usize>(
    g: impl Fn(&SVector<HyperHyperDual64, N>) -> HyperHyperDual64,
    x: &SVector<f64, N>,
    keep: impl Fn(usize) -> bool,
    mut record: impl FnMut(usize, bool),
) -> ScalarTaylor<N> {
    let mut out = ScalarTaylor {
        value: 0.0,
        grad: SVector::zeros(),
        hess: SMatrix::zeros(),
        third: [SMatrix::<f64, N, N>::zeros(); N],
    };
    if N == 0 {
        out.value = g(&SVector::from_fn(|_, _| HyperHyperDual64::from_re(0.0))).re;
        return out;
    }
    let mut xd = x.map(HyperHyperDual64::from_re);
    let mut pass = 0;
    for i in 0..N {
        for j in i..N {
            for k in j..N {
                let index = pass;
                pass += 1;
                // (The value comes from the first pass, which always runs.)
                if index > 0 && !keep(index) {
                    continue;
                }
                let seeds = |xd: &mut SVector<HyperHyperDual64, N>, v: f64| {
                    for (lane, idx) in [i, j, k].into_iter().enumerate() {
                        set_lane(&mut xd[idx], lane, v);
                    }
                };
                seeds(&mut xd, 1.0);
                let y = g(&xd);
                seeds(&mut xd, 0.0);
                if i == 0 && j == 0 && k == 0 {
                    out.value = y.re;
                }
                let mut used = index == 0;
                // The value from (0, 0, 0), `grad[i]` from (i, i, i),
                // `hess[(i, j)]` from (i, j, j); `third` from every triple.
                if j == i && k == i {
                    out.grad[i] = y.eps1;
                    used |= y.eps1 != 0.0;
                }
                if k == j {
                    out.hess[(i, j)] = y.eps1eps2;
                    out.hess[(j, i)] = y.eps1eps2;
                    used |= y.eps1eps2 != 0.0;
                }
                let t = y.eps1eps2eps3;
                used |= t != 0.0;
                for (a, b, c) in orderings(i, j, k) {
                    out.third[c][(a, b)] = t;
                }
                record(index, used);
            }
        }
    }
    out
}

/// [`ScalarTaylor`] of `g` at `x`, in one pass of a hyper-dual over a
/// dual: the reference [`scalar_taylor3`] is checked against.
pub fn scalar_taylor3_nested<const N: usize>(
    g: impl Fn(&SVector<Third<N, N, N>, N>) -> Third<N, N, N>,
    x: &SVector<f64, N>,
) -> ScalarTaylor<N> {
    let xd = SVector::from_fn(|i, _| {
        Third::<N, N, N>::from_re(DualSVec::from_re(x[i]).derivative(i))
            .derivative1(i)
            .derivative2(i)
    });
    let y = g(&xd);
    let e1 = y.eps1.unwrap_generic(Const::<N>, U1);
    let h = y.eps1eps2.unwrap_generic(Const::<N>, Const::<N>);
    let mut third = [SMatrix::<f64, N, N>::zeros(); N];
    for i in 0..N {
        for j in 0..N {
            let d = h[(i, j)].eps.unwrap_generic(Const::<N>, U1);
            for k in 0..N {
                third[k][(i, j)] = d[k];
            }
        }
    }
    ScalarTaylor {
        value: y.re.re,
        grad: e1.map(|v| v.re),
        hess: h.map(|v| v.re),
        third,
    }
}

/// The Jacobian `J = df/da` of `f(a, b)` at an `f64` point with its first
/// and second derivatives in `(a, b)`:
/// `da[k][(i, j)] = d J_ij / d a_k`, `db[k]` likewise in `b_k`, and
/// `daa[k][l] = d^2 J / da_k da_l`, `dab[k][l] = d^2 J / da_k db_l`,
/// `dbb[k][l] = d^2 J / db_k db_l`.
#[derive(Clone, Debug, PartialEq)]
pub struct JacobianTaylor<const N1: usize, const N2: usize, const M: usize> {
    /// `J = df/da`.
    pub jac: SMatrix<f64, M, N1>,
    /// `dJ/da_k`.
    pub da: [SMatrix<f64, M, N1>; N1],
    /// `dJ/db_k`.
    pub db: [SMatrix<f64, M, N1>; N2],
    /// `d^2 J / da_k da_l`.
    pub daa: [[SMatrix<f64, M, N1>; N1]; N1],
    /// `d^2 J / da_k db_l`.
    pub dab: [[SMatrix<f64, M, N1>; N2]; N1],
    /// `d^2 J / db_k db_l`.
    pub dbb: [[SMatrix<f64, M, N1>; N2]; N2],
}

impl<const N1: usize, const N2: usize, const M: usize> JacobianTaylor<N1, N2, M> {
    /// Every entry zero.
    fn zeros() -> Self {
        let zm = SMatrix::<f64, M, N1>::zeros();
        Self {
            jac: zm,
            da: [zm; N1],
            db: [zm; N2],
            daa: [[zm; N1]; N1],
            dab: [[zm; N2]; N1],
            dbb: [[zm; N2]; N2],
        }
    }
}

/// Which argument block of a [`BlockFn`] a seed is in.
#[derive(Clone, Copy, PartialEq)]
enum Block {
    A,
    B,
}
use Block::{A, B};

/// `f(a, b)` with `eps1`, `eps2`, `eps3` seeded on the three given inputs
/// (each `(block, index)`); the seeds are cleared again afterwards.
fn seeded<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    ad: &mut SVector<HyperHyperDual64, N1>,
    bd: &mut SVector<HyperHyperDual64, N2>,
    seeds: [(Block, usize); 3],
) -> SVector<HyperHyperDual64, M> {
    let set =
        |v: f64, ad: &mut SVector<HyperHyperDual64, N1>, bd: &mut SVector<HyperHyperDual64, N2>| {
            for (lane, &(blk, i)) in seeds.iter().enumerate() {
                set_lane(if blk == A { &mut ad[i] } else { &mut bd[i] }, lane, v);
            }
        };
    set(1.0, ad, bd);
    let y = f.eval(ad, bd);
    set(0.0, ad, bd);
    y
}

/// [`JacobianTaylor`] of `f` at `(a, b)`: one hyper-hyper-dual pass (eight
/// flat `f64` lanes per entry) per index triple, `(a_p, a_q, a_r)` with
/// `p <= q <= r`, `(a_p, a_q, b_l)` with `p <= q` and `(a_p, b_k, b_l)`
/// with `k <= l`, each giving one third derivative of every output and
/// the lower ones along the way; the others follow by symmetry. More
/// passes than [`jacobian_taylor_nested`]'s three of a hyper-dual over a
/// dual, but of flat lanes: on paper-car (3 states, 2 controls) it lowers
/// the solver's evaluation time by about 3%; the two agree to rounding.
pub fn jacobian_taylor<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<f64, N1>,
    b: &SVector<f64, N2>,
) -> JacobianTaylor<N1, N2, M> {
    jacobian_taylor_engine(f, a, b, |_| true, |_, _| {})
}

/// [`jacobian_taylor`] running only the passes `passes` keeps (see
/// [`TaylorPasses`]); the derivatives of the skipped passes are zero.
pub fn jacobian_taylor_with<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<f64, N1>,
    b: &SVector<f64, N2>,
    passes: &TaylorPasses,
) -> JacobianTaylor<N1, N2, M> {
    jacobian_taylor_engine(f, a, b, |k| passes.runs(k), |_, _| {})
}

/// The passes of [`jacobian_taylor`] that `f` needs: those whose
/// derivatives are not zero at every one of `points` (see
/// [`scalar_taylor3_passes`]). A linear `f` needs only the passes of its
/// Jacobian.
pub fn jacobian_taylor_passes<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    points: &[(SVector<f64, N1>, SVector<f64, N2>)],
) -> TaylorPasses {
    let mut run = Vec::new();
    for (a, b) in points {
        jacobian_taylor_engine(
            f,
            a,
            b,
            |_| true,
            |k, used| {
                if run.len() <= k {
                    run.resize(k + 1, false);
                }
                run[k] |= used;
            },
        );
    }
    TaylorPasses { run }
}

/// [`jacobian_taylor`]'s passes, those `keep` admits (by pass index), each
/// reported to `record` with whether any derivative it gives is not zero.
fn jacobian_taylor_engine<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<f64, N1>,
    b: &SVector<f64, N2>,
    keep: impl Fn(usize) -> bool,
    mut record: impl FnMut(usize, bool),
) -> JacobianTaylor<N1, N2, M> {
    let mut out = JacobianTaylor::zeros();
    let mut ad = a.map(HyperHyperDual64::from_re);
    let mut bd = b.map(HyperHyperDual64::from_re);
    let mut pass = 0;
    let mut next = || {
        pass += 1;
        pass - 1
    };
    // (a_p, a_q, a_r): jac, da, daa.
    for p in 0..N1 {
        for q in p..N1 {
            for r in q..N1 {
                let index = next();
                if !keep(index) {
                    continue;
                }
                let y = seeded(f, &mut ad, &mut bd, [(A, p), (A, q), (A, r)]);
                let mut used = false;
                for i in 0..M {
                    if q == p && r == p {
                        out.jac[(i, p)] = y[i].eps1;
                        used |= y[i].eps1 != 0.0;
                    }
                    if r == q {
                        out.da[q][(i, p)] = y[i].eps1eps2;
                        out.da[p][(i, q)] = y[i].eps1eps2;
                        used |= y[i].eps1eps2 != 0.0;
                    }
                    let t = y[i].eps1eps2eps3;
                    used |= t != 0.0;
                    for (j, k, l) in orderings(p, q, r) {
                        out.daa[k][l][(i, j)] = t;
                    }
                }
                record(index, used);
            }
        }
    }
    // (a_p, a_q, b_l): db, dab.
    for p in 0..N1 {
        for q in p..N1 {
            for l in 0..N2 {
                let index = next();
                if !keep(index) {
                    continue;
                }
                let y = seeded(f, &mut ad, &mut bd, [(A, p), (A, q), (B, l)]);
                let mut used = false;
                for i in 0..M {
                    if q == p {
                        out.db[l][(i, p)] = y[i].eps1eps3;
                        used |= y[i].eps1eps3 != 0.0;
                    }
                    let t = y[i].eps1eps2eps3;
                    used |= t != 0.0;
                    out.dab[q][l][(i, p)] = t;
                    out.dab[p][l][(i, q)] = t;
                }
                record(index, used);
            }
        }
    }
    // (a_p, b_k, b_l): dbb.
    for p in 0..N1 {
        for k in 0..N2 {
            for l in k..N2 {
                let index = next();
                if !keep(index) {
                    continue;
                }
                let y = seeded(f, &mut ad, &mut bd, [(A, p), (B, k), (B, l)]);
                let mut used = false;
                for i in 0..M {
                    let t = y[i].eps1eps2eps3;
                    used |= t != 0.0;
                    out.dbb[k][l][(i, p)] = t;
                    out.dbb[l][k][(i, p)] = t;
                }
                record(index, used);
            }
        }
    }
    out
}

/// Which passes of [`jacobian_taylor`] or [`scalar_taylor3`] a function
/// needs (from [`jacobian_taylor_passes`] / [`scalar_taylor3_passes`]):
/// the others give only structurally zero derivatives and are skipped by
/// [`jacobian_taylor_with`] / [`scalar_taylor3_with`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TaylorPasses {
    run: Vec<bool>,
}

impl TaylorPasses {
    /// Whether pass `k` runs (a pass beyond the probed ones runs).
    #[inline]
    pub fn runs(&self, k: usize) -> bool {
        self.run.get(k).copied().unwrap_or(true)
    }
    /// The passes that run, and all of them.
    pub fn count(&self) -> (usize, usize) {
        (self.run.iter().filter(|&&r| r).count(), self.run.len())
    }
}

/// [`JacobianTaylor`] of `f` at `(a, b)`: three passes of a hyper-dual over
/// a dual (third derivatives in `(a, a, a)`, `(a, a, b)` and `(b, a, b)`;
/// the others follow by symmetry). The reference [`jacobian_taylor`] is
/// checked against.
pub fn jacobian_taylor_nested<const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<f64, N1>,
    b: &SVector<f64, N2>,
) -> JacobianTaylor<N1, N2, M> {
    let mut out = JacobianTaylor::zeros();
    // (a, a, a): eps1 over a (k), eps2 over a (j), inner over a (l).
    {
        let ad = SVector::from_fn(|i, _| {
            Third::<N1, N1, N1>::from_re(DualSVec::from_re(a[i]).derivative(i))
                .derivative1(i)
                .derivative2(i)
        });
        let bd = b.map(|v| Third::<N1, N1, N1>::from_re(DualSVec::from_re(v)));
        let y = f.eval(&ad, &bd);
        for i in 0..M {
            let e2 = y[i].eps2.unwrap_generic(U1, Const::<N1>);
            let h = y[i].eps1eps2.unwrap_generic(Const::<N1>, Const::<N1>);
            for j in 0..N1 {
                out.jac[(i, j)] = e2[j].re;
                let d = e2[j].eps.unwrap_generic(Const::<N1>, U1);
                for k in 0..N1 {
                    out.da[k][(i, j)] = d[k];
                    let t = h[(k, j)].eps.unwrap_generic(Const::<N1>, U1);
                    for l in 0..N1 {
                        out.daa[k][l][(i, j)] = t[l];
                    }
                }
            }
        }
    }
    // (a, a, b): eps1 over a (k), eps2 over a (j), inner over b (l).
    {
        let ad = SVector::from_fn(|i, _| {
            Third::<N1, N1, N2>::from_re(DualSVec::from_re(a[i]))
                .derivative1(i)
                .derivative2(i)
        });
        let bd = SVector::from_fn(|i, _| {
            Third::<N1, N1, N2>::from_re(DualSVec::from_re(b[i]).derivative(i))
        });
        let y = f.eval(&ad, &bd);
        for i in 0..M {
            let e2 = y[i].eps2.unwrap_generic(U1, Const::<N1>);
            let h = y[i].eps1eps2.unwrap_generic(Const::<N1>, Const::<N1>);
            for j in 0..N1 {
                let d = e2[j].eps.unwrap_generic(Const::<N2>, U1);
                for l in 0..N2 {
                    out.db[l][(i, j)] = d[l];
                }
                for k in 0..N1 {
                    let t = h[(k, j)].eps.unwrap_generic(Const::<N2>, U1);
                    for l in 0..N2 {
                        out.dab[k][l][(i, j)] = t[l];
                    }
                }
            }
        }
    }
    // (b, a, b): eps1 over b (k), eps2 over a (j), inner over b (l).
    {
        let ad = SVector::from_fn(|i, _| {
            Third::<N2, N1, N2>::from_re(DualSVec::from_re(a[i])).derivative2(i)
        });
        let bd = SVector::from_fn(|i, _| {
            Third::<N2, N1, N2>::from_re(DualSVec::from_re(b[i]).derivative(i)).derivative1(i)
        });
        let y = f.eval(&ad, &bd);
        for i in 0..M {
            let h = y[i].eps1eps2.unwrap_generic(Const::<N2>, Const::<N1>);
            for j in 0..N1 {
                for k in 0..N2 {
                    let t = h[(k, j)].eps.unwrap_generic(Const::<N2>, U1);
                    for l in 0..N2 {
                        out.dbb[k][l][(i, j)] = t[l];
                    }
                }
            }
        }
    }
    out
}

/// The first-order dual of a quantity with value `value` and gradient
/// `grad` at the real part of `x`: `value + grad . (x - re x)`.
///
/// Exact for `f64` and for first-order duals (whose products of two
/// derivative lanes vanish); for second-order duals it drops the
/// curvature, so it must not be used with them.
#[inline]
pub fn lift_first<D: Scalar, const N: usize>(
    value: f64,
    grad: &SVector<f64, N>,
    dx: &SVector<D, N>,
) -> D {
    let mut v = D::from(value);
    for k in 0..N {
        if grad[k] != 0.0 {
            v += dx[k] * grad[k];
        }
    }
    v
}

/// `x - re x`: the derivative lanes of `x` with a zero real part, the
/// argument of [`lift_first`].
#[inline]
pub fn lanes<D: Scalar, const N: usize>(x: &SVector<D, N>) -> SVector<D, N> {
    x.map(|v| v - D::from(v.re()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dual1;
    use nalgebra::{Vector2, Vector3};

    /// A function linear in some inputs and nonlinear in others: the
    /// probed passes skip the structurally zero ones, and the results equal
    /// the full ones at other points.
    #[test]
    fn probed_passes_skip_structural_zeros_and_keep_the_rest() {
        struct Part;
        impl BlockFn<3, 2, 3> for Part {
            fn eval<D: Scalar>(&self, x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
                SVector::from([
                    x[0] + u[0] * x[2].cos(),
                    x[1] * 2.0 + u[1],
                    x[2] + u[0] * u[1],
                ])
            }
        }
        let probes = [
            (Vector3::new(0.3, -0.2, 0.7), Vector2::new(0.5, -0.4)),
            (Vector3::new(-0.6, 0.1, -0.3), Vector2::new(-0.2, 0.8)),
        ];
        let passes = jacobian_taylor_passes(&Part, &probes);
        let (used, all) = passes.count();
        assert!(used < all / 2, "{used} of {all}");
        let (a, b) = (Vector3::new(1.1, -0.7, 0.2), Vector2::new(-0.9, 0.35));
        assert_eq!(
            jacobian_taylor_with(&Part, &a, &b, &passes),
            jacobian_taylor(&Part, &a, &b)
        );
        let xs = [probes[0].0, probes[1].0];
        let sp = scalar_taylor3_passes(g, &xs);
        assert_eq!(sp.count().0, sp.count().1, "g is nonlinear in every input");
        let lin = |x: &SVector<HyperHyperDual64, 3>| x[0] * 3.0 + x[2] * x[2];
        let lp = scalar_taylor3_passes(lin, &xs);
        assert!(lp.count().0 < lp.count().1);
        assert_eq!(scalar_taylor3_with(lin, &a, &lp), scalar_taylor3(lin, &a));
    }

    fn g<D: Scalar>(x: &SVector<D, 3>) -> D {
        (x[0] * x[1]).sin() + x[2].exp() * x[0] * x[0] + (x[1] - x[2]).atan2(x[0] + D::from(2.0))
    }

    struct F;
    impl BlockFn<3, 2, 3> for F {
        fn eval<D: Scalar>(&self, x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
            let (s, c) = x[2].sin_cos();
            SVector::from([
                x[0] + u[0] * c * x[1],
                x[1] * u[1] * u[0] + u[0] * s,
                (x[2] * u[1]).exp() + x[0] * x[1] * x[2],
            ])
        }
    }

    /// Central differences of `h` (a map to a matrix) in direction `e_k`.
    fn fd<const R: usize, const C: usize>(
        h: impl Fn(&[f64]) -> SMatrix<f64, R, C>,
        x: &[f64],
        k: usize,
    ) -> SMatrix<f64, R, C> {
        let e = 1e-5;
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[k] += e;
        xm[k] -= e;
        (h(&xp) - h(&xm)) / (2.0 * e)
    }

    /// Every entry of two [`JacobianTaylor`]s agrees to `tol`.
    fn same_taylor<const N1: usize, const N2: usize, const M: usize>(
        x: &JacobianTaylor<N1, N2, M>,
        y: &JacobianTaylor<N1, N2, M>,
        tol: f64,
    ) -> bool {
        let close = |a: &SMatrix<f64, M, N1>, b: &SMatrix<f64, M, N1>| (a - b).amax() <= tol;
        close(&x.jac, &y.jac)
            && (0..N1).all(|k| {
                close(&x.da[k], &y.da[k])
                    && (0..N1).all(|l| close(&x.daa[k][l], &y.daa[k][l]))
                    && (0..N2).all(|l| close(&x.dab[k][l], &y.dab[k][l]))
            })
            && (0..N2).all(|k| {
                close(&x.db[k], &y.db[k]) && (0..N2).all(|l| close(&x.dbb[k][l], &y.dbb[k][l]))
            })
    }

    struct OneState;
    impl BlockFn<1, 0, 2> for OneState {
        fn eval<D: Scalar>(&self, x: &SVector<D, 1>, _u: &SVector<D, 0>) -> SVector<D, 2> {
            SVector::from([x[0].sin() * x[0], (x[0] * D::from(0.5)).exp()])
        }
    }

    struct TwoOne;
    impl BlockFn<2, 1, 1> for TwoOne {
        fn eval<D: Scalar>(&self, x: &SVector<D, 2>, u: &SVector<D, 1>) -> SVector<D, 1> {
            SVector::from([x[0] * x[1] * u[0] + (x[1] * u[0]).sin() + x[0].powi(3) * u[0] * u[0]])
        }
    }

    /// Flat and nested Taylors agree at random points (relative to the
    /// entries' size).
    #[test]
    fn flat_taylors_match_the_nested_ones_at_random_points() {
        use proptest::prelude::*;
        use proptest::test_runner::{Config, RngSeed};
        let config = Config {
            cases: 64,
            rng_seed: RngSeed::Fixed(0x7a_31),
            failure_persistence: None,
            ..Config::default()
        };
        let rel = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (1.0 + x.abs().max(y.abs()));
        proptest!(config, |(v in proptest::collection::vec(-2.0f64..2.0, 8))| {
            let x = Vector3::new(v[0], v[1], v[2]);
            let (t, n) = (scalar_taylor3(g, &x), scalar_taylor3_nested(g, &x));
            prop_assert!(rel(t.value, n.value));
            prop_assert!(t.grad.iter().zip(n.grad.iter()).all(|(a, b)| rel(*a, *b)));
            prop_assert!(t.hess.iter().zip(n.hess.iter()).all(|(a, b)| rel(*a, *b)));
            for k in 0..3 {
                prop_assert!(t.third[k].iter().zip(n.third[k].iter()).all(|(a, b)| rel(*a, *b)));
            }
            let (a, b) = (Vector3::new(v[3], v[4], v[5]), Vector2::new(v[6], v[7]));
            let (t, n) = (jacobian_taylor(&F, &a, &b), jacobian_taylor_nested(&F, &a, &b));
            let scale = 1.0 + n.daa.iter().flatten().chain(n.dbb.iter().flatten())
                .chain(n.dab.iter().flatten()).map(|m| m.amax()).fold(0.0, f64::max);
            prop_assert!(same_taylor(&t, &n, 1e-12 * scale));
        });
    }

    /// The flat passes at the smallest sizes: one variable, no second block.
    #[test]
    fn flat_taylors_match_the_nested_ones_at_small_sizes() {
        fn g1<D: Scalar>(x: &SVector<D, 1>) -> D {
            x[0].sin() * x[0].exp()
        }
        let x1 = SVector::from([0.7]);
        let (t, n) = (scalar_taylor3(g1, &x1), scalar_taylor3_nested(g1, &x1));
        assert!((t.value - n.value).abs() < 1e-15);
        assert!((t.grad - n.grad).amax() < 1e-14 && (t.hess - n.hess).amax() < 1e-14);
        assert!((t.third[0] - n.third[0]).amax() < 1e-13);
        let (a, b) = (SVector::from([0.3]), SVector::<f64, 0>::zeros());
        let (t, n) = (
            jacobian_taylor(&OneState, &a, &b),
            jacobian_taylor_nested(&OneState, &a, &b),
        );
        assert!(same_taylor(&t, &n, 1e-13));
        assert!(t.daa[0][0].amax() > 0.1, "third derivatives are there");
        let (a, b) = (Vector2::new(0.4, -1.2), SVector::from([0.8]));
        let (t, n) = (
            jacobian_taylor(&TwoOne, &a, &b),
            jacobian_taylor_nested(&TwoOne, &a, &b),
        );
        assert!(same_taylor(&t, &n, 1e-13));
        assert!(t.dbb[0][0].amax() > 0.1 && t.dab[1][0].amax() > 0.1);
    }

    #[test]
    fn scalar_taylor_matches_differences_of_lower_orders() {
        let x = Vector3::new(0.4, -0.7, 0.3);
        let t = scalar_taylor3(g, &x);
        let nested = scalar_taylor3_nested(g, &x);
        assert!((t.value - nested.value).abs() < 1e-15);
        assert!((t.grad - nested.grad).amax() < 1e-14);
        assert!((t.hess - nested.hess).amax() < 1e-14);
        for k in 0..3 {
            assert!((t.third[k] - nested.third[k]).amax() < 1e-13, "third[{k}]");
        }
        let (v, gr, h) = scalar_taylor2(g, &x);
        assert!((t.value - g(&x)).abs() < 1e-15);
        assert!((t.value - v).abs() < 1e-15);
        assert!((t.grad - gr).amax() < 1e-14);
        assert!((t.hess - h).amax() < 1e-14);
        for k in 0..3 {
            let hk = fd(
                |y| scalar_taylor2(g, &Vector3::from_column_slice(y)).2,
                x.as_slice(),
                k,
            );
            assert!((t.third[k] - hk).amax() < 1e-7, "third[{k}]");
        }
    }

    #[test]
    fn jacobian_taylor_matches_differences() {
        let a = Vector3::new(0.4, -0.7, 0.3);
        let b = Vector2::new(1.1, -0.5);
        let t = jacobian_taylor(&F, &a, &b);
        let nested = jacobian_taylor_nested(&F, &a, &b);
        let close = |x: &SMatrix<f64, 3, 3>, y: &SMatrix<f64, 3, 3>| (x - y).amax() < 1e-13;
        assert!(close(&t.jac, &nested.jac));
        for k in 0..3 {
            assert!(close(&t.da[k], &nested.da[k]), "da[{k}]");
            for l in 0..3 {
                assert!(close(&t.daa[k][l], &nested.daa[k][l]), "daa[{k}][{l}]");
            }
            for l in 0..2 {
                assert!(close(&t.dab[k][l], &nested.dab[k][l]), "dab[{k}][{l}]");
            }
        }
        for k in 0..2 {
            assert!(close(&t.db[k], &nested.db[k]), "db[{k}]");
            for l in 0..2 {
                assert!(close(&t.dbb[k][l], &nested.dbb[k][l]), "dbb[{k}][{l}]");
            }
        }
        let jac = |y: &[f64]| {
            crate::jacobian2_nested(
                &F,
                &Vector3::new(y[0], y[1], y[2]),
                &Vector2::new(y[3], y[4]),
            )
            .1
        };
        let x: Vec<f64> = a.iter().chain(b.iter()).copied().collect();
        assert!((t.jac - jac(&x)).amax() < 1e-14);
        for k in 0..3 {
            assert!((t.da[k] - fd(jac, &x, k)).amax() < 1e-7);
        }
        for k in 0..2 {
            assert!((t.db[k] - fd(jac, &x, 3 + k)).amax() < 1e-7);
        }
        let da = |k: usize| {
            move |y: &[f64]| {
                jacobian_taylor(
                    &F,
                    &Vector3::new(y[0], y[1], y[2]),
                    &Vector2::new(y[3], y[4]),
                )
                .da[k]
            }
        };
        let db = |k: usize| {
            move |y: &[f64]| {
                jacobian_taylor(
                    &F,
                    &Vector3::new(y[0], y[1], y[2]),
                    &Vector2::new(y[3], y[4]),
                )
                .db[k]
            }
        };
        for k in 0..3 {
            for l in 0..3 {
                assert!(
                    (t.daa[k][l] - fd(da(k), &x, l)).amax() < 1e-6,
                    "daa[{k}][{l}]"
                );
            }
            for l in 0..2 {
                assert!(
                    (t.dab[k][l] - fd(da(k), &x, 3 + l)).amax() < 1e-6,
                    "dab[{k}][{l}]"
                );
            }
        }
        for k in 0..2 {
            for l in 0..2 {
                assert!(
                    (t.dbb[k][l] - fd(db(k), &x, 3 + l)).amax() < 1e-6,
                    "dbb[{k}][{l}]"
                );
            }
        }
    }

    #[test]
    fn lifted_value_is_the_first_order_dual() {
        // The dual of dg/dx_0 at a Dual1 point equals lift_first of the
        // Taylor data.
        let x = Vector3::new(0.4, -0.7, 0.3);
        let t = scalar_taylor3(g, &x);
        let xd: SVector<Dual1, 3> = SVector::from_fn(|i, _| Dual1::from_re(x[i]).derivative(i));
        let (_, grad) = crate::gradient_nested(g, &xd);
        let lifted = lift_first(t.grad[0], &t.hess.column(0).into_owned(), &lanes(&xd));
        assert!((lifted.re - grad[0].re).abs() < 1e-15);
        let (e1, e2) = (lifted.eps.0.unwrap(), grad[0].eps.0.unwrap());
        assert!((e1 - e2).amax() < 1e-14);
    }
}
