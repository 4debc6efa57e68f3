//! Plans paper-car (problem.md) and prints the iteration table and summary.
use tlqg::paper_car;
use tlqg::solve::{Settings, solve};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let k: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(40);
    let problem = paper_car::problem(1.0, k)?;
    let mut settings = Settings {
        verbose: true,
        ..Settings::default()
    };
    if let Ok(v) = std::env::var("TLQG_TR0") {
        settings.trust_region_init = v.parse()?;
    }
    let plan = solve(&problem, &settings)?;
    println!(
        "status {} objective {:.7} iterations {} time {:.4}s",
        plan.status, plan.objective, plan.iterations, plan.timings.total
    );
    println!("timings {:?}", plan.timings);
    for (t, x) in plan.states.iter().enumerate() {
        if t % 5 == 0 || t == k {
            println!("t={t:3} x=({:.4}, {:.4}, {:.4})", x[0], x[1], x[2]);
        }
    }
    Ok(())
}
