//! Small dense products for the covariance recursion, written out for any
//! [`Scalar`].
//!
//! nalgebra's generic product computes every entry as `alpha * a * b` plus
//! a scaled accumulator, which for dual numbers (where each multiplication
//! carries all derivative lanes) costs about twice the plain sum of
//! products. The symmetric results here are built from their lower
//! triangle and mirrored, so they are exactly symmetric without a
//! symmetrising pass.

use nalgebra::{SMatrix, SVector};
use tlqg_ad::Scalar;

/// `a b`.
#[inline]
pub(crate) fn mul<D: Scalar, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<D, R, K>,
    b: &SMatrix<D, K, C>,
) -> SMatrix<D, R, C> {
    SMatrix::from_fn(|i, j| {
        let mut acc = a[(i, 0)] * b[(0, j)];
        for k in 1..K {
            acc += a[(i, k)] * b[(k, j)];
        }
        acc
    })
}

/// `p v` for a symmetric (or any square) `p`.
#[inline]
pub(crate) fn mul_vec<D: Scalar, const N: usize>(
    p: &SMatrix<D, N, N>,
    v: &SVector<D, N>,
) -> SVector<D, N> {
    mul(p, v)
}

/// Mirrors the lower triangle of `m` into the upper one.
#[inline]
fn mirror<D: Scalar, const N: usize>(m: &mut SMatrix<D, N, N>) {
    for j in 0..N {
        for i in j + 1..N {
            m[(j, i)] = m[(i, j)];
        }
    }
}

/// `a p a^T` for a symmetric `p` (exactly symmetric).
#[inline]
pub(crate) fn sandwich<D: Scalar, const N: usize>(
    a: &SMatrix<D, N, N>,
    p: &SMatrix<D, N, N>,
) -> SMatrix<D, N, N> {
    let t = mul(a, p);
    let mut out = SMatrix::<D, N, N>::from_element(D::from(0.0));
    for j in 0..N {
        for i in j..N {
            let mut acc = t[(i, 0)] * a[(j, 0)];
            for k in 1..N {
                acc += t[(i, k)] * a[(j, k)];
            }
            out[(i, j)] = acc;
        }
    }
    mirror(&mut out);
    out
}

/// `a^T p a` for a symmetric `p` (exactly symmetric).
#[inline]
pub(crate) fn sandwich_t<D: Scalar, const N: usize>(
    a: &SMatrix<D, N, N>,
    p: &SMatrix<D, N, N>,
) -> SMatrix<D, N, N> {
    sandwich(&a.transpose(), p)
}

/// `p += alpha (u v^T + v u^T) / 2` over the lower triangle, mirrored: for
/// `u = v` a symmetric rank-one update `alpha u u^T`.
#[inline]
pub(crate) fn sym_rank2<D: Scalar, const N: usize>(
    p: &mut SMatrix<D, N, N>,
    alpha: f64,
    u: &SVector<D, N>,
    v: &SVector<D, N>,
) {
    for j in 0..N {
        for i in j..N {
            p[(i, j)] += if i == j {
                u[i] * v[i] * alpha
            } else {
                (u[i] * v[j] + v[i] * u[j]) * (0.5 * alpha)
            };
        }
    }
    mirror(p);
}

/// `p += alpha u v^T` for `v` a multiple of `u` (so `u v^T` is symmetric):
/// [`sym_rank2`] with one product per entry, over the lower triangle,
/// mirrored.
#[inline]
pub(crate) fn sym_rank1<D: Scalar, const N: usize>(
    p: &mut SMatrix<D, N, N>,
    alpha: f64,
    u: &SVector<D, N>,
    v: &SVector<D, N>,
) {
    for j in 0..N {
        for i in j..N {
            p[(i, j)] += u[i] * v[j] * alpha;
        }
    }
    mirror(p);
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn products_match_nalgebra() {
        let a = Matrix3::new(1.0, -2.0, 0.5, 0.3, 4.0, -1.0, 2.0, 0.1, 3.0);
        let p = Matrix3::new(2.0, 0.4, -0.3, 0.4, 1.5, 0.2, -0.3, 0.2, 3.0);
        let u = Vector3::new(0.7, -1.1, 0.4);
        let v = Vector3::new(-0.2, 0.9, 1.3);
        let close = |x: &Matrix3<f64>, y: &Matrix3<f64>| (x - y).amax() < 1e-14;
        assert!(close(&mul(&a, &p), &(a * p)));
        assert!((mul_vec(&p, &u) - p * u).amax() < 1e-14);
        assert!(close(&sandwich(&a, &p), &(a * p * a.transpose())));
        assert!(close(&sandwich_t(&a, &p), &(a.transpose() * p * a)));
        let mut q = p;
        sym_rank2(&mut q, -0.5, &u, &v);
        assert!(close(
            &q,
            &(p - (u * v.transpose() + v * u.transpose()) * 0.25)
        ));
        let mut r = p;
        sym_rank1(&mut r, -1.0, &u, &(u * 2.0));
        assert!(close(&r, &(p - u * u.transpose() * 2.0)));
        assert_eq!(q, q.transpose());
        assert_eq!(r, r.transpose());
    }
}
