//! Scenario files (TOML): parsing, validation with the field and its line,
//! and the problems they describe.
//!
//! The format is documented field by field in `docs/scenario.md`; the
//! paper's scenario ships as `scenarios/paper_car.toml` and is embedded as
//! [`PAPER_CAR`].

use nalgebra::{SMatrix, SVector};
use serde::Deserialize;
use std::ops::Range;
use tlqg_model::{
    Bicycle, BuiltinCost, Composite, CostSum, DoubleIntegrator, Dynamics, ModelError, Noise,
    Observation, PlanarQuadrotor, Point, PositionSensor, PositionSensor3, Quadrotor, RangeBearing,
    RangeBearingElevation, Scalar, Unicycle,
};
use tlqg_solve::{
    NoConstraints, Plan, Policy, Problem, ReplanRule, Settings, SimSettings, SolveError,
};

/// Largest `task.horizon` a scenario file may ask for (the library itself
/// has no such limit; memory grows by about 50 kB per step on paper-car).
pub const MAX_HORIZON: usize = 100_000;
/// Most `[[sensors]]` in a scenario file.
pub const MAX_SENSORS: usize = 64;
/// Most landmarks of one range-bearing sensor in a scenario file.
pub const MAX_LANDMARKS: usize = 1_000;
/// Most `[[keep_out]]` zones in a scenario file.
pub const MAX_KEEP_OUT: usize = 1_000;

/// Largest `solver.max_time_s` (one day).
pub const MAX_TIME_S: f64 = 86_400.0;
/// Most `simulation.runs` in a scenario file.
pub const MAX_RUNS: usize = 100_000_000;

/// The paper's scenario, as shipped in `scenarios/paper_car.toml`.
pub const PAPER_CAR: &str = include_str!("../scenarios/paper_car.toml");

/// A scenario file that cannot be used, with the field and the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}:{line}: {field}: {message}")]
pub struct ScenarioError {
    /// The file (or `<embedded paper-car>`).
    pub source_name: String,
    /// 1-based line of the offending item (0 if unknown).
    pub line: usize,
    /// The field, e.g. `noise.process_cov`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

type S<T> = toml::Spanned<T>;

/// An `[x, y]` pair in a file: exactly two numbers (a plain `[f64; 2]`
/// would drop a third without a word).
#[derive(Clone, Copy, Debug)]
struct Xy([f64; 2]);

impl<'de> Deserialize<'de> for Xy {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        <[f64; 2]>::try_from(v.as_slice())
            .map(Xy)
            .map_err(|_| serde::de::Error::invalid_length(v.len(), &"two numbers [x, y]"))
    }
}

/// A point in a file: `[x, y]` or `[x, y, z]` (which one a sensor needs
/// is checked with the sensor's kind).
#[derive(Clone, Debug)]
struct Pt(Vec<f64>);

impl<'de> Deserialize<'de> for Pt {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        if v.len() == 2 || v.len() == 3 {
            Ok(Pt(v))
        } else {
            Err(serde::de::Error::invalid_length(
                v.len(),
                &"two numbers [x, y] or three [x, y, z]",
            ))
        }
    }
}

/// One number or a list of numbers (`model.inertia`: a scalar for the
/// planar quadrotor, a diagonal for the 3D one).
#[derive(Clone, Debug)]
enum Numbers {
    One(f64),
    Many(Vec<f64>),
}

impl<'de> Deserialize<'de> for Numbers {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Numbers;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number or a list of numbers")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Numbers, E> {
                Ok(Numbers::One(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Numbers, E> {
                Ok(Numbers::One(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Numbers, E> {
                Ok(Numbers::One(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Numbers, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = a.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(Numbers::Many(v))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    model: S<ModelSection>,
    noise: S<NoiseSection>,
    sensors: S<Vec<S<SensorSection>>>,
    task: S<TaskSection>,
    #[serde(default)]
    keep_out: Vec<S<KeepOutSection>>,
    policy: Option<S<PolicySection>>,
    solver: Option<S<SolverSection>>,
    simulation: Option<S<SimulationSection>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelSection {
    kind: S<String>,
    dt: S<f64>,
    wheelbase: Option<S<f64>>,
    mass: Option<S<f64>>,
    arm_length: Option<S<f64>>,
    inertia: Option<S<Numbers>>,
    gravity: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseSection {
    eps: S<f64>,
    initial_cov: S<Vec<f64>>,
    process_cov: S<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorSection {
    kind: S<String>,
    landmarks: Option<S<Vec<S<Pt>>>>,
    light: Option<S<Pt>>,
    base_var: S<f64>,
    var_per_dist2: S<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskSection {
    start: S<Vec<f64>>,
    goal: S<Vec<f64>>,
    goal_radius: S<f64>,
    goal_margin: Option<S<f64>>,
    horizon: S<i64>,
    control_radius: S<f64>,
    control_weight: S<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct KeepOutSection {
    center: S<Xy>,
    radius: S<f64>,
    margin: Option<S<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PolicySection {
    state_weight: S<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SolverSection {
    max_iter: Option<S<i64>>,
    max_time_s: Option<S<f64>>,
    tol_primal: Option<S<f64>>,
    tol_dual: Option<S<f64>>,
    tol_compl: Option<S<f64>>,
    multistart: Option<S<bool>>,
    second_order_correction: Option<S<bool>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulationSection {
    runs: Option<S<i64>>,
    seed: Option<S<i64>>,
    replan_threshold: Option<S<f64>>,
}

/// The built-in sensors a scenario can stack.
#[derive(Clone, Debug, PartialEq)]
pub enum ScenarioSensor {
    /// `kind = "range_bearing"`.
    RangeBearing(RangeBearing),
    /// `kind = "position"`.
    Position(PositionSensor),
    /// `kind = "range_bearing_elevation"` (3D models only).
    RangeBearingElevation(RangeBearingElevation),
    /// `kind = "position3"` (3D models only).
    Position3(PositionSensor3),
}

/// `match` over the sensor kinds with `$s` bound to the sensor.
macro_rules! each_sensor {
    ($e:expr, |$s:ident| $body:expr) => {
        match $e {
            ScenarioSensor::RangeBearing($s) => $body,
            ScenarioSensor::Position($s) => $body,
            ScenarioSensor::RangeBearingElevation($s) => $body,
            ScenarioSensor::Position3($s) => $body,
        }
    };
}

impl<const NX: usize> Observation<NX> for ScenarioSensor {
    fn nz(&self) -> usize {
        each_sensor!(self, |s| Observation::<NX>::nz(s))
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        each_sensor!(self, |s| s.measure(i, x))
    }
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        each_sensor!(self, |s| s.noise_var(i, x))
    }
    fn is_angle(&self, i: usize) -> bool {
        each_sensor!(self, |s| Observation::<NX>::is_angle(s, i))
    }
    fn singularity(&self, x: &SVector<f64, NX>) -> Option<String> {
        each_sensor!(self, |s| s.singularity(x))
    }
    fn beacons(&self) -> Vec<[f64; 2]> {
        each_sensor!(self, |s| Observation::<NX>::beacons(s))
    }
    fn validate(&self) -> Result<(), ModelError> {
        each_sensor!(self, |s| Observation::<NX>::validate(s))
    }
}

/// The problem type of a scenario with model `M`.
pub type ScenarioProblem<M, const NX: usize, const NU: usize> =
    Problem<M, Composite<ScenarioSensor>, CostSum<BuiltinCost<NU>>, NoConstraints, NX, NU>;

/// A validated scenario, for one of the built-in model kinds.
// The 12-state variant is a few kilobytes larger than the others; a
// scenario is built once per file and matched by value everywhere, so it is
// not boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Scenario {
    /// `kind = "unicycle"`.
    Unicycle(Built<Unicycle, 3, 2>),
    /// `kind = "bicycle"`.
    Bicycle(Built<Bicycle, 4, 2>),
    /// `kind = "point"`.
    Point(Built<Point, 2, 2>),
    /// `kind = "double_integrator"`.
    DoubleIntegrator(Built<DoubleIntegrator, 4, 2>),
    /// `kind = "planar_quadrotor"`.
    PlanarQuadrotor(Built<PlanarQuadrotor, 6, 2>),
    /// `kind = "quadrotor"`.
    Quadrotor(Built<Quadrotor, 12, 4>),
}

/// A scenario's problem and its execution settings.
#[derive(Clone, Debug)]
pub struct Built<M, const NX: usize, const NU: usize> {
    /// The scenario's name.
    pub name: String,
    /// Problem 2.
    pub problem: ScenarioProblem<M, NX, NU>,
    /// `W_x` of the policy.
    pub state_weight: SMatrix<f64, NX, NX>,
    /// `W_u` of the objective and the policy.
    pub control_weight: SMatrix<f64, NU, NU>,
    /// Solver settings.
    pub solver: Settings,
    /// Monte Carlo runs (default 1000).
    pub runs: usize,
    /// Seed (default 1).
    pub seed: u64,
    /// Replanning threshold (Mahalanobis), if any.
    pub replan_threshold: Option<f64>,
}

/// Most replans per closed-loop run when `simulation.replan_threshold` is set.
pub const MAX_REPLANS: usize = 5;

impl<M: Dynamics<NX, NU>, const NX: usize, const NU: usize> Built<M, NX, NU> {
    /// The LQR policy around `plan` with the scenario's weights `W_x`
    /// (`policy.state_weight`) and `W_u` (`task.control_weight`).
    pub fn policy(&self, plan: &Plan<NX, NU>) -> Result<Policy<NX, NU>, SolveError> {
        Policy::for_plan(
            self.problem.model().dynamics(),
            plan,
            &self.state_weight,
            &self.control_weight,
        )
    }

    /// The closed loop's settings: replanning when
    /// `simulation.replan_threshold` is set (at most [`MAX_REPLANS`] per
    /// run, with the scenario's solver settings), no kicks.
    pub fn sim_settings(&self) -> SimSettings<NX> {
        SimSettings {
            replan: self.replan_threshold.map(|m| ReplanRule {
                mahalanobis: m,
                max_replans: MAX_REPLANS,
                solver: self.solver.clone(),
            }),
            kicks: vec![],
        }
    }
}

/// Evaluates `$body` with `$b` bound to the [`Built`] inside a
/// [`Scenario`], whatever its model kind: the one place that lists the
/// kinds for code generic over `Built<M, NX, NU>` (the CLI, the Python
/// bindings).
///
/// ```
/// let s = tlqg::scenario::parse(tlqg::scenario::PAPER_CAR, "paper").unwrap();
/// assert_eq!(tlqg::with_built!(&s, |b| b.problem.horizon()), 40);
/// ```
#[macro_export]
macro_rules! with_built {
    ($scenario:expr, |$b:ident| $body:expr) => {
        match $scenario {
            $crate::scenario::Scenario::Unicycle($b) => $body,
            $crate::scenario::Scenario::Bicycle($b) => $body,
            $crate::scenario::Scenario::Point($b) => $body,
            $crate::scenario::Scenario::DoubleIntegrator($b) => $body,
            $crate::scenario::Scenario::PlanarQuadrotor($b) => $body,
            $crate::scenario::Scenario::Quadrotor($b) => $body,
        }
    };
}

/// Parses and validates a scenario; `source_name` names it in errors.
pub fn parse(text: &str, source_name: &str) -> Result<Scenario, ScenarioError> {
    let cx = Cx {
        text,
        name: source_name,
    };
    let file: File = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| cx.line(&s)).unwrap_or(0);
        let message = e.message().trim().to_string();
        let field = field_at(text, line, &message);
        ScenarioError {
            source_name: source_name.into(),
            line,
            field,
            message,
        }
    })?;
    let m = file.model.get_ref();
    let kind = m.kind.get_ref().as_str();
    let known = [
        "unicycle",
        "bicycle",
        "point",
        "double_integrator",
        "planar_quadrotor",
        "quadrotor",
    ];
    if !known.contains(&kind) {
        return Err(cx.err(
            &m.kind.span(),
            "model.kind",
            &format!("unknown model kind {kind:?} (one of {})", known.join(", ")),
        ));
    }
    let dt = positive(&cx, "model.dt", &m.dt)?;
    let quad = kind.ends_with("quadrotor");
    if kind != "bicycle" {
        cx.no_field(
            &m.wheelbase,
            "model.wheelbase",
            "only bicycles have a wheelbase",
        )?;
    }
    if !quad {
        let why = "only quadrotors (planar_quadrotor, quadrotor) have one";
        cx.no_field(&m.mass, "model.mass", why)?;
        cx.no_field(&m.inertia, "model.inertia", why)?;
        cx.no_field(&m.gravity, "model.gravity", why)?;
    }
    if kind != "planar_quadrotor" {
        cx.no_field(
            &m.arm_length,
            "model.arm_length",
            "only planar quadrotors have an arm_length (a quadrotor's controls are torques)",
        )?;
    }
    // A quadrotor parameter: given (and valid) or the default.
    let param = |v: &Option<S<f64>>, field: &str, default: f64, zero_ok: bool| match v {
        Some(v) if zero_ok => non_negative(&cx, field, v),
        Some(v) => positive(&cx, field, v),
        None => Ok(default),
    };
    match kind {
        "unicycle" => Ok(Scenario::Unicycle(build(
            &cx,
            &file,
            Unicycle { dt },
            Some(2),
            None,
        )?)),
        "bicycle" => {
            let wheelbase = match &m.wheelbase {
                Some(w) => positive(&cx, "model.wheelbase", w)?,
                None => {
                    return Err(cx.err(
                        &file.model.span(),
                        "model.wheelbase",
                        "a bicycle needs a wheelbase",
                    ));
                }
            };
            Ok(Scenario::Bicycle(build(
                &cx,
                &file,
                Bicycle { dt, wheelbase },
                Some(2),
                None,
            )?))
        }
        "point" => Ok(Scenario::Point(build(
            &cx,
            &file,
            Point { dt },
            None,
            None,
        )?)),
        "double_integrator" => Ok(Scenario::DoubleIntegrator(build(
            &cx,
            &file,
            DoubleIntegrator { dt },
            None,
            None,
        )?)),
        "planar_quadrotor" => {
            let d = PlanarQuadrotor::new(dt);
            let inertia = match &m.inertia {
                Some(v) => match v.get_ref() {
                    Numbers::One(x) => positive(&cx, "model.inertia", &S::new(v.span(), *x))?,
                    Numbers::Many(_) => {
                        return Err(cx.err(
                            &v.span(),
                            "model.inertia",
                            "a planar quadrotor's inertia is one number (kg m^2, about the pitch axis)",
                        ));
                    }
                },
                None => d.inertia,
            };
            let model = PlanarQuadrotor {
                dt,
                mass: param(&m.mass, "model.mass", d.mass, false)?,
                arm_length: param(&m.arm_length, "model.arm_length", d.arm_length, false)?,
                inertia,
                gravity: param(&m.gravity, "model.gravity", d.gravity, true)?,
            };
            Ok(Scenario::PlanarQuadrotor(build(
                &cx,
                &file,
                model,
                Some(2),
                None,
            )?))
        }
        _ => {
            let d = Quadrotor::new(dt);
            let inertia = match &m.inertia {
                Some(v) => {
                    let xs = match v.get_ref() {
                        Numbers::Many(xs) if xs.len() == 3 => xs,
                        _ => {
                            return Err(cx.err(
                                &v.span(),
                                "model.inertia",
                                "a quadrotor's inertia is the diagonal [Ixx, Iyy, Izz] (three numbers, kg m^2)",
                            ));
                        }
                    };
                    let mut diag = [0.0; 3];
                    for (i, &x) in xs.iter().enumerate() {
                        diag[i] =
                            positive(&cx, &format!("model.inertia[{i}]"), &S::new(v.span(), x))?;
                    }
                    diag
                }
                None => d.inertia,
            };
            let model = Quadrotor {
                dt,
                mass: param(&m.mass, "model.mass", d.mass, false)?,
                inertia,
                gravity: param(&m.gravity, "model.gravity", d.gravity, true)?,
            };
            Ok(Scenario::Quadrotor(build(
                &cx,
                &file,
                model,
                Some(5),
                Some(2),
            )?))
        }
    }
}

/// The field a parse error is about, as `table.key` (`sensors[1].kind`,
/// `task.horizon`): the key a missing, unknown or duplicate field message
/// names (in backticks), else the key assigned on the error's line (or the
/// table whose header is on it), inside the table that holds that line.
fn field_at(text: &str, line: usize, message: &str) -> String {
    let named = [
        "missing field",
        "unknown field",
        "duplicate field",
        "duplicate key",
    ]
    .iter()
    .any(|p| message.starts_with(p));
    let header = |l: &str| -> Option<(bool, String)> {
        let t = l.trim();
        let array = t.starts_with("[[");
        let name = t.strip_prefix('[')?.trim_start_matches('[');
        let name = name.split(']').next()?.trim();
        let valid = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_alphanumeric() || "_-.\"".contains(c));
        valid.then(|| (array, name.to_string()))
    };
    let mut table: Option<String> = None;
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    let mut on_line: Option<&str> = None;
    for (i, l) in text.lines().enumerate().take(line) {
        if let Some((array, name)) = header(l) {
            table = Some(if array {
                // The index of this `[[name]]` among those above.
                let n = counts
                    .entry(name.clone())
                    .and_modify(|n| *n += 1)
                    .or_insert(0);
                format!("{name}[{n}]")
            } else {
                name
            });
        }
        if i + 1 == line {
            on_line = Some(l);
        }
    }
    let key = if named {
        message.split('`').nth(1).map(str::to_string)
    } else {
        on_line
            .filter(|l| header(l).is_none())
            .and_then(|l| l.split_once('='))
            .map(|(k, _)| k.trim().to_string())
            .filter(|k| !k.is_empty() && !k.starts_with('#'))
    };
    // An unknown table: the error sits on its own header.
    if named && on_line.and_then(header).map(|(_, n)| n) == key {
        return key.unwrap_or_else(|| "syntax".into());
    }
    match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (Some(t), None) => t,
        (None, Some(k)) => k,
        (None, None) => "syntax".into(),
    }
}

struct Cx<'a> {
    text: &'a str,
    name: &'a str,
}

impl Cx<'_> {
    fn line(&self, span: &Range<usize>) -> usize {
        let end = span.start.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }
    /// Checks a size a scenario file may ask for: `n` `what` at most `max`.
    fn at_most(
        &self,
        span: &Range<usize>,
        field: &str,
        n: usize,
        max: usize,
        what: &str,
    ) -> Result<(), ScenarioError> {
        if n > max {
            return Err(self.err(
                span,
                field,
                &format!("{n} {what} (a scenario file allows at most {max})"),
            ));
        }
        Ok(())
    }

    fn err(&self, span: &Range<usize>, field: &str, message: &str) -> ScenarioError {
        ScenarioError {
            source_name: self.name.into(),
            line: self.line(span),
            field: field.into(),
            message: message.into(),
        }
    }
    fn no_field<T>(&self, v: &Option<S<T>>, field: &str, why: &str) -> Result<(), ScenarioError> {
        match v {
            Some(s) => Err(self.err(&s.span(), field, why)),
            None => Ok(()),
        }
    }
}

fn finite(cx: &Cx<'_>, field: &str, v: &S<f64>) -> Result<f64, ScenarioError> {
    let x = *v.get_ref();
    if x.is_finite() {
        Ok(x)
    } else {
        Err(cx.err(&v.span(), field, &format!("{x} is not a finite number")))
    }
}

fn positive(cx: &Cx<'_>, field: &str, v: &S<f64>) -> Result<f64, ScenarioError> {
    let x = finite(cx, field, v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(cx.err(&v.span(), field, &format!("{x} must be positive")))
    }
}

fn non_negative(cx: &Cx<'_>, field: &str, v: &S<f64>) -> Result<f64, ScenarioError> {
    let x = finite(cx, field, v)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(cx.err(&v.span(), field, &format!("{x} must not be negative")))
    }
}

/// A vector of length `N`, every entry finite (and positive if asked).
fn vector<const N: usize>(
    cx: &Cx<'_>,
    field: &str,
    v: &S<Vec<f64>>,
    positive_entries: bool,
    what: &str,
) -> Result<SVector<f64, N>, ScenarioError> {
    let xs = v.get_ref();
    if xs.len() != N {
        return Err(cx.err(
            &v.span(),
            field,
            &format!("has {} entries but the {what} has {N}", xs.len()),
        ));
    }
    for (i, &x) in xs.iter().enumerate() {
        if !x.is_finite() {
            return Err(cx.err(
                &v.span(),
                field,
                &format!("entry {i} is {x}, not a finite number"),
            ));
        }
        if positive_entries && x <= 0.0 {
            return Err(cx.err(
                &v.span(),
                field,
                &format!("entry {i} is {x} (variances and weights must be positive)"),
            ));
        }
    }
    Ok(SVector::from_column_slice(xs))
}

fn count(cx: &Cx<'_>, field: &str, v: &S<i64>, min: i64) -> Result<usize, ScenarioError> {
    let x = *v.get_ref();
    if x < min {
        return Err(cx.err(&v.span(), field, &format!("{x} must be at least {min}")));
    }
    usize::try_from(x).map_err(|_| cx.err(&v.span(), field, "is too large"))
}

fn build<M, const NX: usize, const NU: usize>(
    cx: &Cx<'_>,
    f: &File,
    dynamics: M,
    heading: Option<usize>,
    vertical: Option<usize>,
) -> Result<Built<M, NX, NU>, ScenarioError>
where
    M: Dynamics<NX, NU> + Clone,
{
    let what_x = format!("{} state", dynamics.name());
    let what_u = format!("{} control", dynamics.name());
    let noise = f.noise.get_ref();
    let eps = positive(cx, "noise.eps", &noise.eps)?;
    let initial = vector::<NX>(cx, "noise.initial_cov", &noise.initial_cov, true, &what_x)?;
    let process = vector::<NX>(cx, "noise.process_cov", &noise.process_cov, false, &what_x)?;
    if let Some(i) = process.iter().position(|&v| v < 0.0) {
        return Err(cx.err(
            &noise.process_cov.span(),
            "noise.process_cov",
            &format!("entry {i} is negative"),
        ));
    }
    let noise_model = Noise {
        eps,
        initial_cov: SMatrix::from_diagonal(&initial),
        process_cov: SMatrix::from_diagonal(&process),
    };
    if f.sensors.get_ref().is_empty() {
        return Err(cx.err(
            &f.sensors.span(),
            "sensors",
            "at least one [[sensors]] is needed",
        ));
    }
    cx.at_most(
        &f.sensors.span(),
        "sensors",
        f.sensors.get_ref().len(),
        MAX_SENSORS,
        "sensors",
    )?;
    let mut sensors = Vec::new();
    for (j, s) in f.sensors.get_ref().iter().enumerate() {
        let sec = s.get_ref();
        let field = |x: &str| format!("sensors[{j}].{x}");
        let base = positive(cx, &field("base_var"), &sec.base_var)?;
        let per = non_negative(cx, &field("var_per_dist2"), &sec.var_per_dist2)?;
        let kind = sec.kind.get_ref().as_str();
        let three_d = match kind {
            "range_bearing" | "position" => false,
            "range_bearing_elevation" | "position3" => true,
            other => {
                return Err(cx.err(
                    &sec.kind.span(),
                    &field("kind"),
                    &format!(
                        "unknown sensor kind {other:?} (one of range_bearing, position, range_bearing_elevation, position3)"
                    ),
                ));
            }
        };
        // The state index of the height, for the 3D sensors.
        let z = match (three_d, vertical) {
            (true, None) => {
                return Err(cx.err(
                    &sec.kind.span(),
                    &field("kind"),
                    &format!(
                        "a {kind} sensor needs a 3D model (quadrotor); the {} model's position is planar (use {})",
                        dynamics.name(),
                        if kind == "position3" { "position" } else { "range_bearing" },
                    ),
                ));
            }
            (_, z) => z.unwrap_or(0),
        };
        let dim = if three_d { 3 } else { 2 };
        let form = if three_d { "[x, y, z]" } else { "[x, y]" };
        // A point of this sensor's dimension, or an error at it.
        let point = |p: &S<Pt>, what: &str| -> Result<[f64; 3], ScenarioError> {
            let v = &p.get_ref().0;
            if v.len() != dim {
                return Err(cx.err(
                    &p.span(),
                    &field(what),
                    &format!(
                        "invalid length {}, expected {} numbers {form} for a {kind} sensor",
                        v.len(),
                        if three_d { "three" } else { "two" },
                    ),
                ));
            }
            if v.iter().any(|x| !x.is_finite()) {
                let what_c = if what == "landmarks" {
                    "a landmark coordinate"
                } else {
                    "a coordinate"
                };
                return Err(cx.err(&p.span(), &field(what), &format!("{what_c} is not finite")));
            }
            Ok([v[0], v[1], v.get(2).copied().unwrap_or(0.0)])
        };
        match kind {
            "range_bearing" | "range_bearing_elevation" => {
                let Some(lm) = &sec.landmarks else {
                    return Err(cx.err(
                        &s.span(),
                        &field("landmarks"),
                        &format!("a {kind} sensor needs landmarks"),
                    ));
                };
                if lm.get_ref().is_empty() {
                    return Err(cx.err(
                        &lm.span(),
                        &field("landmarks"),
                        "no landmarks (give at least one)",
                    ));
                }
                cx.at_most(
                    &lm.span(),
                    &field("landmarks"),
                    lm.get_ref().len(),
                    MAX_LANDMARKS,
                    "landmarks per sensor",
                )?;
                let pts = lm
                    .get_ref()
                    .iter()
                    .map(|p| point(p, "landmarks"))
                    .collect::<Result<Vec<_>, _>>()?;
                cx.no_field(
                    &sec.light,
                    &field("light"),
                    "only position sensors (position, position3) have a light",
                )?;
                sensors.push(if three_d {
                    ScenarioSensor::RangeBearingElevation(
                        RangeBearingElevation::new(pts, base, per)
                            .with_indices((0, 1, z))
                            .with_heading(heading),
                    )
                } else {
                    let pts = pts.iter().map(|p| [p[0], p[1]]).collect();
                    ScenarioSensor::RangeBearing(
                        RangeBearing::new(pts, base, per).with_heading(heading),
                    )
                });
            }
            _ => {
                let Some(light) = &sec.light else {
                    return Err(cx.err(
                        &s.span(),
                        &field("light"),
                        &format!("a {kind} sensor needs a light = {form}"),
                    ));
                };
                let l = point(light, "light")?;
                cx.no_field(
                    &sec.landmarks,
                    &field("landmarks"),
                    "only range_bearing and range_bearing_elevation sensors have landmarks",
                )?;
                sensors.push(if three_d {
                    ScenarioSensor::Position3(
                        PositionSensor3::new(l, base, per).with_indices((0, 1, z)),
                    )
                } else {
                    ScenarioSensor::Position(PositionSensor::new([l[0], l[1]], base, per))
                });
            }
        }
    }
    let model = tlqg_model::BeliefModel::new(dynamics, Composite(sensors), noise_model)
        .map_err(|e| cx.err(&f.model.span(), "model", &e.to_string()))?;

    let task = f.task.get_ref();
    let start = vector::<NX>(cx, "task.start", &task.start, false, &what_x)?;
    let goal = vector::<NX>(cx, "task.goal", &task.goal, false, &what_x)?;
    let goal_radius = positive(cx, "task.goal_radius", &task.goal_radius)?;
    let goal_margin = match &task.goal_margin {
        Some(v) => {
            let m = non_negative(cx, "task.goal_margin", v)?;
            if m >= goal_radius {
                return Err(cx.err(
                    &v.span(),
                    "task.goal_margin",
                    &format!("{m} must be below goal_radius ({goal_radius})"),
                ));
            }
            m
        }
        None => 0.0,
    };
    let horizon = count(cx, "task.horizon", &task.horizon, 1)?;
    cx.at_most(
        &task.horizon.span(),
        "task.horizon",
        horizon,
        MAX_HORIZON,
        "steps",
    )?;
    if let Some(extra) = f.keep_out.get(MAX_KEEP_OUT) {
        cx.at_most(
            &extra.span(),
            "keep_out",
            f.keep_out.len(),
            MAX_KEEP_OUT,
            "keep-out zones",
        )?;
    }
    let control_radius = positive(cx, "task.control_radius", &task.control_radius)?;
    let wu = vector::<NU>(
        cx,
        "task.control_weight",
        &task.control_weight,
        true,
        &what_u,
    )?;
    let control_weight = SMatrix::from_diagonal(&wu);
    let mut builder = Problem::builder(model, CostSum::paper(control_weight))
        .horizon(horizon)
        .start(start)
        .goal(goal, goal_radius)
        .goal_margin(goal_margin)
        .control_radius(control_radius);
    for (j, z) in f.keep_out.iter().enumerate() {
        let zr = z.get_ref();
        let r = positive(cx, &format!("keep_out[{j}].radius"), &zr.radius)?;
        if zr.center.get_ref().0.iter().any(|v| !v.is_finite()) {
            return Err(cx.err(
                &zr.center.span(),
                &format!("keep_out[{j}].center"),
                "a coordinate is not finite",
            ));
        }
        let margin = match &zr.margin {
            Some(v) => non_negative(cx, &format!("keep_out[{j}].margin"), v)?,
            None => 0.0,
        };
        builder = builder.keep_out_with_margin(zr.center.get_ref().0, r, margin);
    }
    let problem = builder.build().map_err(|e| {
        let (span, field) = match &e {
            SolveError::GoalOutOfReach { .. } => (task.goal.span(), "task.goal"),
            SolveError::StartInKeepOut { zone, .. } => (
                f.keep_out
                    .get(*zone)
                    .map_or(task.start.span(), |z| z.span()),
                "task.start",
            ),
            _ => (f.task.span(), "task"),
        };
        cx.err(&span, field, &e.to_string())
    })?;

    let state_weight = match &f.policy {
        Some(p) => SMatrix::from_diagonal(&vector::<NX>(
            cx,
            "policy.state_weight",
            &p.get_ref().state_weight,
            false,
            &what_x,
        )?),
        None => SMatrix::identity(),
    };
    if state_weight.iter().any(|&v| v < 0.0) {
        let span = f.policy.as_ref().map_or(0..0, |p| p.span());
        return Err(cx.err(&span, "policy.state_weight", "weights must not be negative"));
    }
    let mut solver = Settings::default();
    if let Some(s) = &f.solver {
        let s = s.get_ref();
        if let Some(v) = &s.max_iter {
            solver.max_iter = count(cx, "solver.max_iter", v, 1)?;
        }
        if let Some(v) = &s.max_time_s {
            let secs = positive(cx, "solver.max_time_s", v)?;
            if secs > MAX_TIME_S {
                return Err(cx.err(
                    &v.span(),
                    "solver.max_time_s",
                    &format!("{secs} s (at most {MAX_TIME_S} s)"),
                ));
            }
            solver.max_time = std::time::Duration::from_secs_f64(secs);
        }
        if let Some(v) = &s.tol_primal {
            solver.tol_primal = positive(cx, "solver.tol_primal", v)?;
        }
        if let Some(v) = &s.tol_dual {
            solver.tol_dual = positive(cx, "solver.tol_dual", v)?;
        }
        if let Some(v) = &s.tol_compl {
            solver.tol_compl = positive(cx, "solver.tol_compl", v)?;
        }
        if let Some(v) = &s.multistart {
            solver.multistart = *v.get_ref();
        }
        if let Some(v) = &s.second_order_correction {
            solver.second_order_correction = *v.get_ref();
        }
    }
    let (mut runs, mut seed, mut replan_threshold) = (1000usize, 1u64, None);
    if let Some(s) = &f.simulation {
        let s = s.get_ref();
        if let Some(v) = &s.runs {
            runs = count(cx, "simulation.runs", v, 1)?;
            cx.at_most(&v.span(), "simulation.runs", runs, MAX_RUNS, "runs")?;
        }
        if let Some(v) = &s.seed {
            seed = count(cx, "simulation.seed", v, 0)? as u64;
        }
        if let Some(v) = &s.replan_threshold {
            replan_threshold = Some(positive(cx, "simulation.replan_threshold", v)?);
        }
    }
    Ok(Built {
        name: f.name.clone().unwrap_or_else(|| "scenario".into()),
        problem,
        state_weight,
        control_weight,
        solver,
        runs,
        seed,
        replan_threshold,
    })
}
