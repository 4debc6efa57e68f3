//! # tlqg-ad: exact derivatives for T-LQG models
//!
//! Users write a model function once, generic over the scalar type
//! `D: `[`Scalar`] (any [`num_dual::DualNum`] with `Primitive = f64`), and
//! this crate evaluates it on dual numbers to get exact derivatives:
//!
//! * **first order, vector mode** ([`jacobian`], [`jacobian2`]): the inputs
//!   are seeded in chunks of [`CHUNK`] directions carried by one fixed-size
//!   dual vector [`Dual1`], so a function of `n <= CHUNK` inputs (for
//!   instance `f(x, u)` with `nx + nu <= 8`, giving `A` and `B`) is
//!   differentiated in **one pass** with no heap allocation per dual number
//!   ([`jacobian`] spreads more inputs evenly over as few passes:
//!   [`lanes_per_pass`]);
//! * **second order** ([`hessian`], [`second_derivatives`],
//!   [`hessian_weighted`]): Hessians of scalar functions and per-output
//!   Hessians of vector functions (that is, derivatives of Jacobians such as
//!   `dA/dx`) from [`Dual2`] passes on the diagonal chunk blocks and
//!   [`Hyper`] passes on the off-diagonal ones;
//! * **nested** ([`gradient_nested`], [`jacobian_nested`],
//!   [`jacobian2_nested`], [`hessian_vector_nested`],
//!   [`contracted_jacobian_gradient`]): derivatives taken *inside* a
//!   function that is itself being differentiated (the covariance recursion
//!   needs `A = df/dx` as a differentiable function of the trajectory), one
//!   multi-direction pass per argument block;
//! * **finite-difference checks** ([`check_jacobian`], [`check_gradient`],
//!   [`FdReport`]): central differences with a relative step, for testing
//!   any derivative, hand-written or automatic, the way this project tests
//!   its own models.
//!
//! ```
//! use tlqg_ad::{jacobian2, Scalar};
//! use nalgebra::{SVector, Vector2, Vector3};
//!
//! // A unicycle step, written once for any scalar type.
//! fn step<D: Scalar>(x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
//!     let dt = 0.1;
//!     let (s, c) = x[2].sin_cos();
//!     SVector::from([x[0] + u[0] * c * dt, x[1] + u[0] * s * dt, x[2] + u[1] * dt])
//! }
//!
//! let x = Vector3::new(2.0, -1.0, 0.3);
//! let u = Vector2::new(1.0, 0.5);
//! // Value, A = df/dx and B = df/du from one dual pass over [x; u].
//! let (fx, a, b) = jacobian2(|x, u| step(x, u), &x, &u);
//! assert!((fx[0] - (2.0 + 0.1 * 0.3f64.cos())).abs() < 1e-15);
//! assert!((a[(0, 2)] + 0.1 * 0.3f64.sin()).abs() < 1e-15);
//! assert!((b[(2, 1)] - 0.1).abs() < 1e-15);
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]
// Index loops read better than iterator chains in small dense linear algebra.
#![allow(clippy::needless_range_loop)]

mod chunk;
mod fd;
mod nested;
mod second;
mod taylor;

pub use nalgebra;
pub use num_dual;
pub use num_dual::DualNum;

pub use chunk::{
    CHUNK, Dual1, JacobianWorkspace, VectorFunction, jacobian, jacobian2, lane_of, lanes_per_pass,
    n_chunks, seed_block, seed_slice, write_lanes,
};
pub use fd::{
    FdError, FdOptions, FdReport, check_gradient, check_jacobian, fd_gradient, fd_jacobian,
};
pub use nested::{
    BlockFn, HyperDualSVec, contracted_jacobian_gradient, gradient_nested, hessian_vector_nested,
    jacobian_nested, jacobian2_nested, lift,
};
pub use second::{
    Dual2, HessianWorkspace, Hyper, ScalarFunction, hessian, hessian_weighted, second_derivatives,
};
pub use taylor::{
    JacobianTaylor, ScalarTaylor, Third, jacobian_taylor, jacobian_taylor_nested, lanes,
    lift_first, scalar_taylor2, scalar_taylor3, scalar_taylor3_nested,
};

/// The scalar types model code is generic over: `f64` and every dual number
/// of [`num_dual`] built on `f64` (also nested ones).
///
/// Write model functions as `fn f<D: Scalar>(x: &SVector<D, N>) -> ...`; the
/// bound is the same as `D: DualNum<Primitive = f64> + Copy`.
pub trait Scalar: DualNum<Primitive = f64> + Copy {}
impl<T: DualNum<Primitive = f64> + Copy> Scalar for T {}

/// The real (`f64`) part of any [`Scalar`].
#[inline]
pub fn re<D: Scalar>(x: D) -> f64 {
    x.re()
}

/// Lifts a constant into any [`Scalar`].
#[inline]
pub fn cst<D: Scalar>(x: f64) -> D {
    D::from(x)
}
