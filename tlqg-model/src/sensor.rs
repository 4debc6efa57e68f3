//! Measurement models `z = h(x) + v`, `v ~ N(0, eps^2 Sigma_v(x))`, and the
//! built-in sensors.

use crate::error::{ModelError, finite, non_negative, positive};
use nalgebra::{DMatrix, DVector, SVector};
use tlqg_ad::{Dual1, Scalar, seed_block, write_lanes};

/// A sensor with `nz` measurement components, each with its own noise
/// variance that may depend on the state (a diagonal `Sigma_v(x)`: the
/// components' noises are independent, which is what lets the Kalman update
/// process them one at a time at `O(nz nx^2)` cost).
///
/// The number of components is known at run time (a sensor with any number
/// of landmarks). Write [`measure`](Self::measure) and
/// [`noise_var`](Self::noise_var) once, generic over the scalar; the
/// library derives `H = dh/dx` from them.
pub trait Observation<const NX: usize> {
    /// Number of measurement components `nz`.
    fn nz(&self) -> usize;

    /// Measurement component `i < nz` of `h(x)`. (For bearings use
    /// [`tlqg_ad::atan2`], whose derivatives are exact where `x = 0`.)
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D;

    /// Noise variance of component `i` at `x`: entry `(i, i)` of `Sigma_v(x)`
    /// (the actual variance is `eps^2` times this).
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D;

    /// Whether component `i` is an angle (its innovation is wrapped to
    /// `(-pi, pi]`). Default: no.
    fn is_angle(&self, _i: usize) -> bool {
        false
    }

    /// Where `h` is not differentiable at `x` (for instance a range-bearing
    /// sensor on its own landmark: range 0, bearing undefined), why; the
    /// planner and the belief rollout then stop there with this reason
    /// instead of propagating NaN, and the EKF skips the update. Default:
    /// nowhere.
    fn singularity(&self, _x: &SVector<f64, NX>) -> Option<String> {
        None
    }

    /// Points of the plane (in the sensor's own position components) near
    /// which this sensor measures best: landmarks, beacons. The planner's
    /// multistart tries a path through the neighbourhood of each (see
    /// `tlqg_solve::Settings::multistart`). Default: none.
    fn beacons(&self) -> Vec<[f64; 2]> {
        Vec::new()
    }

    /// Checks the sensor's parameters.
    fn validate(&self) -> Result<(), ModelError> {
        if self.nz() == 0 {
            return Err(ModelError::EmptySensor {
                what: "sensor".into(),
            });
        }
        Ok(())
    }
}

/// `h(x)`, `H = dh/dx` (`nz x NX`) and `Sigma_v(x)`'s diagonal at a point.
pub fn linearize_sensor<S: Observation<NX> + ?Sized, const NX: usize>(
    sensor: &S,
    x: &SVector<f64, NX>,
) -> (DVector<f64>, DMatrix<f64>, DVector<f64>) {
    let nz = sensor.nz();
    let mut z = DVector::zeros(nz);
    let mut h = DMatrix::zeros(nz, NX);
    let mut var = DVector::zeros(nz);
    let mut row = [0.0; NX];
    for i in 0..nz {
        var[i] = sensor.noise_var(i, x);
        for c in 0..tlqg_ad::n_chunks(NX) {
            let y: Dual1 = sensor.measure(i, &seed_block(x, 0, c));
            z[i] = y.re;
            write_lanes(&y, c, &mut row);
        }
        for j in 0..NX {
            h[(i, j)] = row[j];
        }
    }
    (z, h, var)
}

pub(crate) fn check_index(what: &str, index: usize, nx: usize) -> Result<(), ModelError> {
    if index < nx {
        Ok(())
    } else {
        Err(ModelError::StateIndex {
            what: what.into(),
            index,
            nx,
        })
    }
}

/// Relative distance to a landmark below which [`RangeBearing`] reports a
/// [singularity](Observation::singularity).
pub const LANDMARK_CONTACT: f64 = 1e-9;

/// Range and bearing to each landmark `l_i`:
/// `z = (|l_i - p|, atan2(l_iy - py, l_ix - px) - theta)` per landmark, with
/// noise variance `base_var + var_per_dist2 * |l_i - p|^2` on both (problem.md).
///
/// With no heading index the bearing is absolute (for models without a
/// heading, such as [`Point`](crate::Point)). The range is not
/// differentiable at a landmark's own position.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeBearing {
    /// Landmark positions.
    pub landmarks: Vec<[f64; 2]>,
    /// Noise variance at the landmark.
    pub base_var: f64,
    /// Added variance per squared distance.
    pub var_per_dist2: f64,
    /// State indices of `(px, py)`.
    pub position: (usize, usize),
    /// State index of the heading `theta`, if any.
    pub heading: Option<usize>,
}

impl RangeBearing {
    /// A sensor for a state `(px, py, theta, ..)`: position `(0, 1)`, heading 2.
    pub fn new(landmarks: Vec<[f64; 2]>, base_var: f64, var_per_dist2: f64) -> Self {
        Self {
            landmarks,
            base_var,
            var_per_dist2,
            position: (0, 1),
            heading: Some(2),
        }
    }

    /// The same sensor with another heading index (`None`: absolute bearings).
    pub fn with_heading(mut self, heading: Option<usize>) -> Self {
        self.heading = heading;
        self
    }

    #[inline]
    fn offset<D: Scalar, const NX: usize>(&self, i: usize, x: &SVector<D, NX>) -> (D, D) {
        let l = self.landmarks[i / 2];
        (
            D::from(l[0]) - x[self.position.0],
            D::from(l[1]) - x[self.position.1],
        )
    }
}

impl<const NX: usize> Observation<NX> for RangeBearing {
    fn nz(&self) -> usize {
        2 * self.landmarks.len()
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (dx, dy) = self.offset(i, x);
        if i.is_multiple_of(2) {
            (dx * dx + dy * dy).sqrt()
        } else {
            let b = tlqg_ad::atan2(dy, dx);
            match self.heading {
                Some(h) => b - x[h],
                None => b,
            }
        }
    }
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (dx, dy) = self.offset(i, x);
        (dx * dx + dy * dy) * self.var_per_dist2 + self.base_var
    }
    fn is_angle(&self, i: usize) -> bool {
        i % 2 == 1
    }
    /// The landmarks, where the noise grows with the distance.
    fn beacons(&self) -> Vec<[f64; 2]> {
        if self.var_per_dist2 > 0.0 {
            self.landmarks.clone()
        } else {
            Vec::new()
        }
    }
    fn singularity(&self, x: &SVector<f64, NX>) -> Option<String> {
        let (px, py) = (x[self.position.0], x[self.position.1]);
        self.landmarks.iter().enumerate().find_map(|(j, l)| {
            let r = (l[0] - px).hypot(l[1] - py);
            // Below this the bearing's derivative (1/r) is not meaningful.
            (r <= LANDMARK_CONTACT * (1.0 + l[0].abs().max(l[1].abs()))).then(|| {
                format!(
                    "range-bearing sensor: the position ({px}, {py}) is on landmark {j} at ({}, {}) (range {r:e}: the bearing is undefined there)",
                    l[0], l[1]
                )
            })
        })
    }
    fn validate(&self) -> Result<(), ModelError> {
        if self.landmarks.is_empty() {
            return Err(ModelError::NoLandmarks);
        }
        for (k, l) in self.landmarks.iter().enumerate() {
            finite(|| format!("landmark {k} x"), l[0])?;
            finite(|| format!("landmark {k} y"), l[1])?;
        }
        positive(|| "range-bearing base_var".into(), self.base_var)?;
        non_negative(|| "range-bearing var_per_dist2".into(), self.var_per_dist2)?;
        check_index("range-bearing position x index", self.position.0, NX)?;
        check_index("range-bearing position y index", self.position.1, NX)?;
        if let Some(h) = self.heading {
            check_index("range-bearing heading index", h, NX)?;
        }
        Ok(())
    }
}

/// A position sensor (GPS-like): `z = (px, py)` with noise variance
/// `base_var + var_per_dist2 * |p - light|^2`, best near the "light" point.
#[derive(Clone, Debug, PartialEq)]
pub struct PositionSensor {
    /// The point where the sensor is best.
    pub light: [f64; 2],
    /// Noise variance at the light.
    pub base_var: f64,
    /// Added variance per squared distance from the light.
    pub var_per_dist2: f64,
    /// State indices of `(px, py)`.
    pub position: (usize, usize),
}

impl PositionSensor {
    /// A sensor of state components `(0, 1)`.
    pub fn new(light: [f64; 2], base_var: f64, var_per_dist2: f64) -> Self {
        Self {
            light,
            base_var,
            var_per_dist2,
            position: (0, 1),
        }
    }
}

impl<const NX: usize> Observation<NX> for PositionSensor {
    fn nz(&self) -> usize {
        2
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        if i == 0 {
            x[self.position.0]
        } else {
            x[self.position.1]
        }
    }
    fn noise_var<D: Scalar>(&self, _i: usize, x: &SVector<D, NX>) -> D {
        let dx = x[self.position.0] - self.light[0];
        let dy = x[self.position.1] - self.light[1];
        (dx * dx + dy * dy) * self.var_per_dist2 + self.base_var
    }
    /// The light, where the noise grows with the distance.
    fn beacons(&self) -> Vec<[f64; 2]> {
        if self.var_per_dist2 > 0.0 {
            vec![self.light]
        } else {
            Vec::new()
        }
    }
    fn validate(&self) -> Result<(), ModelError> {
        finite(|| "position sensor light x".into(), self.light[0])?;
        finite(|| "position sensor light y".into(), self.light[1])?;
        positive(|| "position sensor base_var".into(), self.base_var)?;
        non_negative(
            || "position sensor var_per_dist2".into(),
            self.var_per_dist2,
        )?;
        check_index("position sensor x index", self.position.0, NX)?;
        check_index("position sensor y index", self.position.1, NX)
    }
}

/// A linear sensor `z = C x + v` with constant noise variances.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSensor<const NX: usize> {
    rows: Vec<SVector<f64, NX>>,
    var: Vec<f64>,
}

impl<const NX: usize> LinearSensor<NX> {
    /// `C` is `nz x NX`; `var` holds the `nz` noise variances.
    pub fn new(c: &DMatrix<f64>, var: &[f64]) -> Result<Self, ModelError> {
        if c.ncols() != NX {
            return Err(ModelError::Dimension {
                what: "C columns".into(),
                expected: NX,
                got: c.ncols(),
            });
        }
        if var.len() != c.nrows() {
            return Err(ModelError::Dimension {
                what: "linear sensor variances".into(),
                expected: c.nrows(),
                got: var.len(),
            });
        }
        let s = Self {
            rows: (0..c.nrows())
                .map(|i| c.row(i).transpose().fixed_rows::<NX>(0).into())
                .collect(),
            var: var.to_vec(),
        };
        s.validate()?;
        Ok(s)
    }

    /// The matrix `C`.
    pub fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.rows.len(), NX, |i, j| self.rows[i][j])
    }
}

impl<const NX: usize> Observation<NX> for LinearSensor<NX> {
    fn nz(&self) -> usize {
        self.rows.len()
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let r = &self.rows[i];
        (0..NX).fold(D::from(0.0), |acc, j| acc + x[j] * r[j])
    }
    fn noise_var<D: Scalar>(&self, i: usize, _x: &SVector<D, NX>) -> D {
        D::from(self.var[i])
    }
    fn validate(&self) -> Result<(), ModelError> {
        if self.rows.is_empty() {
            return Err(ModelError::EmptySensor {
                what: "linear sensor".into(),
            });
        }
        for (i, r) in self.rows.iter().enumerate() {
            for j in 0..NX {
                finite(|| format!("linear sensor C[{i}][{j}]"), r[j])?;
            }
            positive(|| format!("linear sensor variance {i}"), self.var[i])?;
        }
        Ok(())
    }
}

/// Several sensors of one type stacked into one (components in order).
/// For sensors of different types, stack an enum of them (the root package's
/// scenario sensors do) or use a tuple `(A, B)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Composite<S>(pub Vec<S>);

impl<S> Composite<S> {
    fn locate<const NX: usize>(&self, mut i: usize) -> (&S, usize)
    where
        S: Observation<NX>,
    {
        for s in &self.0 {
            let n = s.nz();
            if i < n {
                return (s, i);
            }
            i -= n;
        }
        panic!("measurement component out of range")
    }
}

impl<S: Observation<NX>, const NX: usize> Observation<NX> for Composite<S> {
    fn nz(&self) -> usize {
        self.0.iter().map(|s| s.nz()).sum()
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (s, j) = self.locate(i);
        s.measure(j, x)
    }
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (s, j) = self.locate(i);
        s.noise_var(j, x)
    }
    fn is_angle(&self, i: usize) -> bool {
        let (s, j) = self.locate(i);
        s.is_angle(j)
    }
    fn singularity(&self, x: &SVector<f64, NX>) -> Option<String> {
        self.0.iter().find_map(|s| s.singularity(x))
    }
    fn beacons(&self) -> Vec<[f64; 2]> {
        self.0.iter().flat_map(|s| s.beacons()).collect()
    }
    fn validate(&self) -> Result<(), ModelError> {
        if self.0.is_empty() {
            return Err(ModelError::EmptySensor {
                what: "composite sensor".into(),
            });
        }
        self.0.iter().try_for_each(|s| s.validate())
    }
}

impl<A: Observation<NX>, B: Observation<NX>, const NX: usize> Observation<NX> for (A, B) {
    fn nz(&self) -> usize {
        self.0.nz() + self.1.nz()
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let n = self.0.nz();
        if i < n {
            self.0.measure(i, x)
        } else {
            self.1.measure(i - n, x)
        }
    }
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let n = self.0.nz();
        if i < n {
            self.0.noise_var(i, x)
        } else {
            self.1.noise_var(i - n, x)
        }
    }
    fn is_angle(&self, i: usize) -> bool {
        let n = self.0.nz();
        if i < n {
            self.0.is_angle(i)
        } else {
            self.1.is_angle(i - n)
        }
    }
    fn singularity(&self, x: &SVector<f64, NX>) -> Option<String> {
        self.0.singularity(x).or_else(|| self.1.singularity(x))
    }
    fn beacons(&self) -> Vec<[f64; 2]> {
        let mut b = self.0.beacons();
        b.extend(self.1.beacons());
        b
    }
    fn validate(&self) -> Result<(), ModelError> {
        self.0.validate()?;
        self.1.validate()
    }
}
