//! The error type of model construction, validation and belief propagation.

/// What went wrong with a model, a sensor, a noise description or a belief
/// rollout. Every variant names the item and the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A vector or matrix has the wrong size.
    #[error("{what} has length {got} (it should be {expected})")]
    Dimension {
        /// The item, e.g. `"start"`.
        what: String,
        /// The size it should have.
        expected: usize,
        /// The size it has.
        got: usize,
    },
    /// A number is NaN or infinite.
    #[error("{what} is {value} (it must be finite)")]
    NonFinite {
        /// The item, e.g. `"landmark 2 y"`.
        what: String,
        /// The value.
        value: f64,
    },
    /// A number is outside its allowed range.
    #[error("{what} is {value} (it must be {requirement})")]
    OutOfRange {
        /// The item, e.g. `"dt"`.
        what: String,
        /// The value.
        value: f64,
        /// The rule it breaks, e.g. `"positive"`.
        requirement: &'static str,
    },
    /// A covariance is not symmetric positive definite.
    #[error("{what} is not symmetric positive definite: {reason}")]
    NotPositiveDefinite {
        /// The item, e.g. `"initial covariance"`.
        what: String,
        /// Why, e.g. `"entry (0, 1) is 0.2 but (1, 0) is 0.1"`.
        reason: String,
    },
    /// A range-bearing sensor without landmarks measures nothing.
    #[error("the range-bearing sensor has no landmarks (give at least one)")]
    NoLandmarks,
    /// A sensor without any measurement component.
    #[error("{what} has no measurements")]
    EmptySensor {
        /// The sensor.
        what: String,
    },
    /// A state index (position, heading) does not exist in the model's state.
    #[error("{what} is state index {index}, but the state has dimension {nx}")]
    StateIndex {
        /// The item, e.g. `"range-bearing heading index"`.
        what: String,
        /// The index.
        index: usize,
        /// The state dimension.
        nx: usize,
    },
    /// A model function returned NaN or infinity during a rollout.
    #[error("{what} is not finite at step {step} (value {value})")]
    NonFiniteEvaluation {
        /// The quantity, e.g. `"state x[1]"` or `"posterior covariance trace"`.
        what: String,
        /// The time step at which it happened.
        step: usize,
        /// The offending value.
        value: f64,
    },
    /// The measurement model is not differentiable at a state of the
    /// rollout (see [`Observation::singularity`](crate::Observation::singularity)).
    #[error("at step {step}: {why}")]
    SingularMeasurement {
        /// The sensor's explanation.
        why: String,
        /// The time step.
        step: usize,
    },
    /// A model or cost declares a property that its derivatives contradict.
    #[error("{what} declares {declaration}, but {evidence}")]
    FalseDeclaration {
        /// What declares it, e.g. `"the cost"`.
        what: String,
        /// The declaration, e.g. `"affine_in_covariance"`.
        declaration: String,
        /// The derivative that contradicts it, where.
        evidence: String,
    },
    /// The innovation variance of a measurement is not positive, so the
    /// Kalman update is undefined.
    #[error(
        "measurement {component} at step {step} has innovation variance {value} (it must be positive: is its noise variance zero?)"
    )]
    DegenerateMeasurement {
        /// The measurement component.
        component: usize,
        /// The time step.
        step: usize,
        /// The innovation variance.
        value: f64,
    },
}

pub(crate) fn finite(what: impl FnOnce() -> String, value: f64) -> Result<(), ModelError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ModelError::NonFinite {
            what: what(),
            value,
        })
    }
}

pub(crate) fn positive(what: impl Fn() -> String, value: f64) -> Result<(), ModelError> {
    finite(&what, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ModelError::OutOfRange {
            what: what(),
            value,
            requirement: "positive",
        })
    }
}

pub(crate) fn non_negative(what: impl Fn() -> String, value: f64) -> Result<(), ModelError> {
    finite(&what, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::OutOfRange {
            what: what(),
            value,
            requirement: "non-negative",
        })
    }
}
