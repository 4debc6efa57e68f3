//! # tlqg-python: the `tlqg` Python package's extension module
//!
//! PyO3 bindings of the [`tlqg`] crate, built by maturin into the module
//! `tlqg._tlqg` (see `python/pyproject.toml`). Python gets everything a
//! scenario file can express: [`scenario::PyScenario`] goes through the
//! same parser and validation as the files (`tlqg::scenario::parse`),
//! [`plan::plan`] and [`plan::plan_many`] solve (the latter in parallel on a
//! local rayon pool, with the interpreter released), and
//! [`simulate::simulate`] runs the Monte Carlo of the closed loop.
//!
//! Every array crosses as a numpy array of dynamic shape, so the number of
//! states and controls comes from the scenario; the dispatch over the
//! scenario's model kinds is `tlqg::with_built!`, shared with the CLI (a
//! new model kind of `tlqg::scenario::Scenario` needs nothing here).

#![warn(missing_docs)]

pub mod convert;
pub mod plan;
pub mod scenario;
pub mod simulate;

use pyo3::prelude::*;

pyo3::create_exception!(
    tlqg,
    ScenarioError,
    pyo3::exceptions::PyValueError,
    "A scenario (file, text, dict or settings) that cannot be used: `field` names the item (`task.horizon`, `sensors[0].landmarks`), `message` says what is wrong, `source` names where it came from and `line` is the 1-based line in a TOML source (None for dicts and settings)."
);

pyo3::create_exception!(
    tlqg,
    SolveError,
    pyo3::exceptions::PyValueError,
    "A solve or a simulation that could not run on a valid scenario (for instance a plan that does not fit the scenario, or a model that is not finite at the initial guess). A solve that runs but does not converge is not an error: its Plan says so in `status`."
);

/// The extension module `tlqg._tlqg` (re-exported by the `tlqg` package).
#[pymodule]
fn _tlqg(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("SolveError", py.get_type::<SolveError>())?;
    m.add("PAPER_CAR_TOML", tlqg::scenario::PAPER_CAR)?;
    m.add("MAX_RUNS", tlqg::scenario::MAX_RUNS)?;
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<plan::PyPlan>()?;
    m.add_function(wrap_pyfunction!(plan::plan, m)?)?;
    m.add_function(wrap_pyfunction!(plan::plan_many, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    Ok(())
}
