//! Prints paper-car's nominal belief rollout under the default guess u = 0:
//! the mean stays at the start and the covariance evolves with the two
//! landmarks' range-bearing measurements.
//!
//! Run with `cargo run --release --example paper_car_rollout`.

use nalgebra::Vector2;
use tlqg::paper_car;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = paper_car::belief_model(1.0)?;
    let controls = vec![Vector2::zeros(); paper_car::HORIZON];
    let traj = model.rollout(&paper_car::start(), &controls)?;
    println!(
        "paper-car nominal belief rollout, u = 0, K = {}",
        paper_car::HORIZON
    );
    println!(
        "{:>3} {:>8} {:>8} {:>8} {:>11} {:>11}",
        "t", "px", "py", "theta", "tr(P-)", "tr(P+)"
    );
    for t in 0..=paper_car::HORIZON {
        let x = traj.states[t];
        println!(
            "{t:>3} {:>8.4} {:>8.4} {:>8.4} {:>11.6} {:>11.6}",
            x[0],
            x[1],
            x[2],
            traj.priors[t].trace(),
            traj.posteriors[t].trace()
        );
    }
    println!("sum_t tr(P+_t) = {:.7}", traj.trace_sum());
    Ok(())
}
