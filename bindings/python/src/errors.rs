//! Mapping of the Rust error enums onto the Python exception hierarchy.
//!
//! The exception classes live in the pure-Python module `imm_control._errors` (they need
//! multiple inheritance, e.g. `ParameterError(ImmError, ValueError)`, which
//! `create_exception!` cannot express). A [`Fail`] names the class and carries the message and
//! the attributes; [`Fail::into_pyerr`] instantiates the class when the error reaches Python.

use imm_core::RiccatiError as CoreError;
use imm_core::control::DesignError;
use imm_core::plant::ParameterError;
use imm_riccati::{Error as RiccatiError, Parameter};
use imm_sim::scenario::ScenarioError;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// The Python class of a [`Fail`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PyClass {
    /// The built-in `ValueError` (a wrong shape or value of an argument).
    Value,
    /// A class of `imm_control._errors`, by its name there.
    Imm(&'static str),
}

/// A failure on its way to Python: the exception class, the message and extra attributes.
#[derive(Clone, Debug)]
pub struct Fail {
    /// The class.
    pub class: PyClass,
    /// The message.
    pub message: String,
    /// Extra string attributes set on the exception instance (e.g. `field`, `kind`).
    pub attrs: Vec<(&'static str, String)>,
}

impl Fail {
    /// A failure of the class `class` of `imm_control._errors` with `message`.
    pub fn new(class: &'static str, message: impl Into<String>) -> Self {
        Self { class: PyClass::Imm(class), message: message.into(), attrs: Vec::new() }
    }

    /// Adds an attribute.
    pub fn with(mut self, name: &'static str, value: impl Into<String>) -> Self {
        self.attrs.push((name, value.into()));
        self
    }

    /// A `ValueError` (wrong shape or value of an argument).
    pub fn value(message: impl Into<String>) -> Self {
        Self { class: PyClass::Value, message: message.into(), attrs: Vec::new() }
    }

    /// Creates the Python exception.
    pub fn into_pyerr(self, py: Python<'_>) -> PyErr {
        let name = match self.class {
            PyClass::Value => return PyValueError::new_err(self.message),
            PyClass::Imm(name) => name,
        };
        let build = || -> PyResult<PyErr> {
            let module = py.import("imm_control._errors")?;
            let cls = module.getattr(name)?;
            let inst = cls.call1((self.message.clone(),))?;
            for (k, v) in &self.attrs {
                inst.setattr(*k, v.as_str())?;
            }
            Ok(PyErr::from_value(inst))
        };
        match build() {
            Ok(e) => e,
            Err(e) => PyRuntimeError::new_err(format!(
                "{} (and the exception class {name} could not be created: {e})",
                self.message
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

/// The Python class and the variant name (`kind`) of a core [`CoreError`].
fn core_class(e: &CoreError) -> (&'static str, &'static str) {
    match e {
        CoreError::NonFinite => ("NonFiniteError", "NonFinite"),
        CoreError::UnsupportedDimension => ("RiccatiError", "UnsupportedDimension"),
        CoreError::InvalidOptions => ("RiccatiError", "InvalidOptions"),
        CoreError::QNotSymmetric => ("NotSymmetricError", "QNotSymmetric"),
        CoreError::SNotSymmetric => ("NotSymmetricError", "SNotSymmetric"),
        CoreError::XNotSymmetric => ("NotSymmetricError", "XNotSymmetric"),
        CoreError::ImaginaryAxisEigenvalues => ("ImaginaryAxisError", "ImaginaryAxisEigenvalues"),
        CoreError::StableCount { .. } => ("StableCountError", "StableCount"),
        CoreError::SingularX1 => ("SingularX1Error", "SingularX1"),
        CoreError::SchurNotConverged => ("NotConvergedError", "SchurNotConverged"),
        CoreError::NotStabilizing => ("NotStabilizingError", "NotStabilizing"),
        CoreError::NotPositiveDefinite => ("NotPositiveDefiniteError", "NotPositiveDefinite"),
        CoreError::ResidualTooLarge => ("ResidualTooLargeError", "ResidualTooLarge"),
        CoreError::RNotPositiveDefinite => ("RNotPositiveDefiniteError", "RNotPositiveDefinite"),
        CoreError::InvalidRho => ("InvalidRhoError", "InvalidRho"),
        CoreError::RhoNotBracketed => ("RhoNotBracketedError", "RhoNotBracketed"),
        _ => ("RiccatiError", "Other"),
    }
}

/// An [`imm_riccati::Error`](RiccatiError) as its Python class, with `kind` (the variant
/// name) and, for an error about one argument, `field` (its name). Shape errors are
/// `ValueError`s, as scipy raises them.
pub fn riccati(e: &RiccatiError) -> Fail {
    use RiccatiError as E;
    let (class, kind) = match e {
        E::Empty | E::NotSquare { .. } | E::ShapeMismatch { .. } | E::ColumnsMismatch { .. } => {
            return Fail::value(e.to_string());
        }
        E::NonFinite { .. } => ("NonFiniteError", "NonFinite"),
        E::MagnitudeOutOfRange { .. } => ("MagnitudeError", "MagnitudeOutOfRange"),
        E::NotSymmetric { .. } => ("NotSymmetricError", "NotSymmetric"),
        E::SingularR => ("SingularRError", "SingularR"),
        E::InvalidParameter { which: Parameter::R } => {
            ("RNotPositiveDefiniteError", "RNotPositiveDefinite")
        }
        E::InvalidParameter { .. } => ("InvalidRhoError", "InvalidRho"),
        E::QuadraticOverflow { .. } => ("NonFiniteError", "NonFinite"),
        E::NotConverged => ("NotConvergedError", "NotConverged"),
        E::ImaginaryAxisEigenvalue { .. } => ("ImaginaryAxisError", "ImaginaryAxisEigenvalue"),
        E::WrongStableCount { .. } => ("StableCountError", "WrongStableCount"),
        E::X1Singular { .. } => ("SingularX1Error", "X1Singular"),
        E::NonFiniteResult => ("NonFiniteError", "NonFiniteResult"),
        E::NotStabilising { .. } => ("NotStabilizingError", "NotStabilising"),
        E::ResidualTooLarge { .. } | E::ResidualAfterRefinement { .. } => {
            ("ResidualTooLargeError", "ResidualTooLarge")
        }
        E::NotPositiveSemidefinite { .. } | E::RhoAtOrBelowCritical { .. } => {
            ("NotPositiveDefiniteError", "NotPositiveSemidefinite")
        }
        E::SingularNewtonLimit { .. } => ("ImaginaryAxisError", "ImaginaryAxisEigenvalues"),
        E::RhoNotBracketed => ("RhoNotBracketedError", "RhoNotBracketed"),
        E::Core(c) | E::BothFailed { core: c, .. } => core_class(c),
        E::DoublingSingular => ("NotConvergedError", "DoublingSingular"),
        E::DoublingNotConverged => ("NotConvergedError", "DoublingNotConverged"),
        E::NotSchurStable { .. } => ("NotStabilizingError", "NotSchurStable"),
        E::DareCore(_) => ("RiccatiError", "DareCore"),
        // The faer path's verdict decides (the fixed-size one is in the message).
        E::DareBothFailed { faer, .. } => {
            let inner = riccati(faer);
            return Fail { message: e.to_string(), ..inner };
        }
        _ => ("RiccatiError", "Other"),
    };
    let fail = Fail::new(class, e.to_string()).with("kind", kind);
    let field = match e {
        E::InvalidParameter { which } => Some(which.name()),
        _ => e.operand().map(|o| o.name()),
    };
    match field {
        Some(f) => fail.with("field", f),
        None => fail,
    }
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
