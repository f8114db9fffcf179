//! Arbitrary primitives (degenerate ones included: zero or negative radii, NaN and infinite
//! coordinates, zero-length axes, zero directions), rays, sweeps, a tiny camera and a ray fan.
//! Every call must return a hit, no hit, or a typed error, and never panic; any hit that is
//! reported must be a finite, non-negative distance.
#![no_main]

use kestrel_raycast::{
    Aabb, Camera, CameraConfig, Capsule, Cylinder, DepthKind, Obb, Plane, Primitive, Ray, RayFan,
    Scene, Sphere,
};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};

/// Reads f64s from the input: 8 raw bytes each (so NaN, infinities and subnormals occur), or
/// small "nice" values when a selector byte says so (so that real hits occur too).
struct Reader<'a> {
    data: &'a [u8],
}

impl Reader<'_> {
    fn byte(&mut self) -> u8 {
        let Some((&b, rest)) = self.data.split_first() else {
            return 0;
        };
        self.data = rest;
        b
    }
    fn f(&mut self) -> f64 {
        match self.byte() % 4 {
            0 => {
                let mut b = [0u8; 8];
                for x in &mut b {
                    *x = self.byte();
                }
                f64::from_le_bytes(b)
            }
            1 => 0.0,
            _ => (f64::from(self.byte()) - 128.0) / 16.0,
        }
    }
    fn p(&mut self) -> Point3<f64> {
        Point3::new(self.f(), self.f(), self.f())
    }
    fn v(&mut self) -> Vector3<f64> {
        Vector3::new(self.f(), self.f(), self.f())
    }
}

fn primitive(r: &mut Reader) -> Option<Primitive> {
    let res: Result<Primitive, _> = match r.byte() % 6 {
        0 => Plane::new(r.p(), r.v()).map(Into::into),
        1 => Aabb::new(r.p(), r.p()).map(Into::into),
        2 => {
            let q = Quaternion::new(r.f(), r.f(), r.f(), r.f());
            Obb::new(r.p(), r.v(), UnitQuaternion::new_unchecked(q)).map(Into::into)
        }
        3 => Sphere::new(r.p(), r.f()).map(Into::into),
        4 => Cylinder::new(r.p(), r.p(), r.f()).map(Into::into),
        _ => Capsule::new(r.p(), r.p(), r.f()).map(Into::into),
    };
    res.ok()
}

fn check_t(t: f64) {
    assert!(t.is_finite() && t >= 0.0, "bad distance {t}");
}

fuzz_target!(|data: &[u8]| {
    let mut r = Reader { data };
    let n = usize::from(r.byte() % 12);
    let mut prims = Vec::new();
    for _ in 0..n {
        if let Some(p) = primitive(&mut r) {
            prims.push(p);
        }
    }
    // Single-primitive queries with unchecked origins and directions.
    for p in &prims {
        let (o, d, m) = (r.p(), r.v(), r.f());
        if let Some(t) = p.cast_ray(&o, &d, m) {
            assert!(t >= 0.0 && !t.is_nan());
        }
        let _ = p.distance(&o);
        let _ = p.contains(&o);
        let _ = p.normal_at(&o);
        let _ = p.bounds();
    }
    let mut scene = Scene::from_primitives(prims);
    if let Some(p) = primitive(&mut r) {
        let i = usize::from(r.byte());
        let _ = scene.set(i % (scene.len() + 1), p);
    }
    if let Ok(ray) = Ray::new(r.p(), r.v()) {
        let m = r.f();
        let a = scene.cast_ray(&ray, m);
        let b = scene.cast_ray_brute_force(&ray, m);
        if let (Some(a), Some(b)) = (a, b) {
            check_t(a.t);
            assert_eq!(a.t.to_bits(), b.t.to_bits());
        }
    }
    let (p0, p1, rad) = (r.p(), r.p(), r.f());
    if let Ok(Some(h)) = scene.sweep_sphere(&p0, &p1, rad) {
        check_t(h.distance);
        assert!((0.0..=1.0).contains(&h.fraction));
    }
    let _ = scene.distance(&p0);
    let _ = scene.overlaps_sphere(&p0, rad);
    let kind = if r.byte() % 2 == 0 {
        DepthKind::Perspective
    } else {
        DepthKind::Planar
    };
    let cfg = CameraConfig::default()
        .with_resolution(usize::from(r.byte() % 9), usize::from(r.byte() % 9))
        .with_hfov_deg(r.f())
        .with_max_range(r.f())
        .with_kind(kind);
    if let Ok(cam) = Camera::new(cfg) {
        let q = Quaternion::new(r.f(), r.f(), r.f(), r.f());
        if let Ok(cam) = cam.with_pose(r.p(), UnitQuaternion::new_unchecked(q)) {
            let mut a = vec![0.0f32; cam.pixel_count()];
            let mut b = vec![0.0f32; cam.pixel_count()];
            cam.render_into(&scene, &mut a).unwrap();
            cam.render_reference_into(&scene, &mut b).unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.to_bits(), y.to_bits());
                assert!((0.0..=1.0).contains(x));
            }
        }
    }
    if let Ok(fan) = RayFan::new(usize::from(r.byte() % 20), r.f(), r.f(), true) {
        let mut out = vec![0.0f32; fan.len()];
        if fan.cast_into(&scene, &r.p(), r.f(), &mut out).is_ok() {
            assert!(out.iter().all(|x| (0.0..=1.0).contains(x)));
        }
    }
});
