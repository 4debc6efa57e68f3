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
//! ([`IpmSettings::active_set`]): Newton's method on the
//! optimality conditions with those rows held, usually one to four
//! factorisations instead of about ten interior-point iterations, accepted
//! only if the point passes the interior point's own termination test.
//!
//! The files: `setup.rs` (the pattern analysis, once per pattern),
//! `cones.rs` (the cone algebra and the Nesterov-Todd scaling), `kkt.rs`
//! (the reduced system, its factorisation and the block elimination),
//! `refine.rs` (the Newton solve with iterative refinement on the full
//! system), `predictor_corrector.rs` (the interior-point iterations) and
//! `active.rs` (the active-set step).

mod active;
mod cones;
mod kkt;
mod predictor_corrector;
mod refine;
mod setup;
#[cfg(test)]
mod tests;

use crate::error::{SolveError, invalid, positive};
use crate::qp::{ClarabelBackend, ConicBackend, ConicQp, QpSolution};
use setup::Setup;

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
    /// Numeric factorisations of the reduced system over all subproblems
    /// this backend tried, solved or not: the interior point's, the cold
    /// retries' and the active-set step's, those of its failed attempts
    /// included (the work behind [`IpmBackend::iterations`]).
    pub factorizations: u64,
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
            .field("factorizations", &self.factorizations)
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
            factorizations: 0,
            cold_retries: 0,
            active_set: (0, 0),
            setup: None,
        }
    }
}

impl IpmBackend {
    /// Whether the reduced system of the pattern it holds is factored by
    /// faer's supernodal `LDL^T` (`Some(true)`, dense factors: models with
    /// many states) or the up-looking one (`Some(false)`); `None` before
    /// its first subproblem.
    pub fn supernodal(&self) -> Option<bool> {
        self.setup.as_ref().map(|s| s.ldl.is_supernodal())
    }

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
        if let Some(s) = self.setup.as_mut() {
            self.factorizations += std::mem::take(&mut s.w.factorizations);
        }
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

/// The largest magnitude in `v`; NaN if any entry is NaN (so that a
/// non-finite residual never passes for a small one).
pub(super) fn inf_norm(v: &[f64]) -> f64 {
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
