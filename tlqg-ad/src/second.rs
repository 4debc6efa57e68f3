//! Second-order forward differentiation: Hessians and derivatives of Jacobians.

use crate::Scalar;
use crate::chunk::{CHUNK, VectorFunction, by_lanes, lane_in, n_chunks};
use nalgebra::DMatrix;
use num_dual::{Dual2SVec, HyperDualSVec64};

/// Second-order dual for the diagonal chunk blocks of a Hessian: value,
/// [`CHUNK`] first derivatives and their `CHUNK x CHUNK` second derivatives.
pub type Dual2 = Dual2SVec<f64, CHUNK>;

/// Hyper-dual for the off-diagonal chunk blocks of a Hessian: mixed second
/// derivatives between two different chunks of directions.
pub type Hyper = HyperDualSVec64<CHUNK, CHUNK>;

/// A scalar function of run-time size, written once for any [`Scalar`];
/// the input of [`hessian`].
pub trait ScalarFunction {
    /// Number of inputs.
    fn n_in(&self) -> usize;
    /// Evaluates the function at `x`.
    fn eval<D: Scalar>(&self, x: &[D]) -> D;
}

/// Second-order buffers of one lane width.
#[derive(Debug, Default, Clone)]
struct SecondLanes<const L: usize> {
    x2: Vec<Dual2SVec<f64, L>>,
    y2: Vec<Dual2SVec<f64, L>>,
    xh: Vec<HyperDualSVec64<L, L>>,
    yh: Vec<HyperDualSVec64<L, L>>,
}

impl<const L: usize> SecondLanes<L> {
    fn fit(&mut self, n: usize, m: usize) {
        self.x2.resize(n, Dual2SVec::from_re(0.0));
        self.y2.resize(m, Dual2SVec::from_re(0.0));
        self.xh.resize(n, HyperDualSVec64::from_re(0.0));
        self.yh.resize(m, HyperDualSVec64::from_re(0.0));
    }
}

/// Reusable buffers for the second-order engines: after the first call with
/// given sizes, further calls allocate nothing.
#[derive(Debug, Default, Clone)]
pub struct HessianWorkspace {
    l1: SecondLanes<1>,
    l2: SecondLanes<2>,
    l3: SecondLanes<3>,
    l4: SecondLanes<4>,
    l5: SecondLanes<5>,
    l6: SecondLanes<6>,
    l7: SecondLanes<7>,
    l8: SecondLanes<8>,
}

impl HessianWorkspace {
    /// An empty workspace; it grows to the sizes it is used with.
    pub fn new() -> Self {
        Self::default()
    }
}

/// One pass with the directions from `c` (a start index) on the diagonal block.
fn diag_pass<F: VectorFunction + ?Sized, const L: usize>(
    f: &F,
    x: &[f64],
    c: usize,
    ws: &mut SecondLanes<L>,
) {
    for (var, (xd, &v)) in ws.x2.iter_mut().zip(x).enumerate() {
        let d = Dual2SVec::from_re(v);
        *xd = match lane_in::<L>(var, c) {
            Some(l) => d.derivative(l),
            None => d,
        };
    }
    f.eval(&ws.x2, &mut ws.y2);
}

/// One pass with the directions from `a` as first and from `b` as second
/// directions.
fn off_pass<F: VectorFunction + ?Sized, const L: usize>(
    f: &F,
    x: &[f64],
    a: usize,
    b: usize,
    ws: &mut SecondLanes<L>,
) {
    for (var, (xd, &v)) in ws.xh.iter_mut().zip(x).enumerate() {
        let mut d = HyperDualSVec64::from_re(v);
        if let Some(l) = lane_in::<L>(var, a) {
            d = d.derivative1(l);
        }
        if let Some(l) = lane_in::<L>(var, b) {
            d = d.derivative2(l);
        }
        *xd = d;
    }
    f.eval(&ws.xh, &mut ws.yh);
}

/// Writes a diagonal-pass result's first derivatives (directions from `s`)
/// into Jacobian row `row` of `jac`.
fn store_grad<const L: usize>(
    y: &Dual2SVec<f64, L>,
    s: usize,
    n: usize,
    jac: &mut DMatrix<f64>,
    row: usize,
) {
    for j in s..(s + L).min(n) {
        jac[(row, j)] = y.v1.0.as_ref().map_or(0.0, |g| g[j - s]);
    }
}

/// Writes a diagonal-pass result's second derivatives (directions from `s`)
/// into `hess`.
fn store_diag<const L: usize>(y: &Dual2SVec<f64, L>, s: usize, n: usize, hess: &mut DMatrix<f64>) {
    let e = (s + L).min(n);
    for i in s..e {
        for j in s..e {
            hess[(i, j)] = y.v2.0.as_ref().map_or(0.0, |h| h[(i - s, j - s)]);
        }
    }
}

fn store_off<const L: usize>(
    y: &HyperDualSVec64<L, L>,
    sa: usize,
    sb: usize,
    n: usize,
    hess: &mut DMatrix<f64>,
) {
    for i in sa..(sa + L).min(n) {
        for j in sb..(sb + L).min(n) {
            let v = y.eps1eps2.0.as_ref().map_or(0.0, |h| h[(i - sa, j - sb)]);
            hess[(i, j)] = v;
            hess[(j, i)] = v;
        }
    }
}

#[track_caller]
fn check_sizes<F: VectorFunction + ?Sized>(f: &F, x: &[f64], value: &[f64], jac: &DMatrix<f64>) {
    let (n, m) = (f.n_in(), f.n_out());
    assert_eq!(x.len(), n, "x has length {} (it should be {n})", x.len());
    assert_eq!(
        value.len(),
        m,
        "value has length {} (it should be {m})",
        value.len()
    );
    assert_eq!(
        jac.shape(),
        (m, n),
        "jac has shape {:?} (it should be {:?})",
        jac.shape(),
        (m, n)
    );
}

/// Value, Jacobian and per-output Hessians of a [`VectorFunction`]:
/// `hess[i][(j, k)] = d^2 f_i / dx_j dx_k`, which is also the derivative of
/// Jacobian row `i` with respect to `x_k` (for instance `dA/dx`).
///
/// Takes `c (c + 1) / 2` passes for `c = n_chunks(n_in)` chunks.
///
/// # Panics
/// If the buffers do not match the function's sizes.
#[track_caller]
pub fn second_derivatives<F: VectorFunction + ?Sized>(
    f: &F,
    x: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    hess: &mut [DMatrix<f64>],
    ws: &mut HessianWorkspace,
) {
    check_sizes(f, x, value, jac);
    let (n, m) = (f.n_in(), f.n_out());
    assert_eq!(
        hess.len(),
        m,
        "hess has {} matrices (it should be {m})",
        hess.len()
    );
    for h in hess.iter() {
        assert_eq!(h.shape(), (n, n), "every hess[i] must be {n} x {n}");
    }
    let lw = &mut ws.l8;
    lw.fit(n, m);
    let nc = n_chunks(n);
    for c in 0..nc {
        let sc = c * CHUNK;
        diag_pass(f, x, sc, lw);
        for i in 0..m {
            value[i] = lw.y2[i].re;
            store_grad(&lw.y2[i], sc, n, jac, i);
            store_diag(&lw.y2[i], sc, n, &mut hess[i]);
        }
        for b in c + 1..nc {
            off_pass(f, x, sc, b * CHUNK, lw);
            for i in 0..m {
                store_off(&lw.yh[i], sc, b * CHUNK, n, &mut hess[i]);
            }
        }
    }
}

/// Value, Jacobian and the Hessian of the weighted sum `sum_i w_i f_i(x)`
/// (a Lagrangian Hessian when `w` are multipliers), in passes of
/// [`lanes_per_pass`](crate::lanes_per_pass)`(n)` directions (`c (c + 1) / 2` passes for
/// `c = n_chunks(n)` blocks).
///
/// # Panics
/// If the buffers do not match the function's sizes.
#[track_caller]
pub fn hessian_weighted<F: VectorFunction + ?Sized>(
    f: &F,
    x: &[f64],
    w: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    hess: &mut DMatrix<f64>,
    ws: &mut HessianWorkspace,
) {
    check_sizes(f, x, value, jac);
    let (n, m) = (f.n_in(), f.n_out());
    assert_eq!(w.len(), m, "w has length {} (it should be {m})", w.len());
    assert_eq!(hess.shape(), (n, n), "hess must be {n} x {n}");
    by_lanes!(n, ws, weighted_lanes(f, x, w, value, jac, hess));
}

/// [`hessian_weighted`] in passes of `L` directions: one second-order pass
/// per block of directions and one hyper-dual pass per pair of blocks.
fn weighted_lanes<F: VectorFunction + ?Sized, const L: usize>(
    f: &F,
    x: &[f64],
    w: &[f64],
    value: &mut [f64],
    jac: &mut DMatrix<f64>,
    hess: &mut DMatrix<f64>,
    lw: &mut SecondLanes<L>,
) {
    let (n, m) = (x.len(), value.len());
    lw.fit(n, m);
    let nc = n.div_ceil(L).max(1);
    for c in 0..nc {
        let sc = c * L;
        diag_pass(f, x, sc, lw);
        let mut s = Dual2SVec::<f64, L>::from_re(0.0);
        for i in 0..m {
            value[i] = lw.y2[i].re;
            store_grad(&lw.y2[i], sc, n, jac, i);
            s += lw.y2[i] * w[i];
        }
        store_diag(&s, sc, n, hess);
        for b in c + 1..nc {
            off_pass(f, x, sc, b * L, lw);
            let mut s = HyperDualSVec64::<L, L>::from_re(0.0);
            for i in 0..m {
                s += lw.yh[i] * w[i];
            }
            store_off(&s, sc, b * L, n, hess);
        }
    }
}

/// Adapts a [`ScalarFunction`] as a one-output [`VectorFunction`].
struct AsVector<'a, F: ?Sized>(&'a F);

impl<F: ScalarFunction + ?Sized> VectorFunction for AsVector<'_, F> {
    fn n_in(&self) -> usize {
        self.0.n_in()
    }
    fn n_out(&self) -> usize {
        1
    }
    fn eval<D: Scalar>(&self, x: &[D], y: &mut [D]) {
        y[0] = self.0.eval(x);
    }
}

/// Value, gradient and Hessian of a [`ScalarFunction`] at `x`.
///
/// # Panics
/// If `grad` or `hess` do not match `f.n_in()`.
#[track_caller]
pub fn hessian<F: ScalarFunction + ?Sized>(
    f: &F,
    x: &[f64],
    grad: &mut [f64],
    hess: &mut DMatrix<f64>,
    ws: &mut HessianWorkspace,
) -> f64 {
    let n = f.n_in();
    assert_eq!(
        grad.len(),
        n,
        "grad has length {} (it should be {n})",
        grad.len()
    );
    let mut value = [0.0];
    let mut jac = DMatrix::zeros(1, n);
    hessian_weighted(&AsVector(f), x, &[1.0], &mut value, &mut jac, hess, ws);
    grad.iter_mut().zip(jac.iter()).for_each(|(g, j)| *g = *j);
    value[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd::{FdOptions, fd_jacobian};

    /// f_i(x) = x_i * x_{(i+1) % n} * sin(x_{(i+5) % n}) + x_0^3, n = 19 (three chunks).
    struct Poly(usize);
    impl VectorFunction for Poly {
        fn n_in(&self) -> usize {
            self.0
        }
        fn n_out(&self) -> usize {
            3
        }
        fn eval<D: Scalar>(&self, x: &[D], y: &mut [D]) {
            let n = self.0;
            for (i, yi) in y.iter_mut().enumerate() {
                *yi = x[i] * x[(i + 1) % n] * x[(i + 5) % n].sin() + x[0].powi(3);
            }
        }
    }

    fn point(n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| 0.3 + 0.17 * i as f64 - 0.01 * (i * i) as f64)
            .collect()
    }

    #[test]
    fn per_output_hessians_match_fd_of_jacobian_over_three_chunks() {
        let f = Poly(19);
        let x = point(19);
        let mut val = vec![0.0; 3];
        let mut jac = DMatrix::zeros(3, 19);
        let mut hess = vec![DMatrix::zeros(19, 19); 3];
        let mut ws = HessianWorkspace::new();
        second_derivatives(&f, &x, &mut val, &mut jac, &mut hess, &mut ws);
        // Jacobian against the first-order engine.
        let mut val1 = vec![0.0; 3];
        let mut jac1 = DMatrix::zeros(3, 19);
        crate::jacobian(
            &f,
            &x,
            &mut val1,
            &mut jac1,
            &mut crate::JacobianWorkspace::new(),
        );
        assert_eq!(val, val1);
        assert!((&jac - &jac1).amax() < 1e-14);
        // Hessian of output i = finite differences of Jacobian row i.
        for i in 0..3 {
            let fd = fd_jacobian(
                |x, row| {
                    let mut v = vec![0.0; 3];
                    let mut j = DMatrix::zeros(3, 19);
                    crate::jacobian(&f, x, &mut v, &mut j, &mut crate::JacobianWorkspace::new());
                    row.copy_from_slice(j.row(i).transpose().as_slice());
                },
                &x,
                19,
                &FdOptions::default(),
            );
            assert!((&hess[i] - &fd).amax() < 1e-7, "output {i}");
            assert!((&hess[i] - hess[i].transpose()).amax() == 0.0);
        }
        // Known entry: d2 f_0 / dx_0 dx_1 = sin(x_5).
        assert!((hess[0][(0, 1)] - x[5].sin()).abs() < 1e-15);
        assert!((hess[0][(0, 0)] - 6.0 * x[0]).abs() < 1e-14);
    }

    #[test]
    fn weighted_hessian_is_the_weighted_sum() {
        let f = Poly(11);
        let x = point(11);
        let w = [0.5, -2.0, 1.5];
        let (mut val, mut jac) = (vec![0.0; 3], DMatrix::zeros(3, 11));
        let mut hess = vec![DMatrix::zeros(11, 11); 3];
        let mut ws = HessianWorkspace::new();
        second_derivatives(&f, &x, &mut val, &mut jac, &mut hess, &mut ws);
        let mut hw = DMatrix::zeros(11, 11);
        hessian_weighted(&f, &x, &w, &mut val, &mut jac, &mut hw, &mut ws);
        let sum = &hess[0] * w[0] + &hess[1] * w[1] + &hess[2] * w[2];
        assert!((&hw - &sum).amax() < 1e-13);
    }

    /// The balanced passes (`lanes_per_pass`) agree with passes of eight
    /// directions to rounding, for 3 to 20 inputs, and stay exactly
    /// symmetric.
    #[test]
    fn balanced_weighted_hessians_match_eight_lane_passes() {
        let w = [0.5, -2.0, 1.5];
        for n in 3..=20usize {
            let f = Poly(n);
            let x = point(n);
            let (mut v1, mut j1, mut h1) =
                (vec![0.0; 3], DMatrix::zeros(3, n), DMatrix::zeros(n, n));
            let (mut v8, mut j8, mut h8) =
                (vec![0.0; 3], DMatrix::zeros(3, n), DMatrix::zeros(n, n));
            hessian_weighted(
                &f,
                &x,
                &w,
                &mut v1,
                &mut j1,
                &mut h1,
                &mut HessianWorkspace::new(),
            );
            weighted_lanes(
                &f,
                &x,
                &w,
                &mut v8,
                &mut j8,
                &mut h8,
                &mut SecondLanes::<8>::default(),
            );
            assert_eq!(v1, v8, "n = {n}");
            assert_eq!(j1, j8, "n = {n}");
            let scale = 1.0 + h8.amax();
            assert!(
                (&h1 - &h8).amax() < 1e-14 * scale,
                "n = {n}: {}",
                (&h1 - &h8).amax()
            );
            assert_eq!(h1, h1.transpose(), "n = {n}");
        }
    }

    struct Rosen;
    impl ScalarFunction for Rosen {
        fn n_in(&self) -> usize {
            2
        }
        fn eval<D: Scalar>(&self, x: &[D]) -> D {
            let a = D::from(1.0) - x[0];
            let b = x[1] - x[0] * x[0];
            a * a + b * b * 100.0
        }
    }

    #[test]
    fn rosenbrock_hessian_closed_form() {
        let x = [1.3, 0.7];
        let mut g = [0.0; 2];
        let mut h = DMatrix::zeros(2, 2);
        let v = hessian(&Rosen, &x, &mut g, &mut h, &mut HessianWorkspace::new());
        let (x0, x1) = (x[0], x[1]);
        assert!((v - ((1.0 - x0).powi(2) + 100.0 * (x1 - x0 * x0).powi(2))).abs() < 1e-13);
        assert!((g[0] - (-2.0 * (1.0 - x0) - 400.0 * x0 * (x1 - x0 * x0))).abs() < 1e-12);
        assert!((g[1] - 200.0 * (x1 - x0 * x0)).abs() < 1e-12);
        assert!((h[(0, 0)] - (2.0 - 400.0 * x1 + 1200.0 * x0 * x0)).abs() < 1e-11);
        assert!((h[(0, 1)] + 400.0 * x0).abs() < 1e-12);
        assert!((h[(1, 1)] - 200.0).abs() < 1e-12);
    }
}
