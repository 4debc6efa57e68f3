//! # tlqg-model: models, sensors, costs and belief propagation
//!
//! **Where it sits:** [`tlqg_ad`] -> `tlqg-model` -> `tlqg-solve` -> the
//! `tlqg` command line. Users implement [`Dynamics`], [`Observation`] and
//! [`Cost`] (or take the built-in [`Unicycle`], [`Bicycle`], [`Point`],
//! [`DoubleIntegrator`], [`PlanarQuadrotor`], [`Quadrotor`],
//! [`RangeBearing`], [`PositionSensor`], [`RangeBearingElevation`],
//! [`PositionSensor3`], [`CostSum`]); [`BeliefModel`] combines a model, a sensor and the
//! [`Noise`] into the nominal belief recursion and its exact derivatives,
//! which `tlqg-solve` optimises; [`check`] compares every derivative with
//! finite differences.
//!
//! A robot is described by
//!
//! ```text
//! x_{t+1} = f(x_t, u_t) + w_t,   w_t ~ N(0, eps^2 G Sigma_w G^T)     (Dynamics)
//! z_t     = h(x_t) + v_t,        v_t ~ N(0, eps^2 Sigma_v(x_t))      (Observation)
//! x_0     ~ N(xbar_0, eps^2 Sigma_x0)                                (Noise)
//! ```
//!
//! and the nominal belief along controls `u^p` follows problem.md's
//! recursion: `x^p_{t+1} = f(x^p_t, u^p_t)`, `P-_t = A P+_{t-1} A^T + Q`,
//! `P+_t = P-_t - P-_t H^T (H P-_t H^T + R)^{-1} H P-_t`, with `A` and `H`
//! from automatic differentiation of the user's `f` and `h`.
//!
//! ```
//! use tlqg_model::{BeliefModel, Noise, RangeBearing, Unicycle};
//! use nalgebra::{Vector2, Vector3};
//!
//! let model = BeliefModel::new(
//!     Unicycle { dt: 0.1 },
//!     RangeBearing::new(vec![[1.2, 0.4], [4.0, 0.6]], 0.01, 0.1),
//!     Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
//! )?;
//! let controls = vec![Vector2::new(1.0, 0.5); 40];
//! let traj = model.rollout(&Vector3::new(2.0, -1.0, 0.0), &controls)?;
//! assert_eq!(traj.states.len(), 41);
//! assert!(traj.trace_sum() > 0.0);
//! # Ok::<(), tlqg_model::ModelError>(())
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]
// Index loops read better than iterator chains in small dense linear algebra.
#![allow(clippy::needless_range_loop)]

mod belief;
mod blocks;
pub mod check;
mod cost;
mod dynamics;
mod error;
mod quadrotor;
mod sensor;
mod sensor3d;
mod small;
pub mod sym;

pub use belief::{
    BeliefModel, BeliefTrajectory, CovarianceGradient, CovarianceStep, Noise, StageLayout,
    StageTaylor, Vjp, check_covariance, split_stage,
};
pub use blocks::{PriorBlocks, jacobian_except_prior};
pub use cost::{
    BuiltinCost, Circle, ControlEffort, Cost, CostSum, ObstacleBarrier, Term, TraceCost, total_cost,
};
pub use dynamics::{Bicycle, DoubleIntegrator, Dynamics, Point, Unicycle, linearize};
pub use error::ModelError;
pub use quadrotor::{PlanarQuadrotor, Quadrotor};
pub use sensor::{
    Composite, LANDMARK_CONTACT, LinearSensor, Observation, PositionSensor, RangeBearing,
    linearize_sensor,
};
pub use sensor3d::{PositionSensor3, RangeBearingElevation};
pub use tlqg_ad::{self, Scalar};

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_quadrotor;
