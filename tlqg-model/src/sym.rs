//! Symmetric matrices in packed storage (`n (n + 1) / 2` entries).
//!
//! The packed order is the lower triangle column by column:
//! `(0,0), (1,0), .., (n-1,0), (1,1), (2,1), ..`. A packed entry off the
//! diagonal stands for both `(i, j)` and `(j, i)`.

use nalgebra::SMatrix;
use tlqg_ad::Scalar;

/// Number of packed entries of an `n x n` symmetric matrix.
#[inline]
pub const fn sym_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Packed index of entry `(i, j)` (either order) of an `n x n` symmetric matrix.
#[inline]
pub const fn sym_index(n: usize, i: usize, j: usize) -> usize {
    let (r, c) = if i >= j { (i, j) } else { (j, i) };
    c * n - c * (c + 1) / 2 + r
}

/// The entry `(i, j)`, `i >= j`, at packed index `k` of an `n x n`
/// symmetric matrix (the inverse of [`sym_index`]).
pub const fn sym_entry(n: usize, k: usize) -> (usize, usize) {
    let (mut c, mut k) = (0, k);
    while c < n && k >= n - c {
        k -= n - c;
        c += 1;
    }
    (c + k, c)
}

/// Writes the lower triangle of `p` into `out` (length `sym_len(N)`).
///
/// # Panics
/// If `out` has the wrong length.
#[track_caller]
pub fn pack<D: Scalar, const N: usize>(p: &SMatrix<D, N, N>, out: &mut [D]) {
    assert_eq!(out.len(), sym_len(N), "packed buffer has the wrong length");
    let mut k = 0;
    for j in 0..N {
        for i in j..N {
            out[k] = p[(i, j)];
            k += 1;
        }
    }
}

/// The symmetric matrix whose lower triangle is packed in `v`.
///
/// # Panics
/// If `v` has the wrong length.
#[track_caller]
pub fn unpack<D: Scalar, const N: usize>(v: &[D]) -> SMatrix<D, N, N> {
    assert_eq!(v.len(), sym_len(N), "packed buffer has the wrong length");
    SMatrix::from_fn(|i, j| v[sym_index(N, i, j)])
}

/// `(P + P^T) / 2`.
#[inline]
pub fn symmetrize<D: Scalar, const N: usize>(p: &SMatrix<D, N, N>) -> SMatrix<D, N, N> {
    SMatrix::from_fn(|i, j| (p[(i, j)] + p[(j, i)]) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn pack_unpack_round_trip_and_index() {
        let p = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 5.0, 3.0, 5.0, 6.0);
        let mut v = [0.0; 6];
        pack(&p, &mut v);
        assert_eq!(v, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(unpack::<f64, 3>(&v), p);
        assert_eq!(sym_index(3, 2, 1), 4);
        assert_eq!(sym_index(3, 1, 2), 4);
        assert_eq!(sym_len(4), 10);
        for k in 0..sym_len(5) {
            let (i, j) = sym_entry(5, k);
            assert!(i >= j && i < 5);
            assert_eq!(sym_index(5, i, j), k);
        }
    }
}
