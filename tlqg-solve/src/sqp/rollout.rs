//! Nonlinear rollouts of the covariance recursion and the objective and
//! constraint violation of an iterate.

use super::state::{Iterate, Measures};
use crate::problem::{Problem, StageConstraints};
use crate::transcription::Layout;
use nalgebra::{SMatrix, SVector};
use tlqg_model::{Cost, Dynamics, Observation};

/// Recomputes every covariance from the states and controls.
pub(super) fn rollout_cov<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    it: &mut Iterate<NX, NU>,
) -> Result<(), (usize, String)>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    for t in 1..it.x.len() {
        let (prior, post) = checked_covariance_step(
            &prob.model,
            t,
            &it.x[t - 1],
            &it.u[t - 1],
            &it.p[t - 1],
            &it.x[t],
        )?;
        it.prior[t] = prior;
        it.p[t] = post;
    }
    Ok(())
}

/// One covariance step `(P-_t, P+_t)`, or the step and quantity that is not finite.
#[allow(clippy::type_complexity)]
pub(super) fn checked_covariance_step<M, S, const NX: usize, const NU: usize>(
    model: &tlqg_model::BeliefModel<M, S, NX, NU>,
    t: usize,
    x_prev: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p_prev: &SMatrix<f64, NX, NX>,
    x: &SVector<f64, NX>,
) -> Result<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NX>), (usize, String)>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
{
    if let Some(why) = model.sensor().singularity(x) {
        return Err((t, why));
    }
    let prior = model.predict(x_prev, u, p_prev);
    if !prior.iter().all(|v| v.is_finite()) {
        return Err((t, "prior covariance".into()));
    }
    let (post, (min_s, comp)) = model.update(&prior, x);
    if min_s.is_nan() || min_s <= 0.0 {
        return Err((t, format!("innovation variance of measurement {comp}")));
    }
    if !post.iter().all(|v| v.is_finite()) {
        return Err((t, "posterior covariance".into()));
    }
    Ok((prior, post))
}

/// Objective and violations of an iterate (covariances already rolled out).
pub(crate) fn measure<M, S, C, G, const NX: usize, const NU: usize>(
    prob: &Problem<M, S, C, G, NX, NU>,
    lay: &Layout,
    it: &Iterate<NX, NU>,
) -> Measures
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    let mut j = 0.0;
    let mut viol = 0.0;
    let mut worst = 0.0f64;
    let k = lay.k;
    for t in 1..=k {
        j += prob.cost.stage(t, &it.x[t], &it.p[t], &it.u[t - 1]);
        let f = prob.model.dynamics().step(&it.x[t - 1], &it.u[t - 1]);
        for i in 0..NX {
            let r = (it.x[t][i] - f[i]).abs();
            viol += r;
            worst = worst.max(r);
        }
        for z in &prob.keep_out {
            let (ix, iy) = prob.position.expect("validated");
            let g = z.value([it.x[t][ix], it.x[t][iy]]).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for i in 0..prob.constraints.count() {
            let g = prob.constraints.eval(i, t, &it.x[t], &it.u[t - 1]).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for &(i, upper, bound) in &lay.bx {
            let g = if upper {
                it.x[t][i] - bound
            } else {
                bound - it.x[t][i]
            }
            .max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        for &(i, upper, bound) in &lay.bu {
            let g = if upper {
                it.u[t - 1][i] - bound
            } else {
                bound - it.u[t - 1][i]
            }
            .max(0.0);
            viol += g;
            worst = worst.max(g);
        }
        if let Some(r) = prob.control_radius {
            let g = (it.u[t - 1].norm() - r).max(0.0);
            viol += g;
            worst = worst.max(g);
        }
    }
    j += prob.cost.terminal(&it.x[k], &it.p[k]);
    if let Some(g) = &prob.goal {
        let v = ((it.x[k] - g.center).norm() - g.planned_radius()).max(0.0);
        viol += v;
        worst = worst.max(v);
    }
    Measures {
        objective: j,
        viol,
        primal_inf: worst,
    }
}
