//! The rapier3d backend (feature `rapier`): the same scene as rapier colliders, cast through
//! rapier's query pipeline (`BroadPhaseBvh::as_query_pipeline`, rapier 0.36). It serves as an
//! independent reference for the analytic kernels and as the speed baseline in the benches.
//!
//! rapier3d is single precision (`f32`); inputs are rounded to `f32` on the way in.
//! Shapes map one to one: half-space, cuboid (axis-aligned or posed), ball, cylinder (rapier's
//! cylinder is along its local `y`, rotated onto the primitive's axis), capsule (`capsule_y`
//! posed the same way). Parry casts rays on balls, cuboids, capsules and half-spaces in closed
//! form, but on cylinders through a GJK-based support-map ray cast; see the crate docs for what
//! the cross-check tests measured.

use nalgebra::{Point3, Vector3};
use rapier3d::geometry::{
    BroadPhaseBvh, ColliderBuilder, ColliderHandle, ColliderSet, NarrowPhase, Ray, SharedShape,
};
use rapier3d::math::{Pose, Rotation, Vector as RVec};
use rapier3d::parry::query::ShapeCastOptions;
use rapier3d::parry::shape::Ball;
use rapier3d::prelude::{IntegrationParameters, QueryFilter, RigidBodySet};

use crate::camera::{Camera, DepthKind};
use crate::error::RaycastError;
use crate::primitive::Primitive;
use crate::scene::Scene;

fn v32(v: &Vector3<f64>) -> RVec {
    RVec::new(v.x as f32, v.y as f32, v.z as f32)
}

fn p32(p: &Point3<f64>) -> RVec {
    v32(&p.coords)
}

/// Rotation taking local `+y` onto the unit axis `a`.
fn y_to(a: &Vector3<f64>) -> Rotation {
    Rotation::from_rotation_arc(RVec::Y, v32(a).normalize())
}

/// A rapier collider world mirroring a [`Scene`]. Collider `i` is primitive `i`.
pub struct RapierScene {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    /// Primitive index by collider raw index.
    index: Vec<usize>,
}

impl std::fmt::Debug for RapierScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RapierScene")
            .field("colliders", &self.colliders.len())
            .finish_non_exhaustive()
    }
}

impl RapierScene {
    /// Builds one collider per primitive and fills rapier's BVH broad phase.
    pub fn from_scene(scene: &Scene) -> Self {
        let bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut broad_phase = BroadPhaseBvh::new();
        let params = IntegrationParameters::default();
        let mut index = Vec::new();
        for (i, p) in scene.primitives().iter().enumerate() {
            let builder = match p {
                Primitive::Plane(pl) => {
                    let n = pl.normal().into_inner();
                    ColliderBuilder::new(SharedShape::halfspace(v32(&n)))
                        .translation(v32(&(n * pl.offset())))
                }
                Primitive::Aabb(b) => {
                    let h = b.half_extents();
                    ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                        .translation(p32(&b.center()))
                }
                Primitive::Obb(b) => {
                    let h = b.half_extents();
                    let q = b.rotation();
                    let rot = Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32)
                        .normalize();
                    ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                        .position(Pose::from_parts(p32(&b.center()), rot))
                }
                Primitive::Sphere(s) => {
                    ColliderBuilder::ball(s.radius() as f32).translation(p32(&s.center()))
                }
                Primitive::Cylinder(c) => {
                    ColliderBuilder::cylinder(c.half_length() as f32, c.radius() as f32).position(
                        Pose::from_parts(p32(&c.center()), y_to(&c.axis().into_inner())),
                    )
                }
                Primitive::Capsule(c) => {
                    ColliderBuilder::capsule_y(c.half_length() as f32, c.radius() as f32).position(
                        Pose::from_parts(p32(&c.center()), y_to(&c.axis().into_inner())),
                    )
                }
            };
            let handle: ColliderHandle = colliders.insert(builder.build());
            let aabb = colliders[handle].compute_aabb();
            broad_phase.set_aabb(&params, handle, aabb);
            let raw = handle.into_raw_parts().0 as usize;
            if index.len() <= raw {
                index.resize(raw + 1, usize::MAX);
            }
            index[raw] = i;
        }
        Self {
            bodies,
            colliders,
            broad_phase,
            narrow_phase: NarrowPhase::new(),
            index,
        }
    }

    fn prim_index(&self, h: ColliderHandle) -> usize {
        self.index
            .get(h.into_raw_parts().0 as usize)
            .copied()
            .unwrap_or(usize::MAX)
    }

    /// Number of colliders.
    pub fn len(&self) -> usize {
        self.colliders.len()
    }

    /// Whether there are no colliders.
    pub fn is_empty(&self) -> bool {
        self.colliders.is_empty()
    }

    /// First hit of the ray `origin + t * dir` (`dir` is normalized here) within `max_t`, as
    /// (distance, primitive index), with rapier's `solid = true` (a ray starting inside hits at
    /// 0, matching the analytic convention). `None` for a zero direction.
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max_t: f64,
    ) -> Option<(f64, usize)> {
        let n = dir.norm();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        let qp = self.broad_phase.as_query_pipeline(
            self.narrow_phase.query_dispatcher(),
            &self.bodies,
            &self.colliders,
            QueryFilter::default(),
        );
        let ray = Ray::new(p32(origin), v32(&(dir / n)));
        qp.cast_ray(&ray, max_t as f32, true)
            .map(|(h, t)| (f64::from(t), self.prim_index(h)))
    }

    /// Time of first contact of a ball of radius `radius` moving from `p0` to `p1`, through
    /// rapier's shape cast, as (distance travelled, primitive index).
    pub fn sweep_sphere(
        &self,
        p0: &Point3<f64>,
        p1: &Point3<f64>,
        radius: f64,
    ) -> Option<(f64, usize)> {
        let v = p1 - p0;
        let len = v.norm();
        if !(len > 0.0 && len.is_finite() && radius > 0.0) {
            return None;
        }
        let qp = self.broad_phase.as_query_pipeline(
            self.narrow_phase.query_dispatcher(),
            &self.bodies,
            &self.colliders,
            QueryFilter::default(),
        );
        let ball = Ball::new(radius as f32);
        let pos = Pose::from_translation(p32(p0));
        let opts = ShapeCastOptions {
            max_time_of_impact: len as f32,
            stop_at_penetration: true,
            ..ShapeCastOptions::default()
        };
        qp.cast_shape(&pos, v32(&(v / len)), &ball, opts)
            .map(|(h, hit)| (f64::from(hit.time_of_impact), self.prim_index(h)))
    }

    /// Renders a frame with one rapier ray cast per pixel, with the camera's conventions.
    pub fn render_into(&self, camera: &Camera, out: &mut [f32]) -> Result<(), RaycastError> {
        if out.len() != camera.pixel_count() {
            return Err(RaycastError::BufferSize {
                expected: camera.pixel_count(),
                got: out.len(),
            });
        }
        let qp = self.broad_phase.as_query_pipeline(
            self.narrow_phase.query_dispatcher(),
            &self.bodies,
            &self.colliders,
            QueryFilter::default(),
        );
        let cfg = *camera.config();
        let w = camera.width();
        let inv_r = 1.0 / cfg.max_range;
        let cam_x = camera.orientation() * Vector3::x();
        for (i, o) in out.iter_mut().enumerate() {
            let Some(ray) = camera.ray(i % w, i / w) else {
                continue;
            };
            let d = ray.dir.into_inner();
            let cos = d.dot(&cam_x);
            let far = match cfg.kind {
                DepthKind::Planar => cfg.max_range / cos,
                _ => cfg.max_range,
            };
            let r = Ray::new(p32(&ray.origin), v32(&d));
            let t = qp
                .cast_ray(&r, far as f32, true)
                .map_or(far, |(_, t)| f64::from(t).min(far));
            let depth = match cfg.kind {
                DepthKind::Planar => (t * cos).min(cfg.max_range),
                _ => t.min(cfg.max_range),
            };
            *o = if cfg.normalize {
                (depth * inv_r).clamp(0.0, 1.0) as f32
            } else {
                depth as f32
            };
        }
        Ok(())
    }
}
