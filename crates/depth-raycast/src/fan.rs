//! A horizontal fan of rays (a 2-D lidar) for nearest-obstacle features.

use nalgebra::{Point3, Unit, Vector3};

use crate::error::{RaycastError, finite};
use crate::scene::{Ray, Scene};

/// `count` rays in the horizontal (world `z = const`) plane, at angles measured
/// counter-clockwise from the heading `yaw` (radians, from world `+x` towards `+y`).
///
/// With `span >= 2*pi` the rays are spread evenly over the full circle, ray `k` at
/// `yaw + 2*pi*k/count` (ray 0 straight ahead). With a smaller span they run from `yaw - span/2`
/// to `yaw + span/2` inclusive (a single ray points straight ahead).
///
/// `Default` is the I-TD3 state's fan (docs/papers.md §1): 16 rays over the full circle (ours: the
/// paper does not give the span), range 10 m (paper), normalized (paper).
#[derive(Debug, Clone, PartialEq)]
pub struct RayFan {
    range: f64,
    normalize: bool,
    /// (cos, sin) of each ray's angle relative to the heading.
    angles: Vec<(f64, f64)>,
}

impl Default for RayFan {
    fn default() -> Self {
        Self::new(16, std::f64::consts::TAU, 10.0, true).expect("valid defaults")
    }
}

impl RayFan {
    /// A fan of `count >= 1` rays over `span` radians (`> 0`; `>= 2*pi` for a full circle),
    /// reaching `range > 0` metres, normalized to `[0, 1]` by `range` if `normalize`.
    pub fn new(count: usize, span: f64, range: f64, normalize: bool) -> Result<Self, RaycastError> {
        if count == 0 || count > 1 << 20 {
            return Err(RaycastError::OutOfRange {
                what: "fan ray count",
                requirement: "in 1..=1048576",
                value: count as f64,
            });
        }
        finite("fan span/range", &[span, range])?;
        if span.is_nan() || span <= 0.0 {
            return Err(RaycastError::OutOfRange {
                what: "fan span",
                requirement: "> 0",
                value: span,
            });
        }
        if !(range > 0.0 && range <= crate::primitive::MAX_COORD) {
            return Err(RaycastError::OutOfRange {
                what: "fan range",
                requirement: "in (0, 1e9]",
                value: range,
            });
        }
        let full = span >= std::f64::consts::TAU;
        let angles = (0..count)
            .map(|k| {
                let a = if full {
                    std::f64::consts::TAU * k as f64 / count as f64
                } else if count == 1 {
                    0.0
                } else {
                    -0.5 * span + span * k as f64 / (count - 1) as f64
                };
                (a.cos(), a.sin())
            })
            .collect();
        Ok(Self {
            range,
            normalize,
            angles,
        })
    }

    /// Number of rays.
    pub fn len(&self) -> usize {
        self.angles.len()
    }

    /// Always false (a fan has at least one ray).
    pub fn is_empty(&self) -> bool {
        self.angles.is_empty()
    }

    /// Range in metres.
    pub fn range(&self) -> f64 {
        self.range
    }

    /// World direction of ray `k` for heading `yaw`.
    pub fn direction(&self, k: usize, yaw: f64) -> Option<Vector3<f64>> {
        let &(c, s) = self.angles.get(k)?;
        let (sy, cy) = yaw.sin_cos();
        Some(Vector3::new(cy * c - sy * s, sy * c + cy * s, 0.0))
    }

    /// Casts every ray from `origin` with heading `yaw` and writes the hit distance (or `range`
    /// when nothing is within range; divided by `range` if normalized) into `out`, which must
    /// have [`RayFan::len`] elements. Allocates nothing.
    pub fn cast_into(
        &self,
        scene: &Scene,
        origin: &Point3<f64>,
        yaw: f64,
        out: &mut [f32],
    ) -> Result<(), RaycastError> {
        if out.len() != self.angles.len() {
            return Err(RaycastError::BufferSize {
                expected: self.angles.len(),
                got: out.len(),
            });
        }
        crate::primitive::check_point("fan origin", origin)?;
        finite("fan yaw", &[yaw])?;
        for (k, o) in out.iter_mut().enumerate() {
            let d = self.direction(k, yaw).unwrap_or_else(Vector3::x);
            let n = d.norm();
            let ray = Ray {
                origin: *origin,
                dir: Unit::new_unchecked(d / n),
            };
            let t = scene
                .cast_ray_t(&ray, self.range)
                .map_or(self.range, |(t, _)| t.min(self.range));
            *o = if self.normalize {
                (t / self.range) as f32
            } else {
                t as f32
            };
        }
        Ok(())
    }
}
