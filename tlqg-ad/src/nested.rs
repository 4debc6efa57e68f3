//! Jacobians taken inside functions that are themselves being differentiated.
//!
//! These use one scalar [`Dual`] direction per pass over a base scalar `T`
//! that may itself be a dual number: the values stay small (two copies of
//! `T`), which matters when `T` already carries many derivatives.

use crate::Scalar;
use nalgebra::{SMatrix, SVector};
use num_dual::Dual;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Dual1, jacobian2};
    use nalgebra::{Vector2, Vector3};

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
