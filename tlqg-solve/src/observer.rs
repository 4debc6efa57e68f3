//! Progress reporting: an observer decoupled from the solver.

use std::io::Write;

/// One row of the iteration table.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationRecord {
    /// Iteration number (0 is the initial guess).
    pub iter: usize,
    /// Objective `J` at the iterate.
    pub objective: f64,
    /// Largest constraint violation.
    pub primal_inf: f64,
    /// Largest entry of the Lagrangian gradient.
    pub dual_inf: f64,
    /// Largest complementarity product.
    pub compl: f64,
    /// Exact-penalty weight of the merit function.
    pub penalty: f64,
    /// Step length taken after this row (0 before the first step is known).
    pub step: f64,
    /// Largest entry of the subproblem step.
    pub step_norm: f64,
    /// Hessian regularisation in effect.
    pub regularization: f64,
    /// Interior-point iterations of the conic subproblem.
    pub qp_iterations: u32,
    /// Wall time since the start of the solve (s).
    pub time_s: f64,
}

/// Receives the solver's progress: `init` once, `iter` every iteration,
/// `finish` at the end. Every method has an empty default.
pub trait Observer {
    /// Called before the first iteration with the problem's sizes.
    fn init(&mut self, _n_variables: usize, _n_constraints: usize) {}
    /// Called after every iteration.
    fn iter(&mut self, _record: &IterationRecord) {}
    /// Called once with the final status text.
    fn finish(&mut self, _status: &str, _iterations: usize, _time_s: f64) {}
}

/// An observer that does nothing.
impl Observer for () {}

/// Prints the iteration table (every `every`-th row) to a writer.
pub struct TablePrinter<W: Write> {
    out: W,
    every: usize,
}

impl<W: Write> TablePrinter<W> {
    /// Prints every `every`-th iteration (at least 1) to `out`.
    pub fn new(out: W, every: usize) -> Self {
        Self {
            out,
            every: every.max(1),
        }
    }
}

impl TablePrinter<std::io::Stderr> {
    /// Prints every iteration to standard error.
    pub fn stderr() -> Self {
        Self::new(std::io::stderr(), 1)
    }
}

impl<W: Write> Observer for TablePrinter<W> {
    fn init(&mut self, n: usize, m: usize) {
        let _ = writeln!(self.out, "tlqg SQP: {n} variables, {m} constraint rows");
        let _ = writeln!(
            self.out,
            "{:>4} {:>14} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>8} {:>4} {:>8}",
            "iter",
            "objective",
            "inf_pr",
            "inf_du",
            "compl",
            "penalty",
            "alpha",
            "|d|",
            "reg",
            "qp",
            "time"
        );
    }
    fn iter(&mut self, r: &IterationRecord) {
        if r.iter.is_multiple_of(self.every) {
            let _ = writeln!(
                self.out,
                "{:>4} {:>14.8e} {:>9.2e} {:>9.2e} {:>9.2e} {:>8.1e} {:>8.2e} {:>9.2e} {:>8.1e} {:>4} {:>8.4}",
                r.iter,
                r.objective,
                r.primal_inf,
                r.dual_inf,
                r.compl,
                r.penalty,
                r.step,
                r.step_norm,
                r.regularization,
                r.qp_iterations,
                r.time_s
            );
        }
    }
    fn finish(&mut self, status: &str, iterations: usize, time_s: f64) {
        let _ = writeln!(
            self.out,
            "{status} after {iterations} iterations in {time_s:.4} s"
        );
    }
}
