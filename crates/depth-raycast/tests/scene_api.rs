//! Ray fan, corridor builder, scene updates and distance queries against closed forms.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use kestrel_raycast::{
    Aabb, CorridorPart, LevelShift, Plane, Primitive, Ray, RayFan, Scene, Sphere, ThesisCorridor,
    image,
};
use nalgebra::{Point3, Vector3};

/// A square room `[-5, 5]^2` of half-space walls.
fn room() -> Scene {
    Scene::from_primitives(vec![
        Plane::new(Point3::new(-5.0, 0.0, 0.0), Vector3::x())
            .unwrap()
            .into(),
        Plane::new(Point3::new(5.0, 0.0, 0.0), -Vector3::x())
            .unwrap()
            .into(),
        Plane::new(Point3::new(0.0, -5.0, 0.0), Vector3::y())
            .unwrap()
            .into(),
        Plane::new(Point3::new(0.0, 5.0, 0.0), -Vector3::y())
            .unwrap()
            .into(),
    ])
}

#[test]
fn fan_distances_in_a_square_room() {
    // From (1, 2) the distance to the room's wall along angle a is the smallest positive
    // (wall - p) / dir over the axes.
    let fan = RayFan::new(16, TAU, 100.0, false).unwrap();
    let p = Point3::new(1.0, 2.0, 0.5);
    let yaw = 0.3;
    let mut out = vec![0.0f32; 16];
    fan.cast_into(&room(), &p, yaw, &mut out).unwrap();
    for (k, &d) in out.iter().enumerate() {
        let a = yaw + TAU * k as f64 / 16.0;
        let (s, c) = a.sin_cos();
        let tx = if c > 0.0 {
            (5.0 - p.x) / c
        } else {
            (-5.0 - p.x) / c
        };
        let ty = if s > 0.0 {
            (5.0 - p.y) / s
        } else {
            (-5.0 - p.y) / s
        };
        let expect = tx.min(ty);
        assert!(
            (f64::from(d) - expect).abs() < 1e-5,
            "ray {k}: {d} vs {expect}"
        );
    }
    // I-TD3 defaults: 16 rays, 10 m, normalized; beyond range is exactly 1.
    let fan = RayFan::default();
    assert_eq!(fan.len(), 16);
    assert_eq!(fan.range(), 10.0);
    let mut out = vec![0.0f32; 16];
    fan.cast_into(&Scene::new(), &p, 0.0, &mut out).unwrap();
    assert!(out.iter().all(|&x| x == 1.0));
    fan.cast_into(&room(), &Point3::origin(), 0.0, &mut out)
        .unwrap();
    assert!((out[0] - 0.5).abs() < 1e-6, "{}", out[0]);
    assert!((out[2] - (50f64.sqrt() / 10.0) as f32).abs() < 1e-6);
}

#[test]
fn partial_fan_spans_symmetrically() {
    let fan = RayFan::new(5, PI, 10.0, false).unwrap();
    let first = fan.direction(0, 0.0).unwrap();
    let mid = fan.direction(2, 0.0).unwrap();
    let last = fan.direction(4, 0.0).unwrap();
    assert!((first - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    assert!((mid - Vector3::x()).norm() < 1e-12);
    assert!((last - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    let d = fan.direction(1, FRAC_PI_2).unwrap();
    assert!((d - Vector3::new(0.5f64.sqrt(), 0.5f64.sqrt(), 0.0)).norm() < 1e-12);
    assert!(RayFan::new(0, PI, 10.0, false).is_err());
    assert!(RayFan::new(3, 0.0, 10.0, false).is_err());
    assert!(RayFan::new(3, PI, f64::NAN, false).is_err());
    let mut short = [0.0f32; 4];
    assert!(
        fan.cast_into(&room(), &Point3::origin(), 0.0, &mut short)
            .is_err()
    );
}

#[test]
fn corridor_layout_matches_the_thesis() {
    let c = ThesisCorridor::default();
    assert_eq!(c.pitch(), 4.0);
    for k in 0..4 {
        assert!((c.level_x(k) - (18.5 + 10.8 * k as f64)).abs() < 1e-12);
    }
    // Centered: vertical columns at y = 0, +-4, +-8 (|y| < 10.9); horizontal at z = 7.5 + 4j in
    // (0, 15): 3.5, 7.5, 11.5.
    assert_eq!(c.vertical_columns(0.0), vec![-8.0, -4.0, 0.0, 4.0, 8.0]);
    assert_eq!(c.horizontal_columns(0.0), vec![3.5, 7.5, 11.5]);
    // Shifted by 3 m: the lattice follows the middle column.
    assert_eq!(c.vertical_columns(3.0), vec![-9.0, -5.0, -1.0, 3.0, 7.0]);
    let shifts = [
        LevelShift {
            vertical: 3.0,
            horizontal: -3.0,
        },
        LevelShift::default(),
        LevelShift {
            vertical: -1.5,
            horizontal: 2.0,
        },
        LevelShift::default(),
    ];
    let (scene, parts) = c.build_with_parts(&shifts).unwrap();
    assert_eq!(parts.len(), scene.len());
    assert_eq!(
        parts.iter().filter(|p| **p == CorridorPart::Wall).count(),
        6
    );
    // Every opening between neighbouring columns is the 3 m gap.
    for ys in [c.vertical_columns(3.0), c.horizontal_columns(-3.0)] {
        for w in ys.windows(2) {
            assert!((w[1] - w[0] - 1.0 - 3.0).abs() < 1e-12);
        }
    }
    // A ray down the corridor axis at the height of a horizontal column hits level 1's column
    // front at x = 18.5 - 0.5; one through a gap passes level 1.
    let hit = scene
        .cast_ray(
            &Ray::new(Point3::new(2.0, 1.0, 4.5), Vector3::x()).unwrap(),
            100.0,
        )
        .unwrap();
    assert!((hit.t - 16.0).abs() < 1e-9, "{}", hit.t);
    assert_eq!(parts[hit.primitive], CorridorPart::HorizontalColumn(0));
    let hit = scene
        .cast_ray(
            &Ray::new(Point3::new(2.0, 1.0, 6.5), Vector3::x()).unwrap(),
            100.0,
        )
        .unwrap();
    assert!(hit.t > 17.0);
    // The far wall closes the corridor.
    let hit = scene
        .cast_ray(
            &Ray::new(Point3::new(60.0, 1.0, 6.5), Vector3::x()).unwrap(),
            100.0,
        )
        .unwrap();
    assert!((hit.t - 1.3).abs() < 1e-9);
    assert!(c.build(&shifts[..3]).is_err());
    let mut bad = ThesisCorridor::default();
    bad.gap = 0.0;
    assert!(bad.build_centered().is_err());
}

#[test]
fn set_refits_like_a_rebuild() {
    let mut prims: Vec<Primitive> = (0..40)
        .map(|i| {
            let x = f64::from(i) * 1.5;
            Sphere::new(Point3::new(x, (x * 0.7).sin() * 3.0, 0.0), 0.4)
                .unwrap()
                .into()
        })
        .collect();
    let mut scene = Scene::from_primitives(prims.clone());
    // Move a few spheres far away and one box in; compare to a fresh build.
    for (i, p) in [
        (
            3,
            Sphere::new(Point3::new(0.0, 0.0, 30.0), 2.0)
                .unwrap()
                .into(),
        ),
        (
            17,
            Aabb::new(Point3::new(-1.0, -1.0, -1.0), Point3::new(1.0, 1.0, 1.0))
                .unwrap()
                .into(),
        ),
        (
            39,
            Plane::new(Point3::new(0.0, 0.0, -2.0), Vector3::z())
                .unwrap()
                .into(),
        ),
    ] {
        scene.set(i, p).unwrap();
        prims[i] = p;
    }
    let fresh = Scene::from_primitives(prims);
    for k in 0..500 {
        let a = f64::from(k) * 0.123;
        let o = Point3::new(a.cos() * 20.0, a.sin() * 20.0, (a * 3.0).sin() * 10.0);
        let ray = Ray::new(
            o,
            Point3::new(20.0, 0.0, 0.0) - o + Vector3::new(0.0, a.sin(), 1.0),
        )
        .unwrap();
        let x = scene.cast_ray(&ray, 100.0).map(|h| h.t);
        let y = fresh.cast_ray(&ray, 100.0).map(|h| h.t);
        assert_eq!(x, y);
        assert_eq!(x, scene.cast_ray_brute_force(&ray, 100.0).map(|h| h.t));
    }
    assert!(
        scene
            .set(40, Sphere::new(Point3::origin(), 1.0).unwrap())
            .is_err()
    );
}

#[test]
fn distance_and_overlap_queries() {
    let scene = Scene::from_primitives(vec![
        Sphere::new(Point3::new(3.0, 0.0, 0.0), 1.0).unwrap().into(),
        Aabb::new(Point3::new(-1.0, 5.0, -1.0), Point3::new(1.0, 6.0, 1.0))
            .unwrap()
            .into(),
    ]);
    let p = Point3::origin();
    assert!((scene.distance(&p).unwrap() - 2.0).abs() < 1e-12);
    assert_eq!(scene.nearest_within(&p, 1.9), None);
    assert_eq!(scene.nearest_within(&p, 2.5).map(|(i, _)| i), Some(0));
    assert!(!scene.overlaps_sphere(&p, 1.99));
    assert!(scene.overlaps_sphere(&p, 2.01));
    assert!((scene.distance(&Point3::new(0.0, 4.0, 0.0)).unwrap() - 1.0).abs() < 1e-12);
    let mut found = Vec::new();
    scene.query_box(
        &Point3::new(-0.5, 4.0, -0.5),
        &Point3::new(0.5, 5.5, 0.5),
        &mut found,
    );
    assert_eq!(found, vec![1]);
    assert_eq!(Scene::new().distance(&p), None);
    // A sphere already touching: fraction 0 with a normal away from the primitive.
    let hit = scene
        .sweep_sphere(
            &Point3::new(1.5, 0.0, 0.0),
            &Point3::new(-5.0, 0.0, 0.0),
            0.6,
        )
        .unwrap()
        .unwrap();
    assert_eq!(hit.fraction, 0.0);
    assert!((hit.normal - (-Vector3::x())).norm() < 1e-9);
    // Head-on: contact when the centers are 1 + 0.5 apart.
    let hit = scene
        .sweep_sphere(
            &Point3::new(-5.0, 0.0, 0.0),
            &Point3::new(5.0, 0.0, 0.0),
            0.5,
        )
        .unwrap()
        .unwrap();
    assert!((hit.distance - 6.5).abs() < 1e-12);
    assert!((hit.fraction - 0.65).abs() < 1e-12);
    assert!((hit.center - Point3::new(1.5, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn pgm_round_trip() {
    let depth: Vec<f32> = (0..12).map(|i| i as f32 / 11.0).collect();
    let mut buf = Vec::new();
    image::write_pgm(&mut buf, 4, 3, &depth, 1.0).unwrap();
    let header = b"P5\n4 3\n255\n";
    assert_eq!(&buf[..header.len()], header);
    let px = &buf[header.len()..];
    for (p, d) in px.iter().zip(&depth) {
        assert_eq!(*p, (d * 255.0).round() as u8);
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.png");
    image::write_png(std::fs::File::create(&path).unwrap(), 4, 3, &depth, 1.0).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 40);
}

#[test]
fn translated_primitives_move_rigidly() {
    let v = Vector3::new(0.5, -2.0, 1.25);
    let prims: Vec<Primitive> = vec![
        Plane::new(Point3::new(1.0, 2.0, 3.0), Vector3::new(1.0, 1.0, 0.0))
            .unwrap()
            .into(),
        Aabb::new(Point3::new(-1.0, -1.0, -1.0), Point3::new(1.0, 2.0, 1.0))
            .unwrap()
            .into(),
        Sphere::new(Point3::new(3.0, 0.0, 0.0), 1.0).unwrap().into(),
        kestrel_raycast::Cylinder::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 3.0), 0.5)
            .unwrap()
            .into(),
        kestrel_raycast::Capsule::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 3.0), 0.5)
            .unwrap()
            .into(),
        kestrel_raycast::Obb::new(
            Point3::new(2.0, 1.0, 0.0),
            Vector3::new(1.0, 0.5, 0.25),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1),
        )
        .unwrap()
        .into(),
    ];
    for p in prims {
        let q = p.translated(&v).unwrap();
        for k in 0..50 {
            let a = f64::from(k);
            let x = Point3::new(
                (a * 0.37).sin() * 4.0,
                (a * 0.91).cos() * 4.0,
                (a * 0.13).sin() * 4.0,
            );
            assert!((p.distance(&x) - q.distance(&(x + v))).abs() < 1e-9);
            assert_eq!(p.contains(&x), q.contains(&(x + v)));
        }
    }
    let s: Primitive = Sphere::new(Point3::origin(), 1.0).unwrap().into();
    assert!(s.translated(&Vector3::new(2e9, 0.0, 0.0)).is_err());
}
