//! Analytic primitives: half-space planes, axis-aligned and oriented boxes, spheres, finite
//! cylinders and capsules in any orientation.
//!
//! Every primitive is a closed *solid*. A ray hits a primitive at the first `t >= 0` at which the
//! point `origin + t * dir` lies in the solid; a ray that starts inside hits at `t = 0` (the same
//! convention as rapier's `solid = true`). Directions passed to the kernels are unit vectors.

// The per-ray kernels must inline into the batch loops so that the loops vectorize; the
// render path and the reference path then run the same instructions.
#![allow(clippy::inline_always)]

use nalgebra::{Matrix3, Point3, Unit, UnitQuaternion, Vector3};

use crate::error::{RaycastError, finite, non_negative};

/// Coordinates, radii and lengths larger than this are rejected, so that squares stay far from
/// overflow.
pub const MAX_COORD: f64 = 1.0e9;

/// Sentinel "no hit" distance used by the kernels.
pub(crate) const NO_HIT: f64 = f64::INFINITY;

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
    normal: Unit<Vector3<f64>>,
    offset: f64,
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
    min: Point3<f64>,
    max: Point3<f64>,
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
    half: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    /// World-to-local rotation matrix (transpose of the rotation's matrix).
    rt: Matrix3<f64>,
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
    fn local(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rt * (p - self.center)
    }
}

/// A solid ball.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    center: Point3<f64>,
    radius: f64,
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
struct Axis {
    center: Point3<f64>,
    axis: Unit<Vector3<f64>>,
    half_length: f64,
    radius: f64,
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

    fn endpoints(&self) -> (Point3<f64>, Point3<f64>) {
        let h = self.axis.into_inner() * self.half_length;
        (self.center - h, self.center + h)
    }
}

/// A finite solid cylinder with flat caps, in any orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder(Axis);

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
pub struct Capsule(Axis);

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

/// A primitive prepared for many rays sharing one origin: every origin-dependent term is
/// computed once. `eval` then costs only the direction-dependent work.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Prepared {
    Plane {
        n: Vector3<f64>,
        s0: f64,
    },
    Aabb {
        lo: Vector3<f64>,
        hi: Vector3<f64>,
    },
    Obb {
        rt: Matrix3<f64>,
        lo: Vector3<f64>,
        hi: Vector3<f64>,
    },
    Sphere {
        oc: Vector3<f64>,
        cc: f64,
    },
    Cylinder(PreparedAxis),
    Capsule {
        body: PreparedAxis,
        oc0: Vector3<f64>,
        cc0: f64,
        oc1: Vector3<f64>,
        cc1: f64,
        inside: bool,
    },
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct PreparedAxis {
    a: Vector3<f64>,
    oa: f64,
    ocp: Vector3<f64>,
    cc: f64,
    h: f64,
}

impl PreparedAxis {
    fn new(ax: &Axis, o: &Point3<f64>, radius: f64) -> Self {
        let a = ax.axis.into_inner();
        let oc = o - ax.center;
        let oa = oc.dot(&a);
        let ocp = oc - a * oa;
        Self {
            a,
            oa,
            ocp,
            cc: ocp.dot(&ocp) - radius * radius,
            h: ax.half_length,
        }
    }
    /// (d·a, entry into the infinite cylinder or `NO_HIT`, exit or `NO_HIT`).
    #[inline(always)]
    fn infinite(&self, d: &Vector3<f64>) -> (f64, f64, f64) {
        let da = d.dot(&self.a);
        let dp = d - self.a * da;
        let aa = dp.dot(&dp);
        let bb = dp.dot(&self.ocp);
        let disc = bb * bb - aa * self.cc;
        let sq = disc.sqrt();
        let entry = if self.cc <= 0.0 {
            0.0
        } else if bb < 0.0 && disc >= 0.0 {
            self.cc / (sq - bb)
        } else {
            NO_HIT
        };
        let exit = if aa > 0.0 { (sq - bb) / aa } else { NO_HIT };
        (da, entry, exit)
    }
    /// Entry time of the finite cylinder (side and caps): the later of the infinite cylinder's
    /// and the cap slab's entries, if it precedes both exits. The infinite cylinder's exit
    /// `q / aa` is compared as `entry * aa <= q`, which saves a division.
    #[inline(always)]
    fn cylinder(&self, d: &Vector3<f64>) -> f64 {
        let da = d.dot(&self.a);
        let dp = d - self.a * da;
        let aa = dp.dot(&dp);
        let bb = dp.dot(&self.ocp);
        let disc = bb * bb - aa * self.cc;
        let q = disc.sqrt() - bb;
        let ci = if self.cc <= 0.0 {
            0.0
        } else if bb < 0.0 && disc >= 0.0 {
            self.cc / q
        } else {
            NO_HIT
        };
        let inv = 1.0 / da;
        let t1 = (-self.h - self.oa) * inv;
        let t2 = (self.h - self.oa) * inv;
        let si = t1.min(t2);
        let so = t1.max(t2);
        let entry = ci.max(si).max(0.0);
        if entry <= so && entry * aa <= q {
            entry
        } else {
            NO_HIT
        }
    }
    /// Entry time through the side only, if the axial coordinate there is within the segment.
    #[inline(always)]
    fn side(&self, d: &Vector3<f64>) -> f64 {
        let (da, ci, _) = self.infinite(d);
        let z = self.oa + ci * da;
        if self.cc > 0.0 && z.abs() <= self.h {
            ci
        } else {
            NO_HIT
        }
    }
}

#[inline(always)]
fn sphere_kernel(oc: &Vector3<f64>, cc: f64, d: &Vector3<f64>) -> f64 {
    let b = oc.dot(d);
    let disc = b * b - cc;
    let t = cc / (disc.sqrt() - b);
    if cc <= 0.0 {
        0.0
    } else if b < 0.0 && disc >= 0.0 {
        t
    } else {
        NO_HIT
    }
}

#[inline(always)]
fn slab(lo: &Vector3<f64>, hi: &Vector3<f64>, inv: &Vector3<f64>) -> f64 {
    let x1 = lo.x * inv.x;
    let x2 = hi.x * inv.x;
    let y1 = lo.y * inv.y;
    let y2 = hi.y * inv.y;
    let z1 = lo.z * inv.z;
    let z2 = hi.z * inv.z;
    let tn = x1.min(x2).max(y1.min(y2)).max(z1.min(z2)).max(0.0);
    let tf = x1.max(x2).min(y1.max(y2)).min(z1.max(z2));
    if tn <= tf { tn } else { NO_HIT }
}

#[inline(always)]
fn plane_kernel(n: &Vector3<f64>, s0: f64, d: &Vector3<f64>) -> f64 {
    let nd = n.dot(d);
    let t = s0 / -nd;
    if s0 <= 0.0 {
        0.0
    } else if nd < 0.0 {
        t
    } else {
        NO_HIT
    }
}

#[inline(always)]
fn obb_kernel(rt: &Matrix3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    let dl = rt * d;
    let il = Vector3::new(1.0 / dl.x, 1.0 / dl.y, 1.0 / dl.z);
    slab(lo, hi, &il)
}

#[inline(always)]
fn capsule_kernel(
    body: &PreparedAxis,
    oc0: &Vector3<f64>,
    cc0: f64,
    oc1: &Vector3<f64>,
    cc1: f64,
    inside: bool,
    d: &Vector3<f64>,
) -> f64 {
    let s = body.side(d);
    let t0 = sphere_kernel(oc0, cc0, d);
    let t1 = sphere_kernel(oc1, cc1, d);
    if inside { 0.0 } else { s.min(t0).min(t1) }
}

/// Maps NaN and negative kernel outputs to "no hit".
#[inline(always)]
fn guard(t: f64) -> f64 {
    if t >= 0.0 { t } else { NO_HIT }
}

/// Up to [`BATCH`] unit ray directions (structure of arrays) sharing one origin.
#[derive(Debug, Clone)]
pub(crate) struct RayBatch {
    pub n: usize,
    pub d: [[f64; BATCH]; 3],
}

/// Rays per batch (one 8x8 camera tile).
pub(crate) const BATCH: usize = 64;

impl RayBatch {
    pub(crate) fn new() -> Self {
        Self {
            n: 0,
            d: [[0.0; BATCH]; 3],
        }
    }
    pub(crate) fn push(&mut self, d: &Vector3<f64>) {
        let i = self.n;
        for k in 0..3 {
            self.d[k][i] = d[k];
        }
        self.n += 1;
    }
}

impl Prepared {
    /// First hit distance along unit direction `d` (with `inv = 1/d` per component), or
    /// `NO_HIT`. Never NaN, never negative.
    #[inline(always)]
    pub(crate) fn eval(&self, d: &Vector3<f64>, inv: &Vector3<f64>) -> f64 {
        guard(match self {
            Prepared::Plane { n, s0 } => plane_kernel(n, *s0, d),
            Prepared::Aabb { lo, hi } => slab(lo, hi, inv),
            Prepared::Obb { rt, lo, hi } => obb_kernel(rt, lo, hi, d),
            Prepared::Sphere { oc, cc } => sphere_kernel(oc, *cc, d),
            Prepared::Cylinder(c) => c.cylinder(d),
            Prepared::Capsule {
                body,
                oc0,
                cc0,
                oc1,
                cc1,
                inside,
            } => capsule_kernel(body, oc0, *cc0, oc1, *cc1, *inside, d),
        })
    }

    /// `tb[i] = min(tb[i], eval(ray i))` for every ray of the batch: the same arithmetic as
    /// [`Prepared::eval`], with the variant dispatch hoisted out of the loop.
    #[inline]
    pub(crate) fn eval_batch(&self, rays: &RayBatch, tb: &mut [f64; BATCH]) {
        macro_rules! run {
            (|$d:ident, $inv:ident| $body:expr) => {{
                for i in 0..rays.n {
                    let $d = Vector3::new(rays.d[0][i], rays.d[1][i], rays.d[2][i]);
                    let $inv = Vector3::new(1.0 / $d.x, 1.0 / $d.y, 1.0 / $d.z);
                    let t = guard($body);
                    if t < tb[i] {
                        tb[i] = t;
                    }
                }
            }};
        }
        match self {
            Prepared::Plane { n, s0 } => run!(|d, _inv| plane_kernel(n, *s0, &d)),
            Prepared::Aabb { lo, hi } => run!(|_d, inv| slab(lo, hi, &inv)),
            Prepared::Obb { rt, lo, hi } => run!(|d, _inv| obb_kernel(rt, lo, hi, &d)),
            Prepared::Sphere { oc, cc } => run!(|d, _inv| sphere_kernel(oc, *cc, &d)),
            Prepared::Cylinder(c) => run!(|d, _inv| c.cylinder(&d)),
            Prepared::Capsule {
                body,
                oc0,
                cc0,
                oc1,
                cc1,
                inside,
            } => run!(|d, _inv| capsule_kernel(body, oc0, *cc0, oc1, *cc1, *inside, &d)),
        }
    }
}

impl Primitive {
    /// Prepares this primitive for rays from `o`.
    pub(crate) fn prepare(&self, o: &Point3<f64>) -> Prepared {
        self.prepare_inflated(o, 0.0)
    }

    /// Prepares the primitive grown by `r` (Minkowski sum with a ball) where that sum is
    /// again a primitive of the same kind (plane, sphere, capsule); for the others `r` must be 0.
    fn prepare_inflated(&self, o: &Point3<f64>, r: f64) -> Prepared {
        match self {
            Primitive::Plane(p) => Prepared::Plane {
                n: p.normal.into_inner(),
                s0: p.normal.dot(&o.coords) - p.offset - r,
            },
            Primitive::Aabb(b) => Prepared::Aabb {
                lo: b.min - o,
                hi: b.max - o,
            },
            Primitive::Obb(b) => {
                let ol = b.local(o);
                Prepared::Obb {
                    rt: b.rt,
                    lo: -b.half - ol,
                    hi: b.half - ol,
                }
            }
            Primitive::Sphere(s) => {
                let oc = o - s.center;
                let rr = s.radius + r;
                Prepared::Sphere {
                    oc,
                    cc: oc.dot(&oc) - rr * rr,
                }
            }
            Primitive::Cylinder(c) => Prepared::Cylinder(PreparedAxis::new(&c.0, o, c.0.radius)),
            Primitive::Capsule(c) => {
                let rr = c.0.radius + r;
                let body = PreparedAxis::new(&c.0, o, rr);
                let (e0, e1) = c.0.endpoints();
                let oc0 = o - e0;
                let oc1 = o - e1;
                let inside = body.cc <= 0.0 && body.oa.abs() <= body.h
                    || oc0.dot(&oc0) <= rr * rr
                    || oc1.dot(&oc1) <= rr * rr;
                Prepared::Capsule {
                    body,
                    oc0,
                    cc0: oc0.dot(&oc0) - rr * rr,
                    oc1,
                    cc1: oc1.dot(&oc1) - rr * rr,
                    inside,
                }
            }
        }
    }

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

    /// Distance along the ray `origin + t * dir` (`dir` need not be unit; it is normalized) to
    /// the first point of the solid, if it is within `max_t` (a distance in metres).
    /// Returns `None` for a zero or non-finite direction.
    pub fn cast_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64> {
        check_point("ray origin", origin).ok()?;
        let d = unit("ray direction", dir).ok()?.into_inner();
        let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        let t = self.prepare(origin).eval(&d, &inv);
        (t <= max_t).then_some(t)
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

    /// Earliest contact of a ball of radius `r` whose center moves from `o` along unit direction
    /// `u` for `len` metres: the distance travelled at first contact, if any. Exact closed forms
    /// for planes, spheres, capsules and boxes (a box grown by a ball is the union of three
    /// slab-grown boxes and twelve edge capsules); for cylinders, closed forms for the side and
    /// the caps plus a bisection on the convex distance function for the rims.
    pub(crate) fn sweep(&self, o: &Point3<f64>, u: &Vector3<f64>, len: f64, r: f64) -> Option<f64> {
        let inv = Vector3::new(1.0 / u.x, 1.0 / u.y, 1.0 / u.z);
        let t = match self {
            Primitive::Plane(_) | Primitive::Sphere(_) | Primitive::Capsule(_) => {
                self.prepare_inflated(o, r).eval(u, &inv)
            }
            Primitive::Aabb(b) => sweep_box(&(o - b.center()), u, &inv, &b.half_extents(), r),
            Primitive::Obb(b) => {
                let ol = b.local(o);
                let ul = b.rt * u;
                let il = Vector3::new(1.0 / ul.x, 1.0 / ul.y, 1.0 / ul.z);
                sweep_box(&ol, &ul, &il, &b.half, r)
            }
            Primitive::Cylinder(c) => sweep_cylinder(self, &c.0, o, u, len, r),
        };
        (t <= len).then_some(t)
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

/// Sphere of radius `r` swept from local point `o` along `u` against the box `[-half, half]`.
fn sweep_box(
    o: &Vector3<f64>,
    u: &Vector3<f64>,
    inv: &Vector3<f64>,
    half: &Vector3<f64>,
    r: f64,
) -> f64 {
    let mut t = NO_HIT;
    for axis in 0..3 {
        let mut grown = *half;
        grown[axis] += r;
        t = t.min(slab(&(-grown - o), &(grown - o), inv));
    }
    if r > 0.0 {
        let op = Point3::from(*o);
        // The 12 edges: for each axis, the four edges parallel to it.
        for axis in 0..3 {
            let (j, k) = ((axis + 1) % 3, (axis + 2) % 3);
            for (sj, sk) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let mut p0 = Vector3::zeros();
                p0[j] = sj * half[j];
                p0[k] = sk * half[k];
                let mut p1 = p0;
                p0[axis] = -half[axis];
                p1[axis] = half[axis];
                let ax = Axis {
                    center: Point3::from((p0 + p1) * 0.5),
                    axis: Unit::new_unchecked({
                        let mut e = Vector3::zeros();
                        e[axis] = 1.0;
                        e
                    }),
                    half_length: half[axis],
                    radius: r,
                };
                let cap = Primitive::Capsule(Capsule(ax));
                t = t.min(cap.prepare(&op).eval(u, inv));
            }
        }
    }
    t
}

fn sweep_cylinder(
    prim: &Primitive,
    c: &Axis,
    o: &Point3<f64>,
    u: &Vector3<f64>,
    len: f64,
    r: f64,
) -> f64 {
    let side = Axis {
        radius: c.radius + r,
        ..*c
    };
    let cap = Axis {
        half_length: c.half_length + r,
        ..*c
    };
    let bound = Axis {
        radius: c.radius + r,
        half_length: c.half_length + r,
        ..*c
    };
    let t_side = PreparedAxis::new(&side, o, side.radius).cylinder(u);
    let t_cap = PreparedAxis::new(&cap, o, cap.radius).cylinder(u);
    let t_sc = t_side.min(t_cap);
    if r <= 0.0 {
        return t_sc;
    }
    let pb = PreparedAxis::new(&bound, o, bound.radius);
    let lo = pb.cylinder(u);
    if lo > len {
        return NO_HIT;
    }
    let dist = |t: f64| prim.distance(&(o + u * t));
    if dist(lo) <= r {
        return lo;
    }
    let hi = if t_sc <= len {
        t_sc
    } else {
        // The contact, if any, is on a rim torus; the distance is convex along the path, so
        // a golden-section search finds its minimum on the bounding interval.
        let (_, _, exit) = pb.infinite(u);
        let inv = 1.0 / u.dot(&pb.a);
        let t1 = (-pb.h - pb.oa) * inv;
        let t2 = (pb.h - pb.oa) * inv;
        let end = exit.min(t1.max(t2)).min(len);
        match golden_contact(&dist, lo, end, r) {
            Some(t) => t,
            None => return NO_HIT,
        }
    };
    bisect_contact(&dist, lo, hi, r)
}

/// Golden-section search of a convex function on `[a, b]`; returns the first evaluated point
/// with value `<= r`, or `None` if the minimum stays above `r`.
fn golden_contact(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64, r: f64) -> Option<f64> {
    const G: f64 = 0.618_033_988_749_894_8;
    if a.is_nan() || b.is_nan() || a > b {
        return None;
    }
    let mut x1 = b - G * (b - a);
    let mut x2 = a + G * (b - a);
    let mut f1 = f(x1);
    let mut f2 = f(x2);
    for _ in 0..200 {
        if f1 <= r {
            return Some(x1);
        }
        if f2 <= r {
            return Some(x2);
        }
        if b - a <= 1e-15 * (1.0 + b.abs()) {
            break;
        }
        if f1 < f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - G * (b - a);
            f1 = f(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + G * (b - a);
            f2 = f(x2);
        }
    }
    let fb = f(b);
    (fb <= r).then_some(b)
}

/// Bisection for the first `t` in `[lo, hi]` with `f(t) <= r`, given `f(lo) > r >= f(hi)`
/// and a convex `f`. Returns a point at which contact holds, within rounding of the exact one.
fn bisect_contact(f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64, r: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if f(mid) <= r {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}
