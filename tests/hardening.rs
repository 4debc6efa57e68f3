//! Hardening: fuzzed scenario files, degenerate sensing, numerical stress,
//! determinism.
//!
//! The fuzz tests scale with `TLQG_FUZZ_CASES` (parse and validation cases;
//! default 100,000) and `TLQG_FUZZ_SOLVES` (cases that go on to a bounded
//! solve; default 300).

use nalgebra::{Matrix2, SVector, Vector2, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use tlqg::model::{
    BeliefModel, CostSum, Dynamics, ModelError, Noise, Observation, RangeBearing, Unicycle,
};
use tlqg::paper_car;
use tlqg::scenario::{self, Built, PAPER_CAR, Scenario};
use tlqg::solve::{
    Belief, Kick, McSettings, Plan, Policy, Problem, ReplanRule, Settings, SimSettings, Status,
    monte_carlo, simulate, solve,
};

fn cases(var: &str, default: u32) -> u32 {
    std::env::var(var)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

// ---------------------------------------------------------------- fuzzing

/// A TOML value of a random type, with out-of-range and non-finite numbers
/// and (rarely) huge arrays.
fn any_value() -> impl Strategy<Value = toml::Value> {
    use toml::Value as V;
    let leaf = prop_oneof![
        any::<bool>().prop_map(V::Boolean),
        prop_oneof![
            Just(0i64),
            Just(-1),
            Just(1),
            Just(i64::MAX),
            Just(i64::MIN),
            -5i64..1_000_000_000,
        ]
        .prop_map(V::Integer),
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(-1.0),
            Just(1e308),
            Just(1e-308),
            -10.0f64..10.0,
        ]
        .prop_map(V::Float),
        "[a-z_ ]{0,12}".prop_map(V::String),
    ];
    leaf.prop_recursive(2, 16, 4, |inner| {
        prop_oneof![
            2 => prop::collection::vec(inner.clone(), 0..6).prop_map(toml::Value::Array),
            1 => prop::collection::vec(("[a-z_]{1,8}", inner), 0..3).prop_map(|kv| {
                toml::Value::Table(kv.into_iter().collect())
            }),
        ]
    })
}

/// One edit of a TOML document.
#[derive(Clone, Debug)]
enum Edit {
    /// Replace the leaf (or section) at this index of the document's paths.
    Replace(usize, toml::Value),
    /// Remove it.
    Remove(usize),
    /// Add an unknown key next to it.
    Add(usize, String, toml::Value),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), any_value()).prop_map(|(i, v)| Edit::Replace(i, v)),
        1 => any::<usize>().prop_map(Edit::Remove),
        1 => (any::<usize>(), "[a-z_]{1,10}", any_value()).prop_map(|(i, k, v)| Edit::Add(i, k, v)),
    ]
}

/// Paths (`key`, then index or key) of every value in `v`.
fn paths(v: &toml::Value, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                prefix.push(k.clone());
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(i.to_string());
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

/// The parent container of `path` and the last key.
fn parent<'a>(root: &'a mut toml::Value, path: &[String]) -> Option<&'a mut toml::Value> {
    let mut v = root;
    for k in &path[..path.len() - 1] {
        v = match v {
            toml::Value::Table(t) => t.get_mut(k)?,
            toml::Value::Array(a) => a.get_mut(k.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(v)
}

fn apply(doc: &mut toml::Value, e: &Edit) {
    let mut all = Vec::new();
    paths(doc, &mut Vec::new(), &mut all);
    if all.is_empty() {
        return;
    }
    let (i, path) = match e {
        Edit::Replace(i, _) | Edit::Remove(i) | Edit::Add(i, ..) => (*i, &all[*i % all.len()]),
    };
    let _ = i;
    let last = path.last().unwrap().clone();
    let Some(p) = parent(doc, path) else { return };
    match (e, p) {
        (Edit::Replace(_, v), toml::Value::Table(t)) => {
            t.insert(last, v.clone());
        }
        (Edit::Replace(_, v), toml::Value::Array(a)) => {
            if let Ok(j) = last.parse::<usize>()
                && j < a.len()
            {
                a[j] = v.clone();
            }
        }
        (Edit::Remove(_), toml::Value::Table(t)) => {
            t.remove(&last);
        }
        (Edit::Remove(_), toml::Value::Array(a)) => {
            if let Ok(j) = last.parse::<usize>()
                && j < a.len()
            {
                a.remove(j);
            }
        }
        (Edit::Add(_, k, v), toml::Value::Table(t)) => {
            t.insert(k.clone(), v.clone());
        }
        (Edit::Add(_, _, v), toml::Value::Array(a)) => a.push(v.clone()),
        _ => {}
    }
}

/// A scenario text: random bytes, random bytes spliced into the paper's
/// file, or the paper's file with 1 to 4 structural edits.
fn scenario_text() -> impl Strategy<Value = String> {
    let paper: toml::Value = toml::from_str(PAPER_CAR).unwrap();
    prop_oneof![
        4 => prop::collection::vec(any::<u8>(), 0..512)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
        4 => (any::<usize>(), prop::collection::vec(any::<u8>(), 0..24)).prop_map(|(at, b)| {
            let mut s = PAPER_CAR.as_bytes().to_vec();
            let at = at % s.len();
            s.splice(at..at, b);
            String::from_utf8_lossy(&s).into_owned()
        }),
        50 => prop::collection::vec(edit(), 1..5).prop_map({
            let paper = paper.clone();
            move |edits| {
                let mut doc = paper.clone();
                for e in &edits {
                    apply(&mut doc, e);
                }
                toml::to_string(&doc).unwrap_or_default()
            }
        }),
        // A huge array in place of some value (hangs, unbounded allocations).
        1 => (any::<usize>(), 0usize..3, -10.0f64..10.0).prop_map(move |(i, k, x)| {
            let n = [2_000, 20_000, 100_000][k];
            let huge = if k == 0 {
                toml::Value::Array(vec![toml::Value::Array(vec![toml::Value::Float(x); 2]); n])
            } else {
                toml::Value::Array(vec![toml::Value::Float(x); n])
            };
            let mut doc = paper.clone();
            apply(&mut doc, &Edit::Replace(i, huge));
            toml::to_string(&doc).unwrap_or_default()
        }),
    ]
}

/// A rejection names the file, a line (or 0), a field and what is wrong.
fn clear(e: &scenario::ScenarioError) -> Result<(), TestCaseError> {
    let text = e.to_string();
    prop_assert!(text.starts_with("fuzz.toml:"), "{text}");
    prop_assert!(!e.field.is_empty(), "no field: {text}");
    prop_assert!(!e.message.is_empty(), "no message: {text}");
    prop_assert!(!text.contains("NaN plan"), "{text}");
    Ok(())
}

/// A bounded solve: no panic, and the plan it returns holds no NaN.
fn bounded<M, const NX: usize, const NU: usize>(b: &Built<M, NX, NU>) -> Result<(), TestCaseError>
where
    M: Dynamics<NX, NU> + Clone,
{
    if b.problem.horizon() > 400 {
        return Ok(());
    }
    let settings = Settings {
        max_iter: 4,
        max_time: std::time::Duration::from_millis(500),
        ..b.solver.clone()
    };
    match solve(&b.problem, &settings) {
        Ok(plan) => {
            finite_plan(&plan).map_err(TestCaseError::fail)?;
            prop_assert!(!plan.status.to_string().is_empty());
        }
        Err(e) => prop_assert!(!e.to_string().is_empty()),
    }
    Ok(())
}

fn finite_plan<const NX: usize, const NU: usize>(plan: &Plan<NX, NU>) -> Result<(), String> {
    let ok = plan.objective.is_finite()
        && plan.states.iter().all(|x| x.iter().all(|v| v.is_finite()))
        && plan
            .controls
            .iter()
            .all(|u| u.iter().all(|v| v.is_finite()))
        && plan
            .covariances
            .iter()
            .all(|p| p.iter().all(|v| v.is_finite()));
    if ok {
        Ok(())
    } else {
        Err(format!("non-finite plan with status {}", plan.status))
    }
}

/// Parses (and with `solve_it` solves) `text`; whether it was accepted.
fn check_text(text: &str, solve_it: bool) -> Result<bool, TestCaseError> {
    match scenario::parse(text, "fuzz.toml") {
        Err(e) => clear(&e).map(|_| false),
        Ok(s) if solve_it => match &s {
            Scenario::Unicycle(b) => bounded(b),
            Scenario::Bicycle(b) => bounded(b),
            Scenario::Point(b) => bounded(b),
            Scenario::DoubleIntegrator(b) => bounded(b),
            Scenario::PlanarQuadrotor(b) => bounded(b),
            Scenario::Quadrotor(b) => bounded(b),
        }
        .map(|_| true),
        Ok(_) => Ok(true),
    }
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2_000,
        ..Config::default()
    })
}

/// Random and mutated scenario files through parsing and validation: every
/// rejection is a clear error, nothing panics. (The huge arrays and numbers
/// are there to find hangs and unbounded allocations.)
#[test]
fn fuzzed_scenario_files_are_rejected_clearly_or_accepted() {
    let n = cases("TLQG_FUZZ_CASES", 100_000);
    let accepted = std::cell::Cell::new(0u32);
    runner(n)
        .run(&scenario_text(), |text| {
            if check_text(&text, false)? {
                accepted.set(accepted.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    eprintln!("fuzz: {} of {n} files accepted", accepted.get());
    // The generator reaches valid files too (not only syntax errors): 1.7%
    // of them (2.3% while `[x, y]` fields took three numbers and dropped
    // the third).
    assert!(
        accepted.get() > n / 100,
        "{} of {n} accepted",
        accepted.get()
    );
}

/// Mutated scenario files that validate go on to a bounded solve: it ends
/// with a status or an error, never a panic or a NaN in the plan.
#[test]
fn fuzzed_scenarios_that_validate_solve_without_panics_or_nan() {
    let n = cases("TLQG_FUZZ_SOLVES", 300);
    let paper: toml::Value = toml::from_str(PAPER_CAR).unwrap();
    // Numeric edits keep the document valid more often.
    let numeric = prop::collection::vec(
        (
            any::<usize>(),
            prop_oneof![
                (-1.0f64..5.0).prop_map(toml::Value::Float),
                (0.0f64..1e-6).prop_map(toml::Value::Float),
                (1i64..120).prop_map(toml::Value::Integer),
            ],
        )
            .prop_map(|(i, v)| Edit::Replace(i, v)),
        1..4,
    )
    .prop_map(move |edits| {
        let mut doc = paper.clone();
        for e in &edits {
            apply(&mut doc, e);
        }
        toml::to_string(&doc).unwrap_or_default()
    });
    let solved = std::cell::Cell::new(0u32);
    runner(n)
        .run(&numeric, |text| {
            if check_text(&text, true)? {
                solved.set(solved.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    eprintln!("fuzz: {} of {n} files validated and solved", solved.get());
    assert!(solved.get() > n / 10, "{} of {n} solved", solved.get());
}

// ------------------------------------------------------ degenerate sensing

/// Zero measurement noise is rejected where it is given.
#[test]
fn zero_measurement_noise_is_rejected() {
    let err = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(paper_car::LANDMARKS.to_vec(), 0.0, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap_err();
    assert!(err.to_string().contains("base_var"), "{err}");
    let text = PAPER_CAR.replace("base_var = 0.01", "base_var = 0.0");
    let err = scenario::parse(&text, "s.toml").unwrap_err();
    assert_eq!(err.field, "sensors[0].base_var", "{err}");
}

/// Two copies of a landmark carry exactly the information of one landmark
/// with half the noise variance (information adds): redundant
/// measurements are handled, not a degenerate case.
#[test]
fn redundant_measurements_add_information() {
    let twice = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(vec![[1.2, 0.4], [1.2, 0.4]], 0.02, 0.2),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let once = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(vec![[1.2, 0.4]], 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let controls = vec![Vector2::new(0.7, 0.3); 30];
    let a = twice.rollout(&paper_car::start(), &controls).unwrap();
    let b = once.rollout(&paper_car::start(), &controls).unwrap();
    for t in 0..=30 {
        let d = (a.posteriors[t] - b.posteriors[t]).abs().max();
        assert!(d < 1e-14, "step {t}: {d:e}");
    }
}

/// A landmark on the nominal path: the range is 0 and the bearing undefined
/// there. The rollout and the planner name the step and the landmark; an
/// optimised plan steps around it; the EKF skips the update instead of
/// producing NaN.
#[test]
fn a_landmark_on_the_path_is_reported_never_nan() {
    let model = |landmarks: Vec<[f64; 2]>| {
        BeliefModel::new(
            Unicycle { dt: 0.1 },
            RangeBearing::new(landmarks, 0.01, 0.1),
            Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
        )
        .unwrap()
    };
    // Driving straight from (2, -1) along x with |u| = 1 for 5 steps of 0.1
    // reaches (2.5, -1): put a landmark exactly there.
    let on = model(vec![[2.5, -1.0], [4.0, 0.6]]);
    let controls = vec![Vector2::new(1.0, 0.0); 10];
    match on.rollout(&paper_car::start(), &controls).unwrap_err() {
        ModelError::SingularMeasurement { why, step } => {
            assert_eq!(step, 5);
            assert!(why.contains("landmark 0"), "{why}");
        }
        e => panic!("unexpected {e}"),
    }
    // A start on a landmark: the default guess (u = 0) sits on it, so the
    // solve is an error naming it, not a NaN plan.
    let at_start = model(vec![[2.0, -1.0], [4.0, 0.6]]);
    let problem = Problem::builder(at_start, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), 0.1)
        .control_radius(1.5)
        .build()
        .unwrap();
    match solve(&problem, &Settings::default()) {
        Err(e) => assert!(e.to_string().contains("landmark 0"), "{e}"),
        Ok(plan) => panic!("expected an error, got a plan with status {}", plan.status),
    }
    // A landmark near the straight line to the goal: the plan is finite and
    // keeps off the landmark itself.
    let near = model(vec![[2.5, 0.0], [4.0, 0.6]]);
    let problem = Problem::builder(near, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), 0.1)
        .control_radius(1.5)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    finite_plan(&plan).unwrap();
    let closest = plan
        .states
        .iter()
        .map(|x| (x[0] - 2.5).hypot(x[1]))
        .fold(f64::INFINITY, f64::min);
    assert!(closest > 1e-9, "closest approach {closest:e}");
    // The EKF on the landmark: the prior comes back unchanged.
    let ekf = tlqg::solve::Ekf::new(problem.model());
    let b = Belief {
        mean: Vector3::new(2.5, 0.0, 0.3),
        cov: nalgebra::Matrix3::identity() * 0.01,
    };
    let z = vec![0.0; Observation::<3>::nz(problem.model().sensor())];
    assert_eq!(ekf.update(&b, &z, 3).unwrap(), b);
}

/// A landmark at the same x as the robot (straight "above" or "below" it):
/// the bearing's derivative is finite there (num-dual's own `atan2` gives
/// NaN), the sensor Jacobian matches finite differences, and paper-car
/// with such a landmark plans.
#[test]
fn a_landmark_level_with_the_robot_in_x_has_finite_derivatives() {
    let rb = RangeBearing::new(vec![[2.0, 0.4], [2.0, -3.0]], 0.01, 0.1);
    let x = paper_car::start();
    tlqg::model::check::sensor(&rb, &x, &Default::default())
        .ensure(1e-6)
        .unwrap();
    let model = BeliefModel::new(
        Unicycle { dt: 0.1 },
        rb,
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(x)
        .goal(paper_car::goal(), 0.1)
        .control_radius(1.5)
        .keep_out([2.4, 0.1], 0.4)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    assert!(plan.status.is_converged(), "{}", plan.status);
    finite_plan(&plan).unwrap();
}

// -------------------------------------------------------- numerical stress

/// eps over five decades on paper-car: it converges (with the KKT
/// conditions certified and the objective re-derivable), or says why and
/// still returns a finite, best-effort plan.
#[test]
fn noise_scales_from_1e_4_to_10_converge_or_say_why() {
    let mut converged = Vec::new();
    for eps in [1e-4, 1e-3, 1e-2, 0.1, 1.0, 2.0, 3.0, 5.0, 10.0] {
        let problem = paper_car::problem(eps, 40).unwrap();
        let plan = solve(&problem, &Settings::default()).unwrap();
        finite_plan(&plan).unwrap_or_else(|e| panic!("eps = {eps}: {e}"));
        if plan.status.is_converged() {
            assert!(plan.residuals.primal_inf <= 1e-8, "eps = {eps}");
            assert!(plan.residuals.dual_inf <= 1e-6, "eps = {eps}");
            converged.push(eps);
        } else {
            // The reason is one of the explanatory statuses, in words.
            assert!(
                matches!(
                    plan.status,
                    Status::Stalled { .. }
                        | Status::IterationLimit
                        | Status::LocallyInfeasible(_)
                        | Status::SubproblemFailed(_)
                        | Status::LineSearchFailed
                ),
                "eps = {eps}: {}",
                plan.status
            );
            assert!(plan.status.to_string().len() > 10);
            // Measured: the best plan returned is feasible at every eps.
            assert!(
                plan.residuals.primal_inf <= 1e-8,
                "eps = {eps}: {:e}",
                plan.residuals.primal_inf
            );
        }
    }
    // Measured: every eps up to 2 converges (the small ones once the
    // augmentation weight was capped). From 3 on convergence hangs on
    // rounding and on the solver's path: eps = 5 converged before the
    // sensor's third derivatives were taken in flat lanes, and not after;
    // eps = 3 converged through the open-loop retry in 186 of 200
    // iterations before the l1 penalty's reset (see
    // `an_excessive_penalty_is_reset_and_the_slalom_converges`), and ends
    // at the iteration limit, feasible, with it.
    assert_eq!(
        converged
            .iter()
            .copied()
            .filter(|&e| e <= 2.0)
            .collect::<Vec<_>>(),
        vec![1e-4, 1e-3, 1e-2, 0.1, 1.0, 2.0]
    );
}

/// The EKF under ten times the paper's process noise stays finite and
/// symmetric positive definite along every run.
#[test]
fn ekf_under_ten_times_the_process_noise_stays_spd() {
    let model = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(paper_car::LANDMARKS.to_vec(), 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.1; 3]),
    )
    .unwrap();
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), 0.1)
        .control_radius(1.5)
        .keep_out(paper_car::KEEP_OUT.0, paper_car::KEEP_OUT.1)
        .build()
        .unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    finite_plan(&plan).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    for seed in 0..200 {
        let run = simulate(&problem, &plan, &policy, &SimSettings::default(), seed).unwrap();
        for (t, b) in run.beliefs.iter().enumerate() {
            assert!(b.mean.iter().all(|v| v.is_finite()), "seed {seed} step {t}");
            assert_eq!(b.cov, b.cov.transpose(), "seed {seed} step {t}");
            assert!(
                b.cov.cholesky().is_some(),
                "seed {seed} step {t}: {}",
                b.cov
            );
        }
        assert!(run.cost.is_finite());
    }
}

/// Repeated kicks with replanning: every run stays finite, replans happen,
/// and the EKF covariances stay positive definite.
#[test]
fn repeated_kicks_with_replanning_stay_finite() {
    let problem = paper_car::problem(0.25, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    let kicks = (0..4)
        .map(|i| Kick {
            step: 5 + 8 * i,
            delta: Vector3::new(-0.15, 0.1, 0.2) * if i % 2 == 0 { 1.0 } else { -1.0 },
        })
        .collect();
    let settings = SimSettings {
        replan: Some(ReplanRule {
            mahalanobis: 4.0,
            max_replans: 10,
            solver: Settings {
                max_iter: 60,
                ..Settings::default()
            },
        }),
        kicks,
    };
    let mut replans = 0;
    for seed in 0..6 {
        let run = simulate(&problem, &plan, &policy, &settings, seed).unwrap();
        replans += run.replans.len();
        eprintln!(
            "seed {seed}: replans {:?}, failures {:?}",
            run.replans, run.replan_failures
        );
        assert!(run.cost.is_finite() && run.terminal_distance.is_finite());
        assert!(
            run.true_states
                .iter()
                .all(|x| x.iter().all(|v| v.is_finite()))
        );
        assert!(run.controls.iter().all(|u| u.norm() <= 1.5 + 1e-12));
        for b in &run.beliefs {
            assert!(b.cov.cholesky().is_some());
        }
    }
    assert!(replans >= 6, "{replans} replans over 6 runs");
}

// ------------------------------------------------------------ determinism

fn same_plan<const NX: usize, const NU: usize>(a: &Plan<NX, NU>, b: &Plan<NX, NU>) {
    // Everything but the wall-clock timings, bit for bit.
    assert_eq!(a.status, b.status);
    assert_eq!(a.objective.to_bits(), b.objective.to_bits());
    assert_eq!(a.iterations, b.iterations);
    assert_eq!(a.states, b.states);
    assert_eq!(a.controls, b.controls);
    assert_eq!(a.covariances, b.covariances);
    assert_eq!(a.multipliers, b.multipliers);
    assert_eq!(a.residuals, b.residuals);
}

/// The same scenario gives bit-identical plans across runs and thread
/// counts, and bit-identical Monte Carlo statistics for the same seed.
#[test]
fn plans_and_statistics_are_bit_identical_across_runs_and_threads() {
    let Scenario::Unicycle(b) = scenario::parse(PAPER_CAR, "paper").unwrap() else {
        panic!("paper-car is a unicycle")
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let first = solve(&b.problem, &b.solver).unwrap();
    let again = pool(1).install(|| solve(&b.problem, &b.solver).unwrap());
    let wide = pool(2).install(|| solve(&b.problem, &b.solver).unwrap());
    same_plan(&first, &again);
    same_plan(&first, &wide);
    let policy = Policy::for_plan(
        b.problem.model().dynamics(),
        &first,
        &b.state_weight,
        &b.control_weight,
    )
    .unwrap();
    let settings = McSettings {
        runs: 400,
        seed: 11,
        sim: SimSettings::default(),
    };
    let stats =
        |n| pool(n).install(|| monte_carlo(&b.problem, &first, &policy, &settings).unwrap());
    let (one, two, three) = (stats(1), stats(2), stats(3));
    assert_eq!(one, two);
    assert_eq!(one, three);
    assert_eq!(one.cost_mean.to_bits(), two.cost_mean.to_bits());
    let _: SVector<f64, 3> = first.states[0];
}

// ------------------------------------------------- library entry points

/// The library's entry points reject what the scenario files reject, with
/// an error that names the quantity.
#[test]
fn library_entry_points_validate_like_the_cli() {
    let model = || paper_car::belief_model(1.0).unwrap();
    let cost = || CostSum::paper(Matrix2::identity() * 0.02);
    let base = || {
        Problem::builder(model(), cost())
            .horizon(40)
            .start(paper_car::start())
            .goal(paper_car::goal(), 0.1)
            .control_radius(1.5)
    };
    let nan = f64::NAN;
    let cases: Vec<(&str, String)> = vec![
        (
            "start",
            base()
                .start(Vector3::new(nan, 0.0, 0.0))
                .build()
                .unwrap_err()
                .to_string(),
        ),
        (
            "goal",
            base()
                .goal(Vector3::new(3.0, f64::INFINITY, 0.0), 0.1)
                .build()
                .unwrap_err()
                .to_string(),
        ),
        (
            "goal radius",
            base()
                .goal(paper_car::goal(), -0.1)
                .build()
                .unwrap_err()
                .to_string(),
        ),
        (
            "control radius",
            base().control_radius(0.0).build().unwrap_err().to_string(),
        ),
        (
            "keep-out",
            base()
                .keep_out([2.4, 0.1], nan)
                .build()
                .unwrap_err()
                .to_string(),
        ),
        (
            "W_u",
            Problem::builder(model(), CostSum::paper(Matrix2::identity() * nan))
                .horizon(40)
                .start(paper_car::start())
                .build()
                .unwrap_err()
                .to_string(),
        ),
        (
            "eps",
            BeliefModel::new(
                Unicycle { dt: 0.1 },
                RangeBearing::new(paper_car::LANDMARKS.to_vec(), 0.01, 0.1),
                Noise::diagonal(nan, [0.01; 3], [0.01; 3]),
            )
            .unwrap_err()
            .to_string(),
        ),
        (
            "process",
            BeliefModel::new(
                Unicycle { dt: 0.1 },
                RangeBearing::new(paper_car::LANDMARKS.to_vec(), 0.01, 0.1),
                Noise::diagonal(1.0, [0.01; 3], [0.01, -0.01, 0.01]),
            )
            .unwrap_err()
            .to_string(),
        ),
        (
            "landmark",
            BeliefModel::new(
                Unicycle { dt: 0.1 },
                RangeBearing::new(vec![[nan, 0.0]], 0.01, 0.1),
                Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
            )
            .unwrap_err()
            .to_string(),
        ),
        (
            "tol_primal",
            solve(
                &paper_car::problem(1.0, 40).unwrap(),
                &Settings {
                    tol_primal: nan,
                    ..Settings::default()
                },
            )
            .unwrap_err()
            .to_string(),
        ),
    ];
    for (what, message) in &cases {
        assert!(
            message.to_lowercase().contains(&what.to_lowercase()),
            "{what}: {message}"
        );
    }
    // The policy checks its weights (the executor's checks are in
    // `exec::bad_execution_input_is_an_error`).
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let err = Policy::for_plan(
        problem.model().dynamics(),
        &plan,
        &(nalgebra::Matrix3::identity() * nan),
        &(Matrix2::identity() * 0.02),
    )
    .unwrap_err();
    assert!(err.to_string().contains("W_x"), "{err}");
}

/// `[solver] multistart` reaches the settings; the default leaves it off.
#[test]
fn scenario_multistart_reaches_the_solver_settings() {
    let Scenario::Unicycle(plain) = scenario::parse(PAPER_CAR, "paper").unwrap() else {
        panic!("paper-car is a unicycle scenario");
    };
    assert!(!plain.solver.multistart);
    let text = format!("{PAPER_CAR}\n[solver]\nmultistart = true\n");
    let Scenario::Unicycle(on) = scenario::parse(&text, "multi.toml").unwrap() else {
        panic!("paper-car is a unicycle scenario");
    };
    assert!(on.solver.multistart);
    assert_eq!(
        on.solver,
        tlqg::solve::Settings {
            multistart: true,
            ..plain.solver
        }
    );
}
