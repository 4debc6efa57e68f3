//! The corpus regression run (issue 23): every file of
//! `benches/corpus/scenarios` planned with default settings against the
//! committed CasADi + IPOPT reference `benches/corpus/ipopt.jsonl`.
//! Ignored by default (minutes of solves); run it with
//!
//!     cargo test --release --test integration corpus -- --ignored --nocapture
//!
//! It asserts issue 23's goal on objective and convergence (the time ratio
//! needs IPOPT on the same machine: `benches/peers/corpus.py` measures it,
//! and re-evaluates both plans by an independent rollout): every case that
//! IPOPT converges on converges in tlqg, `J <= J_IPOPT (1 + 1e-6)` on at
//! least 98% of the cases where both converge, and worse by more than 1% on
//! none.

use std::path::Path;
use tlqg::scenario::{self, Scenario};
use tlqg::solve::solve;

/// tlqg's result on one file: (converged, objective, largest violation).
fn plan_file(path: &Path) -> (bool, f64, f64) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let sc = scenario::parse(&text, &path.display().to_string())
        .unwrap_or_else(|e| panic!("corpus file rejected: {e}"));
    macro_rules! run {
        ($b:expr) => {
            match solve(&$b.problem, &$b.solver) {
                Ok(p) => (p.status.is_converged(), p.objective, p.residuals.primal_inf),
                Err(_) => (false, f64::NAN, f64::INFINITY),
            }
        };
    }
    match sc {
        Scenario::Unicycle(b) => run!(b),
        Scenario::Bicycle(b) => run!(b),
        Scenario::Point(b) => run!(b),
        Scenario::DoubleIntegrator(b) => run!(b),
        Scenario::PlanarQuadrotor(b) => run!(b),
        Scenario::Quadrotor(b) => run!(b),
    }
}

#[test]
#[ignore = "minutes of solves: the corpus regression run"]
fn corpus_against_ipopt_reference() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let reference = std::fs::read_to_string(root.join("benches/corpus/ipopt.jsonl"))
        .expect("benches/corpus/ipopt.jsonl");
    let (mut both, mut within, mut worse_1pct, mut missed) =
        (0usize, 0usize, Vec::new(), Vec::new());
    let mut worse = Vec::new();
    let mut n = 0;
    for line in reference.lines().filter(|l| !l.trim().is_empty()) {
        let r: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let file = r["file"].as_str().expect("file");
        let ipopt_ok = r["success"].as_bool().unwrap_or(false)
            && r["violation"]["max"].as_f64().is_some_and(|v| v <= 1e-6);
        let j_ipopt = r["J"].as_f64().unwrap_or(f64::NAN);
        let (conv, j, viol) = plan_file(&root.join(file));
        let ok = conv && viol <= 1e-6;
        n += 1;
        if ipopt_ok && !ok {
            missed.push(file.to_string());
        }
        if ipopt_ok && ok {
            both += 1;
            let ratio = j / j_ipopt;
            if ratio <= 1.0 + 1e-6 {
                within += 1;
            } else {
                worse.push((file.to_string(), ratio));
            }
            if ratio > 1.01 {
                worse_1pct.push((file.to_string(), j, j_ipopt));
            }
        }
    }
    println!(
        "corpus: {n} files, IPOPT-converged cases not converged in tlqg: {}, both converged: {both}, \
         J <= J_IPOPT (1 + 1e-6): {within}, worse by > 1e-6: {}, by > 1%: {}",
        missed.len(),
        worse.len(),
        worse_1pct.len()
    );
    for (f, r) in &worse {
        println!("  worse: {f}: J ratio {r:.6}");
    }
    assert!(n >= 200, "only {n} reference lines");
    assert!(
        missed.is_empty(),
        "IPOPT converges, tlqg does not: {missed:?}"
    );
    assert!(
        worse_1pct.is_empty(),
        "worse than IPOPT by more than 1% (file, J, J_IPOPT): {worse_1pct:?}"
    );
    assert!(
        within as f64 >= 0.98 * both as f64,
        "J <= J_IPOPT (1 + 1e-6) on {within} of {both} cases (98% needed)"
    );
}
