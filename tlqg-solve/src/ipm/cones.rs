//! The cone algebra: the non-negative orthant and the second-order cone,
//! their Jordan products, the Nesterov-Todd scaling `W` and its products,
//! and the largest step inside a cone.

use super::setup::Block;

/// `out = op v`, block by block, each block with its own scaling
/// `(w_bar, eta)`; `op(w_bar, eta, v, out)` is inlined at every use, and
/// the first `no` blocks (the non-negative rows, `w_bar = 1`) take the
/// scalar path `scalar(eta, v)`.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn per_block(
    blocks: &[Block],
    no: usize,
    wbar: &[f64],
    eta: &[f64],
    op: impl Fn(&[f64], f64, &[f64], &mut [f64]),
    scalar: impl Fn(f64, f64) -> f64,
    v: &[f64],
    out: &mut [f64],
) {
    for ((o, &v), &e) in out[..no].iter_mut().zip(&v[..no]).zip(&eta[..no]) {
        *o = scalar(e, v);
    }
    for (b, &e) in blocks[no..].iter().zip(&eta[no..]) {
        let r = b.start..b.start + b.dim;
        op(&wbar[r.clone()], e, &v[r.clone()], &mut out[r]);
    }
}

/// `out = W^-2 v` over all blocks.
pub(super) fn omega_blocks(
    blocks: &[Block],
    no: usize,
    wbar: &[f64],
    eta: &[f64],
    v: &[f64],
    out: &mut [f64],
) {
    per_block(blocks, no, wbar, eta, omega_mul, |e, v| v / (e * e), v, out);
}

/// `out = W^2 v = eta^2 (2 w w^T - J) v`.
pub(super) fn w2_mul(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let wv: f64 = wbar.iter().zip(v).map(|(a, b)| a * b).sum();
    let e2 = eta * eta;
    out[0] = e2 * (2.0 * wbar[0] * wv - v[0]);
    for i in 1..v.len() {
        out[i] = e2 * (2.0 * wbar[i] * wv + v[i]);
    }
}

/// `v_0 - |v_1|` (for one row, `v_0`): positive inside the cone.
pub(super) fn cone_margin(v: &[f64]) -> f64 {
    v[0] - v[1..].iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// The Jordan product `u o v = (u^T v, u_0 v_1 + v_0 u_1)`.
pub(super) fn jordan_mul(u: &[f64], v: &[f64], out: &mut [f64]) {
    out[0] = u.iter().zip(v).map(|(a, b)| a * b).sum();
    for i in 1..u.len() {
        out[i] = u[0] * v[i] + v[0] * u[i];
    }
}

/// Solves `lambda o u = d` for `u` (the inverse of the arrow matrix).
pub(super) fn jordan_div(lam: &[f64], d: &[f64], out: &mut [f64]) {
    let l0 = lam[0];
    let l1d1: f64 = lam[1..].iter().zip(&d[1..]).map(|(a, b)| a * b).sum();
    let det = l0 * l0 - lam[1..].iter().map(|a| a * a).sum::<f64>();
    out[0] = (l0 * d[0] - l1d1) / det;
    for i in 1..lam.len() {
        out[i] = (-lam[i] * d[0] + (det / l0) * d[i] + lam[i] * l1d1 / l0) / det;
    }
}

/// Nesterov-Todd scaling point of `(s, z)`: writes the normalised `w_bar`
/// (`w_bar^T J w_bar = 1`) and returns `eta`, so that
/// `W = eta [w0, w1^T; w1, I + w1 w1^T / (1 + w0)]` has `W z = W^-1 s`.
/// `None` if either is not strictly inside the cone.
pub(super) fn nt_scaling(s: &[f64], z: &[f64], wbar: &mut [f64]) -> Option<f64> {
    let jdot = |v: &[f64]| v[0] * v[0] - v[1..].iter().map(|a| a * a).sum::<f64>();
    let (ss, zz) = (jdot(s), jdot(z));
    if !(ss > 0.0 && zz > 0.0 && s[0] > 0.0 && z[0] > 0.0) {
        return None;
    }
    let (sn, zn) = (ss.sqrt(), zz.sqrt());
    let dot: f64 = s.iter().zip(z).map(|(a, b)| a * b).sum::<f64>() / (sn * zn);
    let gamma = ((1.0 + dot) / 2.0).sqrt();
    wbar[0] = (s[0] / sn + z[0] / zn) / (2.0 * gamma);
    for i in 1..s.len() {
        wbar[i] = (s[i] / sn - z[i] / zn) / (2.0 * gamma);
    }
    Some((ss / zz).sqrt().sqrt())
}

/// `out = W v`.
pub(super) fn scale_w(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w0 = wbar[0];
    let w1v1: f64 = wbar[1..].iter().zip(&v[1..]).map(|(a, b)| a * b).sum();
    out[0] = eta * (w0 * v[0] + w1v1);
    let c = v[0] + w1v1 / (1.0 + w0);
    for i in 1..v.len() {
        out[i] = eta * (v[i] + c * wbar[i]);
    }
}

/// `out = W^-1 v`.
pub(super) fn scale_winv(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w0 = wbar[0];
    let w1v1: f64 = wbar[1..].iter().zip(&v[1..]).map(|(a, b)| a * b).sum();
    out[0] = (w0 * v[0] - w1v1) / eta;
    let c = -v[0] + w1v1 / (1.0 + w0);
    for i in 1..v.len() {
        out[i] = (v[i] + c * wbar[i]) / eta;
    }
}

/// `out = W^-2 v = eta^-2 (2 J w w^T J - J) v`.
pub(super) fn omega_mul(wbar: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    // (J w)^T v
    let jw_v = wbar[0] * v[0]
        - wbar[1..]
            .iter()
            .zip(&v[1..])
            .map(|(a, b)| a * b)
            .sum::<f64>();
    let e2 = 1.0 / (eta * eta);
    out[0] = e2 * (2.0 * wbar[0] * jw_v - v[0]);
    for i in 1..v.len() {
        out[i] = e2 * (-2.0 * wbar[i] * jw_v + v[i]);
    }
}

/// `W^-2` as a dense row-major `dim x dim` matrix.
pub(super) fn omega(wbar: &[f64], eta: f64, out: &mut [f64]) {
    let d = wbar.len();
    let e2 = 1.0 / (eta * eta);
    for r in 0..d {
        let jr = if r == 0 { wbar[0] } else { -wbar[r] };
        for c in 0..d {
            let jc = if c == 0 { wbar[0] } else { -wbar[c] };
            let j = if r != c {
                0.0
            } else if r == 0 {
                1.0
            } else {
                -1.0
            };
            out[r * d + c] = e2 * (2.0 * jr * jc - j);
        }
    }
}

/// Largest `alpha >= 0` with `v + alpha dv >= 0` (`v > 0`).
pub(super) fn orthant_step(v: f64, dv: f64) -> f64 {
    if dv < 0.0 { -v / dv } else { f64::INFINITY }
}

/// Largest `alpha >= 0` with `v + alpha dv` in the cone (`v` inside it):
/// the first root of `(v + a dv)^T J (v + a dv) = 0`.
pub(super) fn cone_step(v: &[f64], dv: &[f64]) -> f64 {
    let jdot = |a: &[f64], b: &[f64]| {
        a[0] * b[0] - a[1..].iter().zip(&b[1..]).map(|(x, y)| x * y).sum::<f64>()
    };
    if v.len() == 1 {
        return orthant_step(v[0], dv[0]);
    }
    let (a, b, c) = (jdot(dv, dv), jdot(v, dv), jdot(v, v));
    let disc = b * b - a * c;
    if disc < 0.0 {
        return f64::INFINITY;
    }
    let denom = -b + disc.sqrt();
    if denom <= 0.0 {
        // No root ahead: the ray cannot leave the cone without crossing
        // its boundary (or apex), where the quadratic vanishes.
        return f64::INFINITY;
    }
    c / denom
}
