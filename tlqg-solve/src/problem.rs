//! Building Problem 2: model, costs, constraints, horizon and initial belief.

use crate::error::{SolveError, invalid};
use nalgebra::{SMatrix, SVector};
use tlqg_model::{BeliefModel, Cost, Dynamics, Observation, Scalar};

/// The goal ball `|x_K - x_g|_2 <= r_g` (problem.md; on the whole state).
///
/// With a back-off `margin` the planner asks for `|x^p_K - x_g| <= r_g -
/// margin`, so that the nominal plan ends inside the ball rather than on its
/// boundary; execution statistics still count the true ball `r_g`. The
/// default margin is 0 (problem.md's Problem 2).
#[derive(Clone, Debug, PartialEq)]
pub struct GoalBall<const NX: usize> {
    /// Goal state `x_g`.
    pub center: SVector<f64, NX>,
    /// Radius `r_g > 0`.
    pub radius: f64,
    /// Back-off of the planned terminal state, `0 <= margin < r_g`.
    pub margin: f64,
}

impl<const NX: usize> GoalBall<NX> {
    /// The radius the planner enforces, `r_g - margin`.
    pub fn planned_radius(&self) -> f64 {
        self.radius - self.margin
    }
}

/// A circular keep-out zone `|p(x_t) - o|_2 >= rho` for `t = 1..K`, with `p`
/// the model's planar position.
///
/// With a back-off `margin` the planner keeps `rho + margin` away;
/// execution statistics count entries into the true zone `rho`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeepOut {
    /// Centre `o`.
    pub center: [f64; 2],
    /// Radius `rho > 0`.
    pub radius: f64,
    /// Back-off of the planned positions, `>= 0`.
    pub margin: f64,
}

impl KeepOut {
    /// The radius the planner keeps away from, `rho + margin`.
    pub fn planned_radius(&self) -> f64 {
        self.radius + self.margin
    }

    /// The keep-out row's value at the planned position `p`,
    /// `g = rho + margin - |p - o|`: positive inside the planned radius
    /// (the constraint is `g <= 0`).
    pub fn value(&self, p: [f64; 2]) -> f64 {
        self.planned_radius() - (p[0] - self.center[0]).hypot(p[1] - self.center[1])
    }
}

/// Box bounds `lower <= v <= upper` (use infinities for open sides).
#[derive(Clone, Debug, PartialEq)]
pub struct BoxBounds<const N: usize> {
    /// Lower bounds.
    pub lower: SVector<f64, N>,
    /// Upper bounds.
    pub upper: SVector<f64, N>,
}

/// Constraints of the user's own, `g_i(t, x_t, u_{t-1}) <= 0` for every
/// stage `t = 1..K`, written once for any scalar type; the solver
/// linearises them each iteration.
pub trait StageConstraints<const NX: usize, const NU: usize> {
    /// Number of constraints per stage.
    fn count(&self) -> usize;
    /// Value of constraint `i` at stage `t` (feasible when `<= 0`).
    fn eval<D: Scalar>(&self, i: usize, t: usize, x: &SVector<D, NX>, u: &SVector<D, NU>) -> D;
    /// A name for messages.
    fn name(&self, i: usize) -> String {
        format!("user constraint {i}")
    }
}

/// No user constraints.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NoConstraints;

impl<const NX: usize, const NU: usize> StageConstraints<NX, NU> for NoConstraints {
    fn count(&self) -> usize {
        0
    }
    fn eval<D: Scalar>(&self, _i: usize, _t: usize, _x: &SVector<D, NX>, _u: &SVector<D, NU>) -> D {
        D::from(0.0)
    }
}

/// A validated instance of problem.md's Problem 2 (plus the user's costs and
/// constraints). Make one with [`Problem::builder`].
#[derive(Clone, Debug)]
pub struct Problem<M, S, C, G, const NX: usize, const NU: usize> {
    pub(crate) model: BeliefModel<M, S, NX, NU>,
    pub(crate) cost: C,
    pub(crate) constraints: G,
    pub(crate) horizon: usize,
    pub(crate) start: SVector<f64, NX>,
    pub(crate) goal: Option<GoalBall<NX>>,
    pub(crate) control_radius: Option<f64>,
    pub(crate) keep_out: Vec<KeepOut>,
    pub(crate) state_bounds: Option<BoxBounds<NX>>,
    pub(crate) control_bounds: Option<BoxBounds<NU>>,
    pub(crate) position: Option<(usize, usize)>,
}

impl<M, S, C, G, const NX: usize, const NU: usize> Problem<M, S, C, G, NX, NU> {
    /// The belief model.
    pub fn model(&self) -> &BeliefModel<M, S, NX, NU> {
        &self.model
    }
    /// The cost.
    pub fn cost(&self) -> &C {
        &self.cost
    }
    /// The user constraints.
    pub fn constraints(&self) -> &G {
        &self.constraints
    }
    /// Horizon `K`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Initial mean `xbar_0`.
    pub fn start(&self) -> &SVector<f64, NX> {
        &self.start
    }
    /// The goal ball, if any.
    pub fn goal(&self) -> Option<&GoalBall<NX>> {
        self.goal.as_ref()
    }
    /// The control radius `r_u`, if any.
    pub fn control_radius(&self) -> Option<f64> {
        self.control_radius
    }
    /// `u` saturated as an actuator would: scaled onto the control ball,
    /// then clamped to the control bounds.
    pub fn saturate(&self, mut u: SVector<f64, NU>) -> SVector<f64, NU> {
        if let Some(r) = self.control_radius {
            let n = u.norm();
            if n > r {
                u *= r / n;
            }
        }
        if let Some(b) = &self.control_bounds {
            for i in 0..NU {
                u[i] = u[i].clamp(b.lower[i], b.upper[i]);
            }
        }
        u
    }
    /// The keep-out zones.
    pub fn keep_out(&self) -> &[KeepOut] {
        &self.keep_out
    }
    /// State box bounds, if any.
    pub fn state_bounds(&self) -> Option<&BoxBounds<NX>> {
        self.state_bounds.as_ref()
    }
    /// Control box bounds, if any.
    pub fn control_bounds(&self) -> Option<&BoxBounds<NU>> {
        self.control_bounds.as_ref()
    }
    /// State indices of the planar position used by keep-out zones.
    pub fn position_indices(&self) -> Option<(usize, usize)> {
        self.position
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Problem<M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU>,
    S: Observation<NX>,
    C: Cost<NX, NU>,
{
    /// The natural size of each control component, which the solver's
    /// trust region, step measure and restoration proximity are in units
    /// of: within the control ball of radius `r_u`, a vector of length
    /// `r_u` whose components are inversely proportional to the square
    /// root of the first stage cost's curvature in each control at the
    /// start (`u = 0`, `P+_0`). Equal effort weights give `r_u / sqrt(NU)`
    /// in every component; a control weighed a thousand times more than
    /// another (a torque beside a thrust) gets a scale about thirty times
    /// smaller, so that the first steps are of comparable size in every
    /// component. Without a positive curvature in every component the
    /// weights count as equal; with box bounds instead of a ball, half the
    /// box's width; with neither, the same shape at length `sqrt(NU)`.
    pub fn control_scale(&self) -> SVector<f64, NU> {
        // (Equal weights: exactly the scale of the unshaped rule.)
        let shape = self.effort_shape();
        let root = (NU as f64).sqrt();
        SVector::from_fn(
            |i, _| match (self.control_radius, &self.control_bounds, shape) {
                (Some(r), _, Some(rel)) => r * rel[i],
                (Some(r), _, None) => r / root,
                (None, Some(b), _) => {
                    let w = b.upper[i] - b.lower[i];
                    if w.is_finite() { 0.5 * w } else { 1.0 }
                }
                (None, None, Some(rel)) => root * rel[i],
                (None, None, None) => 1.0,
            },
        )
    }

    /// A unit vector with components `1 / sqrt(c_i)`, `c_i` the first stage
    /// cost's second derivative in control `i` at the start, `P+_0` and
    /// `u = 0`; `None` when the `c_i` are all equal, or not all positive
    /// and finite (the weights count as equal).
    fn effort_shape(&self) -> Option<[f64; NU]> {
        use tlqg_ad::num_dual::{Dual2, second_derivative};
        let x: SVector<Dual2<f64>, NX> = self.start.map(Dual2::from);
        let p: SMatrix<Dual2<f64>, NX, NX> = self.model.initial_covariance().map(Dual2::from);
        let mut v = [0.0; NU];
        for (i, vi) in v.iter_mut().enumerate() {
            let (_, _, c) = second_derivative(
                |d| {
                    let u = SVector::<Dual2<f64>, NU>::from_fn(|j, _| {
                        if j == i { d } else { Dual2::from(0.0) }
                    });
                    self.cost.stage(1, &x, &p, &u)
                },
                0.0,
            );
            if !(c.is_finite() && c > 0.0) {
                return None;
            }
            *vi = 1.0 / c.sqrt();
        }
        if v.iter().all(|&a| a == v[0]) {
            return None;
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        Some(v.map(|a| a / norm))
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> Problem<M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU> + Clone,
    S: Observation<NX> + Clone,
    C: Cost<NX, NU> + Clone,
    G: StageConstraints<NX, NU> + Clone,
{
    /// The same problem from another start over another horizon (for
    /// replanning from the current belief), validated again.
    pub fn replan_from(&self, start: SVector<f64, NX>, horizon: usize) -> Result<Self, SolveError> {
        let mut p = self.clone();
        p.start = start;
        p.horizon = horizon;
        p.validate()?;
        Ok(p)
    }

    /// The same problem with another belief model (for instance another
    /// noise scale `eps` or initial covariance), validated again.
    pub fn with_model(&self, model: BeliefModel<M, S, NX, NU>) -> Result<Self, SolveError> {
        let mut p = self.clone();
        p.model = model;
        p.validate()?;
        Ok(p)
    }

    fn validate(&self) -> Result<(), SolveError> {
        if self.horizon == 0 {
            return Err(invalid("horizon", 0, "at least 1"));
        }
        for i in 0..NX {
            if !self.start[i].is_finite() {
                return Err(invalid(format!("start[{i}]"), self.start[i], "finite"));
            }
        }
        self.cost.validate()?;
        tlqg_model::check::covariance_affine(&self.cost, self.horizon)?;
        if let Some(g) = &self.goal {
            for i in 0..NX {
                if !g.center[i].is_finite() {
                    return Err(invalid(format!("goal[{i}]"), g.center[i], "finite"));
                }
            }
            if !(g.radius.is_finite() && g.radius > 0.0) {
                return Err(invalid("goal radius", g.radius, "positive and finite"));
            }
            if !(g.margin.is_finite() && g.margin >= 0.0 && g.margin < g.radius) {
                return Err(invalid(
                    "goal margin",
                    g.margin,
                    format!("finite, at least 0 and below the goal radius {}", g.radius),
                ));
            }
        }
        if let Some(r) = self.control_radius
            && !(r.is_finite() && r > 0.0)
        {
            return Err(invalid("control radius", r, "positive and finite"));
        }
        if !self.keep_out.is_empty() && self.position.is_none() {
            return Err(invalid(
                "keep-out zones",
                "given",
                "used with a model that has a planar position",
            ));
        }
        for (j, z) in self.keep_out.iter().enumerate() {
            for (k, c) in z.center.iter().enumerate() {
                if !c.is_finite() {
                    return Err(invalid(
                        format!("keep-out zone {j} centre[{k}]"),
                        c,
                        "finite",
                    ));
                }
            }
            if !(z.radius.is_finite() && z.radius > 0.0) {
                return Err(invalid(
                    format!("keep-out zone {j} radius"),
                    z.radius,
                    "positive and finite",
                ));
            }
            if !(z.margin.is_finite() && z.margin >= 0.0) {
                return Err(invalid(
                    format!("keep-out zone {j} margin"),
                    z.margin,
                    "finite and at least 0",
                ));
            }
            let (ix, iy) = self.position.expect("checked above");
            let (x, y) = (self.start[ix], self.start[iy]);
            let d = (x - z.center[0]).hypot(y - z.center[1]);
            if d < z.radius {
                return Err(SolveError::StartInKeepOut {
                    zone: j,
                    x,
                    y,
                    cx: z.center[0],
                    cy: z.center[1],
                    radius: z.radius,
                    depth: z.radius - d,
                });
            }
        }
        check_box(
            "state bounds",
            self.state_bounds.as_ref(),
            Some(&self.start),
        )?;
        check_box::<NU>("control bounds", self.control_bounds.as_ref(), None)?;
        // A goal plainly out of reach, for models that know their reach.
        if let (Some(g), Some(r_u), Some((ix, iy))) =
            (&self.goal, self.control_radius, self.position)
            && let Some(reach) = self
                .model
                .dynamics()
                .max_travel(&self.start, self.horizon, r_u)
        {
            let d = (g.center[ix] - self.start[ix]).hypot(g.center[iy] - self.start[iy])
                - g.planned_radius();
            if d > reach {
                return Err(SolveError::GoalOutOfReach {
                    distance: d,
                    reach,
                    shortfall: d - reach,
                    horizon: self.horizon,
                    control_radius: r_u,
                });
            }
        }
        Ok(())
    }
}

fn check_box<const N: usize>(
    what: &str,
    b: Option<&BoxBounds<N>>,
    start: Option<&SVector<f64, N>>,
) -> Result<(), SolveError> {
    let Some(b) = b else { return Ok(()) };
    for i in 0..N {
        if b.lower[i].is_nan() || b.upper[i].is_nan() {
            return Err(invalid(
                format!("{what}[{i}]"),
                "NaN",
                "a number or an infinity",
            ));
        }
        if b.lower[i] > b.upper[i] {
            return Err(invalid(
                format!("{what}[{i}]"),
                format!("[{}, {}]", b.lower[i], b.upper[i]),
                "a non-empty interval",
            ));
        }
        if let Some(s) = start
            && (s[i] < b.lower[i] || s[i] > b.upper[i])
        {
            return Err(invalid(
                format!("start[{i}]"),
                s[i],
                format!("within the {what}"),
            ));
        }
    }
    Ok(())
}

/// Builds a [`Problem`]; [`build`](ProblemBuilder::build) validates it.
///
/// ```
/// use tlqg_solve::Problem;
/// use tlqg_model::{BeliefModel, CostSum, Noise, RangeBearing, Unicycle};
/// use nalgebra::{Matrix2, Vector3};
///
/// let model = BeliefModel::new(
///     Unicycle { dt: 0.1 },
///     RangeBearing::new(vec![[1.2, 0.4], [4.0, 0.6]], 0.01, 0.1),
///     Noise::diagonal(1.0, [0.01; 3], [0.01; 3]),
/// )?;
/// let problem = Problem::builder(model, CostSum::paper(Matrix2::identity() * 0.02))
///     .horizon(40)
///     .start(Vector3::new(2.0, -1.0, 0.0))
///     .goal(Vector3::new(3.0, 1.0, 0.0), 0.1)
///     .control_radius(1.5)
///     .keep_out([2.4, 0.1], 0.4)
///     .build()?;
/// assert_eq!(problem.horizon(), 40);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct ProblemBuilder<M, S, C, G, const NX: usize, const NU: usize> {
    p: Problem<M, S, C, G, NX, NU>,
    start_set: bool,
    /// Back-off of the goal ball, applied when the problem is built.
    goal_margin: f64,
}

impl<M: Dynamics<NX, NU>, S, C, const NX: usize, const NU: usize>
    Problem<M, S, C, NoConstraints, NX, NU>
{
    /// Starts a problem from a belief model and a cost (for problem.md's
    /// objective, `CostSum::paper(W_u)`). Horizon and start are required.
    pub fn builder(
        model: BeliefModel<M, S, NX, NU>,
        cost: C,
    ) -> ProblemBuilder<M, S, C, NoConstraints, NX, NU> {
        let position = model.dynamics().position_indices();
        ProblemBuilder {
            p: Problem {
                model,
                cost,
                constraints: NoConstraints,
                horizon: 0,
                start: SVector::zeros(),
                goal: None,
                control_radius: None,
                keep_out: Vec::new(),
                state_bounds: None,
                control_bounds: None,
                position,
            },
            start_set: false,
            goal_margin: 0.0,
        }
    }
}

impl<M, S, C, G, const NX: usize, const NU: usize> ProblemBuilder<M, S, C, G, NX, NU>
where
    M: Dynamics<NX, NU> + Clone,
    S: Observation<NX> + Clone,
    C: Cost<NX, NU> + Clone,
    G: StageConstraints<NX, NU> + Clone,
{
    /// Horizon `K >= 1`.
    pub fn horizon(mut self, k: usize) -> Self {
        self.p.horizon = k;
        self
    }
    /// Initial mean `xbar_0` (the covariance comes from the model's noise).
    pub fn start(mut self, x0: SVector<f64, NX>) -> Self {
        self.p.start = x0;
        self.start_set = true;
        self
    }
    /// Goal ball `|x_K - x_g| <= r_g`.
    pub fn goal(mut self, center: SVector<f64, NX>, radius: f64) -> Self {
        self.p.goal = Some(GoalBall {
            center,
            radius,
            margin: 0.0,
        });
        self
    }
    /// Back-off of the goal ball (see [`GoalBall`]): the plan ends at least
    /// `margin` inside it.
    pub fn goal_margin(mut self, margin: f64) -> Self {
        self.goal_margin = margin;
        self
    }
    /// Control ball `|u_t| <= r_u` for every `t`.
    pub fn control_radius(mut self, r_u: f64) -> Self {
        self.p.control_radius = Some(r_u);
        self
    }
    /// Adds a circular keep-out zone.
    pub fn keep_out(self, center: [f64; 2], radius: f64) -> Self {
        self.keep_out_with_margin(center, radius, 0.0)
    }
    /// Adds a circular keep-out zone that the plan keeps `margin` away from
    /// (see [`KeepOut`]).
    pub fn keep_out_with_margin(mut self, center: [f64; 2], radius: f64, margin: f64) -> Self {
        self.p.keep_out.push(KeepOut {
            center,
            radius,
            margin,
        });
        self
    }
    /// Box bounds on every state `x_1..x_K`.
    pub fn state_bounds(mut self, lower: SVector<f64, NX>, upper: SVector<f64, NX>) -> Self {
        self.p.state_bounds = Some(BoxBounds { lower, upper });
        self
    }
    /// Box bounds on every control.
    pub fn control_bounds(mut self, lower: SVector<f64, NU>, upper: SVector<f64, NU>) -> Self {
        self.p.control_bounds = Some(BoxBounds { lower, upper });
        self
    }
    /// Overrides the state indices of the planar position used by keep-out zones.
    pub fn position_indices(mut self, ix: usize, iy: usize) -> Self {
        self.p.position = Some((ix, iy));
        self
    }
    /// Replaces the user constraints.
    pub fn constraints<G2: StageConstraints<NX, NU> + Clone>(
        self,
        g: G2,
    ) -> ProblemBuilder<M, S, C, G2, NX, NU> {
        let p = self.p;
        ProblemBuilder {
            p: Problem {
                model: p.model,
                cost: p.cost,
                constraints: g,
                horizon: p.horizon,
                start: p.start,
                goal: p.goal,
                control_radius: p.control_radius,
                keep_out: p.keep_out,
                state_bounds: p.state_bounds,
                control_bounds: p.control_bounds,
                position: p.position,
            },
            start_set: self.start_set,
            goal_margin: self.goal_margin,
        }
    }

    /// Validates everything and returns the problem, or an error naming the
    /// item: a horizon of 0, a missing or non-finite start, a non-positive
    /// radius, a start inside a keep-out zone, a goal out of reach, ...
    pub fn build(mut self) -> Result<Problem<M, S, C, G, NX, NU>, SolveError> {
        if !self.start_set {
            return Err(invalid("start", "missing", "given with .start(x0)"));
        }
        match &mut self.p.goal {
            Some(g) => g.margin = self.goal_margin,
            None if self.goal_margin != 0.0 => {
                return Err(invalid(
                    "goal margin",
                    self.goal_margin,
                    "given with a goal",
                ));
            }
            None => {}
        }
        if let Some((ix, iy)) = self.p.position
            && (ix >= NX || iy >= NX)
        {
            return Err(invalid(
                "position indices",
                format!("({ix}, {iy})"),
                format!("below the state size {NX}"),
            ));
        }
        self.p.validate()?;
        Ok(self.p)
    }
}
