//! The LQR policy against direct (batch) dynamic programming.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use tlqg::model::{DoubleIntegrator, Dynamics};
use tlqg::solve::Policy;

/// Finite-horizon LQ, `sum_{t=0..K} x_t^T W_x x_t + sum_t u_t^T W_u u_t`,
/// solved from time `s` as one least-squares problem in all the controls:
/// the optimal `u_s` is linear in `x_s`, `u_s = -L_s x_s`.
fn batch_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    wx: &DMatrix<f64>,
    wu: &DMatrix<f64>,
    steps: usize,
) -> DMatrix<f64> {
    let (nx, nu) = (a.nrows(), b.ncols());
    // x_{j} = A^j x_s + sum_{i<j} A^{j-1-i} B u_i, j = 1..steps
    let mut phi = DMatrix::zeros(steps * nx, nx);
    let mut gam = DMatrix::zeros(steps * nx, steps * nu);
    let mut ap = DMatrix::identity(nx, nx);
    for j in 1..=steps {
        ap = a * &ap;
        phi.view_mut(((j - 1) * nx, 0), (nx, nx)).copy_from(&ap);
        for i in 0..j {
            let mut m = b.clone();
            for _ in 0..(j - 1 - i) {
                m = a * m;
            }
            gam.view_mut(((j - 1) * nx, i * nu), (nx, nu)).copy_from(&m);
        }
    }
    let qbar = DMatrix::from_fn(steps * nx, steps * nx, |r, c| {
        if r / nx == c / nx {
            wx[(r % nx, c % nx)]
        } else {
            0.0
        }
    });
    let rbar = DMatrix::from_fn(steps * nu, steps * nu, |r, c| {
        if r / nu == c / nu {
            wu[(r % nu, c % nu)]
        } else {
            0.0
        }
    });
    let h = gam.transpose() * &qbar * &gam + rbar;
    let g = gam.transpose() * &qbar * &phi;
    let k = h.lu().solve(&g).unwrap();
    k.rows(0, nu).into_owned()
}

#[test]
fn lqr_gains_equal_batch_dynamic_programming() {
    let model = DoubleIntegrator { dt: 0.2 };
    let k = 12;
    let states = vec![SVector::<f64, 4>::zeros(); k + 1];
    let controls = vec![SVector::<f64, 2>::zeros(); k];
    let wx = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1.0, 2.0, 0.5, 0.1]));
    let wu = SMatrix::<f64, 2, 2>::new(0.3, 0.05, 0.05, 0.2);
    let policy = Policy::lqr(&model, &states, &controls, &wx, &wu).unwrap();
    let (a, b) = model.matrices();
    let (ad, bd) = (
        DMatrix::from_fn(4, 4, |i, j| a[(i, j)]),
        DMatrix::from_fn(4, 2, |i, j| b[(i, j)]),
    );
    let (wxd, wud) = (
        DMatrix::from_fn(4, 4, |i, j| wx[(i, j)]),
        DMatrix::from_fn(2, 2, |i, j| wu[(i, j)]),
    );
    for s in 0..k {
        let l = batch_gain(&ad, &bd, &wxd, &wud, k - s);
        let got = DMatrix::from_fn(2, 4, |i, j| policy.gains[s][(i, j)]);
        assert!((&got - &l).amax() < 1e-10, "gain {s}: {got} vs {l}");
    }
    // The policy acts on deviations from the nominal.
    let xhat = SVector::from([0.1, -0.2, 0.0, 0.3]);
    let u = policy.control(0, &xhat);
    let expect = -(&DMatrix::from_fn(2, 4, |i, j| policy.gains[0][(i, j)])
        * DVector::from_column_slice(xhat.as_slice()));
    assert!((u[0] - expect[0]).abs() < 1e-14 && (u[1] - expect[1]).abs() < 1e-14);
    let _ = model.dt();
}

#[test]
fn lqr_rejects_bad_weights_and_sizes() {
    let model = DoubleIntegrator { dt: 0.2 };
    let states = vec![SVector::<f64, 4>::zeros(); 3];
    let controls = vec![SVector::<f64, 2>::zeros(); 2];
    let wx = SMatrix::<f64, 4, 4>::identity();
    let err = Policy::lqr(
        &model,
        &states,
        &controls,
        &wx,
        &SMatrix::<f64, 2, 2>::zeros(),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("control weight W_u is not symmetric positive definite"),
        "{err}"
    );
    let err = Policy::lqr(&model, &states[..2], &controls, &wx, &SMatrix::identity()).unwrap_err();
    assert!(
        err.to_string()
            .contains("states of length 2 (it should be 3)"),
        "{err}"
    );
}
