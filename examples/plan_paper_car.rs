//! Plans paper-car (problem.md) with the solver's iteration table on
//! standard error, then prints the summary and the LQR gains' size.
//!
//! `cargo run --release --example plan_paper_car [K]` (default K = 40,
//! `dt = 4 / K`).
use tlqg::paper_car;
use tlqg::solve::{Settings, solve};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let k: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(40);
    let problem = paper_car::problem(1.0, k)?;
    let settings = Settings {
        verbose: true,
        ..Settings::default()
    };
    let plan = solve(&problem, &settings)?;
    println!(
        "status {}, objective {:.7}, {} iterations, {:.4} s",
        plan.status, plan.objective, plan.iterations, plan.timings.total
    );
    let r = &plan.residuals;
    let keep = r.keep_out_margin[0]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    println!(
        "goal margin {:.2e}, closest keep-out margin {:.2e}, max |u| margin {:.2e}, KKT: primal {:.1e}, dual {:.1e}, compl {:.1e}",
        r.goal_margin.unwrap_or(f64::NAN),
        keep,
        r.control_margin
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min),
        r.primal_inf,
        r.dual_inf,
        r.compl
    );
    let policy = paper_car::policy(&problem, &plan)?;
    println!(
        "{:>3} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
        "t", "px", "py", "theta", "v", "omega", "|L_t|"
    );
    for t in (0..=k).step_by((k / 20).max(1)) {
        let x = plan.states[t];
        let (u, l) = if t < k {
            (plan.controls[t], policy.gains[t].norm())
        } else {
            (Default::default(), 0.0)
        };
        println!(
            "{t:>3} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>10.4}",
            x[0], x[1], x[2], u[0], u[1], l
        );
    }
    Ok(())
}
