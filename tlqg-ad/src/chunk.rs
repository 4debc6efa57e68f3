//! First-order vector-mode forward differentiation in fixed-size chunks.

use crate::Scalar;
use nalgebra::{DMatrix, SMatrix, SVector};
use num_dual::DualSVec;

/// Number of directions one first-order dual pass carries (the chunk width).
///
/// A function of `n` inputs is differentiated in [`n_chunks`]`(n)` passes;
/// for `n <= CHUNK` that is a single pass.
pub const CHUNK: usize = 8;

/// The first-order chunk dual: a value and [`CHUNK`] directional derivatives,
/// stored inline (no heap allocation).
pub type Dual1 = DualSVec<f64, CHUNK>;

/// Number of passes needed for `n` input variables.
#[inline]
pub fn n_chunks(n: usize) -> usize {
    n.div_ceil(CHUNK).max(1)
}

/// The lane of global variable `var` in chunk `chunk`, if that chunk carries it.
#[inline]
pub fn lane_of(var: usize, chunk: usize) -> Option<usize> {
    lane_in::<CHUNK>(var, chunk * CHUNK)
}

/// The lane of `var` in a pass of `L` directions starting at variable `start`.
#[inline]
pub(crate) fn lane_in<const L: usize>(var: usize, start: usize) -> Option<usize> {
    (var >= start && var < start + L).then(|| var - start)
}

/// `$f(args.., &mut $ws.lL)` with `L = lanes_per_pass($n)`: the workspaces
/// hold one buffer set per lane width `l1..l8`, and each width has its own
/// monomorphised pass engine.
macro_rules! by_lanes {
    ($n:expr, $ws:expr, $f:ident($($a:expr),*)) => {
        match $crate::chunk::lanes_per_pass($n) {
            1 => $f($($a,)* &mut $ws.l1),
            2 => $f($($a,)* &mut $ws.l2),
            3 => $f($($a,)* &mut $ws.l3),
            4 => $f($($a,)* &mut $ws.l4),
            5 => $f($($a,)* &mut $ws.l5),
            6 => $f($($a,)* &mut $ws.l6),
            7 => $f($($a,)* &mut $ws.l7),
            _ => $f($($a,)* &mut $ws.l8),
        }
    };
}
pub(crate) use by_lanes;

#[inline]
fn seed_one(v: f64, var: usize, chunk: usize) -> Dual1 {
    let d = Dual1::from_re(v);
    match lane_of(var, chunk) {
        Some(l) => d.derivative(l),
        None => d,
    }
}

/// Seeds a fixed-size block whose first entry is global variable `offset`,
/// for the pass over chunk `chunk`.
#[inline]
pub fn seed_block<const N: usize>(
    x: &SVector<f64, N>,
    offset: usize,
    chunk: usize,
) -> SVector<Dual1, N> {
    SVector::from_fn(|i, _| seed_one(x[i], offset + i, chunk))
}

/// Seeds a slice whose first entry is global variable `offset` into `out`.
///
/// # Panics
/// If `x` and `out` differ in length (a programming error).
#[track_caller]
pub fn seed_slice(x: &[f64], offset: usize, chunk: usize, out: &mut [Dual1]) {
    assert_eq!(x.len(), out.len(), "seed_slice: length mismatch");
    for (i, (o, &v)) in out.iter_mut().zip(x).enumerate() {
        *o = seed_one(v, offset + i, chunk);
    }
}

/// Writes the derivative lanes of `y` that chunk `chunk` carries into
/// `row[var]` for every variable `var < row.len()` of that chunk.
#[inline]
pub fn write_lanes(y: &Dual1, chunk: usize, row: &mut [f64]) {
    let start = chunk * CHUNK;
    let end = (start + CHUNK).min(row.len());
    match &y.eps.0 {
        Some(e) => {
            for var in start..end {
                row[var] = e[var - start];
            }
        }
        None => row[start..end].iter_mut().for_each(|r| *r = 0.0),
    }
}

/// Value and Jacobians of `f(a, b)` with respect to both argument blocks,
/// from one dual pass over `[a; b]` when `N1 + N2 <= CHUNK` (chunked
/// otherwise). No heap allocation.
pub fn jacobian2<const N1: usize, const N2: usize, const M: usize>(
    f: impl Fn(&SVector<Dual1, N1>, &SVector<Dual1, N2>) -> SVector<Dual1, M>,
    a: &SVector<f64, N1>,
    b: &SVector<f64, N2>,
) -> (SVector<f64, M>, SMatrix<f64, M, N1>, SMatrix<f64, M, N2>) {
    let mut val = SVector::<f64, M>::zeros();
    let mut ja = SMatrix::<f64, M, N1>::zeros();
    let mut jb = SMatrix::<f64, M, N2>::zeros();
    for c in 0..n_chunks(N1 + N2) {
        let ad = seed_block(a, 0, c);
        let bd = seed_block(b, N1, c);
        let y = f(&ad, &bd);
        for i in 0..M {
            val[i] = y[i].re;
            if let Some(e) = &y[i].eps.0 {
                for var in c * CHUNK..((c + 1) * CHUNK).min(N1 + N2) {
                    let d = e[var - c * CHUNK];
                    if var < N1 {
                        ja[(i, var)] = d;
                    } else {
                        jb[(i, var - N1)] = d;
                    }
                }
            }
        }
    }
    (val, ja, jb)
}

/// A vector function `y = f(x)` of run-time size, written once for any
/// [`Scalar`]; the input of the generic engines [`jacobian`],
/// [`second_derivatives`](crate::second_derivatives) and
/// [`hessian_weighted`](crate::hessian_weighted).
pub trait VectorFunction {
    /// Number of inputs.
    fn n_in(&self) -> usize;
    /// Number of outputs.
    fn n_out(&self) -> usize;
    /// Evaluates `f` at `x` (length [`n_in`](Self::n_in)) into `y`
    /// (length [`n_out`](Self::n_out)).
    fn eval<D: Scalar>(&self, x: &[D], y: &mut [D]);
}

/// Input and output buffers of one lane width.
#[derive(Debug, Default, Clone)]
struct Lanes<const L: usize> {
    x: Vec<DualSVec<f64, L>>,
    y: Vec<DualSVec<f64, L>>,
}

/// Reusable buffers for [`jacobian`]: after the first call with given sizes,
/// further calls allocate nothing.
#[derive(Debug, Default, Clone)]
pub struct JacobianWorkspace {
    l1: Lanes<1>,
    l2: Lanes<2>,
    l3: Lanes<3>,
    l4: Lanes<4>,
    l5: Lanes<5>,
    l6: Lanes<6>,
    l7: Lanes<7>,
    l8: Lanes<8>,
}

impl JacobianWorkspace {
    /// An empty workspace; it grows to the sizes it is used with.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Directions per pass of [`jacobian`] for `n` inputs: as few passes as
/// [`n_chunks`] (at most [`CHUNK`] directions each), with the directions
/// spread evenly over them (14 inputs: two passes of 7, not 8 and 6).
#[inline]
pub fn lanes_per_pass(n: usize) -> usize {
    n.div_ceil(n_chunks(n)).max(1)
}

/// Value and Jacobian (`n_out x n_in`) of a [`VectorFunction`] at `x`, by
/// [`n_chunks`]`(n_in)` dual passes of [`lanes_per_pass`]`(n_in)`
/// directions each. Each direction's derivative is computed by the same
/// operations whatever the lane count, so the result does not depend on it.
///
/// # Panics
/// If `x`, `value` or `jac` do not match the function's sizes (a programming
/// error on the Rust side).
#[track_caller]
pub fn jacobian<F: VectorFunction + ?Sized>(
    f: &F,
    x: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    ws: &mut JacobianWorkspace,
) {
    let (n, m) = (f.n_in(), f.n_out());
    assert_eq!(
        x.len(),
        n,
        "jacobian: x has length {} (it should be {n})",
        x.len()
    );
    assert_eq!(
        value.len(),
        m,
        "jacobian: value has length {} (it should be {m})",
        value.len()
    );
    assert_eq!(jac.shape(), (m, n), "jacobian: jac has the wrong shape");
    by_lanes!(n, ws, jacobian_lanes(f, x, value, jac));
}

/// The Jacobian columns of `f` at `x` for the inputs `seeds` only (the
/// other inputs are held at their values), into those columns of `jac`
/// (`n_out x n_in`; the other columns are left as they are), by
/// [`n_chunks`]`(seeds.len())` dual passes of
/// [`lanes_per_pass`]`(seeds.len())` directions. For a function whose
/// derivatives in some inputs are known otherwise (in closed form, or
/// zero), it costs the passes of the others alone. Each column is computed
/// by the same operations as in [`jacobian`] with the same lane count.
///
/// # Panics
/// If `x`, `value` or `jac` do not match the function's sizes, or a seed
/// is not an input (a programming error on the Rust side).
#[track_caller]
pub fn jacobian_seeded<F: VectorFunction + ?Sized>(
    f: &F,
    x: &[f64],
    seeds: &[usize],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    ws: &mut JacobianWorkspace,
) {
    let (n, m) = (f.n_in(), f.n_out());
    assert_eq!(
        x.len(),
        n,
        "jacobian_seeded: x has length {} (it should be {n})",
        x.len()
    );
    assert_eq!(
        value.len(),
        m,
        "jacobian_seeded: value has length {} (it should be {m})",
        value.len()
    );
    assert_eq!(
        jac.shape(),
        (m, n),
        "jacobian_seeded: jac has the wrong shape"
    );
    assert!(
        seeds.iter().all(|&s| s < n),
        "jacobian_seeded: a seed is not an input"
    );
    by_lanes!(seeds.len(), ws, seeded_lanes(f, x, seeds, value, jac));
}

/// [`jacobian_seeded`] in passes of `L` directions.
fn seeded_lanes<F: VectorFunction + ?Sized, const L: usize>(
    f: &F,
    x: &[f64],
    seeds: &[usize],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    buf: &mut Lanes<L>,
) {
    let (n, m) = (x.len(), value.len());
    buf.x.resize(n, DualSVec::from_re(0.0));
    buf.y.resize(m, DualSVec::from_re(0.0));
    for start in (0..seeds.len().max(1)).step_by(L) {
        let end = (start + L).min(seeds.len());
        for (xd, &v) in buf.x.iter_mut().zip(x) {
            *xd = DualSVec::from_re(v);
        }
        for (lane, &var) in seeds[start..end].iter().enumerate() {
            buf.x[var] = DualSVec::from_re(x[var]).derivative(lane);
        }
        f.eval(&buf.x, &mut buf.y);
        for i in 0..m {
            value[i] = buf.y[i].re;
            match &buf.y[i].eps.0 {
                Some(e) => (start..end).for_each(|k| jac[(i, seeds[k])] = e[k - start]),
                None => (start..end).for_each(|k| jac[(i, seeds[k])] = 0.0),
            }
        }
    }
}

/// [`jacobian`] in passes of `L` directions.
fn jacobian_lanes<F: VectorFunction + ?Sized, const L: usize>(
    f: &F,
    x: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    buf: &mut Lanes<L>,
) {
    let (n, m) = (x.len(), value.len());
    buf.x.resize(n, DualSVec::from_re(0.0));
    buf.y.resize(m, DualSVec::from_re(0.0));
    for start in (0..n.max(1)).step_by(L) {
        let end = (start + L).min(n);
        for (var, (xd, &v)) in buf.x.iter_mut().zip(x).enumerate() {
            let d = DualSVec::from_re(v);
            *xd = match lane_in::<L>(var, start) {
                Some(l) => d.derivative(l),
                None => d,
            };
        }
        f.eval(&buf.x, &mut buf.y);
        for i in 0..m {
            value[i] = buf.y[i].re;
            match &buf.y[i].eps.0 {
                Some(e) => (start..end).for_each(|var| jac[(i, var)] = e[var - start]),
                None => (start..end).for_each(|var| jac[(i, var)] = 0.0),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seeded columns equal the full Jacobian's; the others are left
    /// alone.
    #[test]
    fn seeded_columns_equal_the_full_jacobian() {
        struct Mix;
        impl VectorFunction for Mix {
            fn n_in(&self) -> usize {
                11
            }
            fn n_out(&self) -> usize {
                3
            }
            fn eval<D: Scalar>(&self, x: &[D], y: &mut [D]) {
                let s = x.iter().fold(D::from(0.0), |a, &v| a + v);
                y[0] = x[0] * x[10] + s.sin();
                y[1] = x[3].exp() * x[7] - x[2] * x[2];
                y[2] = (x[5] * x[9] + x[1]).cos();
            }
        }
        let x: Vec<f64> = (0..11).map(|i| 0.1 * i as f64 - 0.3).collect();
        let (mut v, mut full) = (vec![0.0; 3], DMatrix::zeros(3, 11));
        let mut ws = JacobianWorkspace::new();
        jacobian(&Mix, &x, &mut v, &mut full, &mut ws);
        let seeds = [0, 2, 3, 7, 9, 10];
        let (mut v2, mut part) = (vec![0.0; 3], DMatrix::from_element(3, 11, f64::NAN));
        jacobian_seeded(&Mix, &x, &seeds, &mut v2, &mut part, &mut ws);
        assert_eq!(v, v2);
        for c in 0..11 {
            for r in 0..3 {
                if seeds.contains(&c) {
                    assert!((part[(r, c)] - full[(r, c)]).abs() <= 1e-15, "({r}, {c})");
                } else {
                    assert!(part[(r, c)].is_nan(), "column {c} was written");
                }
            }
        }
    }

    /// `y_k = sin(x_k) x_{k+1 mod n} + exp(0.1 sum x)` for `k < n`, and
    /// `y_n = sum x_i^2`.
    struct Coupled(usize);

    impl VectorFunction for Coupled {
        fn n_in(&self) -> usize {
            self.0
        }
        fn n_out(&self) -> usize {
            self.0 + 1
        }
        fn eval<D: Scalar>(&self, x: &[D], y: &mut [D]) {
            let n = self.0;
            let mut sum = D::from(0.0);
            let mut sq = D::from(0.0);
            for &v in x {
                sum += v;
                sq += v * v;
            }
            let e = (sum * 0.1).exp();
            for k in 0..n {
                y[k] = x[k].sin() * x[(k + 1) % n] + e;
            }
            y[n] = sq;
        }
    }

    #[test]
    fn passes_are_as_few_as_possible_and_balanced() {
        let cases = [
            (0, 1),
            (1, 1),
            (5, 5),
            (8, 8),
            (9, 5),
            (14, 7),
            (16, 8),
            (17, 6),
            (25, 7),
        ];
        for (n, lanes) in cases {
            assert_eq!(lanes_per_pass(n), lanes, "n = {n}");
            assert_eq!(n.max(1).div_ceil(lanes), n_chunks(n), "n = {n}");
        }
    }

    /// The balanced passes give bit for bit the Jacobian of passes of
    /// eight directions, and both the analytic one, for 0 to 20 inputs.
    #[test]
    fn balanced_passes_equal_eight_lane_passes_and_the_analytic_jacobian() {
        for n in 0..=20usize {
            let f = Coupled(n);
            let x: Vec<f64> = (0..n).map(|i| 0.3 + 0.17 * i as f64).collect();
            let (mut v1, mut j1) = (vec![0.0; n + 1], DMatrix::zeros(n + 1, n));
            let (mut v8, mut j8) = (vec![0.0; n + 1], DMatrix::zeros(n + 1, n));
            let mut ws = JacobianWorkspace::new();
            jacobian(&f, &x, &mut v1, &mut j1, &mut ws);
            jacobian_lanes(&f, &x, &mut v8, &mut j8, &mut Lanes::<8>::default());
            assert_eq!(v1, v8, "n = {n}");
            assert_eq!(j1, j8, "n = {n}");
            let e = (0.1 * x.iter().sum::<f64>()).exp();
            for k in 0..=n {
                for j in 0..n {
                    let want = if k == n {
                        2.0 * x[j]
                    } else {
                        let mut d = 0.1 * e;
                        if j == k {
                            d += x[k].cos() * x[(k + 1) % n];
                        }
                        if j == (k + 1) % n {
                            d += x[k].sin();
                        }
                        d
                    };
                    assert!(
                        (j1[(k, j)] - want).abs() < 1e-12,
                        "n = {n}: ({k}, {j}) {} vs {want}",
                        j1[(k, j)]
                    );
                }
            }
        }
    }
}
