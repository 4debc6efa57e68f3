//! Unit tests of the model layer: derivatives against finite differences
//! (table-driven over every built-in model and sensor), the linear-Gaussian
//! closed form, positive definiteness, and bad input.

use crate::check;
use crate::sym::{pack, sym_len};
use crate::*;
use nalgebra::{DMatrix, SMatrix, SVector, Vector2, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

const TOL: f64 = 1e-6;

pub(crate) fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x71_9c),
        failure_persistence: None,
        ..Config::default()
    }
}

pub(crate) fn vec_in<const N: usize>(lo: f64, hi: f64) -> impl Strategy<Value = SVector<f64, N>> {
    proptest::collection::vec(lo..hi, N).prop_map(|v| SVector::from_column_slice(&v))
}

pub(crate) fn ensure(summary: check::CheckSummary) -> Result<(), TestCaseError> {
    summary
        .ensure(TOL)
        .map_err(|e| TestCaseError::fail(format!("{e}\n{summary}")))?;
    // Exact against exact (lifted against nested derivatives, the planner's
    // Hessian against the forward pass): rounding only.
    for c in summary.0.iter().filter(|c| c.what.contains("(lifted)")) {
        let r = c
            .report
            .as_ref()
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        if !c.what.contains("Hessian (lifted)") || c.what.ends_with("vs forward") {
            prop_assert!(r.max_scaled_err < 1e-10, "{}: {}", c.what, r);
        }
    }
    Ok(())
}

/// One line per built-in model: (name, model, state range, control range).
macro_rules! model_table {
    ($($name:ident: $model:expr, $nx:literal, $nu:literal;)*) => {$(
        #[test]
        fn $name() {
            proptest!(config(48), |(x in vec_in::<$nx>(-3.0, 3.0), u in vec_in::<$nu>(-2.0, 2.0))| {
                ensure(check::dynamics(&$model, &x, &u, &Default::default()))?;
            });
        }
    )*};
}

model_table! {
    unicycle_derivatives: Unicycle { dt: 0.1 }, 3, 2;
    bicycle_derivatives: Bicycle { dt: 0.1, wheelbase: 0.5 }, 4, 2;
    point_derivatives: Point { dt: 0.2 }, 2, 2;
    double_integrator_derivatives: DoubleIntegrator { dt: 0.1 }, 4, 2;
}

const LANDMARKS: [[f64; 2]; 2] = [[1.2, 0.4], [4.0, 0.6]];

fn away_from_landmarks<const N: usize>(x: &SVector<f64, N>) -> bool {
    LANDMARKS
        .iter()
        .all(|l| (x[0] - l[0]).hypot(x[1] - l[1]) > 0.2)
}

/// One line per built-in sensor: (name, sensor, state size).
macro_rules! sensor_table {
    ($($name:ident: $sensor:expr, $nx:literal;)*) => {$(
        #[test]
        fn $name() {
            let s = $sensor;
            proptest!(config(48), |(x in vec_in::<$nx>(-3.0, 5.0))| {
                prop_assume!(away_from_landmarks(&x));
                ensure(check::sensor(&s, &x, &Default::default()))?;
            });
        }
    )*};
}

sensor_table! {
    range_bearing_derivatives: RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1), 3;
    range_bearing_absolute_derivatives: RangeBearing::new(LANDMARKS.to_vec(), 0.02, 0.3).with_heading(None), 2;
    position_sensor_derivatives: PositionSensor::new([1.0, -2.0], 0.05, 0.2), 3;
    linear_sensor_derivatives: LinearSensor::<4>::new(&DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 0.0, -0.3]), &[0.1, 0.2]).unwrap(), 4;
    composite_derivatives: Composite(vec![RangeBearing::new(vec![[1.2, 0.4]], 0.01, 0.1), RangeBearing::new(vec![[4.0, 0.6]], 0.03, 0.0)]), 3;
    pair_derivatives: (RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1), PositionSensor::new([0.0, 0.0], 0.1, 0.1)), 3;
}

/// The paper's car with its two landmarks (also `belief::tape_tests`' model).
pub(crate) fn paper_model() -> BeliefModel<Unicycle, RangeBearing, 3, 2> {
    BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap()
}

/// A random SPD matrix `L L^T + 0.01 I` from entries of `L`.
pub(crate) fn spd<const N: usize>(entries: &[f64]) -> SMatrix<f64, N, N> {
    let l = SMatrix::<f64, N, N>::from_fn(|i, j| if i >= j { entries[i * N + j] } else { 0.0 });
    l * l.transpose() * 0.05 + SMatrix::identity() * 0.01
}

#[test]
fn covariance_step_derivatives_paper_car() {
    let model = paper_model();
    proptest!(config(32), |(xp in vec_in::<3>(-1.0, 5.0), u in vec_in::<2>(-1.5, 1.5),
                           e in proptest::collection::vec(-1.0..1.0f64, 9))| {
        let xn = model.dynamics().step(&xp, &u);
        prop_assume!(away_from_landmarks(&xn));
        let p = spd::<3>(&e);
        let mut w = vec![0.0; StageLayout { nx: 3, nu: 2 }.len()];
        w[..3].copy_from_slice(xp.as_slice());
        w[3..5].copy_from_slice(u.as_slice());
        pack(&p, &mut w[5..11]);
        w[11..].copy_from_slice(xn.as_slice());
        ensure(check::covariance_step(&model, &w, &Default::default()))?;
    });
}

/// Forward over reverse: the adjoint gradient equals `J^T lambda` and its
/// Jacobian equals the second-order forward Hessian and finite differences.
#[test]
fn covariance_step_reverse_mode_and_its_hessian() {
    let model = paper_model();
    let f = model.covariance_step_fn();
    proptest!(config(24), |(xp in vec_in::<3>(-1.0, 5.0), u in vec_in::<2>(-1.5, 1.5),
                           e in proptest::collection::vec(-1.0..1.0f64, 9),
                           lam in proptest::collection::vec(-2.0..2.0f64, 6))| {
        let xn = model.dynamics().step(&xp, &u);
        prop_assume!(away_from_landmarks(&xn));
        let mut w = vec![0.0; 14];
        w[..3].copy_from_slice(xp.as_slice());
        w[3..5].copy_from_slice(u.as_slice());
        pack(&spd::<3>(&e), &mut w[5..11]);
        w[11..].copy_from_slice(xn.as_slice());
        let (mut val, mut jac) = (vec![0.0; 6], DMatrix::zeros(6, 14));
        tlqg_ad::jacobian(&f, &w, &mut val, &mut jac, &mut tlqg_ad::JacobianWorkspace::new());
        let mut grad = vec![0.0; 14];
        let mut hess = DMatrix::zeros(14, 14);
        model.covariance_step_hessian(&w, &lam, &mut grad, &mut hess, &mut tlqg_ad::JacobianWorkspace::new());
        let jtl = jac.transpose() * nalgebra::DVector::from_column_slice(&lam);
        for i in 0..14 {
            prop_assert!((grad[i] - jtl[i]).abs() < 1e-10 * (1.0 + jtl[i].abs()), "gradient {i}: {} vs {}", grad[i], jtl[i]);
        }
        let mut h2 = DMatrix::zeros(14, 14);
        tlqg_ad::hessian_weighted(&f, &w, &lam, &mut val, &mut jac, &mut h2, &mut tlqg_ad::HessianWorkspace::new());
        let scale = h2.amax().max(1.0);
        prop_assert!((&hess - &h2).amax() < 1e-9 * scale, "Hessians differ by {}", (&hess - &h2).amax());
        // The lifted Hessian against forward mode over the nested-dual sweep.
        let g = CovarianceGradient { model: &model, lambda: &lam };
        let (mut g3, mut h3) = (vec![0.0; 14], DMatrix::zeros(14, 14));
        tlqg_ad::jacobian(&g, &w, &mut g3, &mut h3, &mut tlqg_ad::JacobianWorkspace::new());
        let h3 = (&h3 + h3.transpose()) * 0.5;
        prop_assert!((&hess - &h3).amax() < 1e-11 * scale, "lifted vs nested: {}", (&hess - &h3).amax());
        for i in 0..14 {
            prop_assert!((grad[i] - g3[i]).abs() < 1e-12 * (1.0 + g3[i].abs()));
        }
    });
}

#[test]
fn covariance_step_derivatives_bicycle_with_two_sensor_types() {
    let model = BeliefModel::new(
        Bicycle {
            dt: 0.1,
            wheelbase: 0.4,
        },
        (
            RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1),
            PositionSensor::new([2.0, 0.0], 0.05, 0.5),
        ),
        Noise::diagonal(0.7, [0.02, 0.01, 0.03, 0.01], [0.01, 0.02, 0.01, 0.005]),
    )
    .unwrap();
    let l = StageLayout { nx: 4, nu: 2 };
    proptest!(config(16), |(xp in vec_in::<4>(-1.0, 1.0), u in vec_in::<2>(-1.5, 1.5),
                           e in proptest::collection::vec(-1.0..1.0f64, 16))| {
        let xn = model.dynamics().step(&xp, &u);
        prop_assume!(away_from_landmarks(&xn));
        let mut w = vec![0.0; l.len()];
        w[..4].copy_from_slice(xp.as_slice());
        w[4..6].copy_from_slice(u.as_slice());
        pack(&spd::<4>(&e), &mut w[l.p_prev()..l.x_next()]);
        w[l.x_next()..].copy_from_slice(xn.as_slice());
        ensure(check::covariance_step(&model, &w, &Default::default()))?;
    });
}

#[test]
fn stage_cost_derivatives() {
    let costs = CostSum::paper(SMatrix::<f64, 2, 2>::identity() * 0.02)
        .with(
            "barrier",
            0.5,
            BuiltinCost::Barrier(ObstacleBarrier {
                zones: vec![Circle {
                    center: [2.4, 0.1],
                    radius: 0.4,
                }],
                width: 0.2,
                position: (0, 1),
            }),
        )
        .unwrap();
    proptest!(config(32), |(w in proptest::collection::vec(-2.0..3.0f64, 3 + 6 + 2))| {
        ensure(check::stage_cost::<_, 3, 2>(&costs, 1, &w, &Default::default()))?;
    });
}

/// Linear-Gaussian case: the recursion must equal the textbook Kalman filter
/// `S = H P- H^T + R`, `K = P- H^T S^{-1}`, `P+ = (I - K H) P-`.
#[test]
fn linear_gaussian_equals_textbook_kalman_filter() {
    let di = DoubleIntegrator { dt: 0.1 };
    let c = DMatrix::from_row_slice(
        3,
        4,
        &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.3, 0.2, 1.0, -0.5],
    );
    let var = [0.04, 0.09, 0.25];
    let noise = Noise {
        eps: 0.5,
        initial_cov: spd::<4>(&[
            0.3, 0.2, -0.4, 0.1, 0.5, 0.2, 0.1, -0.3, 0.7, 0.2, 0.1, 0.9, 0.4, -0.2, 0.3, 0.6,
        ]),
        process_cov: SMatrix::from_diagonal(&SVector::from([0.01, 0.02, 0.03, 0.04])),
    };
    let model =
        BeliefModel::new(di, LinearSensor::<4>::new(&c, &var).unwrap(), noise.clone()).unwrap();
    let controls: Vec<_> = (0..30)
        .map(|t| Vector2::new((t as f64 * 0.3).sin(), 0.2))
        .collect();
    let traj = model
        .rollout(&SVector::from([0.0, 1.0, 0.5, -0.5]), &controls)
        .unwrap();

    let (a, _) = di.matrices();
    let e2 = noise.eps * noise.eps;
    let q = noise.process_cov * (di.dt * e2);
    let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&var)) * e2;
    let h = c.clone();
    let mut p = DMatrix::from_fn(4, 4, |i, j| noise.initial_cov[(i, j)] * e2);
    let ad = DMatrix::from_fn(4, 4, |i, j| a[(i, j)]);
    for t in 1..=30 {
        let prior = &ad * &p * ad.transpose() + DMatrix::from_fn(4, 4, |i, j| q[(i, j)]);
        let s = &h * &prior * h.transpose() + &r;
        let k = &prior * h.transpose() * s.try_inverse().unwrap();
        p = (DMatrix::identity(4, 4) - &k * &h) * &prior;
        let got = DMatrix::from_fn(4, 4, |i, j| traj.posteriors[t][(i, j)]);
        let gotp = DMatrix::from_fn(4, 4, |i, j| traj.priors[t][(i, j)]);
        assert!(
            (&got - &p).amax() < 1e-12,
            "step {t}: {}",
            (&got - &p).amax()
        );
        assert!((&gotp - &prior).amax() < 1e-12, "prior at step {t}");
    }
    // Covariances do not depend on the controls in the linear case.
    let other = model
        .rollout(&SVector::zeros(), &vec![Vector2::new(3.0, -1.0); 30])
        .unwrap();
    for t in 0..=30 {
        assert!((other.posteriors[t] - traj.posteriors[t]).amax() < 1e-14);
    }
}

#[test]
fn covariances_stay_symmetric_positive_definite_along_random_trajectories() {
    let model = paper_model();
    proptest!(config(32), |(us in proptest::collection::vec((-1.5..1.5f64, -3.0..3.0f64), 60))| {
        let controls: Vec<_> = us.iter().map(|&(v, w)| Vector2::new(v, w)).collect();
        let traj = model.rollout(&Vector3::new(2.0, -1.0, 0.0), &controls).unwrap();
        for t in 1..=60 {
            let (pm, pp) = (traj.priors[t], traj.posteriors[t]);
            prop_assert_eq!(pp, pp.transpose());
            prop_assert!(pp.cholesky().is_some(), "P+ not PD at step {}", t);
            prop_assert!(pm.cholesky().is_some(), "P- not PD at step {}", t);
            // The update never adds uncertainty: P- - P+ is PSD.
            let d = pm - pp;
            let eig = DMatrix::from_fn(3, 3, |i, j| d[(i, j)]).symmetric_eigenvalues();
            prop_assert!(eig.min() > -1e-14, "P- - P+ has eigenvalue {}", eig.min());
        }
    });
}

#[test]
fn rollout_matches_problem_md_batch_form() {
    // Batch update with S (nz x nz) at one step of paper-car equals the sequential one.
    let model = paper_model();
    let x = Vector3::new(2.0, -1.0, 0.3);
    let u = Vector2::new(1.0, 0.4);
    let p = model.initial_covariance() * 3.0;
    let (prior, post) = model.covariance_step(&x, &u, &p, &model.dynamics().step(&x, &u));
    let xn = model.dynamics().step(&x, &u);
    let (_, h, var) = linearize_sensor(model.sensor(), &xn);
    let pm = DMatrix::from_fn(3, 3, |i, j| prior[(i, j)]);
    let s = &h * &pm * h.transpose() + DMatrix::from_diagonal(&var);
    let batch = &pm - &pm * h.transpose() * s.try_inverse().unwrap() * &h * &pm;
    let got = DMatrix::from_fn(3, 3, |i, j| post[(i, j)]);
    assert!((&got - &batch).amax() < 1e-15);
    assert_eq!(sym_len(3), 6);
}

#[test]
fn bad_input_gives_errors_that_name_the_item() {
    let noise = || Noise::diagonal(1.0, [0.01; 3], [0.01; 3]);
    let rb = || RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1);
    let err = |e: ModelError| e.to_string();

    let e = BeliefModel::new(Unicycle { dt: -0.1 }, rb(), noise()).unwrap_err();
    assert_eq!(err(e), "dt is -0.1 (it must be positive)");
    let e = BeliefModel::new(Unicycle { dt: f64::NAN }, rb(), noise()).unwrap_err();
    assert!(err(e).contains("dt is NaN"));
    let e = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(vec![], 0.01, 0.1),
        noise(),
    )
    .unwrap_err();
    assert_eq!(e, ModelError::NoLandmarks);
    let e = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(vec![[1.0, f64::INFINITY]], 0.01, 0.1),
        noise(),
    )
    .unwrap_err();
    assert_eq!(err(e), "landmark 0 y is inf (it must be finite)");
    let e = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(LANDMARKS.to_vec(), 0.0, 0.1),
        noise(),
    )
    .unwrap_err();
    assert!(err(e).contains("base_var is 0 (it must be positive)"));
    let e = BeliefModel::new(
        Unicycle { dt: 0.1 },
        rb(),
        Noise::diagonal(1.0, [0.01, -0.01, 0.01], [0.01; 3]),
    )
    .unwrap_err();
    assert!(
        err(e.clone()).starts_with("initial covariance is not symmetric positive definite"),
        "{e}"
    );
    let mut asym = noise();
    asym.process_cov[(0, 1)] = 0.001;
    let e = BeliefModel::new(Unicycle { dt: 0.1 }, rb(), asym).unwrap_err();
    assert!(
        err(e.clone()).contains("entry (0, 1) is 0.001 but (1, 0) is 0"),
        "{e}"
    );
    let e = BeliefModel::new(
        Unicycle { dt: 0.1 },
        rb(),
        Noise {
            eps: 0.0,
            ..noise()
        },
    )
    .unwrap_err();
    assert_eq!(err(e), "eps is 0 (it must be positive)");
    let e = BeliefModel::new(
        Point { dt: 0.1 },
        rb(),
        Noise::diagonal(1.0, [0.01; 2], [0.01; 2]),
    )
    .unwrap_err();
    assert_eq!(
        err(e),
        "range-bearing heading index is state index 2, but the state has dimension 2"
    );
    let e = LinearSensor::<4>::new(&DMatrix::zeros(2, 3), &[0.1, 0.1]).unwrap_err();
    assert_eq!(err(e), "C columns has length 3 (it should be 4)");
    let e = LinearSensor::<2>::new(&DMatrix::identity(2, 2), &[0.1]).unwrap_err();
    assert_eq!(
        err(e),
        "linear sensor variances has length 1 (it should be 2)"
    );

    let model = paper_model();
    let mut controls = vec![Vector2::new(1.0, 0.0); 5];
    controls[3][1] = f64::NAN;
    let e = model
        .rollout(&Vector3::new(2.0, -1.0, 0.0), &controls)
        .unwrap_err();
    assert_eq!(err(e), "control u[3][1] is NaN (it must be finite)");
    let e = model
        .rollout(&Vector3::new(2.0, f64::NAN, 0.0), &controls)
        .unwrap_err();
    assert_eq!(err(e), "initial state x0[1] is NaN (it must be finite)");
    // Sitting on a landmark: the range is not differentiable there.
    let e = model
        .rollout(&Vector3::new(1.2, 0.4, 0.0), &[Vector2::new(0.0, 0.0)])
        .unwrap_err();
    assert_eq!(
        err(e),
        "at step 1: range-bearing sensor: the position (1.2, 0.4) is on landmark 0 at (1.2, 0.4) (range 0e0: the bearing is undefined there)"
    );
}

/// The sensors' beacons: range-bearing landmarks and position lights where
/// the noise grows with the distance, none where it does not; stacked
/// sensors list their parts' beacons in order; 3D sensors their
/// horizontal positions.
#[test]
fn sensors_declare_their_beacons() {
    let rb = RangeBearing::new(vec![[1.0, 2.0], [3.0, -1.0]], 0.01, 0.1);
    let flat = RangeBearing::new(vec![[1.0, 2.0]], 0.01, 0.0);
    let pos = PositionSensor::new([0.5, -0.5], 0.01, 0.2);
    assert_eq!(
        Observation::<3>::beacons(&rb),
        vec![[1.0, 2.0], [3.0, -1.0]]
    );
    assert!(Observation::<3>::beacons(&flat).is_empty());
    assert_eq!(Observation::<3>::beacons(&pos), vec![[0.5, -0.5]]);
    let both = (rb.clone(), pos.clone());
    assert_eq!(
        Observation::<3>::beacons(&both),
        vec![[1.0, 2.0], [3.0, -1.0], [0.5, -0.5]]
    );
    let stack = Composite(vec![flat, rb]);
    assert_eq!(
        Observation::<3>::beacons(&stack),
        vec![[1.0, 2.0], [3.0, -1.0]]
    );
    let rbe = RangeBearingElevation::new(vec![[1.0, 2.0, 3.0]], 0.01, 0.1);
    let p3 = PositionSensor3::new([4.0, 5.0, 6.0], 0.01, 0.1);
    assert_eq!(Observation::<12>::beacons(&rbe), vec![[1.0, 2.0]]);
    assert_eq!(Observation::<12>::beacons(&p3), vec![[4.0, 5.0]]);
    let linear = LinearSensor::<2>::new(&DMatrix::identity(2, 2), &[0.1, 0.1]).unwrap();
    assert!(Observation::<2>::beacons(&linear).is_empty());
}

/// A cost that declares [`Cost::affine_in_covariance`] whatever it is:
/// `tr(P) + a tr(P) x_0 + b tr(P P)` (affine in `P` only for `a = b = 0`),
/// the `P` terms at the terminal step alone when `terminal_only`.
struct Declared {
    a: f64,
    b: f64,
    terminal_only: bool,
}

impl Declared {
    fn value<D: Scalar>(&self, x: &SVector<D, 3>, p: &SMatrix<D, 3, 3>) -> D {
        p.trace() + p.trace() * x[0] * self.a + (p * p).trace() * self.b
    }
}

impl Cost<3, 2> for Declared {
    fn stage<D: Scalar>(
        &self,
        _t: usize,
        x: &SVector<D, 3>,
        p: &SMatrix<D, 3, 3>,
        u: &SVector<D, 2>,
    ) -> D {
        let effort = u.dot(u) * 0.02;
        if self.terminal_only {
            p.trace() + effort
        } else {
            self.value(x, p) + effort
        }
    }
    fn terminal<D: Scalar>(&self, x: &SVector<D, 3>, p: &SMatrix<D, 3, 3>) -> D {
        if self.terminal_only {
            self.value(x, p)
        } else {
            D::from(0.0)
        }
    }
    fn affine_in_covariance(&self) -> bool {
        true
    }
}

#[test]
fn covariance_affinity_declarations_are_probed() {
    // The built-in terms declare it truly.
    let paper = CostSum::paper(SMatrix::<f64, 2, 2>::identity() * 0.02);
    assert!(Cost::<3, 2>::affine_in_covariance(&paper));
    check::covariance_affine::<_, 3, 2>(&paper, 40).unwrap();
    let honest = Declared {
        a: 0.0,
        b: 0.0,
        terminal_only: false,
    };
    check::covariance_affine::<_, 3, 2>(&honest, 40).unwrap();
    // A product of P and x, a square of P, at a stage or only in the
    // terminal cost: refused, naming the entries.
    for (a, b, terminal_only, entry) in [
        (0.5, 0.0, false, "x[0]"),
        (0.0, 0.3, false, "P["),
        (0.5, 0.0, true, "x[0]"),
    ] {
        let false_claim = Declared {
            a,
            b,
            terminal_only,
        };
        let err = check::covariance_affine::<_, 3, 2>(&false_claim, 40).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, ModelError::FalseDeclaration { .. })
                && msg.contains("affine_in_covariance")
                && msg.contains(entry)
                && msg.contains(if terminal_only { "step 40" } else { "step 1" }),
            "{msg}"
        );
    }
    // A cost that does not declare it (the default) is not probed.
    struct Curved;
    impl Cost<3, 2> for Curved {
        fn stage<D: Scalar>(
            &self,
            _t: usize,
            _x: &SVector<D, 3>,
            p: &SMatrix<D, 3, 3>,
            _u: &SVector<D, 2>,
        ) -> D {
            (p * p).trace()
        }
    }
    assert!(!Cost::<3, 2>::affine_in_covariance(&Curved));
    check::covariance_affine::<_, 3, 2>(&Curved, 40).unwrap();
}
