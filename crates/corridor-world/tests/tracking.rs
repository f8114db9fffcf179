//! tracking (docs/papers.md §5): env contract, detector geometry and noise statistics.

use kestrel_core::{Env, check_env};
use kestrel_corridor::tracking::iou;
use kestrel_corridor::{Detector, Tracking};
use nalgebra::Vector3;

#[test]
fn check_env_passes() {
    let mut env = Tracking::paper();
    check_env(&mut env, 2).unwrap();
    assert_eq!(env.observation_space().flat_dim(), 17);
}

#[test]
fn iou_closed_forms() {
    assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[0.0, 0.0, 2.0, 2.0]), 1.0);
    assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[2.0, 0.0, 4.0, 2.0]), 0.0);
    // Overlap 1 x 2 = 2, union 4 + 4 - 2 = 6.
    assert!((iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-12);
}

#[test]
fn camera_geometry() {
    let d = Detector::default();
    let cam = Vector3::new(0.0, 0.0, 3.0);
    // The optical axis meets the ground 3 / tan(30°) ahead and projects to the image center.
    let ahead = Vector3::new(3.0 / 30f64.to_radians().tan(), 0.0, 0.0);
    let px = d.project(&cam, 0.0, &ahead).unwrap();
    assert!((px[0] - 320.0).abs() < 1e-9 && (px[1] - 240.0).abs() < 1e-9);
    let g = d.ground_point(&cam, 0.0, [320.0, 240.0]).unwrap();
    assert!((g - ahead).norm() < 1e-9);
    // A point to the left appears left of center; rotated headings agree.
    let left = Vector3::new(5.0, 2.0, 0.0);
    assert!(d.project(&cam, 0.0, &left).unwrap()[0] < 320.0);
    let yaw = 1.1;
    let (s, c) = f64::sin_cos(yaw);
    let rot = Vector3::new(c * 5.0 - s * 2.0, s * 5.0 + c * 2.0, 0.0);
    let a = d.project(&cam, 0.0, &left).unwrap();
    let b = d.project(&cam, yaw, &rot).unwrap();
    assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
    let back = d.ground_point(&cam, yaw, b).unwrap();
    assert!((back - rot).norm() < 1e-9);
    assert!(
        d.project(&cam, 0.0, &Vector3::new(-5.0, 0.0, 0.0))
            .is_none()
    );
}

/// A pursuit pilot: turn toward the target, approach to 5 m, then hold.
fn pursue(env: &Tracking) -> usize {
    let d = env.target() - env.position();
    let bearing = d.y.atan2(d.x) - env.yaw();
    let b = bearing.sin().atan2(bearing.cos());
    if b > 0.3 {
        1
    } else if b < -0.3 {
        2
    } else if (d.x * d.x + d.y * d.y).sqrt() > 5.5 {
        0
    } else {
        3
    }
}

#[test]
fn detector_statistics_match_its_noise_and_miss_rate() {
    let mut env = Tracking::paper();
    let mut successes = 0;
    for seed in 0..8 {
        env.reset(Some(seed)).unwrap();
        loop {
            let s = env.step(&pursue(&env)).unwrap();
            if s.done() {
                if s.info.success() == Some(true) {
                    successes += 1;
                }
                break;
            }
        }
    }
    let st = env.detector_stats();
    eprintln!(
        "detector: {st:?}, mean IoU {:.3}, AP50 {:.3}, pursuit successes {successes}/8",
        st.mean_iou(),
        st.ap50()
    );
    assert!(st.visible > 300, "{st:?}");
    // Misses with probability 0.1: detections / visible ~ 0.9 (binomial, > 4 sigma margin).
    let rate = st.detections as f64 / st.visible as f64;
    assert!((rate - 0.9).abs() < 0.06, "{rate}");
    // 4 px noise on boxes tens of pixels wide: high IoU, AP@0.5 close to the detection rate.
    assert!(st.mean_iou() > 0.7, "{}", st.mean_iou());
    assert!(
        st.ap50() <= rate + 1e-12 && st.ap50() > 0.7,
        "{}",
        st.ap50()
    );
    assert!(successes >= 4, "{successes}/8");
}

#[test]
fn bad_detectors_are_errors() {
    for d in [
        Detector {
            miss: 1.5,
            ..Detector::default()
        },
        Detector {
            sigma_px: f64::NAN,
            ..Detector::default()
        },
        Detector {
            focal: 0.0,
            ..Detector::default()
        },
    ] {
        assert!(Tracking::new(d).is_err());
    }
    let mut env = Tracking::paper();
    assert!(env.step(&0).is_err(), "step before reset");
    env.reset(Some(0)).unwrap();
    assert!(env.step(&4).is_err());
}
