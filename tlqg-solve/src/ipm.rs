//! A primal-dual interior-point backend for the SQP's conic subproblems
//! that keeps its sparse factorisation between them.
//!
//! Mehrotra predictor-corrector with Nesterov-Todd scaling for the
//! non-negative orthant and second-order cones. The inequality rows are
//! eliminated, so each iteration factors the quasi-definite reduced system
//!
//! ```text
//! [ P + G^T W^-2 G + d I    A_e^T ] [dx]
//! [ A_e                      -d I ] [dy]
//! ```
//!
//! (`A_e` the equality rows, `G` the rest) by faer's sparse `LDL^T`, with a
//! few steps of iterative refinement against the unregularised matrix. The
//! ordering and symbolic analysis are computed once per sparsity pattern and
//! reused for every later subproblem with that pattern: the SQP's patterns
//! never change, so after the first subproblem an interior-point iteration
//! costs one numeric factorisation, which is O(K) for the block-banded
//! transcription. A subproblem it cannot solve (iteration limit, a failed
//! factorisation, an infeasible or unbounded subproblem) goes to Clarabel.
//!
//! Before a warm start it tries the previous subproblem's active set
//! (`active.rs`, [`IpmSettings::active_set`]): Newton's method on the
//! optimality conditions with those rows held, usually one to four
//! factorisations instead of about ten interior-point iterations, accepted
//! only if the point passes the interior point's own termination test.

mod active;

use crate::error::{SolveError, invalid, positive};
use crate::ldl::Ldl;
use crate::qp::{ClarabelBackend, Cone, ConicBackend, ConicQp, QpSolution, QpStatus};
use crate::sparse::RowPattern;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};

/// Settings of [`IpmBackend`].
#[derive(Clone, Debug, PartialEq)]
pub struct IpmSettings {
    /// Interior-point iteration limit. Default 60.
    pub max_iter: u32,
    /// Relative primal and dual residual tolerance. Default `1e-10`.
    pub tol_feas: f64,
    /// Relative duality-gap tolerance. Default `1e-10`.
    pub tol_gap: f64,
    /// Static regularisation `d` of the reduced system. Default `1e-10`.
    pub regularization: f64,
    /// Most iterative-refinement steps per Newton solve. Default 3.
    pub refinement: usize,
    /// Refinement stops once the Newton system's residual is below this
    /// fraction of the iterate's residuals and complementarity. Default `0.1`.
    pub refinement_ratio: f64,
    /// Whether a subproblem this backend cannot solve goes to Clarabel.
    /// Default `true`.
    pub fallback: bool,
    /// Start each subproblem after the first of a pattern from the previous
    /// one's multipliers (`z`, `y`), with `x = 0` and `s = h` (the slacks at
    /// a zero step), each cone block moved to at least `warm_margin` inside
    /// its cone. Consecutive SQP subproblems differ little, so this saves
    /// a fifth to a quarter of the interior-point iterations on paper-car
    /// (13.2 to 10.6 per subproblem at K = 40); a warm start that fails is
    /// retried cold. Default `true`.
    pub warm_start: bool,
    /// See [`IpmSettings::warm_start`]. Default `1` (the margin of the cold start).
    pub warm_margin: f64,
    /// Before a warm start, try the previous subproblem's active set:
    /// Newton's method on the optimality conditions with those rows (and
    /// cones' boundaries) held, accepted only if the result passes this
    /// backend's termination test with the slacks and multipliers in their
    /// cones and its multipliers at most twice the previous ones; otherwise
    /// the interior point runs as without it. On paper-car at K = 40 it
    /// solves 15 of the 20 warm subproblems (one to four factorisations
    /// each; 135 factorisations in all instead of 221 interior-point
    /// iterations). Default `true`.
    pub active_set: bool,
}

impl Default for IpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 60,
            tol_feas: 1e-10,
            tol_gap: 1e-10,
            regularization: 1e-10,
            refinement: 3,
            refinement_ratio: 0.1,
            fallback: true,
            warm_start: true,
            warm_margin: 1.0,
            active_set: true,
        }
    }
}

impl IpmSettings {
    /// Checks every field: tolerances, regularisation and margins positive
    /// and finite, the refinement ratio in `(0, 1]`, at least one iteration.
    pub fn validate(&self) -> Result<(), SolveError> {
        if self.max_iter == 0 {
            return Err(invalid("ipm.max_iter", 0, "at least 1"));
        }
        positive("ipm.tol_feas", self.tol_feas)?;
        positive("ipm.tol_gap", self.tol_gap)?;
        positive("ipm.regularization", self.regularization)?;
        positive("ipm.warm_margin", self.warm_margin)?;
        if !(self.refinement_ratio > 0.0 && self.refinement_ratio <= 1.0) {
            return Err(invalid(
                "ipm.refinement_ratio",
                self.refinement_ratio,
                "in (0, 1]",
            ));
        }
        Ok(())
    }
}

/// The interior-point backend (see the module documentation), with
/// Clarabel as its fallback.
#[derive(Default)]
pub struct IpmBackend {
    /// Settings.
    pub settings: IpmSettings,
    /// The fallback for subproblems this backend does not solve.
    pub fallback: ClarabelBackend,
    /// Subproblems solved here, and those handed to the fallback.
    pub counts: (usize, usize),
    /// Why the latest subproblem handed to the fallback was not solved here.
    pub last_fallback: Option<String>,
    /// Interior-point iterations over all subproblems solved here (a
    /// subproblem solved by the active-set step counts its Newton
    /// iterations, one factorisation each).
    pub iterations: u64,
    /// Warm starts that failed and were retried cold.
    pub cold_retries: usize,
    /// Subproblems solved by the active-set step (see
    /// [`IpmSettings::active_set`]), and those where it was tried in vain.
    pub active_set: (usize, usize),
    setup: Option<Setup>,
}

impl std::fmt::Debug for IpmBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpmBackend")
            .field("settings", &self.settings)
            .field("counts", &self.counts)
            .field("last_fallback", &self.last_fallback)
            .field("iterations", &self.iterations)
            .field("cold_retries", &self.cold_retries)
            .field("active_set", &self.active_set)
            .field("set_up", &self.setup.is_some())
            .finish()
    }
}

impl Clone for IpmBackend {
    /// The same settings, no cached factorisation.
    fn clone(&self) -> Self {
        Self {
            settings: self.settings.clone(),
            fallback: self.fallback.clone(),
            counts: (0, 0),
            last_fallback: None,
            iterations: 0,
            cold_retries: 0,
            active_set: (0, 0),
            setup: None,
        }
    }
}

impl IpmBackend {
    /// A backend with `settings`, checked.
    pub fn with_settings(settings: IpmSettings) -> Result<Self, SolveError> {
        settings.validate()?;
        Ok(Self {
            settings,
            ..Self::default()
        })
    }
}

impl ConicBackend for IpmBackend {
    /// Solves `qp`; with settings that do not [validate](IpmSettings::validate)
    /// (the fields are public) it solves nothing and says why.
    fn solve(&mut self, qp: &ConicQp<'_>) -> QpSolution {
        if let Err(e) = self.settings.validate() {
            return QpSolution::failed(qp, format!("invalid interior-point settings: {e}"));
        }
        let reuse = self.setup.as_ref().is_some_and(|s| s.matches(qp));
        if !reuse {
            self.setup = Setup::new(qp);
        }
        let out = match self.setup.as_mut() {
            Some(s) => {
                let warm = self.settings.warm_start && s.w.solved;
                match s.solve(qp, &self.settings, warm) {
                    Err(_) if warm => {
                        self.cold_retries += 1;
                        s.solve(qp, &self.settings, false)
                    }
                    other => other,
                }
            }
            None => Err("unsupported subproblem structure".to_string()),
        };
        match out {
            Ok(sol) => {
                if let Some(s) = &self.setup {
                    match s.w.active {
                        Some(true) => self.active_set.0 += 1,
                        Some(false) => self.active_set.1 += 1,
                        None => {}
                    }
                }
                self.counts.0 += 1;
                self.iterations += u64::from(sol.iterations);
                sol
            }
            Err(why) if !self.settings.fallback => QpSolution::failed(qp, why),
            Err(why) => {
                self.last_fallback = Some(why);
                self.counts.1 += 1;
                self.fallback.solve(qp)
            }
        }
    }
}

/// A cone block of the inequality rows: a second-order cone of `dim` rows,
/// or (with `dim == 1`) one non-negative row, which the same formulas
/// cover.
#[derive(Clone, Copy, Debug)]
struct Block {
    start: usize,
    dim: usize,
}

/// Some rows of `A`, row-wise: their pattern, each entry's index into
/// `A`'s values, and those values (gathered per subproblem).
struct Rows {
    pat: RowPattern,
    src: Vec<usize>,
    val: Vec<f64>,
}

impl Rows {
    fn new(ptr: Vec<usize>, col: Vec<usize>, src: Vec<usize>, ncols: usize) -> Self {
        let nnz = col.len();
        Self {
            pat: RowPattern::new(ptr, col, ncols),
            src,
            val: vec![0.0; nnz],
        }
    }

    /// Copies the values of the rows' entries out of `A`'s values.
    fn gather(&mut self, av: &[f64]) {
        for (v, &k) in self.val.iter_mut().zip(&self.src) {
            *v = av[k];
        }
    }

    /// `out = R v`.
    fn mul(&self, v: &[f64], out: &mut [f64]) {
        self.pat.mul(&self.val, v, out);
    }

    /// `out += R^T v`.
    fn t_mul_add(&self, v: &[f64], out: &mut [f64]) {
        self.pat.t_mul_add(&self.val, v, out);
    }
}

/// Everything that depends only on the sparsity pattern and the cones.
struct Setup {
    p_pattern: (Vec<usize>, Vec<usize>),
    a_pattern: (Vec<usize>, Vec<usize>),
    cones: Vec<Cone>,
    n: usize,
    ne: usize,
    ni: usize,
    /// The first `no` inequality rows are the non-negative ones (blocks
    /// `0..no`, one row each, `w_bar = 1`, scaled by `eta[i]`); the rest
    /// are second-order blocks.
    no: usize,
    /// Original row of each equality and each inequality row.
    eq_row: Vec<usize>,
    in_row: Vec<usize>,
    /// The equality rows `A_e` and the cone rows `G`, row-wise.
    eq: Rows,
    ineq: Rows,
    /// `P`, both triangles, row-wise (from its upper triangle).
    p_full: Rows,
    blocks: Vec<Block>,
    /// Per block: its distinct columns (`bc_ptr`), the local column of each
    /// of its `G` entries (`g_loc`, parallel to `g_col`), and the reduced
    /// matrix position of each upper pair of its columns (`bp_ptr`).
    bc_ptr: Vec<usize>,
    g_loc: Vec<usize>,
    bp_ptr: Vec<usize>,
    bp: Vec<usize>,
    /// The distinct positions in `bp`: the only entries of the reduced
    /// matrix that change between the factorisations of one subproblem.
    bp_distinct: Vec<usize>,
    /// The reduced matrix's values (in the factor's pattern, upper
    /// triangle, CSC) and value positions. Between factorisations `kv`
    /// equals `kv_base` outside `bp_distinct`.
    kv: Vec<f64>,
    kv_base: Vec<f64>,
    /// Whether every entry of `kv_base` is finite.
    base_finite: bool,
    /// Dense `G` rows per block (`gd_ptr` into `gdense`).
    gd_ptr: Vec<usize>,
    gdense: Vec<f64>,
    /// Where each block's `Omega` starts in `w.omx`.
    om_ptr: Vec<usize>,
    p_pos: Vec<usize>,
    e_pos: Vec<usize>,
    diag_pos: Vec<usize>,
    /// The factor, and the elimination order (`perm_inv[i]` is the
    /// position of unknown `i`).
    ldl: Ldl,
    perm_inv: Vec<usize>,
    /// Expected pivot signs, in elimination order.
    signs: Vec<i8>,
    w: Work,
    /// The active-set step's vectors.
    a: active::ActiveWork,
}

/// Iteration vectors, allocated once per pattern.
#[derive(Default)]
struct Work {
    /// The subproblem's cone and equality right-hand sides.
    h: Vec<f64>,
    be: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    s: Vec<f64>,
    rx: Vec<f64>,
    ry: Vec<f64>,
    rz: Vec<f64>,
    lam: Vec<f64>,
    wbar: Vec<f64>,
    eta: Vec<f64>,
    ds_rhs: Vec<f64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    dz: Vec<f64>,
    ds: Vec<f64>,
    dxa: Vec<f64>,
    dya: Vec<f64>,
    dza: Vec<f64>,
    dsa: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    rhs: Vec<f64>,
    sol: Vec<f64>,
    /// Each cone block's `Omega` (see [`Setup::factor_omega`]).
    omx: Vec<f64>,
    og: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    f3: Vec<f64>,
    cx: Vec<f64>,
    cy: Vec<f64>,
    cz: Vec<f64>,
    om_t: Vec<f64>,
    /// Whether `x, y, z, s` hold the previous subproblem's solution.
    solved: bool,
    /// One cone's second-order correction.
    corr: Vec<f64>,
    /// Residual of the Newton system below which refinement stops.
    ref_tol: f64,
    /// Whether the latest subproblem was solved by the active-set step
    /// (`None`: not tried).
    active: Option<bool>,
}

fn pattern(m: SparseColMatRef<'_, usize, f64>) -> (Vec<usize>, Vec<usize>) {
    let s = m.symbolic();
    (s.col_ptr().to_vec(), s.row_idx().to_vec())
}

impl Setup {
    fn matches(&self, qp: &ConicQp<'_>) -> bool {
        let same = |pat: &(Vec<usize>, Vec<usize>), m: SparseColMatRef<'_, usize, f64>| {
            let s = m.symbolic();
            pat.0 == s.col_ptr() && pat.1 == s.row_idx()
        };
        self.cones == qp.cones && same(&self.p_pattern, qp.p) && same(&self.a_pattern, qp.a)
    }

    /// The pattern analysis; `None` if the subproblem has a shape this
    /// backend does not take (a lower-triangle entry in `P`, cones that do
    /// not cover the rows).
    fn new(qp: &ConicQp<'_>) -> Option<Self> {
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

    /// What stays fixed during one subproblem: the values of `A_e` and `G`,
    /// the right-hand sides `h` and `be`, and the fixed part of the reduced
    /// matrix: `P`, `A_e`, the regularisation (`kv_base`), and each cone
    /// block's rows of `G` as a dense matrix over its columns (`gdense`).
    fn prepare(&mut self, qp: &ConicQp<'_>, reg: f64) {
        let (n, ne) = (self.n, self.ne);
        self.eq.gather(qp.a.val());
        self.ineq.gather(qp.a.val());
        self.p_full.gather(qp.p.val());
        for (v, &r) in self.w.h.iter_mut().zip(&self.in_row) {
            *v = qp.b[r];
        }
        for (v, &r) in self.w.be.iter_mut().zip(&self.eq_row) {
            *v = qp.b[r];
        }
        let kb = &mut self.kv_base;
        kb.iter_mut().for_each(|v| *v = 0.0);
        for (k, &v) in qp.p.val().iter().enumerate() {
            kb[self.p_pos[k]] += v;
        }
        for (k, &v) in self.eq.val.iter().enumerate() {
            kb[self.e_pos[k]] += v;
        }
        for i in 0..n {
            kb[self.diag_pos[i]] += reg;
        }
        for e in 0..ne {
            kb[self.diag_pos[n + e]] -= reg;
        }
        self.base_finite = kb.iter().all(|v| v.is_finite());
        self.kv.copy_from_slice(&self.kv_base);
        self.gdense.iter_mut().for_each(|v| *v = 0.0);
        for (bi, b) in self.blocks.iter().enumerate() {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let gb = &mut self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            for r in 0..b.dim {
                let row = b.start + r;
                for k in self.ineq.pat.ptr()[row]..self.ineq.pat.ptr()[row + 1] {
                    gb[r * nc + self.g_loc[k]] += self.ineq.val[k];
                }
            }
        }
    }

    /// Fills the reduced matrix with `Omega = W^-2` (identity when
    /// `identity`) over [`Setup::prepare`]'s fixed part, and factors it.
    fn factor(&mut self, identity: bool, reg: f64) -> Result<(), String> {
        let no = self.no;
        // Non-negative rows: Omega = z / s.
        for bi in 0..no {
            self.w.omx[bi] = if identity {
                1.0
            } else {
                let e = self.w.eta[bi];
                1.0 / (e * e)
            };
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(no) {
            let d = b.dim;
            let om = &mut self.w.omx[self.om_ptr[bi]..self.om_ptr[bi] + d * d];
            if identity {
                om.iter_mut().for_each(|v| *v = 0.0);
                for r in 0..d {
                    om[r * d + r] = 1.0;
                }
            } else {
                omega(&self.w.wbar[b.start..b.start + d], self.w.eta[bi], om);
            }
        }
        self.factor_omega(reg)
    }

    /// Fills the reduced matrix with the cone blocks' `Omega` as left in
    /// `w.omx` (block `bi`'s `dim x dim` matrix, row-major, from
    /// `om_ptr[bi]`) over [`Setup::prepare`]'s fixed part, and factors it.
    fn factor_omega(&mut self, reg: f64) -> Result<(), String> {
        let kv = &mut self.kv;
        // Only the cone terms' positions differ from `kv_base`.
        for &p in &self.bp_distinct {
            kv[p] = self.kv_base[p];
        }
        // Non-negative rows: a rank-one term each.
        for bi in 0..self.no {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let gb = &self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            let mut slot = self.bp_ptr[bi];
            let om = self.w.omx[bi];
            for ca in 0..nc {
                let ga = om * gb[ca];
                for &gc in &gb[ca..nc] {
                    kv[self.bp[slot]] += ga * gc;
                    slot += 1;
                }
            }
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(self.no) {
            let nc = self.bc_ptr[bi + 1] - self.bc_ptr[bi];
            let d = b.dim;
            let gb = &self.gdense[self.gd_ptr[bi]..self.gd_ptr[bi + 1]];
            let mut slot = self.bp_ptr[bi];
            let om = &self.w.omx[self.om_ptr[bi]..self.om_ptr[bi] + d * d];
            // og = Omega G_b, then G_b^T og into the upper pairs.
            let og = &mut self.w.og[..d * nc];
            for r in 0..d {
                for c in 0..nc {
                    let mut acc = 0.0;
                    for q in 0..d {
                        acc += om[r * d + q] * gb[q * nc + c];
                    }
                    og[r * nc + c] = acc;
                }
            }
            for ca in 0..nc {
                for cb in ca..nc {
                    let mut acc = 0.0;
                    for r in 0..d {
                        acc += gb[r * nc + ca] * og[r * nc + cb];
                    }
                    kv[self.bp[slot]] += acc;
                    slot += 1;
                }
            }
        }
        if !self.base_finite || self.bp_distinct.iter().any(|&p| !kv[p].is_finite()) {
            return Err("non-finite reduced system".into());
        }
        self.ldl
            .factor(&self.kv, &self.signs, reg.max(1e-12), 1e-13)
            .map_err(|e| format!("LDL^T factorisation failed: {e}"))?;
        Ok(())
    }

    /// Solves the reduced system for `w.rhs` into `w.sol`.
    fn reduced_solve(&mut self) {
        let mut sol = std::mem::take(&mut self.w.sol);
        for (i, &pi) in self.perm_inv.iter().enumerate() {
            sol[pi] = self.w.rhs[i];
        }
        self.ldl.solve(&mut sol);
        for (i, &pi) in self.perm_inv.iter().enumerate() {
            self.w.rhs[i] = sol[pi];
        }
        sol.copy_from_slice(&self.w.rhs);
        self.w.sol = sol;
    }

    /// Solves `[P A_e^T G^T; A_e 0 0; G 0 -W^2] [x; y; z] = [r1; r2; r3]` by
    /// eliminating `z = W^-2 (G x - r3)`.
    #[allow(clippy::too_many_arguments)]
    fn block_solve(
        &mut self,
        r1: &[f64],
        r2: &[f64],
        r3: &[f64],
        x: &mut [f64],
        y: &mut [f64],
        z: &mut [f64],
    ) {
        let n = self.n;
        omega_blocks(&self.blocks, self.no, &self.w.wbar, &self.w.eta, r3, z);
        let mut rhs = std::mem::take(&mut self.w.rhs);
        rhs[..n].copy_from_slice(r1);
        self.ineq.t_mul_add(z, &mut rhs[..n]);
        rhs[n..].copy_from_slice(r2);
        self.w.rhs = rhs;
        self.reduced_solve();
        x.copy_from_slice(&self.w.sol[..n]);
        y.copy_from_slice(&self.w.sol[n..]);
        self.ineq.mul(x, z);
        for i in 0..self.ni {
            z[i] -= r3[i];
        }
        let mut t = std::mem::take(&mut self.w.om_t);
        omega_blocks(&self.blocks, self.no, &self.w.wbar, &self.w.eta, z, &mut t);
        z.copy_from_slice(&t);
        self.w.om_t = t;
    }

    /// One Newton solve (see [`IpmBackend`]): residuals in `w.rx/ry/rz`,
    /// the complementarity right-hand side in `w.ds_rhs`; the direction
    /// lands in `w.dx/dy/dz/ds`.
    fn newton(&mut self, refinement: usize) {
        let (n, ne) = (self.n, self.ne);
        // u = lambda \ d_s (into t1), then t2 = r_z + W u.
        let mut t1 = std::mem::take(&mut self.w.t1);
        let mut t2 = std::mem::take(&mut self.w.t2);
        let no = self.no;
        // Non-negative rows: W = eta, lambda o u = lambda u.
        for i in 0..no {
            t1[i] = self.w.ds_rhs[i] / self.w.lam[i];
            t2[i] = self.w.eta[i] * t1[i] + self.w.rz[i];
        }
        for (bi, b) in self.blocks.iter().enumerate().skip(no) {
            let r = b.start..b.start + b.dim;
            jordan_div(
                &self.w.lam[r.clone()],
                &self.w.ds_rhs[r.clone()],
                &mut t1[r.clone()],
            );
            scale_w(
                &self.w.wbar[r.clone()],
                self.w.eta[bi],
                &t1[r.clone()],
                &mut t2[r.clone()],
            );
            for i in r {
                t2[i] += self.w.rz[i];
            }
        }
        // The full system [P A_e^T G^T; A_e 0 0; G 0 -W^2] [dx; dy; dz] =
        // [-r_x; -r_y; -t2], by the reduced elimination, refined on the full
        // system (the elimination alone loses accuracy in dz where W^-2 is
        // large).
        let mut f1 = std::mem::take(&mut self.w.f1);
        let mut f2 = std::mem::take(&mut self.w.f2);
        let mut f3 = std::mem::take(&mut self.w.f3);
        for i in 0..n {
            f1[i] = -self.w.rx[i];
        }
        for e in 0..ne {
            f2[e] = -self.w.ry[e];
        }
        for i in 0..self.ni {
            f3[i] = -t2[i];
        }
        let (mut dx, mut dy, mut dz) = (
            std::mem::take(&mut self.w.dx),
            std::mem::take(&mut self.w.dy),
            std::mem::take(&mut self.w.dz),
        );
        self.block_solve(&f1, &f2, &f3, &mut dx, &mut dy, &mut dz);
        let scale = 1.0 + inf_norm(&f1).max(inf_norm(&f2)).max(inf_norm(&f3));
        let mut gdx = std::mem::take(&mut self.w.ds);
        for _ in 0..refinement {
            // Residuals of the full system.
            self.p_full.mul(&dx, &mut f1);
            self.eq.t_mul_add(&dy, &mut f1);
            self.ineq.t_mul_add(&dz, &mut f1);
            for i in 0..n {
                f1[i] = -self.w.rx[i] - f1[i];
            }
            self.eq.mul(&dx, &mut f2);
            for e in 0..ne {
                f2[e] = -self.w.ry[e] - f2[e];
            }
            self.ineq.mul(&dx, &mut f3);
            per_block(
                &self.blocks,
                self.no,
                &self.w.wbar,
                &self.w.eta,
                w2_mul,
                |e, v| e * e * v,
                &dz,
                &mut gdx,
            );
            for i in 0..self.ni {
                f3[i] = -t2[i] - (f3[i] - gdx[i]);
            }
            let worst = inf_norm(&f1).max(inf_norm(&f2)).max(inf_norm(&f3));
            if worst <= (1e-15 * scale).max(self.w.ref_tol) {
                break;
            }
            let (mut cx, mut cy, mut cz) = (
                std::mem::take(&mut self.w.cx),
                std::mem::take(&mut self.w.cy),
                std::mem::take(&mut self.w.cz),
            );
            self.block_solve(&f1, &f2, &f3, &mut cx, &mut cy, &mut cz);
            dx.iter_mut().zip(&cx).for_each(|(a, b)| *a += b);
            dy.iter_mut().zip(&cy).for_each(|(a, b)| *a += b);
            dz.iter_mut().zip(&cz).for_each(|(a, b)| *a += b);
            self.w.cx = cx;
            self.w.cy = cy;
            self.w.cz = cz;
        }
        self.w.dx = dx;
        self.w.dy = dy;
        self.w.f1 = f1;
        self.w.f2 = f2;
        self.w.f3 = f3;
        // ds from the linearised primal rows (exact there, whatever the
        // conditioning of W): G dx + ds = -r_z.
        self.ineq.mul(&self.w.dx, &mut gdx);
        for i in 0..self.ni {
            gdx[i] = -self.w.rz[i] - gdx[i];
        }
        self.w.dz = dz;
        self.w.ds = gdx;
        self.w.t1 = t1;
        self.w.t2 = t2;
    }

    /// One subproblem; `warm`: from the previous solution's multipliers
    /// (see [`IpmSettings::warm_start`]). Leaves `w.solved` saying whether
    /// the iterate in `w` is a solution.
    fn solve(
        &mut self,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        warm: bool,
    ) -> Result<QpSolution, String> {
        self.w.solved = false;
        self.prepare(qp, set.regularization);
        let (h, be) = (
            std::mem::take(&mut self.w.h),
            std::mem::take(&mut self.w.be),
        );
        self.w.active = None;
        let mut out = None;
        if warm && set.active_set {
            out = self.active_set(qp, set, &h, &be).map(Ok);
            self.w.active = Some(out.is_some());
        }
        let out = match out {
            Some(o) => o,
            None => self.iterate(qp, set, warm, &h, &be),
        };
        self.w.h = h;
        self.w.be = be;
        self.w.solved = out.is_ok();
        out
    }

    /// The interior-point iterations on the prepared subproblem, with its
    /// cone and equality right-hand sides `h` and `be`.
    fn iterate(
        &mut self,
        qp: &ConicQp<'_>,
        set: &IpmSettings,
        warm: bool,
        h: &[f64],
        be: &[f64],
    ) -> Result<QpSolution, String> {
        let (n, ne, ni) = (self.n, self.ne, self.ni);
        let q = qp.q;
        let reg = set.regularization;
        let nu = self.blocks.len().max(1) as f64;
        let (nq, nb) = (inf_norm(q), inf_norm(qp.b));

        if warm {
            // x = 0, s = h, (y, z) as left by the previous solution, every
            // block moved inside its cone by at least the margin.
            self.w.x.iter_mut().for_each(|v| *v = 0.0);
            self.w.s.copy_from_slice(h);
            let delta = set.warm_margin;
            for blk in &self.blocks {
                for v in [&mut self.w.s, &mut self.w.z] {
                    let m = cone_margin(&v[blk.start..blk.start + blk.dim]);
                    if m.is_nan() || m < delta {
                        v[blk.start] += delta - m;
                    }
                }
            }
            if self
                .w
                .s
                .iter()
                .chain(&self.w.z)
                .chain(&self.w.y)
                .any(|v| !v.is_finite())
            {
                return Err("non-finite warm start".into());
            }
        } else {
            // Initial point: the least-squares solve with W = I, then both
            // s = h - G x and z = G x - h moved into their cones.
            self.factor(true, reg)?;
            {
                let mut rhs = std::mem::take(&mut self.w.rhs);
                rhs[..n].iter_mut().for_each(|v| *v = 0.0);
                self.ineq.t_mul_add(h, &mut rhs[..n]);
                for i in 0..n {
                    rhs[i] -= q[i];
                }
                rhs[n..].copy_from_slice(be);
                self.w.rhs = rhs;
            }
            self.reduced_solve();
            self.w.x.copy_from_slice(&self.w.sol[..n]);
            self.w.y.copy_from_slice(&self.w.sol[n..]);
            let mut gx = std::mem::take(&mut self.w.t1);
            self.ineq.mul(&self.w.x, &mut gx);
            for i in 0..ni {
                self.w.s[i] = h[i] - gx[i];
                self.w.z[i] = gx[i] - h[i];
            }
            self.w.t1 = gx;
            for v in [&mut self.w.s, &mut self.w.z] {
                let margin = self
                    .blocks
                    .iter()
                    .map(|b| cone_margin(&v[b.start..b.start + b.dim]))
                    .fold(f64::INFINITY, f64::min);
                if margin < 1.0 {
                    for blk in &self.blocks {
                        v[blk.start] += 1.0 - margin;
                    }
                }
            }
        }

        for iter in 0..set.max_iter {
            // Residuals.
            let w = &mut self.w;
            let mut rx = std::mem::take(&mut w.rx);
            let mut ry = std::mem::take(&mut w.ry);
            let mut rz = std::mem::take(&mut w.rz);
            self.p_full.mul(&self.w.x, &mut rx);
            let pobj: f64 = (0..n).map(|i| (0.5 * rx[i] + q[i]) * self.w.x[i]).sum();
            for i in 0..n {
                rx[i] += q[i];
            }
            self.eq.t_mul_add(&self.w.y, &mut rx);
            self.ineq.t_mul_add(&self.w.z, &mut rx);
            self.eq.mul(&self.w.x, &mut ry);
            for e in 0..ne {
                ry[e] -= be[e];
            }
            self.ineq.mul(&self.w.x, &mut rz);
            for i in 0..ni {
                rz[i] += self.w.s[i] - h[i];
            }
            let gap: f64 = self.w.s.iter().zip(&self.w.z).map(|(a, b)| a * b).sum();
            let mu = gap / nu;
            let (dres, pres) = (inf_norm(&rx), inf_norm(&ry).max(inf_norm(&rz)));
            self.w.rx = rx;
            self.w.ry = ry;
            self.w.rz = rz;
            if !(dres.is_finite() && pres.is_finite() && gap.is_finite()) {
                return Err("non-finite interior-point iterate".into());
            }
            if dres <= set.tol_feas * (1.0 + nq)
                && pres <= set.tol_feas * (1.0 + nb)
                && gap <= set.tol_gap * (1.0 + pobj.abs())
            {
                let x = self.w.x.clone();
                let mut z = vec![0.0; qp.b.len()];
                for (e, &r) in self.eq_row.iter().enumerate() {
                    z[r] = self.w.y[e];
                }
                for (i, &r) in self.in_row.iter().enumerate() {
                    z[r] = self.w.z[i];
                }
                return Ok(QpSolution {
                    x,
                    z,
                    status: QpStatus::Solved,
                    iterations: iter,
                });
            }
            // The Newton system needs solving only well below the residuals
            // this iteration reduces.
            self.w.ref_tol = set.refinement_ratio * dres.max(pres).max(mu);
            // Scaling.
            let no = self.no;
            for i in 0..no {
                let (si, zi) = (self.w.s[i], self.w.z[i]);
                if !(si > 0.0 && zi > 0.0) {
                    return Err("iterate left its cone".into());
                }
                let eta = (si / zi).sqrt();
                self.w.wbar[i] = 1.0;
                self.w.eta[i] = eta;
                self.w.lam[i] = eta * zi;
            }
            for (bi, blk) in self.blocks.iter().enumerate().skip(no) {
                let r = blk.start..blk.start + blk.dim;
                let Some(eta) = nt_scaling(
                    &self.w.s[r.clone()],
                    &self.w.z[r.clone()],
                    &mut self.w.wbar[r.clone()],
                ) else {
                    return Err("iterate left its cone".into());
                };
                self.w.eta[bi] = eta;
                scale_w(
                    &self.w.wbar[r.clone()],
                    eta,
                    &self.w.z[r.clone()],
                    &mut self.w.lam[r],
                );
            }
            self.factor(false, reg)?;
            // Predictor.
            for i in 0..no {
                let l = self.w.lam[i];
                self.w.ds_rhs[i] = -l * l;
            }
            for blk in &self.blocks[no..] {
                let r = blk.start..blk.start + blk.dim;
                jordan_mul(
                    &self.w.lam[r.clone()],
                    &self.w.lam[r.clone()],
                    &mut self.w.ds_rhs[r.clone()],
                );
                for i in r {
                    self.w.ds_rhs[i] = -self.w.ds_rhs[i];
                }
            }
            // (Not refined: the predictor only sets the centring and the
            // second-order correction; refining it changes no iterate count
            // on paper-car.)
            self.newton(0);
            std::mem::swap(&mut self.w.dx, &mut self.w.dxa);
            std::mem::swap(&mut self.w.dy, &mut self.w.dya);
            std::mem::swap(&mut self.w.dz, &mut self.w.dza);
            std::mem::swap(&mut self.w.ds, &mut self.w.dsa);
            let alpha_a = self
                .max_step(&self.w.s, &self.w.dsa)
                .min(self.max_step(&self.w.z, &self.w.dza))
                .min(1.0);
            let gap_a: f64 = (0..ni)
                .map(|i| {
                    (self.w.s[i] + alpha_a * self.w.dsa[i])
                        * (self.w.z[i] + alpha_a * self.w.dza[i])
                })
                .sum();
            let sigma = if gap > 0.0 {
                (gap_a / gap).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // Corrector: d_s = -lambda o lambda - (W^-1 ds_a) o (W dz_a) + sigma mu e.
            for i in 0..no {
                let eta = self.w.eta[i];
                let (l, ds, dz) = (self.w.lam[i], self.w.dsa[i], self.w.dza[i]);
                self.w.ds_rhs[i] = -l * l - (ds / eta) * (dz * eta) + sigma * mu;
            }
            for (bi, blk) in self.blocks.iter().enumerate().skip(no) {
                let eta = self.w.eta[bi];
                let r = blk.start..blk.start + blk.dim;
                scale_winv(
                    &self.w.wbar[r.clone()],
                    eta,
                    &self.w.dsa[r.clone()],
                    &mut self.w.t1[r.clone()],
                );
                scale_w(
                    &self.w.wbar[r.clone()],
                    eta,
                    &self.w.dza[r.clone()],
                    &mut self.w.t2[r.clone()],
                );
                let corr = &mut self.w.corr[..blk.dim];
                jordan_mul(&self.w.t1[r.clone()], &self.w.t2[r.clone()], corr);
                jordan_mul(
                    &self.w.lam[r.clone()],
                    &self.w.lam[r.clone()],
                    &mut self.w.ds_rhs[r.clone()],
                );
                for (k, i) in r.enumerate() {
                    self.w.ds_rhs[i] = -self.w.ds_rhs[i] - corr[k];
                }
                self.w.ds_rhs[blk.start] += sigma * mu;
            }
            self.newton(set.refinement);
            let alpha = (0.99
                * self
                    .max_step(&self.w.s, &self.w.ds)
                    .min(self.max_step(&self.w.z, &self.w.dz)))
            .min(1.0);
            let w = &mut self.w;
            for i in 0..n {
                w.x[i] += alpha * w.dx[i];
            }
            for e in 0..ne {
                w.y[e] += alpha * w.dy[e];
            }
            for i in 0..ni {
                w.s[i] += alpha * w.ds[i];
                w.z[i] += alpha * w.dz[i];
            }
        }
        Err(format!(
            "no convergence in {} interior-point iterations",
            set.max_iter
        ))
    }

    /// Largest `alpha` with `v + alpha dv` in every cone.
    fn max_step(&self, v: &[f64], dv: &[f64]) -> f64 {
        let no = self.no;
        let mut alpha = f64::INFINITY;
        for (&v, &dv) in v[..no].iter().zip(&dv[..no]) {
            alpha = alpha.min(orthant_step(v, dv));
        }
        for b in &self.blocks[no..] {
            let r = b.start..b.start + b.dim;
            alpha = alpha.min(cone_step(&v[r.clone()], &dv[r]));
        }
        alpha
    }
}

/// The largest magnitude in `v`; NaN if any entry is NaN (so that a
/// non-finite residual never passes for a small one).
fn inf_norm(v: &[f64]) -> f64 {
    // Branch-free, in four lanes: the largest of the magnitudes is the
    // same in any order; NaN is tracked on the side (a NaN magnitude
    // never wins a comparison).
    let (mut m, mut nan) = ([0.0f64; 4], false);
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for k in 0..4 {
            let x = c[k].abs();
            m[k] = if x > m[k] { x } else { m[k] };
            nan |= x.is_nan();
        }
    }
    for &x in chunks.remainder() {
        let x = x.abs();
        m[0] = if x > m[0] { x } else { m[0] };
        nan |= x.is_nan();
    }
    if nan {
        return f64::NAN;
    }
    let (a, b) = (m[0].max(m[1]), m[2].max(m[3]));
    a.max(b)
}

/// `out = op v`, block by block, each block with its own scaling
/// `(w_bar, eta)`; `op(w_bar, eta, v, out)` is inlined at every use, and
/// the first `no` blocks (the non-negative rows, `w_bar = 1`) take the
/// scalar path `scalar(eta, v)`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn per_block(
    blocks: &[Block],
    no: usize,
    wbar: &[f64],
    eta: &[f64],
    op: impl Fn(&[f64], f64, &[f64], &mut [f64]),
    scalar: impl Fn(f64, f64) -> f64,
    v: &[f64],
    out: &mut [f64],
) {
    for ((o, &v), &e) in out[..no].iter_mut().zip(&v[..no]).zip(&eta[..no]) {
        *o = scalar(e, v);
    }
    for (b, &e) in blocks[no..].iter().zip(&eta[no..]) {
        let r = b.start..b.start + b.dim;
        op(&wbar[r.clone()], e, &v[r.clone()], &mut out[r]);
    }
}

/// `out = W^-2 v` over all blocks.
fn omega_blocks(
    blocks: &[Block],
    no: usize,
    wbar: &[f64],
    eta: &[f64],
    v: &[f64],
    out: &mut [f64],
) {
    per_block(blocks, no, wbar, eta, omega_mul, |e, v| v / (e * e), v, out);
}

/// `out = W^2 v = eta^2 (2 w w^T - J) v`.
fn w2_mul(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let wv: f64 = wbar.iter().zip(v).map(|(a, b)| a * b).sum();
    let e2 = eta * eta;
    out[0] = e2 * (2.0 * wbar[0] * wv - v[0]);
    for i in 1..v.len() {
        out[i] = e2 * (2.0 * wbar[i] * wv + v[i]);
    }
}

/// Bucket pointers of `keys` (each below `n`): `ptr[k]..ptr[k + 1]` is
/// where key `k`'s entries go when laid out by key, in order of arrival.
fn starts(n: usize, keys: impl IntoIterator<Item = usize>) -> Vec<usize> {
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
fn upper_csc(n: usize, pairs: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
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

/// `out = P x` for `P` given by its upper triangle (the tests' reference).
#[cfg(test)]
fn sym_upper_mul(p: SparseColMatRef<'_, usize, f64>, x: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|o| *o = 0.0);
    let s = p.symbolic();
    let (cp, ri, v) = (s.col_ptr(), s.row_idx(), p.val());
    for j in 0..p.ncols() {
        for k in cp[j]..cp[j + 1] {
            let i = ri[k];
            out[i] += v[k] * x[j];
            if i != j {
                out[j] += v[k] * x[i];
            }
        }
    }
}

/// `v_0 - |v_1|` (for one row, `v_0`): positive inside the cone.
fn cone_margin(v: &[f64]) -> f64 {
    v[0] - v[1..].iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// The Jordan product `u o v = (u^T v, u_0 v_1 + v_0 u_1)`.
fn jordan_mul(u: &[f64], v: &[f64], out: &mut [f64]) {
    out[0] = u.iter().zip(v).map(|(a, b)| a * b).sum();
    for i in 1..u.len() {
        out[i] = u[0] * v[i] + v[0] * u[i];
    }
}

/// Solves `lambda o u = d` for `u` (the inverse of the arrow matrix).
fn jordan_div(lam: &[f64], d: &[f64], out: &mut [f64]) {
    let l0 = lam[0];
    let l1d1: f64 = lam[1..].iter().zip(&d[1..]).map(|(a, b)| a * b).sum();
    let det = l0 * l0 - lam[1..].iter().map(|a| a * a).sum::<f64>();
    out[0] = (l0 * d[0] - l1d1) / det;
    for i in 1..lam.len() {
        out[i] = (-lam[i] * d[0] + (det / l0) * d[i] + lam[i] * l1d1 / l0) / det;
    }
}

/// Nesterov-Todd scaling point of `(s, z)`: writes the normalised `w_bar`
/// (`w_bar^T J w_bar = 1`) and returns `eta`, so that
/// `W = eta [w0, w1^T; w1, I + w1 w1^T / (1 + w0)]` has `W z = W^-1 s`.
/// `None` if either is not strictly inside the cone.
fn nt_scaling(s: &[f64], z: &[f64], wbar: &mut [f64]) -> Option<f64> {
    let jdot = |v: &[f64]| v[0] * v[0] - v[1..].iter().map(|a| a * a).sum::<f64>();
    let (ss, zz) = (jdot(s), jdot(z));
    if !(ss > 0.0 && zz > 0.0 && s[0] > 0.0 && z[0] > 0.0) {
        return None;
    }
    let (sn, zn) = (ss.sqrt(), zz.sqrt());
    let dot: f64 = s.iter().zip(z).map(|(a, b)| a * b).sum::<f64>() / (sn * zn);
    let gamma = ((1.0 + dot) / 2.0).sqrt();
    wbar[0] = (s[0] / sn + z[0] / zn) / (2.0 * gamma);
    for i in 1..s.len() {
        wbar[i] = (s[i] / sn - z[i] / zn) / (2.0 * gamma);
    }
    Some((ss / zz).sqrt().sqrt())
}

/// `out = W v`.
fn scale_w(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w0 = wbar[0];
    let w1v1: f64 = wbar[1..].iter().zip(&v[1..]).map(|(a, b)| a * b).sum();
    out[0] = eta * (w0 * v[0] + w1v1);
    let c = v[0] + w1v1 / (1.0 + w0);
    for i in 1..v.len() {
        out[i] = eta * (v[i] + c * wbar[i]);
    }
}

/// `out = W^-1 v`.
fn scale_winv(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w0 = wbar[0];
    let w1v1: f64 = wbar[1..].iter().zip(&v[1..]).map(|(a, b)| a * b).sum();
    out[0] = (w0 * v[0] - w1v1) / eta;
    let c = -v[0] + w1v1 / (1.0 + w0);
    for i in 1..v.len() {
        out[i] = (v[i] + c * wbar[i]) / eta;
    }
}

/// `out = W^-2 v = eta^-2 (2 J w w^T J - J) v`.
fn omega_mul(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    // (J w)^T v
    let jw_v = wbar[0] * v[0]
        - wbar[1..]
            .iter()
            .zip(&v[1..])
            .map(|(a, b)| a * b)
            .sum::<f64>();
    let e2 = 1.0 / (eta * eta);
    out[0] = e2 * (2.0 * wbar[0] * jw_v - v[0]);
    for i in 1..v.len() {
        out[i] = e2 * (-2.0 * wbar[i] * jw_v + v[i]);
    }
}

/// `W^-2` as a dense row-major `dim x dim` matrix.
fn omega(wbar: &[f64], eta: f64, out: &mut [f64]) {
    let d = wbar.len();
    let e2 = 1.0 / (eta * eta);
    for r in 0..d {
        let jr = if r == 0 { wbar[0] } else { -wbar[r] };
        for c in 0..d {
            let jc = if c == 0 { wbar[0] } else { -wbar[c] };
            let j = if r != c {
                0.0
            } else if r == 0 {
                1.0
            } else {
                -1.0
            };
            out[r * d + c] = e2 * (2.0 * jr * jc - j);
        }
    }
}

/// Largest `alpha >= 0` with `v + alpha dv >= 0` (`v > 0`).
fn orthant_step(v: f64, dv: f64) -> f64 {
    if dv < 0.0 { -v / dv } else { f64::INFINITY }
}

/// Largest `alpha >= 0` with `v + alpha dv` in the cone (`v` inside it):
/// the first root of `(v + a dv)^T J (v + a dv) = 0`.
fn cone_step(v: &[f64], dv: &[f64]) -> f64 {
    let jdot = |a: &[f64], b: &[f64]| {
        a[0] * b[0] - a[1..].iter().zip(&b[1..]).map(|(x, y)| x * y).sum::<f64>()
    };
    if v.len() == 1 {
        return orthant_step(v[0], dv[0]);
    }
    let (a, b, c) = (jdot(dv, dv), jdot(v, dv), jdot(v, v));
    let disc = b * b - a * c;
    if disc < 0.0 {
        return f64::INFINITY;
    }
    let denom = -b + disc.sqrt();
    if denom <= 0.0 {
        // No root ahead: the ray cannot leave the cone without crossing
        // its boundary (or apex), where the quadratic vanishes.
        return f64::INFINITY;
    }
    c / denom
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::{SparseColMat, Triplet};
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A point strictly inside the cone of dimension `d`.
    fn interior(rng: &mut ChaCha8Rng, d: usize) -> Vec<f64> {
        let mut v: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let tail = v[1..].iter().map(|a| a * a).sum::<f64>().sqrt();
        v[0] = tail + rng.random_range(0.01..1.0);
        v
    }

    proptest! {
        /// The Nesterov-Todd scaling and the Jordan algebra: `W z = W^-1 s`,
        /// `W^2 W^-2 = I`, division inverts the product, and the step to the
        /// boundary lands on it.
        #[test]
        fn cone_algebra_identities(seed in 0u64..10_000, d in 1usize..6) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let (s, z) = (interior(&mut rng, d), interior(&mut rng, d));
            let mut w = vec![0.0; d];
            let eta = nt_scaling(&s, &z, &mut w).expect("interior");
            let jw = w[0] * w[0] - w[1..].iter().map(|a| a * a).sum::<f64>();
            prop_assert!((jw - 1.0).abs() < 1e-9);
            let (mut wz, mut winv_s) = (vec![0.0; d], vec![0.0; d]);
            scale_w(&w, eta, &z, &mut wz);
            scale_winv(&w, eta, &s, &mut winv_s);
            let v: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut a, mut b) = (vec![0.0; d], vec![0.0; d]);
            w2_mul(&w, eta, &v, &mut a);
            omega_mul(&w, eta, &a, &mut b);
            let mut dense = vec![0.0; d * d];
            omega(&w, eta, &mut dense);
            let mut wvw = vec![0.0; d];
            let mut tmp = vec![0.0; d];
            scale_w(&w, eta, &v, &mut tmp);
            scale_w(&w, eta, &tmp, &mut wvw);
            for i in 0..d {
                prop_assert!((wz[i] - winv_s[i]).abs() < 1e-9 * (1.0 + wz[i].abs()));
                prop_assert!((b[i] - v[i]).abs() < 1e-8);
                prop_assert!((wvw[i] - a[i]).abs() < 1e-9 * (1.0 + a[i].abs()));
                let row: f64 = (0..d).map(|j| dense[i * d + j] * a[j]).sum();
                prop_assert!((row - v[i]).abs() < 1e-8);
            }
            let (mut prod, mut back) = (vec![0.0; d], vec![0.0; d]);
            jordan_mul(&wz, &v, &mut prod);
            jordan_div(&wz, &prod, &mut back);
            for i in 0..d {
                prop_assert!((back[i] - v[i]).abs() < 1e-8);
            }
            let dv: Vec<f64> = (0..d).map(|_| rng.random_range(-3.0..1.0)).collect();
            let alpha = cone_step(&s, &dv);
            if alpha.is_finite() {
                let at: Vec<f64> = (0..d).map(|i| s[i] + alpha * dv[i]).collect();
                prop_assert!(cone_margin(&at).abs() < 1e-8 * (1.0 + at[0].abs()));
                let inside: Vec<f64> = (0..d).map(|i| s[i] + 0.9 * alpha * dv[i]).collect();
                prop_assert!(cone_margin(&inside) > 0.0);
            } else {
                let far: Vec<f64> = (0..d).map(|i| s[i] + 1e6 * dv[i]).collect();
                prop_assert!(cone_margin(&far) >= -1e-6 * far[0].abs());
            }
        }
    }

    /// A random feasible conic QP: `n` variables, `ne` equalities, `nn`
    /// non-negative rows and one second-order cone of dimension 3, with a
    /// positive definite `P` (upper triangle).
    struct RandomQp {
        p: SparseColMat<usize, f64>,
        q: Vec<f64>,
        a: SparseColMat<usize, f64>,
        b: Vec<f64>,
        cones: Vec<Cone>,
    }

    fn random_qp(seed: u64, scale: f64) -> RandomQp {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, ne, nn) = (8, 3, 5);
        let m: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let mut pt = Vec::new();
        for j in 0..n {
            for i in 0..=j {
                let mut v: f64 = (0..n).map(|r| m[r][i] * m[r][j]).sum();
                if i == j {
                    v += 0.1;
                }
                pt.push(Triplet::new(i, j, scale * v));
            }
        }
        let rows = ne + nn + 3;
        let x0: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut at = Vec::new();
        let mut b = vec![0.0; rows];
        for r in 0..rows {
            let mut ax = 0.0;
            for j in 0..n {
                if rng.random_range(0.0..1.0) < 0.5 || j == r % n {
                    let v = rng.random_range(-1.0..1.0);
                    at.push(Triplet::new(r, j, v));
                    ax += v * x0[j];
                }
            }
            // b = A x0 + s0 with s0 in the cone (zero on equalities).
            b[r] = ax;
        }
        for r in ne..ne + nn {
            b[r] += rng.random_range(0.0..0.5);
        }
        let s0 = interior(&mut rng, 3);
        for (i, v) in s0.iter().enumerate() {
            b[ne + nn + i] += v;
        }
        RandomQp {
            p: SparseColMat::try_new_from_triplets(n, n, &pt).unwrap(),
            q: (0..n).map(|_| rng.random_range(-2.0..2.0)).collect(),
            a: SparseColMat::try_new_from_triplets(rows, n, &at).unwrap(),
            b,
            cones: vec![Cone::Zero(ne), Cone::Nonneg(nn), Cone::SecondOrder(3)],
        }
    }

    impl RandomQp {
        fn qp(&self) -> ConicQp<'_> {
            ConicQp {
                p: self.p.as_ref(),
                q: &self.q,
                a: self.a.as_ref(),
                b: &self.b,
                cones: &self.cones,
            }
        }
    }

    /// The KKT residuals of `(x, z)` for `qp`: stationarity, primal
    /// (`b - A x` in the cone, equalities exact), dual cone and
    /// complementarity.
    fn kkt(qp: &ConicQp<'_>, x: &[f64], z: &[f64]) -> f64 {
        let n = x.len();
        let mut r = vec![0.0; n];
        sym_upper_mul(qp.p, x, &mut r);
        for i in 0..n {
            r[i] += qp.q[i];
        }
        let a = qp.a;
        let sym = a.symbolic();
        let mut ax = vec![0.0; qp.b.len()];
        for j in 0..n {
            for k in sym.col_ptr()[j]..sym.col_ptr()[j + 1] {
                let i = sym.row_idx()[k];
                r[j] += a.val()[k] * z[i];
                ax[i] += a.val()[k] * x[j];
            }
        }
        let s: Vec<f64> = (0..qp.b.len()).map(|i| qp.b[i] - ax[i]).collect();
        let mut worst = inf_norm(&r);
        let mut row = 0;
        for c in qp.cones {
            let rr = row..row + c.dim();
            match c {
                Cone::Zero(_) => worst = worst.max(inf_norm(&s[rr.clone()])),
                Cone::Nonneg(_) => {
                    for i in rr.clone() {
                        worst = worst.max((-s[i]).max(0.0)).max((-z[i]).max(0.0));
                    }
                }
                Cone::SecondOrder(_) => {
                    worst = worst
                        .max((-cone_margin(&s[rr.clone()])).max(0.0))
                        .max((-cone_margin(&z[rr.clone()])).max(0.0));
                }
            }
            if !matches!(c, Cone::Zero(_)) {
                let gap: f64 = rr.clone().map(|i| s[i] * z[i]).sum();
                worst = worst.max(gap.abs());
            }
            row += c.dim();
        }
        worst
    }

    fn objective(qp: &ConicQp<'_>, x: &[f64]) -> f64 {
        let mut px = vec![0.0; x.len()];
        sym_upper_mul(qp.p, x, &mut px);
        (0..x.len())
            .map(|i| 0.5 * px[i] * x[i] + qp.q[i] * x[i])
            .sum()
    }

    /// A non-finite entry in `P`, in an equality row or in a cone row is
    /// refused before factoring (the cone rows enter only the positions the
    /// factorisations refresh), cold or warm, and the next subproblem of
    /// the pattern, finite again, is solved: each subproblem restores the
    /// whole reduced matrix.
    #[test]
    fn non_finite_entries_are_refused_and_the_next_subproblem_recovers() {
        let mut ipm = IpmBackend {
            settings: IpmSettings {
                fallback: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        let r = random_qp(3, 1.0);
        let ne = match r.cones[0] {
            Cone::Zero(ne) => ne,
            _ => unreachable!("random_qp puts the equalities first"),
        };
        let rows = r.a.symbolic().row_idx().to_vec();
        let eq_entry = rows.iter().position(|&i| i < ne).unwrap();
        let cone_entry = rows.iter().position(|&i| i >= ne).unwrap();
        for (what, in_p, k) in [
            ("P", true, 0),
            ("equality row", false, eq_entry),
            ("cone row", false, cone_entry),
        ] {
            for warm in [false, true] {
                if warm {
                    assert_eq!(ipm.solve(&r.qp()).status, QpStatus::Solved, "{what}");
                } else {
                    ipm.setup = None;
                }
                let (mut p, mut a) = (r.p.clone(), r.a.clone());
                if in_p {
                    p.val_mut()[k] = f64::NAN;
                } else {
                    a.val_mut()[k] = f64::INFINITY;
                }
                let bad = ConicQp {
                    p: p.as_ref(),
                    q: &r.q,
                    a: a.as_ref(),
                    b: &r.b,
                    cones: &r.cones,
                };
                match ipm.solve(&bad).status {
                    QpStatus::Failed(why) => assert!(why.contains("non-finite"), "{what}: {why}"),
                    other => panic!("{what} (warm {warm}): {other:?}"),
                }
                let good = ipm.solve(&r.qp());
                assert_eq!(good.status, QpStatus::Solved, "{what} (warm {warm})");
                assert!(
                    kkt(&r.qp(), &good.x, &good.z) < 1e-8,
                    "{what} (warm {warm})"
                );
            }
        }
    }

    /// Random feasible conic QPs over six orders of magnitude of scale:
    /// solved here (no fallback) to KKT residuals below `1e-8`, at the
    /// solution Clarabel finds.
    #[test]
    fn random_qps_match_clarabel() {
        let mut ipm = IpmBackend {
            settings: IpmSettings {
                fallback: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        let mut clar = ClarabelBackend::default();
        for seed in 0..60 {
            let scale = 10f64.powi((seed % 7) as i32 - 3);
            let r = random_qp(seed, scale);
            let qp = r.qp();
            let a = ipm.solve(&qp);
            let c = clar.solve(&qp);
            assert_eq!(a.status, QpStatus::Solved, "seed {seed}");
            assert_eq!(c.status, QpStatus::Solved, "seed {seed}");
            let res = kkt(&qp, &a.x, &a.z);
            let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
            assert!(res < 1e-8 * size, "seed {seed}: KKT residual {res:e}");
            let (ja, jc) = (objective(&qp, &a.x), objective(&qp, &c.x));
            assert!(
                (ja - jc).abs() < 1e-7 * (1.0 + jc.abs()),
                "seed {seed}: {ja} vs {jc}"
            );
            // The objective is (0.1 scale)-strongly convex, so two points
            // with KKT residuals r are within about sqrt(r size / (0.1 scale))
            // of the solution.
            let r = res.max(kkt(&qp, &c.x, &c.z));
            let tol_x = 10.0 * (r * size / (0.1 * scale)).sqrt() + 1e-12;
            for i in 0..a.x.len() {
                assert!(
                    (a.x[i] - c.x[i]).abs() < tol_x,
                    "seed {seed} x[{i}]: {} vs {} (KKT here {res:e}, Clarabel's {:e})",
                    a.x[i],
                    c.x[i],
                    kkt(&qp, &c.x, &c.z)
                );
            }
        }
        assert_eq!(ipm.counts, (60, 0));
    }

    /// Cones in any order: the non-negative rows are gathered ahead of the
    /// second-order blocks internally, and the answer comes back in the
    /// caller's row order (here bit for bit that of the same rows in the
    /// usual order).
    #[test]
    fn cones_in_any_order_give_the_same_solution() {
        for seed in 0..10 {
            let r = random_qp(seed, 1.0);
            // Rows of r: 3 equalities, 5 non-negative, one 3-row cone.
            // Reordered: 2 non-negative, the cone, the equalities, 3 non-negative.
            let order: Vec<usize> = [3, 4, 8, 9, 10, 0, 1, 2, 5, 6, 7].to_vec();
            let mut at = Vec::new();
            let sym = r.a.symbolic();
            let mut new_of = vec![0; order.len()];
            for (new, &old) in order.iter().enumerate() {
                new_of[old] = new;
            }
            for j in 0..r.a.ncols() {
                for k in sym.col_ptr()[j]..sym.col_ptr()[j + 1] {
                    at.push(Triplet::new(new_of[sym.row_idx()[k]], j, r.a.val()[k]));
                }
            }
            let mixed = RandomQp {
                p: r.p.clone(),
                q: r.q.clone(),
                a: SparseColMat::try_new_from_triplets(order.len(), r.a.ncols(), &at).unwrap(),
                b: order.iter().map(|&o| r.b[o]).collect(),
                cones: vec![
                    Cone::Nonneg(2),
                    Cone::SecondOrder(3),
                    Cone::Zero(3),
                    Cone::Nonneg(3),
                ],
            };
            let a = IpmBackend::default().solve(&r.qp());
            let b = IpmBackend::default().solve(&mixed.qp());
            assert_eq!(a.status, QpStatus::Solved, "seed {seed}");
            assert_eq!(b.status, QpStatus::Solved, "seed {seed}");
            assert_eq!(a.x, b.x, "seed {seed}");
            for (new, &old) in order.iter().enumerate() {
                assert_eq!(a.z[old], b.z[new], "seed {seed} row {old}");
            }
        }
    }

    /// A NaN anywhere makes the norm NaN, wherever it sits (a max that
    /// skipped it let the active-set step's refinement pass a non-finite
    /// Newton step as solved).
    #[test]
    fn inf_norm_propagates_nan() {
        assert_eq!(inf_norm(&[]), 0.0);
        assert_eq!(inf_norm(&[1.0, -3.0, 2.0]), 3.0);
        assert_eq!(inf_norm(&[f64::NEG_INFINITY, 1.0]), f64::INFINITY);
        for v in [
            [f64::NAN, 1.0, 5.0],
            [1.0, f64::NAN, 5.0],
            [1.0, 5.0, f64::NAN],
        ] {
            assert!(inf_norm(&v).is_nan(), "{v:?}");
        }
    }

    /// `upper_csc` is the pattern of the pairs sorted by (column, row)
    /// without duplicates, whatever their order and repetitions.
    #[test]
    fn upper_csc_matches_the_sorted_pairs() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [1usize, 2, 7, 40] {
            let mut pairs: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
            for _ in 0..5 * n {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                pairs.push((a.min(b), a.max(b)));
            }
            let (cp, ri) = upper_csc(n, &pairs);
            let mut sorted = pairs.clone();
            sorted.sort_unstable_by_key(|&(i, j)| (j, i));
            sorted.dedup();
            assert_eq!(ri, sorted.iter().map(|p| p.0).collect::<Vec<_>>());
            for j in 0..n {
                let count = sorted.iter().filter(|p| p.1 == j).count();
                assert_eq!(cp[j + 1] - cp[j], count, "column {j}");
            }
            assert_eq!(cp[0], 0);
        }
    }

    /// The second subproblem of one pattern reuses the first's analysis and
    /// still solves its own values.
    #[test]
    fn reuses_the_pattern_analysis() {
        let mut ipm = IpmBackend::default();
        let r1 = random_qp(7, 1.0);
        let mut r2 = random_qp(7, 1.0);
        r2.q.iter_mut().for_each(|v| *v = -*v);
        let s1 = ipm.solve(&r1.qp());
        assert!(ipm.setup.is_some());
        let s2 = ipm.solve(&r2.qp());
        let c2 = ClarabelBackend::default().solve(&r2.qp());
        assert_eq!(
            (s1.status, s2.status.clone()),
            (QpStatus::Solved, QpStatus::Solved)
        );
        assert!(s1.x != s2.x);
        for i in 0..s2.x.len() {
            assert!((s2.x[i] - c2.x[i]).abs() < 1e-6);
        }
        assert_eq!(ipm.counts, (2, 0));
    }

    /// A sequence of nearby subproblems (as the SQP makes): warm starts give
    /// the cold starts' solutions in fewer interior-point iterations.
    #[test]
    fn warm_starts_solve_nearby_subproblems_in_fewer_iterations() {
        let base = random_qp(11, 1.0);
        let mut warm = IpmBackend::default();
        let mut cold = IpmBackend {
            settings: IpmSettings {
                warm_start: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        for step in 0..12 {
            let mut r = random_qp(11, 1.0);
            let f = 1.0 + 0.02 * step as f64;
            r.q.iter_mut().zip(&base.q).for_each(|(v, b)| *v = f * b);
            r.b.iter_mut()
                .zip(&base.b)
                .for_each(|(v, b)| *v = b + 0.01 * step as f64);
            let (a, c) = (warm.solve(&r.qp()), cold.solve(&r.qp()));
            assert_eq!(
                (&a.status, &c.status),
                (&QpStatus::Solved, &QpStatus::Solved)
            );
            for i in 0..a.x.len() {
                assert!((a.x[i] - c.x[i]).abs() < 1e-6, "step {step} x[{i}]");
            }
        }
        assert_eq!((warm.counts, cold.counts), ((12, 0), (12, 0)));
        assert_eq!(warm.cold_retries, 0);
        assert!(
            warm.iterations < cold.iterations,
            "warm {} vs cold {}",
            warm.iterations,
            cold.iterations
        );
    }

    /// A sequence of nearby subproblems, as the SQP makes, with the
    /// active-set step on and off: the same solutions (each to KKT
    /// residuals below `1e-8`), most of them after the first found by the
    /// step, among them some with the cone on its boundary.
    #[test]
    fn the_active_set_step_solves_nearby_subproblems() {
        let mut on = IpmBackend {
            settings: IpmSettings {
                fallback: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        let mut off = IpmBackend {
            settings: IpmSettings {
                fallback: false,
                active_set: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        let mut cone_hits = 0;
        for seed in [11u64, 12, 13, 14] {
            let base = random_qp(seed, 1.0);
            on.setup = None;
            let hits0 = on.active_set.0;
            for step in 0..10 {
                let mut r = random_qp(seed, 1.0);
                let f = 1.0 + 0.01 * step as f64;
                r.q.iter_mut().zip(&base.q).for_each(|(v, b)| *v = f * b);
                r.b.iter_mut()
                    .zip(&base.b)
                    .for_each(|(v, b)| *v = b + 0.002 * step as f64);
                let before = on.active_set.0;
                let (a, c) = (on.solve(&r.qp()), off.solve(&r.qp()));
                assert_eq!(
                    (&a.status, &c.status),
                    (&QpStatus::Solved, &QpStatus::Solved),
                    "seed {seed} step {step}"
                );
                let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
                let res = kkt(&r.qp(), &a.x, &a.z);
                assert!(res < 1e-8 * size, "seed {seed} step {step}: KKT {res:e}");
                // As in `random_qps_match_clarabel`: within the distance
                // the two KKT residuals allow.
                let r = res.max(kkt(&r.qp(), &c.x, &c.z));
                let tol_x = 10.0 * (r * size / 0.1).sqrt() + 1e-12;
                for i in 0..a.x.len() {
                    assert!(
                        (a.x[i] - c.x[i]).abs() < tol_x,
                        "seed {seed} step {step} x[{i}]: {} vs {}",
                        a.x[i],
                        c.x[i]
                    );
                }
                let cone_z = &a.z[a.z.len() - 3..];
                if on.active_set.0 > before && cone_z[0] > 1e-6 {
                    cone_hits += 1;
                }
            }
            assert!(
                on.active_set.0 - hits0 >= 5,
                "seed {seed}: {} of 9 by the active-set step",
                on.active_set.0 - hits0
            );
        }
        assert!(cone_hits > 0, "no active-set step with the cone active");
        assert_eq!(off.active_set, (0, 0));
        assert!(on.iterations < off.iterations);
    }

    /// Where the active set changes (the cost reversed), the step's
    /// updates or the interior point find the new one: the solution is
    /// the cold start's.
    #[test]
    fn a_changed_active_set_still_gives_the_solution() {
        for seed in 0..20 {
            let r1 = random_qp(seed, 1.0);
            let mut r2 = random_qp(seed, 1.0);
            r2.q.iter_mut().for_each(|v| *v = -*v);
            let mut ipm = IpmBackend {
                settings: IpmSettings {
                    fallback: false,
                    ..IpmSettings::default()
                },
                ..IpmBackend::default()
            };
            assert_eq!(ipm.solve(&r1.qp()).status, QpStatus::Solved);
            let a = ipm.solve(&r2.qp());
            let c = ClarabelBackend::default().solve(&r2.qp());
            assert_eq!(a.status, QpStatus::Solved, "seed {seed}");
            let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
            assert!(kkt(&r2.qp(), &a.x, &a.z) < 1e-8 * size, "seed {seed}");
            let (ja, jc) = (objective(&r2.qp(), &a.x), objective(&r2.qp(), &c.x));
            assert!(
                (ja - jc).abs() < 1e-7 * (1.0 + jc.abs()),
                "seed {seed}: {ja} vs {jc}"
            );
            assert_eq!(ipm.active_set.0 + ipm.active_set.1, 1, "seed {seed}");
        }
    }

    /// Bad settings are an error that names the field, at construction and
    /// (the fields being public) at every solve.
    #[test]
    fn bad_settings_are_rejected() {
        for (set, field) in [
            (
                IpmSettings {
                    max_iter: 0,
                    ..IpmSettings::default()
                },
                "ipm.max_iter",
            ),
            (
                IpmSettings {
                    tol_feas: -1.0,
                    ..IpmSettings::default()
                },
                "ipm.tol_feas",
            ),
            (
                IpmSettings {
                    tol_gap: f64::NAN,
                    ..IpmSettings::default()
                },
                "ipm.tol_gap",
            ),
            (
                IpmSettings {
                    regularization: 0.0,
                    ..IpmSettings::default()
                },
                "ipm.regularization",
            ),
            (
                IpmSettings {
                    warm_margin: f64::INFINITY,
                    ..IpmSettings::default()
                },
                "ipm.warm_margin",
            ),
            (
                IpmSettings {
                    refinement_ratio: 2.0,
                    ..IpmSettings::default()
                },
                "ipm.refinement_ratio",
            ),
        ] {
            let err = IpmBackend::with_settings(set.clone())
                .unwrap_err()
                .to_string();
            assert!(err.contains(field), "{err}");
            let mut b = IpmBackend {
                settings: set,
                ..IpmBackend::default()
            };
            let r = random_qp(3, 1.0);
            match b.solve(&r.qp()).status {
                QpStatus::Failed(why) => assert!(why.contains(field), "{why}"),
                other => panic!("{field}: {other:?}"),
            }
        }
        assert!(IpmBackend::with_settings(IpmSettings::default()).is_ok());
    }

    /// An infeasible subproblem is not solved here: with the fallback,
    /// Clarabel says it is infeasible; without, the status says why.
    #[test]
    fn infeasible_subproblems_go_to_the_fallback() {
        // x >= 1 and x <= -1.
        let p = SparseColMat::try_new_from_triplets(1, 1, &[Triplet::new(0, 0, 1.0)]).unwrap();
        let a = SparseColMat::try_new_from_triplets(
            2,
            1,
            &[Triplet::new(0, 0, -1.0), Triplet::new(1, 0, 1.0)],
        )
        .unwrap();
        let (q, b, cones) = (vec![0.0], vec![-1.0, -1.0], vec![Cone::Nonneg(2)]);
        let qp = ConicQp {
            p: p.as_ref(),
            q: &q,
            a: a.as_ref(),
            b: &b,
            cones: &cones,
        };
        let mut ipm = IpmBackend::default();
        assert_eq!(ipm.solve(&qp).status, QpStatus::Infeasible);
        assert_eq!(ipm.counts, (0, 1));
        assert!(ipm.last_fallback.is_some());
        ipm.settings.fallback = false;
        assert!(matches!(ipm.solve(&qp).status, QpStatus::Failed(_)));
    }
}
