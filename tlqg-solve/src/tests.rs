//! Unit tests of the transcription: its Jacobian, gradient and Lagrangian
//! Hessian against finite differences, and the convexification's exactness
//! on the linearised dynamics.

use super::problem::{Problem, StageConstraints};
use super::settings::Settings;
use super::sqp::{InitialGuess, Sqp, Sweep};
use nalgebra::{DMatrix, Matrix2, SVector, Vector2, Vector3};
use tlqg_ad::{FdOptions, FdReport, Scalar, fd_jacobian};
use tlqg_model::sym::{pack, sym_len, unpack};
use tlqg_model::{
    BeliefModel, BuiltinCost, Circle, CostSum, Noise, ObstacleBarrier, RangeBearing, Unicycle,
};

/// A user constraint coupling speed and turn rate: `v * omega <= 0.8`.
#[derive(Clone)]
struct SpeedTurn;
impl StageConstraints<3, 2> for SpeedTurn {
    fn count(&self) -> usize {
        1
    }
    fn eval<D: Scalar>(&self, _i: usize, _t: usize, _x: &SVector<D, 3>, u: &SVector<D, 2>) -> D {
        u[0] * u[1] - 0.8
    }
}

type TestProblem = Problem<Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>;

fn problem(k: usize) -> TestProblem {
    let model = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(vec![[1.2, 0.4], [4.0, 0.6]], 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let barrier = ObstacleBarrier {
        zones: vec![Circle {
            center: [2.4, 0.1],
            radius: 0.4,
        }],
        width: 0.3,
        position: (0, 1),
    };
    let cost = CostSum::paper(Matrix2::identity() * 0.02)
        .with("barrier", 0.1, BuiltinCost::Barrier(barrier))
        .unwrap();
    Problem::builder(model, cost)
        .horizon(k)
        .start(Vector3::new(2.0, -1.0, 0.0))
        .goal(Vector3::new(2.6, -0.6, 0.3), 0.1)
        .control_radius(1.5)
        .keep_out([2.4, 0.1], 0.4)
        .state_bounds(
            SVector::from([-10.0, -10.0, f64::NEG_INFINITY]),
            SVector::from([10.0, 10.0, f64::INFINITY]),
        )
        .constraints(SpeedTurn)
        .build()
        .unwrap()
}

/// A deterministic pseudo-random sequence in [-1, 1).
fn noise(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Reads the primal variables `[u_{t-1}, x_t, P_t]_t` of the iterate.
fn get_z(
    s: &Sqp<'_, Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>,
) -> Vec<f64> {
    let l = &s.lay;
    let mut z = vec![0.0; l.n_main];
    for t in 1..=l.k {
        z[l.col_u(t)..l.col_u(t) + 2].copy_from_slice(s.it.u[t - 1].as_slice());
        z[l.col_x(t)..l.col_x(t) + 3].copy_from_slice(s.it.x[t].as_slice());
        pack(&s.it.p[t], &mut z[l.col_p(t)..l.col_p(t) + 6]);
    }
    z
}

/// Sets the primal variables and evaluates everything the subproblem needs.
fn set_z(
    s: &mut Sqp<'_, Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>,
    z: &[f64],
) {
    let l = s.lay.clone();
    for t in 1..=l.k {
        s.it.u[t - 1] = Vector2::from_column_slice(&z[l.col_u(t)..l.col_u(t) + 2]);
        s.it.x[t] = Vector3::from_column_slice(&z[l.col_x(t)..l.col_x(t) + 3]);
        s.it.p[t] = unpack(&z[l.col_p(t)..l.col_p(t) + 6]);
    }
    s.eval_first().expect("finite");
    s.fill_vectors();
}

/// A point away from the optimum, with dynamics gaps and covariances off
/// their recursion, and random multipliers.
fn perturbed<'a>(
    p: &'a TestProblem,
    settings: &'a Settings,
) -> (
    Sqp<'a, Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>,
    Vec<f64>,
) {
    let mut r = noise(7);
    let controls: Vec<_> = (0..p.horizon())
        .map(|_| Vector2::new(0.8 + 0.3 * r(), 0.9 * r()))
        .collect();
    let mut s = Sqp::new(p, settings, InitialGuess::Controls(&controls)).unwrap();
    let mut z = get_z(&s);
    for v in z.iter_mut() {
        *v += 0.01 * r();
    }
    set_z(&mut s, &z);
    for y in s.y.iter_mut() {
        *y = r();
    }
    (s, z)
}

fn dense(a: &faer::sparse::SparseColMat<usize, f64>) -> DMatrix<f64> {
    let ar = a.as_ref();
    let sym = ar.symbolic();
    let mut d = DMatrix::zeros(ar.nrows(), ar.ncols());
    for j in 0..ar.ncols() {
        for k in sym.col_ptr()[j]..sym.col_ptr()[j + 1] {
            d[(sym.row_idx()[k], j)] += ar.val()[k];
        }
    }
    d
}

/// The nonlinear functions whose linearisations are the subproblem's rows:
/// `c(z) = -b(z)` on the equality, keep-out and user rows.
fn residual_rows(
    s: &Sqp<'_, Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>,
) -> Vec<usize> {
    let l = &s.lay;
    let mut rows: Vec<usize> = (0..l.n_eq).collect();
    for t in 1..=l.k {
        rows.push(l.keep_row(t, 0));
        rows.push(l.user_row(t, 0));
    }
    rows
}

#[test]
fn constraint_jacobian_gradient_and_lagrangian_hessian_match_finite_differences() {
    let p = problem(6);
    let settings = Settings::default();
    let (mut s, z0) = perturbed(&p, &settings);
    let y = s.y.clone();
    let rows = residual_rows(&s);
    let n = s.lay.n_main;
    let opts = FdOptions::default();

    // Constraint Jacobian: the rows of A against differences of c(z).
    let a = dense(&s.assemble_a());
    let exact = DMatrix::from_fn(rows.len(), n, |i, j| a[(rows[i], j)]);
    let fd = fd_jacobian(
        |z, out| {
            set_z(&mut s, z);
            for (i, &r) in rows.iter().enumerate() {
                out[i] = -s.b[r];
            }
        },
        &z0,
        rows.len(),
        &opts,
    );
    let rep = FdReport::compare(&exact, &fd).unwrap();
    rep.ensure(1e-6)
        .unwrap_or_else(|e| panic!("constraint Jacobian: {e}\n{rep}"));

    // Objective gradient against differences of J.
    set_z(&mut s, &z0);
    let grad = DMatrix::from_row_slice(1, n, &s.q[..n]);
    let fd = fd_jacobian(
        |z, out| {
            set_z(&mut s, z);
            out[0] = super::sqp::measure(s.prob, &s.lay, &s.it).objective;
        },
        &z0,
        1,
        &opts,
    );
    FdReport::compare(&grad, &fd).unwrap().ensure(1e-6).unwrap();

    // Lagrangian Hessian (sum of the stage windows, before convexification)
    // against differences of the Lagrangian gradient q + A^T y.
    set_z(&mut s, &z0);
    s.y.copy_from_slice(&y);
    // (The exact Hessian, zones' curvature included, as at a feasible
    // iterate: while infeasible the solver leaves that curvature out.)
    s.meas.primal_inf = 0.0;
    let windows = s.eval_hessians().unwrap();
    let hess = global_hessian(&s, &windows);
    let fd = fd_jacobian(
        |z, out| {
            set_z(&mut s, z);
            let a = dense(&s.assemble_a());
            for j in 0..n {
                out[j] = s.q[j] + rows.iter().map(|&r| a[(r, j)] * y[r]).sum::<f64>();
            }
        },
        &z0,
        n,
        &opts,
    );
    let rep = FdReport::compare(&hess, &fd).unwrap();
    rep.ensure(1e-5)
        .unwrap_or_else(|e| panic!("Lagrangian Hessian: {e}\n{rep}"));
}

/// The stage windows `[x_{t-1}, P_{t-1}, u_{t-1}, x_t, P_t]` summed into the
/// full Hessian over the primal variables.
fn global_hessian(
    s: &Sqp<'_, Unicycle, RangeBearing, CostSum<BuiltinCost<2>>, SpeedTurn, 3, 2>,
    windows: &[DMatrix<f64>],
) -> DMatrix<f64> {
    let l = &s.lay;
    let off = 3 + sym_len(3);
    let mut h = DMatrix::zeros(l.n_main, l.n_main);
    for t in 1..=l.k {
        let col = |a: usize| {
            if t == 1 {
                a.checked_sub(off).map(|a| l.col_u(1) + a)
            } else {
                Some(l.col_x(t - 1) + a)
            }
        };
        for a in 0..l.nwin() {
            for b in 0..l.nwin() {
                if let (Some(i), Some(j)) = (col(a), col(b)) {
                    h[(i, j)] += windows[t - 1][(a, b)];
                }
            }
        }
    }
    h
}

/// On the linearised dynamics the convexified QP objective equals the exact
/// (augmented) one up to a constant: their difference is the same at any
/// two steps that satisfy the linearised equalities.
#[test]
fn convexification_is_exact_on_the_linearised_dynamics() {
    convexification_model_check(&[]);
}

/// With active control balls the sweep adds `sigma_t/2 (n_t^T du_t)^2`
/// along their normals `n_t`, and nothing else: the convexified objective
/// equals the exact one plus those terms (and the `mu` shift) up to a
/// constant, with `sigma_t` at least the stage's scale.
#[test]
fn convexification_with_ball_normals_adds_only_the_normal_terms() {
    let c = std::f64::consts::FRAC_1_SQRT_2;
    convexification_model_check(&[(2, [1.0, 0.0]), (5, [c, -c]), (8, [0.6, 0.8])]);
}

/// The model check of the two tests above, with unit normals
/// `(stage, n)` given to the sweep as active control balls.
fn convexification_model_check(normals: &[(usize, [f64; 2])]) {
    let p = problem(8);
    let settings = Settings::default();
    let (mut s, _) = perturbed(&p, &settings);
    // Multipliers of a converged-like point: positive where inequalities may bind.
    let l = s.lay.clone();
    let a = s.assemble_a();
    s.multipliers(&a);
    let mut windows = s.eval_hessians().unwrap();
    let augs = s.augmentation(&windows);
    let aug = s.apply_augmentation(&augs, &mut windows);
    let exact_h = global_hessian(&s, &windows);
    let mut qcorr = vec![0.0; l.n];
    let mut gains = vec![DMatrix::zeros(2, 3 + sym_len(3)); l.k];
    let mut mu = 0.0;
    let mut sweep = Sweep::default();
    s.prepare_sweep(&windows, &mut sweep);
    if !normals.is_empty() {
        sweep.normals = vec![0.0; 2 * l.k];
        for &(t, n) in normals {
            sweep.normals[2 * (t - 1)..2 * t].copy_from_slice(&n);
        }
    }
    while !s.convexify(mu, &mut qcorr, &mut gains, &mut sweep) {
        mu = (mu * 10.0f64).max(1e-6);
    }
    for t in 1..=l.k {
        let sigma = sweep.normal_shifts[t - 1];
        match normals.iter().any(|&(tn, _)| tn == t) {
            true => assert!(sigma >= 1.0, "stage {t}: sigma {sigma}"),
            false => assert_eq!(sigma, 0.0, "stage {t}"),
        }
    }
    let shifts = sweep.normal_shifts.clone();
    let blocks = sweep.blocks;
    // The shift mu adds mu/2 |du|^2 to the exact model.
    let ad = dense(&a);
    let mut r = noise(11);
    let mut models = Vec::new();
    for _ in 0..3 {
        // A step satisfying the linearised equalities: random du, then x, P
        // by forward substitution (the rows have +I on x_t and P_t).
        let mut d = vec![0.0; l.n_main];
        for t in 1..=l.k {
            for i in 0..2 {
                d[l.col_u(t) + i] = r();
            }
            for (rows, cols) in [(l.dyn_row(t), l.col_x(t)), (l.cov_row(t), l.col_p(t))] {
                let nr = if rows == l.dyn_row(t) { 3 } else { 6 };
                for i in 0..nr {
                    let row = rows + i;
                    let mut v = s.b[row];
                    for j in 0..l.n_main {
                        if j != cols + i {
                            v -= ad[(row, j)] * d[j];
                        }
                    }
                    d[cols + i] = v / ad[(row, cols + i)];
                }
            }
        }
        let dv = nalgebra::DVector::from_column_slice(&d);
        let m_exact = (0..l.n_main).map(|j| (s.q[j] + aug[j]) * d[j]).sum::<f64>()
            + 0.5 * (dv.transpose() * &exact_h * &dv)[0]
            + 0.5
                * mu
                * (1..=l.k)
                    .map(|t| d[l.col_u(t)].powi(2) + d[l.col_u(t) + 1].powi(2))
                    .sum::<f64>()
            + normals
                .iter()
                .map(|&(t, n)| {
                    let nd = n[0] * d[l.col_u(t)] + n[1] * d[l.col_u(t) + 1];
                    0.5 * shifts[t - 1] * nd * nd
                })
                .sum::<f64>();
        let mut hb = DMatrix::zeros(l.n_main, l.n_main);
        let ns = 3 + sym_len(3);
        for t in 1..=l.k {
            let (first, base) = if t == 1 {
                (ns, l.col_u(1))
            } else {
                (0, l.col_x(t - 1))
            };
            for a in first..ns + 2 {
                for b in first..ns + 2 {
                    hb[(base + a - first, base + b - first)] += blocks[t - 1][(a, b)];
                }
            }
        }
        let m_conv = (0..l.n_main)
            .map(|j| (s.q[j] + aug[j] + qcorr[j]) * d[j])
            .sum::<f64>()
            + 0.5 * (dv.transpose() * &hb * &dv)[0];
        models.push(m_exact - m_conv);
        // The convexified blocks are positive semidefinite.
        for blk in &blocks {
            assert!(blk.clone().symmetric_eigenvalues().min() > -1e-9 * blk.amax().max(1.0));
        }
    }
    let scale = models.iter().map(|m| m.abs()).fold(1.0, f64::max);
    assert!((models[0] - models[1]).abs() < 1e-9 * scale, "{models:?}");
    assert!((models[0] - models[2]).abs() < 1e-9 * scale, "{models:?}");
}

/// `solve` keeps the best of its attempts: converged before feasible before
/// the rest; converged and feasible plans by the lower objective, the rest
/// by the smaller violation (a lower objective must not hide a worse
/// violation).
#[test]
fn attempts_rank_by_certificate_then_objective_or_violation() {
    use super::plan::Status;
    use super::sqp::rank;
    let p = problem(10);
    let set = Settings::default();
    let base = super::sqp::solve_with(
        &p,
        &set,
        InitialGuess::Default,
        &mut (),
        &mut super::qp::ClarabelBackend::default(),
    )
    .unwrap();
    let with = |status: Status, objective: f64, primal_inf: f64| {
        let mut q = base.clone();
        q.status = status;
        q.objective = objective;
        q.residuals.primal_inf = primal_inf;
        q
    };
    let converged = with(Status::Converged, 3.0, 0.0);
    let feasible_low = with(Status::IterationLimit, 1.0, 0.0);
    let feasible_high = with(Status::IterationLimit, 2.0, 0.0);
    let infeasible_low_j = with(Status::IterationLimit, 0.5, 1e-2);
    let infeasible_small_viol = with(Status::IterationLimit, 5.0, 1e-4);
    let order = [
        &converged,
        &feasible_low,
        &feasible_high,
        &infeasible_small_viol,
        &infeasible_low_j,
    ];
    for w in order.windows(2) {
        assert!(
            rank(w[0], &set) > rank(w[1], &set),
            "{:?} should beat {:?}",
            (&w[0].status, w[0].objective, w[0].residuals.primal_inf),
            (&w[1].status, w[1].objective, w[1].residuals.primal_inf)
        );
    }
    let converged_low = with(Status::Converged, 1.0, 0.0);
    assert!(rank(&converged_low, &set) > rank(&converged, &set));
}

/// The control scale follows the effort weights' shape inside the control
/// ball: equal weights give `r_u / sqrt(NU)` exactly (the solver's steps
/// are then as before the scale had a shape), a weight 100 times larger
/// a scale 10 times smaller, and the vector's length stays `r_u`.
#[test]
fn control_scale_follows_the_effort_weights() {
    let build = |w: [f64; 2]| {
        let model = BeliefModel::new(
            Unicycle { dt: 0.1 },
            RangeBearing::new(vec![[1.2, 0.4]], 0.01, 0.1),
            Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
        )
        .unwrap();
        let cost = CostSum::paper(Matrix2::from_diagonal(&Vector2::new(w[0], w[1])));
        Problem::builder(model, cost)
            .horizon(10)
            .start(Vector3::zeros())
            .control_radius(1.5)
            .build()
            .unwrap()
    };
    let equal = build([0.02, 0.02]).control_scale();
    assert_eq!(equal, Vector2::from_element(1.5 / 2f64.sqrt()));
    let s = build([0.02, 2.0]).control_scale();
    assert!((s[0] / s[1] - 10.0).abs() < 1e-12, "{s:?}");
    assert!((s.norm() - 1.5).abs() < 1e-12, "{s:?}");
    // No effort on a control: the components count as equal.
    assert_eq!(
        build([0.0, 0.02]).control_scale(),
        Vector2::from_element(1.5 / 2f64.sqrt())
    );
}

/// A cost affine in the covariance ([`tlqg_model::Cost::affine_in_covariance`])
/// has its Hessian taken over `(x_t, u_{t-1})` alone: the windows equal
/// those of the full Hessian over `(x_t, P_t, u_{t-1})` to rounding.
#[test]
fn covariance_affine_cost_hessian_matches_the_full_one() {
    let p = problem(6);
    let settings = Settings::default();
    let (mut s, _) = perturbed(&p, &settings);
    s.meas.primal_inf = 0.0;
    assert!(
        s.xu.is_some(),
        "the paper's cost and the barrier are affine in P"
    );
    let reduced = s.eval_hessians().unwrap();
    s.xu = None;
    let full = s.eval_hessians().unwrap();
    let scale = full
        .iter()
        .flat_map(|w| w.iter())
        .fold(1.0f64, |m, v| m.max(v.abs()));
    for (t, (a, b)) in reduced.iter().zip(&full).enumerate() {
        let d = (a - b).amax();
        assert!(
            d <= 1e-12 * scale,
            "stage {}: windows differ by {d:e}",
            t + 1
        );
    }
}

/// `Problem::build` probes a cost's claim to be affine in the covariance and
/// refuses a false one.
#[test]
fn a_false_covariance_affinity_claim_is_refused_at_build() {
    #[derive(Clone)]
    struct Claims;
    impl tlqg_model::Cost<3, 2> for Claims {
        fn stage<D: Scalar>(
            &self,
            _t: usize,
            x: &SVector<D, 3>,
            p: &nalgebra::SMatrix<D, 3, 3>,
            _u: &SVector<D, 2>,
        ) -> D {
            p.trace() * x[1]
        }
        fn affine_in_covariance(&self) -> bool {
            true
        }
    }
    let model = problem(6).model().clone();
    let err = Problem::builder(model, Claims)
        .horizon(6)
        .start(Vector3::new(2.0, -1.0, 0.0))
        .build()
        .err()
        .expect("refused");
    assert!(
        matches!(
            err,
            crate::SolveError::Model(tlqg_model::ModelError::FalseDeclaration { .. })
        ) && err.to_string().contains("x[1]"),
        "{err}"
    );
}

/// The second-order correction's right-hand side at a trial point
/// `z1 = z0 + d`: every inequality and cone row relinearised there and
/// shifted back by the step, `b(z1) + A(z0) d` with `b(z1)` evaluated from
/// scratch at `z1`; the dynamics, covariance, trust-region and slack rows
/// keep `b(z0)`. The keep-out rows' correction is the zone's curvature, so
/// it differs from the plain linearisation `b(z0)`.
#[test]
fn second_order_correction_relinearises_the_inequality_rows_at_the_trial() {
    let p = problem(6);
    let settings = Settings::default();
    let (mut s, z0) = perturbed(&p, &settings);
    let a = s.assemble_a();
    let b0 = s.b.clone();
    let mut r = noise(11);
    let d: Vec<f64> = (0..s.lay.n_main).map(|_| 0.05 * r()).collect();
    let z1: Vec<f64> = z0.iter().zip(&d).map(|(a, b)| a + b).collect();
    let l = s.lay.clone();
    let mut trial = s.it.clone();
    for t in 1..=l.k {
        trial.u[t - 1] = Vector2::from_column_slice(&z1[l.col_u(t)..l.col_u(t) + 2]);
        trial.x[t] = Vector3::from_column_slice(&z1[l.col_x(t)..l.col_x(t) + 3]);
    }
    let bs = s.correction_rhs(&trial, &d, &a);
    set_z(&mut s, &z1);
    let b1 = s.b.clone();
    let mut dfull = DMatrix::zeros(l.n, 1);
    for (i, v) in d.iter().enumerate() {
        dfull[i] = *v;
    }
    let ad = dense(&a) * dfull;
    let mut relinearised = vec![false; l.rows];
    for t in 1..=l.k {
        relinearised[l.keep_row(t, 0)] = true;
        relinearised[l.user_row(t, 0)] = true;
        for idx in 0..l.bx.len() {
            relinearised[l.bx_row(t, idx)] = true;
        }
        for i in 0..=2 {
            relinearised[l.ctrl_row(t) + i] = true;
        }
    }
    for i in 0..=3 {
        relinearised[l.goal_row() + i] = true;
    }
    let mut curvature = 0.0f64;
    for row in 0..l.rows {
        if relinearised[row] {
            let want = b1[row] + ad[row];
            assert!(
                (bs[row] - want).abs() <= 1e-12 * (1.0 + want.abs()),
                "row {row}: {} against {want}",
                bs[row]
            );
        } else {
            assert_eq!(bs[row], b0[row], "row {row} keeps its right-hand side");
        }
    }
    for t in 1..=l.k {
        let row = l.keep_row(t, 0);
        curvature = curvature.max((bs[row] - b0[row]).abs());
    }
    assert!(
        curvature > 1e-6,
        "the zone's curvature shows: {curvature:e}"
    );
}
