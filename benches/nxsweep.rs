//! How the solve time grows with the state dimension: a damped point mass
//! in `D = 1..6` dimensions (`nx = 2 D = 2..12`, `nu = D`), written against
//! the public API as a user would write a model of their own
//! (`examples/custom_model.rs`), planned with default [`Settings`]. Prints
//! one JSON line per `nx`: `nx`, `nu`, `K`, status, iterations (of the
//! attempt that gave the plan; `attempts` and `total_iterations` count all
//! of them), the objective, the best solve time over `--repeat N` solves
//! (default 3; `Plan::timings.total`, all attempts, a fresh backend per
//! solve), the time per iteration (that time over `total_iterations`), where
//! the attempt that gave the plan spent its time (`evaluation_s`,
//! `subproblem_s`, `line_search_s`: `Plan::timings`), the interior
//! point's work over all attempts (`ipm_iterations`, `ipm_factorizations`:
//! `IpmBackend`'s counters), the
//! plan's largest distance from the start-goal line (`max_offset`: the
//! detour towards the beacon) and its controls. Used by
//! `benches/peers/nxsweep.py`, which solves the same problem with CasADi +
//! IPOPT.
//!
//! `cargo bench --profile regress --bench nxsweep -- [--repeat N] [NX ...]`
//! (with `NX` values, only those of 2, 4, ..., 12).
//!
//! # The problem, exactly (for every `D`)
//!
//! * State `x = (p, v)`, `p, v` in `R^D`; control `u` in `R^D`; `dt = 0.1`,
//!   damping `c = 0.5`, semi-implicit Euler:
//!   `v' = v + dt (u - c v)`, `p' = p + dt v'` (per component).
//! * Process noise `Q = eps^2 G Sigma_w G^T` with `G = sqrt(dt) I` (the
//!   library's default), `eps = 1`, `Sigma_w = 0.01 I_{2D}`; initial belief
//!   `xbar_0 = 0` (at rest at the origin), `Sigma_x0 = 0.01 I_{2D}`.
//! * Sensor: the position, `z = p` (`D` components, in order), each
//!   component with noise variance `Sigma_v,i(x) = 0.01 + 0.1 |p - b|^2`,
//!   the beacon `b = (1, 1, ..., 1)` (all `D` components 1).
//! * Objective: problem.md's `sum_{t=1..K} tr(P+_t) + u_{t-1}^T W_u u_{t-1}`
//!   with `W_u = 0.02 I_D`, `K = 40`.
//! * Goal ball on the whole state: `|x_K - x_g| <= 0.1` with
//!   `x_g = (p_g, 0)`, `p_g = (2, 0, ..., 0)` (at rest); control ball
//!   `|u_t| <= 1.5`; no keep-out zones.
//! * Default guess `u = 0`; default [`Settings`] (multistart off).
//!
//! The straight path from the origin to `p_g` passes the beacon at distance
//! `sqrt(D - 1)` (through it for `D = 1`); the plans detour towards it
//! (`max_offset` 0.47 at `D = 2`, 1.3 at `D = 6`), with the control ball
//! active for `D >= 3`. The optima tlqg and IPOPT both reach: J = 0.8090799,
//! 1.9097045, 3.1932529, 4.6049926, 6.1328715, 7.7730586 for D = 1..6.
use nalgebra::{SMatrix, SVector};
use tlqg::model::{BeliefModel, CostSum, Dynamics, Noise, Observation, Scalar, check};
use tlqg::solve::{IpmBackend, Plan, Problem, Settings, solve_observed};

/// Time step (s).
const DT: f64 = 0.1;
/// Damping coefficient `c` of `v' = v + dt (u - c v)`.
const DAMPING: f64 = 0.5;
/// Noise scale `eps`.
const EPS: f64 = 1.0;
/// Every diagonal entry of `Sigma_x0`.
const INITIAL_VAR: f64 = 0.01;
/// Every diagonal entry of `Sigma_w`.
const PROCESS_VAR: f64 = 0.01;
/// The sensor's noise variance at the beacon.
const BASE_VAR: f64 = 0.01;
/// The sensor's added variance per squared distance from the beacon.
const VAR_PER_DIST2: f64 = 0.1;
/// Every coordinate of the beacon `b`.
const BEACON: f64 = 1.0;
/// The first coordinate of the goal position (the others, and the goal
/// velocity, are 0).
const GOAL_X: f64 = 2.0;
/// Goal radius `r_g` (on the whole state).
const GOAL_RADIUS: f64 = 0.1;
/// Horizon `K`.
const HORIZON: usize = 40;
/// Control radius `r_u`.
const CONTROL_RADIUS: f64 = 1.5;
/// `W_u = CONTROL_WEIGHT I_D`.
const CONTROL_WEIGHT: f64 = 0.02;

/// A point mass in `D` dimensions with linear damping: `x = (p, v)`,
/// `NX = 2 D`, `u` in `R^D`.
#[derive(Clone, Copy, Debug)]
struct DampedPointMass<const D: usize> {
    dt: f64,
    damping: f64,
}

impl<const D: usize, const NX: usize> Dynamics<NX, D> for DampedPointMass<D> {
    fn step<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, D>) -> SVector<S, NX> {
        const { assert!(NX == 2 * D, "the state is (p, v): NX = 2 D") };
        let dt = self.dt;
        let v: [S; D] = std::array::from_fn(|i| x[D + i] + (u[i] - x[D + i] * self.damping) * dt);
        SVector::from_fn(|i, _| if i < D { x[i] + v[i] * dt } else { v[i - D] })
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn name(&self) -> &str {
        "damped point mass"
    }
}

/// Measures the position `p` (the first `D` states); every component's
/// noise grows with the squared distance to the beacon.
#[derive(Clone, Debug)]
struct BeaconPosition<const D: usize> {
    beacon: [f64; D],
    base_var: f64,
    var_per_dist2: f64,
}

impl<const D: usize, const NX: usize> Observation<NX> for BeaconPosition<D> {
    fn nz(&self) -> usize {
        D
    }
    fn measure<S: Scalar>(&self, i: usize, x: &SVector<S, NX>) -> S {
        x[i]
    }
    fn noise_var<S: Scalar>(&self, _i: usize, x: &SVector<S, NX>) -> S {
        let d2 = self
            .beacon
            .iter()
            .enumerate()
            .fold(S::from(0.0), |acc, (j, &b)| {
                let d = x[j] - b;
                acc + d * d
            });
        d2 * self.var_per_dist2 + self.base_var
    }
}

/// Builds the `D`-dimensional problem, checks its derivatives, solves it
/// `repeat` times and returns its JSON line.
fn run<const D: usize, const NX: usize>(repeat: usize) -> serde_json::Value {
    assert_eq!(NX, 2 * D, "the state is (p, v)");
    let mass = DampedPointMass::<D> {
        dt: DT,
        damping: DAMPING,
    };
    let sensor = BeaconPosition::<D> {
        beacon: [BEACON; D],
        base_var: BASE_VAR,
        var_per_dist2: VAR_PER_DIST2,
    };
    // The derivatives the planner uses, against finite differences, at a
    // point off every axis.
    let x = SVector::<f64, NX>::from_fn(|i, _| 0.3 - 0.1 * i as f64);
    let u = SVector::<f64, D>::from_fn(|i, _| 0.2 + 0.05 * i as f64);
    check::dynamics(&mass, &x, &u, &Default::default())
        .ensure(1e-6)
        .expect("dynamics derivatives");
    check::sensor(&sensor, &x, &Default::default())
        .ensure(1e-6)
        .expect("sensor derivatives");

    let model = BeliefModel::new(
        mass,
        sensor,
        Noise::diagonal(EPS, [INITIAL_VAR; NX], [PROCESS_VAR; NX]),
    )
    .expect("valid model");
    let mut goal = SVector::<f64, NX>::zeros();
    goal[0] = GOAL_X;
    let problem = Problem::builder(
        model,
        CostSum::paper(SMatrix::<f64, D, D>::identity() * CONTROL_WEIGHT),
    )
    .horizon(HORIZON)
    .start(SVector::zeros())
    .goal(goal, GOAL_RADIUS)
    .control_radius(CONTROL_RADIUS)
    .build()
    .expect("valid problem");

    let settings = Settings::default();
    // The best plan, with its backend's interior-point iterations and
    // factorisations.
    let mut best: Option<(Plan<NX, D>, (u64, u64))> = None;
    for _ in 0..repeat {
        // A fresh backend per solve, as `solve` makes one.
        let mut ipm = IpmBackend::default();
        let plan = solve_observed(&problem, &settings, &mut (), &mut ipm).expect("solve runs");
        if best
            .as_ref()
            .is_none_or(|b| plan.timings.total < b.0.timings.total)
        {
            best = Some((plan, (ipm.iterations, ipm.factorizations)));
        }
    }
    let (p, (ipm_iterations, ipm_factorizations)) = best.expect("at least one solve");
    let max_offset = p
        .states
        .iter()
        .map(|x| (1..D).map(|i| x[i] * x[i]).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    serde_json::json!({
        "solver": "tlqg",
        "nx": NX,
        "nu": D,
        "K": HORIZON,
        "status": p.status.to_string(),
        "converged": p.status.is_converged(),
        "iterations": p.iterations,
        "attempts": p.attempts,
        "total_iterations": p.total_iterations,
        "objective": p.objective,
        "solve_time_s": p.timings.total,
        "time_per_iteration_s": p.timings.total / p.total_iterations.max(1) as f64,
        "evaluation_s": p.timings.evaluation,
        "subproblem_s": p.timings.subproblem,
        "line_search_s": p.timings.line_search,
        "ipm_iterations": ipm_iterations,
        "ipm_factorizations": ipm_factorizations,
        "repeat": repeat,
        "max_offset": max_offset,
        "controls": p
            .controls
            .iter()
            .map(|u| u.iter().copied().collect::<Vec<_>>())
            .collect::<Vec<_>>(),
    })
}

/// One dimension's solve: `repeat` -> its JSON line.
type Case = fn(usize) -> serde_json::Value;

fn main() {
    let mut repeat = 3usize;
    let mut only = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--repeat" => {
                repeat = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("--repeat takes a positive integer")
            }
            // `cargo bench` passes `--bench`.
            s if s.starts_with("--") => {}
            s => only.push(s.parse::<usize>().expect("NX must be 2, 4, ..., 12")),
        }
    }
    let repeat = repeat.max(1);
    let cases: [(usize, Case); 6] = [
        (2, run::<1, 2>),
        (4, run::<2, 4>),
        (6, run::<3, 6>),
        (8, run::<4, 8>),
        (10, run::<5, 10>),
        (12, run::<6, 12>),
    ];
    for nx in &only {
        assert!(
            cases.iter().any(|(n, _)| n == nx),
            "NX must be one of 2, 4, ..., 12, not {nx}"
        );
    }
    for (nx, case) in cases {
        if only.is_empty() || only.contains(&nx) {
            println!("{}", case(repeat));
        }
    }
}
