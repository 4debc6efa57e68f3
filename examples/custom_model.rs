//! A new robot defined in Rust with a sensor of its own, planned and executed.
//!
//! A hovercraft that drifts (x = (px, py, vx, vy), u = thrust), seen by a
//! camera whose noise grows with the distance from its mount and with speed
//! (motion blur). Both are written once, generic over the scalar; every
//! Jacobian comes from automatic differentiation.
//!
//! `cargo run --release --example custom_model`
use nalgebra::{Matrix2, SVector, Vector4};
use tlqg::model::{BeliefModel, CostSum, Dynamics, Noise, Observation, Scalar, check};
use tlqg::solve::{McSettings, Policy, Problem, Settings, SimSettings, monte_carlo, solve};

#[derive(Clone)]
struct Hovercraft {
    dt: f64,
    drag: f64,
}

impl Dynamics<4, 2> for Hovercraft {
    fn step<D: Scalar>(&self, x: &SVector<D, 4>, u: &SVector<D, 2>) -> SVector<D, 4> {
        let dt = self.dt;
        let (vx, vy) = (x[2], x[3]);
        SVector::from([
            x[0] + vx * dt,
            x[1] + vy * dt,
            vx + (u[0] - vx * self.drag) * dt,
            vy + (u[1] - vy * self.drag) * dt,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn name(&self) -> &str {
        "hovercraft"
    }
}

/// Measures the position; worse far from the mount and at speed.
#[derive(Clone)]
struct Camera {
    mount: [f64; 2],
}

impl Observation<4> for Camera {
    fn nz(&self) -> usize {
        2
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, 4>) -> D {
        x[i]
    }
    fn noise_var<D: Scalar>(&self, _i: usize, x: &SVector<D, 4>) -> D {
        let dx = x[0] - self.mount[0];
        let dy = x[1] - self.mount[1];
        (dx * dx + dy * dy) * 0.05 + (x[2] * x[2] + x[3] * x[3]) * 0.02 + 0.005
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let craft = Hovercraft { dt: 0.1, drag: 0.5 };
    let camera = Camera { mount: [1.0, 1.5] };
    // The derivatives the planner will use, checked as a user would.
    let x = Vector4::new(0.3, -0.2, 0.5, 0.1);
    check::dynamics(&craft, &x, &SVector::from([0.2, -0.1]), &Default::default()).ensure(1e-6)?;
    check::sensor(&camera, &x, &Default::default()).ensure(1e-6)?;

    let model = BeliefModel::new(
        craft,
        camera,
        Noise::diagonal(1.0, [0.02, 0.02, 0.01, 0.01], [0.0, 0.0, 0.02, 0.02]),
    )?;
    let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.05))
        .horizon(40)
        .start(Vector4::new(0.0, 0.0, 0.0, 0.0))
        .goal(Vector4::new(2.0, 1.0, 0.0, 0.0), 0.15)
        .control_radius(2.0)
        .keep_out([1.0, 0.4], 0.3)
        .build()?;
    let plan = solve(
        &problem,
        &Settings {
            verbose: std::env::var("V").is_ok(),
            ..Settings::default()
        },
    )?;
    println!(
        "hovercraft: {}, J = {:.5}, {} iterations",
        plan.status, plan.objective, plan.iterations
    );
    let policy = Policy::for_plan(
        problem.model().dynamics(),
        &plan,
        &nalgebra::Matrix4::identity(),
        &(Matrix2::identity() * 0.05),
    )?;
    let st = monte_carlo(
        &problem,
        &plan,
        &policy,
        &McSettings {
            runs: 2000,
            seed: 4,
            sim: SimSettings::default(),
        },
    )?;
    println!(
        "closed loop, 2000 runs: J^pi = {:.4} +- {:.4}, mean terminal distance {:.3}, keep-out entered in {:.1}% of runs",
        st.cost_mean,
        st.cost_std,
        st.terminal_distance_mean,
        100.0 * st.keep_out_rate
    );
    assert!(plan.status.is_converged(), "{}", plan.status);
    assert!(plan.residuals.primal_inf <= 1e-6, "{}", plan.status);
    Ok(())
}
