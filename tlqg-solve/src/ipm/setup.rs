//! What depends only on the sparsity pattern and the cones, computed once
//! per pattern: the rows split into equalities and cone blocks, row-wise
//! copies of `A` and `P`, the reduced matrix's pattern in a fill-reducing
//! order and where every entry goes, the factor's pattern, and the work
//! vectors.

use super::active;
use crate::ldl::Ldl;
use crate::qp::{Cone, ConicQp};
use crate::sparse::RowPattern;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};

/// A cone block of the inequality rows: a second-order cone of `dim` rows,
/// or (with `dim == 1`) one non-negative row, which the same formulas
/// cover.
#[derive(Clone, Copy, Debug)]
pub(super) struct Block {
    pub(super) start: usize,
    pub(super) dim: usize,
}

/// Some rows of `A`, row-wise: their pattern, each entry's index into
/// `A`'s values, and those values (gathered per subproblem).
pub(super) struct Rows {
    pub(super) pat: RowPattern,
    pub(super) src: Vec<usize>,
    pub(super) val: Vec<f64>,
}

impl Rows {
    pub(super) fn new(ptr: Vec<usize>, col: Vec<usize>, src: Vec<usize>, ncols: usize) -> Self {
        let nnz = col.len();
        Self {
            pat: RowPattern::new(ptr, col, ncols),
            src,
            val: vec![0.0; nnz],
        }
    }

    /// Copies the values of the rows' entries out of `A`'s values.
    pub(super) fn gather(&mut self, av: &[f64]) {
        for (v, &k) in self.val.iter_mut().zip(&self.src) {
            *v = av[k];
        }
    }

    /// `out = R v`.
    pub(super) fn mul(&self, v: &[f64], out: &mut [f64]) {
        self.pat.mul(&self.val, v, out);
    }

    /// `out += R^T v`.
    pub(super) fn t_mul_add(&self, v: &[f64], out: &mut [f64]) {
        self.pat.t_mul_add(&self.val, v, out);
    }
}

/// Everything that depends only on the sparsity pattern and the cones.
pub(super) struct Setup {
    pub(super) p_pattern: (Vec<usize>, Vec<usize>),
    pub(super) a_pattern: (Vec<usize>, Vec<usize>),
    pub(super) cones: Vec<Cone>,
    pub(super) n: usize,
    pub(super) ne: usize,
    pub(super) ni: usize,
    /// The first `no` inequality rows are the non-negative ones (blocks
    /// `0..no`, one row each, `w_bar = 1`, scaled by `eta[i]`); the rest
    /// are second-order blocks.
    pub(super) no: usize,
    /// Original row of each equality and each inequality row.
    pub(super) eq_row: Vec<usize>,
    pub(super) in_row: Vec<usize>,
    /// The equality rows `A_e` and the cone rows `G`, row-wise.
    pub(super) eq: Rows,
    pub(super) ineq: Rows,
    /// `P`, both triangles, row-wise (from its upper triangle).
    pub(super) p_full: Rows,
    pub(super) blocks: Vec<Block>,
    /// Per block: its distinct columns (`bc_ptr`), the local column of each
    /// of its `G` entries (`g_loc`, parallel to `g_col`), and the reduced
    /// matrix position of each upper pair of its columns (`bp_ptr`).
    pub(super) bc_ptr: Vec<usize>,
    pub(super) g_loc: Vec<usize>,
    pub(super) bp_ptr: Vec<usize>,
    pub(super) bp: Vec<usize>,
    /// The distinct positions in `bp`: the only entries of the reduced
    /// matrix that change between the factorisations of one subproblem.
    pub(super) bp_distinct: Vec<usize>,
    /// The reduced matrix's values (in the factor's pattern, upper
    /// triangle, CSC) and value positions. Between factorisations `kv`
    /// equals `kv_base` outside `bp_distinct`.
    pub(super) kv: Vec<f64>,
    pub(super) kv_base: Vec<f64>,
    /// Whether every entry of `kv_base` is finite.
    pub(super) base_finite: bool,
    /// Dense `G` rows per block (`gd_ptr` into `gdense`).
    pub(super) gd_ptr: Vec<usize>,
    pub(super) gdense: Vec<f64>,
    /// Where each block's `Omega` starts in `w.omx`.
    pub(super) om_ptr: Vec<usize>,
    pub(super) p_pos: Vec<usize>,
    pub(super) e_pos: Vec<usize>,
    pub(super) diag_pos: Vec<usize>,
    /// The factor, and the elimination order (`perm_inv[i]` is the
    /// position of unknown `i`).
    pub(super) ldl: Ldl,
    pub(super) perm_inv: Vec<usize>,
    /// Expected pivot signs, in elimination order.
    pub(super) signs: Vec<i8>,
    pub(super) w: Work,
    /// The active-set step's vectors.
    pub(super) a: active::ActiveWork,
}

/// Iteration vectors, allocated once per pattern.
#[derive(Default)]
pub(super) struct Work {
    /// The subproblem's cone and equality right-hand sides.
    pub(super) h: Vec<f64>,
    pub(super) be: Vec<f64>,
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) s: Vec<f64>,
    pub(super) rx: Vec<f64>,
    pub(super) ry: Vec<f64>,
    pub(super) rz: Vec<f64>,
    pub(super) lam: Vec<f64>,
    pub(super) wbar: Vec<f64>,
    pub(super) eta: Vec<f64>,
    pub(super) ds_rhs: Vec<f64>,
    pub(super) dx: Vec<f64>,
    pub(super) dy: Vec<f64>,
    pub(super) dz: Vec<f64>,
    pub(super) ds: Vec<f64>,
    pub(super) dxa: Vec<f64>,
    pub(super) dya: Vec<f64>,
    pub(super) dza: Vec<f64>,
    pub(super) dsa: Vec<f64>,
    pub(super) t1: Vec<f64>,
    pub(super) t2: Vec<f64>,
    pub(super) rhs: Vec<f64>,
    pub(super) sol: Vec<f64>,
    /// Each cone block's `Omega` (see [`Setup::factor_omega`]).
    pub(super) omx: Vec<f64>,
    pub(super) og: Vec<f64>,
    pub(super) f1: Vec<f64>,
    pub(super) f2: Vec<f64>,
    pub(super) f3: Vec<f64>,
    pub(super) cx: Vec<f64>,
    pub(super) cy: Vec<f64>,
    pub(super) cz: Vec<f64>,
    pub(super) om_t: Vec<f64>,
    /// Whether `x, y, z, s` hold the previous subproblem's solution.
    pub(super) solved: bool,
    /// One cone's second-order correction.
    pub(super) corr: Vec<f64>,
    /// Residual of the Newton system below which refinement stops.
    pub(super) ref_tol: f64,
    /// Whether the latest subproblem was solved by the active-set step
    /// (`None`: not tried).
    pub(super) active: Option<bool>,
}

pub(super) fn pattern(m: SparseColMatRef<'_, usize, f64>) -> (Vec<usize>, Vec<usize>) {
    let s = m.symbolic();
    (s.col_ptr().to_vec(), s.row_idx().to_vec())
}

impl Setup {
    pub(super) fn matches(&self, qp: &ConicQp<'_>) -> bool {
        let same = |pat: &(Vec<usize>, Vec<usize>), m: SparseColMatRef<'_, usize, f64>| {
            let s = m.symbolic();
            pat.0 == s.col_ptr() && pat.1 == s.row_idx()
        };
        self.cones == qp.cones && same(&self.p_pattern, qp.p) && same(&self.a_pattern, qp.a)
    }

    /// The pattern analysis; `None` if the subproblem has a shape this
    /// backend does not take (a lower-triangle entry in `P`, cones that do
    /// not cover the rows).
    pub(super) fn new(qp: &ConicQp<'_>) -> Option<Self> {
        let n = qp.q.len();
        let rows = qp.b.len();
        if qp.p.nrows() != n || qp.p.ncols() != n || qp.a.ncols() != n || qp.a.nrows() != rows {
            return None;
        }
        if qp.cones.iter().map(Cone::dim).sum::<usize>() != rows {
            return None;
        }
        // Rows: equalities, then the non-negative rows (one-row blocks,
        // all first), then the second-order blocks.
        let mut eq_row = Vec::new();
        let mut in_row = Vec::new();
        let mut blocks = Vec::new();
        let mut r = 0;
        for c in qp.cones {
            match *c {
                Cone::Zero(d) => eq_row.extend(r..r + d),
                Cone::Nonneg(d) => {
                    for i in 0..d {
                        blocks.push(Block {
                            start: in_row.len() + i,
                            dim: 1,
                        });
                    }
                    in_row.extend(r..r + d);
                }
                Cone::SecondOrder(0) => return None,
                Cone::SecondOrder(_) => {}
            }
            r += c.dim();
        }
        let no = in_row.len();
        let mut r = 0;
        for c in qp.cones {
            if let Cone::SecondOrder(d) = *c {
                blocks.push(Block {
                    start: in_row.len(),
                    dim: d,
                });
                in_row.extend(r..r + d);
            }
            r += c.dim();
        }
        let (ne, ni) = (eq_row.len(), in_row.len());
        // Row-wise copies of A's pattern.
        let mut kind = vec![(false, 0usize); rows];
        for (i, &row) in eq_row.iter().enumerate() {
            kind[row] = (true, i);
        }
        for (i, &row) in in_row.iter().enumerate() {
            kind[row] = (false, i);
        }
        let asym = qp.a.symbolic();
        let (acp, ari) = (asym.col_ptr(), asym.row_idx());
        let e_ptr = starts(ne, ari.iter().filter(|&&r| kind[r].0).map(|&r| kind[r].1));
        let g_ptr = starts(ni, ari.iter().filter(|&&r| !kind[r].0).map(|&r| kind[r].1));
        let mut e_col = vec![0; e_ptr[ne]];
        let mut e_src = vec![0; e_ptr[ne]];
        let mut g_col = vec![0; g_ptr[ni]];
        let mut g_src = vec![0; g_ptr[ni]];
        let (mut e_next, mut g_next) = (e_ptr.clone(), g_ptr.clone());
        for j in 0..n {
            for k in acp[j]..acp[j + 1] {
                let (eq, i) = kind[ari[k]];
                if eq {
                    e_col[e_next[i]] = j;
                    e_src[e_next[i]] = k;
                    e_next[i] += 1;
                } else {
                    g_col[g_next[i]] = j;
                    g_src[g_next[i]] = k;
                    g_next[i] += 1;
                }
            }
        }
        // Block columns.
        let mut bc_ptr = vec![0];
        let mut bc = Vec::new();
        let mut g_loc = vec![0; g_col.len()];
        for b in &blocks {
            let lo = g_ptr[b.start];
            let hi = g_ptr[b.start + b.dim];
            let mut cols: Vec<usize> = g_col[lo..hi].to_vec();
            cols.sort_unstable();
            cols.dedup();
            for k in lo..hi {
                g_loc[k] = cols.binary_search(&g_col[k]).expect("own column");
            }
            bc.extend_from_slice(&cols);
            bc_ptr.push(bc.len());
        }
        // The reduced matrix pattern, upper triangle.
        let nk = n + ne;
        let mut pairs: Vec<(usize, usize)> = (0..nk).map(|i| (i, i)).collect();
        let psym = qp.p.symbolic();
        let (pcp, pri) = (psym.col_ptr(), psym.row_idx());
        for j in 0..n {
            for &i in &pri[pcp[j]..pcp[j + 1]] {
                if i > j {
                    return None;
                }
                pairs.push((i, j));
            }
        }
        // P's entries by row, both triangles: (column, index in P's values)
        // per row, in ascending columns (bucketed by row, then each row
        // sorted).
        // (Entry (i, j) lies in row i and, mirrored, in row j.)
        let f_ptr = starts(
            n,
            (0..n).flat_map(|j| {
                pri[pcp[j]..pcp[j + 1]]
                    .iter()
                    .flat_map(move |&i| [i, j].into_iter().take(if i == j { 1 } else { 2 }))
            }),
        );
        let mut fill = f_ptr.clone();
        let mut full = vec![(0usize, 0usize); f_ptr[n]];
        for j in 0..n {
            for k in pcp[j]..pcp[j + 1] {
                let i = pri[k];
                full[fill[i]] = (j, k);
                fill[i] += 1;
                if i != j {
                    full[fill[j]] = (i, k);
                    fill[j] += 1;
                }
            }
        }
        for i in 0..n {
            full[f_ptr[i]..f_ptr[i + 1]].sort_unstable();
        }
        let p_full = Rows::new(
            f_ptr,
            full.iter().map(|e| e.0).collect(),
            full.iter().map(|e| e.1).collect(),
            n,
        );
        for e in 0..ne {
            for &j in &e_col[e_ptr[e]..e_ptr[e + 1]] {
                pairs.push((j, n + e));
            }
        }
        for bi in 0..blocks.len() {
            let cols = &bc[bc_ptr[bi]..bc_ptr[bi + 1]];
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[a..] {
                    pairs.push((ca, cb));
                }
            }
        }
        // Fill-reducing order (AMD, by faer), once; the reduced matrix is
        // then stored and factored in that order.
        let (k_colptr0, k_rowidx0) = upper_csc(nk, &pairs);
        let ksym = SymbolicSparseColMatRef::new_checked(nk, nk, &k_colptr0, None, &k_rowidx0);
        // (The ordering alone, as `factorize_symbolic_cholesky` computes
        // it with `SymmetricOrdering::Amd` and default parameters, without
        // that function's symbolic factor: the factor here is `Ldl`'s.)
        let mut perm = vec![0usize; nk];
        let mut perm_inv = vec![0usize; nk];
        let mut mem = MemBuffer::try_new(amd::order_maybe_unsorted_scratch::<usize>(
            nk,
            k_rowidx0.len(),
        ))
        .ok()?;
        amd::order_maybe_unsorted(
            &mut perm,
            &mut perm_inv,
            ksym,
            amd::Control::default(),
            MemStack::new(&mut mem),
        )
        .ok()?;
        let permuted: Vec<(usize, usize)> = pairs
            .iter()
            .map(|&(i, j)| {
                let (a, b) = (perm_inv[i], perm_inv[j]);
                (a.min(b), a.max(b))
            })
            .collect();
        let (k_colptr, k_rowidx) = upper_csc(nk, &permuted);
        let pos = |i: usize, j: usize| -> usize {
            let (a, b) = (perm_inv[i], perm_inv[j]);
            let (i, j) = (a.min(b), a.max(b));
            let lo = k_colptr[j];
            lo + k_rowidx[lo..k_colptr[j + 1]]
                .binary_search(&i)
                .expect("entry in the pattern")
        };
        let mut p_pos = Vec::with_capacity(pri.len());
        for j in 0..n {
            for &i in &pri[pcp[j]..pcp[j + 1]] {
                p_pos.push(pos(i, j));
            }
        }
        let mut e_pos = Vec::with_capacity(e_col.len());
        for e in 0..ne {
            for &j in &e_col[e_ptr[e]..e_ptr[e + 1]] {
                e_pos.push(pos(j, n + e));
            }
        }
        let diag_pos: Vec<usize> = (0..nk).map(|i| pos(i, i)).collect();
        let mut bp_ptr = vec![0];
        let mut bp = Vec::new();
        for bi in 0..blocks.len() {
            let cols = &bc[bc_ptr[bi]..bc_ptr[bi + 1]];
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[a..] {
                    bp.push(pos(ca, cb));
                }
            }
            bp_ptr.push(bp.len());
        }
        let mut bp_distinct = bp.clone();
        bp_distinct.sort_unstable();
        bp_distinct.dedup();
        let ldl = Ldl::new(nk, &k_colptr, &k_rowidx);
        let mut signs = vec![1i8; nk];
        for &pi in &perm_inv[n..] {
            signs[pi] = -1;
        }
        let maxb = blocks.iter().map(|b| b.dim).max().unwrap_or(0);
        let mut om_ptr = vec![0usize];
        for (bi, b) in blocks.iter().enumerate() {
            om_ptr.push(om_ptr[bi] + b.dim * b.dim);
        }
        let maxc = (0..blocks.len())
            .map(|bi| bc_ptr[bi + 1] - bc_ptr[bi])
            .max()
            .unwrap_or(0);
        let w = Work {
            h: vec![0.0; ni],
            be: vec![0.0; ne],
            x: vec![0.0; n],
            y: vec![0.0; ne],
            z: vec![0.0; ni],
            s: vec![0.0; ni],
            rx: vec![0.0; n],
            ry: vec![0.0; ne],
            rz: vec![0.0; ni],
            lam: vec![0.0; ni],
            wbar: vec![0.0; ni],
            eta: vec![0.0; blocks.len()],
            ds_rhs: vec![0.0; ni],
            dx: vec![0.0; n],
            dy: vec![0.0; ne],
            dz: vec![0.0; ni],
            ds: vec![0.0; ni],
            dxa: vec![0.0; n],
            dya: vec![0.0; ne],
            dza: vec![0.0; ni],
            dsa: vec![0.0; ni],
            t1: vec![0.0; ni],
            t2: vec![0.0; ni],
            rhs: vec![0.0; nk],
            sol: vec![0.0; nk],
            omx: vec![0.0; om_ptr[blocks.len()]],
            og: vec![0.0; maxb * maxc],
            f1: vec![0.0; n],
            f2: vec![0.0; ne],
            f3: vec![0.0; ni],
            cx: vec![0.0; n],
            cy: vec![0.0; ne],
            cz: vec![0.0; ni],
            om_t: vec![0.0; ni],
            corr: vec![0.0; maxb],
            solved: false,
            ref_tol: 0.0,
            active: None,
        };
        let active_work = active::ActiveWork::new(n, ne, ni, blocks.len());
        let mut gd_ptr = vec![0usize];
        for (bi, b) in blocks.iter().enumerate() {
            let nc = bc_ptr[bi + 1] - bc_ptr[bi];
            gd_ptr.push(gd_ptr[bi] + b.dim * nc);
        }
        Some(Self {
            p_pattern: pattern(qp.p),
            a_pattern: pattern(qp.a),
            cones: qp.cones.to_vec(),
            n,
            ne,
            ni,
            no,
            eq_row,
            in_row,
            eq: Rows::new(e_ptr, e_col, e_src, n),
            ineq: Rows::new(g_ptr, g_col, g_src, n),
            p_full,
            blocks,
            bc_ptr,
            g_loc,
            bp_ptr,
            bp,
            bp_distinct,
            kv: vec![0.0; k_rowidx.len()],
            kv_base: vec![0.0; k_rowidx.len()],
            base_finite: true,
            gdense: vec![0.0; gd_ptr[gd_ptr.len() - 1]],
            gd_ptr,
            om_ptr,
            p_pos,
            e_pos,
            diag_pos,
            ldl,
            perm_inv,
            signs,
            a: active_work,
            w,
        })
    }
}

/// Bucket pointers of `keys` (each below `n`): `ptr[k]..ptr[k + 1]` is
/// where key `k`'s entries go when laid out by key, in order of arrival.
pub(super) fn starts(n: usize, keys: impl IntoIterator<Item = usize>) -> Vec<usize> {
    let mut ptr = vec![0usize; n + 1];
    for k in keys {
        ptr[k + 1] += 1;
    }
    for k in 0..n {
        ptr[k + 1] += ptr[k];
    }
    ptr
}

/// The upper-triangle CSC pattern of `pairs` (`(row, col)`, `row <= col`,
/// in any order, repeats allowed): each column's rows ascending, each once.
pub(super) fn upper_csc(n: usize, pairs: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
    // Bucketed by column, then each column's rows sorted and deduplicated
    // (what sorting all pairs by (column, row) gives, without that sort).
    let start = starts(n, pairs.iter().map(|p| p.1));
    let mut next = start.clone();
    let mut rows = vec![0usize; pairs.len()];
    for &(i, j) in pairs {
        rows[next[j]] = i;
        next[j] += 1;
    }
    let mut col_ptr = vec![0usize; n + 1];
    let mut out = 0;
    for j in 0..n {
        let col = &mut rows[start[j]..start[j + 1]];
        col.sort_unstable();
        let mut last = None;
        for k in start[j]..start[j + 1] {
            let i = rows[k];
            if last != Some(i) {
                rows[out] = i;
                out += 1;
                last = Some(i);
            }
        }
        col_ptr[j + 1] = out;
    }
    rows.truncate(out);
    (col_ptr, rows)
}
