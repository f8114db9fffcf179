//! Swept spheres: the earliest contact of a ball moving along a segment with a primitive
//! (closed forms for planes, spheres, capsules and boxes; closed forms plus a convex search for
//! the rims of cylinders).

use nalgebra::{Point3, Unit, Vector3};

use super::ray::{NO_HIT, PreparedAxis, slab};
use super::shapes::{Axis, Capsule, Primitive};

impl Primitive {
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
