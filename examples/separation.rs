//! The paper's separation claim as an experiment on paper-car: for each
//! noise scale eps, plan, wrap the LQR policy around the plan, run a Monte
//! Carlo of the closed loop, and print `J^p`, the mean and standard deviation
//! of `J^pi - J^p`, their ratio, the skewness, the goal-reached rate, the
//! probability of leaving the tube of radius delta around the nominal, and
//! `eps^2 ln P(exit)`.
//!
//! `cargo run --release --example separation [runs] [delta]`
use tlqg::paper_car;
use tlqg::solve::{McSettings, Settings, SimSettings, separation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10_000);
    let delta: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0.1);
    let eps = [1.0, 0.5, 0.25, 0.125];
    let (wx, wu) = paper_car::policy_weights();
    let rows = separation(
        |e| paper_car::problem(e, 40),
        &eps,
        (&wx, &wu),
        &Settings {
            max_iter: 300,
            ..Settings::default()
        },
        &McSettings {
            runs,
            seed: 2026,
            sim: SimSettings::default(),
        },
        delta,
    )?;
    print!("{}", tlqg::separation_table(&rows, delta));
    Ok(())
}
