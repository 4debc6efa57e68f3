//! Jacobians taken inside functions that are themselves being differentiated.
//!
//! The base scalar `T` may itself be a dual number (forward over forward,
//! forward over reverse). Each function makes one pass per argument block
//! with a multi-direction dual over `T` ([`DualSVec`], [`HyperDualSVec`],
//! stored inline, no allocation), so the function and its transcendental
//! calls run once per block rather than once per direction.

use crate::Scalar;
use nalgebra::{Const, SMatrix, SVector, U1};
use num_dual::{Derivative, DualSVec, HyperDualVec};

/// A hyper-dual number with `M` first and `N` second directions over `T`.
pub type HyperDualSVec<T, const M: usize, const N: usize> = HyperDualVec<T, Const<M>, Const<N>>;

/// The lifted point: `x` with direction `i` seeded on entry `i`.
#[inline]
fn seeded<T: Scalar, const N: usize>(x: &SVector<T, N>) -> SVector<DualSVec<T, N>, N> {
    SVector::from_fn(|i, _| DualSVec::from_re(x[i]).derivative(i))
}

/// A constant (no directions) lifted to the multi-direction dual.
#[inline]
pub fn lift<T: Scalar, const N: usize, const K: usize>(
    x: &SVector<T, K>,
) -> SVector<DualSVec<T, N>, K> {
    x.map(DualSVec::from_re)
}

/// Value and gradient of a scalar function at a point of any scalar type `T`
/// (one pass; also for `N = 0`).
pub fn gradient_nested<T: Scalar, const N: usize>(
    f: impl Fn(&SVector<DualSVec<T, N>, N>) -> DualSVec<T, N>,
    x: &SVector<T, N>,
) -> (T, SVector<T, N>) {
    let y = f(&seeded(x));
    (y.re, y.eps.unwrap_generic(Const::<N>, U1))
}

/// Value and Jacobian of a vector function at a point of any scalar type `T`
/// (one pass).
pub fn jacobian_nested<T: Scalar, const N: usize, const M: usize>(
    f: impl Fn(&SVector<DualSVec<T, N>, N>) -> SVector<DualSVec<T, N>, M>,
    x: &SVector<T, N>,
) -> (SVector<T, M>, SMatrix<T, M, N>) {
    let y = f(&seeded(x));
    let zero = T::from(0.0);
    let mut jac = SMatrix::<T, M, N>::from_element(zero);
    for i in 0..M {
        let g = y[i].eps.unwrap_generic(Const::<N>, U1);
        for j in 0..N {
            jac[(i, j)] = g[j];
        }
    }
    (y.map(|v| v.re), jac)
}

/// A function of two fixed-size blocks, `f(a, b)`, written once for every
/// [`Scalar`] (a closure cannot be: the passes of [`jacobian2_nested`] and
/// [`contracted_jacobian_gradient`] use a different scalar type each).
pub trait BlockFn<const N1: usize, const N2: usize, const M: usize> {
    /// Evaluates `f(a, b)`.
    fn eval<D: Scalar>(&self, a: &SVector<D, N1>, b: &SVector<D, N2>) -> SVector<D, M>;
}

/// Value and the Jacobians with respect to both blocks of `f(a, b)`, at a
/// point of any scalar type `T` (two passes, one per block).
#[allow(clippy::type_complexity)]
pub fn jacobian2_nested<T: Scalar, const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<T, N1>,
    b: &SVector<T, N2>,
) -> (SVector<T, M>, SMatrix<T, M, N1>, SMatrix<T, M, N2>) {
    let (val, ja) = jacobian_nested(|ad| f.eval(ad, &lift(b)), a);
    let (_, jb) = jacobian_nested(|bd| f.eval(&lift(a), bd), b);
    (val, ja, jb)
}

/// Value, gradient and Hessian-vector product `(f, grad f, (d^2 f) v)` of a
/// scalar function at a point of any scalar type `T` (one pass).
pub fn hessian_vector_nested<T: Scalar, const N: usize>(
    f: impl Fn(&SVector<HyperDualSVec<T, N, 1>, N>) -> HyperDualSVec<T, N, 1>,
    x: &SVector<T, N>,
    v: &SVector<T, N>,
) -> (T, SVector<T, N>, SVector<T, N>) {
    let xd = SVector::from_fn(|i, _| {
        HyperDualSVec::new(
            x[i],
            Derivative::derivative_generic(Const::<N>, U1, i),
            Derivative::some(SMatrix::<T, 1, 1>::new(v[i])),
            Derivative::none(),
        )
    });
    let y = f(&xd);
    let g = y.eps1.unwrap_generic(Const::<N>, U1);
    let hv = y.eps1eps2.unwrap_generic(Const::<N>, U1);
    (y.re, g, hv)
}

/// For `f(a, b)` with Jacobian `J = df/da` (`M x N1`), the gradients with
/// respect to `a` and `b` of the contraction `sum_ij w_ij J_ij` (a second
/// derivative of `f`), at a point of any scalar type `T`. Also returns `J`.
/// Takes two hyper-dual passes (second derivatives in `(a, a)`, then in
/// `(b, a)`).
#[allow(clippy::type_complexity)]
pub fn contracted_jacobian_gradient<T: Scalar, const N1: usize, const N2: usize, const M: usize>(
    f: &impl BlockFn<N1, N2, M>,
    a: &SVector<T, N1>,
    b: &SVector<T, N2>,
    w: &SMatrix<T, M, N1>,
) -> (SMatrix<T, M, N1>, SVector<T, N1>, SVector<T, N2>) {
    let zero = T::from(0.0);
    let mut jac = SMatrix::<T, M, N1>::from_element(zero);
    let mut ga = SVector::<T, N1>::from_element(zero);
    let mut gb = SVector::<T, N2>::from_element(zero);
    // Pass 1: eps1 over a, eps2 over a.
    let ad = SVector::from_fn(|i, _| {
        HyperDualSVec::<T, N1, N1>::from_re(a[i])
            .derivative1(i)
            .derivative2(i)
    });
    let y = f.eval(&ad, &b.map(HyperDualSVec::from_re));
    for i in 0..M {
        let e2 = y[i].eps2.unwrap_generic(U1, Const::<N1>);
        let h = y[i].eps1eps2.unwrap_generic(Const::<N1>, Const::<N1>);
        for j in 0..N1 {
            jac[(i, j)] = e2[j];
            for k in 0..N1 {
                ga[k] += w[(i, j)] * h[(k, j)];
            }
        }
    }
    // Pass 2: eps1 over b, eps2 over a.
    let ad = SVector::from_fn(|i, _| HyperDualSVec::<T, N2, N1>::from_re(a[i]).derivative2(i));
    let bd = SVector::from_fn(|i, _| HyperDualSVec::<T, N2, N1>::from_re(b[i]).derivative1(i));
    let y = f.eval(&ad, &bd);
    for i in 0..M {
        let h = y[i].eps1eps2.unwrap_generic(Const::<N2>, Const::<N1>);
        for j in 0..N1 {
            for k in 0..N2 {
                gb[k] += w[(i, j)] * h[(k, j)];
            }
        }
    }
    (jac, ga, gb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Dual1, jacobian2};
    use nalgebra::{Vector2, Vector3};
    use num_dual::DualNum;

    fn f<D: Scalar>(x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
        let (s, c) = x[2].sin_cos();
        SVector::from([x[0] + u[0] * c, x[1] * u[1] + u[0] * s, (x[2] * u[1]).exp()])
    }

    struct F;
    impl BlockFn<3, 2, 3> for F {
        fn eval<D: Scalar>(&self, a: &SVector<D, 3>, b: &SVector<D, 2>) -> SVector<D, 3> {
            f(a, b)
        }
    }

    #[test]
    fn nested_and_chunked_jacobians_agree() {
        let x = Vector3::new(0.2, -1.0, 0.4);
        let u = Vector2::new(1.5, -0.3);
        let (v1, a1, b1) = jacobian2(
            |x: &SVector<Dual1, 3>, u: &SVector<Dual1, 2>| f(x, u),
            &x,
            &u,
        );
        let (v2, a2, b2) = jacobian2_nested(&F, &x, &u);
        assert_eq!(v1, v2);
        assert!((a1 - a2).amax() < 1e-15 && (b1 - b2).amax() < 1e-15);
        assert!((a1[(0, 2)] + 1.5 * 0.4f64.sin()).abs() < 1e-15);
        let (_, jx) = jacobian_nested(|x| f(x, &lift(&u)), &x);
        assert!((jx - a1).amax() < 1e-15);
        let (g0, g) = gradient_nested(|x| f(x, &lift(&u))[2], &x);
        assert!((g0 - (0.4f64 * -0.3).exp()).abs() < 1e-15);
        assert!((g[2] - (-0.3) * (0.4f64 * -0.3).exp()).abs() < 1e-15);
    }

    #[test]
    fn hessian_vector_and_contraction_match_closed_forms() {
        // g(x) = x0^2 x1 + sin(x2): H = [[2x1, 2x0, 0], [2x0, 0, 0], [0, 0, -sin x2]].
        let x = Vector3::new(0.7, -1.2, 0.4);
        let v = Vector3::new(0.3, 2.0, -1.0);
        let (g0, g, hv) = hessian_vector_nested(|x| x[0] * x[0] * x[1] + x[2].sin(), &x, &v);
        assert!((g0 - (0.49 * -1.2 + 0.4f64.sin())).abs() < 1e-15);
        assert!((g[0] - 2.0 * 0.7 * -1.2).abs() < 1e-15);
        let h = nalgebra::Matrix3::new(
            2.0 * -1.2,
            1.4,
            0.0,
            1.4,
            0.0,
            0.0,
            0.0,
            0.0,
            -(0.4f64.sin()),
        );
        assert!((hv - h * v).amax() < 1e-14);
        // Contraction of f's x-Jacobian with w, differentiated: compare with FD.
        let u = Vector2::new(1.5, -0.3);
        let w = SMatrix::<f64, 3, 3>::from_fn(|i, j| (i + 2 * j) as f64 * 0.1 - 0.2);
        let (jac, ga, gb) = contracted_jacobian_gradient(&F, &x, &u, &w);
        let contr = |x: &SVector<f64, 3>, u: &SVector<f64, 2>| {
            let (_, jx) = jacobian_nested(|xx| f(xx, &lift(u)), x);
            (jx.component_mul(&w)).sum()
        };
        let (_, j0) = jacobian_nested(|xx| f(xx, &lift(&u)), &x);
        assert!((jac - j0).amax() < 1e-15);
        let h = 1e-6;
        for k in 0..3 {
            let mut xp = x;
            xp[k] += h;
            let mut xm = x;
            xm[k] -= h;
            assert!(((contr(&xp, &u) - contr(&xm, &u)) / (2.0 * h) - ga[k]).abs() < 1e-8);
        }
        for k in 0..2 {
            let mut up = u;
            up[k] += h;
            let mut um = u;
            um[k] -= h;
            assert!(((contr(&x, &up) - contr(&x, &um)) / (2.0 * h) - gb[k]).abs() < 1e-8);
        }
    }

    #[test]
    fn nested_inside_a_dual_gives_second_derivatives() {
        // d/dx2 of (dA/dx)[0,2] = d/dx2 (-u0 sin x2) = -u0 cos x2.
        let x = Vector3::new(0.2, -1.0, 0.4);
        let u = Vector2::new(1.5, -0.3);
        let (_, a, _) = jacobian2(
            |xd: &SVector<Dual1, 3>, ud: &SVector<Dual1, 2>| {
                let (_, a) = jacobian_nested(|xx| f(xx, &lift(ud)), xd);
                SVector::from([a[(0, 2)]])
            },
            &x,
            &u,
        );
        assert!((a[(0, 2)] + 1.5 * 0.4f64.cos()).abs() < 1e-15);
    }
}
