//! A sparse `L D L^T` factorisation for a fixed pattern: the symbolic work
//! (elimination tree, the pattern of every row of `L` and where each entry
//! goes) is done once, so a numeric factorisation is only its
//! floating-point work, with no allocation.
//!
//! Up-looking (row by row, as in QDLDL), for symmetric quasi-definite
//! matrices given by their upper triangle in CSC form, already in the
//! elimination order. Pivots of the wrong sign or too small are replaced
//! (dynamic regularisation), as interior-point KKT systems need.
//!
//! A factorisation after a successful one recomputes only the rows of `L`
//! that can change: those whose column of the matrix changed, and their
//! ancestors in the elimination tree (row `k` of `L` depends only on
//! column `k` and on the rows of its pattern, all descendants of `k`).
//! The other rows would be recomputed from the same numbers by the same
//! operations, so the factor is the same, bit for bit, as a full
//! factorisation's. (The interior point's active-set step changes only a
//! few cone blocks between its Newton iterations: on paper-car at K = 40,
//! 43 of its factorisations recompute 10 of 841 rows.)

/// The symbolic and numeric factor.
#[derive(Clone, Debug)]
pub(crate) struct Ldl {
    n: usize,
    /// The matrix's pattern (upper triangle, CSC; each column ends with
    /// its diagonal).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// `L` (strictly lower, unit diagonal implied) in CSC.
    lp: Vec<usize>,
    li: Vec<usize>,
    lx: Vec<f64>,
    /// The same values row by row (`lrow[q]` is row `k`'s entry in column
    /// `rcol[q]`), for the forward solve.
    lrow: Vec<f64>,
    d: Vec<f64>,
    /// `1 / d`, so that each entry of `L` costs a multiplication.
    dinv: Vec<f64>,
    /// Row `k`'s pattern in `L` (ascending columns) and the index in `lx`
    /// of each of its entries.
    rp: Vec<usize>,
    rcol: Vec<usize>,
    rpos: Vec<usize>,
    /// Dense work vector.
    y: Vec<f64>,
    /// The elimination tree (`parent[k]`, `NONE` at a root).
    parent: Vec<usize>,
    /// The values, signs and pivot thresholds of the last successful
    /// factorisation (`last` is `None` before one or after a failure).
    last: Option<Last>,
    /// Per row: whether it must be recomputed, and whether its pivot was
    /// replaced.
    stale: Vec<bool>,
    fixed_row: Vec<bool>,
}

/// What a factorisation was computed from (see [`Ldl::factor`]).
#[derive(Clone, Debug)]
struct Last {
    vals: Vec<f64>,
    signs: Vec<i8>,
    delta: f64,
    eps: f64,
}

/// No parent in the elimination tree.
const NONE: usize = usize::MAX;

impl Ldl {
    /// Symbolic analysis of the upper-triangular CSC pattern (`col_ptr`,
    /// `row_idx`, rows sorted within each column, diagonal present).
    ///
    /// # Panics
    /// If the pattern is not such (a column that does not end with its
    /// diagonal, a row index out of range).
    pub(crate) fn new(n: usize, col_ptr: &[usize], row_idx: &[usize]) -> Self {
        // Elimination tree and the pattern of each row of L.
        let mut parent = vec![NONE; n];
        let mut mark = vec![NONE; n];
        let mut rp = vec![0usize; n + 1];
        let mut rcol: Vec<usize> = Vec::new();
        let mut count = vec![0usize; n];
        assert_eq!(col_ptr.len(), n + 1, "Ldl::new: column pointers");
        for k in 0..n {
            let (c0, c1) = (col_ptr[k], col_ptr[k + 1]);
            assert!(
                c0 < c1 && c1 <= row_idx.len() && row_idx[c1 - 1] == k,
                "Ldl::new: column {k} does not end with its diagonal"
            );
            assert!(
                row_idx[c0..c1 - 1].iter().all(|&i| i < k),
                "Ldl::new: column {k} has an entry below the diagonal"
            );
            mark[k] = k;
            let start = rcol.len();
            for &i0 in &row_idx[c0..c1] {
                let mut i = i0;
                if i >= k {
                    continue;
                }
                while mark[i] != k {
                    if parent[i] == NONE {
                        parent[i] = k;
                    }
                    mark[i] = k;
                    rcol.push(i);
                    count[i] += 1;
                    i = parent[i];
                }
            }
            rcol[start..].sort_unstable();
            rp[k + 1] = rcol.len();
        }
        let mut lp = vec![0usize; n + 1];
        for i in 0..n {
            lp[i + 1] = lp[i] + count[i];
        }
        // Column i's entries are filled in increasing row order.
        let mut next = lp.clone();
        let mut li = vec![0usize; lp[n]];
        let mut rpos = vec![0usize; rcol.len()];
        for k in 0..n {
            for q in rp[k]..rp[k + 1] {
                let i = rcol[q];
                rpos[q] = next[i];
                li[next[i]] = k;
                next[i] += 1;
            }
        }
        Self {
            n,
            col_ptr: col_ptr.to_vec(),
            row_idx: row_idx.to_vec(),
            lx: vec![0.0; lp[n]],
            lrow: vec![0.0; rcol.len()],
            lp,
            li,
            d: vec![0.0; n],
            dinv: vec![0.0; n],
            rp,
            rcol,
            rpos,
            y: vec![0.0; n],
            parent,
            last: None,
            stale: vec![true; n],
            fixed_row: vec![false; n],
        }
    }

    /// Entries of `L` (strictly lower).
    pub(crate) fn nnz_l(&self) -> usize {
        self.lp[self.n]
    }

    /// Multiply-adds of a numeric factorisation (the sum of the squared
    /// column counts of `L`).
    pub(crate) fn multiply_adds(&self) -> f64 {
        self.lp
            .windows(2)
            .map(|w| ((w[1] - w[0]) as f64).powi(2))
            .sum()
    }

    /// Numeric factorisation of the matrix with values `vals` (in the
    /// pattern given to [`Ldl::new`]). A pivot `d_k` with
    /// `signs[k] * d_k < eps` becomes `signs[k] * delta`; returns how many
    /// did, or an error if a pivot is not finite.
    ///
    /// # Panics
    /// If `vals` does not have one value per entry of the pattern.
    pub(crate) fn factor(
        &mut self,
        vals: &[f64],
        signs: &[i8],
        delta: f64,
        eps: f64,
    ) -> Result<usize, String> {
        assert_eq!(
            vals.len(),
            self.row_idx.len(),
            "Ldl::factor: values of the wrong length"
        );
        assert_eq!(
            signs.len(),
            self.n,
            "Ldl::factor: signs of the wrong length"
        );
        let partial = self.mark_stale(vals, signs, delta, eps);
        // Forget the last factorisation until this one succeeds (an error
        // leaves the rows partly recomputed).
        let mut last = self.last.take().unwrap_or_else(|| Last {
            vals: Vec::new(),
            signs: Vec::new(),
            delta,
            eps,
        });
        let Self {
            n,
            col_ptr,
            row_idx,
            lp,
            li,
            lx,
            lrow,
            d,
            dinv,
            rp,
            rcol,
            rpos,
            y,
            stale,
            fixed_row,
            ..
        } = self;
        // (As slices: their pointers then stay in registers through the
        // loop instead of being reloaded from the vectors.)
        let (col_ptr, row_idx, lp, li, rp, rcol, rpos) = (
            &col_ptr[..],
            &row_idx[..],
            &lp[..],
            &li[..],
            &rp[..],
            &rcol[..],
            &rpos[..],
        );
        let (lx, lrow, d, dinv, y, stale, fixed_row) = (
            &mut lx[..],
            &mut lrow[..],
            &mut d[..],
            &mut dinv[..],
            &mut y[..],
            &stale[..],
            &mut fixed_row[..],
        );
        for k in 0..*n {
            if !stale[k] {
                continue;
            }
            // Column k: entries above the diagonal, then the diagonal
            // (checked in `new`).
            let (c0, c1) = (col_ptr[k], col_ptr[k + 1] - 1);
            let mut dk = vals[c1];
            for (&i, &v) in row_idx[c0..c1].iter().zip(&vals[c0..c1]) {
                // SAFETY: `new` checked `i < k < n = y.len()`.
                unsafe {
                    *y.get_unchecked_mut(i) = v;
                }
            }
            let (q0, q1) = (rp[k], rp[k + 1]);
            for ((&i, &end), lr) in rcol[q0..q1]
                .iter()
                .zip(&rpos[q0..q1])
                .zip(&mut lrow[q0..q1])
            {
                // SAFETY: `Ldl::new` builds `rcol` with column indices
                // `i < k < n` (`y`, `lp`, `dinv` have at least `n` entries)
                // and `rpos` with positions `end < lx.len()`.
                let (yi, lo, di) = unsafe {
                    let yi = *y.get_unchecked(i);
                    *y.get_unchecked_mut(i) = 0.0;
                    (yi, *lp.get_unchecked(i), *dinv.get_unchecked(i))
                };
                // Four entries at a time (the updates hit distinct rows, so
                // the result is the same as one at a time).
                let mut q = lo;
                while q + 4 <= end {
                    // SAFETY: as below, for `q..q + 4 <= end`.
                    unsafe {
                        let r = [
                            *li.get_unchecked(q),
                            *li.get_unchecked(q + 1),
                            *li.get_unchecked(q + 2),
                            *li.get_unchecked(q + 3),
                        ];
                        for (o, &r) in r.iter().enumerate() {
                            *y.get_unchecked_mut(r) -= *lx.get_unchecked(q + o) * yi;
                        }
                    }
                    q += 4;
                }
                for q in q..end {
                    // SAFETY: `Ldl::new` builds `li` with every entry a row
                    // index below `n = y.len()`, and `lo <= end < lx.len() =
                    // li.len()` (`end` is a position in column `i`).
                    unsafe {
                        let r = *li.get_unchecked(q);
                        *y.get_unchecked_mut(r) -= *lx.get_unchecked(q) * yi;
                    }
                }
                let lki = yi * di;
                // SAFETY: as above.
                unsafe {
                    *lx.get_unchecked_mut(end) = lki;
                }
                *lr = lki;
                dk -= yi * lki;
            }
            let s = f64::from(signs[k]);
            if !dk.is_finite() {
                return Err(format!("pivot {k} is not finite"));
            }
            fixed_row[k] = s * dk < eps;
            if fixed_row[k] {
                dk = s * delta;
            }
            d[k] = dk;
            dinv[k] = 1.0 / dk;
        }
        if !partial {
            // (`mark_stale` updated the values it found changed.)
            last.vals.clear();
            last.vals.extend_from_slice(vals);
            last.signs.clear();
            last.signs.extend_from_slice(signs);
            (last.delta, last.eps) = (delta, eps);
        }
        self.last = Some(last);
        Ok(self.fixed_row.iter().filter(|&&f| f).count())
    }

    /// Marks in `stale` the rows a factorisation of `vals` must recompute:
    /// all of them (returning `false`) if there was no last factorisation
    /// or it had other signs or thresholds; otherwise (returning `true`)
    /// the rows whose column changed (a NaN counts as a change) and their
    /// ancestors, with the changed values copied into the last
    /// factorisation's.
    fn mark_stale(&mut self, vals: &[f64], signs: &[i8], delta: f64, eps: f64) -> bool {
        let Some(last) = self
            .last
            .as_mut()
            .filter(|l| l.signs == signs && l.delta == delta && l.eps == eps)
        else {
            self.stale.fill(true);
            return false;
        };
        // (Compared bitwise, so that a NaN counts as a change.)
        for (k, st) in self.stale.iter_mut().enumerate() {
            let r = self.col_ptr[k]..self.col_ptr[k + 1];
            let mut changed = false;
            for (&a, b) in vals[r.clone()].iter().zip(&mut last.vals[r]) {
                if a.to_bits() != b.to_bits() {
                    *b = a;
                    changed = true;
                }
            }
            *st = changed;
        }
        // Ancestors, in increasing order (a parent comes after its child,
        // so every marked row's path is walked from the lowest one up).
        for k in 0..self.n {
            if self.stale[k] {
                let mut i = self.parent[k];
                while i != NONE && !self.stale[i] {
                    self.stale[i] = true;
                    i = self.parent[i];
                }
            }
        }
        true
    }

    /// Solves `L D L^T x = b` in place.
    ///
    /// # Panics
    /// If `b`'s length is not the matrix dimension.
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let n = self.n;
        // Every row index in `li` is below `n` (by construction in `new`),
        // so this check makes the unchecked accesses below sound.
        assert_eq!(
            b.len(),
            n,
            "Ldl::solve: right-hand side of the wrong length"
        );
        // Forward, row by row: each row's products are subtracted in
        // ascending column order, as a column-by-column sweep would, but
        // into one accumulator instead of stores to scattered rows.
        for k in 0..n {
            let (lo, hi) = (self.rp[k], self.rp[k + 1]);
            let mut acc = b[k];
            for q in lo..hi {
                // SAFETY: see `solve`'s assertion; `Ldl::new` builds `rcol`
                // with column indices below `n` and `rp[n] = rcol.len() =
                // lrow.len()`.
                unsafe {
                    acc -=
                        *self.lrow.get_unchecked(q) * *b.get_unchecked(*self.rcol.get_unchecked(q));
                }
            }
            b[k] = acc;
        }
        for (bi, &di) in b.iter_mut().zip(&self.dinv) {
            *bi *= di;
        }
        for i in (0..n).rev() {
            let (lo, hi) = (self.lp[i], self.lp[i + 1]);
            let mut acc = b[i];
            for q in lo..hi {
                // SAFETY: as above.
                unsafe {
                    acc -= *self.lx.get_unchecked(q) * *b.get_unchecked(*self.li.get_unchecked(q));
                }
            }
            b[i] = acc;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Ldl;

    /// A dense symmetric quasi-definite matrix, factored and solved, against
    /// the product with the solution.
    #[test]
    fn solves_a_quasi_definite_system() {
        // [H A^T; A -d I] with H positive definite.
        let n = 6;
        let h = [
            [4.0, 1.0, 0.0, 0.5],
            [1.0, 3.0, 0.2, 0.0],
            [0.0, 0.2, 2.0, 0.3],
            [0.5, 0.0, 0.3, 5.0],
        ];
        let a = [[1.0, 0.0, 2.0, 0.0], [0.0, 1.0, 0.0, -1.0]];
        let mut m = vec![vec![0.0; n]; n];
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] = h[i][j];
            }
        }
        for r in 0..2 {
            for j in 0..4 {
                m[4 + r][j] = a[r][j];
                m[j][4 + r] = a[r][j];
            }
            m[4 + r][4 + r] = -1e-3;
        }
        let (mut cp, mut ri, mut vals) = (vec![0], vec![], vec![]);
        for j in 0..n {
            for i in 0..=j {
                if m[i][j] != 0.0 || i == j {
                    ri.push(i);
                    vals.push(m[i][j]);
                }
            }
            cp.push(ri.len());
        }
        let mut f = Ldl::new(n, &cp, &ri);
        let signs = [1, 1, 1, 1, -1, -1];
        assert_eq!(f.factor(&vals, &signs, 1e-12, 0.0).unwrap(), 0);
        let b = [1.0, -2.0, 0.5, 3.0, 0.25, -1.0];
        let mut x = b.to_vec();
        f.solve(&mut x);
        for i in 0..n {
            let mx: f64 = (0..n).map(|j| m[i][j] * x[j]).sum();
            assert!((mx - b[i]).abs() < 1e-12, "row {i}: {mx} vs {}", b[i]);
        }
        // A second factorisation with other values reuses the pattern.
        let vals2: Vec<f64> = vals.iter().map(|v| 2.0 * v).collect();
        f.factor(&vals2, &signs, 1e-12, 0.0).unwrap();
        let mut x2 = b.to_vec();
        f.solve(&mut x2);
        for i in 0..n {
            assert!((2.0 * x2[i] - x[i]).abs() < 1e-12);
        }
    }

    /// A banded quasi-definite test matrix (upper triangle, CSC): `n`
    /// unknowns, the last `nd` with negative pivots, bandwidth 3, values
    /// from `seed`.
    fn banded(n: usize, nd: usize, seed: f64) -> (Vec<usize>, Vec<usize>, Vec<f64>, Vec<i8>) {
        let (mut cp, mut ri, mut vals) = (vec![0], vec![], vec![]);
        for j in 0..n {
            for i in j.saturating_sub(3)..=j {
                ri.push(i);
                let v = if i == j {
                    let d = 4.0 + (seed * (j + 1) as f64).sin();
                    if j >= n - nd { -d } else { d }
                } else {
                    0.3 * (seed * (i + 2 * j + 1) as f64).cos()
                };
                vals.push(v);
            }
            cp.push(ri.len());
        }
        let signs = (0..n).map(|j| if j >= n - nd { -1 } else { 1 }).collect();
        (cp, ri, vals, signs)
    }

    /// A factorisation after a successful one recomputes only the rows
    /// that can change, and gives the same factor, bit for bit, as a full
    /// one; a failed one (a NaN) and other signs or thresholds make the
    /// next one start over.
    #[test]
    fn partial_refactorisation_matches_a_full_one() {
        let n = 40;
        let (cp, ri, vals, signs) = banded(n, 10, 0.7);
        let mut f = Ldl::new(n, &cp, &ri);
        f.factor(&vals, &signs, 1e-12, 0.0).unwrap();
        assert!(f.stale.iter().all(|&s| s));
        let full = |v: &[f64], signs: &[i8], delta: f64| {
            let mut g = Ldl::new(n, &cp, &ri);
            g.factor(v, signs, delta, 0.0).unwrap();
            g
        };
        let same = |a: &Ldl, b: &Ldl| {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            bits(&a.lx) == bits(&b.lx) && bits(&a.lrow) == bits(&b.lrow) && bits(&a.d) == bits(&b.d)
        };
        // Change one entry of column 30: rows 30 and its ancestors only.
        let mut v2 = vals.clone();
        v2[cp[30]] += 0.25;
        f.factor(&v2, &signs, 1e-12, 0.0).unwrap();
        let stale = f.stale.iter().filter(|&&s| s).count();
        assert!(
            stale < n && f.stale[30] && !f.stale[29],
            "{stale} stale rows"
        );
        assert!(same(&f, &full(&v2, &signs, 1e-12)));
        // Nothing changed: nothing recomputed.
        f.factor(&v2, &signs, 1e-12, 0.0).unwrap();
        assert!(f.stale.iter().all(|&s| !s));
        // A NaN fails, and the next factorisation is a full one.
        let mut v3 = v2.clone();
        v3[cp[5]] = f64::NAN;
        assert!(f.factor(&v3, &signs, 1e-12, 0.0).is_err());
        v3[cp[5]] = 1.5;
        f.factor(&v3, &signs, 1e-12, 0.0).unwrap();
        assert!(f.stale.iter().all(|&s| s));
        assert!(same(&f, &full(&v3, &signs, 1e-12)));
        // Other thresholds: a full one again.
        f.factor(&v3, &signs, 1e-10, 0.0).unwrap();
        assert!(f.stale.iter().all(|&s| s));
        // The count of replaced pivots covers the rows not recomputed: a
        // wrong-signed pivot in row 2, then a change in row 35 only.
        let mut v4 = v3.clone();
        v4[cp[3] - 1] = -1.0;
        let fixed = f.factor(&v4, &signs, 2.0, 0.0).unwrap();
        assert_eq!(fixed, 1);
        v4[cp[35]] += 0.1;
        assert_eq!(f.factor(&v4, &signs, 2.0, 0.0).unwrap(), 1);
        assert!(!f.stale[2]);
        assert!(same(&f, &full(&v4, &signs, 2.0)));
    }

    /// The numeric factor trusts the pattern `new` checked: a column
    /// without its diagonal last is refused there.
    #[test]
    #[should_panic(expected = "does not end with its diagonal")]
    fn refuses_a_pattern_without_diagonals() {
        // Column 1 holds only row 0.
        Ldl::new(2, &[0, 1, 2], &[0, 0]);
    }
}
