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
    let start = chunk * CHUNK;
    (var >= start && var < start + CHUNK).then(|| var - start)
}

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

/// Reusable buffers for [`jacobian`]: after the first call with given sizes,
/// further calls allocate nothing.
#[derive(Debug, Default, Clone)]
pub struct JacobianWorkspace {
    x: Vec<Dual1>,
    y: Vec<Dual1>,
}

impl JacobianWorkspace {
    /// An empty workspace; it grows to the sizes it is used with.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Value and Jacobian (`n_out x n_in`) of a [`VectorFunction`] at `x`, by
/// [`n_chunks`]`(n_in)` chunked dual passes.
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
    ws.x.resize(n, Dual1::from_re(0.0));
    ws.y.resize(m, Dual1::from_re(0.0));
    for c in 0..n_chunks(n) {
        seed_slice(x, 0, c, &mut ws.x);
        f.eval(&ws.x, &mut ws.y);
        for i in 0..m {
            value[i] = ws.y[i].re;
            let start = c * CHUNK;
            let end = (start + CHUNK).min(n);
            match &ws.y[i].eps.0 {
                Some(e) => (start..end).for_each(|var| jac[(i, var)] = e[var - start]),
                None => (start..end).for_each(|var| jac[(i, var)] = 0.0),
            }
        }
    }
}
