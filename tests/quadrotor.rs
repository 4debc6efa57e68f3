//! The quadrotor scenarios (6 and 12 states, 3D sensors): the planar one
//! plans to convergence and the 12-state one through a bounded solve, with
//! the objective re-derived by an independent rollout,
//! `tlqg check` passes on the planar one and runs on the 12-state one,
//! and bad quadrotor files name the field.

use crate::solver::rederive;
use tlqg::model::Dynamics;
use tlqg::scenario::{self, Built, Scenario};
use tlqg::solve::{Status, solve};

const PLANAR: &str = include_str!("../scenarios/planar_quadrotor.toml");
const QUAD: &str = include_str!("../scenarios/quadrotor.toml");

/// Runs `f` on a thread with a 64 MB stack (the 12-state model's stage
/// derivatives need more than a test thread's 2 MB).
fn big_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap_or_else(|e| std::panic::resume_unwind(e))
}

/// Solves the scenario's problem with its settings and checks the plan:
/// converged, every constraint to 1e-6, the KKT residuals within the
/// tolerances, and the objective re-derived by a rollout. Returns `J`.
fn converges<M, const NX: usize, const NU: usize>(b: &Built<M, NX, NU>) -> f64
where
    M: Dynamics<NX, NU> + Clone,
{
    let plan = solve(&b.problem, &b.solver).unwrap();
    assert_eq!(plan.status, Status::Converged, "{}", plan.status);
    let r = &plan.residuals;
    assert!(
        r.primal_inf <= 1e-6 && r.dynamics <= 1e-9 && r.covariance <= 1e-12,
        "{r:?}"
    );
    assert!(
        r.dual_inf <= b.solver.tol_dual && r.compl <= b.solver.tol_compl,
        "{r:?}"
    );
    assert!(r.goal_margin.unwrap() >= -1e-6, "{r:?}");
    assert!(r.control_margin.iter().all(|&m| m >= -1e-6));
    assert!(r.keep_out_margin.iter().flatten().all(|&m| m >= -1e-6));
    let j = rederive(&b.problem, &plan);
    assert!(
        (j - plan.objective).abs() <= 1e-10 * (1.0 + j.abs()),
        "rollout J {j} vs plan J {}",
        plan.objective
    );
    plan.objective
}

#[test]
fn planar_quadrotor_scenario_converges() {
    let Scenario::PlanarQuadrotor(b) = scenario::parse(PLANAR, "planar_quadrotor.toml").unwrap()
    else {
        panic!("not a planar quadrotor")
    };
    assert_eq!(b.problem.horizon(), 40);
    let j = converges(&b);
    assert!(j.is_finite() && j > 0.0, "J = {j}");
}

/// The 12-state scenario under a bound of 5 iterations (it does not
/// converge within 200 from the default guess yet: see
/// docs/reliability.md): the solve ends with the iteration limit and a
/// finite best iterate whose objective an independent rollout of its
/// controls reproduces.
#[test]
fn quadrotor_bounded_solve_is_finite_and_rederived() {
    let Scenario::Quadrotor(mut b) = scenario::parse(QUAD, "quadrotor.toml").unwrap() else {
        panic!("not a quadrotor")
    };
    assert_eq!(b.problem.horizon(), 40);
    b.solver.max_iter = 5;
    b.solver.multistart = false;
    let (status, j, jr, finite) = big_stack(move || {
        let plan = solve(&b.problem, &b.solver).unwrap();
        let finite = plan.states.iter().all(|x| x.iter().all(|v| v.is_finite()))
            && plan
                .controls
                .iter()
                .all(|u| u.iter().all(|v| v.is_finite()));
        let jr = rederive(&b.problem, &plan);
        (plan.status, plan.objective, jr, finite)
    });
    assert!(matches!(status, Status::IterationLimit), "{status}");
    assert!(finite && j.is_finite());
    assert!(
        (j - jr).abs() <= 1e-10 * (1.0 + j.abs()),
        "rollout J {jr} vs plan J {j}"
    );
}

#[test]
fn tlqg_check_passes_on_the_planar_quadrotor_scenario() {
    let (code, stdout) = tlqg_check("planar_quadrotor.toml");
    assert_eq!(code, Some(0), "{stdout}");
    assert!(stdout.contains("all derivatives agree"), "{stdout}");
}

/// On the 12-state file the probe rollout stays finite and positive
/// definite (it once tumbled the vehicle into an indefinite covariance):
/// every derivative agrees with finite differences except the covariance
/// step's Hessian, where the central differences of a large gradient lose
/// about 4e-6 to rounding while the automatic paths agree with each other
/// to 1e-13 (docs/reliability.md); the failing lines name their entry.
#[test]
fn tlqg_check_runs_on_the_quadrotor_scenario() {
    let (code, stdout) = tlqg_check("quadrotor.toml");
    assert_eq!(code, Some(1), "{stdout}");
    for line in stdout.lines().filter(|l| l.ends_with("FAIL")) {
        assert!(line.starts_with("covariance step: Hessian ("), "{stdout}");
        let err: f64 = line
            .split_whitespace()
            .rev()
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        assert!(err < 1e-4, "{stdout}");
    }
    for check in ["vs forward", "vs lifted", "on the recorded sweeps"] {
        let line = stdout.lines().find(|l| l.contains(check)).expect(check);
        let err: f64 = line.split_whitespace().last().unwrap().parse().unwrap();
        assert!(err < 1e-10, "{line}");
    }
    assert!(stdout.contains("at probe step"), "{stdout}");
}

/// `tlqg check scenarios/FILE`: the exit code and stdout.
fn tlqg_check(file: &str) -> (Option<i32>, String) {
    let path = format!("{}/scenarios/{file}", env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tlqg"))
        .args(["check", &path])
        .output()
        .expect("runs");
    let all = format!(
        "{file}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), all)
}

/// Each edit of a quadrotor file: rejected with the field (and the words).
#[test]
fn bad_quadrotor_files_name_the_field() {
    let cases: &[(&str, &str, &str, &str, &[&str])] = &[
        (
            "a 3D sensor on the planar quadrotor",
            PLANAR,
            "kind = \"range_bearing\"",
            "kind = \"range_bearing_elevation\"",
            &[
                "sensors[0].kind",
                "needs a 3D model",
                "planar_quadrotor model's position is planar",
            ],
        ),
        (
            "a 3D position fix on the planar quadrotor",
            PLANAR,
            "kind = \"range_bearing\"",
            "kind = \"position3\"\nlight = [1.0, 2.0, 3.0]",
            &["sensors[0].kind", "needs a 3D model"],
        ),
        (
            "a planar landmark for range_bearing_elevation",
            QUAD,
            "landmarks = [[2.0, 1.5, 2.5]]",
            "landmarks = [[2.0, 1.5, 2.5], [1.0, 1.0]]",
            &[
                "sensors[0].landmarks",
                "invalid length 2",
                "[x, y, z]",
                "range_bearing_elevation",
            ],
        ),
        (
            "a 3D landmark for range_bearing",
            PLANAR,
            "landmarks = [[2.0, 2.5]]",
            "landmarks = [[2.0, 2.5, 1.0]]",
            &["sensors[0].landmarks", "invalid length 3", "[x, y]"],
        ),
        (
            "a 2D light for position3",
            QUAD,
            "var_per_dist2 = 0.1",
            "var_per_dist2 = 0.1\n[[sensors]]\nkind = \"position3\"\nlight = [1.0, 2.0]\nbase_var = 0.1\nvar_per_dist2 = 0.1",
            &["sensors[1].light", "invalid length 2", "[x, y, z]"],
        ),
        (
            "a planar start for the quadrotor",
            QUAD,
            "start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            "start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]",
            &["task.start", "has 6 entries", "quadrotor state has 12"],
        ),
        (
            "a 3D goal for the planar quadrotor",
            PLANAR,
            "goal = [4.0, 1.5, 0.0, 0.0, 0.0, 0.0]",
            "goal = [4.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]",
            &["task.goal", "has 7 entries", "planar_quadrotor state has 6"],
        ),
        (
            "three control weights for two rotors",
            PLANAR,
            "control_weight = [0.05, 0.05]",
            "control_weight = [0.05, 0.05, 0.05]",
            &["task.control_weight", "planar_quadrotor control has 2"],
        ),
        (
            "a negative mass",
            PLANAR,
            "dt = 0.1",
            "dt = 0.1\nmass = -0.5",
            &["model.mass", "must be positive"],
        ),
        (
            "a zero arm",
            PLANAR,
            "dt = 0.1",
            "dt = 0.1\narm_length = 0.0",
            &["model.arm_length", "must be positive"],
        ),
        (
            "an inertia diagonal for the planar quadrotor",
            PLANAR,
            "dt = 0.1",
            "dt = 0.1\ninertia = [0.1, 0.1, 0.1]",
            &["model.inertia", "one number"],
        ),
        (
            "a scalar inertia for the quadrotor",
            QUAD,
            "dt = 0.1",
            "dt = 0.1\ninertia = 0.01",
            &["model.inertia", "[Ixx, Iyy, Izz]"],
        ),
        (
            "a negative inertia entry",
            QUAD,
            "dt = 0.1",
            "dt = 0.1\ninertia = [0.01, -0.01, 0.02]",
            &["model.inertia[1]", "must be positive"],
        ),
        (
            "negative gravity",
            QUAD,
            "dt = 0.1",
            "dt = 0.1\ngravity = -9.81",
            &["model.gravity", "must not be negative"],
        ),
        (
            "an arm length for the 3D quadrotor",
            QUAD,
            "dt = 0.1",
            "dt = 0.1\narm_length = 0.2",
            &["model.arm_length", "only planar quadrotors"],
        ),
        (
            "a mass for a unicycle",
            tlqg::scenario::PAPER_CAR,
            "dt = 0.1",
            "dt = 0.1\nmass = 1.0",
            &["model.mass", "only quadrotors"],
        ),
        (
            "a 3D sensor on the unicycle",
            tlqg::scenario::PAPER_CAR,
            "kind = \"range_bearing\"",
            "kind = \"range_bearing_elevation\"",
            &["sensors[0].kind", "unicycle model's position is planar"],
        ),
    ];
    for (name, text, from, to, expect) in cases {
        assert!(text.contains(from), "{name}: {from:?} not in the file");
        let e = scenario::parse(&text.replacen(from, to, 1), "q.toml")
            .err()
            .unwrap_or_else(|| panic!("{name}: accepted"))
            .to_string();
        for w in *expect {
            assert!(e.contains(w), "{name}: {w:?} not in {e:?}");
        }
        assert!(
            e.starts_with("q.toml:") && !e.starts_with("q.toml:0:"),
            "{name}: {e}"
        );
    }
}

/// The defaults of the model section, and given parameters reach the model.
#[test]
fn quadrotor_parameters_from_the_file() {
    let Scenario::PlanarQuadrotor(b) = scenario::parse(PLANAR, "p.toml").unwrap() else {
        panic!()
    };
    assert_eq!(
        *b.problem.model().dynamics(),
        tlqg::model::PlanarQuadrotor::new(0.1)
    );
    let text = QUAD.replacen(
        "dt = 0.1",
        "dt = 0.05\nmass = 1.2\ninertia = [0.01, 0.02, 0.03]\ngravity = 3.7",
        1,
    );
    let Scenario::Quadrotor(b) = scenario::parse(&text, "q.toml").unwrap() else {
        panic!()
    };
    assert_eq!(
        *b.problem.model().dynamics(),
        tlqg::model::Quadrotor {
            dt: 0.05,
            mass: 1.2,
            inertia: [0.01, 0.02, 0.03],
            gravity: 3.7
        }
    );
    assert_eq!(b.problem.position_indices(), Some((0, 1)));
    assert_eq!(
        tlqg::model::Observation::<12>::nz(b.problem.model().sensor()),
        3
    );
}
