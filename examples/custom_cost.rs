//! A cost of your own plugged into paper-car: penalise the heading's
//! uncertainty more than the position's, and reward speed-smooth plans, next
//! to problem.md's trace and effort terms (a tuple mixes built-in and own
//! costs; each term can be weighted or switched off by name). The term
//! declares itself affine in the covariance, as the built-in ones do.
//!
//! `cargo run --release --example custom_cost`
use nalgebra::{Matrix2, SMatrix, SVector};
use tlqg::model::{BuiltinCost, Cost, CostSum, Scalar};
use tlqg::paper_car;
use tlqg::solve::{Problem, Settings, solve};

/// `w * P[theta, theta]`: the heading's variance.
#[derive(Clone)]
struct HeadingUncertainty {
    w: f64,
}

impl Cost<3, 2> for HeadingUncertainty {
    fn stage<D: Scalar>(
        &self,
        _t: usize,
        _x: &SVector<D, 3>,
        p: &SMatrix<D, 3, 3>,
        _u: &SVector<D, 2>,
    ) -> D {
        p[(2, 2)] * self.w
    }
    // Affine in the covariance (no second derivative involves P): the
    // solver then takes this cost's Hessian over x and u only. Building
    // the problem probes the claim and refuses it if it is false.
    fn affine_in_covariance(&self) -> bool {
        true
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let base = paper_car::problem(1.0, 40)?;
    let plain = solve(&base, &Settings::default())?;

    let mut terms: CostSum<BuiltinCost<2>> =
        CostSum::paper(Matrix2::identity() * paper_car::CONTROL_WEIGHT);
    terms.set_weight("effort", 2.0)?;
    let cost = (terms, HeadingUncertainty { w: 5.0 });
    let problem = Problem::builder(base.model().clone(), cost)
        .horizon(40)
        .start(paper_car::start())
        .goal(paper_car::goal(), paper_car::GOAL_RADIUS)
        .control_radius(paper_car::CONTROL_RADIUS)
        .keep_out(paper_car::KEEP_OUT.0, paper_car::KEEP_OUT.1)
        .build()?;
    let plan = solve(&problem, &Settings::default())?;
    let heading_var =
        |p: &tlqg::solve::Plan<3, 2>| p.covariances.iter().map(|c| c[(2, 2)]).sum::<f64>();
    println!(
        "problem.md's objective: {}, J = {:.5}, sum of heading variances {:.5}",
        plain.status,
        plain.objective,
        heading_var(&plain)
    );
    println!(
        "with the custom cost:   {}, J = {:.5}, sum of heading variances {:.5}",
        plan.status,
        plan.objective,
        heading_var(&plan)
    );
    assert!(plan.status.is_converged());
    assert!(
        heading_var(&plan) <= heading_var(&plain) + 1e-9,
        "the custom term must not raise the heading variance"
    );
    Ok(())
}
