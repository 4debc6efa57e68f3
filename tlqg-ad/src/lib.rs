//! # tlqg-ad: exact derivatives for T-LQG models
//!
//! **Where it sits:** the first of the chain `tlqg-ad` -> [`tlqg-model`]
//! -> [`tlqg-solve`] -> the `tlqg` command line. It knows nothing of
//! robots: it differentiates any function written over [`Scalar`], and the
//! crates after it build every Jacobian and Hessian the planner needs from
//! it. The main entry points are [`jacobian`], [`hessian_weighted`],
//! [`jacobian_taylor`] and the checker [`check_jacobian`].
//!
//! [`tlqg-model`]: https://docs.rs/tlqg-model
//! [`tlqg-solve`]: https://docs.rs/tlqg-solve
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
    CHUNK, Dual1, JacobianWorkspace, VectorFunction, jacobian, jacobian_seeded, jacobian2, lane_of,
    lanes_per_pass, n_chunks, seed_block, seed_slice, write_lanes,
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
    JacobianTaylor, ScalarTaylor, TaylorPasses, Third, jacobian_taylor, jacobian_taylor_nested,
    jacobian_taylor_passes, jacobian_taylor_with, lanes, lift_first, scalar_taylor2,
    scalar_taylor3, scalar_taylor3_nested, scalar_taylor3_passes, scalar_taylor3_with,
};

/// The scalar types model code is generic over: `f64` and every dual number
/// of [`num_dual`] built on `f64` (also nested ones).
///
/// Write model functions as `fn f<D: Scalar>(x: &SVector<D, N>) -> ...`; the
/// bound is the same as `D: DualNum<Primitive = f64> + Copy + Send + Sync`
/// (every num-dual type on `f64` is all of these; `Send` lets values be
/// kept in caches that move between threads).
pub trait Scalar: DualNum<Primitive = f64> + Copy + Send + Sync {}
impl<T: DualNum<Primitive = f64> + Copy + Send + Sync> Scalar for T {}

/// The real (`f64`) part of any [`Scalar`].
#[inline]
pub fn re<D: Scalar>(x: D) -> f64 {
    x.re()
}

/// `atan2(y, x)` (the angle of the point `(x, y)`) for any [`Scalar`],
/// with exact derivatives of every order wherever `(x, y) != (0, 0)`.
///
/// Use it instead of `y.atan2(x)` in model code: num-dual differentiates
/// `atan2` as `atan(y / x)`, whose derivative is NaN where `x = 0` (a
/// landmark level with the robot in `x`) and loses its digits where `y / x`
/// overflows. This is num-dual's `atan2` unless `|x| < 2^-30 |y|`; there it
/// differentiates `sign(y) pi/2 - atan(x / y)`, the same function. (Only
/// that narrow band: switching wherever `|x| < |y|` would change the last
/// bits of every other bearing's derivatives too.) The value is
/// `f64::atan2`'s.
#[inline]
pub fn atan2<D: Scalar>(y: D, x: D) -> D {
    /// `2^-30`: below `|x| / |y|` this, the other formula.
    const AXIS_BAND: f64 = 1.0 / (1u64 << 30) as f64;
    let (yr, xr) = (y.re(), x.re());
    if xr.abs() >= yr.abs() * AXIS_BAND {
        y.atan2(x)
    } else {
        let half = if yr > 0.0 {
            std::f64::consts::FRAC_PI_2
        } else {
            -std::f64::consts::FRAC_PI_2
        };
        let v = D::from(half) - (x / y).atan();
        // A constant shift: the value becomes f64's, the derivatives stay.
        let shift = yr.atan2(xr) - v.re();
        v + D::from(shift)
    }
}

/// Lifts a constant into any [`Scalar`].
#[inline]
pub fn cst<D: Scalar>(x: f64) -> D {
    D::from(x)
}

/// Whether `a` and `b` are the same number, every part of it: the value
/// and each derivative lane (`==` on dual numbers compares the values
/// only). Decided for `f64` and the first-order duals
/// `DualSVec<f64, 1..=8>` (the chunk engines' types); `false` for any
/// other type, so a cache keyed by it is only ever missed, never wrongly
/// hit. (The type tests fold away once monomorphised.)
#[inline]
pub fn same_dual<D: Scalar>(a: &D, b: &D) -> bool {
    use std::any::Any;
    let (a, b) = (a as &dyn Any, b as &dyn Any);
    if let (Some(x), Some(y)) = (a.downcast_ref::<f64>(), b.downcast_ref::<f64>()) {
        return x == y;
    }
    macro_rules! lanes {
        ($($l:literal),*) => {$(
            if let (Some(x), Some(y)) = (
                a.downcast_ref::<num_dual::DualSVec<f64, $l>>(),
                b.downcast_ref::<num_dual::DualSVec<f64, $l>>(),
            ) {
                return x.re == y.re && x.eps == y.eps;
            }
        )*};
    }
    lanes!(1, 2, 3, 4, 5, 6, 7, 8);
    false
}

#[cfg(test)]
mod tests {
    use super::atan2;
    use nalgebra::SVector;
    use proptest::prelude::*;

    /// Value, gradient and Hessian of `atan2` at `(x, y)` by nested duals,
    /// against the closed forms (`d/dx = -y/r^2`, `d/dy = x/r^2`,
    /// `d2/dx2 = 2xy/r^4 = -d2/dy2`, `d2/dxdy = (y^2 - x^2)/r^4`).
    fn check(x: f64, y: f64) {
        let (v, g, h) = num_dual::hessian(
            |p: SVector<num_dual::Dual2Vec<f64, nalgebra::Const<2>>, 2>| atan2(p[1], p[0]),
            &SVector::from([x, y]),
        );
        let r2 = x * x + y * y;
        assert_eq!(v, y.atan2(x), "value at ({x}, {y})");
        let tol = 1e-12 / r2.min(1.0).powi(2);
        let want_g = [-y / r2, x / r2];
        let want_h = [
            [2.0 * x * y / (r2 * r2), (y * y - x * x) / (r2 * r2)],
            [(y * y - x * x) / (r2 * r2), -2.0 * x * y / (r2 * r2)],
        ];
        for i in 0..2 {
            assert!(
                (g[i] - want_g[i]).abs() <= tol,
                "gradient {i} at ({x}, {y}): {}",
                g[i]
            );
            for j in 0..2 {
                assert!(
                    (h[(i, j)] - want_h[i][j]).abs() <= tol,
                    "Hessian ({i}, {j}) at ({x}, {y}): {} vs {}",
                    h[(i, j)],
                    want_h[i][j]
                );
            }
        }
    }

    /// num-dual's own `atan2` has a NaN derivative on the y axis; this one
    /// does not, and agrees with the closed form on and off the axes.
    #[test]
    fn atan2_has_exact_derivatives_on_the_axes() {
        for (x, y) in [
            (0.0, 2.0),
            (0.0, -0.5),
            (3.0, 0.0),
            (-1.0, 0.0),
            (-1.0, -0.0),
            (1e-300, 1.0),
        ] {
            check(x, y);
        }
        let (_, g, _) = num_dual::hessian(
            |p: SVector<num_dual::Dual2Vec<f64, nalgebra::Const<2>>, 2>| {
                num_dual::DualNum::atan2(&p[1], p[0])
            },
            &SVector::from([0.0, 2.0]),
        );
        assert!(
            g[0].is_nan(),
            "num-dual fixed its atan2: this wrapper may go"
        );
    }

    /// `same_dual` tells duals apart by any lane, not only by the value
    /// (as `==` does), and answers `false` for types it does not know.
    #[test]
    fn same_dual_compares_every_lane() {
        use super::same_dual;
        use num_dual::{Dual2_64, DualSVec};
        let a = DualSVec::<f64, 3>::from_re(1.5).derivative(1);
        let b = DualSVec::<f64, 3>::from_re(1.5).derivative(2);
        assert!(a == b, "num-dual's == compares values only");
        assert!(!same_dual(&a, &b));
        assert!(same_dual(&a, &a.clone()));
        assert!(!same_dual(&a, &DualSVec::<f64, 3>::from_re(1.5)));
        assert!(same_dual(&2.0f64, &2.0));
        assert!(!same_dual(&2.0f64, &f64::NAN));
        let c = Dual2_64::from_re(1.0);
        assert!(!same_dual(&c, &c), "an unknown type is never the same");
    }

    proptest! {
        #[test]
        fn atan2_matches_the_closed_form(a in -3.2f64..3.2, r in 0.01f64..100.0) {
            check(r * a.cos(), r * a.sin());
        }
    }
}
