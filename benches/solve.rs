//! Criterion benchmarks of the planner: paper-car at K = 40 (also with each
//! subproblem backend), and the K sweep K in {20, 40, 80, 160, 320} with
//! dt = 4 / K (problem.md).
//!
//! `cargo bench --bench solve`
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;
use tlqg::paper_car;
use tlqg::solve::{ClarabelBackend, ConicBackend, IpmBackend, Settings, solve, solve_observed};

fn paper_car_k40(c: &mut Criterion) {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let settings = Settings::default();
    c.bench_function("paper_car_k40", |b| {
        b.iter(|| solve(black_box(&problem), &settings).unwrap())
    });
}

fn k_sweep(c: &mut Criterion) {
    let mut g = c.benchmark_group("k_sweep");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    for k in [20usize, 40, 80, 160, 320] {
        let problem = paper_car::problem(1.0, k).unwrap();
        let settings = Settings::default();
        g.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, _| {
            b.iter(|| solve(black_box(&problem), &settings).unwrap())
        });
    }
    g.finish();
}

/// Makes a subproblem backend.
type Fresh = fn() -> Box<dyn ConicBackend>;

/// Paper-car at K = 40 with each conic subproblem backend.
fn backends_k40(c: &mut Criterion) {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let settings = Settings::default();
    let mut g = c.benchmark_group("backend_k40");
    // A fresh backend per solve, as `solve` makes one.
    let backends: [(&str, Fresh); 2] = [
        ("ipm", || Box::new(IpmBackend::default())),
        ("clarabel", || Box::new(ClarabelBackend::default())),
    ];
    for (name, fresh) in backends {
        g.bench_function(name, |b| {
            b.iter(|| {
                solve_observed(black_box(&problem), &settings, &mut (), fresh().as_mut()).unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, paper_car_k40, backends_k40, k_sweep);
criterion_main!(benches);
