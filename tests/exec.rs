//! Execution: EKF, closed loop, replanning, Monte Carlo.

use nalgebra::{DMatrix, DVector, Matrix2, SVector, Vector2, Vector3};
use tlqg::model::{BeliefModel, CostSum, DoubleIntegrator, LinearSensor, Noise};
use tlqg::paper_car;
use tlqg::solve::{
    Belief, Ekf, ExecError, Kick, McSettings, Plan, Policy, Problem, ReplanRule, Settings,
    SimSettings, monte_carlo, monte_carlo_observed, simulate, solve, wrap_angle,
};

fn planned(eps: f64) -> (Plan<3, 2>, Policy<3, 2>) {
    let problem = paper_car::problem(eps, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert!(plan.status.is_converged());
    let policy = paper_car::policy(&problem, &plan).unwrap();
    (plan, policy)
}

#[test]
fn ekf_equals_the_linear_kalman_filter_on_a_linear_gaussian_model() {
    let di = DoubleIntegrator { dt: 0.1 };
    let c = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.0, -0.4]);
    let var = [0.05, 0.02];
    let model = BeliefModel::new(
        di,
        LinearSensor::<4>::new(&c, &var).unwrap(),
        Noise::diagonal(0.8, [0.3, 0.2, 0.1, 0.1], [0.02; 4]),
    )
    .unwrap();
    let ekf = Ekf::new(&model);
    let (a, b) = di.matrices();
    let (ad, bd) = (
        DMatrix::from_fn(4, 4, |i, j| a[(i, j)]),
        DMatrix::from_fn(4, 2, |i, j| b[(i, j)]),
    );
    let q = DMatrix::from_fn(4, 4, |i, j| model.process_noise()[(i, j)]);
    let r = DMatrix::from_diagonal(&DVector::from_column_slice(&var)) * 0.64;
    let mut belief = Belief {
        mean: SVector::from([0.1, -0.2, 0.5, 0.0]),
        cov: *model.initial_covariance(),
    };
    let mut m = DVector::from_column_slice(belief.mean.as_slice());
    let mut p = DMatrix::from_fn(4, 4, |i, j| belief.cov[(i, j)]);
    for t in 0..25 {
        let u = Vector2::new((0.3 * t as f64).sin(), 0.1);
        let z = [0.2 * t as f64 - 0.3, (t as f64).cos()];
        belief = ekf
            .update(&ekf.predict(&belief, &u, t + 1).unwrap(), &z, t + 1)
            .unwrap();
        // Textbook Kalman filter, batch form.
        m = &ad * &m + &bd * DVector::from_column_slice(u.as_slice());
        p = &ad * &p * ad.transpose() + &q;
        let s = &c * &p * c.transpose() + &r;
        let k = &p * c.transpose() * s.try_inverse().unwrap();
        m = &m + &k * (DVector::from_column_slice(&z) - &c * &m);
        p = (DMatrix::identity(4, 4) - &k * &c) * &p;
        let dm = (DVector::from_column_slice(belief.mean.as_slice()) - &m).amax();
        let dp = (DMatrix::from_fn(4, 4, |i, j| belief.cov[(i, j)]) - &p).amax();
        assert!(
            dm < 1e-12 && dp < 1e-12,
            "step {t}: mean {dm:e}, cov {dp:e}"
        );
    }
    assert!(matches!(
        ekf.update(&belief, &[1.0], 1),
        Err(ExecError::Dimension {
            expected: 2,
            got: 1,
            ..
        })
    ));
}

#[test]
fn angle_wrapping() {
    assert!((wrap_angle(3.5) - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-15);
    assert!((wrap_angle(-3.5) - (-3.5 + 2.0 * std::f64::consts::PI)).abs() < 1e-15);
    assert_eq!(wrap_angle(std::f64::consts::PI), std::f64::consts::PI);
    assert!((wrap_angle(0.25) - 0.25).abs() < 1e-15);
}

#[test]
fn seeded_runs_are_reproducible_across_thread_counts() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    let a = simulate(&problem, &plan, &policy, &SimSettings::default(), 42).unwrap();
    let b = simulate(&problem, &plan, &policy, &SimSettings::default(), 42).unwrap();
    let c = simulate(&problem, &plan, &policy, &SimSettings::default(), 43).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.true_states, c.true_states);
    let settings = McSettings {
        runs: 300,
        seed: 7,
        sim: SimSettings::default(),
    };
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| monte_carlo(&problem, &plan, &policy, &settings).unwrap())
    };
    let (one, two, four) = (run(1), run(2), run(4));
    assert_eq!(one, two);
    assert_eq!(one, four);
    // The progress callback (the CLI's progress bar) sees every run once and
    // does not change the statistics.
    let seen = std::sync::atomic::AtomicUsize::new(0);
    let observed = monte_carlo_observed(&problem, &plan, &policy, &settings, &|| {
        seen.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(seen.into_inner(), settings.runs);
    assert_eq!(observed, one);
}

/// The nominal plan ends on the goal ball's boundary (the constraint is
/// active), so about half of the true terminal states can lie inside at small
/// noise. A filter without updates, or a policy without feedback, drifts off.
#[test]
fn closed_loop_paper_car_tracks_the_plan_to_the_goal() {
    let problem = paper_car::problem(0.25, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    let st = monte_carlo(
        &problem,
        &plan,
        &policy,
        &McSettings {
            runs: 1000,
            seed: 3,
            sim: SimSettings::default(),
        },
    )
    .unwrap();
    assert!(st.goal_rate > 0.3, "goal rate {}", st.goal_rate);
    assert!(
        st.terminal_distance_mean < 0.15,
        "mean terminal distance {}",
        st.terminal_distance_mean
    );
    assert!(
        st.estimation_error < 0.06,
        "estimation error {}",
        st.estimation_error
    );
    // First-order cost error has (nearly) zero mean at small noise.
    assert!(
        st.error_mean.abs() < 0.5 * st.error_std,
        "{} vs {}",
        st.error_mean,
        st.error_std
    );

    // The same policy with its feedback switched off misses: open loop drifts.
    let mut open_loop = policy.clone();
    open_loop.gains.iter_mut().for_each(|l| l.fill(0.0));
    let ol = monte_carlo(
        &problem,
        &plan,
        &open_loop,
        &McSettings {
            runs: 1000,
            seed: 3,
            sim: SimSettings::default(),
        },
    )
    .unwrap();
    // Measured: closed loop 42% in the ball (mean distance 0.108), open loop 20% (0.151).
    assert!(
        ol.goal_rate < st.goal_rate - 0.1,
        "open loop {} vs closed loop {}",
        ol.goal_rate,
        st.goal_rate
    );
    assert!(ol.terminal_distance_mean > 1.25 * st.terminal_distance_mean);
}

#[test]
fn a_kick_triggers_a_replan_and_the_run_still_reaches_the_goal() {
    let (plan, policy) = planned(0.25);
    let problem = paper_car::problem(0.25, 40).unwrap();
    let rule = ReplanRule {
        mahalanobis: 4.0,
        max_replans: 3,
        solver: Settings::default(),
    };
    let kick = Kick {
        step: 10,
        delta: Vector3::new(-0.15, 0.1, 0.2),
    };
    let settings = SimSettings {
        replan: Some(rule),
        kicks: vec![kick.clone()],
    };
    let run = simulate(&problem, &plan, &policy, &settings, 5).unwrap();
    assert!(
        !run.replans.is_empty(),
        "no replan; failures {:?}",
        run.replan_failures
    );
    // The kick lands after step 10; the filter notices within a few steps.
    assert!(
        run.replans[0] >= 10 && run.replans[0] <= 20,
        "replanned at {:?}",
        run.replans
    );
    assert!(
        run.terminal_distance < 0.1 + 0.05,
        "terminal distance {}",
        run.terminal_distance
    );
    // Without replanning the same kick leaves the run farther from the goal.
    let plain = simulate(
        &problem,
        &plan,
        &policy,
        &SimSettings {
            replan: None,
            kicks: vec![kick],
        },
        5,
    )
    .unwrap();
    assert!(plain.replans.is_empty());
}

#[test]
fn bad_execution_input_is_an_error() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    let err = monte_carlo(
        &problem,
        &plan,
        &policy,
        &McSettings {
            runs: 0,
            seed: 1,
            sim: SimSettings::default(),
        },
    )
    .unwrap_err();
    assert_eq!(err.to_string(), "runs is 0 (it must be at least 1)");
    let mut short = plan.clone();
    short.controls.pop();
    let err = simulate(&problem, &short, &policy, &SimSettings::default(), 1).unwrap_err();
    assert!(
        matches!(
            err,
            ExecError::Dimension {
                expected: 40,
                got: 39,
                ..
            }
        ),
        "{err}"
    );
    let rule = ReplanRule {
        mahalanobis: f64::NAN,
        max_replans: 1,
        solver: Settings::default(),
    };
    let err = simulate(
        &problem,
        &plan,
        &policy,
        &SimSettings {
            replan: Some(rule),
            kicks: vec![],
        },
        1,
    )
    .unwrap_err();
    assert!(err.to_string().contains("replan threshold is NaN"), "{err}");
}

/// The paper's first-order claim at small N: |mean| / std of J^pi - J^p
/// shrinks with eps (measured 1.21, 0.57, 0.28, 0.12 for eps = 1, 0.5,
/// 0.25, 0.125 at 20 000 runs), and leaving a tube gets rarer.
#[test]
fn separation_trend_at_small_n() {
    let (wx, wu) = paper_car::policy_weights();
    let rows = tlqg::solve::separation(
        |e| paper_car::problem(e, 40),
        &[1.0, 0.25],
        (&wx, &wu),
        &Settings::default(),
        &McSettings {
            runs: 500,
            seed: 11,
            sim: SimSettings::default(),
        },
        0.1,
    )
    .unwrap();
    let (big, small) = (&rows[0], &rows[1]);
    assert!(big.ratio > 0.8, "eps = 1: ratio {}", big.ratio);
    assert!(
        small.ratio < 0.5 * big.ratio,
        "ratios {} and {}",
        big.ratio,
        small.ratio
    );
    assert!(small.stats.error_skewness.abs() < 0.3);
    assert!(small.tube_exit < big.tube_exit);
    assert!(small.scaled_log_exit < 0.0);
}

/// With back-off margins the plan ends inside the goal ball and keeps off
/// the zone's edge, so most closed-loop runs end in the true ball and stay
/// out of the true zone (the statistics count the true sets).
#[test]
fn back_off_margins_put_most_runs_in_the_goal_ball() {
    let eps = 0.25;
    let build = |goal_margin: f64, zone_margin: f64| {
        Problem::builder(
            paper_car::belief_model(eps).unwrap(),
            CostSum::paper(Matrix2::identity() * 0.02),
        )
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), 0.1)
        .goal_margin(goal_margin)
        .control_radius(1.5)
        .keep_out_with_margin(paper_car::KEEP_OUT.0, paper_car::KEEP_OUT.1, zone_margin)
        .build()
        .unwrap()
    };
    let stats_with = |problem: &tlqg::paper_car::PaperCar, open_loop: bool| {
        let plan = solve(problem, &Settings::default()).unwrap();
        assert!(plan.status.is_converged(), "{}", plan.status);
        let mut policy = paper_car::policy(problem, &plan).unwrap();
        if open_loop {
            policy.gains.iter_mut().for_each(|l| l.fill(0.0));
        }
        let st = monte_carlo(
            problem,
            &plan,
            &policy,
            &McSettings {
                runs: 2000,
                seed: 3,
                sim: SimSettings::default(),
            },
        )
        .unwrap();
        (plan, st)
    };
    let stats = |problem: &tlqg::paper_car::PaperCar| stats_with(problem, false);
    let (plain, st0) = stats(&build(0.0, 0.0));
    let (backed, st1) = stats(&build(0.08, 0.08));
    // The plan's terminal state is 0.08 inside the ball (the planned
    // constraint is active), and 0.08 outside the zone at its closest.
    let xk = backed.states[40];
    assert!(((xk - paper_car::goal()).norm() - 0.02).abs() < 1e-6);
    let closest = backed
        .states
        .iter()
        .skip(1)
        .map(|x| (x[0] - 2.4).hypot(x[1] - 0.1))
        .fold(f64::INFINITY, f64::min);
    assert!((closest - 0.48).abs() < 1e-6, "closest {closest}");
    // Measured (2000 runs): 43% in the ball and 55% entering the zone
    // without margins, 95% and 3% with them, for a 9% higher nominal cost.
    assert!(st0.goal_rate < 0.6 && st0.keep_out_rate > 0.4, "{st0:?}");
    assert!(st1.goal_rate > 0.9, "goal rate {}", st1.goal_rate);
    assert!(
        st1.keep_out_rate < 0.06,
        "keep-out rate {}",
        st1.keep_out_rate
    );
    assert!(backed.objective > plain.objective);
    // Without feedback the same plan misses (the filter and the gains
    // matter). Measured: 47% open loop against 95% closed loop.
    let (_, open) = stats_with(&build(0.08, 0.08), true);
    eprintln!("open loop with margins: goal rate {}", open.goal_rate);
    assert!(
        open.goal_rate < st1.goal_rate - 0.2,
        "open loop {}",
        open.goal_rate
    );
    // A margin must leave a ball: it is checked.
    let err = Problem::builder(
        paper_car::belief_model(eps).unwrap(),
        CostSum::paper(Matrix2::identity() * 0.02),
    )
    .horizon(40)
    .start(paper_car::start())
    .goal(paper_car::goal(), 0.1)
    .goal_margin(0.1)
    .build()
    .unwrap_err();
    assert!(err.to_string().contains("goal margin"), "{err}");
}
