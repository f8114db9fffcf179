//! Frame rendering: the tiled, BVH-culled renderer equals the brute-force per-pixel reference
//! exactly, and depth conventions follow their closed forms.

use kestrel_raycast::{
    Aabb, Camera, CameraConfig, Capsule, Cylinder, DepthKind, LevelShift, Obb, Plane, Primitive,
    Ray, Scene, Sphere, ThesisCorridor,
};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_primitive(rng: &mut ChaCha8Rng, spread: f64, offset: Vector3<f64>) -> Primitive {
    let p = |rng: &mut ChaCha8Rng| {
        offset
            + Vector3::new(
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
            )
    };
    let v = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
    };
    loop {
        let kind = rng.random_range(0..6);
        let c = p(rng);
        let c = Point3::from(c);
        let r = rng.random_range(0.05..1.5);
        let prim: Result<Primitive, _> = match kind {
            0 => Plane::new(Point3::from(c * 3.0), v(rng)).map(Into::into),
            1 => Aabb::from_center(c, v(rng).abs() + Vector3::repeat(0.05)).map(Into::into),
            2 => Obb::new(
                c,
                v(rng).abs() + Vector3::repeat(0.05),
                UnitQuaternion::from_scaled_axis(v(rng) * 3.0),
            )
            .map(Into::into),
            3 => Sphere::new(c, r).map(Into::into),
            4 => Cylinder::new(c, c + v(rng) * 3.0, r).map(Into::into),
            _ => Capsule::new(c, c + v(rng) * 3.0, r).map(Into::into),
        };
        if let Ok(prim) = prim {
            return prim;
        }
    }
}

/// A random scene of `n` primitives: a few half-spaces far away and bounded shapes around.
pub fn random_scene(seed: u64, n: usize, offset: Vector3<f64>) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut prims = Vec::new();
    while prims.len() < n {
        let p = random_primitive(&mut rng, 10.0, offset);
        // Keep half-spaces rare so that they do not swallow the camera.
        if matches!(p, Primitive::Plane(_)) && rng.random_range(0..4) != 0 {
            continue;
        }
        prims.push(p);
    }
    Scene::from_primitives(prims)
}

fn assert_frames_equal(cam: &Camera, scene: &Scene) {
    let mut a = vec![0.0f32; cam.pixel_count()];
    let mut b = vec![1.0f32; cam.pixel_count()];
    cam.render_into(scene, &mut a).unwrap();
    cam.render_reference_into(scene, &mut b).unwrap();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(
            x.to_bits(),
            y.to_bits(),
            "pixel {} ({}, {}): tiled {x} vs reference {y}",
            i,
            i % cam.width(),
            i / cam.width()
        );
    }
    #[cfg(feature = "parallel")]
    {
        let mut c = vec![0.0f32; cam.pixel_count()];
        cam.render_into_par(scene, &mut c).unwrap();
        assert_eq!(a, c, "parallel rows differ");
    }
    // Single-ray path through the BVH agrees too.
    let (w, h) = (cam.width(), cam.height());
    for &(u, v) in &[(0, 0), (w / 2, h / 2), (w - 1, 3.min(h - 1))] {
        assert_eq!(cam.depth_at(scene, u, v).unwrap(), a[v * cam.width() + u]);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn tiled_render_equals_brute_force(
        seed in any::<u64>(),
        n in 1usize..120,
        w in 1usize..40,
        h in 1usize..40,
        fov in 20.0f64..150.0,
        planar in any::<bool>(),
        normalize in any::<bool>(),
        yaw in -3.2f64..3.2,
        pitch in -1.5f64..1.5,
        roll in -3.2f64..3.2,
    ) {
        let scene = random_scene(seed, n, Vector3::zeros());
        let cfg = CameraConfig::default()
            .with_resolution(w, h)
            .with_hfov_deg(fov)
            .with_max_range(15.0)
            .with_kind(if planar { DepthKind::Planar } else { DepthKind::Perspective })
            .with_normalize(normalize);
        let cam = Camera::new(cfg)
            .unwrap()
            .with_pose(
                Point3::new(0.3, -0.2, 0.1),
                UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            )
            .unwrap();
        assert_frames_equal(&cam, &scene);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// Far from the origin the kernels lose precision to cancellation; the broad phase's padding
    /// keeps the culled render identical to the brute-force one there too.
    #[test]
    fn tiled_render_equals_brute_force_far_away(
        seed in any::<u64>(),
        n in 1usize..60,
        exp in 3i32..9,
        yaw in -3.2f64..3.2,
    ) {
        let offset = Vector3::new(1.0, -0.7, 0.4) * 10f64.powi(exp);
        let scene = random_scene(seed, n, offset);
        let cam = Camera::new(CameraConfig::default().with_resolution(24, 20).with_max_range(30.0))
            .unwrap()
            .with_pose(Point3::from(offset), UnitQuaternion::from_euler_angles(0.0, 0.2, yaw))
            .unwrap();
        assert_frames_equal(&cam, &scene);
        let ray = cam.ray(5, 5).unwrap();
        let a = scene.cast_ray(&ray, 30.0).map(|h| h.t);
        let b = scene.cast_ray_brute_force(&ray, 30.0).map(|h| h.t);
        prop_assert_eq!(a, b);
    }
}

#[test]
fn corridor_frame_equals_brute_force() {
    let shifts = [
        LevelShift {
            vertical: 1.3,
            horizontal: -0.7,
        },
        LevelShift {
            vertical: -2.1,
            horizontal: 2.4,
        },
        LevelShift {
            vertical: 0.4,
            horizontal: -2.9,
        },
        LevelShift {
            vertical: 2.8,
            horizontal: 1.1,
        },
    ];
    let scene = ThesisCorridor::default().build(&shifts).unwrap();
    for (pos, yaw) in [
        (Point3::new(2.0, 0.3, 7.2), 0.0),
        (Point3::new(17.0, -4.0, 3.0), 0.4),
        (Point3::new(40.0, 9.0, 13.0), 2.0),
    ] {
        for kind in [DepthKind::Perspective, DepthKind::Planar] {
            let cam = Camera::new(CameraConfig::default().with_kind(kind))
                .unwrap()
                .with_pose(pos, UnitQuaternion::from_euler_angles(0.0, 0.1, yaw))
                .unwrap();
            assert_frames_equal(&cam, &scene);
        }
    }
}

#[test]
fn wall_depths_follow_closed_forms() {
    // Camera 7 m in front of a wall x = 7, looking at it: perspective depth is 7 / cos(angle),
    // planar depth is 7 everywhere.
    let scene = Scene::from_primitives(vec![
        Plane::new(Point3::new(7.0, 0.0, 0.0), -Vector3::x())
            .unwrap()
            .into(),
    ]);
    for kind in [DepthKind::Perspective, DepthKind::Planar] {
        let cam = Camera::new(
            CameraConfig::default()
                .with_resolution(31, 17)
                .with_kind(kind)
                .with_normalize(false),
        )
        .unwrap();
        let f = cam.focal_px();
        let mut out = vec![0.0f32; cam.pixel_count()];
        cam.render_into(&scene, &mut out).unwrap();
        for v in 0..17 {
            for u in 0..31 {
                let x = u as f64 + 0.5 - 15.5;
                let y = v as f64 + 0.5 - 8.5;
                let expect = match kind {
                    DepthKind::Perspective => 7.0 * (f * f + x * x + y * y).sqrt() / f,
                    _ => 7.0,
                };
                let got = f64::from(out[v * 31 + u]);
                assert!(
                    (got - expect).abs() < 1e-5,
                    "{kind:?} ({u},{v}): {got} vs {expect}"
                );
            }
        }
    }
}

#[test]
fn empty_scene_and_far_walls_give_max_range() {
    let scene = Scene::from_primitives(vec![
        Plane::new(Point3::new(100.0, 0.0, 0.0), -Vector3::x())
            .unwrap()
            .into(),
    ]);
    for kind in [DepthKind::Perspective, DepthKind::Planar] {
        let cam = Camera::new(
            CameraConfig::default()
                .with_resolution(9, 9)
                .with_kind(kind),
        )
        .unwrap();
        let mut out = vec![0.0f32; 81];
        cam.render_into(&scene, &mut out).unwrap();
        assert!(out.iter().all(|&d| d == 1.0));
        cam.render_into(&Scene::new(), &mut out).unwrap();
        assert!(out.iter().all(|&d| d == 1.0));
    }
    // Planar: a wall at 19 m is inside the range even at the image corner, where the ray
    // length is 19 / cos > 20.
    let scene = Scene::from_primitives(vec![
        Plane::new(Point3::new(19.0, 0.0, 0.0), -Vector3::x())
            .unwrap()
            .into(),
    ]);
    let cam = Camera::new(
        CameraConfig::default()
            .with_resolution(9, 9)
            .with_kind(DepthKind::Planar)
            .with_normalize(false),
    )
    .unwrap();
    let mut out = vec![0.0f32; 81];
    cam.render_into(&scene, &mut out).unwrap();
    assert!(out.iter().all(|&d| (d - 19.0).abs() < 1e-5), "{out:?}");
}

#[test]
fn bad_buffer_and_camera_are_errors() {
    let cam = Camera::new(CameraConfig::default().with_resolution(4, 4)).unwrap();
    assert!(cam.render_into(&Scene::new(), &mut [0.0; 15]).is_err());
    assert!(Camera::new(CameraConfig::default().with_resolution(0, 4)).is_err());
    assert!(Camera::new(CameraConfig::default().with_hfov_deg(180.0)).is_err());
    assert!(Camera::new(CameraConfig::default().with_hfov_deg(f64::NAN)).is_err());
    assert!(Camera::new(CameraConfig::default().with_max_range(-1.0)).is_err());
    let mut cam = cam;
    assert!(
        cam.set_pose(Point3::new(f64::NAN, 0.0, 0.0), UnitQuaternion::identity())
            .is_err()
    );
    assert!(Ray::new(Point3::origin(), Vector3::zeros()).is_err());
    // A zero quaternion is not a rotation (found by the fuzz target).
    let zero = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0));
    assert!(cam.set_pose(Point3::origin(), zero).is_err());
    assert!(Obb::new(Point3::origin(), Vector3::repeat(1.0), zero).is_err());
    // An unnormalized one is renormalized.
    let big = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0));
    cam.set_pose(Point3::origin(), big).unwrap();
    assert!((cam.orientation().into_inner().norm() - 1.0).abs() < 1e-15);
}
