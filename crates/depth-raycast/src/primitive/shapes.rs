//! The primitive types ([`Plane`], [`Aabb`], [`Obb`], [`Sphere`], [`Cylinder`], [`Capsule`] and
//! the [`Primitive`] enum), their validating constructors, translation, and the point queries:
//! closest point, distance, containment, surface normal and bounding box.

use nalgebra::{Matrix3, Point3, Unit, UnitQuaternion, Vector3};

use crate::error::{RaycastError, finite, non_negative};

/// Coordinates, radii and lengths larger than this are rejected, so that squares stay far from
/// overflow.
pub const MAX_COORD: f64 = 1.0e9;

pub(crate) fn check_point(what: &'static str, p: &Point3<f64>) -> Result<(), RaycastError> {
    check_vec(what, &p.coords)
}

fn check_vec(what: &'static str, v: &Vector3<f64>) -> Result<(), RaycastError> {
    finite(what, v.as_slice())?;
    if let Some(&value) = v.iter().find(|c| c.abs() > MAX_COORD) {
        return Err(RaycastError::OutOfRange {
            what,
            requirement: "within +-1e9",
            value,
        });
    }
    Ok(())
}

fn check_len(what: &'static str, v: f64) -> Result<(), RaycastError> {
    non_negative(what, v)?;
    if v > MAX_COORD {
        return Err(RaycastError::OutOfRange {
            what,
            requirement: "<= 1e9",
            value: v,
        });
    }
    Ok(())
}

pub(crate) fn unit(
    what: &'static str,
    v: &Vector3<f64>,
) -> Result<Unit<Vector3<f64>>, RaycastError> {
    finite(what, v.as_slice())?;
    let length = v.norm();
    if length.is_nan() || length <= 1e-12 || !length.is_finite() {
        return Err(RaycastError::ZeroVector { what, length });
    }
    Ok(Unit::new_unchecked(v / length))
}

/// Renormalizes a quaternion, rejecting non-finite or (near) zero ones.
pub(crate) fn unit_quaternion(
    what: &'static str,
    q: &UnitQuaternion<f64>,
) -> Result<UnitQuaternion<f64>, RaycastError> {
    finite(what, q.coords.as_slice())?;
    let length = q.coords.norm();
    if length.is_nan() || length <= 1e-12 || !length.is_finite() {
        return Err(RaycastError::ZeroVector { what, length });
    }
    Ok(UnitQuaternion::new_unchecked(nalgebra::Quaternion::from(
        q.coords / length,
    )))
}

/// A solid half-space `{x : n·x <= offset}` bounded by a plane with outward unit normal `n`.
/// Use it for floors, ceilings and walls: the camera sits on the open side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub(super) normal: Unit<Vector3<f64>>,
    pub(super) offset: f64,
}

impl Plane {
    /// The half-space behind the plane through `point` with outward normal `normal` (any
    /// non-zero length).
    pub fn new(point: Point3<f64>, normal: Vector3<f64>) -> Result<Self, RaycastError> {
        check_point("plane point", &point)?;
        let normal = unit("plane normal", &normal)?;
        Ok(Self {
            normal,
            offset: normal.dot(&point.coords),
        })
    }
    /// Outward unit normal.
    pub fn normal(&self) -> Unit<Vector3<f64>> {
        self.normal
    }
    /// `offset` such that the solid is `n·x <= offset`.
    pub fn offset(&self) -> f64 {
        self.offset
    }
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub(super) min: Point3<f64>,
    pub(super) max: Point3<f64>,
}

impl Aabb {
    /// A box from its two corners. Zero thickness on an axis is allowed.
    pub fn new(min: Point3<f64>, max: Point3<f64>) -> Result<Self, RaycastError> {
        check_point("box min", &min)?;
        check_point("box max", &max)?;
        for axis in 0..3 {
            if min[axis] > max[axis] {
                return Err(RaycastError::InvertedBox {
                    axis,
                    min: min[axis],
                    max: max[axis],
                });
            }
        }
        Ok(Self { min, max })
    }
    /// A box from its center and half extents (each >= 0).
    pub fn from_center(center: Point3<f64>, half: Vector3<f64>) -> Result<Self, RaycastError> {
        check_point("box center", &center)?;
        for &h in half.iter() {
            check_len("box half extent", h)?;
        }
        Self::new(center - half, center + half)
    }
    /// Minimum corner.
    pub fn min(&self) -> Point3<f64> {
        self.min
    }
    /// Maximum corner.
    pub fn max(&self) -> Point3<f64> {
        self.max
    }
    /// Center point.
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }
    /// Half extents.
    pub fn half_extents(&self) -> Vector3<f64> {
        (self.max - self.min) * 0.5
    }
}

/// An oriented box: center, half extents along its local axes, and a rotation from local to
/// world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    center: Point3<f64>,
    pub(super) half: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    /// World-to-local rotation matrix (transpose of the rotation's matrix).
    pub(super) rt: Matrix3<f64>,
}

impl Obb {
    /// A box of half extents `half` (each >= 0) centered at `center`, rotated by `rotation`.
    pub fn new(
        center: Point3<f64>,
        half: Vector3<f64>,
        rotation: UnitQuaternion<f64>,
    ) -> Result<Self, RaycastError> {
        check_point("box center", &center)?;
        for &h in half.iter() {
            check_len("box half extent", h)?;
        }
        let rotation = unit_quaternion("box rotation", &rotation)?;
        Ok(Self {
            center,
            half,
            rotation,
            rt: rotation.to_rotation_matrix().matrix().transpose(),
        })
    }
    /// Center point.
    pub fn center(&self) -> Point3<f64> {
        self.center
    }
    /// Half extents along the local axes.
    pub fn half_extents(&self) -> Vector3<f64> {
        self.half
    }
    /// Local-to-world rotation.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.rotation
    }
    pub(super) fn local(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rt * (p - self.center)
    }
}

/// A solid ball.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub(super) center: Point3<f64>,
    pub(super) radius: f64,
}

impl Sphere {
    /// A ball of radius `radius >= 0` (zero is a point).
    pub fn new(center: Point3<f64>, radius: f64) -> Result<Self, RaycastError> {
        check_point("sphere center", &center)?;
        check_len("sphere radius", radius)?;
        Ok(Self { center, radius })
    }
    /// Center.
    pub fn center(&self) -> Point3<f64> {
        self.center
    }
    /// Radius.
    pub fn radius(&self) -> f64 {
        self.radius
    }
}

/// Shared description of a segment-based primitive (cylinder or capsule).
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::struct_field_names)]
pub(super) struct Axis {
    pub(super) center: Point3<f64>,
    pub(super) axis: Unit<Vector3<f64>>,
    pub(super) half_length: f64,
    pub(super) radius: f64,
}

impl Axis {
    fn from_endpoints(
        what: &'static str,
        p0: Point3<f64>,
        p1: Point3<f64>,
        radius: f64,
        allow_zero_length: bool,
    ) -> Result<Self, RaycastError> {
        check_point(what, &p0)?;
        check_point(what, &p1)?;
        check_len(what, radius)?;
        let v = p1 - p0;
        let length = v.norm();
        let axis = if allow_zero_length && length <= 1e-12 {
            Vector3::z_axis()
        } else {
            unit(what, &v)?
        };
        Ok(Self {
            center: nalgebra::center(&p0, &p1),
            axis,
            half_length: if length <= 1e-12 { 0.0 } else { length * 0.5 },
            radius,
        })
    }

    /// Local coordinates of `p`: axial coordinate and radial vector.
    fn split(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let v = p - self.center;
        let z = v.dot(&self.axis);
        (z, v - self.axis.into_inner() * z)
    }

    pub(super) fn endpoints(&self) -> (Point3<f64>, Point3<f64>) {
        let h = self.axis.into_inner() * self.half_length;
        (self.center - h, self.center + h)
    }
}

/// A finite solid cylinder with flat caps, in any orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder(pub(super) Axis);

impl Cylinder {
    /// The cylinder whose axis runs from cap center `p0` to cap center `p1` (distinct points),
    /// with radius `radius >= 0`.
    pub fn new(p0: Point3<f64>, p1: Point3<f64>, radius: f64) -> Result<Self, RaycastError> {
        Axis::from_endpoints("cylinder", p0, p1, radius, false).map(Self)
    }
    /// Center of the axis.
    pub fn center(&self) -> Point3<f64> {
        self.0.center
    }
    /// Unit axis direction (from `p0` to `p1`).
    pub fn axis(&self) -> Unit<Vector3<f64>> {
        self.0.axis
    }
    /// Half the axis length.
    pub fn half_length(&self) -> f64 {
        self.0.half_length
    }
    /// Radius.
    pub fn radius(&self) -> f64 {
        self.0.radius
    }
    /// The two cap centers.
    pub fn endpoints(&self) -> (Point3<f64>, Point3<f64>) {
        self.0.endpoints()
    }
}

/// A capsule: all points within `radius` of the segment `p0`–`p1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule(pub(super) Axis);

impl Capsule {
    /// The capsule around segment `p0`–`p1` (may coincide: a ball) with radius `radius >= 0`.
    pub fn new(p0: Point3<f64>, p1: Point3<f64>, radius: f64) -> Result<Self, RaycastError> {
        Axis::from_endpoints("capsule", p0, p1, radius, true).map(Self)
    }
    /// Center of the segment.
    pub fn center(&self) -> Point3<f64> {
        self.0.center
    }
    /// Unit segment direction.
    pub fn axis(&self) -> Unit<Vector3<f64>> {
        self.0.axis
    }
    /// Half the segment length.
    pub fn half_length(&self) -> f64 {
        self.0.half_length
    }
    /// Radius.
    pub fn radius(&self) -> f64 {
        self.0.radius
    }
    /// The segment's endpoints.
    pub fn endpoints(&self) -> (Point3<f64>, Point3<f64>) {
        self.0.endpoints()
    }
}

/// Any of the analytic primitives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// A solid half-space (unbounded).
    Plane(Plane),
    /// An axis-aligned box.
    Aabb(Aabb),
    /// An oriented box.
    Obb(Obb),
    /// A ball.
    Sphere(Sphere),
    /// A finite cylinder.
    Cylinder(Cylinder),
    /// A capsule.
    Capsule(Capsule),
}

macro_rules! from_prim {
    ($($t:ident),*) => {$(
        impl From<$t> for Primitive {
            fn from(p: $t) -> Self {
                Primitive::$t(p)
            }
        }
    )*};
}
from_prim!(Plane, Aabb, Obb, Sphere, Cylinder, Capsule);

impl Primitive {
    /// The same primitive moved by `offset` (for moving obstacles: `scene.set(i, p.translated(v))`).
    /// Returns an error if the moved primitive leaves the +-1e9 m coordinate range.
    pub fn translated(&self, offset: &Vector3<f64>) -> Result<Primitive, RaycastError> {
        check_vec("translation", offset)?;
        let mv = |p: &Point3<f64>| -> Result<Point3<f64>, RaycastError> {
            let q = p + offset;
            check_point("translated point", &q)?;
            Ok(q)
        };
        Ok(match self {
            Primitive::Plane(p) => {
                let q = mv(&Point3::from(p.normal.into_inner() * p.offset))?;
                Primitive::Plane(Plane::new(q, p.normal.into_inner())?)
            }
            Primitive::Aabb(b) => Primitive::Aabb(Aabb::new(mv(&b.min)?, mv(&b.max)?)?),
            Primitive::Obb(b) => Primitive::Obb(Obb {
                center: mv(&b.center)?,
                ..*b
            }),
            Primitive::Sphere(s) => Primitive::Sphere(Sphere {
                center: mv(&s.center)?,
                ..*s
            }),
            Primitive::Cylinder(c) => Primitive::Cylinder(Cylinder(Axis {
                center: mv(&c.0.center)?,
                ..c.0
            })),
            Primitive::Capsule(c) => Primitive::Capsule(Capsule(Axis {
                center: mv(&c.0.center)?,
                ..c.0
            })),
        })
    }

    /// The outward unit normal of the surface feature closest to `p` (for a hit point, the
    /// surface normal there). For points strictly inside, the normal of the nearest face.
    pub fn normal_at(&self, p: &Point3<f64>) -> Vector3<f64> {
        match self {
            Primitive::Plane(pl) => pl.normal.into_inner(),
            Primitive::Aabb(b) => box_normal(&(p - b.center()), &b.half_extents()),
            Primitive::Obb(b) => b.rt.transpose() * box_normal(&b.local(p), &b.half),
            Primitive::Sphere(s) => dir_or(&(p - s.center), Vector3::z()),
            Primitive::Cylinder(c) => {
                let (z, w) = c.0.split(p);
                let rho = w.norm();
                let a = c.0.axis.into_inner();
                if c.0.half_length - z.abs() < c.0.radius - rho || rho <= 1e-300 {
                    a * z.signum()
                } else {
                    w / rho
                }
            }
            Primitive::Capsule(c) => {
                let (z, _) = c.0.split(p);
                let zc = z.clamp(-c.0.half_length, c.0.half_length);
                let q = c.0.center + c.0.axis.into_inner() * zc;
                dir_or(&(p - q), c.0.axis.into_inner())
            }
        }
    }

    /// The point of the solid closest to `p` (`p` itself if it is inside).
    pub fn closest_point(&self, p: &Point3<f64>) -> Point3<f64> {
        match self {
            Primitive::Plane(pl) => {
                let s = pl.normal.dot(&p.coords) - pl.offset;
                if s > 0.0 {
                    p - pl.normal.into_inner() * s
                } else {
                    *p
                }
            }
            Primitive::Aabb(b) => Point3::from(p.coords.sup(&b.min.coords).inf(&b.max.coords)),
            Primitive::Obb(b) => {
                let l = b.local(p);
                let c = l.sup(&-b.half).inf(&b.half);
                b.center + b.rt.transpose() * c
            }
            Primitive::Sphere(s) => {
                let v = p - s.center;
                let n = v.norm();
                if n <= s.radius {
                    *p
                } else {
                    s.center + v * (s.radius / n)
                }
            }
            Primitive::Cylinder(c) => {
                let (z, w) = c.0.split(p);
                let zc = z.clamp(-c.0.half_length, c.0.half_length);
                let rho = w.norm();
                let wc = if rho > c.0.radius {
                    w * (c.0.radius / rho)
                } else {
                    w
                };
                c.0.center + c.0.axis.into_inner() * zc + wc
            }
            Primitive::Capsule(c) => {
                let (z, _) = c.0.split(p);
                let zc = z.clamp(-c.0.half_length, c.0.half_length);
                let q = c.0.center + c.0.axis.into_inner() * zc;
                let v = p - q;
                let n = v.norm();
                if n <= c.0.radius {
                    *p
                } else {
                    q + v * (c.0.radius / n)
                }
            }
        }
    }

    /// Euclidean distance from `p` to the solid (0 inside).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        (self.closest_point(p) - p).norm()
    }

    /// Whether `p` lies in the closed solid.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        match self {
            Primitive::Plane(pl) => pl.normal.dot(&p.coords) <= pl.offset,
            Primitive::Aabb(b) => (0..3).all(|i| p[i] >= b.min[i] && p[i] <= b.max[i]),
            Primitive::Obb(b) => {
                let l = b.local(p);
                (0..3).all(|i| l[i].abs() <= b.half[i])
            }
            Primitive::Sphere(s) => (p - s.center).norm_squared() <= s.radius * s.radius,
            Primitive::Cylinder(c) => {
                let (z, w) = c.0.split(p);
                z.abs() <= c.0.half_length && w.norm_squared() <= c.0.radius * c.0.radius
            }
            Primitive::Capsule(c) => {
                let (z, _) = c.0.split(p);
                let zc = z.clamp(-c.0.half_length, c.0.half_length);
                let q = c.0.center + c.0.axis.into_inner() * zc;
                (p - q).norm_squared() <= c.0.radius * c.0.radius
            }
        }
    }

    /// World-space bounding box `(min, max)`, or `None` for an unbounded half-space.
    pub fn bounds(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let (c, e) = match self {
            Primitive::Plane(_) => return None,
            Primitive::Aabb(b) => (b.center(), b.half_extents()),
            Primitive::Obb(b) => (b.center, b.rt.transpose().abs() * b.half),
            Primitive::Sphere(s) => (s.center, Vector3::repeat(s.radius)),
            Primitive::Cylinder(c) => {
                let a = c.0.axis.into_inner();
                let e = a.map(|ai| {
                    c.0.half_length * ai.abs() + c.0.radius * (1.0 - ai * ai).max(0.0).sqrt()
                });
                (c.0.center, e)
            }
            Primitive::Capsule(c) => {
                let a = c.0.axis.into_inner();
                (
                    c.0.center,
                    a.map(|ai| c.0.half_length * ai.abs() + c.0.radius),
                )
            }
        };
        Some((c - e, c + e))
    }
}

fn dir_or(v: &Vector3<f64>, fallback: Vector3<f64>) -> Vector3<f64> {
    let n = v.norm();
    if n > 1e-300 { v / n } else { fallback }
}

fn box_normal(l: &Vector3<f64>, half: &Vector3<f64>) -> Vector3<f64> {
    // The face whose plane is nearest to the point (outside: the largest excess).
    let mut best = 0;
    let mut best_gap = f64::INFINITY;
    for i in 0..3 {
        let gap = half[i] - l[i].abs();
        if gap < best_gap {
            best_gap = gap;
            best = i;
        }
    }
    let mut n = Vector3::zeros();
    n[best] = if l[best] >= 0.0 { 1.0 } else { -1.0 };
    n
}
