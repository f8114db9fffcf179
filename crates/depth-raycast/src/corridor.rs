//! The thesis corridor (docs/papers.md §3) as a [`Scene`], built from parameters so that arena crates
//! and benchmarks share one layout.
//!
//! World frame: `x` along the corridor (`0..length`), `y` across (`-width/2..width/2`), `z` up
//! (`0..height`). The corridor is closed by six half-spaces (floor, ceiling, two side walls, two
//! end walls). Level `k` sits at `x = first_level_x + k * level_spacing`. Each level is a lattice
//! in the plane `x = x_k`: vertical columns (floor to ceiling) at `y = shift_v + j * pitch`, and
//! horizontal columns (wall to wall, along `y`) at `z = height/2 + shift_h + j * pitch`, for every
//! integer `j` whose column axis lies strictly inside the corridor, where
//! `pitch = column_diameter + gap`. The `j = 0` columns are the "parent" middle columns that the
//! thesis shifts by `U[-3, 3]` m at reset; the rest of the level follows them.

use nalgebra::{Point3, Vector3};

use crate::error::{RaycastError, finite};
use crate::primitive::{Cylinder, Plane, Primitive};
use crate::scene::Scene;

/// The middle-column offsets of one level.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LevelShift {
    /// Shift of the middle vertical column along `y` (metres).
    pub vertical: f64,
    /// Shift of the middle horizontal column along `z` (metres).
    pub horizontal: f64,
}

/// Corridor dimensions. `Default` is the thesis (paper values): 61.3 x 21.8 x 15 m, four levels at
/// `x = 18.5 + 10.8 k`, 1 m columns with 3 m gaps.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct ThesisCorridor {
    /// Length along `x` (paper: 61.3 m).
    pub length: f64,
    /// Width along `y` (paper: 21.8 m).
    pub width: f64,
    /// Height along `z` (paper: 15 m).
    pub height: f64,
    /// `x` of the first level (paper: 18.5 m).
    pub first_level_x: f64,
    /// Distance between levels (paper: 10.8 m).
    pub level_spacing: f64,
    /// Number of levels (paper: 4).
    pub levels: usize,
    /// Column diameter (paper: 1 m).
    pub column_diameter: f64,
    /// Free gap between neighbouring columns (paper: 3 m).
    pub gap: f64,
}

impl Default for ThesisCorridor {
    fn default() -> Self {
        Self {
            length: 61.3,
            width: 21.8,
            height: 15.0,
            first_level_x: 18.5,
            level_spacing: 10.8,
            levels: 4,
            column_diameter: 1.0,
            gap: 3.0,
        }
    }
}

/// What each primitive of a built corridor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CorridorPart {
    /// One of the six bounding half-spaces.
    Wall,
    /// A vertical column of level `k` (0-based).
    VerticalColumn(usize),
    /// A horizontal column of level `k` (0-based).
    HorizontalColumn(usize),
}

impl ThesisCorridor {
    /// `x` of level `k`.
    pub fn level_x(&self, k: usize) -> f64 {
        self.first_level_x + k as f64 * self.level_spacing
    }

    /// Column center spacing (`column_diameter + gap`).
    pub fn pitch(&self) -> f64 {
        self.column_diameter + self.gap
    }

    /// `y` coordinates of the vertical columns of a level whose middle column is shifted by
    /// `shift`, ascending.
    pub fn vertical_columns(&self, shift: f64) -> Vec<f64> {
        lattice(shift, self.pitch(), -0.5 * self.width, 0.5 * self.width)
    }

    /// `z` coordinates of the horizontal columns of a level whose middle column is shifted by
    /// `shift`, ascending.
    pub fn horizontal_columns(&self, shift: f64) -> Vec<f64> {
        let mid = 0.5 * self.height;
        lattice(mid + shift, self.pitch(), 0.0, self.height)
    }

    fn validate(&self, shifts: &[LevelShift]) -> Result<(), RaycastError> {
        finite(
            "corridor dimensions",
            &[
                self.length,
                self.width,
                self.height,
                self.first_level_x,
                self.level_spacing,
                self.column_diameter,
                self.gap,
            ],
        )?;
        for (what, v) in [
            ("corridor length", self.length),
            ("corridor width", self.width),
            ("corridor height", self.height),
            ("corridor column_diameter", self.column_diameter),
        ] {
            if !(v > 0.0 && v <= 1e6) {
                return Err(RaycastError::OutOfRange {
                    what,
                    requirement: "in (0, 1e6]",
                    value: v,
                });
            }
        }
        if !(self.gap > 0.0 && self.gap <= 1e6) {
            return Err(RaycastError::OutOfRange {
                what: "corridor gap",
                requirement: "in (0, 1e6]",
                value: self.gap,
            });
        }
        let pitch = self.pitch();
        if self.width / pitch > 1e4 || self.height / pitch > 1e4 {
            return Err(RaycastError::OutOfRange {
                what: "corridor column pitch (diameter + gap)",
                requirement: "large enough for at most 1e4 columns across",
                value: pitch,
            });
        }
        if self.levels > 10_000 {
            return Err(RaycastError::OutOfRange {
                what: "corridor levels",
                requirement: "<= 10000",
                value: self.levels as f64,
            });
        }
        if shifts.len() != self.levels {
            return Err(RaycastError::BufferSize {
                expected: self.levels,
                got: shifts.len(),
            });
        }
        for s in shifts {
            finite("level shift", &[s.vertical, s.horizontal])?;
            if s.vertical.abs() > 1e6 || s.horizontal.abs() > 1e6 {
                return Err(RaycastError::OutOfRange {
                    what: "level shift",
                    requirement: "within +-1e6",
                    value: s.vertical.abs().max(s.horizontal.abs()),
                });
            }
        }
        Ok(())
    }

    /// Builds the scene with one [`LevelShift`] per level (`shifts.len() == levels`), and the
    /// role of each primitive (same indices as the scene).
    pub fn build_with_parts(
        &self,
        shifts: &[LevelShift],
    ) -> Result<(Scene, Vec<CorridorPart>), RaycastError> {
        self.validate(shifts)?;
        let (l, hw, h) = (self.length, 0.5 * self.width, self.height);
        let mut prims: Vec<Primitive> = vec![
            Plane::new(Point3::new(0.0, 0.0, 0.0), Vector3::z())?.into(),
            Plane::new(Point3::new(0.0, 0.0, h), -Vector3::z())?.into(),
            Plane::new(Point3::new(0.0, -hw, 0.0), Vector3::y())?.into(),
            Plane::new(Point3::new(0.0, hw, 0.0), -Vector3::y())?.into(),
            Plane::new(Point3::new(0.0, 0.0, 0.0), Vector3::x())?.into(),
            Plane::new(Point3::new(l, 0.0, 0.0), -Vector3::x())?.into(),
        ];
        let mut parts = vec![CorridorPart::Wall; prims.len()];
        let r = 0.5 * self.column_diameter;
        for (k, s) in shifts.iter().enumerate() {
            let x = self.level_x(k);
            for y in self.vertical_columns(s.vertical) {
                prims.push(Cylinder::new(Point3::new(x, y, 0.0), Point3::new(x, y, h), r)?.into());
                parts.push(CorridorPart::VerticalColumn(k));
            }
            for z in self.horizontal_columns(s.horizontal) {
                prims.push(Cylinder::new(Point3::new(x, -hw, z), Point3::new(x, hw, z), r)?.into());
                parts.push(CorridorPart::HorizontalColumn(k));
            }
        }
        Ok((Scene::from_primitives(prims), parts))
    }

    /// Builds the scene (see [`ThesisCorridor::build_with_parts`]).
    pub fn build(&self, shifts: &[LevelShift]) -> Result<Scene, RaycastError> {
        self.build_with_parts(shifts).map(|(s, _)| s)
    }

    /// The unshifted layout (every shift 0).
    pub fn build_centered(&self) -> Result<Scene, RaycastError> {
        self.build(&vec![LevelShift::default(); self.levels.min(10_001)])
    }
}

/// Every `c + j * pitch` strictly inside `(lo, hi)`, ascending.
fn lattice(c: f64, pitch: f64, lo: f64, hi: f64) -> Vec<f64> {
    let j_lo = ((lo - c) / pitch).floor() as i64;
    let j_hi = ((hi - c) / pitch).ceil() as i64;
    (j_lo..=j_hi)
        .map(|j| c + j as f64 * pitch)
        .filter(|&v| v > lo && v < hi)
        .collect()
}
