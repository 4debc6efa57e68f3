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
        for (i, o) in out.iter_mut().enumerate() {
            let mut acc = 0.0;
            for q in self.ptr[i]..self.ptr[i + 1] {
                // SAFETY: `q < ptr[nrows] = col.len() = val.len()` (checked
                // in `new` and above) and `col[q] < ncols = v.len()`.
                unsafe {
                    acc += *val.get_unchecked(q) * *v.get_unchecked(*self.col.get_unchecked(q));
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
        for (i, &vi) in v.iter().enumerate() {
            for q in self.ptr[i]..self.ptr[i + 1] {
                // SAFETY: as in `mul`, with `out.len() = ncols`.
                unsafe {
                    *out.get_unchecked_mut(*self.col.get_unchecked(q)) +=
                        *val.get_unchecked(q) * vi;
                }
            }
        }
    }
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
