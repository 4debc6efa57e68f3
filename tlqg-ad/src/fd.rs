//! Central finite differences, and reports comparing them with exact derivatives.

use nalgebra::DMatrix;
use std::fmt;

/// Settings of the finite-difference checker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FdOptions {
    /// Relative step: variable `j` is perturbed by `rel_step * max(|x_j|, 1)`.
    /// Default `6e-6`, near the cube root of machine epsilon, which balances
    /// truncation and rounding error of central differences.
    pub rel_step: f64,
    /// Richardson extrapolation of the central differences at `h` and
    /// `h / 2`, `(4 D(h/2) - D(h)) / 3`: truncation error `O(h^4)` instead
    /// of `O(h^2)`, for twice the evaluations. Default on: without it,
    /// functions with large third derivatives (a bicycle's covariance step
    /// after a few turns) show central-difference errors of `1e-5` that are
    /// the differences' own, not the derivatives'.
    pub richardson: bool,
}

impl Default for FdOptions {
    fn default() -> Self {
        Self {
            rel_step: 6e-6,
            richardson: true,
        }
    }
}

impl FdOptions {
    #[inline]
    fn step(&self, xj: f64) -> f64 {
        self.rel_step * xj.abs().max(1.0)
    }
}

/// Central-difference Jacobian (`m x n`) of `f: R^n -> R^m` at `x`.
pub fn fd_jacobian(
    mut f: impl FnMut(&[f64], &mut [f64]),
    x: &[f64],
    m: usize,
    opts: &FdOptions,
) -> DMatrix<f64> {
    let n = x.len();
    let mut jac = DMatrix::zeros(m, n);
    let mut xp = x.to_vec();
    let (mut yp, mut ym) = (vec![0.0; m], vec![0.0; m]);
    let mut central = |xp: &mut Vec<f64>, j: usize, h: f64, col: &mut [f64]| {
        xp[j] = x[j] + h;
        f(xp, &mut yp);
        xp[j] = x[j] - h;
        f(xp, &mut ym);
        xp[j] = x[j];
        for i in 0..m {
            col[i] = (yp[i] - ym[i]) / (2.0 * h);
        }
    };
    let (mut d1, mut d2) = (vec![0.0; m], vec![0.0; m]);
    for j in 0..n {
        let h = opts.step(x[j]);
        central(&mut xp, j, h, &mut d1);
        if opts.richardson {
            central(&mut xp, j, 0.5 * h, &mut d2);
            for i in 0..m {
                jac[(i, j)] = (4.0 * d2[i] - d1[i]) / 3.0;
            }
        } else {
            for i in 0..m {
                jac[(i, j)] = d1[i];
            }
        }
    }
    jac
}

/// Central-difference gradient of a scalar function at `x`.
pub fn fd_gradient(mut f: impl FnMut(&[f64]) -> f64, x: &[f64], opts: &FdOptions) -> Vec<f64> {
    let jac = fd_jacobian(|x, y| y[0] = f(x), x, 1, opts);
    jac.iter().copied().collect()
}

/// How far an exact derivative is from its finite-difference estimate.
///
/// For each entry, `err = |exact - fd|`; the *scaled* error is
/// `err / max(1, |exact|, |fd|)` (absolute for small entries, relative for
/// large ones) and the *relative* error is `err / max(|exact|, |fd|)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FdReport {
    /// Shape `(rows, cols)` of the compared matrices.
    pub shape: (usize, usize),
    /// Largest absolute error.
    pub max_abs_err: f64,
    /// Largest relative error (entries where both are zero count as 0).
    pub max_rel_err: f64,
    /// Largest scaled error; [`FdReport::ensure`] compares this one.
    pub max_scaled_err: f64,
    /// The entry with the largest scaled error, if any entry was compared.
    pub worst: Option<(usize, usize)>,
    /// The exact value at the worst entry.
    pub exact: f64,
    /// The finite-difference value at the worst entry.
    pub numeric: f64,
    /// The first non-finite entry `(row, col)`, if any.
    pub non_finite: Option<(usize, usize)>,
}

/// A derivative that failed its finite-difference check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FdError {
    /// The worst entry differs by more than the tolerance.
    #[error(
        "derivative entry ({row}, {col}) is {exact:.9e} but finite differences give {numeric:.9e} (scaled error {scaled:.2e} > tolerance {tol:.2e})"
    )]
    Mismatch {
        /// Row of the worst entry.
        row: usize,
        /// Column of the worst entry.
        col: usize,
        /// Exact value.
        exact: f64,
        /// Finite-difference value.
        numeric: f64,
        /// Scaled error.
        scaled: f64,
        /// The tolerance it was held to.
        tol: f64,
    },
    /// An entry of the exact or the finite-difference derivative is NaN or infinite.
    #[error("derivative entry ({row}, {col}) is not finite")]
    NonFinite {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
    },
    /// The two derivatives do not have the same shape.
    #[error("exact derivative has shape {exact:?} but finite differences have shape {numeric:?}")]
    Shape {
        /// Shape of the exact derivative.
        exact: (usize, usize),
        /// Shape of the finite-difference derivative.
        numeric: (usize, usize),
    },
}

impl FdReport {
    /// Compares two matrices entry by entry.
    pub fn compare(exact: &DMatrix<f64>, numeric: &DMatrix<f64>) -> Result<Self, FdError> {
        if exact.shape() != numeric.shape() {
            return Err(FdError::Shape {
                exact: exact.shape(),
                numeric: numeric.shape(),
            });
        }
        let mut r = FdReport {
            shape: exact.shape(),
            max_abs_err: 0.0,
            max_rel_err: 0.0,
            max_scaled_err: 0.0,
            worst: None,
            exact: 0.0,
            numeric: 0.0,
            non_finite: None,
        };
        for j in 0..exact.ncols() {
            for i in 0..exact.nrows() {
                let (a, n) = (exact[(i, j)], numeric[(i, j)]);
                if !a.is_finite() || !n.is_finite() {
                    r.non_finite.get_or_insert((i, j));
                    continue;
                }
                let err = (a - n).abs();
                let big = a.abs().max(n.abs());
                let rel = if big > 0.0 { err / big } else { 0.0 };
                let scaled = err / big.max(1.0);
                r.max_abs_err = r.max_abs_err.max(err);
                r.max_rel_err = r.max_rel_err.max(rel);
                if r.worst.is_none() || scaled > r.max_scaled_err {
                    r.max_scaled_err = scaled;
                    r.worst = Some((i, j));
                    r.exact = a;
                    r.numeric = n;
                }
            }
        }
        Ok(r)
    }

    /// `Ok` when every entry is finite and its scaled error is at most `tol`.
    pub fn ensure(&self, tol: f64) -> Result<(), FdError> {
        if let Some((row, col)) = self.non_finite {
            return Err(FdError::NonFinite { row, col });
        }
        match self.worst {
            Some((row, col)) if self.max_scaled_err > tol => Err(FdError::Mismatch {
                row,
                col,
                exact: self.exact,
                numeric: self.numeric,
                scaled: self.max_scaled_err,
                tol,
            }),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for FdReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{}: max abs err {:.2e}, max rel err {:.2e}, max scaled err {:.2e}",
            self.shape.0, self.shape.1, self.max_abs_err, self.max_rel_err, self.max_scaled_err
        )?;
        if let Some((i, j)) = self.worst {
            write!(
                f,
                " at ({i}, {j}): exact {:.9e} vs fd {:.9e}",
                self.exact, self.numeric
            )?;
        }
        if let Some((i, j)) = self.non_finite {
            write!(f, "; non-finite entry at ({i}, {j})")?;
        }
        Ok(())
    }
}

/// Checks an exact Jacobian `exact` (`m x n`) of `f` at `x` against central
/// differences. Use [`FdReport::ensure`] on the result in a test.
pub fn check_jacobian(
    f: impl FnMut(&[f64], &mut [f64]),
    x: &[f64],
    exact: &DMatrix<f64>,
    opts: &FdOptions,
) -> Result<FdReport, FdError> {
    let numeric = fd_jacobian(f, x, exact.nrows(), opts);
    FdReport::compare(exact, &numeric)
}

/// Checks an exact gradient of a scalar function at `x` against central differences.
pub fn check_gradient(
    f: impl FnMut(&[f64]) -> f64,
    x: &[f64],
    exact: &[f64],
    opts: &FdOptions,
) -> Result<FdReport, FdError> {
    let numeric = DMatrix::from_row_slice(1, x.len(), &fd_gradient(f, x, opts));
    FdReport::compare(&DMatrix::from_row_slice(1, exact.len(), exact), &numeric)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_catches_a_wrong_derivative_and_accepts_a_right_one() {
        let f = |x: &[f64]| x[0].sin() * x[1] + 1e3 * x[1] * x[1];
        let x = [0.7, 2.0];
        let good = [0.7f64.cos() * 2.0, 0.7f64.sin() + 4e3];
        let r = check_gradient(f, &x, &good, &FdOptions::default()).unwrap();
        assert!(r.ensure(1e-8).is_ok(), "{r}");
        // A 1e-5 relative error in a large entry must be caught.
        let bad = [good[0], good[1] * (1.0 + 1e-5)];
        let r = check_gradient(f, &x, &bad, &FdOptions::default()).unwrap();
        assert_eq!(r.worst, Some((0, 1)));
        assert!(matches!(
            r.ensure(1e-6),
            Err(FdError::Mismatch { row: 0, col: 1, .. })
        ));
        let nan = [f64::NAN, good[1]];
        let r = check_gradient(f, &x, &nan, &FdOptions::default()).unwrap();
        assert!(matches!(
            r.ensure(1.0),
            Err(FdError::NonFinite { row: 0, col: 0 })
        ));
        assert!(matches!(
            FdReport::compare(&DMatrix::zeros(2, 2), &DMatrix::zeros(1, 2)),
            Err(FdError::Shape { .. })
        ));
    }

    /// A function with a large third derivative: plain central differences
    /// err by `h^2 f'''/6`, the extrapolated ones by far less.
    #[test]
    fn richardson_removes_the_central_difference_truncation_error() {
        let f = |x: &[f64]| (30.0 * x[0]).sin();
        let x = [0.4];
        let exact = 30.0 * (12.0f64).cos();
        let plain = FdOptions {
            richardson: false,
            ..FdOptions::default()
        };
        let e_plain = (fd_gradient(f, &x, &plain)[0] - exact).abs();
        let e_rich = (fd_gradient(f, &x, &FdOptions::default())[0] - exact).abs();
        // Predicted truncation error of the plain differences.
        let h = plain.rel_step;
        let predicted = h * h * 30f64.powi(3) * (12.0f64).cos().abs() / 6.0;
        assert!(
            (e_plain - predicted).abs() < 0.05 * predicted,
            "{e_plain:e} vs {predicted:e}"
        );
        // What is left is round-off (about 3e-10 here).
        assert!(e_rich < 1e-2 * e_plain, "{e_rich:e} vs {e_plain:e}");
    }
}
