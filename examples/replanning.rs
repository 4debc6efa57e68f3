//! A replanning run: paper-car at eps = 0.25 gets a kick to its true state
//! after step 10; the estimate strays from the plan, the planner replans
//! from the current belief (warm-started) and the run still ends near the
//! goal. The same kick without replanning, for comparison.
//!
//! `cargo run --release --example replanning`
use nalgebra::Vector3;
use tlqg::paper_car;
use tlqg::solve::{Kick, ReplanRule, Settings, SimSettings, simulate, solve};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let problem = paper_car::problem(0.25, 40)?;
    let plan = solve(&problem, &Settings::default())?;
    let policy = paper_car::policy(&problem, &plan)?;
    let kick = Kick {
        step: 10,
        delta: Vector3::new(-0.15, 0.1, 0.2),
    };
    let rule = ReplanRule {
        mahalanobis: 4.0,
        max_replans: 3,
        solver: Settings::default(),
    };
    let with = simulate(
        &problem,
        &plan,
        &policy,
        &SimSettings {
            replan: Some(rule),
            kicks: vec![kick.clone()],
        },
        5,
    )?;
    let without = simulate(
        &problem,
        &plan,
        &policy,
        &SimSettings {
            replan: None,
            kicks: vec![kick],
        },
        5,
    )?;
    println!("kick after step 10 by (-0.15, 0.10, 0.20)");
    println!(
        "with replanning:    replanned after steps {:?}, terminal distance to the goal {:.3}, J^pi {:.4}",
        with.replans, with.terminal_distance, with.cost
    );
    println!(
        "without replanning: terminal distance to the goal {:.3}, J^pi {:.4}",
        without.terminal_distance, without.cost
    );
    assert!(!with.replans.is_empty());
    Ok(())
}
