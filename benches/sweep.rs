//! Solves paper-car at each K given on the command line (default the K
//! sweep 20 40 80 160 320, dt = 4 / K) and prints one JSON line per K:
//! iterations, objective, the best wall time over `--repeat N` solves
//! (default 5), time per iteration, the interior point's iterations over
//! the solve and all its factorisations (failed active-set attempts
//! included), and the process's peak resident memory (Linux `VmHWM`). Used
//! by `benches/peers/compare.py`.
//!
//! `cargo bench --bench sweep -- [--repeat N] [--isolate] [--backend ipm|clarabel] [K ...]`
//!
//! `--backend` picks the conic subproblem solver (default `ipm`, the
//! library's default; `clarabel` for the side-by-side of the two).
//!
//! With `--isolate` each K runs in a child process of its own, so that the
//! peak memory is that K's alone (the long-horizon table of the README:
//! `cargo bench --bench sweep -- --isolate --repeat 1 250 500 1000 2000`).
use tlqg::paper_car;
use tlqg::solve::{ClarabelBackend, IpmBackend, Settings, solve_observed};

fn main() {
    let mut repeat = 5usize;
    let mut isolate = false;
    let mut backend = "ipm".to_string();
    let mut ks = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--repeat" => repeat = args.next().and_then(|v| v.parse().ok()).unwrap_or(5).max(1),
            "--isolate" => isolate = true,
            "--backend" => backend = args.next().unwrap_or_default(),
            s if s.starts_with("--") => {}
            s => ks.push(s.parse::<usize>().expect("K must be a positive integer")),
        }
    }
    if ks.is_empty() {
        ks = vec![20, 40, 80, 160, 320];
    }
    if isolate {
        let exe = std::env::current_exe().expect("own executable");
        for k in ks {
            let out = std::process::Command::new(&exe)
                .args([
                    "--repeat",
                    &repeat.to_string(),
                    "--backend",
                    &backend,
                    &k.to_string(),
                ])
                .output()
                .expect("child runs");
            print!("{}", String::from_utf8_lossy(&out.stdout));
        }
        return;
    }
    // Long horizons need more than the default minute.
    let settings = Settings {
        max_time: std::time::Duration::from_secs(3600),
        ..Settings::default()
    };
    for k in ks {
        let problem = paper_car::problem(1.0, k).expect("valid paper-car");
        let mut best = None::<(tlqg::solve::Plan<3, 2>, Option<(u64, u64)>)>;
        for _ in 0..repeat {
            // A fresh backend per solve, as `solve` makes one (no warm start
            // carried from one solve to the next). With the interior point,
            // also its iterations (one factorisation each; the active-set
            // step's Newton steps where it solved a subproblem, not those of
            // its failed attempts) and all its factorisations (those too).
            let (plan, ipm_counts) = match backend.as_str() {
                "ipm" => {
                    let mut ipm = IpmBackend::default();
                    let plan = solve_observed(&problem, &settings, &mut (), &mut ipm);
                    (plan, Some((ipm.iterations, ipm.factorizations)))
                }
                "clarabel" => (
                    solve_observed(
                        &problem,
                        &settings,
                        &mut (),
                        &mut ClarabelBackend::default(),
                    ),
                    None,
                ),
                other => panic!("unknown backend {other:?} (ipm or clarabel)"),
            };
            let plan = plan.expect("solve runs");
            if best
                .as_ref()
                .is_none_or(|b| plan.timings.total < b.0.timings.total)
            {
                best = Some((plan, ipm_counts));
            }
        }
        let (p, ipm_counts) = best.expect("at least one solve");
        let line = serde_json::json!({
            "solver": "tlqg",
            "backend": backend,
            "K": k,
            "status": p.status.to_string(),
            "iterations": p.iterations,
            "objective": p.objective,
            "solve_time_s": p.timings.total,
            // The attempt that gave the plan (`timings.total` covers retries).
            "time_per_iteration_s": p
                .history
                .last()
                .map_or(p.timings.total, |r| r.time_s)
                / p.iterations.max(1) as f64,
            "evaluation_s": p.timings.evaluation,
            "subproblem_s": p.timings.subproblem,
            "ipm_iterations": ipm_counts.map(|c| c.0),
            "ipm_factorizations": ipm_counts.map(|c| c.1),
            "peak_rss_kb": peak_rss_kb(),
        });
        println!("{line}");
    }
}

/// Peak resident memory of this process in kB (`VmHWM`), where the system
/// reports it.
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}
