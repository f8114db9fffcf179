//! Every primitive's ray hit against closed forms and against brute-force sampling with an
//! independent point-in-solid test; swept-sphere contacts against dense sampling of the distance.

use kestrel_raycast::{
    Aabb, Capsule, Cylinder, LevelShift, Obb, Plane, Primitive, Ray, Scene, Sphere, ThesisCorridor,
};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn pt() -> impl Strategy<Value = Point3<f64>> {
    (-4.0f64..4.0, -4.0f64..4.0, -4.0f64..4.0).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn dir() -> impl Strategy<Value = Vector3<f64>> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
        .prop_filter("non-zero", |(x, y, z)| x * x + y * y + z * z > 1e-3)
        .prop_map(|(x, y, z)| Vector3::new(x, y, z).normalize())
}

fn primitive() -> impl Strategy<Value = Primitive> {
    prop_oneof![
        (pt(), dir()).prop_map(|(p, n)| Plane::new(p, n).unwrap().into()),
        (pt(), (0.05f64..2.0, 0.05f64..2.0, 0.05f64..2.0)).prop_map(|(c, (a, b, d))| {
            Aabb::from_center(c, Vector3::new(a, b, d)).unwrap().into()
        }),
        (
            pt(),
            (0.05f64..2.0, 0.05f64..2.0, 0.05f64..2.0),
            dir(),
            -3.0f64..3.0
        )
            .prop_map(|(c, (a, b, d), ax, ang)| {
                Obb::new(
                    c,
                    Vector3::new(a, b, d),
                    UnitQuaternion::from_scaled_axis(ax * ang),
                )
                .unwrap()
                .into()
            }),
        (pt(), 0.05f64..2.0).prop_map(|(c, r)| Sphere::new(c, r).unwrap().into()),
        (pt(), dir(), 0.1f64..4.0, 0.05f64..1.5)
            .prop_map(|(c, a, l, r)| { Cylinder::new(c, c + a * l, r).unwrap().into() }),
        (pt(), dir(), 0.0f64..4.0, 0.05f64..1.5)
            .prop_map(|(c, a, l, r)| { Capsule::new(c, c + a * l, r).unwrap().into() }),
    ]
}

/// Brute force: the first sample along the ray (step `h`) that is inside the solid.
fn first_inside(
    p: &Primitive,
    o: &Point3<f64>,
    d: &Vector3<f64>,
    max_t: f64,
    h: f64,
) -> Option<f64> {
    let n = (max_t / h).ceil() as usize;
    (0..=n)
        .map(|k| k as f64 * h)
        .find(|&t| p.contains(&(o + d * t)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// A reported hit lies on the surface (distance 0, points just beyond are inside), no sampled
    /// point before it is inside, and a reported miss has no sampled point inside.
    #[test]
    fn ray_hit_matches_sampling(p in primitive(), o in pt(), d in dir()) {
        let o = o * 2.0;
        let max_t = 20.0;
        let h = 2e-3;
        let t = p.cast_ray(&o, &d, max_t);
        let sampled = first_inside(&p, &o, &d, max_t, h);
        match t {
            Some(t) => {
                let hit = o + d * t;
                prop_assert!(p.distance(&hit) < 1e-7, "hit {t} is {} off the solid", p.distance(&hit));
                if t > 0.0 {
                    prop_assert!(!p.contains(&(o + d * (t * (1.0 - 1e-9) - 1e-9))) || t < 1e-8);
                }
                if let Some(s) = sampled {
                    prop_assert!(s + 1e-9 >= t, "sample {s} inside before hit {t}");
                    prop_assert!(s - t <= h + 1e-9 || p.contains(&(o + d * (t + 1e-7))) || t == s,
                        "hit {t} far before first inside sample {s}");
                }
            }
            None => {
                prop_assert!(sampled.is_none(), "missed but sample {:?} is inside", sampled);
            }
        }
    }

    /// Swept ball: the reported contact has the center at distance `r` (or is at the start when
    /// already overlapping), and dense sampling finds no contact earlier; when the sweep reports
    /// no contact, sampling finds none either.
    #[test]
    fn sweep_matches_dense_sampling(p in primitive(), o in pt(), d in dir(), len in 0.1f64..12.0, r in 0.0f64..1.0) {
        let o = o * 2.0;
        let scene = Scene::from_primitives(vec![p]);
        let p1 = o + d * len;
        let hit = scene.sweep_sphere(&o, &p1, r).unwrap();
        let n = 20_000usize;
        let first = (0..=n).map(|k| len * k as f64 / n as f64).find(|&t| p.distance(&(o + d * t)) <= r);
        match hit {
            Some(hit) => {
                prop_assert!((hit.fraction * len - hit.distance).abs() < 1e-9);
                let dist = p.distance(&hit.center);
                if hit.distance > 0.0 {
                    prop_assert!((dist - r).abs() < 1e-7, "contact distance {dist} vs radius {r}");
                } else {
                    prop_assert!(dist <= r + 1e-9);
                }
                if let Some(s) = first {
                    prop_assert!(s + 1e-9 >= hit.distance, "sampled contact {s} before sweep {}", hit.distance);
                }
            }
            None => prop_assert!(first.is_none(), "sweep missed sampled contact at {:?}", first),
        }
    }
}

#[test]
fn sphere_plane_and_axis_cylinder_closed_forms() {
    // Sphere at (5,0,0) radius 1, ray from origin along x: t = 4. Offset by b in y: t = 5 - sqrt(1 - b^2).
    let s: Primitive = Sphere::new(Point3::new(5.0, 0.0, 0.0), 1.0).unwrap().into();
    for b in [0.0, 0.3, 0.9, 0.999] {
        let t = s
            .cast_ray(&Point3::new(0.0, b, 0.0), &Vector3::x(), 100.0)
            .unwrap();
        assert!(
            (t - (5.0 - (1.0f64 - b * b).sqrt())).abs() < 1e-12,
            "{b}: {t}"
        );
    }
    assert!(
        s.cast_ray(&Point3::new(0.0, 1.001, 0.0), &Vector3::x(), 100.0)
            .is_none()
    );
    // Plane z <= 0 seen from height 2 at 30 degrees below horizontal: t = 2 / sin(30) = 4.
    let pl: Primitive = Plane::new(Point3::origin(), Vector3::z()).unwrap().into();
    let d = Vector3::new(30f64.to_radians().cos(), 0.0, -0.5);
    let t = pl.cast_ray(&Point3::new(0.0, 0.0, 2.0), &d, 100.0).unwrap();
    assert!((t - 4.0).abs() < 1e-12);
    // Horizontal column along y at x = 10, z = 5, radius 0.5: a ray along x at height z hits at
    // 10 - sqrt(0.25 - (z-5)^2); beyond its ends (|y| > 10.9) it misses.
    let c: Primitive = Cylinder::new(
        Point3::new(10.0, -10.9, 5.0),
        Point3::new(10.0, 10.9, 5.0),
        0.5,
    )
    .unwrap()
    .into();
    for dz in [0.0, 0.2, 0.49] {
        let t = c
            .cast_ray(&Point3::new(0.0, 3.0, 5.0 + dz), &Vector3::x(), 100.0)
            .unwrap();
        assert!((t - (10.0 - (0.25f64 - dz * dz).sqrt())).abs() < 1e-12);
    }
    assert!(
        c.cast_ray(&Point3::new(0.0, 11.0, 5.0), &Vector3::x(), 100.0)
            .is_none()
    );
    // Along the axis: hits the flat cap.
    let t = c
        .cast_ray(&Point3::new(10.0, -20.0, 5.1), &Vector3::y(), 100.0)
        .unwrap();
    assert!((t - 9.1).abs() < 1e-12);
    // From inside: t = 0.
    assert_eq!(
        c.cast_ray(&Point3::new(10.0, 0.0, 5.0), &Vector3::x(), 100.0),
        Some(0.0)
    );
}

#[test]
fn normals_are_outward_and_unit() {
    let scene = Scene::from_primitives(vec![
        Cylinder::new(Point3::new(5.0, 0.0, -3.0), Point3::new(5.0, 0.0, 3.0), 0.5)
            .unwrap()
            .into(),
    ]);
    let hit = scene
        .cast_ray(&Ray::new(Point3::origin(), Vector3::x()).unwrap(), 20.0)
        .unwrap();
    assert!((hit.t - 4.5).abs() < 1e-12);
    assert!((hit.normal - (-Vector3::x())).norm() < 1e-12);
    let hit = scene
        .cast_ray(
            &Ray::new(Point3::new(5.0, 0.1, 10.0), -Vector3::z()).unwrap(),
            20.0,
        )
        .unwrap();
    assert!((hit.t - 7.0).abs() < 1e-12);
    assert!((hit.normal - Vector3::z()).norm() < 1e-12);
}

#[test]
fn constructors_reject_bad_input() {
    let o = Point3::origin();
    assert!(Sphere::new(o, -1.0).is_err());
    assert!(Sphere::new(o, f64::NAN).is_err());
    assert!(Sphere::new(o, 0.0).is_ok());
    assert!(Plane::new(o, Vector3::zeros()).is_err());
    assert!(Plane::new(Point3::new(f64::INFINITY, 0.0, 0.0), Vector3::z()).is_err());
    assert!(Aabb::new(Point3::new(1.0, 0.0, 0.0), o).is_err());
    assert!(Cylinder::new(o, o, 1.0).is_err());
    assert!(Capsule::new(o, o, 1.0).is_ok());
    assert!(Cylinder::new(o, Point3::new(0.0, 0.0, 1.0), -0.1).is_err());
    assert!(Obb::new(o, Vector3::new(1.0, -1.0, 1.0), UnitQuaternion::identity()).is_err());
    assert!(Sphere::new(Point3::new(2e9, 0.0, 0.0), 1.0).is_err());
    let s = Scene::new();
    assert!(s.sweep_sphere(&o, &o, -1.0).is_err());
    assert!(
        s.sweep_sphere(&Point3::new(f64::NAN, 0.0, 0.0), &o, 1.0)
            .is_err()
    );
    assert!(
        s.sweep_sphere(&o, &Point3::new(1.0, 0.0, 0.0), 0.3)
            .unwrap()
            .is_none()
    );
}

/// A ball flying through a corridor level at high speed (10 m per step) never passes through a
/// column: every segment that dense sampling says touches a column is reported, no later than
/// the first sampled contact.
#[test]
fn sweep_never_tunnels_through_columns() {
    use rand::{Rng, SeedableRng};
    let corridor = ThesisCorridor::default();
    let shifts = [LevelShift {
        vertical: 0.7,
        horizontal: -1.9,
    }; 4];
    let scene = corridor.build(&shifts).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let radius = 0.3;
    let mut contacts = 0;
    for _ in 0..250 {
        let p0 = Point3::new(
            rng.random_range(12.0..18.0),
            rng.random_range(-9.5..9.5),
            rng.random_range(1.0..14.0),
        );
        let d = Vector3::new(
            1.0,
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
        )
        .normalize();
        let p1 = p0 + d * 10.0;
        let hit = scene.sweep_sphere(&p0, &p1, radius).unwrap();
        let n = 20_000usize;
        let first = (0..=n)
            .map(|k| 10.0 * k as f64 / n as f64)
            .find(|&t| scene.distance(&(p0 + d * t)).unwrap() <= radius);
        match (hit, first) {
            (Some(h), Some(s)) => {
                contacts += 1;
                assert!(
                    h.distance <= s + 1e-9,
                    "sweep {} after sampled contact {s}",
                    h.distance
                );
                assert!(
                    s - h.distance < 10.0 / n as f64 + 1e-9
                        || scene.distance(&h.center).unwrap() <= radius + 1e-7
                );
            }
            (None, Some(s)) => panic!("tunnelled: sampled contact at {s} from {p0:?}"),
            (Some(h), None) => {
                // Only a grazing contact between two samples may escape the sampling.
                assert!((scene.distance(&h.center).unwrap() - radius).abs() < 1e-7);
            }
            (None, None) => {}
        }
    }
    assert!(
        contacts > 100,
        "the test layout should produce many contacts, got {contacts}"
    );
}
