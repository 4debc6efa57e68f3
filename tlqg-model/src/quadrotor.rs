//! Quadrotors: the planar one (6 states) and the 3D one (12 states).
//!
//! Both are discretised by semi-implicit (symplectic) Euler: the rates and
//! velocities step first with the accelerations at the current state, then
//! the angles and positions step with the new rates and velocities. Their
//! controls are deviations from hover, so `u = 0` at rest (level attitude)
//! is an exact equilibrium, the planner's default guess `u = 0` is hover,
//! and the control ball `|u| <= r_u` bounds the deviation from it.

use crate::dynamics::Dynamics;
use crate::error::{ModelError, non_negative, positive};
use nalgebra::SVector;
use tlqg_ad::Scalar;

/// A bound on the distance the position moves in `horizon` steps of
/// semi-implicit Euler with accelerations at most `a_max`: with
/// `v_{t+1} = v_t + dt a_t` and `p_{t+1} = p_t + dt v_{t+1}`,
/// `p_K - p_0 = K dt v_0 + dt^2 sum_t (K - t) a_t`, so at most
/// `K dt |v_0| + dt^2 K (K + 1) / 2 a_max`.
fn euler_travel(dt: f64, horizon: usize, speed0: f64, a_max: f64) -> f64 {
    let k = horizon as f64;
    k * dt * speed0 + dt * dt * k * (k + 1.0) * 0.5 * a_max
}

/// A quadrotor in the vertical plane (Underactuated Robotics' planar
/// quadrotor): `x = (px, pz, theta, vx, vz, omega)` with `pz` up and the
/// pitch `theta` counter-clockwise from the `x` axis; `u = (u1, u2)`, the
/// thrusts (N) of the rotor on the body's `+x` side and of the one on its
/// `-x` side, **as deviations from hover** (each rotor hovers at
/// `mass * gravity / 2`).
///
/// With the specific thrust `a_T = gravity + (u1 + u2) / mass`, the
/// continuous dynamics are `vx' = -a_T sin(theta)`,
/// `vz' = a_T cos(theta) - gravity`,
/// `omega' = arm_length (u1 - u2) / inertia`, discretised by semi-implicit
/// Euler (rates and velocities first, then the pitch and the position with
/// the new ones). At rest with `theta = 0`, `u = 0` hovers exactly.
///
/// The planar position for keep-out zones and sensors is `(px, pz)`
/// (indices 0 and 1), and the pitch (index 2) is the heading of
/// range-bearing sensors (bearings relative to the body's `x` axis).
///
/// ```
/// use tlqg_model::{Dynamics, PlanarQuadrotor};
/// use nalgebra::{SVector, Vector2};
/// let quad = PlanarQuadrotor::new(0.1);
/// let hover = SVector::<f64, 6>::from([1.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
/// assert_eq!(quad.step(&hover, &Vector2::zeros()), hover);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarQuadrotor {
    /// Time step (s).
    pub dt: f64,
    /// Mass (kg); default 0.486.
    pub mass: f64,
    /// Distance from the centre to each rotor (m); default 0.25.
    pub arm_length: f64,
    /// Moment of inertia about the pitch axis (kg m^2); default 0.00383.
    pub inertia: f64,
    /// Gravitational acceleration (m/s^2, `>= 0`); default 9.81.
    pub gravity: f64,
}

impl PlanarQuadrotor {
    /// A planar quadrotor with time step `dt` and the parameters of
    /// Underactuated Robotics' (and Drake's) planar quadrotor: mass 0.486 kg,
    /// arm length 0.25 m, inertia 0.00383 kg m^2, gravity 9.81 m/s^2.
    pub fn new(dt: f64) -> Self {
        Self {
            dt,
            mass: 0.486,
            arm_length: 0.25,
            inertia: 0.00383,
            gravity: 9.81,
        }
    }

    /// Each rotor's thrust at hover, `mass * gravity / 2` (N): the absolute
    /// thrusts are this plus the controls.
    pub fn hover_thrust(&self) -> f64 {
        0.5 * self.mass * self.gravity
    }
}

impl Dynamics<6, 2> for PlanarQuadrotor {
    fn step<D: Scalar>(&self, x: &SVector<D, 6>, u: &SVector<D, 2>) -> SVector<D, 6> {
        let dt = self.dt;
        let (s, c) = x[2].sin_cos();
        // Specific thrust: exactly `gravity` at u = 0, so hover is exact.
        let a_t = (u[0] + u[1]) * (1.0 / self.mass) + self.gravity;
        let alpha = (u[0] - u[1]) * (self.arm_length / self.inertia);
        let vx = x[3] - a_t * s * dt;
        let vz = x[4] + (a_t * c - self.gravity) * dt;
        let omega = x[5] + alpha * dt;
        SVector::from([
            x[0] + vx * dt,
            x[1] + vz * dt,
            x[2] + omega * dt,
            vx,
            vz,
            omega,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn heading_index(&self) -> Option<usize> {
        Some(2)
    }
    fn validate(&self) -> Result<(), ModelError> {
        positive(|| "dt".into(), self.dt)?;
        positive(|| "mass".into(), self.mass)?;
        positive(|| "arm_length".into(), self.arm_length)?;
        positive(|| "inertia".into(), self.inertia)?;
        non_negative(|| "gravity".into(), self.gravity)
    }
    fn name(&self) -> &str {
        "planar_quadrotor"
    }
    /// The acceleration is at most `|a_T| + gravity <= 2 gravity + sqrt(2) r_u / mass`
    /// (`|u1 + u2| <= sqrt(2) |u|`); see the semi-implicit Euler bound
    /// `K dt |v_0| + dt^2 K (K + 1) / 2 a_max`.
    fn max_travel(&self, x0: &SVector<f64, 6>, horizon: usize, control_radius: f64) -> Option<f64> {
        let a_max = 2.0 * self.gravity + std::f64::consts::SQRT_2 * control_radius / self.mass;
        Some(euler_travel(self.dt, horizon, x0[3].hypot(x0[4]), a_max))
    }
}

/// A quadrotor in 3D: `x = (px, py, pz, roll, pitch, yaw, vx, vy, vz, p, q, r)`
/// with `pz` up, the Euler angles in Z-Y-X order (yaw, then pitch, then
/// roll: `R = Rz(yaw) Ry(pitch) Rx(roll)` maps body to world) and `(p, q, r)`
/// the body angular rates; `u = (thrust, tau_x, tau_y, tau_z)`, the collective
/// thrust (N) **as a deviation from hover** (`mass * gravity`) and the body
/// torques (N m; zero at hover).
///
/// With the specific thrust `a_T = gravity + u_0 / mass`, the continuous
/// dynamics are `v' = a_T R e_z - gravity e_z`,
/// `I w' = tau - w x (I w)` (diagonal `I`), and the Euler-angle rates
/// `roll' = p + (sin(roll) q + cos(roll) r) tan(pitch)`,
/// `pitch' = cos(roll) q - sin(roll) r`,
/// `yaw' = (sin(roll) q + cos(roll) r) / cos(pitch)`, discretised by
/// semi-implicit Euler (rates and velocities first, then the angles and the
/// position with the new ones). At rest with zero roll and pitch (any yaw),
/// `u = 0` hovers exactly. The Euler angles are singular at
/// `pitch = +-pi/2` (gimbal lock): the model is for attitudes away from it.
///
/// The planar position for keep-out zones (vertical columns) and planar
/// sensors is `(px, py)` (indices 0 and 1); the yaw (index 5) is the heading
/// of range-bearing sensors.
///
/// ```
/// use tlqg_model::{Dynamics, Quadrotor};
/// use nalgebra::SVector;
/// let quad = Quadrotor::new(0.05);
/// let mut hover = SVector::<f64, 12>::zeros();
/// hover[2] = 1.5;
/// hover[5] = 0.7; // any yaw
/// assert_eq!(quad.step(&hover, &SVector::zeros()), hover);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadrotor {
    /// Time step (s).
    pub dt: f64,
    /// Mass (kg); default 0.5.
    pub mass: f64,
    /// Diagonal of the inertia matrix about the body axes (kg m^2); default
    /// `[0.0023, 0.0023, 0.004]`.
    pub inertia: [f64; 3],
    /// Gravitational acceleration (m/s^2, `>= 0`); default 9.81.
    pub gravity: f64,
}

impl Quadrotor {
    /// A quadrotor with time step `dt` and the parameters of Drake's
    /// quadrotor example (after Mellinger and Kumar): mass 0.5 kg, inertia
    /// `diag(0.0023, 0.0023, 0.004)` kg m^2, gravity 9.81 m/s^2.
    pub fn new(dt: f64) -> Self {
        Self {
            dt,
            mass: 0.5,
            inertia: [0.0023, 0.0023, 0.004],
            gravity: 9.81,
        }
    }

    /// The thrust at hover, `mass * gravity` (N): the absolute thrust is
    /// this plus `u_0`.
    pub fn hover_thrust(&self) -> f64 {
        self.mass * self.gravity
    }
}

impl Dynamics<12, 4> for Quadrotor {
    fn step<D: Scalar>(&self, x: &SVector<D, 12>, u: &SVector<D, 4>) -> SVector<D, 12> {
        let dt = self.dt;
        let [ix, iy, iz] = self.inertia;
        let (sr, cr) = x[3].sin_cos();
        let (sp, cp) = x[4].sin_cos();
        let (sy, cy) = x[5].sin_cos();
        let (p, q, r) = (x[9], x[10], x[11]);
        // Body rates: Euler's equations with a diagonal inertia.
        let p1 = p + (u[1] + q * r * (iy - iz)) * (dt / ix);
        let q1 = q + (u[2] + r * p * (iz - ix)) * (dt / iy);
        let r1 = r + (u[3] + p * q * (ix - iy)) * (dt / iz);
        // Euler-angle rates at the current angles, with the new body rates.
        let w = sr * q1 + cr * r1;
        let roll = x[3] + (p1 + w * sp / cp) * dt;
        let pitch = x[4] + (cr * q1 - sr * r1) * dt;
        let yaw = x[5] + w / cp * dt;
        // Specific thrust along the body z axis `R e_z`: exactly `gravity`
        // at u = 0, and `R e_z = e_z` exactly at zero roll and pitch.
        let a_t = u[0] * (1.0 / self.mass) + self.gravity;
        let vx = x[6] + a_t * (cy * sp * cr + sy * sr) * dt;
        let vy = x[7] + a_t * (sy * sp * cr - cy * sr) * dt;
        let vz = x[8] + (a_t * cp * cr - self.gravity) * dt;
        SVector::from([
            x[0] + vx * dt,
            x[1] + vy * dt,
            x[2] + vz * dt,
            roll,
            pitch,
            yaw,
            vx,
            vy,
            vz,
            p1,
            q1,
            r1,
        ])
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn heading_index(&self) -> Option<usize> {
        Some(5)
    }
    fn is_angle(&self, i: usize) -> bool {
        (3..6).contains(&i)
    }
    fn validate(&self) -> Result<(), ModelError> {
        positive(|| "dt".into(), self.dt)?;
        positive(|| "mass".into(), self.mass)?;
        for (i, &v) in self.inertia.iter().enumerate() {
            positive(|| format!("inertia[{i}]"), v)?;
        }
        non_negative(|| "gravity".into(), self.gravity)
    }
    fn name(&self) -> &str {
        "quadrotor"
    }
    /// The acceleration is at most `|a_T| + gravity <= 2 gravity + r_u / mass`;
    /// see the semi-implicit Euler bound `K dt |v_0| + dt^2 K (K + 1) / 2 a_max`
    /// (a bound on the 3D travel, so on the planar one too).
    fn max_travel(
        &self,
        x0: &SVector<f64, 12>,
        horizon: usize,
        control_radius: f64,
    ) -> Option<f64> {
        let a_max = 2.0 * self.gravity + control_radius / self.mass;
        let speed0 = (x0[6] * x0[6] + x0[7] * x0[7] + x0[8] * x0[8]).sqrt();
        Some(euler_travel(self.dt, horizon, speed0, a_max))
    }
}
