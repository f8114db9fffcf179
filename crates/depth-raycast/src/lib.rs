//! # kestrel-raycast
//!
//! A pinhole depth camera and exact analytic ray casting, the sensor half of Kestrel's
//! replacement for AirSim + Unreal (docs/papers.md §1, §3, §5).
//!
//! - [`Primitive`]s: half-space [`Plane`]s, [`Aabb`] and [`Obb`] boxes, [`Sphere`]s, finite
//!   [`Cylinder`]s and [`Capsule`]s in any orientation. Every ray hit is a closed form (quadratic
//!   roots and slab intervals, in `f64`).
//! - A [`Scene`] with a BVH broad phase: [`Scene::cast_ray`], [`Scene::sweep_sphere`] (the exact
//!   earliest contact of a moving ball, so a fast drone cannot tunnel through a 1 m column),
//!   [`Scene::distance`], [`Scene::overlaps_sphere`].
//! - A [`Camera`] with AirSim's two depth conventions ([`DepthKind::Perspective`] and
//!   [`DepthKind::Planar`]), range capping and normalization to `[0, 1]`.
//!   [`Camera::render_into`] fills a caller's `&mut [f32]` with no allocation: rays go in 8 x 8
//!   tiles, each tile's frustum culls the BVH, and the surviving primitives are intersected with
//!   all 64 rays in a tight loop. The result equals a brute-force per-pixel cast over every
//!   primitive ([`Camera::render_reference_into`]) bit for bit. `render_into_par` (feature
//!   `parallel`) splits rows over rayon with the same output.
//! - A [`RayFan`]: a horizontal fan of rays for nearest-obstacle features (I-TD3's 16 rays, 10 m).
//! - [`ThesisCorridor`]: the thesis arena (61.3 x 21.8 x 15 m, four lattice levels of 1 m columns
//!   with 3 m gaps) built from parameters, including the per-level middle-column shifts.
//! - [`image`]: PGM (8/16-bit) and PNG writers for depth frames.
//! - `rapier` (feature, on by default): `RapierScene`, the same scene as rapier3d colliders cast
//!   through rapier's query pipeline, used as the cross-check and the speed reference.
//!
//! ## Example
//!
//! ```
//! use kestrel_raycast::{Camera, CameraConfig, Cylinder, Plane, Scene};
//! use nalgebra::{Point3, UnitQuaternion, Vector3};
//!
//! // A floor and one vertical 1 m column 5 m ahead of a camera at 1.5 m height.
//! let mut scene = Scene::new();
//! scene.push(Plane::new(Point3::origin(), Vector3::z())?);
//! scene.push(Cylinder::new(Point3::new(5.0, 0.0, 0.0), Point3::new(5.0, 0.0, 3.0), 0.5)?);
//!
//! let cfg = CameraConfig::default().with_resolution(15, 15).with_normalize(false);
//! let cam = Camera::new(cfg)?.with_pose(Point3::new(0.0, 0.0, 1.5), UnitQuaternion::identity())?;
//! let mut depth = vec![0.0f32; cam.pixel_count()];
//! cam.render_into(&scene, &mut depth)?;
//!
//! // The center pixel (7, 7) looks straight ahead and meets the column's front at x = 4.5.
//! let center = depth[7 * 15 + 7];
//! assert!((center - 4.5).abs() < 1e-6, "{center}");
//! // The bottom row sees the floor; nothing is farther than the 20 m range.
//! assert!(depth.iter().all(|&d| d > 0.0 && d <= 20.0));
//! # Ok::<(), kestrel_raycast::RaycastError>(())
//! ```
//!
//! ## Conventions
//!
//! - World: right-handed, `z` up, metres, `f64` throughout; frames are `f32`.
//! - Primitives are solids: a ray starting inside one hits at `t = 0`.
//! - Camera frame: `+x` forward, `+y` left, `+z` up; the pose's rotation maps camera to world.
//!   Images are row-major, row 0 at the top. Pixel `(u, v)` looks through its center. Square
//!   pixels: `f = (w/2) / tan(hfov/2)`.
//! - `DepthPerspective`: distance along the pixel's ray, capped at `max_range`.
//!   `DepthPlanar`: the camera-frame `x` of the hit, with the far plane at `max_range`. No hit
//!   gives `max_range`, i.e. exactly `1.0` when normalized.
//!
//! ## Cross-check against rapier (parry) and what it showed
//!
//! The tests cast the same scenes through both backends. They compare every hit to 1e-4 m
//! (rapier is `f32`). Balls, cuboids, capsules and half-spaces agree everywhere. Parry casts rays
//! on cylinders with a GJK support-map routine, and that routine is not exact. Its depth error
//! grows with the column's length: up to 2.4 mm for a 1 m long, 1 m diameter column, and 2.9 cm
//! for a 21.8 m thesis column (about a third of rays off by more than 1e-4 m). On grazing rays it
//! reports phantom hits, up to about 1.5 mm off the surface. It never missed a real hit in these
//! tests. At every disagreement the tests check the analytic answer against an independently
//! written closed form. The crate README has the table.
//!
//! Swept spheres agree with rapier's shape casts within 1e-3 m.

#![warn(missing_docs)]

mod bvh;
mod camera;
pub mod corridor;
mod error;
mod fan;
pub mod image;
mod primitive;
#[cfg(feature = "rapier")]
mod rapier;
mod scene;

pub use camera::{Camera, CameraConfig, DepthKind};
pub use corridor::{CorridorPart, LevelShift, ThesisCorridor};
pub use error::RaycastError;
pub use fan::RayFan;
pub use primitive::{Aabb, Capsule, Cylinder, MAX_COORD, Obb, Plane, Primitive, Sphere};
#[cfg(feature = "rapier")]
pub use rapier::RapierScene;
pub use scene::{Hit, Ray, Scene, SweepHit};
