//! Execution: an extended Kalman filter on the true nonlinear model, the
//! closed loop under the T-LQG policy, replanning, and Monte Carlo.

use crate::error::SolveError;
use crate::plan::Plan;
use crate::policy::Policy;
use crate::problem::{Problem, StageConstraints};
use crate::settings::Settings;
use crate::sqp::{InitialGuess, solve_with};
use nalgebra::{SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use tlqg_model::{
    BeliefModel, Cost, Dynamics, ModelError, Noise, Observation, linearize, linearize_sensor,
};

/// Why an execution could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExecError {
    /// A model or noise description is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Replanning failed to build or solve a problem.
    #[error("replanning at step {step}: {source}")]
    Replan {
        /// The step.
        step: usize,
        /// Why.
        source: SolveError,
    },
    /// An input has the wrong size.
    #[error("{what} has length {got} (it should be {expected})")]
    Dimension {
        /// The item.
        what: String,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An input or a state is not finite.
    #[error("{what} is not finite at step {step}")]
    NonFinite {
        /// The quantity.
        what: String,
        /// The step.
        step: usize,
    },
    /// A setting is out of range.
    #[error("{what} is {value} (it must be {requirement})")]
    Invalid {
        /// The setting.
        what: String,
        /// Its value.
        value: String,
        /// The rule.
        requirement: String,
    },
}

/// A Gaussian belief `N(mean, cov)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Belief<const NX: usize> {
    /// Mean.
    pub mean: SVector<f64, NX>,
    /// Covariance (symmetric positive definite).
    pub cov: SMatrix<f64, NX, NX>,
}

/// `(x + x^T) / 2`.
fn sym<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (p + p.transpose()) * 0.5
}

/// Wraps an angle difference to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let w = a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor();
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

/// The extended Kalman filter of a belief model: prediction with `f` and
/// `Q`, update with `h` and `R(x)` linearised at the predicted mean, one
/// measurement component at a time in Joseph form, angle innovations wrapped.
#[derive(Clone, Copy, Debug)]
pub struct Ekf<'a, M, S, const NX: usize, const NU: usize> {
    model: &'a BeliefModel<M, S, NX, NU>,
}

impl<'a, M: Dynamics<NX, NU>, S: Observation<NX>, const NX: usize, const NU: usize>
    Ekf<'a, M, S, NX, NU>
{
    /// The filter of `model`.
    pub fn new(model: &'a BeliefModel<M, S, NX, NU>) -> Self {
        Self { model }
    }

    /// `x^- = f(xhat, u)`, `P^- = A P A^T + Q` with `A` at `(xhat, u)`.
    pub fn predict(
        &self,
        b: &Belief<NX>,
        u: &SVector<f64, NU>,
        step: usize,
    ) -> Result<Belief<NX>, ExecError> {
        let (x, a, _) = linearize(self.model.dynamics(), &b.mean, u);
        let cov = sym(&(a * b.cov * a.transpose() + self.model.process_noise()));
        if !x.iter().chain(cov.iter()).all(|v| v.is_finite()) {
            return Err(ExecError::NonFinite {
                what: "EKF prediction".into(),
                step,
            });
        }
        Ok(Belief { mean: x, cov })
    }

    /// The measurement update with `z` (length `nz`). Where the sensor is
    /// [singular](Observation::singularity) at the estimate (for instance on
    /// a landmark) its linearisation means nothing: the update is skipped
    /// and the prior belief returned.
    pub fn update(&self, b: &Belief<NX>, z: &[f64], step: usize) -> Result<Belief<NX>, ExecError> {
        let sensor = self.model.sensor();
        let nz = sensor.nz();
        if z.len() != nz {
            return Err(ExecError::Dimension {
                what: "measurement".into(),
                expected: nz,
                got: z.len(),
            });
        }
        if sensor.singularity(&b.mean).is_some() {
            return Ok(b.clone());
        }
        let e2 = self.model.noise().eps.powi(2);
        let (h0, hm, var) = linearize_sensor(sensor, &b.mean);
        let mut x = b.mean;
        let mut p = b.cov;
        let eye = SMatrix::<f64, NX, NX>::identity();
        for i in 0..nz {
            let h = SVector::<f64, NX>::from_fn(|j, _| hm[(i, j)]);
            let r = e2 * var[i];
            let mut innov = z[i] - h0[i];
            if sensor.is_angle(i) {
                innov = wrap_angle(innov);
            }
            innov -= h.dot(&(x - b.mean));
            let ph = p * h;
            let s = h.dot(&ph) + r;
            if s.is_nan() || s <= 0.0 {
                return Err(ExecError::NonFinite {
                    what: format!("innovation variance of measurement {i}"),
                    step,
                });
            }
            let k = ph / s;
            x += k * innov;
            let ikh = eye - k * h.transpose();
            p = sym(&(ikh * p * ikh.transpose() + k * k.transpose() * r));
        }
        if !x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            return Err(ExecError::NonFinite {
                what: "EKF update".into(),
                step,
            });
        }
        Ok(Belief { mean: x, cov: p })
    }
}

/// A matrix square root `S` with `S S^T = Q` of a symmetric positive
/// semidefinite `Q` (negative round-off eigenvalues are set to zero).
fn psd_sqrt<const N: usize>(q: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    let d = nalgebra::DMatrix::from_fn(N, N, |i, j| q[(i, j)]);
    let e = d.symmetric_eigen();
    let mut s = SMatrix::<f64, N, N>::zeros();
    for k in 0..N {
        let l = e.eigenvalues[k].max(0.0).sqrt();
        for i in 0..N {
            for j in 0..N {
                s[(i, j)] += e.eigenvectors[(i, k)] * l * e.eigenvectors[(j, k)];
            }
        }
    }
    s
}

fn gaussian<const N: usize>(rng: &mut ChaCha8Rng) -> SVector<f64, N> {
    SVector::from_fn(|_, _| StandardNormal.sample(rng))
}

/// When to replan during execution.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplanRule {
    /// Replan when the Mahalanobis distance of the estimate from the nominal
    /// state, in the metric of the planned posterior covariance `P+_t`,
    /// exceeds this (dimensionless; for example 3).
    pub mahalanobis: f64,
    /// At most this many replans per run.
    pub max_replans: usize,
    /// Solver settings for the replans.
    pub solver: Settings,
}

/// A disturbance added to the true state after a step (fault injection).
#[derive(Clone, Debug, PartialEq)]
pub struct Kick<const NX: usize> {
    /// After which step.
    pub step: usize,
    /// Added to the true state.
    pub delta: SVector<f64, NX>,
}

/// Settings of a closed-loop run.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings<const NX: usize> {
    /// Replanning, if any. Default none.
    pub replan: Option<ReplanRule>,
    /// Kicks to the true state. Default none.
    pub kicks: Vec<Kick<NX>>,
}

impl<const NX: usize> Default for SimSettings<NX> {
    fn default() -> Self {
        Self {
            replan: None,
            kicks: Vec::new(),
        }
    }
}

/// One closed-loop run.
#[derive(Clone, Debug, PartialEq)]
pub struct Run<const NX: usize, const NU: usize> {
    /// True states `x_0 .. x_K`.
    pub true_states: Vec<SVector<f64, NX>>,
    /// EKF beliefs `0 .. K`.
    pub beliefs: Vec<Belief<NX>>,
    /// Applied (saturated) controls.
    pub controls: Vec<SVector<f64, NU>>,
    /// Realised cost `J^pi`: the problem's cost along the EKF beliefs and the
    /// applied controls.
    pub cost: f64,
    /// Steps after which the planner replanned.
    pub replans: Vec<usize>,
    /// Replans that were attempted but not taken: step and reason.
    pub replan_failures: Vec<(usize, String)>,
    /// `|x_K - x_g|` of the true state (NaN without a goal).
    pub terminal_distance: f64,
    /// Whether the true terminal state is in the goal ball.
    pub reached_goal: bool,
    /// Steps at which the true position was inside a keep-out zone.
    pub keep_out_steps: Vec<usize>,
    /// Root-mean-square estimation error `|x_t - xhat_t|` over the run.
    pub rms_error: f64,
    /// Largest distance `|x_t - x^p_t|` of the true state from the original
    /// nominal plan (the tube the large-deviation statement is about).
    pub max_deviation: f64,
}

/// Runs the closed loop once: the true state and the measurements are
/// sampled (seeded, reproducible), the EKF estimates, the policy acts
/// (controls saturated at the control ball and bounds), and the planner
/// replans when the rule says so.
pub fn simulate<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    plan: &Plan<NX, NU>,
    policy: &Policy<NX, NU>,
    settings: &SimSettings<NX>,
    seed: u64,
) -> Result<Run<NX, NU>, ExecError>
where
    M: Dynamics<NX, NU> + Clone,
    S: Observation<NX> + Clone,
    C: Cost<NX, NU> + Clone,
    G: StageConstraints<NX, NU> + Clone,
{
    let k = problem.horizon();
    check_run_inputs(k, plan, policy, settings)?;
    let model = problem.model();
    let ekf = Ekf::new(model);
    let sensor = model.sensor();
    let nz = sensor.nz();
    let e = model.noise().eps;
    let q_sqrt = psd_sqrt(model.process_noise());
    let p0_sqrt = psd_sqrt(model.initial_covariance());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);

    let mut x = problem.start() + p0_sqrt * gaussian::<NX>(&mut rng);
    let mut belief = Belief {
        mean: *problem.start(),
        cov: *model.initial_covariance(),
    };
    let mut run = Run {
        true_states: vec![x],
        beliefs: vec![belief.clone()],
        controls: Vec::with_capacity(k),
        cost: 0.0,
        replans: Vec::new(),
        replan_failures: Vec::new(),
        terminal_distance: f64::NAN,
        reached_goal: false,
        keep_out_steps: Vec::new(),
        rms_error: 0.0,
        max_deviation: 0.0,
    };
    // The plan and policy in force, and the step their index 0 stands for.
    let mut cur_plan = plan.clone();
    let mut cur_policy = policy.clone();
    let mut offset = 0usize;
    let mut z = vec![0.0; nz];
    let mut err2 = (x - belief.mean).norm_squared();
    for t in 0..k {
        let u = problem.saturate(cur_policy.control(t - offset, &belief.mean));
        x = model.dynamics().step(&x, &u) + q_sqrt * gaussian::<NX>(&mut rng);
        for kick in settings.kicks.iter().filter(|kick| kick.step == t + 1) {
            x += kick.delta;
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(ExecError::NonFinite {
                what: "true state".into(),
                step: t + 1,
            });
        }
        let prior = ekf.predict(&belief, &u, t + 1)?;
        for i in 0..nz {
            let sd = e * sensor.noise_var(i, &x).max(0.0).sqrt();
            let n: f64 = StandardNormal.sample(&mut rng);
            z[i] = sensor.measure(i, &x) + sd * n;
        }
        belief = ekf.update(&prior, &z, t + 1)?;
        run.cost += problem
            .cost()
            .stage(t + 1 - offset, &belief.mean, &belief.cov, &u);
        run.controls.push(u);
        run.true_states.push(x);
        run.max_deviation = run.max_deviation.max((x - plan.states[t + 1]).norm());
        run.beliefs.push(belief.clone());
        err2 += (x - belief.mean).norm_squared();
        if let Some((ix, iy)) = problem.position_indices()
            && problem
                .keep_out()
                .iter()
                .any(|zo| (x[ix] - zo.center[0]).hypot(x[iy] - zo.center[1]) < zo.radius)
        {
            run.keep_out_steps.push(t + 1);
        }
        // Replan when the belief strays from the nominal plan.
        if let Some(rule) = &settings.replan
            && t + 1 < k
            && run.replans.len() + run.replan_failures.len() < rule.max_replans
            && strays(&belief, &cur_plan, t + 1 - offset, rule.mahalanobis)
        {
            let weights = (&cur_policy.w_x, &cur_policy.w_u);
            // A replan that cannot be built (the estimate inside a
            // keep-out zone, say) or does not converge leaves the
            // current plan in force; the run records why.
            match replan(
                problem,
                &cur_plan,
                t + 1 - offset,
                &belief,
                rule,
                weights,
                t + 1,
            ) {
                Ok((np, npol)) if np.status.is_converged() => {
                    cur_plan = np;
                    cur_policy = npol;
                    offset = t + 1;
                    run.replans.push(t + 1);
                }
                Ok((np, _)) => run.replan_failures.push((t + 1, np.status.to_string())),
                Err(e) => run.replan_failures.push((t + 1, e.to_string())),
            }
        }
    }
    run.cost += problem.cost().terminal(&belief.mean, &belief.cov);
    if let Some(g) = problem.goal() {
        run.terminal_distance = (x - g.center).norm();
        run.reached_goal = run.terminal_distance <= g.radius;
    }
    run.rms_error = (err2 / (k + 1) as f64).sqrt();
    Ok(run)
}

/// The inputs of a closed-loop run over horizon `k`, checked: the plan's
/// and the policy's lengths and the replanning threshold.
fn check_run_inputs<const NX: usize, const NU: usize>(
    k: usize,
    plan: &Plan<NX, NU>,
    policy: &Policy<NX, NU>,
    settings: &SimSettings<NX>,
) -> Result<(), ExecError> {
    if plan.controls.len() != k || plan.states.len() != k + 1 || plan.covariances.len() != k + 1 {
        return Err(ExecError::Dimension {
            what: "plan controls".into(),
            expected: k,
            got: plan.controls.len(),
        });
    }
    if policy.horizon() != k {
        return Err(ExecError::Dimension {
            what: "policy gains".into(),
            expected: k,
            got: policy.horizon(),
        });
    }
    if let Some(r) = &settings.replan
        && !(r.mahalanobis.is_finite() && r.mahalanobis > 0.0)
    {
        return Err(ExecError::Invalid {
            what: "replan threshold".into(),
            value: r.mahalanobis.to_string(),
            requirement: "positive and finite".into(),
        });
    }
    Ok(())
}

/// Whether the belief's mean lies farther than `threshold` from the
/// plan's state at step `tl`, in the Mahalanobis metric of the plan's
/// covariance there.
fn strays<const NX: usize, const NU: usize>(
    belief: &Belief<NX>,
    plan: &Plan<NX, NU>,
    tl: usize,
    threshold: f64,
) -> bool {
    let dev = belief.mean - plan.states[tl];
    let d2 = plan.covariances[tl]
        .cholesky()
        .map(|c| dev.dot(&c.solve(&dev)))
        .unwrap_or(f64::INFINITY);
    d2 > threshold * threshold
}

/// Replans from `belief` at step `step` over the remaining horizon,
/// warm-started with the rest of the current plan.
fn replan<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    cur: &Plan<NX, NU>,
    tl: usize,
    belief: &Belief<NX>,
    rule: &ReplanRule,
    weights: (&SMatrix<f64, NX, NX>, &SMatrix<f64, NU, NU>),
    step: usize,
) -> Result<(Plan<NX, NU>, Policy<NX, NU>), ExecError>
where
    M: Dynamics<NX, NU> + Clone,
    S: Observation<NX> + Clone,
    C: Cost<NX, NU> + Clone,
    G: StageConstraints<NX, NU> + Clone,
{
    let wrap = |source| ExecError::Replan { step, source };
    let model = problem.model();
    let noise = model.noise();
    let e2 = noise.eps * noise.eps;
    let new_model = BeliefModel::new(
        model.dynamics().clone(),
        model.sensor().clone(),
        Noise {
            eps: noise.eps,
            initial_cov: sym(&(belief.cov / e2)),
            process_cov: noise.process_cov,
        },
    )
    .map_err(|e| wrap(e.into()))?;
    let remaining = cur.controls.len() - tl;
    let sub = problem
        .with_model(new_model)
        .and_then(|p| p.replan_from(belief.mean, remaining))
        .map_err(wrap)?;
    let guess: Vec<SVector<f64, NU>> = cur.controls[tl..].to_vec();
    let plan = solve_with(
        &sub,
        &rule.solver,
        InitialGuess::Controls(&guess),
        &mut (),
        &mut crate::ipm::IpmBackend::default(),
    )
    .map_err(wrap)?;
    let policy = Policy::lqr(
        sub.model().dynamics(),
        &plan.states,
        &plan.controls,
        weights.0,
        weights.1,
    )
    .map_err(wrap)?;
    Ok((plan, policy))
}

/// Settings of a Monte Carlo study.
#[derive(Clone, Debug, PartialEq)]
pub struct McSettings<const NX: usize> {
    /// Number of runs (at least 1).
    pub runs: usize,
    /// Seed; run `i` uses the seed `mix(seed, i)`, so the results do not
    /// depend on the number of threads.
    pub seed: u64,
    /// Settings of every run.
    pub sim: SimSettings<NX>,
}

/// Statistics of a Monte Carlo study.
#[derive(Clone, Debug, PartialEq)]
pub struct McStats {
    /// Number of runs.
    pub runs: usize,
    /// The nominal cost `J^p` (the plan's objective).
    pub nominal_cost: f64,
    /// Realised costs `J^pi`, in run order.
    pub costs: Vec<f64>,
    /// Mean of `J^pi`.
    pub cost_mean: f64,
    /// Standard deviation of `J^pi`.
    pub cost_std: f64,
    /// Mean of `J^pi - J^p`.
    pub error_mean: f64,
    /// Standard deviation of `J^pi - J^p`.
    pub error_std: f64,
    /// Skewness of `J^pi - J^p`.
    pub error_skewness: f64,
    /// Fraction of runs ending in the goal ball.
    pub goal_rate: f64,
    /// Mean terminal distance to the goal.
    pub terminal_distance_mean: f64,
    /// Fraction of runs that entered a keep-out zone.
    pub keep_out_rate: f64,
    /// Mean number of replans per run.
    pub replans_mean: f64,
    /// Mean root-mean-square estimation error.
    pub estimation_error: f64,
    /// Each run's largest deviation from the nominal plan, in run order.
    pub max_deviations: Vec<f64>,
}

impl McStats {
    /// Fraction of runs whose true state left the tube of radius `delta`
    /// around the nominal trajectory.
    pub fn tube_exit_rate(&self, delta: f64) -> f64 {
        self.max_deviations.iter().filter(|&&d| d > delta).count() as f64 / self.runs.max(1) as f64
    }
}

/// One row of the separation experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct SeparationRow {
    /// Noise scale.
    pub eps: f64,
    /// The Monte Carlo statistics at this `eps`.
    pub stats: McStats,
    /// `|mean| / std` of `J^pi - J^p`: should shrink roughly like `eps`.
    pub ratio: f64,
    /// Probability of leaving the tube of radius `delta`.
    pub tube_exit: f64,
    /// `eps^2 ln P(exit)`: should level off as `eps` falls. NaN when no run
    /// left the tube (then `P < 1/N`: see [`SeparationRow::scaled_log_exit_bound`]).
    pub scaled_log_exit: f64,
}

impl SeparationRow {
    /// When no run left the tube, the bound `eps^2 ln P < -eps^2 ln N` that
    /// stands in for [`SeparationRow::scaled_log_exit`]; `None` otherwise.
    pub fn scaled_log_exit_bound(&self) -> Option<f64> {
        (!self.scaled_log_exit.is_finite())
            .then(|| -self.eps * self.eps * (self.stats.runs as f64).ln())
    }
}

/// The paper's claim as an experiment: for each `eps`, plan, wrap the LQR
/// policy around the plan, run the Monte Carlo, and report the first-order
/// cost error and the tube-exit probability.
pub fn separation<M, S, C, G, const NX: usize, const NU: usize>(
    make_problem: impl Fn(f64) -> Result<Problem<M, S, C, G, NX, NU>, SolveError>,
    eps: &[f64],
    weights: (&SMatrix<f64, NX, NX>, &SMatrix<f64, NU, NU>),
    solver: &Settings,
    mc: &McSettings<NX>,
    delta: f64,
) -> Result<Vec<SeparationRow>, ExecError>
where
    M: Dynamics<NX, NU> + Clone + Sync,
    S: Observation<NX> + Clone + Sync,
    C: Cost<NX, NU> + Clone + Sync,
    G: StageConstraints<NX, NU> + Clone + Sync,
{
    let mut rows = Vec::with_capacity(eps.len());
    for &e in eps {
        let wrap = |source| ExecError::Replan { step: 0, source };
        let problem = make_problem(e).map_err(wrap)?;
        let plan = crate::sqp::solve(&problem, solver).map_err(wrap)?;
        let policy = Policy::for_plan(problem.model().dynamics(), &plan, weights.0, weights.1)
            .map_err(wrap)?;
        let stats = monte_carlo(&problem, &plan, &policy, mc)?;
        let ratio = stats.error_mean.abs() / stats.error_std;
        let tube_exit = stats.tube_exit_rate(delta);
        let scaled_log_exit = if tube_exit > 0.0 {
            e * e * tube_exit.ln()
        } else {
            f64::NAN
        };
        rows.push(SeparationRow {
            eps: e,
            stats,
            ratio,
            tube_exit,
            scaled_log_exit,
        });
    }
    Ok(rows)
}

/// A well-mixed seed for run `i` (SplitMix64 of `seed + i`).
pub fn run_seed(seed: u64, i: usize) -> u64 {
    let mut z = seed.wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Runs `settings.runs` closed loops in parallel (rayon) and summarises them.
pub fn monte_carlo<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    plan: &Plan<NX, NU>,
    policy: &Policy<NX, NU>,
    settings: &McSettings<NX>,
) -> Result<McStats, ExecError>
where
    M: Dynamics<NX, NU> + Clone + Sync,
    S: Observation<NX> + Clone + Sync,
    C: Cost<NX, NU> + Clone + Sync,
    G: StageConstraints<NX, NU> + Clone + Sync,
{
    monte_carlo_observed(problem, plan, policy, settings, &|| {})
}

/// [`monte_carlo`] that calls `on_run` after each finished run (from the
/// worker thread that ran it), for progress reporting. The statistics do not
/// depend on the callback or on the number of threads.
pub fn monte_carlo_observed<M, S, C, G, const NX: usize, const NU: usize>(
    problem: &Problem<M, S, C, G, NX, NU>,
    plan: &Plan<NX, NU>,
    policy: &Policy<NX, NU>,
    settings: &McSettings<NX>,
    on_run: &(dyn Fn() + Sync),
) -> Result<McStats, ExecError>
where
    M: Dynamics<NX, NU> + Clone + Sync,
    S: Observation<NX> + Clone + Sync,
    C: Cost<NX, NU> + Clone + Sync,
    G: StageConstraints<NX, NU> + Clone + Sync,
{
    if settings.runs == 0 {
        return Err(ExecError::Invalid {
            what: "runs".into(),
            value: "0".into(),
            requirement: "at least 1".into(),
        });
    }
    let runs: Vec<Run<NX, NU>> = (0..settings.runs)
        .into_par_iter()
        .map(|i| {
            let run = simulate(
                problem,
                plan,
                policy,
                &settings.sim,
                run_seed(settings.seed, i),
            );
            on_run();
            run
        })
        .collect::<Result<_, _>>()?;
    Ok(summarise(&runs, plan.objective))
}

/// Statistics of runs (sums in run order: deterministic).
pub fn summarise<const NX: usize, const NU: usize>(runs: &[Run<NX, NU>], nominal: f64) -> McStats {
    let n = runs.len() as f64;
    let costs: Vec<f64> = runs.iter().map(|r| r.cost).collect();
    let mean = costs.iter().sum::<f64>() / n;
    let var = costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let std = var.sqrt();
    let third = costs.iter().map(|c| (c - mean).powi(3)).sum::<f64>() / n;
    let m2 = costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / n;
    let skew = if m2 > 0.0 { third / m2.powf(1.5) } else { 0.0 };
    McStats {
        runs: runs.len(),
        nominal_cost: nominal,
        cost_mean: mean,
        cost_std: std,
        error_mean: mean - nominal,
        error_std: std,
        error_skewness: skew,
        goal_rate: runs.iter().filter(|r| r.reached_goal).count() as f64 / n,
        terminal_distance_mean: runs.iter().map(|r| r.terminal_distance).sum::<f64>() / n,
        keep_out_rate: runs.iter().filter(|r| !r.keep_out_steps.is_empty()).count() as f64 / n,
        replans_mean: runs.iter().map(|r| r.replans.len() as f64).sum::<f64>() / n,
        estimation_error: runs.iter().map(|r| r.rms_error).sum::<f64>() / n,
        max_deviations: runs.iter().map(|r| r.max_deviation).collect(),
        costs,
    }
}
