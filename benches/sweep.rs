//! Solves paper-car at each K given on the command line (default the K
//! sweep 20 40 80 160 320, dt = 4 / K) and prints one JSON line per K:
//! iterations, objective, the best wall time over `--repeat N` solves
//! (default 5), and time per iteration. Used by `benches/peers/compare.py`.
//!
//! `cargo bench --bench sweep -- [--repeat N] [K ...]`
use tlqg::paper_car;
use tlqg::solve::{Settings, solve};

fn main() {
    let mut repeat = 5usize;
    let mut ks = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--repeat" => repeat = args.next().and_then(|v| v.parse().ok()).unwrap_or(5).max(1),
            s if s.starts_with("--") => {}
            s => ks.push(s.parse::<usize>().expect("K must be a positive integer")),
        }
    }
    if ks.is_empty() {
        ks = vec![20, 40, 80, 160, 320];
    }
    for k in ks {
        let problem = paper_car::problem(1.0, k).expect("valid paper-car");
        let mut best = None::<tlqg::solve::Plan<3, 2>>;
        for _ in 0..repeat {
            let plan = solve(&problem, &Settings::default()).expect("solve runs");
            if best
                .as_ref()
                .is_none_or(|b| plan.timings.total < b.timings.total)
            {
                best = Some(plan);
            }
        }
        let p = best.expect("at least one solve");
        let line = serde_json::json!({
            "solver": "tlqg",
            "K": k,
            "status": p.status.to_string(),
            "iterations": p.iterations,
            "objective": p.objective,
            "solve_time_s": p.timings.total,
            "time_per_iteration_s": p.timings.total / p.iterations.max(1) as f64,
            "evaluation_s": p.timings.evaluation,
            "subproblem_s": p.timings.subproblem,
        });
        println!("{line}");
    }
}
