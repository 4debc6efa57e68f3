//! Monte Carlo throughput: closed-loop paper-car runs (EKF + LQR policy, no
//! replanning) per second, on one thread and on all threads.
//!
//! `cargo bench --bench montecarlo`
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use tlqg::paper_car;
use tlqg::solve::{McSettings, Settings, SimSettings, monte_carlo, solve};

fn throughput(c: &mut Criterion) {
    let problem = paper_car::problem(1.0, 40).unwrap();
    let plan = solve(&problem, &Settings::default()).unwrap();
    let policy = paper_car::policy(&problem, &plan).unwrap();
    let runs = 2000;
    let settings = McSettings {
        runs,
        seed: 1,
        sim: SimSettings::default(),
    };
    let mut g = c.benchmark_group("monte_carlo_paper_car");
    g.throughput(Throughput::Elements(runs as u64))
        .sample_size(20);
    for threads in [1, rayon::current_num_threads()] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_function(format!("{threads}_threads"), |b| {
            b.iter(|| {
                pool.install(|| {
                    monte_carlo(black_box(&problem), &plan, &policy, &settings).unwrap()
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, throughput);
criterion_main!(benches);
