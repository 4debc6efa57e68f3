use tlqg::paper_car;
use tlqg::solve::{Settings, solve};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let eps: f64 = args[1].parse().unwrap();
    let k: usize = args[2].parse().unwrap();
    let problem = paper_car::problem(eps, k).unwrap();
    let plan = solve(
        &problem,
        &Settings {
            max_iter: 200,
            verbose: std::env::var("V").is_ok(),
            max_time: std::time::Duration::from_secs(300),
            ..Settings::default()
        },
    )
    .unwrap();
    println!(
        "eps {eps} K {k}: {} J {:.7} it {} t {:.3} eval {:.3} qp {:.3} ls {:.3} primal {:.1e} dual {:.1e}",
        plan.status,
        plan.objective,
        plan.iterations,
        plan.timings.total,
        plan.timings.evaluation,
        plan.timings.subproblem,
        plan.timings.line_search,
        plan.residuals.primal_inf,
        plan.residuals.dual_inf
    );
}
