//! Errors: a problem that cannot be built, or a solve that could not start.

use tlqg_model::ModelError;

/// Why a problem could not be built or a solve could not run.
///
/// Solver *outcomes* (converged, iteration limit, locally infeasible, ...)
/// are not errors: they travel in [`Plan::status`](crate::Plan::status)
/// together with the best iterate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// The model, sensor, noise or cost is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A problem item is missing or has an invalid value.
    #[error("{what} is {value} (it must be {requirement})")]
    Invalid {
        /// The item, e.g. `"goal radius"`.
        what: String,
        /// Its value, printed.
        value: String,
        /// The rule it breaks.
        requirement: String,
    },
    /// The goal is farther than the model can travel in the horizon.
    #[error(
        "the goal ball is out of reach: its edge is {distance:.4} from the start but the model can travel at most {reach:.4} in {horizon} steps with |u| <= {control_radius} (short by {shortfall:.4})"
    )]
    GoalOutOfReach {
        /// Distance from the start position to the goal ball's edge.
        distance: f64,
        /// The model's bound on the travel.
        reach: f64,
        /// `distance - reach`.
        shortfall: f64,
        /// Horizon `K`.
        horizon: usize,
        /// Control radius `r_u`.
        control_radius: f64,
    },
    /// The start lies inside a keep-out zone.
    #[error(
        "the start position ({x:.4}, {y:.4}) is inside keep-out zone {zone} (centre ({cx}, {cy}), radius {radius}): {depth:.4} deep"
    )]
    StartInKeepOut {
        /// The zone's index.
        zone: usize,
        /// Start position.
        x: f64,
        /// Start position.
        y: f64,
        /// Zone centre.
        cx: f64,
        /// Zone centre.
        cy: f64,
        /// Zone radius.
        radius: f64,
        /// How far inside.
        depth: f64,
    },
    /// A warm start or initial guess does not fit the problem.
    #[error("the initial guess has {what} of length {got} (it should be {expected})")]
    Guess {
        /// Which part.
        what: String,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The model returned NaN or infinity at the initial guess, so there is
    /// no iterate to start from.
    #[error("the initial guess cannot be evaluated: {0}")]
    InitialGuess(ModelError),
}

pub(crate) fn invalid(
    what: impl Into<String>,
    value: impl ToString,
    requirement: impl Into<String>,
) -> SolveError {
    SolveError::Invalid {
        what: what.into(),
        value: value.to_string(),
        requirement: requirement.into(),
    }
}

/// `Ok` if `v` is positive and finite, else the error naming `what`.
pub(crate) fn positive(what: &str, v: f64) -> Result<(), SolveError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(what, v, "positive and finite"))
    }
}
