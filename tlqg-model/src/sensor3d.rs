//! Sensors in 3D: range, bearing and elevation to landmarks, and a 3D
//! position fix near a light.

use crate::error::{ModelError, finite, non_negative, positive};
use crate::sensor::{LANDMARK_CONTACT, Observation, check_index};
use nalgebra::SVector;
use tlqg_ad::Scalar;

/// Range, bearing and elevation to each landmark `l_i = (lx, ly, lz)`, three
/// components per landmark in that order: with `d = l_i - p`,
/// `range = |d|`, `bearing = atan2(dy, dx) - yaw` (absolute without a
/// heading index) and `elevation = atan2(dz, |(dx, dy)|)`, each with noise
/// variance `base_var + var_per_dist2 * |d|^2` (like
/// [`RangeBearing`](crate::RangeBearing), in 3D).
///
/// The bearing and the elevation are not differentiable where the position
/// is straight above or below a landmark (or on it): there the sensor
/// reports a [singularity](Observation::singularity).
///
/// ```
/// use tlqg_model::{Observation, RangeBearingElevation};
/// use nalgebra::SVector;
/// let s = RangeBearingElevation::new(vec![[3.0, 4.0, 12.0]], 0.01, 0.1);
/// let x = SVector::<f64, 12>::zeros();
/// assert_eq!(Observation::<12>::nz(&s), 3);
/// assert!((s.measure(0, &x) - 13.0).abs() < 1e-12);
/// assert!((s.measure(2, &x) - 12.0f64.atan2(5.0)).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct RangeBearingElevation {
    /// Landmark positions `[x, y, z]`.
    pub landmarks: Vec<[f64; 3]>,
    /// Noise variance at the landmark.
    pub base_var: f64,
    /// Added variance per squared distance.
    pub var_per_dist2: f64,
    /// State indices of `(px, py, pz)`.
    pub position: (usize, usize, usize),
    /// State index of the heading (yaw) the bearing is relative to, if any.
    pub heading: Option<usize>,
}

impl RangeBearingElevation {
    /// A sensor of the position at state indices `(0, 1, 2)` with absolute
    /// bearings (see [`with_heading`](Self::with_heading); a
    /// [`Quadrotor`](crate::Quadrotor)'s yaw is index 5).
    pub fn new(landmarks: Vec<[f64; 3]>, base_var: f64, var_per_dist2: f64) -> Self {
        Self {
            landmarks,
            base_var,
            var_per_dist2,
            position: (0, 1, 2),
            heading: None,
        }
    }

    /// The same sensor with bearings relative to state `heading` (`None`:
    /// absolute bearings).
    pub fn with_heading(mut self, heading: Option<usize>) -> Self {
        self.heading = heading;
        self
    }

    /// The same sensor of the position at other state indices.
    pub fn with_indices(mut self, position: (usize, usize, usize)) -> Self {
        self.position = position;
        self
    }

    #[inline]
    fn offset<D: Scalar, const NX: usize>(&self, i: usize, x: &SVector<D, NX>) -> (D, D, D) {
        let l = self.landmarks[i / 3];
        (
            D::from(l[0]) - x[self.position.0],
            D::from(l[1]) - x[self.position.1],
            D::from(l[2]) - x[self.position.2],
        )
    }
}

impl<const NX: usize> Observation<NX> for RangeBearingElevation {
    fn nz(&self) -> usize {
        3 * self.landmarks.len()
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (dx, dy, dz) = self.offset(i, x);
        match i % 3 {
            0 => (dx * dx + dy * dy + dz * dz).sqrt(),
            1 => {
                let b = tlqg_ad::atan2(dy, dx);
                match self.heading {
                    Some(h) => b - x[h],
                    None => b,
                }
            }
            _ => tlqg_ad::atan2(dz, (dx * dx + dy * dy).sqrt()),
        }
    }
    fn noise_var<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        let (dx, dy, dz) = self.offset(i, x);
        (dx * dx + dy * dy + dz * dz) * self.var_per_dist2 + self.base_var
    }
    /// The bearings (the elevation lies in `[-pi/2, pi/2]` and never wraps).
    fn is_angle(&self, i: usize) -> bool {
        i % 3 == 1
    }
    fn singularity(&self, x: &SVector<f64, NX>) -> Option<String> {
        let (px, py, pz) = (x[self.position.0], x[self.position.1], x[self.position.2]);
        self.landmarks.iter().enumerate().find_map(|(j, l)| {
            let rh = (l[0] - px).hypot(l[1] - py);
            let scale = 1.0 + l[0].abs().max(l[1].abs());
            (rh <= LANDMARK_CONTACT * scale).then(|| {
                format!(
                    "range-bearing-elevation sensor: the position ({px}, {py}, {pz}) is straight above, below or on landmark {j} at ({}, {}, {}) (horizontal range {rh:e}: the bearing is undefined there)",
                    l[0], l[1], l[2]
                )
            })
        })
    }
    /// The landmarks' horizontal positions, where the noise grows with the distance.
    fn beacons(&self) -> Vec<[f64; 2]> {
        if self.var_per_dist2 > 0.0 {
            self.landmarks.iter().map(|l| [l[0], l[1]]).collect()
        } else {
            Vec::new()
        }
    }
    fn validate(&self) -> Result<(), ModelError> {
        if self.landmarks.is_empty() {
            return Err(ModelError::EmptySensor {
                what: "the range-bearing-elevation sensor (it has no landmarks)".into(),
            });
        }
        for (k, l) in self.landmarks.iter().enumerate() {
            for (c, name) in ["x", "y", "z"].iter().enumerate() {
                finite(|| format!("landmark {k} {name}"), l[c])?;
            }
        }
        positive(|| "range-bearing-elevation base_var".into(), self.base_var)?;
        non_negative(
            || "range-bearing-elevation var_per_dist2".into(),
            self.var_per_dist2,
        )?;
        let (a, b, c) = self.position;
        check_index("range-bearing-elevation position x index", a, NX)?;
        check_index("range-bearing-elevation position y index", b, NX)?;
        check_index("range-bearing-elevation position z index", c, NX)?;
        if let Some(h) = self.heading {
            check_index("range-bearing-elevation heading index", h, NX)?;
        }
        Ok(())
    }
}

/// A 3D position sensor (GPS-like): `z = (px, py, pz)` with noise variance
/// `base_var + var_per_dist2 * |p - light|^2` on each component, best near
/// the "light" point (a beacon); [`PositionSensor`](crate::PositionSensor)
/// in 3D.
#[derive(Clone, Debug, PartialEq)]
pub struct PositionSensor3 {
    /// The point `[x, y, z]` where the sensor is best.
    pub light: [f64; 3],
    /// Noise variance at the light.
    pub base_var: f64,
    /// Added variance per squared distance from the light.
    pub var_per_dist2: f64,
    /// State indices of `(px, py, pz)`.
    pub position: (usize, usize, usize),
}

impl PositionSensor3 {
    /// A sensor of state components `(0, 1, 2)`.
    pub fn new(light: [f64; 3], base_var: f64, var_per_dist2: f64) -> Self {
        Self {
            light,
            base_var,
            var_per_dist2,
            position: (0, 1, 2),
        }
    }

    /// The same sensor of the position at other state indices.
    pub fn with_indices(mut self, position: (usize, usize, usize)) -> Self {
        self.position = position;
        self
    }
}

impl<const NX: usize> Observation<NX> for PositionSensor3 {
    fn nz(&self) -> usize {
        3
    }
    fn measure<D: Scalar>(&self, i: usize, x: &SVector<D, NX>) -> D {
        match i {
            0 => x[self.position.0],
            1 => x[self.position.1],
            _ => x[self.position.2],
        }
    }
    fn noise_var<D: Scalar>(&self, _i: usize, x: &SVector<D, NX>) -> D {
        let dx = x[self.position.0] - self.light[0];
        let dy = x[self.position.1] - self.light[1];
        let dz = x[self.position.2] - self.light[2];
        (dx * dx + dy * dy + dz * dz) * self.var_per_dist2 + self.base_var
    }
    /// The light's horizontal position, where the noise grows with the distance.
    fn beacons(&self) -> Vec<[f64; 2]> {
        if self.var_per_dist2 > 0.0 {
            vec![[self.light[0], self.light[1]]]
        } else {
            Vec::new()
        }
    }
    fn validate(&self) -> Result<(), ModelError> {
        for (c, name) in ["x", "y", "z"].iter().enumerate() {
            finite(|| format!("position3 sensor light {name}"), self.light[c])?;
        }
        positive(|| "position3 sensor base_var".into(), self.base_var)?;
        non_negative(
            || "position3 sensor var_per_dist2".into(),
            self.var_per_dist2,
        )?;
        let (a, b, c) = self.position;
        check_index("position3 sensor x index", a, NX)?;
        check_index("position3 sensor y index", b, NX)?;
        check_index("position3 sensor z index", c, NX)
    }
}
