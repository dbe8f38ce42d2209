//! A configuration from Python's arguments: the embedded defaults, a preset, a TOML file, then
//! `overrides` as `--set key=value` assignments. What the CLI refuses raises `ValueError` with
//! the CLI's message.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use std::path::PathBuf;
use uavnes_learner::extensions::Extensions;
use uavnes_shared::Config;

/// `overrides` values as the right-hand side of `--set key=value`: a string as the CLI reads
/// it (a TOML value, else a string), a bool, an int or a float.
fn assignment(key: &str, value: &Bound<'_, PyAny>) -> PyResult<String> {
    let v = if value.is_instance_of::<PyBool>() {
        if value.extract::<bool>()? {
            "true"
        } else {
            "false"
        }
        .to_string()
    } else if value.is_instance_of::<PyInt>() || value.is_instance_of::<PyFloat>() {
        value.repr()?.to_string()
    } else if value.is_instance_of::<PyString>() {
        value.extract::<String>()?
    } else {
        return Err(PyValueError::new_err(format!(
            "override `{key}`: a value must be a bool, int, float or str, got {}",
            value.get_type().name()?
        )));
    };
    Ok(format!("{key}={v}"))
}

/// The config of `preset`, then `config` (a TOML file), then `overrides`.
pub fn build(
    config: Option<PathBuf>,
    preset: Option<&str>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Config> {
    let mut b = Extensions::CORE.config_builder();
    if let Some(name) = preset {
        b = b.preset(name).map_err(refused)?;
    }
    if let Some(path) = config {
        b = b.file(&path).map_err(refused)?;
    }
    if let Some(o) = overrides {
        for (k, v) in o.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyValueError::new_err("override keys must be strings"))?;
            b = b.set(&assignment(&key, &v)?);
        }
    }
    b.build().map_err(refused)
}

/// The config of `text`, a TOML merged over the embedded defaults.
pub fn from_toml(text: &str) -> PyResult<Config> {
    Extensions::CORE
        .config_builder()
        .text("the given config", text)
        .build()
        .map_err(refused)
}

/// A refused configuration as the CLI says it.
pub fn refused(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("configuration refused: {e}"))
}

/// The embedded default scenario (TOML).
#[pyfunction]
pub fn default_toml() -> &'static str {
    uavnes_shared::config::DEFAULT_TOML
}
