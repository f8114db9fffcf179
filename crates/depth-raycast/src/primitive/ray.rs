//! Ray–primitive intersection: a primitive [`Prepared`] for one ray origin, the closed-form
//! per-ray kernels (quadratic roots and slab intervals), the batched form over a [`RayBatch`]
//! of one camera tile, and [`Primitive::cast_ray`].

// The per-ray kernels must inline into the batch loops so that the loops vectorize; the
// render path and the reference path then run the same instructions.
#![allow(clippy::inline_always)]

use nalgebra::{Matrix3, Point3, Vector3};

use super::shapes::{Axis, Primitive, check_point, unit};

/// Sentinel "no hit" distance used by the kernels.
pub(crate) const NO_HIT: f64 = f64::INFINITY;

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
    pub(super) a: Vector3<f64>,
    pub(super) oa: f64,
    ocp: Vector3<f64>,
    cc: f64,
    pub(super) h: f64,
}

impl PreparedAxis {
    pub(super) fn new(ax: &Axis, o: &Point3<f64>, radius: f64) -> Self {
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
    pub(super) fn infinite(&self, d: &Vector3<f64>) -> (f64, f64, f64) {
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
    pub(super) fn cylinder(&self, d: &Vector3<f64>) -> f64 {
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
pub(super) fn slab(lo: &Vector3<f64>, hi: &Vector3<f64>, inv: &Vector3<f64>) -> f64 {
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
    pub(super) fn prepare_inflated(&self, o: &Point3<f64>, r: f64) -> Prepared {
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
}
