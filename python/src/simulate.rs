//! `tlqg.simulate`: the Monte Carlo of the closed loop (EKF and the LQR
//! policy, replanning as the scenario says), as `tlqg simulate` runs it.

use crate::convert::{array, int_arg, solve_error};
use crate::plan::{PlanData, PyPlan, scenario_arg};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use tlqg::scenario::{Built, MAX_RUNS};
use tlqg::solve::{McSettings, McStats, Plan, Run};
use tlqg_model::Dynamics;

/// Most memory a simulation may hold in runs (bytes).
pub const MAX_SIMULATION_BYTES: usize = 16_000_000_000;

/// Each run's trajectories, row-major.
struct Trajectories {
    /// (runs, K+1, nx).
    true_states: Vec<f64>,
    /// (runs, K+1, nx) EKF means.
    estimates: Vec<f64>,
    /// (runs, K+1, nx, nx) EKF covariances.
    estimate_covariances: Vec<f64>,
    /// (runs, K, nu) applied controls.
    controls: Vec<f64>,
    /// Per run.
    reached_goal: Vec<bool>,
    terminal_distance: Vec<f64>,
    rms_error: Vec<f64>,
    replans: Vec<usize>,
    entered_keep_out: Vec<bool>,
}

impl Trajectories {
    fn new<const NX: usize, const NU: usize>(runs: &[Run<NX, NU>]) -> Self {
        let mut t = Trajectories {
            true_states: Vec::new(),
            estimates: Vec::new(),
            estimate_covariances: Vec::new(),
            controls: Vec::new(),
            reached_goal: Vec::new(),
            terminal_distance: Vec::new(),
            rms_error: Vec::new(),
            replans: Vec::new(),
            entered_keep_out: Vec::new(),
        };
        for r in runs {
            t.true_states
                .extend(r.true_states.iter().flat_map(|x| x.iter().copied()));
            t.estimates
                .extend(r.beliefs.iter().flat_map(|b| b.mean.iter().copied()));
            for b in &r.beliefs {
                for i in 0..NX {
                    for j in 0..NX {
                        t.estimate_covariances.push(b.cov[(i, j)]);
                    }
                }
            }
            t.controls
                .extend(r.controls.iter().flat_map(|u| u.iter().copied()));
            t.reached_goal.push(r.reached_goal);
            t.terminal_distance.push(r.terminal_distance);
            t.rms_error.push(r.rms_error);
            t.replans.push(r.replans.len());
            t.entered_keep_out.push(!r.keep_out_steps.is_empty());
        }
        t
    }
}

struct Outcome {
    plan: PlanData,
    stats: McStats,
    runs: usize,
    seed: u64,
    trajectories: Option<Trajectories>,
    k: usize,
    nx: usize,
    nu: usize,
}

fn simulate_built<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    given: Option<&PlanData>,
    runs: Option<usize>,
    seed: Option<u64>,
    trajectories: bool,
) -> Result<Outcome, String>
where
    M: Dynamics<NX, NU> + Clone + Sync,
{
    let (data, plan): (PlanData, Plan<NX, NU>) = match given {
        Some(d) => (d.clone(), d.to_plan(b)?),
        None => {
            let plan = tlqg::solve::solve(&b.problem, &b.solver).map_err(|e| e.to_string())?;
            (PlanData::new(b, &plan), plan)
        }
    };
    let policy = b
        .policy(&plan)
        .map_err(|e| format!("the LQR policy around the plan: {e}"))?;
    let settings = McSettings {
        runs: runs.unwrap_or(b.runs),
        seed: seed.unwrap_or(b.seed),
        sim: b.sim_settings(),
    };
    let (stats, traj) = if trajectories {
        // monte_carlo's runs (the same seeds), kept.
        let all: Vec<Run<NX, NU>> = (0..settings.runs)
            .into_par_iter()
            .map(|i| {
                tlqg::solve::simulate(
                    &b.problem,
                    &plan,
                    &policy,
                    &settings.sim,
                    tlqg::solve::run_seed(settings.seed, i),
                )
            })
            .collect::<Result<_, _>>()
            .map_err(|e| e.to_string())?;
        (
            tlqg::solve::summarise(&all, plan.objective),
            Some(Trajectories::new(&all)),
        )
    } else {
        let st = tlqg::solve::monte_carlo(&b.problem, &plan, &policy, &settings)
            .map_err(|e| e.to_string())?;
        (st, None)
    };
    Ok(Outcome {
        plan: data,
        stats,
        runs: settings.runs,
        seed: settings.seed,
        trajectories: traj,
        k: b.problem.horizon(),
        nx: NX,
        nu: NU,
    })
}

/// Plans the scenario (default: the paper's) unless `plan` is given, then
/// runs `runs` closed loops (default: the scenario's `simulation.runs`,
/// else 1000) seeded from `seed` (default `simulation.seed`, else 1) on
/// `threads` threads (default: one per core), and returns the statistics
/// as `tlqg simulate`'s stats.json, plus `costs` and `max_deviations`
/// (per run) and the `plan`; with `trajectories=True` also each run's
/// arrays. The statistics do not depend on `threads`.
#[pyfunction]
#[pyo3(signature = (scenario = None, plan = None, *, runs = None, seed = None, trajectories = false, threads = None))]
pub fn simulate<'py>(
    py: Python<'py>,
    scenario: Option<&Bound<'py, PyAny>>,
    plan: Option<&Bound<'py, PyAny>>,
    runs: Option<&Bound<'py, PyAny>>,
    seed: Option<&Bound<'py, PyAny>>,
    trajectories: bool,
    threads: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scenario_arg(py, scenario)?;
    let given: Option<PlanData> = match plan.filter(|p| !p.is_none()) {
        Some(p) => Some(
            p.cast::<PyPlan>()
                .map_err(|_| PyTypeError::new_err("plan must be a tlqg.Plan"))?
                .get()
                .data
                .clone(),
        ),
        None => None,
    };
    let runs = runs
        .filter(|r| !r.is_none())
        .map(|r| int_arg(r, "runs", 1, MAX_RUNS as u64).map(|v| v as usize))
        .transpose()?;
    let seed = seed
        .filter(|r| !r.is_none())
        .map(|r| int_arg(r, "seed", 0, i64::MAX as u64))
        .transpose()?;
    let threads = threads
        .filter(|t| !t.is_none())
        .map(|t| int_arg(t, "threads", 1, 1024).map(|v| v as usize))
        .transpose()?;
    let pool = threads
        .map(|n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} threads: {e}")))
        })
        .transpose()?;
    // Every run is kept in memory until the statistics are summed: refuse
    // what would exhaust it rather than abort the interpreter.
    let (_, nx, nu) = s.dims();
    let k = s.horizon();
    let n = runs.unwrap_or(tlqg::with_built!(&s.inner, |b| b.runs));
    let per_run = ((k + 1) * (2 * nx + nx * nx) + k * nu) * 8 * if trajectories { 2 } else { 1 };
    let bytes = n.saturating_mul(per_run);
    if bytes > MAX_SIMULATION_BYTES {
        return Err(PyValueError::new_err(format!(
            "runs: {n} runs of {k} steps would hold {:.1} GB of trajectories (at most {} GB): simulate fewer runs at a time",
            bytes as f64 / 1e9,
            MAX_SIMULATION_BYTES / 1_000_000_000
        )));
    }
    let inner = s.inner;
    let out = py
        .detach(|| {
            let go = || {
                tlqg::with_built!(&inner, |b| simulate_built(
                    b,
                    given.as_ref(),
                    runs,
                    seed,
                    trajectories
                ))
            };
            match &pool {
                Some(p) => p.install(go),
                None => go(),
            }
        })
        .map_err(solve_error)?;
    let st = &out.stats;
    let d = PyDict::new(py);
    d.set_item("scenario", &out.plan.scenario)?;
    d.set_item("plan_status", &out.plan.status)?;
    d.set_item("runs", out.runs)?;
    d.set_item("seed", out.seed)?;
    d.set_item("nominal_cost", st.nominal_cost)?;
    d.set_item("cost_mean", st.cost_mean)?;
    d.set_item("cost_std", st.cost_std)?;
    d.set_item("error_mean", st.error_mean)?;
    d.set_item("error_std", st.error_std)?;
    d.set_item("error_skewness", st.error_skewness)?;
    d.set_item("goal_rate", st.goal_rate)?;
    d.set_item("terminal_distance_mean", st.terminal_distance_mean)?;
    d.set_item("keep_out_rate", st.keep_out_rate)?;
    d.set_item("replans_mean", st.replans_mean)?;
    d.set_item("estimation_error", st.estimation_error)?;
    d.set_item("costs", array(py, &[st.costs.len()], st.costs.clone())?)?;
    d.set_item(
        "max_deviations",
        array(py, &[st.max_deviations.len()], st.max_deviations.clone())?,
    )?;
    if let Some(t) = out.trajectories {
        let (n, k, nx, nu) = (out.runs, out.k, out.nx, out.nu);
        d.set_item("true_states", array(py, &[n, k + 1, nx], t.true_states)?)?;
        d.set_item("estimates", array(py, &[n, k + 1, nx], t.estimates)?)?;
        d.set_item(
            "estimate_covariances",
            array(py, &[n, k + 1, nx, nx], t.estimate_covariances)?,
        )?;
        d.set_item("controls", array(py, &[n, k, nu], t.controls)?)?;
        let np = py.import("numpy")?;
        d.set_item(
            "reached_goal",
            np.call_method1("array", (t.reached_goal, "bool"))?,
        )?;
        d.set_item(
            "entered_keep_out",
            np.call_method1("array", (t.entered_keep_out, "bool"))?,
        )?;
        d.set_item("terminal_distance", array(py, &[n], t.terminal_distance)?)?;
        d.set_item("rms_error", array(py, &[n], t.rms_error)?)?;
        d.set_item("replans", np.call_method1("array", (t.replans, "int64"))?)?;
    }
    d.set_item("plan", Py::new(py, PyPlan { data: out.plan })?)?;
    Ok(d)
}
