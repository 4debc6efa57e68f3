//! Python values to TOML values and back, and the small argument checks
//! shared by the bindings.
//!
//! A dict becomes a scenario by way of TOML: [`to_toml`] turns it into a
//! `toml::Table`, which is written out and parsed by the same
//! `tlqg::scenario::parse` as a file, so a dict and a file are validated
//! alike and their errors name the same fields.

use crate::{ScenarioError, SolveError};
use numpy::ndarray::{Array, ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyMapping, PyString, PyTuple};

/// A value that cannot be written as TOML: the field and why.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Dotted path of the value, e.g. `sensors[0].landmarks`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// `path.key`, or `key` at the top level.
fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Converts a Python value to a TOML value: bool, int, float, str, a
/// mapping with str keys (a table), a list or tuple (an array), and numpy
/// arrays and scalars (through `tolist()`). `path` names the value in
/// errors. None is refused (TOML has no null: leave the key out).
pub fn to_toml(obj: &Bound<'_, PyAny>, path: &str) -> Result<toml::Value, FieldError> {
    let err = |message: String| FieldError {
        field: if path.is_empty() {
            "scenario".into()
        } else {
            path.into()
        },
        message,
    };
    if obj.is_none() {
        return Err(err(
            "None is not a scenario value (leave the key out for its default)".into(),
        ));
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| err(format!("the integer {obj} is too large")));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(toml::Value::Float(f.value()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return s
            .to_str()
            .map(|s| toml::Value::String(s.to_string()))
            .map_err(|e| err(e.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, v) in d.iter() {
            let key = key_of(&k).map_err(&err)?;
            let value = to_toml(&v, &join(path, &key))?;
            table.insert(key, value);
        }
        return Ok(toml::Value::Table(table));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in obj.try_iter().map_err(|e| err(e.to_string()))?.enumerate() {
            let item = item.map_err(|e| err(e.to_string()))?;
            out.push(to_toml(&item, &format!("{path}[{i}]"))?);
        }
        return Ok(toml::Value::Array(out));
    }
    // numpy arrays and scalars: their Python equivalent.
    if obj.hasattr("dtype").unwrap_or(false)
        && let Ok(plain) = obj.call_method0("tolist")
        && !plain.is(obj)
    {
        return to_toml(&plain, path);
    }
    if let Ok(m) = obj.cast::<PyMapping>() {
        let items = m.items().map_err(|e| err(e.to_string()))?;
        let mut table = toml::Table::new();
        for kv in items.iter() {
            let (k, v): (Bound<'_, PyAny>, Bound<'_, PyAny>) =
                kv.extract().map_err(|e: PyErr| err(e.to_string()))?;
            let key = key_of(&k).map_err(&err)?;
            let value = to_toml(&v, &join(path, &key))?;
            table.insert(key, value);
        }
        return Ok(toml::Value::Table(table));
    }
    let type_name = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    Err(err(format!(
        "a value of type {type_name} is not a scenario value (use bool, int, float, str, list or dict)"
    )))
}

fn key_of(k: &Bound<'_, PyAny>) -> Result<String, String> {
    match k.cast::<PyString>() {
        Ok(s) => s.to_str().map(str::to_string).map_err(|e| e.to_string()),
        Err(_) => Err(format!("the key {k} is not a string")),
    }
}

/// Converts a TOML value to the Python value [`to_toml`] accepts
/// (datetimes, which no scenario field has, as their TOML text).
pub fn to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => PyFloat::new(py, *f).into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(a) => {
            let list = PyList::empty(py);
            for x in a {
                list.append(to_py(py, x)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(t) => table_to_py(py, t)?.into_any(),
    })
}

/// A TOML table as a Python dict.
pub fn table_to_py<'py>(py: Python<'py>, t: &toml::Table) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, x) in t {
        d.set_item(k, to_py(py, x)?)?;
    }
    Ok(d)
}

/// A `tlqg.ScenarioError` with its attributes (`line` None when 0).
pub fn scenario_error(
    py: Python<'_>,
    source: &str,
    line: usize,
    field: &str,
    message: &str,
) -> PyErr {
    let text = if line > 0 {
        format!("{source}:{line}: {field}: {message}")
    } else {
        format!("{field}: {message}")
    };
    let e = ScenarioError::new_err(text);
    let v = e.value(py);
    // Setting attributes on a fresh exception instance cannot fail.
    let _ = v.setattr("field", field);
    let _ = v.setattr("message", message);
    let _ = v.setattr("source", source);
    let _ = v.setattr("line", if line > 0 { Some(line) } else { None });
    e
}

/// A `tlqg.SolveError` with `message`.
pub fn solve_error(message: impl std::fmt::Display) -> PyErr {
    SolveError::new_err(message.to_string())
}

/// An integer argument `name` in `min..=max`: ValueError (not
/// OverflowError) when out of range, TypeError when not an integer.
pub fn int_arg(obj: &Bound<'_, PyAny>, name: &str, min: u64, max: u64) -> PyResult<u64> {
    if obj.is_instance_of::<PyBool>() || !obj.hasattr("__index__").unwrap_or(false) {
        return Err(PyTypeError::new_err(format!(
            "{name} must be an integer, not {}",
            obj.get_type().name()?
        )));
    }
    let out_of_range =
        || PyValueError::new_err(format!("{name} is {obj} (it must be in {min}..={max})"));
    let v: i128 = obj.extract().map_err(|_| out_of_range())?;
    if v < min as i128 || v > max as i128 {
        return Err(out_of_range());
    }
    Ok(v as u64)
}

/// A numpy array of `shape` from row-major `data`.
pub fn array<'py>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a: ArrayD<f64> = Array::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyValueError::new_err(format!("array of shape {shape:?}: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// The row-major data of the float array `obj` (anything numpy can read
/// as one), which must have `shape`; `name` names it in errors.
pub fn array_data(obj: &Bound<'_, PyAny>, name: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    let np = obj.py().import("numpy")?;
    let a = np.call_method1("ascontiguousarray", (obj, "float64"))?;
    let a: PyReadonlyArrayDyn<'_, f64> = a
        .extract()
        .map_err(|e: PyErr| PyValueError::new_err(format!("{name}: {e}")))?;
    let view = a.as_array();
    if view.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{name} has shape {:?} (it should be {shape:?})",
            view.shape()
        )));
    }
    Ok(view.iter().copied().collect())
}
