//! The pinhole depth camera and whole-frame rendering.
//!
//! # Conventions
//!
//! - Camera frame: `+x` forward (the optical axis), `+y` left, `+z` up, so that the identity
//!   orientation looks along world `+x` in a z-up world. The pose's rotation maps camera-frame
//!   vectors to world vectors.
//! - Image: row-major, `width * height` values, row 0 at the top, column 0 at the left. Pixel
//!   `(u, v)` (column, row) looks through its center, `u + 0.5, v + 0.5`.
//! - Square pixels: the focal length in pixels is `f = (width / 2) / tan(hfov / 2)` and the
//!   vertical field of view follows from the aspect ratio, as in AirSim.
//! - [`DepthKind::Perspective`] (AirSim `DepthPerspective`): the Euclidean distance from the camera
//!   center to the hit point along the pixel's ray. Rays reach `max_range`; no hit gives
//!   `max_range`.
//! - [`DepthKind::Planar`] (AirSim `DepthPlanar`): the hit point's camera-frame `x` (depth along
//!   the optical axis). The far limit is the plane `x = max_range`, like a rasterizer's far
//!   plane; no hit gives `max_range`.
//! - Normalized output divides by `max_range`, so values lie in `[0, 1]` and "nothing within
//!   range" is exactly `1.0`.

use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};

use crate::bvh::Bounds;
use crate::error::{RaycastError, finite};
use crate::primitive::{BATCH, Primitive, RayBatch};
use crate::scene::{Ray, Scene};

/// Which depth AirSim-style convention a camera reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[non_exhaustive]
pub enum DepthKind {
    /// Distance along the ray (AirSim `DepthPerspective`). The thesis camera (docs/papers.md §3).
    #[default]
    Perspective,
    /// Distance along the optical axis (AirSim `DepthPlanar`).
    Planar,
}

/// Camera settings. `Default` is the thesis camera (docs/papers.md §3): 150 x 150, 90 degree
/// horizontal FOV, `DepthPerspective`, 20 m range, normalized to `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct CameraConfig {
    /// Image width in pixels (paper: 150).
    pub width: usize,
    /// Image height in pixels (paper: 150).
    pub height: usize,
    /// Horizontal field of view in degrees, in `(0, 180)` (paper: 90).
    pub hfov_deg: f64,
    /// Sensor range in metres, `> 0` (paper: 20).
    pub max_range: f64,
    /// Depth convention (paper: perspective).
    pub kind: DepthKind,
    /// Whether values are divided by `max_range` (paper: yes).
    pub normalize: bool,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 150,
            height: 150,
            hfov_deg: 90.0,
            max_range: 20.0,
            kind: DepthKind::Perspective,
            normalize: true,
        }
    }
}

impl CameraConfig {
    /// Sets the resolution.
    pub fn with_resolution(mut self, width: usize, height: usize) -> Self {
        self.width = width;
        self.height = height;
        self
    }
    /// Sets the horizontal field of view in degrees.
    pub fn with_hfov_deg(mut self, hfov_deg: f64) -> Self {
        self.hfov_deg = hfov_deg;
        self
    }
    /// Sets the range in metres.
    pub fn with_max_range(mut self, max_range: f64) -> Self {
        self.max_range = max_range;
        self
    }
    /// Sets the depth convention.
    pub fn with_kind(mut self, kind: DepthKind) -> Self {
        self.kind = kind;
        self
    }
    /// Sets normalization to `[0, 1]`.
    pub fn with_normalize(mut self, normalize: bool) -> Self {
        self.normalize = normalize;
        self
    }
}

/// Tile side in pixels: each tile is one batch of rays sharing a frustum.
const TILE: usize = 8;
const _: () = assert!(TILE * TILE == BATCH);

/// A pinhole depth camera with a pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    cfg: CameraConfig,
    focal: f64,
    position: Point3<f64>,
    orientation: UnitQuaternion<f64>,
    rot: Matrix3<f64>,
    /// Camera-frame unit ray directions, row-major.
    dirs: Vec<Vector3<f64>>,
}

impl Camera {
    /// A camera at the origin looking along `+x`.
    pub fn new(cfg: CameraConfig) -> Result<Self, RaycastError> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 16384 || cfg.height > 16384 {
            return Err(RaycastError::BadResolution {
                width: cfg.width,
                height: cfg.height,
            });
        }
        finite("camera hfov_deg", &[cfg.hfov_deg])?;
        if !(cfg.hfov_deg > 0.0 && cfg.hfov_deg < 180.0) {
            return Err(RaycastError::OutOfRange {
                what: "camera hfov_deg",
                requirement: "in (0, 180)",
                value: cfg.hfov_deg,
            });
        }
        finite("camera max_range", &[cfg.max_range])?;
        if !(cfg.max_range > 0.0 && cfg.max_range <= crate::primitive::MAX_COORD) {
            return Err(RaycastError::OutOfRange {
                what: "camera max_range",
                requirement: "in (0, 1e9]",
                value: cfg.max_range,
            });
        }
        let focal = cfg.width as f64 * 0.5 / (cfg.hfov_deg.to_radians() * 0.5).tan();
        let mut dirs = Vec::with_capacity(cfg.width * cfg.height);
        for v in 0..cfg.height {
            for u in 0..cfg.width {
                let d = image_dir(focal, cfg.width, cfg.height, u as f64 + 0.5, v as f64 + 0.5);
                dirs.push(d.normalize());
            }
        }
        Ok(Self {
            cfg,
            focal,
            position: Point3::origin(),
            orientation: UnitQuaternion::identity(),
            rot: Matrix3::identity(),
            dirs,
        })
    }

    /// Builder form of [`Camera::set_pose`].
    pub fn with_pose(
        mut self,
        position: Point3<f64>,
        orientation: UnitQuaternion<f64>,
    ) -> Result<Self, RaycastError> {
        self.set_pose(position, orientation)?;
        Ok(self)
    }

    /// Moves the camera: `position` of the optical center and `orientation` (camera to world).
    pub fn set_pose(
        &mut self,
        position: Point3<f64>,
        orientation: UnitQuaternion<f64>,
    ) -> Result<(), RaycastError> {
        crate::primitive::check_point("camera position", &position)?;
        let q = crate::primitive::unit_quaternion("camera orientation", &orientation)?;
        self.position = position;
        self.orientation = q;
        self.rot = *q.to_rotation_matrix().matrix();
        Ok(())
    }

    /// The settings.
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }
    /// Image width.
    pub fn width(&self) -> usize {
        self.cfg.width
    }
    /// Image height.
    pub fn height(&self) -> usize {
        self.cfg.height
    }
    /// `width * height`, the length `render_into` expects.
    pub fn pixel_count(&self) -> usize {
        self.cfg.width * self.cfg.height
    }
    /// Focal length in pixels.
    pub fn focal_px(&self) -> f64 {
        self.focal
    }
    /// Optical center.
    pub fn position(&self) -> Point3<f64> {
        self.position
    }
    /// Orientation (camera to world).
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        self.orientation
    }

    /// World-space unit direction of pixel `(u, v)` (column, row). Panics if out of the image;
    /// use [`Camera::ray`] for a checked version.
    #[inline]
    fn world_dir(&self, index: usize) -> Vector3<f64> {
        self.rot * self.dirs[index]
    }

    /// The world-space ray through pixel `(u, v)`, or `None` outside the image.
    pub fn ray(&self, u: usize, v: usize) -> Option<Ray> {
        if u >= self.cfg.width || v >= self.cfg.height {
            return None;
        }
        let d = self.world_dir(v * self.cfg.width + u);
        Some(Ray {
            origin: self.position,
            dir: nalgebra::Unit::new_unchecked(d),
        })
    }

    /// Ray length limit for a pixel: `max_range` (perspective) or `max_range / cos` (planar).
    #[inline]
    fn far(&self, index: usize) -> f64 {
        match self.cfg.kind {
            DepthKind::Perspective => self.cfg.max_range,
            DepthKind::Planar => self.cfg.max_range / self.dirs[index].x,
        }
    }

    /// Converts a ray distance (already capped at [`Camera::far`]) to the output value.
    #[inline]
    fn value(&self, index: usize, t: f64) -> f32 {
        let r = self.cfg.max_range;
        let d = match self.cfg.kind {
            DepthKind::Perspective => t.min(r),
            DepthKind::Planar => (t * self.dirs[index].x).min(r),
        };
        if self.cfg.normalize {
            if d >= r { 1.0 } else { (d / r).max(0.0) as f32 }
        } else {
            d as f32
        }
    }

    /// Depth value of one pixel, cast through the scene's broad phase.
    pub fn depth_at(&self, scene: &Scene, u: usize, v: usize) -> Option<f32> {
        let ray = self.ray(u, v)?;
        let i = v * self.cfg.width + u;
        let t = scene
            .cast_ray_t(&ray, self.far(i))
            .map_or(self.far(i), |(t, _)| t);
        Some(self.value(i, t))
    }

    fn check_buf(&self, out: &[f32]) -> Result<(), RaycastError> {
        if out.len() == self.pixel_count() {
            Ok(())
        } else {
            Err(RaycastError::BufferSize {
                expected: self.pixel_count(),
                got: out.len(),
            })
        }
    }

    /// Renders a frame into `out` (`width * height`, row-major). Allocates nothing. Rays are
    /// processed in 8 x 8 tiles: each tile's frustum culls the scene through the BVH, then the
    /// surviving primitives are intersected with all of the tile's rays. The result equals
    /// [`Camera::render_reference_into`] exactly.
    pub fn render_into(&self, scene: &Scene, out: &mut [f32]) -> Result<(), RaycastError> {
        self.check_buf(out)?;
        self.render_band_all(scene, out);
        Ok(())
    }

    /// [`Camera::render_into`] with bands of 8 rows spread over rayon's thread pool. Bitwise the
    /// same result.
    #[cfg(feature = "parallel")]
    pub fn render_into_par(&self, scene: &Scene, out: &mut [f32]) -> Result<(), RaycastError> {
        use rayon::prelude::*;
        self.check_buf(out)?;
        let w = self.cfg.width;
        out.par_chunks_mut(TILE * w)
            .enumerate()
            .for_each(|(band, rows)| self.render_band(scene, band * TILE, rows));
        Ok(())
    }

    /// Renders into a new vector (allocates; prefer [`Camera::render_into`] in loops).
    pub fn render(&self, scene: &Scene) -> Vec<f32> {
        let mut out = vec![0.0; self.pixel_count()];
        self.render_band_all(scene, &mut out);
        out
    }

    fn render_band_all(&self, scene: &Scene, out: &mut [f32]) {
        let w = self.cfg.width;
        for (band, rows) in out.chunks_mut(TILE * w).enumerate() {
            self.render_band(scene, band * TILE, rows);
        }
    }

    /// The reference renderer: every pixel's ray tested against every primitive, no broad phase,
    /// no tiling.
    pub fn render_reference_into(
        &self,
        scene: &Scene,
        out: &mut [f32],
    ) -> Result<(), RaycastError> {
        self.check_buf(out)?;
        for (i, o) in out.iter_mut().enumerate() {
            let d = self.world_dir(i);
            let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
            let mut tb = self.far(i);
            for p in scene.primitives() {
                let t = p.prepare(&self.position).eval(&d, &inv);
                if t < tb {
                    tb = t;
                }
            }
            *o = self.value(i, tb);
        }
        Ok(())
    }

    fn render_band(&self, scene: &Scene, v0: usize, rows: &mut [f32]) {
        let w = self.cfg.width;
        let th = rows.len() / w;
        let mut batch = RayBatch::new();
        let mut tb = [0.0f64; BATCH];
        for u0 in (0..w).step_by(TILE) {
            let tw = TILE.min(w - u0);
            batch.n = 0;
            for dv in 0..th {
                for du in 0..tw {
                    let i = (v0 + dv) * w + u0 + du;
                    tb[batch.n] = self.far(i);
                    batch.push(&self.world_dir(i));
                }
            }
            let fr = Frustum::new(self, u0, u0 + tw, v0, v0 + th);
            let o = self.position;
            let prims = scene.primitives();
            for &i in scene.unbounded() {
                if let Primitive::Plane(pl) = &prims[i as usize]
                    && fr.touches_halfspace(&pl.normal().into_inner(), pl.offset())
                {
                    prims[i as usize].prepare(&o).eval_batch(&batch, &mut tb);
                }
            }
            let bvh = scene.bvh();
            bvh.traverse(
                |b| fr.touches_box(b),
                |i| {
                    let ok = bvh.prim_bounds[i as usize].is_some_and(|b| fr.touches_box(&b));
                    if ok {
                        prims[i as usize].prepare(&o).eval_batch(&batch, &mut tb);
                    }
                },
            );
            let mut k = 0;
            for dv in 0..th {
                for du in 0..tw {
                    let i = (v0 + dv) * w + u0 + du;
                    rows[dv * w + u0 + du] = self.value(i, tb[k]);
                    k += 1;
                }
            }
        }
    }
}

/// Camera-frame (unnormalized) direction through image point `(x, y)` in pixel units.
fn image_dir(focal: f64, w: usize, h: usize, x: f64, y: f64) -> Vector3<f64> {
    Vector3::new(focal, -(x - w as f64 * 0.5), -(y - h as f64 * 0.5))
}

/// The pyramid that contains every ray of a tile out to the camera's far limit: apex at the
/// optical center, sides through the tile's pixel edges (half a pixel outside the outermost
/// ray centers), base on the plane `x_cam = max_range`.
struct Frustum {
    origin: Point3<f64>,
    sides: [Vector3<f64>; 4],
    forward: Vector3<f64>,
    corners: [Point3<f64>; 4],
    range: f64,
    sphere: bool,
    margin: f64,
}

impl Frustum {
    fn new(cam: &Camera, u0: usize, u1: usize, v0: usize, v1: usize) -> Self {
        let (w, h, f) = (cam.cfg.width, cam.cfg.height, cam.focal);
        let c = [
            image_dir(f, w, h, u0 as f64, v0 as f64),
            image_dir(f, w, h, u1 as f64, v0 as f64),
            image_dir(f, w, h, u1 as f64, v1 as f64),
            image_dir(f, w, h, u0 as f64, v1 as f64),
        ];
        let mid = (c[0] + c[2]) * 0.5;
        let mut sides = [Vector3::zeros(); 4];
        for k in 0..4 {
            let mut n = c[k].cross(&c[(k + 1) % 4]).normalize();
            if n.dot(&mid) > 0.0 {
                n = -n;
            }
            sides[k] = cam.rot * n;
        }
        let r = cam.cfg.max_range;
        let corners = c.map(|ck| cam.position + cam.rot * (ck * (r / f)));
        Self {
            origin: cam.position,
            sides,
            forward: cam.rot * Vector3::x(),
            corners,
            range: r,
            sphere: cam.cfg.kind == DepthKind::Perspective,
            margin: 1e-6 * (1.0 + r + cam.position.coords.amax()),
        }
    }

    /// Conservative: `false` only if no point of the box lies in the pyramid (and, for
    /// perspective depth, within `range` of the apex).
    #[inline]
    fn touches_box(&self, b: &Bounds) -> bool {
        let c = b.center() - self.origin.coords;
        let hh = b.half();
        for n in &self.sides {
            if n.dot(&c) - n.abs().dot(&hh) > self.margin {
                return false;
            }
        }
        if self.forward.dot(&c) - self.forward.abs().dot(&hh) > self.range + self.margin {
            return false;
        }
        if self.sphere {
            let m = self.range + self.margin;
            if b.distance2(&self.origin) > m * m {
                return false;
            }
        }
        true
    }

    /// Exact for the pyramid: the half-space `n·x <= offset` meets it iff one of its five
    /// vertices lies in the half-space.
    fn touches_halfspace(&self, n: &Vector3<f64>, offset: f64) -> bool {
        n.dot(&self.origin.coords) - offset <= self.margin
            || self
                .corners
                .iter()
                .any(|p| n.dot(&p.coords) - offset <= self.margin)
    }
}
