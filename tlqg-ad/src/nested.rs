//! Jacobians taken inside functions that are themselves being differentiated.
//!
//! These use one scalar [`Dual`] direction per pass over a base scalar `T`
//! that may itself be a dual number: the values stay small (two copies of
//! `T`), which matters when `T` already carries many derivatives.

use crate::Scalar;
use nalgebra::{SMatrix, SVector};
use num_dual::{Dual, HyperDual};

#[inline]
fn seeded<T: Scalar, const N: usize>(x: &SVector<T, N>, dir: Option<usize>) -> SVector<Dual<T>, N> {
    SVector::from_fn(|i, _| {
        if Some(i) == dir {
            Dual::new(x[i], T::from(1.0))
        } else {
            Dual::new(x[i], T::from(0.0))
        }
    })
}

/// Value and gradient of a scalar function at a point of any scalar type `T`
/// (`N` passes; also for `N = 0`).
pub fn gradient_nested<T: Scalar, const N: usize>(
    f: impl Fn(&SVector<Dual<T>, N>) -> Dual<T>,
    x: &SVector<T, N>,
) -> (T, SVector<T, N>) {
    let mut g = SVector::<T, N>::from_element(T::from(0.0));
    if N == 0 {
        return (f(&seeded(x, None)).re, g);
    }
    let mut val = T::from(0.0);
    for j in 0..N {
        let y = f(&seeded(x, Some(j)));
        val = y.re;
        g[j] = y.eps;
    }
    (val, g)
}

/// Value and Jacobian of a vector function at a point of any scalar type `T`.
pub fn jacobian_nested<T: Scalar, const N: usize, const M: usize>(
    f: impl Fn(&SVector<Dual<T>, N>) -> SVector<Dual<T>, M>,
    x: &SVector<T, N>,
) -> (SVector<T, M>, SMatrix<T, M, N>) {
    let mut jac = SMatrix::<T, M, N>::from_element(T::from(0.0));
    let mut val = SVector::<T, M>::from_element(T::from(0.0));
    if N == 0 {
        let y = f(&seeded(x, None));
        return (y.map(|v| v.re), jac);
    }
    for j in 0..N {
        let y = f(&seeded(x, Some(j)));
        for i in 0..M {
            val[i] = y[i].re;
            jac[(i, j)] = y[i].eps;
        }
    }
    (val, jac)
}

/// Value and the Jacobians with respect to both blocks of `f(a, b)`, at a
/// point of any scalar type `T` (`N1 + N2` passes).
#[allow(clippy::type_complexity)]
pub fn jacobian2_nested<T: Scalar, const N1: usize, const N2: usize, const M: usize>(
    f: impl Fn(&SVector<Dual<T>, N1>, &SVector<Dual<T>, N2>) -> SVector<Dual<T>, M>,
    a: &SVector<T, N1>,
    b: &SVector<T, N2>,
) -> (SVector<T, M>, SMatrix<T, M, N1>, SMatrix<T, M, N2>) {
    let zero = T::from(0.0);
    let mut ja = SMatrix::<T, M, N1>::from_element(zero);
    let mut jb = SMatrix::<T, M, N2>::from_element(zero);
    let y = f(&seeded(a, None), &seeded(b, None));
    let val = y.map(|v| v.re);
    for j in 0..N1 {
        let y = f(&seeded(a, Some(j)), &seeded(b, None));
        for i in 0..M {
            ja[(i, j)] = y[i].eps;
        }
    }
    for j in 0..N2 {
        let y = f(&seeded(a, None), &seeded(b, Some(j)));
        for i in 0..M {
            jb[(i, j)] = y[i].eps;
        }
    }
    (val, ja, jb)
}

/// Value, gradient and Hessian-vector product `(f, grad f, (d^2 f) v)` of a
/// scalar function at a point of any scalar type `T` (`N` hyper-dual passes).
pub fn hessian_vector_nested<T: Scalar, const N: usize>(
    f: impl Fn(&SVector<HyperDual<T>, N>) -> HyperDual<T>,
    x: &SVector<T, N>,
    v: &SVector<T, N>,
) -> (T, SVector<T, N>, SVector<T, N>) {
    let zero = T::from(0.0);
    let mut g = SVector::<T, N>::from_element(zero);
    let mut hv = SVector::<T, N>::from_element(zero);
    let mut val = zero;
    for k in 0..N {
        let xd = SVector::from_fn(|i, _| {
            HyperDual::new(x[i], if i == k { T::from(1.0) } else { zero }, v[i], zero)
        });
        let y = f(&xd);
        val = y.re;
        g[k] = y.eps1;
        hv[k] = y.eps1eps2;
    }
    (val, g, hv)
}

/// For `f(a, b)` with Jacobian `J = df/da` (`M x N1`), the gradients with
/// respect to `a` and `b` of the contraction `sum_ij w_ij J_ij` (a second
/// derivative of `f`), at a point of any scalar type `T`. Also returns `J`.
/// Takes `N1 (N1 + N2)` hyper-dual passes.
#[allow(clippy::type_complexity)]
pub fn contracted_jacobian_gradient<T: Scalar, const N1: usize, const N2: usize, const M: usize>(
    f: impl Fn(&SVector<HyperDual<T>, N1>, &SVector<HyperDual<T>, N2>) -> SVector<HyperDual<T>, M>,
    a: &SVector<T, N1>,
    b: &SVector<T, N2>,
    w: &SMatrix<T, M, N1>,
) -> (SMatrix<T, M, N1>, SVector<T, N1>, SVector<T, N2>) {
    let zero = T::from(0.0);
    let one = T::from(1.0);
    let mut jac = SMatrix::<T, M, N1>::from_element(zero);
    let mut ga = SVector::<T, N1>::from_element(zero);
    let mut gb = SVector::<T, N2>::from_element(zero);
    for j in 0..N1 {
        for k in 0..N1 + N2 {
            let ad = SVector::from_fn(|i, _| {
                HyperDual::new(
                    a[i],
                    if i == k { one } else { zero },
                    if i == j { one } else { zero },
                    zero,
                )
            });
            let bd = SVector::from_fn(|i, _| {
                HyperDual::new(b[i], if N1 + i == k { one } else { zero }, zero, zero)
            });
            let y = f(&ad, &bd);
            let mut acc = zero;
            for i in 0..M {
                acc += w[(i, j)] * y[i].eps1eps2;
                if k == 0 {
                    jac[(i, j)] = y[i].eps2;
                }
            }
            if k < N1 {
                ga[k] += acc;
            } else {
                gb[k - N1] += acc;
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

    #[test]
    fn nested_and_chunked_jacobians_agree() {
        let x = Vector3::new(0.2, -1.0, 0.4);
        let u = Vector2::new(1.5, -0.3);
        let (v1, a1, b1) = jacobian2(
            |x: &SVector<Dual1, 3>, u: &SVector<Dual1, 2>| f(x, u),
            &x,
            &u,
        );
        let (v2, a2, b2) = jacobian2_nested(f, &x, &u);
        assert_eq!(v1, v2);
        assert!((a1 - a2).amax() < 1e-15 && (b1 - b2).amax() < 1e-15);
        assert!((a1[(0, 2)] + 1.5 * 0.4f64.sin()).abs() < 1e-15);
        let (_, jx) = jacobian_nested(|x| f(x, &u.map(Dual::from_re)), &x);
        assert!((jx - a1).amax() < 1e-15);
        let (g0, g) = gradient_nested(|x| f(x, &u.map(Dual::from_re))[2], &x);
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
        let (jac, ga, gb) = contracted_jacobian_gradient(f, &x, &u, &w);
        let contr = |x: &SVector<f64, 3>, u: &SVector<f64, 2>| {
            let (_, jx) = jacobian_nested(|xx| f(xx, &u.map(Dual::from_re)), x);
            (jx.component_mul(&w)).sum()
        };
        let (_, j0) = jacobian_nested(|xx| f(xx, &u.map(Dual::from_re)), &x);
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
                let (_, a) = jacobian_nested(|xx| f(xx, &ud.map(Dual::from_re)), xd);
                SVector::from([a[(0, 2)]])
            },
            &x,
            &u,
        );
        assert!((a[(0, 2)] + 1.5 * 0.4f64.cos()).abs() < 1e-15);
    }
}
