//! The activity-preserving convexification terms: squares of the active
//! linearised inequalities and sphere terms of the active cones, which
//! leave the subproblem's solution unchanged while their constraints stay
//! active, and the shift of the subproblem's duals back to the true ones.

use super::state::Sqp;
use crate::problem::StageConstraints;
use nalgebra::DMatrix;
use tlqg_model::{Cost, Dynamics, Observation};

/// Bound on the curvature scale of the activity-preserving augmentation.
const RHO_CAP: f64 = 1e4;
/// A constraint within this of binding (in its own unit, or relative for
/// the balls) counts as binding.
const NEAR: f64 = 1e-2;

/// A convexifying term added to a subproblem (see `Sqp::augment`). Its
/// entries are `(column, window index in stage t's window, value)`.
#[derive(Clone, Debug)]
pub(crate) enum Aug {
    /// `rho/2 (g + a^T d)^2` for the non-negative row `row`.
    Row {
        row: usize,
        t: usize,
        rho: f64,
        g: f64,
        a: Vec<(usize, usize, f64)>,
    },
    /// `kappa/2 (|v + dv|^2 - r^2)` for the cone starting at `row`.
    Ball {
        row: usize,
        t: usize,
        kappa: f64,
        radius: f64,
        v: Vec<(usize, usize, f64)>,
    },
}

impl Aug {
    /// The first row of the term's constraint.
    pub(super) fn row(&self) -> usize {
        match self {
            Aug::Row { row, .. } | Aug::Ball { row, .. } => *row,
        }
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Sqp<'_, M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
    G: StageConstraints<NX, NU>,
{
    /// Convexifying terms that leave the subproblem's solution unchanged
    /// as long as their constraints stay active: for every active linearised
    /// inequality `g + a^T d <= 0`, the square `rho/2 (g + a^T d)^2` (zero,
    /// with zero gradient, while active); for every active ball
    /// `|v + dv| <= r` with cone dual `z0`, `kappa/2 (|v + dv|^2 - r^2)` with
    /// `kappa = 0.9 z0 / r` (zero on the sphere, its gradient normal to it,
    /// so only the cone's dual moves). Active: a positive multiplier and
    /// (nearly) binding at the iterate.
    pub(crate) fn augmentation(&self, windows: &[DMatrix<f64>]) -> Vec<Aug> {
        let mut augs = Vec::new();
        for t in 1..=self.lay.k {
            // Above the stage's curvature, but bounded: a weight of the
            // covariance Hessians' size (1e6 at eps = 0.01) makes the
            // subproblem so ill-conditioned that its multipliers no longer
            // certify the KKT conditions (measured: eps 1e-3 and 1e-2 stalled
            // uncapped, converge capped).
            // (Computed at the stage's first active row only: the scan of
            // the window is the costly part of this loop.)
            let mut rho_cell = None;
            let mut rho = || {
                *rho_cell.get_or_insert_with(|| 10.0 * (1.0 + windows[t - 1].amax()).min(RHO_CAP))
            };
            self.row_augmentation(t, &mut rho, &mut augs);
            self.control_ball_augmentation(t, &mut augs);
        }
        self.goal_augmentation(&mut augs);
        augs.retain(|g| !self.skip_aug.contains(&g.row()));
        augs
    }

    /// Whether a constraint with multiplier `z` counts as active.
    fn is_active(&self, z: f64) -> bool {
        z > 1e-10 * self.penalty.max(1.0)
    }

    /// Stage `t`'s square terms, in row order: the keep-out rows, the user
    /// constraints, the state and the control bounds (`rho()` gives the
    /// stage's weight).
    fn row_augmentation(&self, t: usize, rho: &mut impl FnMut() -> f64, augs: &mut Vec<Aug>) {
        let l = &self.lay;
        let c = &self.stages[t - 1];
        let xo = NX + l.m + NU; // window offset of x_t
        let uo = NX + l.m; // window offset of u_{t-1}
        let mut push = |row: usize, g: f64, a: &dyn Fn() -> Vec<(usize, usize, f64)>| {
            if self.is_active(self.y[row]) && g >= -NEAR {
                augs.push(Aug::Row {
                    row,
                    t,
                    rho: rho(),
                    g,
                    a: a(),
                });
            }
        };
        for j in 0..l.nk {
            push(l.keep_row(t, j), c.oval[1 + j], &|| {
                (0..NX)
                    .map(|i| (l.col_x(t) + i, xo + i, c.ojac[(1 + j, i)]))
                    .collect()
            });
        }
        for i in 0..l.ng {
            let r = 1 + l.nk + i;
            // v = [x_t, P_t, u_{t-1}]; user constraints use x_t and u_{t-1}.
            push(l.user_row(t, i), c.oval[r], &|| {
                (0..NX)
                    .map(|j| (l.col_x(t) + j, xo + j, c.ojac[(r, j)]))
                    .chain((0..NU).map(|j| (l.col_u(t) + j, uo + j, c.ojac[(r, NX + l.m + j)])))
                    .collect()
            });
        }
        for (idx, &(i, upper, bound)) in l.bx.iter().enumerate() {
            let (g, s) = if upper {
                (self.it.x[t][i] - bound, 1.0)
            } else {
                (bound - self.it.x[t][i], -1.0)
            };
            push(l.bx_row(t, idx), g, &|| vec![(l.col_x(t) + i, xo + i, s)]);
        }
        for (idx, &(i, upper, bound)) in l.bu.iter().enumerate() {
            let u = self.it.u[t - 1][i];
            let (g, s) = if upper {
                (u - bound, 1.0)
            } else {
                (bound - u, -1.0)
            };
            push(l.bu_row(t, idx), g, &|| vec![(l.col_u(t) + i, uo + i, s)]);
        }
    }

    /// Stage `t`'s control ball, if active.
    fn control_ball_augmentation(&self, t: usize, augs: &mut Vec<Aug>) {
        let l = &self.lay;
        let uo = NX + l.m;
        if let (true, Some(r)) = (l.has_ctrl, self.prob.control_radius) {
            let z0 = self.y[l.ctrl_row(t)];
            if self.is_active(z0) && self.it.u[t - 1].norm() >= r * (1.0 - NEAR) {
                let v = (0..NU)
                    .map(|i| (l.col_u(t) + i, uo + i, self.it.u[t - 1][i]))
                    .collect();
                augs.push(Aug::Ball {
                    row: l.ctrl_row(t),
                    t,
                    kappa: 0.9 * z0 / r,
                    radius: r,
                    v,
                });
            }
        }
    }

    /// The goal ball, if active.
    fn goal_augmentation(&self, augs: &mut Vec<Aug>) {
        let l = &self.lay;
        let xo = NX + l.m + NU;
        if let Some(g) = &self.prob.goal {
            let z0 = self.y[l.goal_row()];
            let k = l.k;
            if self.is_active(z0)
                && (self.it.x[k] - g.center).norm() >= g.planned_radius() * (1.0 - NEAR)
            {
                let v = (0..NX)
                    .map(|i| (l.col_x(k) + i, xo + i, self.it.x[k][i] - g.center[i]))
                    .collect();
                augs.push(Aug::Ball {
                    row: l.goal_row(),
                    t: k,
                    kappa: 0.9 * z0 / g.planned_radius(),
                    radius: g.planned_radius(),
                    v,
                });
            }
        }
    }

    /// Adds the terms' curvature to the windows; returns their linear part.
    pub(crate) fn apply_augmentation(
        &self,
        augs: &[Aug],
        windows: &mut [DMatrix<f64>],
    ) -> Vec<f64> {
        let mut lin = vec![0.0; self.lay.n];
        for aug in augs {
            match aug {
                Aug::Row { t, rho, g, a, .. } => {
                    let hw = &mut windows[t - 1];
                    for &(ci, wi, vi) in a {
                        for &(_, wj, vj) in a {
                            hw[(wi, wj)] += rho * vi * vj;
                        }
                        lin[ci] += rho * g * vi;
                    }
                }
                Aug::Ball { t, kappa, v, .. } => {
                    let hw = &mut windows[t - 1];
                    for &(ci, wi, vi) in v {
                        hw[(wi, wi)] += kappa;
                        lin[ci] += kappa * vi;
                    }
                }
            }
        }
        lin
    }

    /// Whether an augmented constraint is still active at the step `d`.
    pub(super) fn augmentation_holds(d: &[f64], aug: &Aug) -> bool {
        match aug {
            Aug::Row { g, a, .. } => g + a.iter().map(|&(c, _, v)| v * d[c]).sum::<f64>() > -1e-7,
            Aug::Ball { radius, v, .. } => {
                v.iter()
                    .map(|&(c, _, vi)| (vi + d[c]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    > radius - 1e-7
            }
        }
    }

    /// The subproblem's duals belong to the augmented objective; shift
    /// them back to the multipliers of the true one (see [`Sqp::augment`]).
    pub(super) fn unaugment_duals(z: &mut [f64], d: &[f64], augs: &[Aug]) {
        for a in augs {
            match a {
                Aug::Row { row, rho, g, a, .. } => {
                    let lin: f64 = g + a.iter().map(|&(c, _, v)| v * d[c]).sum::<f64>();
                    z[*row] = (z[*row] + rho * lin).max(0.0);
                }
                Aug::Ball {
                    row,
                    kappa,
                    radius,
                    v,
                    ..
                } => {
                    z[*row] += kappa * radius;
                    for (i, &(c, _, vi)) in v.iter().enumerate() {
                        z[row + 1 + i] -= kappa * (vi + d[c]);
                    }
                }
            }
        }
    }
}
