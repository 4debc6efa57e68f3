//! Tests of the interior-point backend.

use super::cones::*;
use super::setup::upper_csc;
use super::*;
use crate::qp::{Cone, ConicQp, QpSolution, QpStatus};
use faer::sparse::SparseColMatRef;
use faer::sparse::{SparseColMat, Triplet};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A point strictly inside the cone of dimension `d`.
fn interior(rng: &mut ChaCha8Rng, d: usize) -> Vec<f64> {
    let mut v: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
    let tail = v[1..].iter().map(|a| a * a).sum::<f64>().sqrt();
    v[0] = tail + rng.random_range(0.01..1.0);
    v
}

proptest! {
    /// The Nesterov-Todd scaling and the Jordan algebra: `W z = W^-1 s`,
    /// `W^2 W^-2 = I`, division inverts the product, and the step to the
    /// boundary lands on it.
    #[test]
    fn cone_algebra_identities(seed in 0u64..10_000, d in 1usize..6) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (s, z) = (interior(&mut rng, d), interior(&mut rng, d));
        let mut w = vec![0.0; d];
        let eta = nt_scaling(&s, &z, &mut w).expect("interior");
        let jw = w[0] * w[0] - w[1..].iter().map(|a| a * a).sum::<f64>();
        prop_assert!((jw - 1.0).abs() < 1e-9);
        let (mut wz, mut winv_s) = (vec![0.0; d], vec![0.0; d]);
        scale_w(&w, eta, &z, &mut wz);
        scale_winv(&w, eta, &s, &mut winv_s);
        let v: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut a, mut b) = (vec![0.0; d], vec![0.0; d]);
        w2_mul(&w, eta, &v, &mut a);
        omega_mul(&w, eta, &a, &mut b);
        let mut dense = vec![0.0; d * d];
        omega(&w, eta, &mut dense);
        let mut wvw = vec![0.0; d];
        let mut tmp = vec![0.0; d];
        scale_w(&w, eta, &v, &mut tmp);
        scale_w(&w, eta, &tmp, &mut wvw);
        for i in 0..d {
            prop_assert!((wz[i] - winv_s[i]).abs() < 1e-9 * (1.0 + wz[i].abs()));
            prop_assert!((b[i] - v[i]).abs() < 1e-8);
            prop_assert!((wvw[i] - a[i]).abs() < 1e-9 * (1.0 + a[i].abs()));
            let row: f64 = (0..d).map(|j| dense[i * d + j] * a[j]).sum();
            prop_assert!((row - v[i]).abs() < 1e-8);
        }
        let (mut prod, mut back) = (vec![0.0; d], vec![0.0; d]);
        jordan_mul(&wz, &v, &mut prod);
        jordan_div(&wz, &prod, &mut back);
        for i in 0..d {
            prop_assert!((back[i] - v[i]).abs() < 1e-8);
        }
        let dv: Vec<f64> = (0..d).map(|_| rng.random_range(-3.0..1.0)).collect();
        let alpha = cone_step(&s, &dv);
        if alpha.is_finite() {
            let at: Vec<f64> = (0..d).map(|i| s[i] + alpha * dv[i]).collect();
            prop_assert!(cone_margin(&at).abs() < 1e-8 * (1.0 + at[0].abs()));
            let inside: Vec<f64> = (0..d).map(|i| s[i] + 0.9 * alpha * dv[i]).collect();
            prop_assert!(cone_margin(&inside) > 0.0);
        } else {
            let far: Vec<f64> = (0..d).map(|i| s[i] + 1e6 * dv[i]).collect();
            prop_assert!(cone_margin(&far) >= -1e-6 * far[0].abs());
        }
    }
}

/// A random feasible conic QP: `n` variables, `ne` equalities, `nn`
/// non-negative rows and one second-order cone of dimension 3, with a
/// positive definite `P` (upper triangle).
struct RandomQp {
    p: SparseColMat<usize, f64>,
    q: Vec<f64>,
    a: SparseColMat<usize, f64>,
    b: Vec<f64>,
    cones: Vec<Cone>,
}

fn random_qp(seed: u64, scale: f64) -> RandomQp {
    random_qp_sized(seed, scale, (8, 3, 5), 0.5)
}

/// [`random_qp`] with `n` unknowns, `ne` equality and `nn` non-negative
/// rows (`dims`) and each row's entries present with probability
/// `density` (and on the diagonal `j = r mod n`).
fn random_qp_sized(seed: u64, scale: f64, dims: (usize, usize, usize), density: f64) -> RandomQp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (n, ne, nn) = dims;
    let m: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    let mut pt = Vec::new();
    for j in 0..n {
        for i in 0..=j {
            let mut v: f64 = (0..n).map(|r| m[r][i] * m[r][j]).sum();
            if i == j {
                v += 0.1;
            }
            pt.push(Triplet::new(i, j, scale * v));
        }
    }
    let rows = ne + nn + 3;
    let x0: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut at = Vec::new();
    let mut b = vec![0.0; rows];
    for r in 0..rows {
        let mut ax = 0.0;
        for j in 0..n {
            if rng.random_range(0.0..1.0) < density || j == r % n {
                let v = rng.random_range(-1.0..1.0);
                at.push(Triplet::new(r, j, v));
                ax += v * x0[j];
            }
        }
        // b = A x0 + s0 with s0 in the cone (zero on equalities).
        b[r] = ax;
    }
    for r in ne..ne + nn {
        b[r] += rng.random_range(0.0..0.5);
    }
    let s0 = interior(&mut rng, 3);
    for (i, v) in s0.iter().enumerate() {
        b[ne + nn + i] += v;
    }
    RandomQp {
        p: SparseColMat::try_new_from_triplets(n, n, &pt).unwrap(),
        q: (0..n).map(|_| rng.random_range(-2.0..2.0)).collect(),
        a: SparseColMat::try_new_from_triplets(rows, n, &at).unwrap(),
        b,
        cones: vec![Cone::Zero(ne), Cone::Nonneg(nn), Cone::SecondOrder(3)],
    }
}

impl RandomQp {
    fn qp(&self) -> ConicQp<'_> {
        ConicQp {
            p: self.p.as_ref(),
            q: &self.q,
            a: self.a.as_ref(),
            b: &self.b,
            cones: &self.cones,
        }
    }
}

/// Solves `qp` here and by Clarabel: both solved, this one to a KKT
/// residual below `1e-8` of its size, at Clarabel's objective to `1e-7`.
/// Returns both solutions, this one's residual and its size.
fn solve_both(
    ipm: &mut IpmBackend,
    clar: &mut ClarabelBackend,
    qp: &ConicQp<'_>,
    what: &str,
) -> (QpSolution, QpSolution, f64, f64) {
    let (a, c) = (ipm.solve(qp), clar.solve(qp));
    assert_eq!(a.status, QpStatus::Solved, "{what}");
    assert_eq!(c.status, QpStatus::Solved, "{what}");
    let res = kkt(qp, &a.x, &a.z);
    let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
    assert!(res < 1e-8 * size, "{what}: KKT residual {res:e}");
    let (ja, jc) = (objective(qp, &a.x), objective(qp, &c.x));
    assert!(
        (ja - jc).abs() < 1e-7 * (1.0 + jc.abs()),
        "{what}: {ja} vs {jc}"
    );
    (a, c, res, size)
}

/// The KKT residuals of `(x, z)` for `qp`: stationarity, primal
/// (`b - A x` in the cone, equalities exact), dual cone and
/// complementarity.
fn kkt(qp: &ConicQp<'_>, x: &[f64], z: &[f64]) -> f64 {
    let n = x.len();
    let mut r = vec![0.0; n];
    sym_upper_mul(qp.p, x, &mut r);
    for i in 0..n {
        r[i] += qp.q[i];
    }
    let a = qp.a;
    let sym = a.symbolic();
    let mut ax = vec![0.0; qp.b.len()];
    for j in 0..n {
        for k in sym.col_ptr()[j]..sym.col_ptr()[j + 1] {
            let i = sym.row_idx()[k];
            r[j] += a.val()[k] * z[i];
            ax[i] += a.val()[k] * x[j];
        }
    }
    let s: Vec<f64> = (0..qp.b.len()).map(|i| qp.b[i] - ax[i]).collect();
    let mut worst = inf_norm(&r);
    let mut row = 0;
    for c in qp.cones {
        let rr = row..row + c.dim();
        match c {
            Cone::Zero(_) => worst = worst.max(inf_norm(&s[rr.clone()])),
            Cone::Nonneg(_) => {
                for i in rr.clone() {
                    worst = worst.max((-s[i]).max(0.0)).max((-z[i]).max(0.0));
                }
            }
            Cone::SecondOrder(_) => {
                worst = worst
                    .max((-cone_margin(&s[rr.clone()])).max(0.0))
                    .max((-cone_margin(&z[rr.clone()])).max(0.0));
            }
        }
        if !matches!(c, Cone::Zero(_)) {
            let gap: f64 = rr.clone().map(|i| s[i] * z[i]).sum();
            worst = worst.max(gap.abs());
        }
        row += c.dim();
    }
    worst
}

fn objective(qp: &ConicQp<'_>, x: &[f64]) -> f64 {
    let mut px = vec![0.0; x.len()];
    sym_upper_mul(qp.p, x, &mut px);
    (0..x.len())
        .map(|i| 0.5 * px[i] * x[i] + qp.q[i] * x[i])
        .sum()
}

/// A non-finite entry in `P`, in an equality row or in a cone row is
/// refused before factoring (the cone rows enter only the positions the
/// factorisations refresh), cold or warm, and the next subproblem of
/// the pattern, finite again, is solved: each subproblem restores the
/// whole reduced matrix.
#[test]
fn non_finite_entries_are_refused_and_the_next_subproblem_recovers() {
    let mut ipm = IpmBackend {
        settings: IpmSettings {
            fallback: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    let r = random_qp(3, 1.0);
    let ne = match r.cones[0] {
        Cone::Zero(ne) => ne,
        _ => unreachable!("random_qp puts the equalities first"),
    };
    let rows = r.a.symbolic().row_idx().to_vec();
    let eq_entry = rows.iter().position(|&i| i < ne).unwrap();
    let cone_entry = rows.iter().position(|&i| i >= ne).unwrap();
    for (what, in_p, k) in [
        ("P", true, 0),
        ("equality row", false, eq_entry),
        ("cone row", false, cone_entry),
    ] {
        for warm in [false, true] {
            if warm {
                assert_eq!(ipm.solve(&r.qp()).status, QpStatus::Solved, "{what}");
            } else {
                ipm.setup = None;
            }
            let (mut p, mut a) = (r.p.clone(), r.a.clone());
            if in_p {
                p.val_mut()[k] = f64::NAN;
            } else {
                a.val_mut()[k] = f64::INFINITY;
            }
            let bad = ConicQp {
                p: p.as_ref(),
                q: &r.q,
                a: a.as_ref(),
                b: &r.b,
                cones: &r.cones,
            };
            match ipm.solve(&bad).status {
                QpStatus::Failed(why) => assert!(why.contains("non-finite"), "{what}: {why}"),
                other => panic!("{what} (warm {warm}): {other:?}"),
            }
            let good = ipm.solve(&r.qp());
            assert_eq!(good.status, QpStatus::Solved, "{what} (warm {warm})");
            assert!(
                kkt(&r.qp(), &good.x, &good.z) < 1e-8,
                "{what} (warm {warm})"
            );
        }
    }
}

/// Random feasible conic QPs over six orders of magnitude of scale:
/// solved here (no fallback) to KKT residuals below `1e-8`, at the
/// solution Clarabel finds.
#[test]
fn random_qps_match_clarabel() {
    let mut ipm = IpmBackend {
        settings: IpmSettings {
            fallback: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    let mut clar = ClarabelBackend::default();
    for seed in 0..60 {
        let scale = 10f64.powi((seed % 7) as i32 - 3);
        let r = random_qp(seed, scale);
        let qp = r.qp();
        let (a, c, res, size) = solve_both(&mut ipm, &mut clar, &qp, &format!("seed {seed}"));
        // The objective is (0.1 scale)-strongly convex, so two points
        // with KKT residuals r are within about sqrt(r size / (0.1 scale))
        // of the solution.
        let r = res.max(kkt(&qp, &c.x, &c.z));
        let tol_x = 10.0 * (r * size / (0.1 * scale)).sqrt() + 1e-12;
        for i in 0..a.x.len() {
            assert!(
                (a.x[i] - c.x[i]).abs() < tol_x,
                "seed {seed} x[{i}]: {} vs {} (KKT here {res:e}, Clarabel's {:e})",
                a.x[i],
                c.x[i],
                kkt(&qp, &c.x, &c.z)
            );
        }
    }
    assert_eq!(ipm.counts, (60, 0));
}

/// A subproblem with a dense Hessian block (the shape of a 12-state
/// model's stage windows) is factored supernodally, and its solutions,
/// warm and cold, match Clarabel's.
#[test]
fn dense_blocks_are_factored_supernodally_and_match_clarabel() {
    let r = random_qp_sized(11, 1.0, (120, 30, 40), 0.1);
    let mut ipm = IpmBackend {
        settings: IpmSettings {
            fallback: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    let mut clar = ClarabelBackend::default();
    // Cold, then warm from the first solution.
    for shift in [0.0, 0.3] {
        let q: Vec<f64> = r.q.iter().map(|v| v + shift).collect();
        let qp = ConicQp { q: &q, ..r.qp() };
        solve_both(&mut ipm, &mut clar, &qp, &format!("shift {shift}"));
    }
    let setup = ipm.setup.as_ref().expect("the pattern analysis is kept");
    assert!(
        setup.ldl.is_supernodal(),
        "a dense block goes to the supernodal factor"
    );
    // Paper-car-like sparsity stays with the up-looking factor.
    let r = random_qp(3, 1.0);
    ipm.solve(&r.qp());
    assert!(!ipm.setup.as_ref().unwrap().ldl.is_supernodal());
}

/// Cones in any order: the non-negative rows are gathered ahead of the
/// second-order blocks internally, and the answer comes back in the
/// caller's row order (here bit for bit that of the same rows in the
/// usual order).
#[test]
fn cones_in_any_order_give_the_same_solution() {
    for seed in 0..10 {
        let r = random_qp(seed, 1.0);
        // Rows of r: 3 equalities, 5 non-negative, one 3-row cone.
        // Reordered: 2 non-negative, the cone, the equalities, 3 non-negative.
        let order: Vec<usize> = [3, 4, 8, 9, 10, 0, 1, 2, 5, 6, 7].to_vec();
        let mut at = Vec::new();
        let sym = r.a.symbolic();
        let mut new_of = vec![0; order.len()];
        for (new, &old) in order.iter().enumerate() {
            new_of[old] = new;
        }
        for j in 0..r.a.ncols() {
            for k in sym.col_ptr()[j]..sym.col_ptr()[j + 1] {
                at.push(Triplet::new(new_of[sym.row_idx()[k]], j, r.a.val()[k]));
            }
        }
        let mixed = RandomQp {
            p: r.p.clone(),
            q: r.q.clone(),
            a: SparseColMat::try_new_from_triplets(order.len(), r.a.ncols(), &at).unwrap(),
            b: order.iter().map(|&o| r.b[o]).collect(),
            cones: vec![
                Cone::Nonneg(2),
                Cone::SecondOrder(3),
                Cone::Zero(3),
                Cone::Nonneg(3),
            ],
        };
        let a = IpmBackend::default().solve(&r.qp());
        let b = IpmBackend::default().solve(&mixed.qp());
        assert_eq!(a.status, QpStatus::Solved, "seed {seed}");
        assert_eq!(b.status, QpStatus::Solved, "seed {seed}");
        assert_eq!(a.x, b.x, "seed {seed}");
        for (new, &old) in order.iter().enumerate() {
            assert_eq!(a.z[old], b.z[new], "seed {seed} row {old}");
        }
    }
}

/// A NaN anywhere makes the norm NaN, wherever it sits (a max that
/// skipped it let the active-set step's refinement pass a non-finite
/// Newton step as solved).
#[test]
fn inf_norm_propagates_nan() {
    assert_eq!(inf_norm(&[]), 0.0);
    assert_eq!(inf_norm(&[1.0, -3.0, 2.0]), 3.0);
    assert_eq!(inf_norm(&[f64::NEG_INFINITY, 1.0]), f64::INFINITY);
    for v in [
        [f64::NAN, 1.0, 5.0],
        [1.0, f64::NAN, 5.0],
        [1.0, 5.0, f64::NAN],
    ] {
        assert!(inf_norm(&v).is_nan(), "{v:?}");
    }
}

/// `upper_csc` is the pattern of the pairs sorted by (column, row)
/// without duplicates, whatever their order and repetitions.
#[test]
fn upper_csc_matches_the_sorted_pairs() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for n in [1usize, 2, 7, 40] {
        let mut pairs: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
        for _ in 0..5 * n {
            let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
            pairs.push((a.min(b), a.max(b)));
        }
        let (cp, ri) = upper_csc(n, &pairs);
        let mut sorted = pairs.clone();
        sorted.sort_unstable_by_key(|&(i, j)| (j, i));
        sorted.dedup();
        assert_eq!(ri, sorted.iter().map(|p| p.0).collect::<Vec<_>>());
        for j in 0..n {
            let count = sorted.iter().filter(|p| p.1 == j).count();
            assert_eq!(cp[j + 1] - cp[j], count, "column {j}");
        }
        assert_eq!(cp[0], 0);
    }
}

/// The second subproblem of one pattern reuses the first's analysis and
/// still solves its own values.
#[test]
fn reuses_the_pattern_analysis() {
    let mut ipm = IpmBackend::default();
    let r1 = random_qp(7, 1.0);
    let mut r2 = random_qp(7, 1.0);
    r2.q.iter_mut().for_each(|v| *v = -*v);
    let s1 = ipm.solve(&r1.qp());
    assert!(ipm.setup.is_some());
    let s2 = ipm.solve(&r2.qp());
    let c2 = ClarabelBackend::default().solve(&r2.qp());
    assert_eq!(
        (s1.status, s2.status.clone()),
        (QpStatus::Solved, QpStatus::Solved)
    );
    assert!(s1.x != s2.x);
    for i in 0..s2.x.len() {
        assert!((s2.x[i] - c2.x[i]).abs() < 1e-6);
    }
    assert_eq!(ipm.counts, (2, 0));
}

/// A sequence of nearby subproblems (as the SQP makes): warm starts give
/// the cold starts' solutions in fewer interior-point iterations.
#[test]
fn warm_starts_solve_nearby_subproblems_in_fewer_iterations() {
    let base = random_qp(11, 1.0);
    let mut warm = IpmBackend::default();
    let mut cold = IpmBackend {
        settings: IpmSettings {
            warm_start: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    for step in 0..12 {
        let mut r = random_qp(11, 1.0);
        let f = 1.0 + 0.02 * step as f64;
        r.q.iter_mut().zip(&base.q).for_each(|(v, b)| *v = f * b);
        r.b.iter_mut()
            .zip(&base.b)
            .for_each(|(v, b)| *v = b + 0.01 * step as f64);
        let (a, c) = (warm.solve(&r.qp()), cold.solve(&r.qp()));
        assert_eq!(
            (&a.status, &c.status),
            (&QpStatus::Solved, &QpStatus::Solved)
        );
        for i in 0..a.x.len() {
            assert!((a.x[i] - c.x[i]).abs() < 1e-6, "step {step} x[{i}]");
        }
    }
    assert_eq!((warm.counts, cold.counts), ((12, 0), (12, 0)));
    assert_eq!(warm.cold_retries, 0);
    assert!(
        warm.iterations < cold.iterations,
        "warm {} vs cold {}",
        warm.iterations,
        cold.iterations
    );
}

/// A sequence of nearby subproblems, as the SQP makes, with the
/// active-set step on and off: the same solutions (each to KKT
/// residuals below `1e-8`), most of them after the first found by the
/// step, among them some with the cone on its boundary.
#[test]
fn the_active_set_step_solves_nearby_subproblems() {
    let mut on = IpmBackend {
        settings: IpmSettings {
            fallback: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    let mut off = IpmBackend {
        settings: IpmSettings {
            fallback: false,
            active_set: false,
            ..IpmSettings::default()
        },
        ..IpmBackend::default()
    };
    let mut cone_hits = 0;
    for seed in [11u64, 12, 13, 14] {
        let base = random_qp(seed, 1.0);
        on.setup = None;
        let hits0 = on.active_set.0;
        for step in 0..10 {
            let mut r = random_qp(seed, 1.0);
            let f = 1.0 + 0.01 * step as f64;
            r.q.iter_mut().zip(&base.q).for_each(|(v, b)| *v = f * b);
            r.b.iter_mut()
                .zip(&base.b)
                .for_each(|(v, b)| *v = b + 0.002 * step as f64);
            let before = on.active_set.0;
            let (a, c) = (on.solve(&r.qp()), off.solve(&r.qp()));
            assert_eq!(
                (&a.status, &c.status),
                (&QpStatus::Solved, &QpStatus::Solved),
                "seed {seed} step {step}"
            );
            let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
            let res = kkt(&r.qp(), &a.x, &a.z);
            assert!(res < 1e-8 * size, "seed {seed} step {step}: KKT {res:e}");
            // As in `random_qps_match_clarabel`: within the distance
            // the two KKT residuals allow.
            let r = res.max(kkt(&r.qp(), &c.x, &c.z));
            let tol_x = 10.0 * (r * size / 0.1).sqrt() + 1e-12;
            for i in 0..a.x.len() {
                assert!(
                    (a.x[i] - c.x[i]).abs() < tol_x,
                    "seed {seed} step {step} x[{i}]: {} vs {}",
                    a.x[i],
                    c.x[i]
                );
            }
            let cone_z = &a.z[a.z.len() - 3..];
            if on.active_set.0 > before && cone_z[0] > 1e-6 {
                cone_hits += 1;
            }
        }
        assert!(
            on.active_set.0 - hits0 >= 5,
            "seed {seed}: {} of 9 by the active-set step",
            on.active_set.0 - hits0
        );
    }
    assert!(cone_hits > 0, "no active-set step with the cone active");
    assert_eq!(off.active_set, (0, 0));
    assert!(on.iterations < off.iterations);
}

/// Where the active set changes (the cost reversed), the step's
/// updates or the interior point find the new one: the solution is
/// the cold start's. The factorisation count is the work done.
#[test]
fn a_changed_active_set_still_gives_the_solution() {
    for seed in 0..20 {
        let r1 = random_qp(seed, 1.0);
        let mut r2 = random_qp(seed, 1.0);
        r2.q.iter_mut().for_each(|v| *v = -*v);
        let mut ipm = IpmBackend {
            settings: IpmSettings {
                fallback: false,
                ..IpmSettings::default()
            },
            ..IpmBackend::default()
        };
        let first = ipm.solve(&r1.qp());
        assert_eq!(first.status, QpStatus::Solved);
        // A cold start: one factorisation for the starting point, one per
        // iteration.
        assert_eq!(ipm.factorizations, u64::from(first.iterations) + 1);
        let a = ipm.solve(&r2.qp());
        let added = ipm.factorizations - u64::from(first.iterations) - 1;
        if ipm.active_set.0 == 1 {
            // Solved by the step: its Newton iterations are all the work.
            assert_eq!(added, u64::from(a.iterations), "seed {seed}");
        } else {
            // The step's failed attempt, then the interior point.
            assert!(added >= u64::from(a.iterations), "seed {seed}");
        }
        let c = ClarabelBackend::default().solve(&r2.qp());
        assert_eq!(a.status, QpStatus::Solved, "seed {seed}");
        let size = 1.0 + inf_norm(&a.z) + inf_norm(&a.x);
        assert!(kkt(&r2.qp(), &a.x, &a.z) < 1e-8 * size, "seed {seed}");
        let (ja, jc) = (objective(&r2.qp(), &a.x), objective(&r2.qp(), &c.x));
        assert!(
            (ja - jc).abs() < 1e-7 * (1.0 + jc.abs()),
            "seed {seed}: {ja} vs {jc}"
        );
        assert_eq!(ipm.active_set.0 + ipm.active_set.1, 1, "seed {seed}");
    }
}

/// Bad settings are an error that names the field, at construction and
/// (the fields being public) at every solve.
#[test]
fn bad_settings_are_rejected() {
    for (set, field) in [
        (
            IpmSettings {
                max_iter: 0,
                ..IpmSettings::default()
            },
            "ipm.max_iter",
        ),
        (
            IpmSettings {
                tol_feas: -1.0,
                ..IpmSettings::default()
            },
            "ipm.tol_feas",
        ),
        (
            IpmSettings {
                tol_gap: f64::NAN,
                ..IpmSettings::default()
            },
            "ipm.tol_gap",
        ),
        (
            IpmSettings {
                regularization: 0.0,
                ..IpmSettings::default()
            },
            "ipm.regularization",
        ),
        (
            IpmSettings {
                warm_margin: f64::INFINITY,
                ..IpmSettings::default()
            },
            "ipm.warm_margin",
        ),
        (
            IpmSettings {
                refinement_ratio: 2.0,
                ..IpmSettings::default()
            },
            "ipm.refinement_ratio",
        ),
    ] {
        let err = IpmBackend::with_settings(set.clone())
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{err}");
        let mut b = IpmBackend {
            settings: set,
            ..IpmBackend::default()
        };
        let r = random_qp(3, 1.0);
        match b.solve(&r.qp()).status {
            QpStatus::Failed(why) => assert!(why.contains(field), "{why}"),
            other => panic!("{field}: {other:?}"),
        }
    }
    assert!(IpmBackend::with_settings(IpmSettings::default()).is_ok());
}

/// An infeasible subproblem is not solved here: with the fallback,
/// Clarabel says it is infeasible; without, the status says why.
#[test]
fn infeasible_subproblems_go_to_the_fallback() {
    // x >= 1 and x <= -1.
    let p = SparseColMat::try_new_from_triplets(1, 1, &[Triplet::new(0, 0, 1.0)]).unwrap();
    let a = SparseColMat::try_new_from_triplets(
        2,
        1,
        &[Triplet::new(0, 0, -1.0), Triplet::new(1, 0, 1.0)],
    )
    .unwrap();
    let (q, b, cones) = (vec![0.0], vec![-1.0, -1.0], vec![Cone::Nonneg(2)]);
    let qp = ConicQp {
        p: p.as_ref(),
        q: &q,
        a: a.as_ref(),
        b: &b,
        cones: &cones,
    };
    let mut ipm = IpmBackend::default();
    assert_eq!(ipm.solve(&qp).status, QpStatus::Infeasible);
    assert_eq!(ipm.counts, (0, 1));
    assert!(ipm.last_fallback.is_some());
    ipm.settings.fallback = false;
    assert!(matches!(ipm.solve(&qp).status, QpStatus::Failed(_)));
}

/// `out = P x` for `P` given by its upper triangle (the tests' reference).
fn sym_upper_mul(p: SparseColMatRef<'_, usize, f64>, x: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|o| *o = 0.0);
    let s = p.symbolic();
    let (cp, ri, v) = (s.col_ptr(), s.row_idx(), p.val());
    for j in 0..p.ncols() {
        for k in cp[j]..cp[j + 1] {
            let i = ri[k];
            out[i] += v[k] * x[j];
            if i != j {
                out[j] += v[k] * x[i];
            }
        }
    }
}
