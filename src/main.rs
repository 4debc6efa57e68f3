//! The `tlqg` command line: plan a scenario, simulate its closed loop.
//!
//! Exit codes: 0 success; 1 the solver did not converge (the outputs are
//! still written, marked with the status); 2 bad input.

#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tlqg::scenario::{self, Built, Scenario, ScenarioError};
use tlqg::solve::{
    IpmBackend, McSettings, Plan, Policy, SimSettings, TablePrinter, monte_carlo_observed, solve,
    solve_observed,
};
use tlqg_model::Dynamics;

/// Writes one line of the report to standard output. The report only
/// summarises the files written, so a closed or failing standard output
/// (`tlqg plan | head -1`) must not stop the work or panic: write errors
/// are ignored.
macro_rules! say {
    ($($t:tt)*) => {
        report(format_args!("{}\n", format_args!($($t)*)))
    };
}

/// Writes `text` to standard output, ignoring write errors (see [`say`]).
fn report(text: std::fmt::Arguments<'_>) {
    use std::io::Write as _;
    let _ = std::io::stdout().lock().write_fmt(text);
}

#[derive(Parser)]
#[command(name = "tlqg", version, about = "T-LQG belief-space planning")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan a scenario (default: the embedded paper-car) and write plan.json.
    Plan {
        /// Scenario file (TOML); the paper's scenario when omitted.
        scenario: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Print the solver's iteration table.
        #[arg(long)]
        verbose: bool,
    },
    /// Check every derivative of the scenario's models against finite differences.
    Check {
        /// Scenario file (TOML); the paper's scenario when omitted.
        scenario: Option<PathBuf>,
    },
    /// Experiments on the planner.
    Experiment {
        #[command(subcommand)]
        which: Experiment,
    },
    /// Plan, then run a Monte Carlo of the closed loop and write stats.json.
    Simulate {
        /// Scenario file (TOML); the paper's scenario when omitted.
        scenario: Option<PathBuf>,
        /// Number of runs (default: the scenario's, else 1000).
        #[arg(long)]
        runs: Option<usize>,
        /// Seed (default: the scenario's, else 1).
        #[arg(long)]
        seed: Option<u64>,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum Experiment {
    /// The separation claim: sweep the noise scale (the scenario's eps times
    /// 1, 1/2, 1/4, 1/8), plan and run a Monte Carlo at each, write separation.json and separation.svg.
    Separation {
        /// Scenario file (TOML); the paper's scenario when omitted.
        scenario: Option<PathBuf>,
        /// Runs per noise scale.
        #[arg(long, default_value_t = 2000)]
        runs: usize,
        /// Tube radius for the large-deviation column.
        #[arg(long, default_value_t = 0.1)]
        delta: f64,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
}

/// Why the command failed.
#[derive(Debug, thiserror::Error)]
enum CliError {
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Solve(#[from] tlqg::solve::SolveError),
    #[error("{0}")]
    Exec(#[from] tlqg::solve::ExecError),
    #[error("--runs must be at least 1")]
    Runs,
    #[error("--delta must be positive and finite")]
    Delta,
}

impl CliError {
    fn code(&self) -> u8 {
        match self {
            CliError::Scenario(_) | CliError::Read { .. } | CliError::Runs | CliError::Delta => 2,
            CliError::Solve(tlqg::solve::SolveError::Guess { .. }) => 1,
            CliError::Solve(_) => 2,
            CliError::Write { .. } | CliError::Exec(_) => 1,
        }
    }
}

fn load(path: &Option<PathBuf>) -> Result<Scenario, CliError> {
    match path {
        None => Ok(scenario::parse(
            scenario::PAPER_CAR,
            "<embedded paper-car>",
        )?),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| CliError::Read {
                path: p.clone(),
                source,
            })?;
            Ok(scenario::parse(&text, &p.display().to_string())?)
        }
    }
}

fn write(dir: &Path, name: &str, v: &Value) -> Result<PathBuf, CliError> {
    std::fs::create_dir_all(dir).map_err(|source| CliError::Write {
        path: dir.into(),
        source,
    })?;
    let path = dir.join(name);
    let text = serde_json::to_string_pretty(v).expect("JSON values serialise");
    std::fs::write(&path, text).map_err(|source| CliError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

fn rows<const N: usize>(v: &[nalgebra::SVector<f64, N>]) -> Value {
    json!(
        v.iter()
            .map(|x| x.iter().copied().collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

fn mats<const R: usize, const C: usize>(v: &[nalgebra::SMatrix<f64, R, C>]) -> Value {
    json!(
        v.iter()
            .map(|m| (0..R)
                .map(|i| (0..C).map(|j| m[(i, j)]).collect::<Vec<_>>())
                .collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

/// Solves a scenario's problem, printing the table when `verbose`.
fn plan_of<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    verbose: bool,
) -> Result<Plan<NX, NU>, CliError>
where
    M: Dynamics<NX, NU> + Clone,
{
    if verbose {
        // The same solve as below (detour retries included), with the table.
        Ok(solve_observed(
            &b.problem,
            &b.solver,
            &mut TablePrinter::stderr(),
            &mut IpmBackend::default(),
        )?)
    } else {
        Ok(solve(&b.problem, &b.solver)?)
    }
}

fn plan_json<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    plan: &Plan<NX, NU>,
    policy: &Policy<NX, NU>,
) -> Value
where
    M: Dynamics<NX, NU>,
{
    let r = &plan.residuals;
    json!({
        "scenario": b.name,
        "model": b.problem.model().dynamics().name(),
        "status": plan.status.to_string(),
        "converged": plan.status.is_converged(),
        "objective": plan.objective,
        "iterations": plan.iterations,
        "attempts": plan.attempts,
        "total_iterations": plan.total_iterations,
        "restorations": plan.restorations,
        "solve_time_s": plan.timings.total,
        "states": rows(&plan.states),
        "controls": rows(&plan.controls),
        "covariances": mats(&plan.covariances),
        "gains": mats(&policy.gains),
        "residuals": {
            "dynamics": r.dynamics,
            "covariance": r.covariance,
            "goal_margin": r.goal_margin,
            "control_margin": r.control_margin,
            "keep_out_margin": r.keep_out_margin,
            "keep_out_segment_margin": r.keep_out_segment_margin,
            "primal_inf": r.primal_inf,
            "dual_inf": r.dual_inf,
            "compl": r.compl,
        },
    })
}

/// The plane of a scenario: landmarks, lights, keep-out zones, goal, start.
fn scene_of<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
) -> (tlqg::plot::Scene, (usize, usize))
where
    M: Dynamics<NX, NU>,
{
    let (ix, iy) = b.problem.position_indices().unwrap_or((0, 1.min(NX - 1)));
    let mut scene = tlqg::plot::Scene {
        start: [b.problem.start()[ix], b.problem.start()[iy]],
        keep_out: b
            .problem
            .keep_out()
            .iter()
            .map(|z| (z.center, z.radius))
            .collect(),
        goal: b
            .problem
            .goal()
            .map(|g| ([g.center[ix], g.center[iy]], g.radius)),
        ..Default::default()
    };
    for sensor in &b.problem.model().sensor().0 {
        match sensor {
            scenario::ScenarioSensor::RangeBearing(rb) => {
                scene.landmarks.extend(
                    rb.landmarks
                        .iter()
                        .map(|l| (*l, rb.base_var, rb.var_per_dist2)),
                );
            }
            scenario::ScenarioSensor::Position(ps) => {
                scene.lights.push((ps.light, ps.base_var, ps.var_per_dist2))
            }
            // 3D sensors: drawn at their (x, y), the quadrotor's planar position.
            scenario::ScenarioSensor::RangeBearingElevation(rb) => {
                scene.landmarks.extend(
                    rb.landmarks
                        .iter()
                        .map(|l| ([l[0], l[1]], rb.base_var, rb.var_per_dist2)),
                );
            }
            scenario::ScenarioSensor::Position3(ps) => {
                scene
                    .lights
                    .push(([ps.light[0], ps.light[1]], ps.base_var, ps.var_per_dist2))
            }
        }
    }
    (scene, (ix, iy))
}

fn xy<const NX: usize>(
    v: &[nalgebra::SVector<f64, NX>],
    (ix, iy): (usize, usize),
) -> Vec<(f64, f64)> {
    v.iter().map(|x| (x[ix], x[iy])).collect()
}

fn plot_err(e: tlqg::plot::PlotError) -> CliError {
    CliError::Write {
        path: e.path.clone().into(),
        source: std::io::Error::other(e.message),
    }
}

fn summary<const NX: usize, const NU: usize>(
    name: &str,
    plan: &Plan<NX, NU>,
    zones: &[tlqg::solve::KeepOut],
) {
    let r = &plan.residuals;
    let mut starts = if plan.attempts > 1 {
        format!(
            "; best of {} starts, {} iterations in all",
            plan.attempts, plan.total_iterations
        )
    } else {
        String::new()
    };
    if plan.restorations > 0 {
        starts += &format!(
            "; {} feasibility restoration phase{}",
            plan.restorations,
            if plan.restorations > 1 { "s" } else { "" }
        );
    }
    say!(
        "{name}: {} (objective {:.7}, {} iterations, {:.3} s{starts})",
        plan.status,
        plan.objective,
        plan.iterations,
        plan.timings.total
    );
    let keep = r
        .keep_out_margin
        .iter()
        .flatten()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let ctrl = r
        .control_margin
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    say!(
        "margins: goal {:.2e}, keep-out {}, control {:.2e}; KKT: primal {:.1e}, dual {:.1e}, complementarity {:.1e}",
        r.goal_margin.unwrap_or(f64::NAN),
        if keep.is_finite() {
            format!("{keep:.2e}")
        } else {
            "none".into()
        },
        ctrl,
        r.primal_inf,
        r.dual_inf,
        r.compl
    );
    // Chords between planned positions on a zone's edge always dip into
    // it a little (their sagitta); say so only beyond 1% of the radius.
    for ((j, &m), z) in r.keep_out_segment_margin.iter().enumerate().zip(zones) {
        if m < -0.01 * z.radius {
            say!(
                "note: a straight segment between two planned positions passes {:.2e} inside keep-out zone {j} (zones are kept at the planned positions only: a smaller dt or a zone margin keeps the segments out too)",
                -m
            );
        }
    }
}

fn cmd_plan<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    out: &Path,
    verbose: bool,
) -> Result<u8, CliError>
where
    M: Dynamics<NX, NU> + Clone,
{
    let plan = plan_of(b, verbose)?;
    let policy = b.policy(&plan)?;
    let path = write(out, "plan.json", &plan_json(b, &plan, &policy))?;
    let (scene, idx) = scene_of(b);
    let (ix, iy) = idx;
    let cov: Vec<[f64; 3]> = plan
        .covariances
        .iter()
        .map(|p| [p[(ix, ix)], p[(ix, iy)], p[(iy, iy)]])
        .collect();
    let title = format!(
        "{}: plan, J = {:.5} ({})",
        b.name, plan.objective, plan.status
    );
    tlqg::plot::plan_svg(
        &out.join("plan.svg"),
        &title,
        &scene,
        &xy(&plan.states, idx),
        &cov,
    )
    .map_err(plot_err)?;
    let h = &plan.history;
    tlqg::plot::convergence_svg(
        &out.join("convergence.svg"),
        &format!("{}: solver convergence", b.name),
        &h.iter().map(|r| r.objective).collect::<Vec<_>>(),
        &h.iter().map(|r| r.primal_inf).collect::<Vec<_>>(),
        &h.iter().map(|r| r.dual_inf).collect::<Vec<_>>(),
    )
    .map_err(plot_err)?;
    summary(&b.name, &plan, b.problem.keep_out());
    say!("wrote {}, plan.svg, convergence.svg", path.display());
    Ok(if plan.status.is_converged() { 0 } else { 1 })
}

fn cmd_simulate<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    runs: Option<usize>,
    seed: Option<u64>,
    out: &Path,
) -> Result<u8, CliError>
where
    M: Dynamics<NX, NU> + Clone + Sync,
{
    let runs = runs.unwrap_or(b.runs);
    if runs == 0 {
        return Err(CliError::Runs);
    }
    let seed = seed.unwrap_or(b.seed);
    let plan = plan_of(b, false)?;
    summary(&b.name, &plan, b.problem.keep_out());
    let policy = b.policy(&plan)?;
    // Drawn on stderr only when it is a terminal (indicatif hides it otherwise).
    let bar = indicatif::ProgressBar::new(runs as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} closed-loop runs {bar:40} {pos}/{len} ({per_sec}, eta {eta})",
        )
        .expect("a valid progress template"),
    );
    let st = monte_carlo_observed(
        &b.problem,
        &plan,
        &policy,
        &McSettings {
            runs,
            seed,
            sim: b.sim_settings(),
        },
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let st = st?;
    let v = json!({
        "scenario": b.name,
        "plan_status": plan.status.to_string(),
        "runs": st.runs,
        "seed": seed,
        "nominal_cost": st.nominal_cost,
        "cost_mean": st.cost_mean,
        "cost_std": st.cost_std,
        "error_mean": st.error_mean,
        "error_std": st.error_std,
        "error_skewness": st.error_skewness,
        "goal_rate": st.goal_rate,
        "terminal_distance_mean": st.terminal_distance_mean,
        "keep_out_rate": st.keep_out_rate,
        "replans_mean": st.replans_mean,
        "estimation_error": st.estimation_error,
    });
    let path = write(out, "stats.json", &v)?;
    let (scene, idx) = scene_of(b);
    let sims: Vec<_> = (0..runs.min(12))
        .map(|i| {
            tlqg::solve::simulate(
                &b.problem,
                &plan,
                &policy,
                &SimSettings::default(),
                tlqg::solve::run_seed(seed, i),
            )
        })
        .collect::<Result<_, _>>()?;
    let truths: Vec<Vec<(f64, f64)>> = sims.iter().map(|r| xy(&r.true_states, idx)).collect();
    tlqg::plot::execution_svg(
        &out.join("execution.svg"),
        &format!(
            "{}: {} executions of the T-LQG policy",
            b.name,
            truths.len()
        ),
        &scene,
        &xy(&plan.states, idx),
        &truths,
    )
    .map_err(plot_err)?;
    let means: Vec<_> = sims[0].beliefs.iter().map(|bl| bl.mean).collect();
    tlqg::plot::estimate_svg(
        &out.join("estimate.svg"),
        &format!("{}: true state and EKF estimate (run 0)", b.name),
        &scene,
        &truths[0],
        &xy(&means, idx),
    )
    .map_err(plot_err)?;
    say!(
        "{runs} runs: J^pi {:.5} +- {:.5} (J^p {:.5}), goal reached {:.1}%, keep-out entered {:.1}%, estimation error {:.4}",
        st.cost_mean,
        st.cost_std,
        st.nominal_cost,
        100.0 * st.goal_rate,
        100.0 * st.keep_out_rate,
        st.estimation_error
    );
    say!("wrote {}, execution.svg, estimate.svg", path.display());
    Ok(if plan.status.is_converged() { 0 } else { 1 })
}

/// Finite-difference checks at the start and along the initial rollout.
fn cmd_check<M, const NX: usize, const NU: usize>(b: &Built<M, NX, NU>) -> Result<u8, CliError>
where
    M: Dynamics<NX, NU> + Clone,
{
    use tlqg_model::check;
    use tlqg_model::sym::{pack, sym_len};
    let model = b.problem.model();
    let k = b.problem.horizon();
    // A probing trajectory from the start: each control a gentle
    // oscillation at 0.3 of its natural scale around a small bias (zero
    // mean for the most part, so that a vehicle whose controls are
    // accelerations of angles does not tumble over the horizon).
    let scale = b.problem.control_scale();
    let controls: Vec<nalgebra::SVector<f64, NU>> = (0..k)
        .map(|t| {
            nalgebra::SVector::from_fn(|i, _| {
                let phase = 2.0 * std::f64::consts::PI * t as f64 / 10.0 + i as f64;
                0.3 * scale[i] * (0.3 + phase.sin())
            })
        })
        .collect();
    let traj = model
        .rollout(b.problem.start(), &controls)
        .map_err(|e| CliError::Solve(e.into()))?;
    let opts = tlqg_ad::FdOptions::default();
    // Per check: the worst scaled error, and where (probe step, entry,
    // exact and finite-difference values).
    type Where = Option<(usize, (usize, usize), f64, f64)>;
    let mut worst: Vec<(String, f64, Where)> = Vec::new();
    let mut add = |t: usize, s: check::CheckSummary| {
        for c in s.0 {
            let (e, at) = match c.report.as_ref() {
                Ok(r) => (
                    r.max_scaled_err,
                    r.worst.map(|ij| (t, ij, r.exact, r.numeric)),
                ),
                Err(_) => (f64::INFINITY, None),
            };
            let name = c.what;
            match worst.iter_mut().find(|(n, _, _)| *n == name) {
                Some((_, w, wat)) => {
                    if e > *w {
                        *w = e;
                        *wat = at;
                    }
                }
                None => worst.push((name, e, at)),
            }
        }
    };
    let m = sym_len(NX);
    for t in (0..k).step_by((k / 8).max(1)) {
        let (x, xn, p) = (traj.states[t], traj.states[t + 1], traj.posteriors[t]);
        let u = controls[t];
        add(t, check::dynamics(model.dynamics(), &x, &u, &opts));
        add(t, check::sensor(model.sensor(), &xn, &opts));
        let mut w = vec![0.0; 2 * NX + NU + m];
        w[..NX].copy_from_slice(x.as_slice());
        w[NX..NX + NU].copy_from_slice(u.as_slice());
        pack(&p, &mut w[NX + NU..NX + NU + m]);
        w[NX + NU + m..].copy_from_slice(xn.as_slice());
        add(t, check::covariance_step(model, &w, &opts));
        let mut v = vec![0.0; NX + m + NU];
        v[..NX].copy_from_slice(xn.as_slice());
        pack(&traj.posteriors[t + 1], &mut v[NX..NX + m]);
        v[NX + m..].copy_from_slice(u.as_slice());
        add(
            t,
            check::stage_cost::<_, NX, NU>(b.problem.cost(), t + 1, &v, &opts),
        );
    }
    let tol = 1e-6;
    say!(
        "{:<60} {:>12}",
        "derivative (worst over 8 points of a probe rollout)",
        "scaled error"
    );
    for (name, e, at) in &worst {
        say!(
            "{name:<60} {e:>12.2e}{}",
            if *e > tol { "  FAIL" } else { "" }
        );
        if *e > tol
            && let Some((t, (i, j), exact, numeric)) = at
        {
            say!(
                "    at probe step {t}, entry ({i}, {j}): {exact:.9e}, finite differences {numeric:.9e}"
            );
        }
    }
    let ok = worst.iter().all(|(_, e, _)| *e <= tol);
    say!(
        "{}",
        if ok {
            "all derivatives agree with finite differences to 1e-6"
        } else {
            "some derivatives disagree"
        }
    );
    Ok(if ok { 0 } else { 1 })
}

fn cmd_separation<M, const NX: usize, const NU: usize>(
    b: &Built<M, NX, NU>,
    runs: usize,
    delta: f64,
    out: &Path,
) -> Result<u8, CliError>
where
    M: Dynamics<NX, NU> + Clone + Sync,
{
    if runs == 0 {
        return Err(CliError::Runs);
    }
    if !(delta.is_finite() && delta > 0.0) {
        return Err(CliError::Delta);
    }
    let e0 = b.problem.model().noise().eps;
    let eps: Vec<f64> = [1.0, 0.5, 0.25, 0.125].iter().map(|f| f * e0).collect();
    let rows = tlqg::solve::separation(
        |e| b.problem.with_model(b.problem.model().with_eps(e)?),
        &eps,
        (&b.state_weight, &b.control_weight),
        &b.solver,
        &McSettings {
            runs,
            seed: b.seed,
            sim: SimSettings::default(),
        },
        delta,
    )?;
    report(format_args!("{}", tlqg::separation_table(&rows, delta)));
    let mut table = Vec::new();
    for r in &rows {
        let s = &r.stats;
        table.push(json!({
            "eps": r.eps, "nominal_cost": s.nominal_cost, "error_mean": s.error_mean, "error_std": s.error_std,
            "ratio": r.ratio, "skewness": s.error_skewness, "goal_rate": s.goal_rate, "tube_exit": r.tube_exit,
            "scaled_log_exit": if r.scaled_log_exit.is_finite() { json!(r.scaled_log_exit) } else { Value::Null },
            // With no exits, the bound eps^2 ln(1/N) that the null stands for.
            "scaled_log_exit_upper_bound": r.scaled_log_exit_bound(),
        }));
    }
    let path = write(
        out,
        "separation.json",
        &json!({ "scenario": b.name, "runs": runs, "delta": delta, "rows": table }),
    )?;
    tlqg::plot::separation_svg(
        &out.join("separation.svg"),
        &format!("{}: separation of open-loop and feedback design", b.name),
        &rows.iter().map(|r| r.eps).collect::<Vec<_>>(),
        &rows.iter().map(|r| r.ratio).collect::<Vec<_>>(),
        &rows.iter().map(|r| r.scaled_log_exit).collect::<Vec<_>>(),
    )
    .map_err(plot_err)?;
    say!("wrote {}, separation.svg", path.display());
    Ok(0)
}

/// Calls `$f(&built, args..)` for whichever model kind the scenario has
/// (the commands are generic over the model; the dispatch happens once here).
macro_rules! for_model {
    ($scenario:expr, $f:ident($($arg:expr),*)) => {
        tlqg::with_built!($scenario, |b| $f(&b $(, $arg)*))
    };
}

fn run(cli: Cli) -> Result<u8, CliError> {
    match cli.command {
        Command::Plan {
            scenario,
            out,
            verbose,
        } => for_model!(load(&scenario)?, cmd_plan(&out, verbose)),
        Command::Check { scenario } => for_model!(load(&scenario)?, cmd_check()),
        Command::Experiment {
            which:
                Experiment::Separation {
                    scenario,
                    runs,
                    delta,
                    out,
                },
        } => {
            for_model!(load(&scenario)?, cmd_separation(runs, delta, &out))
        }
        Command::Simulate {
            scenario,
            runs,
            seed,
            out,
        } => {
            for_model!(load(&scenario)?, cmd_simulate(runs, seed, &out))
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr().lock(), "error: {e}");
            ExitCode::from(e.code())
        }
    }
}
