//! The analytic kernels against rapier3d's query pipeline on the same scenes.
//!
//! rapier is `f32`, so both results are compared with a 1e-4 m tolerance. Every disagreement is
//! settled by an independent closed-form computation (for cylinders: a direct 2-D circle / cap
//! solution in the cylinder frame) and by the point-in-solid predicate, and counted per shape.
#![cfg(feature = "rapier")]

use kestrel_raycast::{
    Aabb, Camera, CameraConfig, Capsule, Cylinder, LevelShift, Obb, Plane, Primitive, RapierScene,
    Ray, Scene, Sphere, ThesisCorridor,
};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TOL: f64 = 1e-4;

/// Independent closed form for a finite cylinder: solve in the cylinder frame with an explicit
/// basis, side by the quadratic's smaller root, caps by plane intersection plus a disk test.
fn cylinder_closed_form(c: &Cylinder, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let a = c.axis().into_inner();
    let e1 = a
        .cross(&if a.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let e2 = a.cross(&e1);
    let rel = o - c.center();
    let (ox, oy, oz) = (rel.dot(&e1), rel.dot(&e2), rel.dot(&a));
    let (dx, dy, dz) = (d.dot(&e1), d.dot(&e2), d.dot(&a));
    let (r, h) = (c.radius(), c.half_length());
    if ox * ox + oy * oy <= r * r && oz.abs() <= h {
        return Some(0.0);
    }
    let mut best: Option<f64> = None;
    let mut take = |t: f64| {
        if t >= 0.0 && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    };
    let qa = dx * dx + dy * dy;
    if qa > 0.0 {
        let qb = 2.0 * (ox * dx + oy * dy);
        let qc = ox * ox + oy * oy - r * r;
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            if (oz + t * dz).abs() <= h {
                take(t);
            }
        }
    }
    if dz != 0.0 {
        for zc in [-h, h] {
            let t = (zc - oz) / dz;
            let (x, y) = (ox + t * dx, oy + t * dy);
            if x * x + y * y <= r * r {
                take(t);
            }
        }
    }
    best
}

fn random_scene(rng: &mut ChaCha8Rng, n: usize) -> Scene {
    let mut prims: Vec<Primitive> = Vec::new();
    let v = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
    };
    // A floor far below so that most rays end somewhere.
    prims.push(
        Plane::new(Point3::new(0.0, 0.0, -12.0), Vector3::z())
            .unwrap()
            .into(),
    );
    while prims.len() < n {
        let c = Point3::from(v(rng) * 10.0);
        let r = rng.random_range(0.1..1.5);
        let p: Option<Primitive> = match rng.random_range(0..5) {
            0 => Aabb::from_center(c, v(rng).abs() + Vector3::repeat(0.1))
                .ok()
                .map(Into::into),
            1 => Obb::new(
                c,
                v(rng).abs() + Vector3::repeat(0.1),
                UnitQuaternion::from_scaled_axis(v(rng) * 3.0),
            )
            .ok()
            .map(Into::into),
            2 => Sphere::new(c, r).ok().map(Into::into),
            3 => Cylinder::new(c, c + v(rng) * 4.0, r).ok().map(Into::into),
            _ => Capsule::new(c, c + v(rng) * 4.0, r).ok().map(Into::into),
        };
        prims.extend(p);
    }
    Scene::from_primitives(prims)
}

#[derive(Default, Debug)]
struct Tally {
    rays: usize,
    agree: usize,
    /// Disagreements by the analytic hit's primitive kind (or rapier's when analytic missed).
    disagree: [usize; 6],
}

fn kind(p: &Primitive) -> usize {
    match p {
        Primitive::Plane(_) => 0,
        Primitive::Aabb(_) => 1,
        Primitive::Obb(_) => 2,
        Primitive::Sphere(_) => 3,
        Primitive::Cylinder(_) => 4,
        Primitive::Capsule(_) => 5,
    }
}

#[test]
fn analytic_and_rapier_agree_on_random_scenes() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut tally = Tally::default();
    for _scene in 0..12 {
        let scene = random_scene(&mut rng, 40);
        let rap = RapierScene::from_scene(&scene);
        assert_eq!(rap.len(), scene.len());
        for _ in 0..400 {
            let o = Point3::new(
                rng.random_range(-14.0..14.0),
                rng.random_range(-14.0..14.0),
                rng.random_range(-8.0..14.0),
            );
            let d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let Ok(ray) = Ray::new(o, d) else { continue };
            // Start outside everything (a ray from inside hits at 0 in both, trivially).
            if scene.primitives().iter().any(|p| p.distance(&o) < 1e-3) {
                continue;
            }
            let max_t = 40.0;
            let ours = scene.cast_ray(&ray, max_t);
            let theirs = rap.cast_ray(&o, &ray.dir, max_t);
            tally.rays += 1;
            let same = match (ours, theirs) {
                (Some(a), Some((t, _))) => (a.t - t).abs() <= TOL * (1.0 + a.t),
                (None, None) => true,
                // A hit within rounding of max_t on one side only.
                (Some(a), None) => a.t > max_t - TOL,
                (None, Some((t, _))) => t > max_t - TOL,
            };
            if same {
                tally.agree += 1;
                continue;
            }
            let prim_i = ours
                .map(|h| h.primitive)
                .or(theirs.map(|(_, i)| i))
                .unwrap();
            tally.disagree[kind(&scene.primitives()[prim_i])] += 1;
            // Settle it: every primitive's independent answer, the nearest wins.
            let mut truth: Option<f64> = None;
            for p in scene.primitives() {
                let t = match p {
                    Primitive::Cylinder(c) => cylinder_closed_form(c, &o, &ray.dir),
                    other => other.cast_ray(&o, &ray.dir, max_t),
                };
                if let Some(t) = t.filter(|&t| t <= max_t) {
                    truth = Some(truth.map_or(t, |b: f64| b.min(t)));
                }
            }
            match (ours, truth) {
                (Some(a), Some(t)) => assert!(
                    (a.t - t).abs() < 1e-9 * (1.0 + t),
                    "analytic {} vs closed form {t} (rapier {theirs:?})",
                    a.t
                ),
                (None, None) => {}
                (a, t) => panic!("analytic {a:?} vs closed form {t:?} (rapier {theirs:?})"),
            }
            if let Some(a) = ours {
                let p = &scene.primitives()[a.primitive];
                assert!(p.distance(&a.point) < 1e-7);
            }
        }
    }
    eprintln!("rapier cross-check: {tally:?} (kinds: plane, aabb, obb, sphere, cylinder, capsule)");
    // Closed-form shapes in parry agree everywhere.
    for k in [0, 1, 2, 3, 5] {
        assert_eq!(tally.disagree[k], 0, "non-cylinder disagreement: {tally:?}");
    }
    // Parry's GJK cylinder cast: what it does is documented in the crate docs and README; here
    // it must stay a small minority of rays.
    assert!(
        tally.disagree[4] * 50 <= tally.rays,
        "cylinder disagreements above 2%: {tally:?}"
    );
}

/// The thesis corridor seen from in front of level 1: walls agree to 1e-4 m; every pixel that
/// does not is a parry cylinder cast (long GJK-cast columns), and ours matches the closed form.
#[test]
fn corridor_frames_agree_with_rapier() {
    let shifts = [LevelShift {
        vertical: 1.3,
        horizontal: -0.7,
    }; 4];
    let scene = ThesisCorridor::default().build(&shifts).unwrap();
    let rap = RapierScene::from_scene(&scene);
    let w = 60;
    let cam = Camera::new(
        CameraConfig::default()
            .with_resolution(w, w)
            .with_normalize(false),
    )
    .unwrap()
    .with_pose(
        Point3::new(14.0, 0.3, 7.2),
        UnitQuaternion::from_euler_angles(0.0, 0.05, 0.1),
    )
    .unwrap();
    let mut a = vec![0.0f32; cam.pixel_count()];
    let mut b = vec![0.0f32; cam.pixel_count()];
    cam.render_into(&scene, &mut a).unwrap();
    rap.render_into(&cam, &mut b).unwrap();
    let (mut bad, mut same_prim_worst, mut false_hits, mut missed) =
        (0usize, 0.0f64, 0usize, 0usize);
    for i in 0..a.len() {
        let ray = cam.ray(i % w, i / w).unwrap();
        let ours = scene.cast_ray(&ray, 20.0);
        let theirs = rap.cast_ray(&ray.origin, &ray.dir, 20.0);
        let (ta, tb) = (f64::from(a[i]), f64::from(b[i]));
        if (ta - tb).abs() <= TOL * (1.0 + ta) {
            continue;
        }
        bad += 1;
        let h = ours.expect("the closed corridor always has a hit within 20 m here");
        // Our hit is the closed form of its primitive.
        if let Primitive::Cylinder(c) = &scene.primitives()[h.primitive] {
            let cf = cylinder_closed_form(c, &ray.origin, &ray.dir).unwrap();
            assert!((cf - h.t).abs() < 1e-9, "{cf} vs {}", h.t);
        }
        let (t_r, i_r) = theirs.expect("rapier hit");
        let rp = &scene.primitives()[i_r];
        assert!(
            matches!(rp, Primitive::Cylinder(_))
                || matches!(scene.primitives()[h.primitive], Primitive::Cylinder(_)),
            "a non-cylinder disagreement at pixel {i}: ours {h:?}, rapier {theirs:?}"
        );
        if i_r == h.primitive {
            same_prim_worst = same_prim_worst.max((t_r - h.t).abs());
        } else if t_r < h.t {
            // Rapier reports a cylinder that the ray misses: a grazing false positive.
            let miss = (0..=40_000)
                .map(|k| rp.distance(&ray.at(20.0 * f64::from(k) / 40_000.0)))
                .fold(f64::INFINITY, f64::min);
            assert!(
                miss > 0.0 && miss < 5e-3,
                "rapier false hit {miss} m off the surface"
            );
            false_hits += 1;
        } else {
            // Rapier passed by the column we hit: a missed hit.
            missed += 1;
        }
    }
    eprintln!(
        "corridor frame {w}x{w}: {bad} of {} pixels differ by > 1e-4 m (all parry cylinder casts); \
         worst same-column depth error {same_prim_worst:.4} m; {false_hits} grazing false hits; \
         {missed} missed columns",
        a.len()
    );
    assert!(bad * 10 <= a.len(), "{bad} pixels differ");
}

#[test]
fn sweeps_agree_with_rapier_shape_casts() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut checked = 0;
    let mut disagree = 0;
    for _ in 0..6 {
        let scene = random_scene(&mut rng, 30);
        let rap = RapierScene::from_scene(&scene);
        for _ in 0..150 {
            let p0 = Point3::new(
                rng.random_range(-14.0..14.0),
                rng.random_range(-14.0..14.0),
                rng.random_range(-8.0..14.0),
            );
            let r = rng.random_range(0.05..0.8);
            if scene.overlaps_sphere(&p0, r + 1e-3) {
                continue;
            }
            let d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let p1 = p0 + d * 10.0;
            let ours = scene.sweep_sphere(&p0, &p1, r).unwrap();
            let theirs = rap.sweep_sphere(&p0, &p1, r);
            checked += 1;
            let ok = match (ours, theirs) {
                (Some(a), Some((t, _))) => (a.distance - t).abs() <= 1e-3 * (1.0 + t),
                (None, None) => true,
                _ => false,
            };
            if !ok {
                disagree += 1;
                // Ours must be a real first contact.
                if let Some(a) = ours {
                    let dist = scene.distance(&a.center).unwrap();
                    assert!((dist - r).abs() < 1e-6, "{dist} vs {r}");
                }
            }
        }
    }
    eprintln!("sweep cross-check: {disagree} of {checked} sweeps differ from rapier by > 1e-3 m");
    assert!(disagree * 20 <= checked, "{disagree} of {checked}");
}

/// How parry's GJK cylinder ray cast error depends on the cylinder's length: rays aimed at random
/// points of the surface of a 1 m diameter column, from 5-15 m away.
#[test]
fn parry_cylinder_error_versus_length() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut report = Vec::new();
    for len in [1.0, 4.0, 15.0, 21.8] {
        let c = Cylinder::new(
            Point3::new(0.0, 0.0, -len / 2.0),
            Point3::new(0.0, 0.0, len / 2.0),
            0.5,
        )
        .unwrap();
        let scene = Scene::from_primitives(vec![c.into()]);
        let rap = RapierScene::from_scene(&scene);
        let (mut worst, mut over, mut misses, mut phantom, n) =
            (0.0f64, 0usize, 0usize, 0usize, 3000);
        for _ in 0..n {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let z = rng.random_range(-0.45..0.45) * len;
            // Two thirds aimed inside the column, one third grazing its side within +-1%.
            let k = if rng.random_range(0..3) == 0 {
                rng.random_range(0.99..1.01)
            } else {
                0.999
            };
            let target = Point3::new(0.5 * k * a.cos(), 0.5 * k * a.sin(), z);
            let b = rng.random_range(0.0..std::f64::consts::TAU);
            let o = Point3::new(0.0, 0.0, z)
                + Vector3::new(b.cos(), b.sin(), rng.random_range(-0.5..0.5))
                    * rng.random_range(5.0..15.0);
            let d = target - o;
            let ours = scene.cast_ray(&Ray::new(o, d).unwrap(), 40.0).map(|h| h.t);
            let cf = cylinder_closed_form(&c, &o, &d.normalize());
            assert_eq!(ours.is_some(), cf.is_some());
            if let (Some(a), Some(b)) = (ours, cf) {
                assert!((a - b).abs() < 1e-9);
            }
            match (ours, rap.cast_ray(&o, &d, 40.0)) {
                (Some(a), Some((t, _))) => {
                    worst = worst.max((a - t).abs());
                    if (a - t).abs() > TOL {
                        over += 1;
                    }
                }
                (Some(_), None) => misses += 1,
                (None, Some(_)) => phantom += 1,
                (None, None) => {}
            }
        }
        report.push(format!(
            "len {len} m: worst |dt| {worst:.2e} m, {over}/{n} above 1e-4 m, {misses} missed, \
             {phantom} phantom hits"
        ));
    }
    eprintln!("parry cylinder ray casts: {}", report.join("; "));
}
