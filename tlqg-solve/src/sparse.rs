//! Row-wise sparse matrix-vector products for a fixed pattern, with the
//! index checks done once when the pattern is built (the interior point
//! multiplies by the same rows of `A` and by `P` several times per
//! iteration).

/// A row-wise (CSR) sparsity pattern whose column indices are known to be
/// below `ncols`.
#[derive(Clone, Debug)]
pub(crate) struct RowPattern {
    ptr: Vec<usize>,
    col: Vec<usize>,
    ncols: usize,
}

impl RowPattern {
    /// The pattern with row `i`'s entries at `ptr[i]..ptr[i + 1]` of `col`.
    ///
    /// # Panics
    /// If `ptr` is not non-decreasing from 0 to `col.len()` or a column is
    /// not below `ncols` (a programming error in the caller).
    pub(crate) fn new(ptr: Vec<usize>, col: Vec<usize>, ncols: usize) -> Self {
        assert!(
            ptr.first() == Some(&0)
                && ptr.last() == Some(&col.len())
                && ptr.windows(2).all(|w| w[0] <= w[1]),
            "RowPattern: malformed row pointers"
        );
        assert!(
            col.iter().all(|&c| c < ncols),
            "RowPattern: column index out of range"
        );
        Self { ptr, col, ncols }
    }

    /// Number of rows.
    pub(crate) fn nrows(&self) -> usize {
        self.ptr.len() - 1
    }

    /// Number of entries.
    pub(crate) fn nnz(&self) -> usize {
        self.col.len()
    }

    /// Row pointers.
    pub(crate) fn ptr(&self) -> &[usize] {
        &self.ptr
    }

    /// `out = R v` for the values `val` (one per entry).
    ///
    /// # Panics
    /// If a length does not match the pattern.
    pub(crate) fn mul(&self, val: &[f64], v: &[f64], out: &mut [f64]) {
        assert!(val.len() == self.nnz() && v.len() == self.ncols && out.len() == self.nrows());
        for (o, w) in out.iter_mut().zip(self.ptr.windows(2)) {
            let (vals, cols) = (&val[w[0]..w[1]], &self.col[w[0]..w[1]]);
            // Four entries per step, summed in the same order as one at a
            // time (the same result, with less loop overhead).
            let mut acc = 0.0;
            let (vq, vr) = vals.as_chunks::<4>();
            let (cq, cr) = cols.as_chunks::<4>();
            for (a, c) in vq.iter().zip(cq) {
                // SAFETY: every column index is below `ncols = v.len()`
                // (checked in `new` and above).
                unsafe {
                    acc += a[0] * *v.get_unchecked(c[0]);
                    acc += a[1] * *v.get_unchecked(c[1]);
                    acc += a[2] * *v.get_unchecked(c[2]);
                    acc += a[3] * *v.get_unchecked(c[3]);
                }
            }
            for (a, &c) in vr.iter().zip(cr) {
                // SAFETY: as above.
                unsafe {
                    acc += a * *v.get_unchecked(c);
                }
            }
            *o = acc;
        }
    }

    /// `out += R^T v` for the values `val`.
    ///
    /// # Panics
    /// If a length does not match the pattern.
    pub(crate) fn t_mul_add(&self, val: &[f64], v: &[f64], out: &mut [f64]) {
        assert!(val.len() == self.nnz() && v.len() == self.nrows() && out.len() == self.ncols);
        for (&vi, w) in v.iter().zip(self.ptr.windows(2)) {
            let (vals, cols) = (&val[w[0]..w[1]], &self.col[w[0]..w[1]]);
            for (&a, &c) in vals.iter().zip(cols) {
                // SAFETY: as in `mul`, with `out.len() = ncols`.
                unsafe {
                    *out.get_unchecked_mut(c) += a * vi;
                }
            }
        }
    }
}

/// Bucket pointers of `keys` (each below `n`): `ptr[k]..ptr[k + 1]` is
/// where key `k`'s entries go when laid out by key, in order of arrival.
pub(crate) fn starts(n: usize, keys: impl IntoIterator<Item = usize>) -> Vec<usize> {
    let mut ptr = vec![0usize; n + 1];
    for k in keys {
        ptr[k + 1] += 1;
    }
    for k in 0..n {
        ptr[k + 1] += ptr[k];
    }
    ptr
}

#[cfg(test)]
mod tests {
    use super::RowPattern;

    #[test]
    fn products_match_the_dense_matrix() {
        // [1 0 2; 0 3 0] row-wise.
        let r = RowPattern::new(vec![0, 2, 3], vec![0, 2, 1], 3);
        let val = [1.0, 2.0, 3.0];
        let mut out = [0.0; 2];
        r.mul(&val, &[1.0, -1.0, 0.5], &mut out);
        assert_eq!(out, [2.0, -3.0]);
        let mut t = [1.0; 3];
        r.t_mul_add(&val, &[2.0, -1.0], &mut t);
        assert_eq!(t, [3.0, -2.0, 5.0]);
    }

    #[test]
    #[should_panic(expected = "column index out of range")]
    fn rejects_columns_out_of_range() {
        RowPattern::new(vec![0, 1], vec![3], 3);
    }
}
