//! Mapping of the Rust error enums onto the Python exception hierarchy.
//!
//! The exception classes live in the pure-Python module `imm_control._errors` (they need
//! multiple inheritance, e.g. `ParameterError(ImmError, ValueError)`, which
//! `create_exception!` cannot express). A [`Fail`] names the class and carries the message and
//! the attributes; [`Fail::into_pyerr`] instantiates the class when the error reaches Python.

use imm_core::RiccatiError;
use imm_core::control::DesignError;
use imm_core::plant::ParameterError;
use imm_sim::riccati_dyn::DynRiccatiError;
use imm_sim::scenario::ScenarioError;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;

/// A failure on its way to Python: the exception class (by name, in `imm_control._errors`,
/// or the built-ins `ValueError` / `TypeError`), the message and extra attributes.
#[derive(Clone, Debug)]
pub struct Fail {
    /// Class name in `imm_control._errors`, or `ValueError` / `TypeError`.
    pub class: &'static str,
    /// The message.
    pub message: String,
    /// Extra string attributes set on the exception instance (e.g. `field`, `kind`).
    pub attrs: Vec<(&'static str, String)>,
}

impl Fail {
    /// A failure of class `class` with `message`.
    pub fn new(class: &'static str, message: impl Into<String>) -> Self {
        Self { class, message: message.into(), attrs: Vec::new() }
    }

    /// Adds an attribute.
    pub fn with(mut self, name: &'static str, value: impl Into<String>) -> Self {
        self.attrs.push((name, value.into()));
        self
    }

    /// A `ValueError` (wrong shape or value of an argument).
    pub fn value(message: impl Into<String>) -> Self {
        Self::new("ValueError", message)
    }

    /// Creates the Python exception.
    pub fn into_pyerr(self, py: Python<'_>) -> PyErr {
        match self.class {
            "ValueError" => return PyValueError::new_err(self.message),
            "TypeError" => return PyTypeError::new_err(self.message),
            _ => {}
        }
        let build = || -> PyResult<PyErr> {
            let module = py.import("imm_control._errors")?;
            let cls = module.getattr(self.class)?;
            let inst = cls.call1((self.message.clone(),))?;
            for (k, v) in &self.attrs {
                inst.setattr(*k, v.as_str())?;
            }
            Ok(PyErr::from_value(inst))
        };
        match build() {
            Ok(e) => e,
            Err(e) => PyRuntimeError::new_err(format!(
                "{} (and the exception class {} could not be created: {e})",
                self.message, self.class
            )),
        }
    }
}

/// Result type of the binding's internals.
pub type Res<T> = Result<T, Fail>;

/// Extension to turn a [`Res`] into a [`PyResult`].
pub trait IntoPy<T> {
    /// Converts the failure into the Python exception.
    fn py_err(self, py: Python<'_>) -> PyResult<T>;
}

impl<T> IntoPy<T> for Res<T> {
    fn py_err(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|f| f.into_pyerr(py))
    }
}

/// `true` for errors that describe the input rather than a numerical failure (no other
/// solver will do better on them).
pub fn is_input_error(e: &RiccatiError) -> bool {
    matches!(
        e,
        RiccatiError::NonFinite
            | RiccatiError::QNotSymmetric
            | RiccatiError::SNotSymmetric
            | RiccatiError::XNotSymmetric
            | RiccatiError::RNotPositiveDefinite
            | RiccatiError::InvalidRho
            | RiccatiError::InvalidOptions
    )
}

/// The Python class and the variant name of a core [`RiccatiError`].
pub fn riccati(e: &RiccatiError) -> Fail {
    let (class, kind) = match e {
        RiccatiError::NonFinite => ("NonFiniteError", "NonFinite"),
        RiccatiError::UnsupportedDimension => ("RiccatiError", "UnsupportedDimension"),
        RiccatiError::InvalidOptions => ("RiccatiError", "InvalidOptions"),
        RiccatiError::QNotSymmetric => ("NotSymmetricError", "QNotSymmetric"),
        RiccatiError::SNotSymmetric => ("NotSymmetricError", "SNotSymmetric"),
        RiccatiError::XNotSymmetric => ("NotSymmetricError", "XNotSymmetric"),
        RiccatiError::ImaginaryAxisEigenvalues => {
            ("ImaginaryAxisError", "ImaginaryAxisEigenvalues")
        }
        RiccatiError::StableCount { .. } => ("StableCountError", "StableCount"),
        RiccatiError::SingularX1 => ("SingularX1Error", "SingularX1"),
        RiccatiError::SchurNotConverged => ("NotConvergedError", "SchurNotConverged"),
        RiccatiError::NotStabilizing => ("NotStabilizingError", "NotStabilizing"),
        RiccatiError::NotPositiveDefinite => ("NotPositiveDefiniteError", "NotPositiveDefinite"),
        RiccatiError::ResidualTooLarge => ("ResidualTooLargeError", "ResidualTooLarge"),
        RiccatiError::RNotPositiveDefinite => ("RNotPositiveDefiniteError", "RNotPositiveDefinite"),
        RiccatiError::InvalidRho => ("InvalidRhoError", "InvalidRho"),
        RiccatiError::RhoNotBracketed => ("RhoNotBracketedError", "RhoNotBracketed"),
        _ => ("RiccatiError", "Other"),
    };
    Fail::new(class, e.to_string()).with("kind", kind)
}

/// The Python class and the variant name of a faer-path [`DynRiccatiError`].
pub fn riccati_dyn(e: &DynRiccatiError) -> Fail {
    let (class, kind) = match e {
        DynRiccatiError::Empty => ("ValueError", "Empty"),
        DynRiccatiError::NotSquare { .. } => ("ValueError", "NotSquare"),
        DynRiccatiError::ShapeMismatch { .. } => ("ValueError", "ShapeMismatch"),
        DynRiccatiError::NonFinite { .. } => ("NonFiniteError", "NonFinite"),
        DynRiccatiError::MagnitudeOutOfRange { .. } => ("MagnitudeError", "MagnitudeOutOfRange"),
        DynRiccatiError::NotSymmetric { .. } => ("NotSymmetricError", "NotSymmetric"),
        DynRiccatiError::NotPositiveDefinite { .. } => {
            ("RNotPositiveDefiniteError", "NotPositiveDefinite")
        }
        DynRiccatiError::InvalidParameter => ("InvalidRhoError", "InvalidParameter"),
        DynRiccatiError::NotConverged => ("NotConvergedError", "NotConverged"),
        DynRiccatiError::ImaginaryAxisEigenvalue { .. } => {
            ("ImaginaryAxisError", "ImaginaryAxisEigenvalue")
        }
        DynRiccatiError::WrongStableCount { .. } => ("StableCountError", "WrongStableCount"),
        DynRiccatiError::X1Singular { .. } => ("SingularX1Error", "X1Singular"),
        DynRiccatiError::NonFiniteResult => ("NonFiniteError", "NonFiniteResult"),
        DynRiccatiError::NotStabilising { .. } => ("NotStabilizingError", "NotStabilising"),
        DynRiccatiError::ResidualTooLarge { .. } => ("ResidualTooLargeError", "ResidualTooLarge"),
        DynRiccatiError::NotPositiveSemidefinite { .. } => {
            ("NotPositiveDefiniteError", "NotPositiveSemidefinite")
        }
        _ => ("RiccatiError", "Other"),
    };
    Fail::new(class, e.to_string()).with("kind", kind)
}

/// A [`ParameterError`] as `ParameterError` with its `field`.
pub fn parameter(e: &ParameterError) -> Fail {
    Fail::new("ParameterError", e.to_string()).with("field", e.field())
}

/// A [`DesignError`] as `DesignError` with the design field it names.
pub fn design(e: &DesignError) -> Fail {
    let field = e.field().unwrap_or("design");
    Fail::new("DesignError", e.to_string()).with("field", field)
}

/// A [`ScenarioError`] as `ScenarioError` with its `field` (empty when unknown).
pub fn scenario(e: &ScenarioError) -> Fail {
    Fail::new("ScenarioError", e.to_string()).with("field", e.field().unwrap_or(""))
}
