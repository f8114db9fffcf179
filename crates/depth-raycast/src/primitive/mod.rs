//! Analytic primitives: half-space planes, axis-aligned and oriented boxes, spheres, finite
//! cylinders and capsules in any orientation.
//!
//! Every primitive is a closed *solid*. A ray hits a primitive at the first `t >= 0` at which the
//! point `origin + t * dir` lies in the solid; a ray that starts inside hits at `t = 0` (the same
//! convention as rapier's `solid = true`). Directions passed to the kernels are unit vectors.
//!
//! `shapes` holds the primitive types, their constructors and input validation, and the
//! point queries (closest point, distance, containment, normals, bounds); `ray` the ray–primitive
//! kernels and their batched form; `sweep` the swept-sphere (moving ball) contact tests.

mod ray;
mod shapes;
mod sweep;

pub(crate) use ray::{BATCH, RayBatch};
pub use shapes::{Aabb, Capsule, Cylinder, MAX_COORD, Obb, Plane, Primitive, Sphere};
pub(crate) use shapes::{check_point, unit, unit_quaternion};
