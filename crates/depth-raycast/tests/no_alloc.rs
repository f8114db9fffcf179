//! `render_into`, `RayFan::cast_into`, `cast_ray` and `sweep_sphere` allocate nothing: counted
//! with a wrapping global allocator.

// Unsafe code here: a counting global allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use kestrel_raycast::{Camera, CameraConfig, LevelShift, Ray, RayFan, ThesisCorridor};
use nalgebra::{Point3, UnitQuaternion, Vector3};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn hot_paths_do_not_allocate() {
    let scene = ThesisCorridor::default()
        .build(&[LevelShift::default(); 4])
        .unwrap();
    let mut cam = Camera::new(CameraConfig::default()).unwrap();
    let mut frame = vec![0.0f32; cam.pixel_count()];
    let fan = RayFan::default();
    let mut fan_out = vec![0.0f32; fan.len()];
    let before = ALLOCS.load(Ordering::SeqCst);
    for k in 0..5 {
        let x = 2.0 + f64::from(k) * 3.0;
        cam.set_pose(
            Point3::new(x, 0.3, 7.2),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * f64::from(k)),
        )
        .unwrap();
        cam.render_into(&scene, &mut frame).unwrap();
        fan.cast_into(&scene, &Point3::new(x, 0.3, 7.2), 0.2, &mut fan_out)
            .unwrap();
        let ray = Ray::new(Point3::new(x, 0.0, 7.0), Vector3::x()).unwrap();
        assert!(scene.cast_ray(&ray, 100.0).is_some());
        let _ = scene
            .sweep_sphere(
                &Point3::new(x, 0.0, 7.0),
                &Point3::new(x + 10.0, 0.0, 7.0),
                0.3,
            )
            .unwrap();
    }
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        before,
        "a hot path allocated"
    );
}
