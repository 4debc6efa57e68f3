//! # tlqg: belief-space planning with T-LQG
//!
//! T-LQG (Trajectory-optimised Linear Quadratic Gaussian) plans a nominal
//! trajectory that minimises the Kalman filter's predicted uncertainty
//! (trace of the posterior covariance) plus control effort, under a goal
//! ball, control limits and keep-out zones, then wraps an LQR feedback law
//! around it. This facade re-exports the three library crates:
//!
//! * [`ad`]: exact derivatives on num-dual and finite-difference checks;
//! * [`model`]: dynamics, sensors, costs, belief propagation;
//! * [`solve`]: the trajectory optimiser and the policy.
//!
//! The paper's scenario is [`paper_car`]; scenario files are read by
//! [`scenario::parse`]; the `tlqg` binary (`src/main.rs`) is the command
//! line on top: `ad` -> `model` -> `solve` -> CLI, each knowing only the
//! ones before it.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

/// The README's code blocks, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

pub mod plot;
pub mod scenario;

pub use tlqg_ad as ad;
pub use tlqg_model as model;
pub use tlqg_solve as solve;

/// The separation experiment's rows as a Markdown table (the README's).
pub fn separation_table(rows: &[tlqg_solve::SeparationRow], delta: f64) -> String {
    let mut t = format!(
        "| eps | J^p | mean(J^pi - J^p) | std | |mean|/std | skewness | goal rate | P(exit, delta={delta}) | eps^2 ln P |\n"
    );
    t.push_str("|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        let s = &r.stats;
        let scaled = match r.scaled_log_exit_bound() {
            Some(bound) => format!("< {bound:.4} (no exits)"),
            None => format!("{:.4}", r.scaled_log_exit),
        };
        t.push_str(&format!(
            "| {} | {:.5} | {:.5} | {:.5} | {:.3} | {:.3} | {:.3} | {:.4} | {} |\n",
            r.eps,
            s.nominal_cost,
            s.error_mean,
            s.error_std,
            r.ratio,
            s.error_skewness,
            s.goal_rate,
            r.tube_exit,
            scaled
        ));
    }
    t
}

/// The paper's scenario ("paper-car") as problem.md fixes it.
pub mod paper_car {
    use nalgebra::Vector3;
    use tlqg_model::{BeliefModel, ModelError, Noise, RangeBearing, Unicycle};

    /// Horizon `K`.
    pub const HORIZON: usize = 40;
    /// Time step `dt` (s).
    pub const DT: f64 = 0.1;
    /// Landmarks of the range-bearing sensor.
    pub const LANDMARKS: [[f64; 2]; 2] = [[1.2, 0.4], [4.0, 0.6]];
    /// Keep-out zone: centre and radius.
    pub const KEEP_OUT: ([f64; 2], f64) = ([2.4, 0.1], 0.4);
    /// Goal radius `r_g`.
    pub const GOAL_RADIUS: f64 = 0.1;
    /// Control radius `r_u`.
    pub const CONTROL_RADIUS: f64 = 1.5;
    /// Diagonal of `W_u`.
    pub const CONTROL_WEIGHT: f64 = 0.02;

    /// Start `xbar_0 = (2, -1, 0)`.
    pub fn start() -> Vector3<f64> {
        Vector3::new(2.0, -1.0, 0.0)
    }

    /// Goal `x_g = (3, 1, 0)`.
    pub fn goal() -> Vector3<f64> {
        Vector3::new(3.0, 1.0, 0.0)
    }

    /// Problem 2 for paper-car at noise scale `eps` and horizon `k` (with
    /// `dt = 4 / k` unless `k = 40`, as in the K sweep).
    pub fn problem(eps: f64, k: usize) -> Result<PaperCar, tlqg_solve::SolveError> {
        let dt = 4.0 / k as f64;
        let model = BeliefModel::new(
            Unicycle { dt },
            RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1),
            Noise::diagonal(eps, [0.01; 3], [0.01; 3]),
        )?;
        tlqg_solve::Problem::builder(
            model,
            tlqg_model::CostSum::paper(nalgebra::Matrix2::identity() * CONTROL_WEIGHT),
        )
        .horizon(k)
        .start(start())
        .goal(goal(), GOAL_RADIUS)
        .control_radius(CONTROL_RADIUS)
        .keep_out(KEEP_OUT.0, KEEP_OUT.1)
        .build()
    }

    /// The paper-car problem type.
    pub type PaperCar = tlqg_solve::Problem<
        Unicycle,
        RangeBearing,
        tlqg_model::CostSum<tlqg_model::BuiltinCost<2>>,
        tlqg_solve::NoConstraints,
        3,
        2,
    >;

    /// problem.md's feedback weights: `W_x = I`, `W_u = 0.02 I`.
    pub fn policy_weights() -> (nalgebra::Matrix3<f64>, nalgebra::Matrix2<f64>) {
        (
            nalgebra::Matrix3::identity(),
            nalgebra::Matrix2::identity() * CONTROL_WEIGHT,
        )
    }

    /// The LQR policy around a plan of `problem`, with [`policy_weights`].
    pub fn policy(
        problem: &PaperCar,
        plan: &tlqg_solve::Plan<3, 2>,
    ) -> Result<tlqg_solve::Policy<3, 2>, tlqg_solve::SolveError> {
        let (wx, wu) = policy_weights();
        tlqg_solve::Policy::for_plan(problem.model().dynamics(), plan, &wx, &wu)
    }

    /// Unicycle, range-bearing sensor and noise at scale `eps`.
    pub fn belief_model(eps: f64) -> Result<BeliefModel<Unicycle, RangeBearing, 3, 2>, ModelError> {
        BeliefModel::new(
            Unicycle { dt: DT },
            RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1),
            Noise::diagonal(eps, [0.01; 3], [0.01; 3]),
        )
    }
}
