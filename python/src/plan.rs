//! `tlqg.Plan`, `tlqg.plan` and `tlqg.plan_many`: solving a scenario's
//! problem as `tlqg plan` does (`solve`, then the LQR policy around the
//! plan with the scenario's weights).

use crate::convert::{array, array_data, int_arg, solve_error};
use crate::scenario::PyScenario;
use nalgebra::{SMatrix, SVector};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};
use rayon::prelude::*;
use tlqg::scenario::{Built, Scenario};
use tlqg::solve::{IpmBackend, Multipliers, Plan, Residuals, Status, TablePrinter, Timings};
use tlqg_model::Dynamics;

/// Constraint margins and KKT residuals of a plan (as `plan.json`'s).
#[derive(Clone, Debug, PartialEq)]
pub struct ResidualData {
    /// Largest `|x_t - f(x_{t-1}, u_{t-1})|`.
    pub dynamics: f64,
    /// Largest entry of `P+_t - Phi(..)`.
    pub covariance: f64,
    /// `r_g - |x_K - x_g|`, if there is a goal.
    pub goal_margin: Option<f64>,
    /// `r_u - |u_t|`, `t = 0..K-1` (empty without a control radius).
    pub control_margin: Vec<f64>,
    /// Row-major (zones, K): `|p(x_t) - o_j| - rho_j`, `t = 1..K`.
    pub keep_out_margin: Vec<f64>,
    /// Number of zones with margins (the rows of `keep_out_margin`).
    pub zones: usize,
    /// Per zone, the least margin of the straight segments between planned positions.
    pub keep_out_segment_margin: Vec<f64>,
    /// Largest constraint violation.
    pub primal_inf: f64,
    /// Largest entry of the Lagrangian gradient.
    pub dual_inf: f64,
    /// Largest complementarity product.
    pub compl: f64,
}

/// The solver's iteration log, one entry per iteration (0 is the guess).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct History {
    /// Objective `J`.
    pub objective: Vec<f64>,
    /// Largest constraint violation.
    pub primal_inf: Vec<f64>,
    /// Largest entry of the Lagrangian gradient.
    pub dual_inf: Vec<f64>,
    /// Largest complementarity product.
    pub compl: Vec<f64>,
    /// Step length taken after the row.
    pub step: Vec<f64>,
    /// Wall time since the start of the solve (s).
    pub time_s: Vec<f64>,
}

/// A plan with its dimensions erased (row-major arrays), so that one
/// Python class serves every model kind.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanData {
    /// The scenario's name.
    pub scenario: String,
    /// The model kind.
    pub model: String,
    /// How the solve ended, as the CLI prints it.
    pub status: String,
    /// The status as a short code (`converged`, `iteration_limit`, ...).
    pub status_kind: String,
    /// Whether the solve converged.
    pub converged: bool,
    /// Objective `J`.
    pub objective: f64,
    /// SQP iterations of the attempt that gave the plan.
    pub iterations: usize,
    /// Starts tried.
    pub attempts: usize,
    /// SQP iterations over all attempts.
    pub total_iterations: usize,
    /// Feasibility restoration phases of the attempt that gave the plan.
    pub restorations: usize,
    /// Seconds: total, evaluation, subproblem, line search.
    pub timings: [f64; 4],
    /// States.
    pub nx: usize,
    /// Controls.
    pub nu: usize,
    /// Horizon `K`.
    pub k: usize,
    /// (K+1, nx).
    pub states: Vec<f64>,
    /// (K, nu).
    pub controls: Vec<f64>,
    /// (K+1, nx, nx) posterior covariances.
    pub covariances: Vec<f64>,
    /// (K+1, nx, nx) prior covariances.
    pub priors: Vec<f64>,
    /// (K, nu, nx) LQR gains, when the policy could be formed.
    pub gains: Option<Vec<f64>>,
    /// Why the policy could not be formed, if it could not.
    pub policy_error: Option<String>,
    /// Margins and residuals.
    pub residuals: ResidualData,
    /// The iteration log.
    pub history: History,
}

fn rows<const N: usize>(v: &[SVector<f64, N>]) -> Vec<f64> {
    v.iter().flat_map(|x| x.iter().copied()).collect()
}

fn mats<const R: usize, const C: usize>(v: &[SMatrix<f64, R, C>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len() * R * C);
    for m in v {
        for i in 0..R {
            for j in 0..C {
                out.push(m[(i, j)]);
            }
        }
    }
    out
}

fn from_rows<const N: usize>(v: &[f64]) -> Vec<SVector<f64, N>> {
    v.chunks_exact(N).map(SVector::from_row_slice).collect()
}

fn from_mats<const R: usize, const C: usize>(v: &[f64]) -> Vec<SMatrix<f64, R, C>> {
    v.chunks_exact(R * C).map(SMatrix::from_row_slice).collect()
}

/// A short, stable code for a status.
fn status_kind(s: &Status) -> &'static str {
    match s {
        Status::Converged => "converged",
        Status::IterationLimit => "iteration_limit",
        Status::TimeLimit => "time_limit",
        Status::LocallyInfeasible(_) => "locally_infeasible",
        Status::NonFiniteEvaluation { .. } => "non_finite_evaluation",
        Status::LineSearchFailed => "line_search_failed",
        Status::Stalled { .. } => "stalled",
        Status::SubproblemFailed(_) => "subproblem_failed",
        _ => "other",
    }
}

impl PlanData {
    /// A solved plan of `b`, with the LQR gains from `b`'s weights.
    pub fn new<M, const NX: usize, const NU: usize>(
        b: &Built<M, NX, NU>,
        plan: &Plan<NX, NU>,
    ) -> Self
    where
        M: Dynamics<NX, NU>,
    {
        let (gains, policy_error) = match b.policy(plan) {
            Ok(p) => (Some(mats(&p.gains)), None),
            Err(e) => (None, Some(e.to_string())),
        };
        let r = &plan.residuals;
        let h = &plan.history;
        let t = &plan.timings;
        PlanData {
            scenario: b.name.clone(),
            model: b.problem.model().dynamics().name().to_string(),
            status: plan.status.to_string(),
            status_kind: status_kind(&plan.status).to_string(),
            converged: plan.status.is_converged(),
            objective: plan.objective,
            iterations: plan.iterations,
            attempts: plan.attempts,
            total_iterations: plan.total_iterations,
            restorations: plan.restorations,
            timings: [t.total, t.evaluation, t.subproblem, t.line_search],
            nx: NX,
            nu: NU,
            k: plan.horizon(),
            states: rows(&plan.states),
            controls: rows(&plan.controls),
            covariances: mats(&plan.covariances),
            priors: mats(&plan.priors),
            gains,
            policy_error,
            residuals: ResidualData {
                dynamics: r.dynamics,
                covariance: r.covariance,
                goal_margin: r.goal_margin,
                control_margin: r.control_margin.clone(),
                keep_out_margin: r.keep_out_margin.iter().flatten().copied().collect(),
                zones: r.keep_out_margin.len(),
                keep_out_segment_margin: r.keep_out_segment_margin.clone(),
                primal_inf: r.primal_inf,
                dual_inf: r.dual_inf,
                compl: r.compl,
            },
            history: History {
                objective: h.iter().map(|r| r.objective).collect(),
                primal_inf: h.iter().map(|r| r.primal_inf).collect(),
                dual_inf: h.iter().map(|r| r.dual_inf).collect(),
                compl: h.iter().map(|r| r.compl).collect(),
                step: h.iter().map(|r| r.step).collect(),
                time_s: h.iter().map(|r| r.time_s).collect(),
            },
        }
    }

    /// The plan for `b`'s problem again, with what a simulation reads:
    /// states, controls, covariances, objective and residuals. The
    /// iteration log and the multipliers are left empty, and the status is
    /// `Converged` or `IterationLimit` after `converged` (execution does
    /// not read the status).
    pub fn to_plan<M, const NX: usize, const NU: usize>(
        &self,
        b: &Built<M, NX, NU>,
    ) -> Result<Plan<NX, NU>, String>
    where
        M: Dynamics<NX, NU>,
    {
        let kind = b.problem.model().dynamics().name();
        if self.model != kind || self.nx != NX || self.nu != NU {
            return Err(format!(
                "the plan is for a {} model (nx = {}, nu = {}) but the scenario's is a {kind} model (nx = {NX}, nu = {NU})",
                self.model, self.nx, self.nu
            ));
        }
        let k = b.problem.horizon();
        if self.k != k {
            return Err(format!(
                "the plan has horizon {} but the scenario's is {k}",
                self.k
            ));
        }
        let states = from_rows::<NX>(&self.states);
        if states[0] != *b.problem.start() {
            return Err(format!(
                "the plan starts at {:?} but the scenario at {:?}",
                states[0].as_slice(),
                b.problem.start().as_slice()
            ));
        }
        let r = &self.residuals;
        let zones = r.zones;
        Ok(Plan {
            status: if self.converged {
                Status::Converged
            } else {
                Status::IterationLimit
            },
            objective: self.objective,
            iterations: self.iterations,
            attempts: self.attempts,
            total_iterations: self.total_iterations,
            restorations: self.restorations,
            states,
            controls: from_rows::<NU>(&self.controls),
            covariances: from_mats::<NX, NX>(&self.covariances),
            priors: from_mats::<NX, NX>(&self.priors),
            multipliers: Multipliers::default(),
            residuals: Residuals {
                dynamics: r.dynamics,
                covariance: r.covariance,
                goal_margin: r.goal_margin,
                control_margin: r.control_margin.clone(),
                keep_out_margin: if zones == 0 {
                    Vec::new()
                } else {
                    r.keep_out_margin
                        .chunks_exact(k)
                        .map(<[f64]>::to_vec)
                        .collect()
                },
                keep_out_segment_margin: r.keep_out_segment_margin.clone(),
                primal_inf: r.primal_inf,
                dual_inf: r.dual_inf,
                compl: r.compl,
            },
            history: Vec::new(),
            timings: Timings {
                total: self.timings[0],
                evaluation: self.timings[1],
                subproblem: self.timings[2],
                line_search: self.timings[3],
            },
        })
    }
}

/// Solves `b`'s problem as `tlqg plan` does (with the iteration table on
/// standard error when `verbose`).
pub fn solve_built<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    verbose: bool,
) -> Result<PlanData, String>
where
    M: Dynamics<NX, NU> + Clone,
{
    let plan = if verbose {
        tlqg::solve::solve_observed(
            &b.problem,
            &b.solver,
            &mut TablePrinter::stderr(),
            &mut IpmBackend::default(),
        )
    } else {
        tlqg::solve::solve(&b.problem, &b.solver)
    }
    .map_err(|e| e.to_string())?;
    Ok(PlanData::new(b, &plan))
}

/// Solves a scenario (any model kind).
pub fn solve_scenario(s: &Scenario, verbose: bool) -> Result<PlanData, String> {
    tlqg::with_built!(s, |b| solve_built(b, verbose))
}

/// A plan: the nominal trajectory, its covariances, the LQR gains, how
/// the solve ended, margins and residuals. Arrays are numpy copies.
#[pyclass(frozen, module = "tlqg._tlqg", name = "Plan")]
#[derive(Clone, Debug)]
pub struct PyPlan {
    /// The plan.
    pub data: PlanData,
}

/// The `key` item of the state dict `d`.
fn item<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("plan state: missing {key:?}")))
}

fn get<'py, T: for<'a> FromPyObject<'a, 'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T> {
    item(d, key)?
        .extract()
        .map_err(|_| PyValueError::new_err(format!("plan state: {key:?} has the wrong type")))
}

#[pymethods]
impl PyPlan {
    /// The scenario's name.
    #[getter]
    fn scenario(&self) -> String {
        self.data.scenario.clone()
    }
    /// The model kind.
    #[getter]
    fn model(&self) -> String {
        self.data.model.clone()
    }
    /// How the solve ended, e.g. `converged`, `iteration limit reached`,
    /// `locally infeasible: goal ball violated by ...` (as `tlqg plan`).
    #[getter]
    fn status(&self) -> String {
        self.data.status.clone()
    }
    /// The status as a short code: `converged`, `iteration_limit`,
    /// `time_limit`, `locally_infeasible`, `non_finite_evaluation`,
    /// `line_search_failed`, `stalled`, `subproblem_failed` (`other` for
    /// statuses added later).
    #[getter]
    fn status_kind(&self) -> String {
        self.data.status_kind.clone()
    }
    /// Whether the solve converged.
    #[getter]
    fn converged(&self) -> bool {
        self.data.converged
    }
    /// Objective `J`, as a `tlqg.Objective`: a float that prints to 8
    /// significant digits as `tlqg plan` reports it (`repr` and `float()`
    /// give every digit).
    #[getter]
    fn objective<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("tlqg._objective")?
            .getattr("Objective")?
            .call1((self.data.objective,))
    }
    /// SQP iterations of the attempt that gave this plan.
    #[getter]
    fn iterations(&self) -> usize {
        self.data.iterations
    }
    /// Starts tried (1 unless the default guess failed or `multistart`).
    #[getter]
    fn attempts(&self) -> usize {
        self.data.attempts
    }
    /// Feasibility restoration phases of the attempt that gave the plan.
    #[getter]
    fn restorations(&self) -> usize {
        self.data.restorations
    }
    /// SQP iterations over all starts.
    #[getter]
    fn total_iterations(&self) -> usize {
        self.data.total_iterations
    }
    /// Wall time of the whole solve (s).
    #[getter]
    fn solve_time(&self) -> f64 {
        self.data.timings[0]
    }
    /// Seconds: `total`, `evaluation`, `subproblem`, `line_search`.
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in ["total", "evaluation", "subproblem", "line_search"]
            .iter()
            .zip(self.data.timings)
        {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
    /// Horizon `K`.
    #[getter]
    fn horizon(&self) -> usize {
        self.data.k
    }
    /// Number of states.
    #[getter]
    fn nx(&self) -> usize {
        self.data.nx
    }
    /// Number of controls.
    #[getter]
    fn nu(&self) -> usize {
        self.data.nu
    }
    /// Nominal states `x^p_0 .. x^p_K`, shape (K+1, nx).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = &self.data;
        Ok(array(py, &[d.k + 1, d.nx], d.states.clone())?.into_any())
    }
    /// Nominal controls `u^p_0 .. u^p_{K-1}`, shape (K, nu).
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = &self.data;
        Ok(array(py, &[d.k, d.nu], d.controls.clone())?.into_any())
    }
    /// Posterior covariances `P+_0 .. P+_K`, shape (K+1, nx, nx).
    #[getter]
    fn covariances<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = &self.data;
        Ok(array(py, &[d.k + 1, d.nx, d.nx], d.covariances.clone())?.into_any())
    }
    /// Prior covariances `P-_0 .. P-_K` (`P-_0 = P+_0`), shape (K+1, nx, nx).
    #[getter]
    fn priors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = &self.data;
        Ok(array(py, &[d.k + 1, d.nx, d.nx], d.priors.clone())?.into_any())
    }
    /// LQR gains `L_0 .. L_{K-1}` of `u_t = u^p_t - L_t (xhat_t - x^p_t)`,
    /// shape (K, nu, nx); None when the policy could not be formed
    /// (`policy_error` says why).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let d = &self.data;
        d.gains
            .as_ref()
            .map(|g| Ok(array(py, &[d.k, d.nu, d.nx], g.clone())?.into_any()))
            .transpose()
    }
    /// Why the LQR policy could not be formed (None when it was).
    #[getter]
    fn policy_error(&self) -> Option<String> {
        self.data.policy_error.clone()
    }
    /// Margins (positive when a constraint holds with room) and KKT
    /// residuals: `dynamics`, `covariance`, `goal_margin` (float or None),
    /// `control_margin` (K,), `keep_out_margin` (zones, K),
    /// `keep_out_segment_margin` (zones,), `primal_inf`, `dual_inf`, `compl`.
    #[getter]
    fn residuals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.data.residuals;
        let k = self.data.k;
        let d = PyDict::new(py);
        d.set_item("dynamics", r.dynamics)?;
        d.set_item("covariance", r.covariance)?;
        d.set_item("goal_margin", r.goal_margin)?;
        d.set_item(
            "control_margin",
            array(py, &[r.control_margin.len()], r.control_margin.clone())?,
        )?;
        d.set_item(
            "keep_out_margin",
            array(py, &[r.zones, k], r.keep_out_margin.clone())?,
        )?;
        d.set_item(
            "keep_out_segment_margin",
            array(
                py,
                &[r.keep_out_segment_margin.len()],
                r.keep_out_segment_margin.clone(),
            )?,
        )?;
        d.set_item("primal_inf", r.primal_inf)?;
        d.set_item("dual_inf", r.dual_inf)?;
        d.set_item("compl", r.compl)?;
        Ok(d)
    }
    /// The iteration log of the attempt that gave the plan, as arrays of
    /// one entry per iteration (0 is the guess): `objective`, `primal_inf`,
    /// `dual_inf`, `compl`, `step`, `time_s`.
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let h = &self.data.history;
        let d = PyDict::new(py);
        for (k, v) in [
            ("objective", &h.objective),
            ("primal_inf", &h.primal_inf),
            ("dual_inf", &h.dual_inf),
            ("compl", &h.compl),
            ("step", &h.step),
            ("time_s", &h.time_s),
        ] {
            d.set_item(k, array(py, &[v.len()], v.clone())?)?;
        }
        Ok(d)
    }

    /// Everything, as a dict of numbers, strings and numpy arrays (what
    /// pickling stores).
    fn to_dict<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let d = PyDict::new(py);
        for key in [
            "scenario",
            "model",
            "status",
            "status_kind",
            "converged",
            "objective",
            "iterations",
            "attempts",
            "total_iterations",
            "restorations",
            "timings",
            "horizon",
            "nx",
            "nu",
            "states",
            "controls",
            "covariances",
            "priors",
            "gains",
            "policy_error",
            "residuals",
            "history",
        ] {
            d.set_item(key, slf.getattr(key)?)?;
        }
        Ok(d)
    }

    /// The inverse of `to_dict` (unpickling), with every shape checked.
    #[staticmethod]
    fn _from_dict(d: &Bound<'_, PyDict>) -> PyResult<Self> {
        let (k, nx, nu): (usize, usize, usize) = (get(d, "horizon")?, get(d, "nx")?, get(d, "nu")?);
        let timings: Bound<'_, PyDict> = get(d, "timings")?;
        let residuals: Bound<'_, PyDict> = get(d, "residuals")?;
        let history: Bound<'_, PyDict> = get(d, "history")?;
        let seg: Bound<'_, PyAny> = item(&residuals, "keep_out_segment_margin")?;
        let zones = seg.len()?;
        let hist = |key: &str| -> PyResult<Vec<f64>> {
            let a = item(&history, key)?;
            let n = a.len()?;
            array_data(&a, key, &[n])
        };
        let gains: Option<Bound<'_, PyAny>> = get(d, "gains")?;
        let data = PlanData {
            scenario: get(d, "scenario")?,
            model: get(d, "model")?,
            status: get(d, "status")?,
            status_kind: get(d, "status_kind")?,
            converged: get(d, "converged")?,
            objective: get(d, "objective")?,
            iterations: get(d, "iterations")?,
            attempts: get(d, "attempts")?,
            total_iterations: get(d, "total_iterations")?,
            restorations: get(d, "restorations")?,
            timings: [
                get(&timings, "total")?,
                get(&timings, "evaluation")?,
                get(&timings, "subproblem")?,
                get(&timings, "line_search")?,
            ],
            nx,
            nu,
            k,
            states: array_data(&item(d, "states")?, "states", &[k + 1, nx])?,
            controls: array_data(&item(d, "controls")?, "controls", &[k, nu])?,
            covariances: array_data(&item(d, "covariances")?, "covariances", &[k + 1, nx, nx])?,
            priors: array_data(&item(d, "priors")?, "priors", &[k + 1, nx, nx])?,
            gains: gains
                .map(|g| array_data(&g, "gains", &[k, nu, nx]))
                .transpose()?,
            policy_error: get(d, "policy_error")?,
            residuals: ResidualData {
                dynamics: get(&residuals, "dynamics")?,
                covariance: get(&residuals, "covariance")?,
                goal_margin: get(&residuals, "goal_margin")?,
                control_margin: {
                    let a = item(&residuals, "control_margin")?;
                    let n = a.len()?;
                    array_data(&a, "control_margin", &[n])?
                },
                keep_out_margin: array_data(
                    &item(&residuals, "keep_out_margin")?,
                    "keep_out_margin",
                    &[zones, k],
                )?,
                zones,
                keep_out_segment_margin: array_data(&seg, "keep_out_segment_margin", &[zones])?,
                primal_inf: get(&residuals, "primal_inf")?,
                dual_inf: get(&residuals, "dual_inf")?,
                compl: get(&residuals, "compl")?,
            },
            history: History {
                objective: hist("objective")?,
                primal_inf: hist("primal_inf")?,
                dual_inf: hist("dual_inf")?,
                compl: hist("compl")?,
                step: hist("step")?,
                time_s: hist("time_s")?,
            },
        };
        Ok(PyPlan { data })
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let ctor = py.get_type::<PyPlan>().getattr("_from_dict")?;
        Ok((ctor, PyTuple::new(py, [Self::to_dict(slf)?])?))
    }

    fn __repr__(&self) -> String {
        let d = &self.data;
        format!(
            "Plan(scenario={:?}, status={:?}, objective={}, iterations={}, horizon={}, nx={}, nu={})",
            d.scenario, d.status_kind, d.objective, d.iterations, d.k, d.nx, d.nu
        )
    }
}

/// The scenario an argument stands for: None (paper-car), a `Scenario`, a
/// dict (`Scenario.from_dict`), or TOML text or a path (`Scenario.from_toml`).
pub fn scenario_arg(py: Python<'_>, obj: Option<&Bound<'_, PyAny>>) -> PyResult<PyScenario> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return PyScenario::paper_car(py);
    };
    if let Ok(s) = obj.cast::<PyScenario>() {
        return Ok(s.get().clone());
    }
    let cls = py.get_type::<PyScenario>();
    if obj.is_instance_of::<PyDict>() {
        return cls
            .call_method1("from_dict", (obj,))?
            .cast_into::<PyScenario>()
            .map(|s| s.get().clone())
            .map_err(PyErr::from);
    }
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        return cls
            .call_method1("from_toml", (obj,))?
            .cast_into::<PyScenario>()
            .map(|s| s.get().clone())
            .map_err(PyErr::from);
    }
    Err(PyTypeError::new_err(format!(
        "a scenario is a tlqg.Scenario, a dict, TOML text or a path, not {}",
        obj.get_type().name()?
    )))
}

/// Plans one scenario (default: the paper's) as `tlqg plan` does, and
/// returns its Plan whatever the solver's status. Keyword arguments set
/// the scenario's `[solver]` fields (`max_iter`, `max_time_s`,
/// `tol_primal`, `tol_dual`, `tol_compl`, `multistart`,
/// `second_order_correction`), validated as in a file; `verbose=True` prints the iteration table on standard error.
#[pyfunction]
#[pyo3(signature = (scenario = None, *, verbose = false, **settings))]
pub fn plan(
    py: Python<'_>,
    scenario: Option<&Bound<'_, PyAny>>,
    verbose: bool,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyPlan> {
    let s = scenario_arg(py, scenario)?.with_settings(py, settings)?;
    let inner = s.inner;
    let data = py
        .detach(move || solve_scenario(&inner, verbose))
        .map_err(solve_error)?;
    Ok(PyPlan { data })
}

/// Plans many scenarios in parallel on a local pool of `threads` threads
/// (default: one per core), with the interpreter released; the plans come
/// back in order and are the same as `plan`'s of each scenario.
#[pyfunction]
#[pyo3(signature = (scenarios, threads = None, **settings))]
pub fn plan_many(
    py: Python<'_>,
    scenarios: &Bound<'_, PyAny>,
    threads: Option<&Bound<'_, PyAny>>,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PyPlan>> {
    if scenarios.is_instance_of::<PyString>()
        || scenarios.is_instance_of::<PyDict>()
        || scenarios.cast::<PyScenario>().is_ok()
    {
        return Err(PyTypeError::new_err(
            "plan_many takes an iterable of scenarios (use plan for one)",
        ));
    }
    let threads = match threads.filter(|t| !t.is_none()) {
        Some(t) => int_arg(t, "threads", 1, 1024)? as usize,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let mut list: Vec<(String, Scenario)> = Vec::new();
    for (i, s) in scenarios.try_iter()?.enumerate() {
        let s = scenario_arg(py, Some(&s?))
            .and_then(|s| s.with_settings(py, settings))
            .inspect_err(|e| {
                let msg = format!("scenarios[{i}]: {}", e.value(py));
                // Keep the class (and the attributes) of the error.
                let _ = e.value(py).setattr("args", PyTuple::new(py, [msg]).ok());
            })?;
        list.push((s.name(), s.inner));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("tlqg-plan-{i}"))
        .build()
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start {threads} threads: {e}")))?;
    let results: Vec<Result<PlanData, String>> = py.detach(|| {
        pool.install(|| {
            // One plan per task: plans differ in cost by 10x and more, and
            // rayon's default splitting hands out runs of neighbours, which
            // leaves one core idle at the end of a batch.
            list.par_iter()
                .with_max_len(1)
                .map(|(_, s)| solve_scenario(s, false))
                .collect()
        })
    });
    let mut plans = Vec::with_capacity(results.len());
    for (i, r) in results.into_iter().enumerate() {
        match r {
            Ok(data) => plans.push(PyPlan { data }),
            Err(e) => return Err(solve_error(format!("scenarios[{i}] ({}): {e}", list[i].0))),
        }
    }
    Ok(plans)
}
