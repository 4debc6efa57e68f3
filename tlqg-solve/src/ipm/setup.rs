//! What depends only on the sparsity pattern and the cones, computed once
//! per pattern: the rows split into equalities and cone blocks, row-wise
//! copies of `A` and `P`, the reduced matrix's pattern in a fill-reducing
//! order and where every entry goes, the factor's pattern, and the work
//! vectors.

use super::active;
use crate::qp::{Cone, ConicQp};
use crate::sparse::{RowPattern, starts};
use crate::supernodal::Factor;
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
    pub(super) ldl: Factor,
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
    /// Numeric factorisations of the reduced system since the backend last
    /// collected them.
    pub(super) factorizations: u64,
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
        let split = RowSplit::new(qp.cones)?;
        let (ne, ni) = (split.eq_row.len(), split.in_row.len());
        let (eq, ineq) = split.row_copies(qp.a);
        let bc = BlockColumns::new(&split.blocks, &ineq);
        let nk = n + ne;
        let pairs = reduced_pairs(qp.p, &eq, &bc)?;
        let p_full = p_rows(qp.p);
        let perm_inv = amd_order(nk, &pairs)?;
        let mut pos = Positions::new(nk, &pairs, &perm_inv, qp.p, &eq, &bc);
        let ldl = Factor::new(nk, &pos.k_colptr, &pos.k_rowidx, None);
        if let Some(map) = ldl.value_map() {
            pos.place(map);
        }
        // Pivot signs in elimination order: positive for the primal
        // unknowns, negative for the equality multipliers.
        let mut signs = vec![1i8; nk];
        for &pi in &perm_inv[n..] {
            signs[pi] = -1;
        }
        let blocks = split.blocks;
        let mut om_ptr = vec![0usize];
        for (bi, b) in blocks.iter().enumerate() {
            om_ptr.push(om_ptr[bi] + b.dim * b.dim);
        }
        let mut gd_ptr = vec![0usize];
        for (bi, b) in blocks.iter().enumerate() {
            let nc = bc.ptr[bi + 1] - bc.ptr[bi];
            gd_ptr.push(gd_ptr[bi] + b.dim * nc);
        }
        let w = Work::new(n, ne, ni, nk, &blocks, &bc.ptr, &om_ptr);
        let active_work = active::ActiveWork::new(n, ne, ni, blocks.len());
        let nkv = pos.k_rowidx.len();
        Some(Self {
            p_pattern: pattern(qp.p),
            a_pattern: pattern(qp.a),
            cones: qp.cones.to_vec(),
            n,
            ne,
            ni,
            no: split.no,
            eq_row: split.eq_row,
            in_row: split.in_row,
            eq: Rows::new(eq.ptr, eq.col, eq.src, n),
            ineq: Rows::new(ineq.ptr, ineq.col, ineq.src, n),
            p_full,
            blocks,
            bc_ptr: bc.ptr,
            g_loc: bc.g_loc,
            bp_ptr: pos.bp_ptr,
            bp: pos.bp,
            bp_distinct: pos.bp_distinct,
            kv: vec![0.0; nkv],
            kv_base: vec![0.0; nkv],
            base_finite: true,
            gdense: vec![0.0; gd_ptr[gd_ptr.len() - 1]],
            gd_ptr,
            om_ptr,
            p_pos: pos.p_pos,
            e_pos: pos.e_pos,
            diag_pos: pos.diag_pos,
            ldl,
            perm_inv,
            signs,
            a: active_work,
            w,
        })
    }
}

/// The subproblem's rows sorted for the reduced system: the equalities,
/// then the non-negative rows (one-row blocks, all first), then the
/// second-order blocks.
struct RowSplit {
    /// Original row of each equality and each inequality row.
    eq_row: Vec<usize>,
    in_row: Vec<usize>,
    blocks: Vec<Block>,
    /// The number of non-negative rows (the first blocks).
    no: usize,
}

impl RowSplit {
    /// `None` for an empty second-order cone.
    fn new(cones: &[Cone]) -> Option<Self> {
        let mut eq_row = Vec::new();
        let mut in_row = Vec::new();
        let mut blocks = Vec::new();
        let mut r = 0;
        for c in cones {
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
        for c in cones {
            if let Cone::SecondOrder(d) = *c {
                blocks.push(Block {
                    start: in_row.len(),
                    dim: d,
                });
                in_row.extend(r..r + d);
            }
            r += c.dim();
        }
        Some(Self {
            eq_row,
            in_row,
            blocks,
            no,
        })
    }

    /// Row-wise copies of `A`'s pattern: the equality rows and the cone
    /// rows, in this split's order.
    fn row_copies(&self, a: SparseColMatRef<'_, usize, f64>) -> (RowCopy, RowCopy) {
        let (ne, ni) = (self.eq_row.len(), self.in_row.len());
        let mut kind = vec![(false, 0usize); a.nrows()];
        for (i, &row) in self.eq_row.iter().enumerate() {
            kind[row] = (true, i);
        }
        for (i, &row) in self.in_row.iter().enumerate() {
            kind[row] = (false, i);
        }
        let asym = a.symbolic();
        let (acp, ari) = (asym.col_ptr(), asym.row_idx());
        let e_ptr = starts(ne, ari.iter().filter(|&&r| kind[r].0).map(|&r| kind[r].1));
        let g_ptr = starts(ni, ari.iter().filter(|&&r| !kind[r].0).map(|&r| kind[r].1));
        let mut eq = RowCopy::new(e_ptr);
        let mut g = RowCopy::new(g_ptr);
        let (mut e_next, mut g_next) = (eq.ptr.clone(), g.ptr.clone());
        for j in 0..a.ncols() {
            for k in acp[j]..acp[j + 1] {
                let (is_eq, i) = kind[ari[k]];
                let (rc, next) = if is_eq {
                    (&mut eq, &mut e_next)
                } else {
                    (&mut g, &mut g_next)
                };
                rc.col[next[i]] = j;
                rc.src[next[i]] = k;
                next[i] += 1;
            }
        }
        (eq, g)
    }
}

/// Some rows of `A`'s pattern, row-wise: each row's entries
/// (`ptr[r]..ptr[r + 1]`), their columns and their indices into `A`'s
/// values.
struct RowCopy {
    ptr: Vec<usize>,
    col: Vec<usize>,
    src: Vec<usize>,
}

impl RowCopy {
    fn new(ptr: Vec<usize>) -> Self {
        let nnz = ptr[ptr.len() - 1];
        Self {
            ptr,
            col: vec![0; nnz],
            src: vec![0; nnz],
        }
    }

    /// The columns of row `r`.
    fn row(&self, r: usize) -> &[usize] {
        &self.col[self.ptr[r]..self.ptr[r + 1]]
    }
}

/// Each cone block's distinct columns (`cols[ptr[b]..ptr[b + 1]]`,
/// ascending) and the local column of each of its `G` entries (`g_loc`,
/// parallel to the cone rows' columns).
struct BlockColumns {
    ptr: Vec<usize>,
    cols: Vec<usize>,
    g_loc: Vec<usize>,
}

impl BlockColumns {
    fn new(blocks: &[Block], g: &RowCopy) -> Self {
        let mut ptr = vec![0];
        let mut bc = Vec::new();
        let mut g_loc = vec![0; g.col.len()];
        for b in blocks {
            let lo = g.ptr[b.start];
            let hi = g.ptr[b.start + b.dim];
            let mut cols: Vec<usize> = g.col[lo..hi].to_vec();
            cols.sort_unstable();
            cols.dedup();
            for k in lo..hi {
                g_loc[k] = cols.binary_search(&g.col[k]).expect("own column");
            }
            bc.extend_from_slice(&cols);
            ptr.push(bc.len());
        }
        Self {
            ptr,
            cols: bc,
            g_loc,
        }
    }

    /// The distinct columns of block `bi`.
    fn of(&self, bi: usize) -> &[usize] {
        &self.cols[self.ptr[bi]..self.ptr[bi + 1]]
    }

    /// The upper pairs of block `bi`'s columns, row-major.
    fn pairs(&self, bi: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let cols = self.of(bi);
        cols.iter()
            .enumerate()
            .flat_map(move |(a, &ca)| cols[a..].iter().map(move |&cb| (ca, cb)))
    }
}

/// The reduced matrix's pattern, upper triangle, as `(row, col)` pairs
/// (repeats allowed): the diagonal, `P`, `A_e^T` and each cone block's
/// columns with each other. `None` if `P` has a lower-triangle entry.
fn reduced_pairs(
    p: SparseColMatRef<'_, usize, f64>,
    eq: &RowCopy,
    bc: &BlockColumns,
) -> Option<Vec<(usize, usize)>> {
    let n = p.ncols();
    let ne = eq.ptr.len() - 1;
    let mut pairs: Vec<(usize, usize)> = (0..n + ne).map(|i| (i, i)).collect();
    let psym = p.symbolic();
    let (pcp, pri) = (psym.col_ptr(), psym.row_idx());
    for j in 0..n {
        for &i in &pri[pcp[j]..pcp[j + 1]] {
            if i > j {
                return None;
            }
            pairs.push((i, j));
        }
    }
    for e in 0..ne {
        for &j in eq.row(e) {
            pairs.push((j, n + e));
        }
    }
    for bi in 0..bc.ptr.len() - 1 {
        pairs.extend(bc.pairs(bi));
    }
    Some(pairs)
}

/// `P`'s entries by row, both triangles (from its upper triangle): per row
/// the columns ascending, each entry's index into `P`'s values (bucketed
/// by row, then each row sorted; entry `(i, j)` lies in row `i` and,
/// mirrored, in row `j`).
fn p_rows(p: SparseColMatRef<'_, usize, f64>) -> Rows {
    let n = p.ncols();
    let psym = p.symbolic();
    let (pcp, pri) = (psym.col_ptr(), psym.row_idx());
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
    Rows::new(
        f_ptr,
        full.iter().map(|e| e.0).collect(),
        full.iter().map(|e| e.1).collect(),
        n,
    )
}

/// The fill-reducing order (AMD, by faer) of the `nk x nk` pattern of
/// `pairs`, as `perm_inv` (`perm_inv[i]` is the position of unknown `i`).
fn amd_order(nk: usize, pairs: &[(usize, usize)]) -> Option<Vec<usize>> {
    let (k_colptr0, k_rowidx0) = upper_csc(nk, pairs);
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
    Some(perm_inv)
}

/// The reduced matrix stored in the elimination order (upper triangle,
/// CSC), and where each of its parts goes in its values.
struct Positions {
    k_colptr: Vec<usize>,
    k_rowidx: Vec<usize>,
    /// Per entry of `P`, of `A_e` (row-wise), and per diagonal entry.
    p_pos: Vec<usize>,
    e_pos: Vec<usize>,
    diag_pos: Vec<usize>,
    /// Per cone block (`bp_ptr`), the position of each upper pair of its
    /// columns, and those positions without repeats.
    bp_ptr: Vec<usize>,
    bp: Vec<usize>,
    bp_distinct: Vec<usize>,
}

impl Positions {
    fn new(
        nk: usize,
        pairs: &[(usize, usize)],
        perm_inv: &[usize],
        p: SparseColMatRef<'_, usize, f64>,
        eq: &RowCopy,
        bc: &BlockColumns,
    ) -> Self {
        let n = p.ncols();
        let ne = eq.ptr.len() - 1;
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
        let psym = p.symbolic();
        let (pcp, pri) = (psym.col_ptr(), psym.row_idx());
        let mut p_pos = Vec::with_capacity(pri.len());
        for j in 0..n {
            for &i in &pri[pcp[j]..pcp[j + 1]] {
                p_pos.push(pos(i, j));
            }
        }
        let mut e_pos = Vec::with_capacity(eq.col.len());
        for e in 0..ne {
            for &j in eq.row(e) {
                e_pos.push(pos(j, n + e));
            }
        }
        let diag_pos: Vec<usize> = (0..nk).map(|i| pos(i, i)).collect();
        let mut bp_ptr = vec![0];
        let mut bp = Vec::new();
        for bi in 0..bc.ptr.len() - 1 {
            bp.extend(bc.pairs(bi).map(|(ca, cb)| pos(ca, cb)));
            bp_ptr.push(bp.len());
        }
        let mut bp_distinct = bp.clone();
        bp_distinct.sort_unstable();
        bp_distinct.dedup();
        Self {
            k_colptr,
            k_rowidx,
            p_pos,
            e_pos,
            diag_pos,
            bp_ptr,
            bp,
            bp_distinct,
        }
    }

    /// Moves every position to where the factor wants its value
    /// (`map[q]`, see [`Factor::value_map`]).
    fn place(&mut self, map: &[usize]) {
        for v in [
            &mut self.p_pos,
            &mut self.e_pos,
            &mut self.diag_pos,
            &mut self.bp,
            &mut self.bp_distinct,
        ] {
            v.iter_mut().for_each(|q| *q = map[*q]);
        }
        self.bp_distinct.sort_unstable();
    }
}

impl Work {
    /// The vectors for `n` unknowns, `ne` equality and `ni` cone rows, `nk =
    /// n + ne`, the cone `blocks`, their column pointers and `Omega`
    /// pointers.
    fn new(
        n: usize,
        ne: usize,
        ni: usize,
        nk: usize,
        blocks: &[Block],
        bc_ptr: &[usize],
        om_ptr: &[usize],
    ) -> Self {
        let maxb = blocks.iter().map(|b| b.dim).max().unwrap_or(0);
        let maxc = (0..blocks.len())
            .map(|bi| bc_ptr[bi + 1] - bc_ptr[bi])
            .max()
            .unwrap_or(0);
        Self {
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
            factorizations: 0,
        }
    }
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
