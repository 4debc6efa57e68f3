//! The solver's regression matrix: paper-car at every noise scale `eps` in
//! {0.1, 0.3, 1, 3, 5} and horizon `K` in {20, 40, 80, 160, 320} (dt = 4 /
//! K), one line per case with everything that identifies the iterates:
//! status, iterations (of the returned attempt and over all attempts), the
//! objective to the last bit, a fingerprint of the controls' bits, and the
//! interior-point backend's counters (subproblems, iterations, active-set
//! hits and misses, cold retries, Clarabel fallbacks).
//!
//! `cargo bench --bench matrix [-- --eps 1 --k 40 ...]`
//!
//! Two builds whose outputs are equal line for line run the same
//! iterates; a refactoring must keep them equal. Timings are left out on
//! purpose (`benches/sweep.rs` and `benches/solve.rs` measure time).
use tlqg::paper_car;
use tlqg::solve::{IpmBackend, Settings, solve_observed};

fn main() {
    let mut eps = Vec::new();
    let mut ks = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--eps" => eps.extend(args.next().and_then(|v| v.parse::<f64>().ok())),
            "--k" => ks.extend(args.next().and_then(|v| v.parse::<usize>().ok())),
            _ => {}
        }
    }
    if eps.is_empty() {
        eps = vec![0.1, 0.3, 1.0, 3.0, 5.0];
    }
    if ks.is_empty() {
        ks = vec![20, 40, 80, 160, 320];
    }
    let settings = Settings {
        max_time: std::time::Duration::from_secs(3600),
        ..Settings::default()
    };
    for &e in &eps {
        for &k in &ks {
            let problem = paper_car::problem(e, k).expect("valid paper-car");
            let mut backend = IpmBackend::default();
            let plan =
                solve_observed(&problem, &settings, &mut (), &mut backend).expect("solve runs");
            println!(
                "eps={e} K={k} status={:?} iterations={} attempts={} total_iterations={} J={:?} \
                 controls={:016x} ipm={:?} ipm_iterations={} active_set={:?} cold_retries={}",
                plan.status.to_string(),
                plan.iterations,
                plan.attempts,
                plan.total_iterations,
                plan.objective,
                fingerprint(plan.controls.iter().flat_map(|u| u.iter().copied())),
                backend.counts,
                backend.iterations,
                backend.active_set,
                backend.cold_retries,
            );
        }
    }
}

/// FNV-1a over the bits of `values`: equal for bit-identical sequences.
fn fingerprint(values: impl Iterator<Item = f64>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}
