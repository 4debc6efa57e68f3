//! `tlqg.Scenario`: a validated scenario, from a TOML file or text or from a
//! dict, always through `tlqg::scenario::parse`.

use crate::convert::{scenario_error, table_to_py, to_toml};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};
use std::path::PathBuf;
use tlqg::scenario::{self, Scenario};
use tlqg_model::Dynamics;

/// The source name of the embedded paper scenario (as the CLI's).
pub const PAPER_CAR_SOURCE: &str = "<embedded paper-car>";
/// The source name of scenarios made from dicts.
pub const DICT_SOURCE: &str = "<dict>";
/// The source name of a scenario with settings applied.
pub const SETTINGS_SOURCE: &str = "<settings>";

/// A validated scenario (`docs/scenario.md`): its TOML content as written,
/// where it came from, and the problem built from it.
#[pyclass(frozen, module = "tlqg._tlqg", name = "Scenario")]
#[derive(Clone, Debug)]
pub struct PyScenario {
    /// The content (the parsed TOML document).
    pub table: toml::Table,
    /// The TOML text it was parsed from.
    pub text: String,
    /// A file's path, `<dict>`, `<embedded paper-car>` or `<text>`.
    pub source: String,
    /// The problem and its execution settings.
    pub inner: Scenario,
}

/// Parses `text` as a scenario; errors become `tlqg.ScenarioError`, with
/// the line only for sources that are TOML the user wrote.
pub fn parse(py: Python<'_>, text: &str, source: &str, show_line: bool) -> PyResult<PyScenario> {
    let inner = scenario::parse(text, source).map_err(|e| {
        let line = if show_line { e.line } else { 0 };
        scenario_error(py, &e.source_name, line, &e.field, &e.message)
    })?;
    // The parser accepted the text, so it is a TOML table.
    let table: toml::Table = toml::from_str(text)
        .map_err(|e| PyValueError::new_err(format!("{source}: {}", e.message())))?;
    Ok(PyScenario {
        table,
        text: text.to_string(),
        source: source.to_string(),
        inner,
    })
}

/// A scenario from a TOML table made in Python (not from a file): written
/// out and parsed, errors without lines.
pub fn from_table(py: Python<'_>, table: toml::Table, source: &str) -> PyResult<PyScenario> {
    let text = toml::to_string(&table)
        .map_err(|e| scenario_error(py, source, 0, "scenario", &e.to_string()))?;
    let mut s = parse(py, &text, source, false)?;
    s.table = table;
    Ok(s)
}

impl PyScenario {
    /// The embedded paper-car.
    pub fn paper_car(py: Python<'_>) -> PyResult<Self> {
        parse(py, scenario::PAPER_CAR, PAPER_CAR_SOURCE, true)
    }

    /// This scenario with `[solver]` fields set from `settings` (keyword
    /// arguments: `max_iter`, `max_time_s`, `tol_primal`, `tol_dual`,
    /// `tol_compl`, `multistart`, `second_order_correction`), validated as
    /// in a file's `[solver]`.
    pub fn with_settings(
        &self,
        py: Python<'_>,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let Some(settings) = settings.filter(|s| !s.is_empty()) else {
            return Ok(self.clone());
        };
        let mut table = self.table.clone();
        let solver = table
            .entry("solver")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(solver) = solver.as_table_mut() else {
            // Cannot happen: the scenario validated, so `solver` is a table.
            return Err(scenario_error(
                py,
                SETTINGS_SOURCE,
                0,
                "solver",
                "is not a table",
            ));
        };
        for (k, v) in settings.iter() {
            let key: String = k.extract()?;
            let value = to_toml(&v, &format!("solver.{key}"))
                .map_err(|e| scenario_error(py, SETTINGS_SOURCE, 0, &e.field, &e.message))?;
            solver.insert(key, value);
        }
        let mut s = from_table(py, table, SETTINGS_SOURCE)?;
        s.source = self.source.clone();
        Ok(s)
    }

    /// The model kind (`unicycle`, ...), `nx` and `nu`.
    pub fn dims(&self) -> (String, usize, usize) {
        fn of<M: Dynamics<NX, NU>, const NX: usize, const NU: usize>(
            b: &scenario::Built<M, NX, NU>,
        ) -> (String, usize, usize) {
            (b.problem.model().dynamics().name().to_string(), NX, NU)
        }
        tlqg::with_built!(&self.inner, |b| of(b))
    }

    /// The scenario's name.
    pub fn name(&self) -> String {
        tlqg::with_built!(&self.inner, |b| b.name.clone())
    }

    /// Horizon `K`.
    pub fn horizon(&self) -> usize {
        tlqg::with_built!(&self.inner, |b| b.problem.horizon())
    }
}

/// Whether a `str` argument of `from_toml` is TOML text rather than a path.
fn looks_like_toml(s: &str) -> bool {
    s.contains('\n') || s.contains('=') || s.trim_start().starts_with('[')
}

#[pymethods]
impl PyScenario {
    /// The paper's scenario (paper-car), as `Scenario.paper_car()`.
    #[new]
    fn py_new(py: Python<'_>) -> PyResult<Self> {
        Self::paper_car(py)
    }

    /// The paper's scenario (paper-car, `scenarios/paper_car.toml`).
    #[staticmethod]
    #[pyo3(name = "paper_car")]
    fn py_paper_car(py: Python<'_>) -> PyResult<Self> {
        Self::paper_car(py)
    }

    /// A scenario from a TOML file (a `str` or `os.PathLike` path) or from
    /// TOML text (a `str` with a newline, an `=` or a leading `[`).
    #[staticmethod]
    fn from_toml(py: Python<'_>, source: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(s) = source.cast::<PyString>() {
            let s = s.to_str()?;
            if looks_like_toml(s) {
                return parse(py, s, "<text>", true);
            }
        }
        let path: PathBuf = source.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "from_toml takes a path or TOML text, not {}",
                source
                    .get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        let text = std::fs::read_to_string(&path).map_err(|e| {
            let msg = format!("cannot read {}: {e}", path.display());
            match e.kind() {
                std::io::ErrorKind::NotFound => pyo3::exceptions::PyFileNotFoundError::new_err(msg),
                _ => pyo3::exceptions::PyOSError::new_err(msg),
            }
        })?;
        parse(py, &text, &path.display().to_string(), true)
    }

    /// A scenario from a dict of the scenario file's schema (tables are
    /// dicts, arrays lists, tuples or numpy arrays), validated as a file.
    #[staticmethod]
    fn from_dict(py: Python<'_>, d: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !d.is_instance_of::<PyDict>() && d.cast::<pyo3::types::PyMapping>().is_err() {
            return Err(PyTypeError::new_err(format!(
                "from_dict takes a dict, not {}",
                d.get_type().name()?
            )));
        }
        let value =
            to_toml(d, "").map_err(|e| scenario_error(py, DICT_SOURCE, 0, &e.field, &e.message))?;
        let toml::Value::Table(table) = value else {
            return Err(scenario_error(
                py,
                DICT_SOURCE,
                0,
                "scenario",
                "is not a table",
            ));
        };
        from_table(py, table, DICT_SOURCE)
    }

    /// Unpickling: the TOML text and the source name.
    #[staticmethod]
    fn _from_text(py: Python<'_>, text: &str, source: &str) -> PyResult<Self> {
        parse(py, text, source, true)
    }

    /// The content as a dict (the TOML document as written: fields left
    /// out keep their defaults). `Scenario.from_dict(s.to_dict()) == s`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        table_to_py(py, &self.table)
    }

    /// The content as TOML text (the text it was read from, for files and
    /// TOML text).
    fn to_toml(&self) -> String {
        self.text.clone()
    }

    /// `name` (default `"scenario"`).
    #[getter(name)]
    fn py_name(&self) -> String {
        self.name()
    }

    /// The model kind: `unicycle`, `bicycle`, `point`, `double_integrator`,
    /// `planar_quadrotor`, `quadrotor`.
    #[getter]
    fn kind(&self) -> String {
        self.dims().0
    }

    /// Number of states.
    #[getter]
    fn nx(&self) -> usize {
        self.dims().1
    }

    /// Number of controls.
    #[getter]
    fn nu(&self) -> usize {
        self.dims().2
    }

    /// Horizon `K` (`task.horizon`).
    #[getter(horizon)]
    fn py_horizon(&self) -> usize {
        self.horizon()
    }

    /// Where it came from: a path, `<text>`, `<dict>` or `<embedded paper-car>`.
    #[getter(source)]
    fn py_source(&self) -> String {
        self.source.clone()
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<PyScenario>()
            .is_ok_and(|o| o.get().table == self.table)
    }

    fn __repr__(&self) -> String {
        let (kind, nx, nu) = self.dims();
        format!(
            "Scenario(name={:?}, kind={kind:?}, nx={nx}, nu={nu}, horizon={})",
            self.name(),
            self.horizon()
        )
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let this = slf.get();
        let ctor = py.get_type::<PyScenario>().getattr("_from_text")?;
        let args = PyTuple::new(py, [this.text.as_str(), this.source.as_str()])?;
        Ok((ctor, args))
    }
}
