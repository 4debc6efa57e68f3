//! Unit tests of the quadrotors and the 3D sensors: derivatives against
//! finite differences (the dynamics, the sensors and the covariance step),
//! exact hover, closed-form first steps, the planar quadrotor as the 3D one
//! restricted to a vertical plane, and bad input.

use crate::check;
use crate::sym::pack;
use crate::tests::{config, ensure, spd, vec_in};
use crate::*;
use nalgebra::{SVector, Vector2};
use proptest::prelude::*;

/// A planar quadrotor state: position, pitch within +-1.2 rad, velocities
/// and pitch rate.
fn planar_state() -> impl Strategy<Value = SVector<f64, 6>> {
    (vec_in::<2>(-3.0, 3.0), -1.2..1.2f64, vec_in::<3>(-2.0, 2.0))
        .prop_map(|(p, th, v)| SVector::from([p[0], p[1], th, v[0], v[1], v[2]]))
}

/// A 3D quadrotor state with roll and pitch within +-1.2 rad (away from
/// the Euler angles' singularity at pitch = +-pi/2) and any yaw.
fn quad_state() -> impl Strategy<Value = SVector<f64, 12>> {
    (
        vec_in::<3>(-3.0, 3.0),
        vec_in::<2>(-1.2, 1.2),
        -3.0..3.0f64,
        vec_in::<6>(-2.0, 2.0),
    )
        .prop_map(|(p, rp, yaw, v)| {
            SVector::from([
                p[0], p[1], p[2], rp[0], rp[1], yaw, v[0], v[1], v[2], v[3], v[4], v[5],
            ])
        })
}

#[test]
fn planar_quadrotor_derivatives() {
    let quad = PlanarQuadrotor::new(0.1);
    proptest!(config(48), |(x in planar_state(), u in vec_in::<2>(-2.0, 2.0))| {
        ensure(check::dynamics(&quad, &x, &u, &Default::default()))?;
    });
}

#[test]
fn quadrotor_derivatives() {
    // Torques of 0.05 N m on inertias of 0.0023 kg m^2: rates change by
    // up to 2 rad/s per 0.1 s step.
    let quad = Quadrotor::new(0.1);
    proptest!(config(48), |(x in quad_state(), thrust in -2.0..2.0f64, tau in vec_in::<3>(-0.05, 0.05))| {
        let u = SVector::from([thrust, tau[0], tau[1], tau[2]]);
        ensure(check::dynamics(&quad, &x, &u, &Default::default()))?;
    });
}

/// Landmarks with the test table's planar positions, at two heights.
const LANDMARKS3: [[f64; 3]; 2] = [[1.2, 0.4, 2.0], [4.0, 0.6, 0.5]];

fn away_horizontally<const N: usize>(x: &SVector<f64, N>) -> bool {
    LANDMARKS3
        .iter()
        .all(|l| (x[0] - l[0]).hypot(x[1] - l[1]) > 0.2)
}

#[test]
fn range_bearing_elevation_derivatives() {
    let absolute = RangeBearingElevation::new(LANDMARKS3.to_vec(), 0.01, 0.1);
    let relative = absolute.clone().with_heading(Some(5));
    proptest!(config(48), |(x in vec_in::<12>(-3.0, 5.0))| {
        prop_assume!(away_horizontally(&x));
        ensure(check::sensor(&absolute, &x, &Default::default()))?;
        ensure(check::sensor(&relative, &x, &Default::default()))?;
    });
}

#[test]
fn position_sensor3_derivatives() {
    let s = PositionSensor3::new([1.0, -2.0, 1.5], 0.05, 0.2);
    let moved = PositionSensor3::new([0.0, 0.5, 1.0], 0.02, 0.0).with_indices((3, 1, 0));
    proptest!(config(48), |(x in vec_in::<4>(-3.0, 5.0))| {
        ensure(check::sensor(&s, &x, &Default::default()))?;
        ensure(check::sensor(&moved, &x, &Default::default()))?;
    });
}

/// The stage vector `[x_{t-1}; u_{t-1}; P+_{t-1}; x_t]` at a random point.
fn stage_w<M: Dynamics<NX, NU>, const NX: usize, const NU: usize>(
    m: &M,
    xp: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    e: &[f64],
) -> Vec<f64> {
    let l = StageLayout { nx: NX, nu: NU };
    let xn = m.step(xp, u);
    let mut w = vec![0.0; l.len()];
    w[..NX].copy_from_slice(xp.as_slice());
    w[NX..NX + NU].copy_from_slice(u.as_slice());
    pack(&spd::<NX>(e), &mut w[l.p_prev()..l.x_next()]);
    w[l.x_next()..].copy_from_slice(xn.as_slice());
    w
}

#[test]
fn covariance_step_derivatives_planar_quadrotor() {
    let model = BeliefModel::new(
        PlanarQuadrotor::new(0.1),
        (
            RangeBearing::new(vec![[2.0, 2.5], [0.5, 0.0]], 0.01, 0.1),
            PositionSensor::new([4.0, 1.5], 0.05, 0.5),
        ),
        Noise::diagonal(0.7, [0.02; 6], [0.01, 0.01, 0.02, 0.01, 0.01, 0.03]),
    )
    .unwrap();
    proptest!(config(12), |(xp in planar_state(), u in vec_in::<2>(-1.0, 1.0),
                           e in proptest::collection::vec(-1.0..1.0f64, 36))| {
        let xn = model.dynamics().step(&xp, &u);
        prop_assume!((xn[0] - 2.0).hypot(xn[1] - 2.5) > 0.2 && (xn[0] - 0.5).hypot(xn[1]) > 0.2);
        let w = stage_w(model.dynamics(), &xp, &u, &e);
        ensure(check::covariance_step(&model, &w, &Default::default()))?;
    });
}

/// Runs `f` on a thread with a 32 MB stack: the nested-dual reference
/// derivatives of a 12-state covariance step need more than the 2 MB of a
/// test thread (about 3 MB).
fn big_stack(f: impl FnOnce() + Send + 'static) {
    std::thread::Builder::new()
        .stack_size(32 << 20)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap_or_else(|e| std::panic::resume_unwind(e));
}

#[test]
fn covariance_step_derivatives_quadrotor_with_3d_sensors() {
    big_stack(covariance_step_quadrotor);
}

fn covariance_step_quadrotor() {
    let model = BeliefModel::new(
        Quadrotor::new(0.1),
        (
            RangeBearingElevation::new(LANDMARKS3.to_vec(), 0.01, 0.1).with_heading(Some(5)),
            PositionSensor3::new([4.0, 1.0, 1.5], 0.05, 0.5),
        ),
        Noise::diagonal(1.0, [0.01; 12], [0.01; 12]),
    )
    .unwrap();
    // Each case compares several 106 x 106 Hessians: a few cases suffice.
    proptest!(config(3), |(xp in quad_state(), thrust in -1.0..1.0f64, tau in vec_in::<3>(-0.02, 0.02),
                          e in proptest::collection::vec(-1.0..1.0f64, 144))| {
        let u = SVector::from([thrust, tau[0], tau[1], tau[2]]);
        let xn = model.dynamics().step(&xp, &u);
        prop_assume!(away_horizontally(&xn));
        let w = stage_w(model.dynamics(), &xp, &u, &e);
        ensure(check::covariance_step(&model, &w, &Default::default()))?;
    });
}

#[test]
fn quadrotors_hover_exactly_at_zero_control() {
    let planar = PlanarQuadrotor::new(0.1);
    let x = SVector::<f64, 6>::from([0.3, 1.7, 0.0, 0.0, 0.0, 0.0]);
    let mut y = x;
    for _ in 0..1000 {
        y = planar.step(&y, &Vector2::zeros());
    }
    assert_eq!(y, x);
    // Through the dual numbers too: the planner's linearisation sees hover.
    let (f, _, _) = linearize(&planar, &x, &Vector2::zeros());
    assert_eq!(f, x);

    let quad = Quadrotor::new(0.05);
    for yaw in [0.0, 0.7, -2.9] {
        let mut x = SVector::<f64, 12>::zeros();
        x[0] = -1.0;
        x[1] = 2.0;
        x[2] = 1.5;
        x[5] = yaw;
        let mut y = x;
        for _ in 0..1000 {
            y = quad.step(&y, &SVector::zeros());
        }
        assert_eq!(y, x, "yaw {yaw}");
        let (f, _, _) = linearize(&quad, &x, &SVector::zeros());
        assert_eq!(f, x);
    }
}

#[test]
fn quadrotor_first_steps_in_closed_form() {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs());
    // Planar: a common thrust deviation d on both rotors accelerates
    // straight up at 2 d / m; a differential one spins at 2 d l / I.
    let pq = PlanarQuadrotor::new(0.1);
    let (dt, m, l, i) = (pq.dt, pq.mass, pq.arm_length, pq.inertia);
    let x0 = SVector::<f64, 6>::from([1.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
    let d = 0.3;
    let x1 = pq.step(&x0, &Vector2::new(d, d));
    let az = 2.0 * d / m;
    assert!(
        close(x1[4], az * dt) && close(x1[1], 2.0 + az * dt * dt),
        "{x1}"
    );
    assert!(x1[0] == 1.0 && x1[2] == 0.0 && x1[3] == 0.0 && x1[5] == 0.0);
    let x1 = pq.step(&x0, &Vector2::new(d, -d));
    let alpha = 2.0 * d * l / i;
    assert!(
        close(x1[5], alpha * dt) && close(x1[2], alpha * dt * dt),
        "{x1}"
    );
    // The thrust still balances gravity; the tilt acts from the next step:
    // pitched up (counter-clockwise), the thrust points to -x.
    assert!(x1[0] == 1.0 && x1[1] == 2.0 && x1[3] == 0.0 && x1[4] == 0.0);
    let x2 = pq.step(&x1, &Vector2::zeros());
    let g = pq.gravity;
    assert!(close(x2[3], -g * x1[2].sin() * dt), "{x2}");
    assert!(close(x2[4], g * (x1[2].cos() - 1.0) * dt), "{x2}");

    // 3D: a thrust deviation accelerates up at d / m; a roll torque spins
    // about x at tau / Ix.
    let q = Quadrotor::new(0.1);
    let mut x0 = SVector::<f64, 12>::zeros();
    x0[2] = 1.0;
    let x1 = q.step(&x0, &SVector::from([d, 0.0, 0.0, 0.0]));
    assert!(close(x1[8], d / q.mass * q.dt) && close(x1[2], 1.0 + d / q.mass * q.dt * q.dt));
    let tau = 0.01;
    let x1 = q.step(&x0, &SVector::from([0.0, tau, 0.0, 0.0]));
    let w = tau / q.inertia[0] * q.dt;
    assert!(close(x1[9], w) && close(x1[3], w * q.dt) && x1[4] == 0.0 && x1[5] == 0.0);
    // Yawed a quarter turn and pitched forward, the thrust points along +y.
    let mut x0 = SVector::<f64, 12>::zeros();
    x0[4] = 0.1;
    x0[5] = std::f64::consts::FRAC_PI_2;
    let x1 = q.step(&x0, &SVector::zeros());
    let g = q.gravity;
    assert!(x1[6].abs() < 1e-15, "{x1}");
    assert!(close(x1[7], g * 0.1f64.sin() * q.dt), "{x1}");
    assert!(close(x1[8], g * (0.1f64.cos() - 1.0) * q.dt), "{x1}");
    // Euler's equations: spinning about z and x at once couples into y.
    let mut x0 = SVector::<f64, 12>::zeros();
    x0[9] = 1.0;
    x0[11] = 2.0;
    let x1 = q.step(&x0, &SVector::zeros());
    let [ix, iy, iz] = q.inertia;
    assert!(close(x1[10], 2.0 * 1.0 * (iz - ix) / iy * q.dt), "{x1}");
}

/// The 3D quadrotor with no roll, yaw or sideways motion is the planar one
/// with `theta = -pitch` (the planar pitch turns from x to z, the 3D one
/// from z to x), collective thrust `u1 + u2` and `tau_y = -l (u1 - u2)`.
#[test]
fn quadrotor_in_a_vertical_plane_is_the_planar_quadrotor() {
    let pq = PlanarQuadrotor::new(0.1);
    let q = Quadrotor {
        inertia: [0.003, pq.inertia, 0.005],
        mass: pq.mass,
        ..Quadrotor::new(0.1)
    };
    proptest!(config(64), |(x in planar_state(), u in vec_in::<2>(-2.0, 2.0))| {
        let mut x3 = SVector::<f64, 12>::zeros();
        (x3[0], x3[2], x3[4], x3[6], x3[8], x3[10]) = (x[0], x[1], -x[2], x[3], x[4], -x[5]);
        let u3 = SVector::from([u[0] + u[1], 0.0, -pq.arm_length * (u[0] - u[1]), 0.0]);
        let (mut y, mut y3) = (x, x3);
        for _ in 0..5 {
            y = pq.step(&y, &u);
            y3 = q.step(&y3, &u3);
        }
        let back = [y3[0], y3[2], -y3[4], y3[6], y3[8], -y3[10]];
        for k in 0..6 {
            prop_assert!((back[k] - y[k]).abs() <= 1e-12 * (1.0 + y[k].abs()), "component {k}: {} vs {}", back[k], y[k]);
        }
        for k in [1, 3, 5, 7, 9, 11] {
            prop_assert!(y3[k] == 0.0, "component {k} left the plane: {}", y3[k]);
        }
    });
}

#[test]
fn quadrotor_bad_input_names_the_field() {
    let err = |e: ModelError| e.to_string();
    let pq = PlanarQuadrotor::new(0.1);
    let cases: [(PlanarQuadrotor, &str); 5] = [
        (
            PlanarQuadrotor { dt: 0.0, ..pq },
            "dt is 0 (it must be positive)",
        ),
        (
            PlanarQuadrotor { mass: -1.0, ..pq },
            "mass is -1 (it must be positive)",
        ),
        (
            PlanarQuadrotor {
                arm_length: f64::NAN,
                ..pq
            },
            "arm_length is NaN (it must be finite)",
        ),
        (
            PlanarQuadrotor { inertia: 0.0, ..pq },
            "inertia is 0 (it must be positive)",
        ),
        (
            PlanarQuadrotor {
                gravity: -9.81,
                ..pq
            },
            "gravity is -9.81 (it must be non-negative)",
        ),
    ];
    for (m, msg) in cases {
        assert_eq!(err(m.validate().unwrap_err()), msg);
    }
    assert!(PlanarQuadrotor { gravity: 0.0, ..pq }.validate().is_ok());
    let q = Quadrotor::new(0.1);
    let bad = Quadrotor {
        inertia: [0.1, -0.2, 0.1],
        ..q
    };
    assert_eq!(
        err(bad.validate().unwrap_err()),
        "inertia[1] is -0.2 (it must be positive)"
    );
    assert_eq!(
        err(Quadrotor { mass: 0.0, ..q }.validate().unwrap_err()),
        "mass is 0 (it must be positive)"
    );

    let rbe = RangeBearingElevation::new(vec![[1.0, 2.0, f64::INFINITY]], 0.01, 0.1);
    assert_eq!(
        err(Observation::<12>::validate(&rbe).unwrap_err()),
        "landmark 0 z is inf (it must be finite)"
    );
    let rbe = RangeBearingElevation::new(vec![], 0.01, 0.1);
    assert!(
        err(Observation::<12>::validate(&rbe).unwrap_err()).contains("no landmarks"),
        "{rbe:?}"
    );
    let rbe = RangeBearingElevation::new(vec![[1.0, 2.0, 3.0]], 0.01, 0.1).with_heading(Some(5));
    assert_eq!(
        err(Observation::<4>::validate(&rbe).unwrap_err()),
        "range-bearing-elevation heading index is state index 5, but the state has dimension 4"
    );
    let p3 = PositionSensor3::new([0.0; 3], 0.0, 0.1);
    assert_eq!(
        err(Observation::<12>::validate(&p3).unwrap_err()),
        "position3 sensor base_var is 0 (it must be positive)"
    );
    let e = BeliefModel::new(
        Point { dt: 0.1 },
        PositionSensor3::new([0.0; 3], 0.1, 0.1),
        Noise::diagonal(1.0, [0.01; 2], [0.01; 2]),
    )
    .unwrap_err();
    assert_eq!(
        err(e),
        "position3 sensor z index is state index 2, but the state has dimension 2"
    );
}

#[test]
fn quadrotor_straight_above_a_landmark_is_a_singular_measurement() {
    let model = BeliefModel::new(
        Quadrotor::new(0.1),
        RangeBearingElevation::new(vec![[1.0, 2.0, 0.0]], 0.01, 0.1),
        Noise::diagonal(1.0, [0.01; 12], [0.01; 12]),
    )
    .unwrap();
    let mut x0 = SVector::<f64, 12>::zeros();
    (x0[0], x0[1], x0[2]) = (1.0, 2.0, 3.0);
    let e = model.rollout(&x0, &[SVector::zeros()]).unwrap_err();
    assert!(
        e.to_string().starts_with(
            "at step 1: range-bearing-elevation sensor: the position (1, 2, 3) is straight above"
        ),
        "{e}"
    );
    // Beside it, the belief rolls out.
    x0[0] = 1.5;
    let traj = model.rollout(&x0, &vec![SVector::zeros(); 10]).unwrap();
    assert!(traj.posteriors[10].trace().is_finite());
}
