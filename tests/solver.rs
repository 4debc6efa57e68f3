//! The trajectory optimiser on paper-car, closed-form cases and bad input.

use nalgebra::{DMatrix, Matrix2, SMatrix, SVector, Vector2, Vector3};
use tlqg::model::{
    BeliefModel, CostSum, Dynamics, LinearSensor, Noise, Point, RangeBearing, Scalar, Unicycle,
    total_cost,
};
use tlqg::paper_car;
use tlqg::solve::{InitialGuess, Plan, Problem, Settings, SolveError, Status, solve, solve_with};

/// Every number of a plan re-derived independently: the controls rolled out
/// through the model give the plan's states, covariances and objective.
pub(crate) fn rederive<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    plan: &Plan<NX, NU>,
) -> f64
where
    M: Dynamics<NX, NU>,
    S: tlqg::model::Observation<NX>,
    C: tlqg::model::Cost<NX, NU>,
{
    let traj = problem
        .model()
        .rollout(problem.start(), &plan.controls)
        .expect("finite rollout");
    for t in 0..=problem.horizon() {
        assert!(
            (traj.states[t] - plan.states[t]).amax() < 1e-9,
            "state {t} differs from the rollout"
        );
        assert!(
            (traj.posteriors[t] - plan.covariances[t]).amax() < 1e-12,
            "covariance {t} differs"
        );
    }
    total_cost(problem.cost(), &traj)
}

/// A certified optimum at the measured objective: converged, every
/// constraint to 1e-8, the dual and complementarity residuals within the
/// settings' tolerances, the objective re-derived by a rollout to 1e-9 and
/// within 1e-6 of `measured`.
fn assert_certified<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    plan: &Plan<NX, NU>,
    set: &Settings,
    measured: f64,
) where
    M: Dynamics<NX, NU>,
    S: tlqg::model::Observation<NX>,
    C: tlqg::model::Cost<NX, NU>,
{
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    let r = &plan.residuals;
    assert!(r.primal_inf <= 1e-8, "{r:?}");
    assert!(
        r.dual_inf <= set.tol_dual && r.compl <= set.tol_compl,
        "{r:?}"
    );
    assert!((rederive(problem, plan) - plan.objective).abs() < 1e-9);
    assert!(
        (plan.objective - measured).abs() < 1e-6,
        "{}",
        plan.objective
    );
}

#[test]
fn paper_car_converges_to_the_reference_optimum() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    assert!(plan.iterations <= 50, "{} iterations", plan.iterations);
    // Recorded objective; the CasADi + IPOPT reference (problem.md) is 2.1815121.
    assert!(
        (plan.objective - 2.1815121).abs() < 5e-7,
        "J = {:.9}",
        plan.objective
    );
    // Independent re-evaluation.
    let j = rederive(&problem, &plan);
    assert!(
        (j - plan.objective).abs() < 1e-10,
        "rollout J {j} vs plan J {}",
        plan.objective
    );
    // Every constraint holds to 1e-6, and the KKT conditions to the tolerances.
    let r = &plan.residuals;
    assert!(
        r.primal_inf <= 1e-6 && r.dynamics <= 1e-9 && r.covariance <= 1e-12,
        "{r:?}"
    );
    assert!(r.goal_margin.unwrap() >= -1e-6);
    assert!(r.control_margin.iter().all(|&m| m >= -1e-6));
    let s = Settings::default();
    assert!(r.dual_inf <= s.tol_dual && r.compl <= s.tol_compl, "{r:?}");
    // The keep-out zone is active: touched, not entered.
    let min_margin = r.keep_out_margin[0]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(
        min_margin.abs() < 1e-6,
        "closest approach to the zone {min_margin}"
    );
    // The path passes right of the zone (problem.md) and ends in the goal ball.
    let t_mid = (1..=40).min_by(|&a, &b| {
        let d = |t: usize| (plan.states[t][1] - 0.1).abs();
        d(a).partial_cmp(&d(b)).unwrap()
    });
    assert!(
        plan.states[t_mid.unwrap()][0] > 2.4,
        "passes left of the zone"
    );
    // Multipliers are consistent: the goal and keep-out ones are active.
    assert!(plan.multipliers.goal.as_ref().unwrap()[0] > 0.0);
}

#[test]
fn k_sweep_converges_within_fifty_iterations() {
    // (K, objective recorded with this solver); the covariance sum grows with K.
    for (k, j) in [
        (20, 1.2464311),
        (80, 3.7238074),
        (160, 6.3797073),
        (320, 11.0511579),
    ] {
        let problem = paper_car::problem(1.0, k).unwrap();
        let plan = solve(&problem, &Settings::default()).unwrap();
        assert_eq!(plan.status, Status::Converged, "K = {k}: {}", plan.status);
        assert!(
            plan.iterations <= 50,
            "K = {k}: {} iterations",
            plan.iterations
        );
        assert!(plan.residuals.primal_inf <= 1e-6, "K = {k}");
        assert!(
            (plan.objective - j).abs() < 1e-6,
            "K = {k}: J = {:.9}",
            plan.objective
        );
        assert!((rederive(&problem, &plan) - plan.objective).abs() < 1e-9);
    }
}

/// The default subproblem backend (the interior point with a cached
/// factorisation and the active-set step) and Clarabel take the SQP through
/// the same iterates to the same plan, every subproblem solved by the
/// interior point itself; so does the interior point without the step.
#[test]
fn both_subproblem_backends_give_the_same_plan() {
    use tlqg::solve::{ClarabelBackend, IpmBackend};
    let problem = paper_car::problem(1.0, 40).unwrap();
    let mut ipm = IpmBackend::default();
    let a = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Default,
        &mut (),
        &mut ipm,
    )
    .unwrap();
    let b = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Default,
        &mut (),
        &mut ClarabelBackend::default(),
    )
    .unwrap();
    assert_eq!(a.status, Status::Converged);
    assert_eq!(b.status, Status::Converged);
    assert_eq!(ipm.counts, (a.iterations, 0), "{:?}", ipm.last_fallback);
    assert_eq!(a.iterations, b.iterations);
    assert!((a.objective - 2.1815120982).abs() < 1e-9, "{}", a.objective);
    assert!((a.objective - b.objective).abs() < 1e-10);
    for (ua, ub) in a.controls.iter().zip(&b.controls) {
        assert!((ua - ub).norm() < 1e-6);
    }
    // The active-set step solves most warm subproblems (15 of 20 when
    // measured), and the interior point alone gives the same plan.
    assert!(ipm.active_set.0 >= 10, "{:?}", ipm.active_set);
    let mut plain = IpmBackend::with_settings(tlqg::solve::IpmSettings {
        active_set: false,
        ..Default::default()
    })
    .unwrap();
    let c = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Default,
        &mut (),
        &mut plain,
    )
    .unwrap();
    assert_eq!(plain.active_set, (0, 0));
    assert_eq!(c.iterations, a.iterations);
    assert!((a.objective - c.objective).abs() < 1e-10);
    for (ua, uc) in a.controls.iter().zip(&c.controls) {
        assert!((ua - uc).norm() < 1e-6);
    }
    assert!(ipm.iterations < plain.iterations);
}

/// Point model with a linear sensor: the covariances do not depend on the
/// controls, so the optimum is the minimum-energy control into the goal
/// ball: constant velocity to the ball's point nearest the free end point.
#[test]
fn linear_gaussian_case_matches_the_minimum_energy_solution() {
    let (k, dt, w) = (25usize, 0.2, 0.3);
    let sensor = LinearSensor::<2>::new(&DMatrix::identity(2, 2), &[0.05, 0.08]).unwrap();
    let model = BeliefModel::new(
        Point { dt },
        sensor,
        Noise::diagonal(1.0, [0.1, 0.2], [0.02, 0.01]),
    )
    .unwrap();
    let x0 = Vector2::new(0.5, -1.0);
    let goal = Vector2::new(3.0, 2.0);
    let r_g = 0.4;
    let problem = Problem::builder(model.clone(), CostSum::paper(Matrix2::identity() * w))
        .horizon(k)
        .start(x0)
        .goal(goal, r_g)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    let target = goal - (goal - x0).normalize() * r_g;
    let u_star = (target - x0) / (k as f64 * dt);
    for (t, u) in plan.controls.iter().enumerate() {
        assert!(
            (u - u_star).amax() < 1e-6,
            "u[{t}] = {u:?}, expected {u_star:?}"
        );
    }
    let traces = model
        .rollout(&x0, &vec![Vector2::zeros(); k])
        .unwrap()
        .trace_sum();
    let j_star = traces + k as f64 * w * u_star.norm_squared();
    assert!(
        (plan.objective - j_star).abs() < 1e-8,
        "J {} vs {}",
        plan.objective,
        j_star
    );
}

#[test]
fn warm_start_from_the_solution_converges_at_once() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let again = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Warm(&plan),
        &mut (),
        &mut tlqg::solve::ClarabelBackend::default(),
    )
    .unwrap();
    assert_eq!(again.status, Status::Converged);
    assert!(again.iterations <= 2, "{} iterations", again.iterations);
    assert!((again.objective - plan.objective).abs() < 1e-9);
}

#[test]
fn tiny_time_limit_returns_the_best_iterate() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let s = Settings {
        max_time: std::time::Duration::from_micros(1),
        ..Settings::default()
    };
    let plan = solve(&problem, &s).unwrap();
    assert_eq!(plan.status, Status::TimeLimit);
    assert!(plan.states.iter().all(|x| x.iter().all(|v| v.is_finite())));
    assert!(plan.objective.is_finite());
}

#[test]
fn plainly_unreachable_goal_is_rejected_with_the_shortfall() {
    let model = paper_car::belief_model(1.0).unwrap();
    let err = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(Vector3::new(12.0, 1.0, 0.0), 0.1)
        .control_radius(1.5)
        .build()
        .unwrap_err();
    match err {
        SolveError::GoalOutOfReach {
            reach, shortfall, ..
        } => {
            assert!((reach - 6.0).abs() < 1e-12);
            let d = (10.0f64.powi(2) + 2.0f64.powi(2)).sqrt() - 0.1;
            assert!((shortfall - (d - 6.0)).abs() < 1e-9);
        }
        e => panic!("wrong error {e}"),
    }
}

#[test]
fn start_inside_a_keep_out_zone_is_rejected() {
    let model = paper_car::belief_model(1.0).unwrap();
    let err = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(Vector3::new(2.3, 0.0, 0.0))
        .goal(paper_car::goal(), 0.1)
        .keep_out([2.4, 0.1], 0.4)
        .build()
        .unwrap_err();
    assert!(
        matches!(err, SolveError::StartInKeepOut { zone: 0, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("inside keep-out zone 0"), "{err}");
}

#[test]
fn goal_inside_a_keep_out_zone_is_locally_infeasible() {
    let model = paper_car::belief_model(1.0).unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(Vector3::new(2.4, 0.1, 0.0), 0.1)
        .control_radius(1.5)
        .keep_out([2.4, 0.1], 0.4)
        .build()
        .unwrap();
    let plan = solve(
        &problem,
        &Settings {
            max_iter: 100,
            ..Settings::default()
        },
    )
    .unwrap();
    let (v, text) = locally_infeasible(&plan);
    assert!(!v.is_empty());
    assert!(
        text.contains("goal ball") || text.contains("keep-out zone 0"),
        "{text}"
    );
    assert!(v.iter().all(|x| x.amount > 1e-3), "{text}");
    // The restoration phase ran and ended at the least violation there is:
    // within the zone of radius 0.4 around the goal centre every final
    // position violates the goal ball and the zone by 0.3 together.
    let r = restoration_evidence(&plan);
    assert!((r.violation - 0.3).abs() < 1e-3, "{text}");
    assert!(text.contains("restoration phase"), "{text}");
}

/// The restoration phase's evidence of a locally infeasible plan.
fn restoration_evidence<const NX: usize, const NU: usize>(
    plan: &Plan<NX, NU>,
) -> tlqg::solve::Restoration {
    match &plan.status {
        Status::LocallyInfeasible(inf) => {
            let r = inf.restoration.clone().expect("the restoration phase ran");
            assert!(r.violation > 1e-6 && r.iterations >= r.stalled_for, "{r:?}");
            r
        }
        s => panic!("expected locally infeasible, got {s}"),
    }
}

/// A goal out of reach behind a wall of zones: eight overlapping zones in a
/// ring around it. The solve ends locally infeasible, after the
/// restoration phase found no way through the ring, with its evidence.
#[test]
fn a_goal_behind_a_ring_of_zones_is_locally_infeasible_with_evidence() {
    let goal = Vector3::new(3.0, 1.0, 0.0);
    let mut builder = Problem::builder(
        paper_car::belief_model(1.0).unwrap(),
        CostSum::paper(Matrix2::identity() * 0.02),
    )
    .horizon(40)
    .start(paper_car::start())
    .goal(goal, 0.1)
    .control_radius(1.5);
    for i in 0..8 {
        let a = i as f64 * std::f64::consts::FRAC_PI_4;
        builder = builder.keep_out([3.0 + 0.6 * a.cos(), 1.0 + 0.6 * a.sin()], 0.3);
    }
    let problem = builder.build().unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let (v, text) = locally_infeasible(&plan);
    assert!(!v.is_empty(), "{text}");
    let r = restoration_evidence(&plan);
    assert!(r.stalled_for >= 15, "{r:?}");
    assert!(text.contains("restoration phase"), "{text}");
    // The zones overlap (neighbouring centres 0.46 apart, radii 0.3), so
    // any path in violates some zone or the goal ball by a clear margin.
    assert!(r.violation > 1e-2, "{r:?}");
}

/// The violations and the message of a plan that must have ended locally
/// infeasible, with finite states.
fn locally_infeasible<const NX: usize, const NU: usize>(
    plan: &Plan<NX, NU>,
) -> (&[tlqg::solve::Violation], String) {
    assert!(plan.states.iter().all(|x| x.iter().all(|v| v.is_finite())));
    match &plan.status {
        Status::LocallyInfeasible(inf) => (&inf.violations, plan.status.to_string()),
        s => panic!("expected locally infeasible, got {s}"),
    }
}

/// A double integrator asked to travel 1.5 and stop in 2 s with |a| <= 1
/// (the most it can do rest to rest is a T^2 / 4 = 1): the reach check
/// (which ignores the goal's velocity) lets it through, and the solve ends
/// locally infeasible with the remaining violation, not with the failed
/// subproblems that the growing multipliers cause. The violation left is
/// below 0.4 (1.5 - 1 - 0.1, stopping at 1) since the ball is over the whole
/// state and arriving with some speed gets closer, and above 0.2.
#[test]
fn an_unreachable_rest_to_rest_goal_is_locally_infeasible() {
    use nalgebra::Vector4;
    use tlqg::model::{DoubleIntegrator, PositionSensor};
    let model = tlqg::model::BeliefModel::new(
        DoubleIntegrator { dt: 0.1 },
        PositionSensor::new([1.0, 1.0], 0.01, 0.1),
        tlqg::model::Noise::diagonal(1.0, [0.01; 4], [0.01; 4]),
    )
    .unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.05))
        .horizon(20)
        .start(Vector4::zeros())
        .goal(Vector4::new(1.5, 0.0, 0.0, 0.0), 0.1)
        .control_radius(1.0)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let (v, text) = locally_infeasible(&plan);
    assert!(text.contains("goal ball violated"), "{text}");
    assert!(v.iter().all(|x| x.amount > 0.2 && x.amount < 0.4), "{text}");
}

/// With a coarse step (a point robot, dt = 1, K = 3) the plan hops over a
/// zone on the straight line: every planned position keeps out, but a
/// segment between two of them cuts through. The residuals say so, and
/// the segment margin matches one computed here from the states.
#[test]
fn segment_margins_show_a_plan_that_hops_over_a_zone() {
    use tlqg::model::{Point, PositionSensor};
    let model = tlqg::model::BeliefModel::new(
        Point { dt: 1.0 },
        PositionSensor::new([2.0, 1.0], 0.01, 0.1),
        tlqg::model::Noise::diagonal(1.0, [0.01; 2], [0.01; 2]),
    )
    .unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.05))
        .horizon(3)
        .start(Vector2::zeros())
        .goal(Vector2::new(4.0, 0.0), 0.1)
        .control_radius(2.0)
        .keep_out([2.0, 0.0], 0.3)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert!(plan.status.is_converged(), "{}", plan.status);
    let r = &plan.residuals;
    assert!(r.keep_out_margin[0].iter().all(|&m| m > 0.1), "{r:?}");
    let mut least = f64::INFINITY;
    for w in plan.states.windows(2) {
        // Sample the segment finely: the closest sample is within 1e-4.
        for i in 0..=10_000 {
            let p = w[0] + (w[1] - w[0]) * (i as f64 / 10_000.0);
            least = least.min((p[0] - 2.0).hypot(p[1]) - 0.3);
        }
    }
    assert!(least < -0.05, "the plan does not cut the zone: {least}");
    assert!(
        (r.keep_out_segment_margin[0] - least).abs() < 1e-3,
        "{} vs {least}",
        r.keep_out_segment_margin[0]
    );
}

/// A unicycle whose motion model breaks down (returns NaN) right of x = 2.6.
#[derive(Clone)]
struct Broken;
impl Dynamics<3, 2> for Broken {
    fn step<D: Scalar>(&self, x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
        let y = Unicycle { dt: 0.1 }.step(x, u);
        if x[0].re() > 2.6 {
            y.map(|v| v * f64::NAN)
        } else {
            y
        }
    }
    fn dt(&self) -> f64 {
        0.1
    }
}

#[test]
fn non_finite_model_outputs_never_give_a_nan_plan() {
    let model = BeliefModel::new(
        Broken,
        RangeBearing::new(paper_car::LANDMARKS.to_vec(), 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), 0.1)
        .control_radius(1.5)
        .build()
        .unwrap();
    let plan = solve(
        &problem,
        &Settings {
            max_iter: 60,
            ..Settings::default()
        },
    )
    .unwrap();
    // The goal lies beyond the broken region's edge: the solver steps back
    // from the NaN region and says why it stopped, naming the step.
    match &plan.status {
        Status::NonFiniteEvaluation { step, what } => {
            assert!(*step >= 1 && *step <= 40, "step {step}");
            assert!(what.contains("state"), "{what}");
        }
        s => panic!("expected a non-finite-evaluation status, got {s}"),
    }
    assert!(
        plan.states.iter().all(|x| x.iter().all(|v| v.is_finite())),
        "{}",
        plan.status
    );
    assert!(
        plan.covariances
            .iter()
            .all(|p| p.iter().all(|v| v.is_finite()))
    );
    assert!(plan.objective.is_finite());
    // The states that feed the model stay where it is finite.
    assert!(plan.states[..40].iter().all(|x| x[0] <= 2.6));

    // An initial guess that already leaves the finite region is an error naming the step.
    let controls = vec![Vector2::new(1.5, 0.0); 40];
    let err = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Controls(&controls),
        &mut (),
        &mut tlqg::solve::ClarabelBackend::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("step"), "{err}");
}

#[test]
fn bad_settings_are_rejected() {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let s = Settings {
        tol_dual: -1.0,
        ..Settings::default()
    };
    let err = solve(&problem, &s).unwrap_err();
    assert_eq!(
        err.to_string(),
        "settings.tol_dual is -1 (it must be positive and finite)"
    );
    let err = Problem::builder(
        paper_car::belief_model(1.0).unwrap(),
        CostSum::paper(Matrix2::identity() * 0.02),
    )
    .start(paper_car::start())
    .build()
    .unwrap_err();
    assert_eq!(err.to_string(), "horizon is 0 (it must be at least 1)");
    let _ = SMatrix::<f64, 2, 2>::identity();
}

/// Noise scales far from the paper's: the solve still converges (small eps
/// once stalled when a convexifying term outlived its constraint's activity).
#[test]
fn converges_across_noise_scales() {
    for eps in [0.01, 0.1, 2.0] {
        let problem = paper_car::problem(eps, 40).unwrap();
        let plan = solve(&problem, &Settings::default()).unwrap();
        assert_eq!(
            plan.status,
            Status::Converged,
            "eps = {eps}: {}",
            plan.status
        );
        assert!(plan.residuals.primal_inf <= 1e-6, "eps = {eps}");
        assert!((rederive(&problem, &plan) - plan.objective).abs() < 1e-9);
    }
}

/// At four times the paper's noise (K = 30) the default guess converges to
/// the certified optimum that only a retry from the detour and via guesses
/// reached before the control balls' normal shift in the sweep (five
/// attempts then; before the relinearised tracker the guesses did not
/// converge either and the open-loop round ended at J = 17.3162640).
#[test]
fn large_noise_converges_from_the_default_guess() {
    let problem = paper_car::problem(4.0, 30).unwrap();
    let set = Settings::default();
    let plan = solve(&problem, &set).unwrap();
    assert_certified(&problem, &plan, &set, 14.6708714);
    assert_eq!(plan.attempts, 1);
}

/// The open-loop round (corpus file g094: a point mass, two range-bearing
/// landmarks and a position sensor, one zone): the default guess and the
/// detour and via guesses all end without converging with feedback trial
/// steps (at the iteration limit, two of them on a landmark where the
/// bearing is undefined: the point mass's trials crawl); in the open-loop
/// round the default guess converges to a certified optimum and another
/// start to a worse one, and the best is kept (IPOPT from the same guess
/// fails in its restoration phase, J = 0.1400205 where it stops).
#[test]
fn open_loop_round_converges_where_the_feedback_starts_crawl() {
    let text = include_str!("../benches/corpus/scenarios/g094-point-both-z1.toml");
    let tlqg::scenario::Scenario::Point(b) = tlqg::scenario::parse(text, "g094.toml").unwrap()
    else {
        panic!("a point scenario")
    };
    let plan = solve(&b.problem, &b.solver).unwrap();
    // Measured: J = 0.1386118 in 9 iterations, 12 starts (J = 0.1238139
    // before the control balls' normal shift in the sweep, 0.1386118 in 6
    // starts before the second-order correction too: the open-loop starts
    // end in different basins).
    assert_certified(&b.problem, &plan, &b.solver, 0.1386118);
    assert_eq!(plan.attempts, 12);
}

/// The control balls' normal shift in the convexification sweep (corpus
/// file g101: a bicycle with a position sensor, no zones, the control ball
/// active at eleven consecutive stages): the negative curvature the balls
/// block no longer reaches the sweep's earlier stages through the
/// cost-to-go, the shift `mu` falls to zero and the default guess
/// converges to IPOPT's optimum (J = 10.6821800 from the same guess);
/// before, `mu` stayed near 0.02 and every start ended at the iteration
/// limit (J = 10.6839841).
#[test]
fn control_ball_normal_shift_lets_the_convexification_vanish() {
    let text = include_str!("../benches/corpus/scenarios/g101-bicycle-pos-z0.toml");
    let tlqg::scenario::Scenario::Bicycle(b) = tlqg::scenario::parse(text, "g101.toml").unwrap()
    else {
        panic!("a bicycle scenario")
    };
    let plan = solve(&b.problem, &b.solver).unwrap();
    // Measured: J = 10.6821799 in 152 iterations.
    assert_certified(&b.problem, &plan, &b.solver, 10.6821799);
    assert_eq!(plan.attempts, 1);
    assert!(plan.iterations <= 160, "{} iterations", plan.iterations);
    // (Measured: 1.3e-5, 1.3e-6, 1e-8 over the last three iterations; about
    // 0.02 at every iteration without the normal shift.)
    let tail = &plan.history[plan.history.len() - 3..];
    assert!(
        tail.iter().all(|r| r.regularization <= 1e-4),
        "{:?}",
        tail.iter().map(|r| r.regularization).collect::<Vec<_>>()
    );
}

/// The second-order correction (corpus file g045: a bicycle with a
/// range-bearing and a position sensor, no zones, the goal ball active):
/// without it, full steps near the optimum raise the goal ball's violation
/// by the rollout's second-order departure from the linearised dynamics,
/// the line search halves them and the trust region follows (95
/// iterations); with it, the corrected steps are taken whole (33
/// iterations), to the same certified optimum.
#[test]
fn second_order_correction_takes_the_steps_the_goal_ball_cut() {
    let text = include_str!("../benches/corpus/scenarios/g045-bicycle-both-z0.toml");
    let tlqg::scenario::Scenario::Bicycle(b) = tlqg::scenario::parse(text, "g045.toml").unwrap()
    else {
        panic!("a bicycle scenario")
    };
    assert!(b.solver.second_order_correction, "on by default");
    let plan = solve(&b.problem, &b.solver).unwrap();
    // Measured: J = 2.8684996 in 33 iterations.
    assert_certified(&b.problem, &plan, &b.solver, 2.8684996);
    assert_eq!(plan.attempts, 1);
    assert!(plan.iterations <= 45, "{} iterations", plan.iterations);
    let off = Settings {
        second_order_correction: false,
        ..b.solver.clone()
    };
    let slow = solve(&b.problem, &off).unwrap();
    // Measured: the same optimum in 95 iterations.
    assert_certified(&b.problem, &slow, &off, 2.8684996);
    assert!(slow.iterations >= 70, "{} iterations", slow.iterations);
}

/// Counts `solve_observed`'s attempts and keeps each one's end.
#[derive(Default)]
struct Attempts {
    ends: Vec<(String, f64)>,
    last_objective: f64,
    objectives: Vec<f64>,
    iterations: Vec<usize>,
}

impl tlqg::solve::Observer for Attempts {
    fn iter(&mut self, r: &tlqg::solve::IterationRecord) {
        self.last_objective = r.objective;
    }
    fn finish(&mut self, status: &str, iterations: usize, time_s: f64) {
        self.ends.push((status.to_string(), time_s));
        self.iterations.push(iterations);
        self.objectives.push(self.last_objective);
    }
}

/// With `multistart`, `solve` also starts from the two detour guesses and
/// the via-beacon guesses, screened, and keeps the best converged plan: two
/// attempts instead of one here, never
/// worse than the default guess's plan, and at low noise (eps = 0.1,
/// K = 40) a better local optimum than the default guess's.
#[test]
fn multistart_keeps_the_best_local_optimum() {
    let problem = paper_car::problem(0.1, 40).unwrap();
    let set = Settings::default();
    let run = |multistart: bool| {
        let mut seen = Attempts::default();
        let plan = tlqg::solve::solve_observed(
            &problem,
            &Settings {
                multistart,
                ..Settings::default()
            },
            &mut seen,
            &mut tlqg::solve::IpmBackend::default(),
        )
        .unwrap();
        (plan, seen)
    };
    let (single, one) = run(false);
    let (multi, three) = run(true);
    assert_eq!(one.ends.len(), 1, "{:?}", one.ends);
    // The default guess and the one guess that passes the screen (the
    // others start above 1.5 times the default plan's objective or in its
    // path class).
    assert_eq!(three.ends.len(), 2, "{:?}", three.ends);
    // The plans count their starts and the iterations over all of them.
    assert_eq!(
        (single.attempts, single.total_iterations),
        (1, single.iterations)
    );
    assert_eq!(multi.attempts, 2);
    assert_eq!(
        multi.total_iterations,
        three.iterations.iter().sum::<usize>()
    );
    assert!(multi.total_iterations > multi.iterations);
    assert_eq!(single.status, Status::Converged, "{}", single.status);
    assert_eq!(multi.status, Status::Converged, "{}", multi.status);
    // The plan is the best attempt's (every attempt converges here).
    let best = three
        .objectives
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(
        (multi.objective - best).abs() < 1e-9,
        "{} vs {:?}",
        multi.objective,
        three.objectives
    );
    assert!(multi.objective <= single.objective + 1e-12);
    // Measured: the default guess ends at J = 0.9315725, the screened
    // guess at 0.7982699, IPOPT's 0.7982700 from the default guess.
    assert!(
        multi.objective < single.objective - 0.05,
        "multistart {} vs single start {}",
        multi.objective,
        single.objective
    );
    assert!(
        (multi.objective - 0.7982699).abs() < 1e-6,
        "{}",
        multi.objective
    );
    let r = &multi.residuals;
    assert!(r.primal_inf <= 1e-8, "{r:?}");
    assert!(
        r.dual_inf <= set.tol_dual && r.compl <= set.tol_compl,
        "{r:?}"
    );
    assert!((rederive(&problem, &multi) - multi.objective).abs() < 1e-10);
    // The total time covers every attempt.
    let sum: f64 = three.ends.iter().map(|e| e.1).sum();
    assert!(
        multi.timings.total >= sum,
        "{} < {sum}",
        multi.timings.total
    );
}

/// A zone across the straight path (radius 0.8 instead of 0.4). The
/// default guess used to end locally infeasible in front of it, with the
/// detour retries converging; with the zones' curvature left out of the
/// infeasible phase (and the restoration phase behind it) the default guess
/// goes round on its own. The detour guesses stay clear of the zone.
#[test]
fn a_zone_across_the_path_is_passed_from_the_default_guess() {
    let problem = Problem::builder(
        paper_car::belief_model(1.0).unwrap(),
        CostSum::paper(Matrix2::identity() * 0.02),
    )
    .horizon(40)
    .start(paper_car::start())
    .goal(paper_car::goal(), 0.1)
    .control_radius(1.5)
    .keep_out([2.4, 0.1], 0.8)
    .build()
    .unwrap();
    let plain = solve_with(
        &problem,
        &Settings::default(),
        InitialGuess::Default,
        &mut (),
        &mut tlqg::solve::ClarabelBackend::default(),
    )
    .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    assert!(plan.residuals.primal_inf <= 1e-8);
    let closest = plan.residuals.keep_out_margin[0]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(closest > -1e-8, "{closest}");
    assert!((rederive(&problem, &plan) - plan.objective).abs() < 1e-9);
    // Measured: from u = 0 alone the solve converges (37 iterations, J =
    // 2.2761405), as `solve`'s first attempt.
    assert!(plain.status.is_converged(), "{}", plain.status);
    assert_eq!(plan.attempts, 1);
    assert!((plain.objective - plan.objective).abs() < 1e-6);
    // The detour guesses go round the zone on either side.
    for side in [1.0, -1.0] {
        let path = tlqg::solve::detour_guess(&problem, side).unwrap();
        assert_eq!(path.len(), 41);
        assert!(
            path.iter()
                .all(|x| (x[0] - 2.4).hypot(x[1] - 0.1) >= 0.8 - 1e-12)
        );
    }
}

/// A bicycle through a three-zone slalom: the infeasible phase leaves the
/// l1 penalty at 1.4e6, about 1e5 times the multipliers, and the feasible
/// steps then crawl at the trust radius (~1e-4) under line-search cuts. The
/// penalty reset after ten such steps lets the default guess converge.
/// (Measured before the reset: iteration limit from every one of the six
/// starts, 1160 iterations, 37 s.)
#[test]
fn an_excessive_penalty_is_reset_and_the_slalom_converges() {
    let text = r#"
name = "bicycle-slalom"
[model]
kind = "bicycle"
dt = 0.1
wheelbase = 0.3
[noise]
eps = 0.5
initial_cov = [0.01, 0.01, 0.01, 0.01]
process_cov = [0.02, 0.02, 0.01, 0.01]
[[sensors]]
kind = "range_bearing"
landmarks = [[1.0, 1.0], [3.0, -1.0], [5.0, 1.0]]
base_var = 0.01
var_per_dist2 = 0.05
[[sensors]]
kind = "position"
light = [3.0, 0.0]
base_var = 0.05
var_per_dist2 = 0.2
[task]
start = [0.0, 0.0, 0.0, 0.0]
goal = [6.0, 0.0, 0.0, 0.0]
goal_radius = 0.2
horizon = 80
control_radius = 1.5
control_weight = [0.02, 0.02]
[[keep_out]]
center = [1.5, 0.1]
radius = 0.4
[[keep_out]]
center = [3.0, -0.2]
radius = 0.4
[[keep_out]]
center = [4.5, 0.2]
radius = 0.4
"#;
    let tlqg::scenario::Scenario::Bicycle(b) = tlqg::scenario::parse(text, "slalom.toml").unwrap()
    else {
        panic!("a bicycle scenario")
    };
    let plan = solve(&b.problem, &b.solver).unwrap();
    // Measured: J = 1.8239034 in 73 iterations.
    assert_certified(&b.problem, &plan, &b.solver, 1.8239034);
    // From the default guess, the first start.
    assert_eq!(plan.attempts, 1);
    assert!(plan.iterations <= 100, "{} iterations", plan.iterations);
}

/// A start in the shadow of two zones (corpus file g064: a unicycle with a
/// position sensor, three zones, the goal behind the middle two): from the
/// default guess the optimality phase stalls infeasible against the zones,
/// the restoration phase finds a feasible path, and the solve converges
/// from there to IPOPT's optimum from the same guess (J = 26.8697581 in
/// benches/corpus/ipopt.jsonl), with no other start.
#[test]
fn the_restoration_phase_rescues_a_start_in_the_shadow_of_zones() {
    let text = include_str!("../benches/corpus/scenarios/g064-unicycle-pos-z3.toml");
    let tlqg::scenario::Scenario::Unicycle(b) = tlqg::scenario::parse(text, "g064").unwrap() else {
        panic!("a unicycle scenario");
    };
    let plan = solve(&b.problem, &b.solver).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    assert_eq!(plan.attempts, 1);
    assert!(plan.restorations >= 1, "{}", plan.restorations);
    assert!(plan.residuals.primal_inf <= 1e-8);
    assert!(
        plan.objective <= 26.8697581 * (1.0 + 1e-6),
        "{}",
        plan.objective
    );
    assert!((rederive(&b.problem, &plan) - plan.objective).abs() < 1e-9);
}

/// Corpus file pc-036 (paper-car-like: the default guess's first steps
/// end against a zone, infeasible, with the violation at 1.83 and the
/// subproblem needing slacks): the optimality phase hands over to the
/// restoration phase once the violation has stopped falling over five
/// accepted steps, without raising the penalty for the stall. It used to
/// raise it tenfold every five such steps up to 1e9 (30 of its 55
/// iterations spent at the same point, the subproblems failing to the
/// fallback), before the same restoration phase and the same optimum.
#[test]
fn a_stalled_infeasible_iterate_goes_to_restoration_without_raising_the_penalty() {
    #[derive(Default)]
    struct Penalties(Vec<f64>);
    impl tlqg::solve::Observer for Penalties {
        fn iter(&mut self, r: &tlqg::solve::IterationRecord) {
            self.0.push(r.penalty);
        }
    }
    let text = include_str!("../benches/corpus/scenarios/pc-036.toml");
    let tlqg::scenario::Scenario::Unicycle(b) = tlqg::scenario::parse(text, "pc-036").unwrap()
    else {
        panic!("a unicycle scenario");
    };
    let mut seen = Penalties::default();
    let plan = tlqg::solve::solve_observed(
        &b.problem,
        &b.solver,
        &mut seen,
        &mut tlqg::solve::IpmBackend::default(),
    )
    .unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    assert_eq!((plan.attempts, plan.restorations), (1, 1));
    // What raises it now is the failed line searches' tenfold steps while
    // slacks are needed (to 1e5 here, over 10 iterations); the stall's
    // raises took it to 1e9.
    let most = seen.0.iter().copied().fold(0.0, f64::max);
    assert!(most <= 1e5, "penalty reached {most:e}");
    // Measured: 35 iterations (55 before).
    assert!(plan.iterations <= 40, "{} iterations", plan.iterations);
    // IPOPT from the same guess: J = 1.7578115 (benches/corpus/ipopt.jsonl);
    // this optimum is 1.2e-5 above it (a neighbouring local optimum, the
    // one the old path also reached).
    assert!(
        (plan.objective - 1.7578328).abs() < 1e-6,
        "{}",
        plan.objective
    );
    assert!((rederive(&b.problem, &plan) - plan.objective).abs() < 1e-9);
}

/// Corpus file pc-010 (paper-car-like: two landmarks, two zones near the
/// start-goal segment): every start used to end locally infeasible with the
/// goal missed by 0.22 and more, while IPOPT converges from the default
/// guess (J = 2.4205558). Now `solve` converges at IPOPT's optimum.
#[test]
fn a_paper_car_like_case_once_locally_infeasible_converges_at_ipopts_optimum() {
    let text = include_str!("../benches/corpus/scenarios/pc-010.toml");
    let tlqg::scenario::Scenario::Unicycle(b) = tlqg::scenario::parse(text, "pc-010").unwrap()
    else {
        panic!("a unicycle scenario");
    };
    let plan = solve(&b.problem, &b.solver).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    assert!(
        plan.objective <= 2.4205558 * (1.0 + 1e-6),
        "{}",
        plan.objective
    );
    assert!((rederive(&b.problem, &plan) - plan.objective).abs() < 1e-9);
}

/// The via-beacon guesses: for every beacon of paper-car's sensor off the
/// straight start-goal line, a path from the start to the goal centre that
/// passes a tenth of the beacon's offset from it and stays out of the
/// zones (pushed radially to 1.05 planned radii).
#[test]
fn via_guesses_pass_the_beacons_outside_the_zones() {
    use tlqg::model::Observation;
    let problem = paper_car::problem(0.1, 40).unwrap();
    let beacons = Observation::<3>::beacons(problem.model().sensor());
    assert!(!beacons.is_empty());
    let (x0, g) = (*problem.start(), problem.goal().unwrap().center);
    let mut made = 0;
    for b in beacons {
        let Some(path) = tlqg::solve::via_guess(&problem, b) else {
            continue;
        };
        made += 1;
        assert_eq!(path.len(), 41);
        assert!((path[0] - x0).norm() < 1e-12 && (path[40] - g).norm() < 1e-12);
        let near = path
            .iter()
            .map(|x| (x[0] - b[0]).hypot(x[1] - b[1]))
            .fold(f64::INFINITY, f64::min);
        let (d, p) = ((g[0] - x0[0], g[1] - x0[1]), (b[0] - x0[0], b[1] - x0[1]));
        let off = (d.0 * p.1 - d.1 * p.0).abs() / d.0.hypot(d.1);
        // One step of the path is at most its length over K.
        let step = path
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .fold(0.0f64, f64::max);
        assert!(near <= 0.1 * off + step, "{near} vs {off}, step {step}");
        for z in problem.keep_out() {
            assert!(path.iter().all(|x| {
                (x[0] - z.center[0]).hypot(x[1] - z.center[1]) >= z.planned_radius() - 1e-12
            }));
        }
    }
    assert!(made >= 1);
}

/// Multistart past a landmark (corpus file pc-052: a unicycle, three
/// range-bearing landmarks, two zones): from the default guess the solve
/// converges to J = 4.5359944, 16% above IPOPT's 3.9106760 from the same
/// guess (benches/corpus/ipopt.jsonl); the path through the neighbourhood
/// of the landmarks in the west reaches IPOPT's optimum (measured: five
/// starts, every guess passing the screen).
#[test]
fn multistart_finds_the_optimum_past_a_landmark() {
    let text = include_str!("../benches/corpus/scenarios/pc-052.toml");
    let tlqg::scenario::Scenario::Unicycle(b) = tlqg::scenario::parse(text, "pc-052.toml").unwrap()
    else {
        panic!("a unicycle scenario")
    };
    let single = solve(&b.problem, &b.solver).unwrap();
    let multi = solve(
        &b.problem,
        &Settings {
            multistart: true,
            ..b.solver.clone()
        },
    )
    .unwrap();
    assert_eq!(single.status, Status::Converged, "{}", single.status);
    assert_eq!(multi.status, Status::Converged, "{}", multi.status);
    assert_eq!(single.attempts, 1);
    assert!(
        multi.attempts >= 2 && multi.attempts <= 6,
        "{}",
        multi.attempts
    );
    assert!(
        (single.objective - 4.5359944).abs() < 1e-6,
        "{}",
        single.objective
    );
    assert!(
        multi.objective <= 3.9106760 * (1.0 + 1e-6),
        "{}",
        multi.objective
    );
    assert!(multi.residuals.primal_inf <= 1e-8, "{:?}", multi.residuals);
    assert!((rederive(&b.problem, &multi) - multi.objective).abs() < 1e-9);
    // The plan passes the landmark, the default guess's does not.
    let near = |plan: &Plan<3, 2>| {
        plan.states
            .iter()
            .map(|x| (x[0] + 2.401).hypot(x[1] - 0.277))
            .fold(f64::INFINITY, f64::min)
    };
    assert!(near(&multi) < 0.75, "{}", near(&multi));
    assert!(near(&single) > 1.5, "{}", near(&single));
}
