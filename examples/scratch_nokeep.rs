//! Scratch: paper-car without the keep-out zone.
use tlqg::model::{BeliefModel, CostSum, Noise, RangeBearing, Unicycle};
use tlqg::paper_car::*;
use tlqg::solve::{Problem, Settings, solve};
fn main() {
    let model = BeliefModel::new(
        Unicycle { dt: 0.1 },
        RangeBearing::new(LANDMARKS.to_vec(), 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
    )
    .unwrap();
    let mut b = Problem::builder(model, CostSum::paper(nalgebra::Matrix2::identity() * 0.02))
        .horizon(40)
        .start(start())
        .goal(goal(), 0.1);
    if std::env::args().nth(1).as_deref() == Some("ctrl") {
        b = b.control_radius(1.5);
    }
    let p = b.build().unwrap();
    let plan = solve(
        &p,
        &Settings {
            verbose: true,
            max_iter: 60,
            ..Default::default()
        },
    )
    .unwrap();
    println!("{} {}", plan.status, plan.objective);
}
