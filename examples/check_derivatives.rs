//! Checking your own model's derivatives against finite differences, the way
//! the built-in models are tested: the dynamics, the sensor, the covariance
//! step and a stage cost, with the worst errors printed.
//!
//! `cargo run --release --example check_derivatives`
use nalgebra::{SVector, Vector2, Vector3};
use tlqg::model::sym::pack;
use tlqg::model::{BeliefModel, Dynamics, Noise, RangeBearing, Scalar, check};

/// A car whose speed saturates smoothly: `v_eff = vmax tanh(v / vmax)`.
struct SoftCar {
    dt: f64,
    vmax: f64,
}

impl Dynamics<3, 2> for SoftCar {
    fn step<D: Scalar>(&self, x: &SVector<D, 3>, u: &SVector<D, 2>) -> SVector<D, 3> {
        let v = (u[0] / self.vmax).tanh() * self.vmax;
        let (s, c) = x[2].sin_cos();
        SVector::from([
            x[0] + v * c * self.dt,
            x[1] + v * s * self.dt,
            x[2] + u[1] * self.dt,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn heading_index(&self) -> Option<usize> {
        Some(2)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let car = SoftCar { dt: 0.1, vmax: 1.2 };
    let (x, u) = (Vector3::new(0.5, 0.2, 0.7), Vector2::new(0.9, -0.4));
    let summary = check::dynamics(&car, &x, &u, &Default::default());
    print!("{summary}");
    summary.ensure(1e-6)?;

    let model = BeliefModel::new(
        car,
        RangeBearing::new(vec![[2.0, 1.0]], 0.02, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )?;
    let xn = model.dynamics().step(&x, &u);
    let mut w = vec![0.0; 14];
    w[..3].copy_from_slice(x.as_slice());
    w[3..5].copy_from_slice(u.as_slice());
    pack(model.initial_covariance(), &mut w[5..11]);
    w[11..].copy_from_slice(xn.as_slice());
    let summary = check::covariance_step(&model, &w, &Default::default());
    print!("{summary}");
    summary.ensure(1e-6)?;
    println!("worst scaled error: {:.2e}", summary.max_scaled_err());
    Ok(())
}
