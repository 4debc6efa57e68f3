//! The reduced system's factorisation: the up-looking [`Ldl`] or faer's
//! supernodal `L D L^T`, chosen once per pattern.
//!
//! Models with many states make every stage window of the reduced system a
//! dense block (for 12 states, 184 columns of `[u, x, vech P]` and their
//! rows): the factor's columns then come in wide supernodes, and faer's
//! blocked dense kernels beat the scalar up-looking loop many times over.
//! For small states the supernodes are a column or two wide and the
//! up-looking factor, with its partial refactorisation, is faster. The
//! choice is made from the factor's shape (multiply-adds per entry of `L`,
//! see [`SUPERNODAL_DENSITY`]), with the same elimination order, pivot
//! signs and dynamic regularisation either way.

use crate::ldl::Ldl;
use crate::sparse::starts;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::{LdltParams, LdltRegularization};
use faer::sparse::linalg::cholesky::{simplicial, supernodal};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Spec};

/// Multiply-adds per entry of `L` from which the supernodal factor is
/// used: the average column of `L` then meets this many others, i.e. the
/// supernodes are dense blocks of about that width.
pub(crate) const SUPERNODAL_DENSITY: f64 = 48.0;

/// A fixed-pattern `L D L^T` of a quasi-definite matrix given by its upper
/// triangle (CSC, in elimination order, each column ending with its
/// diagonal).
#[derive(Debug)]
pub(crate) enum Factor {
    /// Row by row, scalar (small supernodes).
    UpLooking(Ldl),
    /// faer's supernodal factor (wide supernodes).
    Supernodal(Supernodal),
}

impl Factor {
    /// Symbolic analysis; the kind is chosen by the factor's density
    /// unless `force` says which (`Some(true)`: supernodal).
    pub(crate) fn new(n: usize, col_ptr: &[usize], row_idx: &[usize], force: Option<bool>) -> Self {
        let ldl = Ldl::new(n, col_ptr, row_idx);
        let dense = ldl.multiply_adds() >= SUPERNODAL_DENSITY * ldl.nnz_l().max(1) as f64;
        match force.unwrap_or(dense) {
            true => {
                Supernodal::new(n, col_ptr, row_idx).map_or(Self::UpLooking(ldl), Self::Supernodal)
            }
            false => Self::UpLooking(ldl),
        }
    }

    /// Whether this is the supernodal factor.
    pub(crate) fn is_supernodal(&self) -> bool {
        matches!(self, Self::Supernodal(_))
    }

    /// Where the factor wants each value of the upper triangle given to
    /// [`Factor::new`]: `None` in place, else `map[q]` is entry `q`'s
    /// position in the values [`Factor::factor`] takes (the supernodal
    /// factor reads the lower triangle, by columns).
    pub(crate) fn value_map(&self) -> Option<&[usize]> {
        match self {
            Self::UpLooking(_) => None,
            Self::Supernodal(s) => Some(&s.upper_to_lower),
        }
    }

    /// Numeric factorisation of the values `vals` (the pattern given to
    /// [`Factor::new`], placed by [`Factor::value_map`]): a pivot `d_k` with `signs[k] d_k <= eps` becomes
    /// `signs[k] delta`. Returns how many did, or an error if the factor
    /// is not finite.
    pub(crate) fn factor(
        &mut self,
        vals: &[f64],
        signs: &[i8],
        delta: f64,
        eps: f64,
    ) -> Result<usize, String> {
        match self {
            Self::UpLooking(l) => l.factor(vals, signs, delta, eps),
            Self::Supernodal(s) => s.factor(vals, signs, delta, eps),
        }
    }

    /// Solves with the last factorisation, in place (elimination order).
    pub(crate) fn solve(&mut self, b: &mut [f64]) {
        match self {
            Self::UpLooking(l) => l.solve(b),
            Self::Supernodal(s) => s.solve(b),
        }
    }
}

/// faer's supernodal `L D L^T` over a fixed pattern, with its workspaces.
pub(crate) struct Supernodal {
    n: usize,
    sym: supernodal::SymbolicSupernodalCholesky<usize>,
    /// The lower triangle's pattern (CSC), and each upper-triangle entry's
    /// position in it.
    lower: SymbolicSparseColMat<usize>,
    upper_to_lower: Vec<usize>,
    /// The factor's values.
    lval: Vec<f64>,
    factor_mem: MemBuffer,
    solve_mem: MemBuffer,
}

impl std::fmt::Debug for Supernodal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supernodal")
            .field("n", &self.n)
            .field("supernodes", &self.sym.n_supernodes())
            .field("len_l", &self.lval.len())
            .finish()
    }
}

impl Supernodal {
    /// Symbolic analysis (`None` if faer rejects the pattern).
    fn new(n: usize, col_ptr: &[usize], row_idx: &[usize]) -> Option<Self> {
        let upper = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let mut etree = vec![0isize; n];
        let mut counts = vec![0usize; n];
        let mut mem = MemBuffer::new(simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(
            n,
            row_idx.len(),
        ));
        let et = simplicial::prefactorize_symbolic_cholesky(
            &mut etree,
            &mut counts,
            upper,
            MemStack::new(&mut mem),
        );
        let mut mem =
            MemBuffer::new(supernodal::factorize_supernodal_symbolic_cholesky_scratch::<usize>(n));
        let sym = supernodal::factorize_supernodal_symbolic_cholesky(
            upper,
            et,
            &counts,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .ok()?;
        // The transpose of the upper pattern, remembering where each entry
        // came from.
        let nnz = row_idx.len();
        let lo_ptr = starts(n, row_idx.iter().copied());
        let mut next = lo_ptr.clone();
        let (mut lo_idx, mut upper_to_lower) = (vec![0usize; nnz], vec![0usize; nnz]);
        for j in 0..n {
            for q in col_ptr[j]..col_ptr[j + 1] {
                let i = row_idx[q];
                lo_idx[next[i]] = j;
                upper_to_lower[q] = next[i];
                next[i] += 1;
            }
        }
        let factor_mem = MemBuffer::new(supernodal::factorize_supernodal_numeric_ldlt_scratch::<
            usize,
            f64,
        >(&sym, Par::Seq, Default::default()));
        let solve_mem = MemBuffer::new(sym.solve_in_place_scratch::<f64>(1, Par::Seq));
        Some(Self {
            n,
            lval: vec![0.0; sym.len_val()],
            sym,
            lower: SymbolicSparseColMat::new_checked(n, n, lo_ptr, None, lo_idx),
            upper_to_lower,
            factor_mem,
            solve_mem,
        })
    }

    fn factor(
        &mut self,
        vals: &[f64],
        signs: &[i8],
        delta: f64,
        eps: f64,
    ) -> Result<usize, String> {
        assert_eq!(
            vals.len(),
            self.upper_to_lower.len(),
            "Factor: values of the wrong length"
        );
        assert_eq!(signs.len(), self.n, "Factor: signs of the wrong length");
        let lower = SparseColMatRef::new(self.lower.as_ref(), vals);
        let params: Spec<LdltParams, f64> = Default::default();
        let info = supernodal::factorize_supernodal_numeric_ldlt(
            &mut self.lval,
            lower,
            LdltRegularization {
                dynamic_regularization_signs: Some(signs),
                dynamic_regularization_delta: delta,
                dynamic_regularization_epsilon: eps,
            },
            &self.sym,
            Par::Seq,
            MemStack::new(&mut self.factor_mem),
            params,
        )
        .map_err(|e| format!("supernodal factorisation: {e}"))?;
        if let Some(k) = self.lval.iter().position(|v| !v.is_finite()) {
            return Err(format!("non-finite entry {k} of the supernodal factor"));
        }
        Ok(info.dynamic_regularization_count)
    }

    fn solve(&mut self, b: &mut [f64]) {
        assert_eq!(
            b.len(),
            self.n,
            "Factor::solve: right-hand side of the wrong length"
        );
        supernodal::SupernodalLdltRef::new(&self.sym, &self.lval).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(b, self.n, 1),
            Par::Seq,
            MemStack::new(&mut self.solve_mem),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random quasi-definite matrix `[H + I, A'; A, -d I]` with a banded
    /// `H`, in upper CSC form.
    fn quasi_definite(
        nh: usize,
        ne: usize,
        seed: u64,
    ) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>, Vec<i8>) {
        let n = nh + ne;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut rnd = || rng.random_range(-0.5..0.5);
        let mut dense = vec![0.0; n * n];
        for j in 0..nh {
            for i in j.saturating_sub(20)..=j {
                let v = if i == j { 30.0 } else { rnd() };
                dense[i * n + j] = v;
                dense[j * n + i] = v;
            }
        }
        for e in 0..ne {
            for j in (e * nh / ne)..((e * nh / ne) + 12).min(nh) {
                let v = rnd();
                dense[(nh + e) * n + j] = v;
                dense[j * n + nh + e] = v;
            }
            dense[(nh + e) * n + nh + e] = -1e-2;
        }
        let (mut cp, mut ri, mut vx) = (vec![0usize], Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..=j {
                let v = dense[i * n + j];
                if v != 0.0 || i == j {
                    ri.push(i);
                    vx.push(v);
                }
            }
            cp.push(ri.len());
        }
        let signs = (0..n).map(|k| if k < nh { 1 } else { -1 }).collect();
        (n, cp, ri, vx, signs)
    }

    /// The upper triangle's values where `f` wants them.
    fn placed(f: &Factor, vx: &[f64]) -> Vec<f64> {
        let map = f.value_map().expect("a supernodal factor");
        let mut out = vec![0.0; vx.len()];
        for (q, &v) in vx.iter().enumerate() {
            out[map[q]] = v;
        }
        out
    }

    #[test]
    fn supernodal_and_up_looking_solve_the_same_system() {
        let (n, cp, ri, vx, signs) = quasi_definite(150, 40, 7);
        let mut up = Factor::new(n, &cp, &ri, Some(false));
        let mut sn = Factor::new(n, &cp, &ri, Some(true));
        assert!(sn.is_supernodal() && !up.is_supernodal());
        assert!(up.value_map().is_none());
        assert_eq!(up.factor(&vx, &signs, 1e-8, 1e-13).unwrap(), 0);
        assert_eq!(
            sn.factor(&placed(&sn, &vx), &signs, 1e-8, 1e-13).unwrap(),
            0
        );
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut x1, mut x2) = (b.clone(), b.clone());
        up.solve(&mut x1);
        sn.solve(&mut x2);
        // The residual of the supernodal solution against the matrix.
        let mut r = b.clone();
        for j in 0..n {
            for q in cp[j]..cp[j + 1] {
                let i = ri[q];
                r[i] -= vx[q] * x2[j];
                if i != j {
                    r[j] -= vx[q] * x2[i];
                }
            }
        }
        let res = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(res < 1e-10, "residual {res}");
        let diff = x1
            .iter()
            .zip(&x2)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff < 1e-10, "the two factors differ by {diff}");
    }

    #[test]
    fn supernodal_regularises_a_wrong_sign_pivot_like_up_looking_and_rejects_nan() {
        let (n, cp, ri, mut vx, mut signs) = quasi_definite(60, 10, 3);
        // The last pivot (no later pivot depends on it) of the wrong sign:
        // both factors replace it by +delta and solve the same system.
        signs[n - 1] = 1;
        let last = cp[n] - 1;
        vx[last] = -5.0;
        let mut up = Factor::new(n, &cp, &ri, Some(false));
        let mut sn = Factor::new(n, &cp, &ri, Some(true));
        assert_eq!(up.factor(&vx, &signs, 1e-3, 1e-13).unwrap(), 1);
        assert_eq!(
            sn.factor(&placed(&sn, &vx), &signs, 1e-3, 1e-13).unwrap(),
            1
        );
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.91).cos()).collect();
        let (mut x1, mut x2) = (b.clone(), b);
        up.solve(&mut x1);
        sn.solve(&mut x2);
        let diff = x1
            .iter()
            .zip(&x2)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let size = x1.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        assert!(
            diff < 1e-10 * size,
            "the two factors differ by {diff} (size {size})"
        );
        vx[0] = f64::NAN;
        assert!(sn.factor(&placed(&sn, &vx), &signs, 1e-3, 1e-13).is_err());
    }
}
