//! Conic quadratic subproblems behind a small trait, and the Clarabel backend.
//!
//! The SQP hands a backend
//!
//! ```text
//! minimise 1/2 x^T P x + q^T x   subject to   A x + s = b,  s in K
//! ```
//!
//! with `P` given by its upper triangle and `K` a product of zero cones
//! (equalities), non-negative orthants and second-order cones, in row order.
//! Two backends implement the trait: [`IpmBackend`](crate::IpmBackend), the
//! default, an interior point that analyses the (fixed) sparsity pattern
//! once and then only refactors, and Clarabel, its fallback. Another one (a
//! Riccati recursion over the stages, say) plugs in without touching the
//! SQP.

use faer::sparse::SparseColMatRef;

/// One cone of the product `K`, covering the next `dim` rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cone {
    /// `s = 0` (equality rows).
    Zero(usize),
    /// `s >= 0`.
    Nonneg(usize),
    /// `s_0 >= |s_{1..}|_2` over `dim` rows.
    SecondOrder(usize),
}

impl Cone {
    /// Number of rows the cone covers.
    pub fn dim(&self) -> usize {
        match *self {
            Cone::Zero(d) | Cone::Nonneg(d) | Cone::SecondOrder(d) => d,
        }
    }
}

/// A conic QP in the form above.
#[derive(Clone, Copy, Debug)]
pub struct ConicQp<'a> {
    /// Upper triangle of `P` (`n x n`).
    pub p: SparseColMatRef<'a, usize, f64>,
    /// Linear term `q` (length `n`).
    pub q: &'a [f64],
    /// Constraint matrix `A` (`m x n`).
    pub a: SparseColMatRef<'a, usize, f64>,
    /// Right-hand side `b` (length `m`).
    pub b: &'a [f64],
    /// The cones, in row order; their dimensions add up to `m`.
    pub cones: &'a [Cone],
}

/// How a subproblem solve ended.
#[derive(Clone, Debug, PartialEq)]
pub enum QpStatus {
    /// Solved to the backend's tolerances.
    Solved,
    /// Solved to reduced accuracy.
    AlmostSolved,
    /// The subproblem is infeasible or unbounded.
    Infeasible,
    /// The backend failed (numerical error, iteration limit, ...).
    Failed(String),
}

/// A subproblem's primal and dual solution.
#[derive(Clone, Debug, PartialEq)]
pub struct QpSolution {
    /// Primal `x` (length `n`).
    pub x: Vec<f64>,
    /// Duals `z` (length `m`), with `P x + q + A^T z = 0` at a solution.
    pub z: Vec<f64>,
    /// Status.
    pub status: QpStatus,
    /// Interior-point iterations.
    pub iterations: u32,
}

impl QpSolution {
    /// No solution of `qp` (zeros of its sizes), and why.
    pub fn failed(qp: &ConicQp<'_>, why: String) -> Self {
        Self {
            x: vec![0.0; qp.q.len()],
            z: vec![0.0; qp.b.len()],
            status: QpStatus::Failed(why),
            iterations: 0,
        }
    }
}

/// A solver of conic QP subproblems.
pub trait ConicBackend {
    /// Solves `qp`.
    fn solve(&mut self, qp: &ConicQp<'_>) -> QpSolution;
}

/// The [Clarabel](https://clarabel.org) interior-point conic solver.
#[derive(Clone, Debug)]
pub struct ClarabelBackend {
    /// Clarabel's own settings (quiet, no presolve, tolerances `1e-10`, no
    /// iterative refinement by default).
    pub settings: clarabel::solver::DefaultSettings<f64>,
}

impl Default for ClarabelBackend {
    fn default() -> Self {
        let settings = clarabel::solver::DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .max_iter(100)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            // Refinement doubles the cost of every interior-point iteration and
            // buys nothing the SQP needs (measured on paper-car: 76 ms instead of
            // 136 ms of subproblem time, same iterates).
            .iterative_refinement_enable(false)
            .build()
            .expect("valid Clarabel settings");
        Self { settings }
    }
}

fn to_clarabel(m: SparseColMatRef<'_, usize, f64>) -> clarabel::algebra::CscMatrix<f64> {
    let s = m.symbolic();
    clarabel::algebra::CscMatrix::new(
        m.nrows(),
        m.ncols(),
        s.col_ptr().to_vec(),
        s.row_idx().to_vec(),
        m.val().to_vec(),
    )
}

impl ConicBackend for ClarabelBackend {
    fn solve(&mut self, qp: &ConicQp<'_>) -> QpSolution {
        use clarabel::solver::{IPSolver, SolverStatus, SupportedConeT};
        let p = to_clarabel(qp.p);
        let a = to_clarabel(qp.a);
        let cones: Vec<SupportedConeT<f64>> = qp
            .cones
            .iter()
            .map(|c| match *c {
                Cone::Zero(d) => SupportedConeT::ZeroConeT(d),
                Cone::Nonneg(d) => SupportedConeT::NonnegativeConeT(d),
                Cone::SecondOrder(d) => SupportedConeT::SecondOrderConeT(d),
            })
            .collect();
        let mut solver = match clarabel::solver::DefaultSolver::new(
            &p,
            qp.q,
            &a,
            qp.b,
            &cones,
            self.settings.clone(),
        ) {
            Ok(s) => s,
            Err(e) => {
                return QpSolution::failed(qp, e.to_string());
            }
        };
        solver.solve();
        let sol = &solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => QpStatus::Solved,
            SolverStatus::AlmostSolved => QpStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => QpStatus::Infeasible,
            other => QpStatus::Failed(format!("{other:?}")),
        };
        QpSolution {
            x: sol.x.clone(),
            z: sol.z.clone(),
            status,
            iterations: sol.iterations,
        }
    }
}
