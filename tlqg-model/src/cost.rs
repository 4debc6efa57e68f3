//! Stage and terminal costs on (belief, control), the built-in terms and
//! their named, weighted sum.

use crate::error::{ModelError, finite, positive};
use nalgebra::{SMatrix, SVector};
use tlqg_ad::Scalar;

/// A cost on the belief and the control, written once for any scalar type.
///
/// Stage `t = 1..K` sees the nominal state `x_t`, the posterior covariance
/// `P+_t` and the control `u_{t-1}` that led there, as in problem.md's
/// `J = sum_{t=1..K} [tr(P+_t) + u_{t-1}^T W_u u_{t-1}]`; the terminal cost
/// sees `(x_K, P+_K)`.
pub trait Cost<const NX: usize, const NU: usize> {
    /// Cost of stage `t` (1-based).
    fn stage<D: Scalar>(
        &self,
        t: usize,
        x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D;

    /// Terminal cost. Default: zero.
    fn terminal<D: Scalar>(&self, _x: &SVector<D, NX>, _p: &SMatrix<D, NX, NX>) -> D {
        D::from(0.0)
    }

    /// Checks the cost's parameters.
    fn validate(&self) -> Result<(), ModelError> {
        Ok(())
    }

    /// Whether the cost (stage and terminal) is `g_t(x, u) + tr(C_t P)`
    /// with constant `C_t`: affine in the covariance, with no term mixing
    /// `P` with `x` or `u`, so that no second derivative involves `P`. The
    /// solver then takes the cost's Hessian over `x` and `u` only (for 12
    /// states 18 directions instead of 96). Default `false`, always
    /// correct; a problem whose cost declares it falsely is refused when it
    /// is built ([`check::covariance_affine`](crate::check::covariance_affine)
    /// probes the Hessian).
    fn affine_in_covariance(&self) -> bool {
        false
    }
}

/// `tr(P+_t)`: the filter's predicted uncertainty.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceCost;

impl<const NX: usize, const NU: usize> Cost<NX, NU> for TraceCost {
    fn stage<D: Scalar>(
        &self,
        _t: usize,
        _x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        _u: &SVector<D, NU>,
    ) -> D {
        p.trace()
    }
    fn affine_in_covariance(&self) -> bool {
        true
    }
}

/// `u^T W_u u` with a symmetric positive semidefinite `W_u`.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlEffort<const NU: usize> {
    /// The weight `W_u`.
    pub weight: SMatrix<f64, NU, NU>,
}

impl<const NU: usize> ControlEffort<NU> {
    /// A diagonal `W_u`.
    pub fn diagonal(w: [f64; NU]) -> Self {
        Self {
            weight: SMatrix::from_diagonal(&SVector::from(w)),
        }
    }
}

impl<const NX: usize, const NU: usize> Cost<NX, NU> for ControlEffort<NU> {
    fn stage<D: Scalar>(
        &self,
        _t: usize,
        _x: &SVector<D, NX>,
        _p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D {
        let mut s = D::from(0.0);
        for i in 0..NU {
            for j in 0..NU {
                if self.weight[(i, j)] != 0.0 {
                    s += u[i] * u[j] * self.weight[(i, j)];
                }
            }
        }
        s
    }
    fn validate(&self) -> Result<(), ModelError> {
        crate::belief::check_covariance("control weight W_u", &self.weight, false)
    }
    fn affine_in_covariance(&self) -> bool {
        true
    }
}

/// A circular zone in the plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Centre `o`.
    pub center: [f64; 2],
    /// Radius `rho`.
    pub radius: f64,
}

/// A smooth obstacle barrier in the spirit of the paper's obstacle barrier
/// function: `sum_j exp((rho_j^2 - |p - o_j|^2) / (2 rho_j width))`. It is 1
/// on a zone's boundary, grows fast inside, and decays outside like
/// `exp(-distance / width)`; smooth everywhere (it uses squared distances).
#[derive(Clone, Debug, PartialEq)]
pub struct ObstacleBarrier {
    /// The zones.
    pub zones: Vec<Circle>,
    /// Decay length outside a zone (same unit as positions).
    pub width: f64,
    /// State indices of the position `(px, py)`.
    pub position: (usize, usize),
}

impl<const NX: usize, const NU: usize> Cost<NX, NU> for ObstacleBarrier {
    fn stage<D: Scalar>(
        &self,
        _t: usize,
        x: &SVector<D, NX>,
        _p: &SMatrix<D, NX, NX>,
        _u: &SVector<D, NU>,
    ) -> D {
        let mut s = D::from(0.0);
        for z in &self.zones {
            let dx = x[self.position.0] - z.center[0];
            let dy = x[self.position.1] - z.center[1];
            let d2 = dx * dx + dy * dy;
            s += ((-d2 + z.radius * z.radius) / (2.0 * z.radius * self.width)).exp();
        }
        s
    }
    fn validate(&self) -> Result<(), ModelError> {
        positive(|| "barrier width".into(), self.width)?;
        for (j, z) in self.zones.iter().enumerate() {
            finite(|| format!("barrier zone {j} centre x"), z.center[0])?;
            finite(|| format!("barrier zone {j} centre y"), z.center[1])?;
            positive(|| format!("barrier zone {j} radius"), z.radius)?;
        }
        if self.position.0 >= NX || self.position.1 >= NX {
            return Err(ModelError::StateIndex {
                what: "barrier position index".into(),
                index: self.position.0.max(self.position.1),
                nx: NX,
            });
        }
        Ok(())
    }
    fn affine_in_covariance(&self) -> bool {
        true
    }
}

/// The built-in cost terms, as one type so that they can be listed together.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum BuiltinCost<const NU: usize> {
    /// [`TraceCost`].
    Trace(TraceCost),
    /// [`ControlEffort`].
    Effort(ControlEffort<NU>),
    /// [`ObstacleBarrier`].
    Barrier(ObstacleBarrier),
}

impl<const NX: usize, const NU: usize> Cost<NX, NU> for BuiltinCost<NU> {
    fn stage<D: Scalar>(
        &self,
        t: usize,
        x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D {
        match self {
            Self::Trace(c) => Cost::<NX, NU>::stage(c, t, x, p, u),
            Self::Effort(c) => Cost::<NX, NU>::stage(c, t, x, p, u),
            Self::Barrier(c) => Cost::<NX, NU>::stage(c, t, x, p, u),
        }
    }
    fn validate(&self) -> Result<(), ModelError> {
        match self {
            Self::Trace(c) => Cost::<NX, NU>::validate(c),
            Self::Effort(c) => Cost::<NX, NU>::validate(c),
            Self::Barrier(c) => Cost::<NX, NU>::validate(c),
        }
    }
    fn affine_in_covariance(&self) -> bool {
        match self {
            Self::Trace(c) => Cost::<NX, NU>::affine_in_covariance(c),
            Self::Effort(c) => Cost::<NX, NU>::affine_in_covariance(c),
            Self::Barrier(c) => Cost::<NX, NU>::affine_in_covariance(c),
        }
    }
}

/// A named, weighted cost term that can be switched off.
#[derive(Clone, Debug, PartialEq)]
pub struct Term<C> {
    /// Name (unique within a [`CostSum`]).
    pub name: String,
    /// Weight multiplying the term.
    pub weight: f64,
    /// Whether the term counts.
    pub enabled: bool,
    /// The cost.
    pub cost: C,
}

impl<C: Cost<NX, NU>, const NX: usize, const NU: usize> Cost<NX, NU> for Term<C> {
    fn stage<D: Scalar>(
        &self,
        t: usize,
        x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D {
        if self.enabled {
            self.cost.stage(t, x, p, u) * self.weight
        } else {
            D::from(0.0)
        }
    }
    fn terminal<D: Scalar>(&self, x: &SVector<D, NX>, p: &SMatrix<D, NX, NX>) -> D {
        if self.enabled {
            self.cost.terminal(x, p) * self.weight
        } else {
            D::from(0.0)
        }
    }
    fn validate(&self) -> Result<(), ModelError> {
        finite(
            || format!("weight of cost term '{}'", self.name),
            self.weight,
        )?;
        self.cost.validate()
    }
    fn affine_in_covariance(&self) -> bool {
        !self.enabled || self.cost.affine_in_covariance()
    }
}

/// A sum of named, weighted terms of one cost type (use [`BuiltinCost`], an
/// enum of your own, or a tuple `(CostSum<BuiltinCost<NU>>, MyCost)` to mix
/// in your own costs).
#[derive(Clone, Debug, PartialEq)]
pub struct CostSum<C> {
    terms: Vec<Term<C>>,
}

impl<C> Default for CostSum<C> {
    fn default() -> Self {
        Self { terms: Vec::new() }
    }
}

impl<C> CostSum<C> {
    /// No terms.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an enabled term; errors if the name is taken or the weight is not finite.
    pub fn with(mut self, name: &str, weight: f64, cost: C) -> Result<Self, ModelError> {
        self.push(name, weight, cost)?;
        Ok(self)
    }

    /// Adds an enabled term; errors if the name is taken or the weight is not finite.
    pub fn push(&mut self, name: &str, weight: f64, cost: C) -> Result<(), ModelError> {
        finite(|| format!("weight of cost term '{name}'"), weight)?;
        if self.terms.iter().any(|t| t.name == name) {
            return Err(ModelError::OutOfRange {
                what: format!("cost term name '{name}'"),
                value: f64::NAN,
                requirement: "unique",
            });
        }
        self.terms.push(Term {
            name: name.into(),
            weight,
            enabled: true,
            cost,
        });
        Ok(())
    }

    /// The terms in order.
    pub fn terms(&self) -> &[Term<C>] {
        &self.terms
    }

    fn find(&mut self, name: &str) -> Result<&mut Term<C>, ModelError> {
        self.terms
            .iter_mut()
            .find(|t| t.name == name)
            .ok_or_else(|| ModelError::OutOfRange {
                what: format!("cost term '{name}'"),
                value: f64::NAN,
                requirement: "one of the terms added",
            })
    }

    /// Switches a term on or off.
    pub fn set_enabled(&mut self, name: &str, enabled: bool) -> Result<(), ModelError> {
        self.find(name)?.enabled = enabled;
        Ok(())
    }

    /// Changes a term's weight.
    pub fn set_weight(&mut self, name: &str, weight: f64) -> Result<(), ModelError> {
        finite(|| format!("weight of cost term '{name}'"), weight)?;
        self.find(name)?.weight = weight;
        Ok(())
    }
}

impl<const NU: usize> CostSum<BuiltinCost<NU>> {
    /// problem.md's objective: `"trace"` (`tr P+_t`) plus `"effort"`
    /// (`u^T W_u u`), both with weight 1.
    pub fn paper(w_u: SMatrix<f64, NU, NU>) -> Self {
        let mut s = Self::new();
        s.terms.push(Term {
            name: "trace".into(),
            weight: 1.0,
            enabled: true,
            cost: BuiltinCost::Trace(TraceCost),
        });
        s.terms.push(Term {
            name: "effort".into(),
            weight: 1.0,
            enabled: true,
            cost: BuiltinCost::Effort(ControlEffort { weight: w_u }),
        });
        s
    }
}

impl<C: Cost<NX, NU>, const NX: usize, const NU: usize> Cost<NX, NU> for CostSum<C> {
    fn stage<D: Scalar>(
        &self,
        t: usize,
        x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D {
        self.terms
            .iter()
            .fold(D::from(0.0), |acc, term| acc + term.stage(t, x, p, u))
    }
    fn terminal<D: Scalar>(&self, x: &SVector<D, NX>, p: &SMatrix<D, NX, NX>) -> D {
        self.terms
            .iter()
            .fold(D::from(0.0), |acc, term| acc + term.terminal(x, p))
    }
    fn validate(&self) -> Result<(), ModelError> {
        self.terms.iter().try_for_each(|t| t.validate())
    }
    fn affine_in_covariance(&self) -> bool {
        self.terms.iter().all(|t| t.affine_in_covariance())
    }
}

impl<A: Cost<NX, NU>, B: Cost<NX, NU>, const NX: usize, const NU: usize> Cost<NX, NU> for (A, B) {
    fn stage<D: Scalar>(
        &self,
        t: usize,
        x: &SVector<D, NX>,
        p: &SMatrix<D, NX, NX>,
        u: &SVector<D, NU>,
    ) -> D {
        self.0.stage(t, x, p, u) + self.1.stage(t, x, p, u)
    }
    fn terminal<D: Scalar>(&self, x: &SVector<D, NX>, p: &SMatrix<D, NX, NX>) -> D {
        self.0.terminal(x, p) + self.1.terminal(x, p)
    }
    fn validate(&self) -> Result<(), ModelError> {
        self.0.validate()?;
        self.1.validate()
    }
    fn affine_in_covariance(&self) -> bool {
        self.0.affine_in_covariance() && self.1.affine_in_covariance()
    }
}

/// The total cost `sum_{t=1..K} stage(t, x_t, P+_t, u_{t-1}) + terminal(x_K, P+_K)`
/// of a belief trajectory.
pub fn total_cost<C: Cost<NX, NU> + ?Sized, const NX: usize, const NU: usize>(
    cost: &C,
    traj: &crate::BeliefTrajectory<NX, NU>,
) -> f64 {
    let k = traj.horizon();
    let mut j = 0.0;
    for t in 1..=k {
        j += cost.stage(
            t,
            &traj.states[t],
            &traj.posteriors[t],
            &traj.controls[t - 1],
        );
    }
    j + cost.terminal(&traj.states[k], &traj.posteriors[k])
}
