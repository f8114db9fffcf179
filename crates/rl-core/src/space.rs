//! Observation and action spaces: [`Space::Box`] with per-dimension bounds,
//! [`Space::Discrete`], and [`Space::Tuple`] for multi-input observations.
//!
//! Values are plain Rust types: a `Vec<f32>` for box and tuple spaces (a tuple is the
//! concatenation of its parts, so an image + vector observation is one flat vector
//! whose layout the space declares) and a `usize` for discrete spaces. The
//! [`SpaceValue`] trait ties the two together for sampling and membership tests.

use rand::Rng;
use rand_distr::{Distribution, Exp1, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};

/// A box: a tensor of `shape` whose element `i` lies in `[low[i], high[i]]` (bounds may
/// be infinite). Elements are stored row-major, so an image of shape `[c, h, w]` is a
/// flat vector of `c·h·w` values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    low: Vec<f64>,
    high: Vec<f64>,
    shape: Vec<usize>,
}

impl BoxSpace {
    /// A box with explicit per-element bounds. Errors if the lengths disagree with the
    /// shape, a bound is NaN, or `low > high` anywhere.
    pub fn new(low: Vec<f64>, high: Vec<f64>, shape: Vec<usize>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if low.len() != n || high.len() != n {
            return Err(EnvError::Config(format!(
                "box bounds have lengths {} and {}, but shape {shape:?} has {n} elements",
                low.len(),
                high.len()
            )));
        }
        for (i, (&l, &h)) in low.iter().zip(&high).enumerate() {
            if l.is_nan() || h.is_nan() || l > h {
                return Err(EnvError::Config(format!(
                    "box bound {i} is invalid: low {l}, high {h}"
                )));
            }
        }
        Ok(Self { low, high, shape })
    }

    /// A flat box of `n` elements, all in `[low, high]`.
    pub fn uniform(n: usize, low: f64, high: f64) -> Result<Self> {
        Self::new(vec![low; n], vec![high; n], vec![n])
    }

    /// A flat box with per-element bounds (shape `[low.len()]`).
    pub fn from_bounds(low: Vec<f64>, high: Vec<f64>) -> Result<Self> {
        let n = low.len();
        Self::new(low, high, vec![n])
    }

    /// Lower bounds, one per element.
    pub fn low(&self) -> &[f64] {
        &self.low
    }

    /// Upper bounds, one per element.
    pub fn high(&self) -> &[f64] {
        &self.high
    }

    /// The tensor shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.low.len()
    }

    /// True if the box has no elements.
    pub fn is_empty(&self) -> bool {
        self.low.is_empty()
    }

    /// True if every bound is finite.
    pub fn is_bounded(&self) -> bool {
        self.low.iter().chain(&self.high).all(|b| b.is_finite())
    }

    /// Samples one element the way gymnasium does: uniform on bounded dimensions,
    /// shifted exponential on half-bounded ones, standard normal on unbounded ones.
    fn sample_element(&self, i: usize, rng: &mut impl Rng) -> f64 {
        let (l, h) = (self.low[i], self.high[i]);
        match (l.is_finite(), h.is_finite()) {
            (true, true) => {
                if l == h {
                    l
                } else {
                    rng.random_range(l..=h)
                }
            }
            (true, false) => l + <Exp1 as Distribution<f64>>::sample(&Exp1, rng),
            (false, true) => h - <Exp1 as Distribution<f64>>::sample(&Exp1, rng),
            (false, false) => StandardNormal.sample(rng),
        }
    }
}

/// A space of observations or actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Space {
    /// A box of real values.
    Box(BoxSpace),
    /// `n` discrete choices `0..n`.
    Discrete(usize),
    /// Several parts, flattened by concatenation (for example a depth image and a state
    /// vector). A discrete part takes one element holding its index.
    Tuple(Vec<Space>),
}

impl Space {
    /// A flat box of `n` elements in `[low, high]`.
    pub fn uniform_box(n: usize, low: f64, high: f64) -> Result<Self> {
        BoxSpace::uniform(n, low, high).map(Space::Box)
    }

    /// Number of `f32` elements a flat value of this space has (1 for a discrete space).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Box(b) => b.len(),
            Space::Discrete(_) => 1,
            Space::Tuple(parts) => parts.iter().map(Space::flat_dim).sum(),
        }
    }

    /// The box inside, if this is a box space.
    pub fn as_box(&self) -> Option<&BoxSpace> {
        match self {
            Space::Box(b) => Some(b),
            _ => None,
        }
    }

    /// The number of choices, if this is a discrete space.
    pub fn as_discrete(&self) -> Option<usize> {
        match self {
            Space::Discrete(n) => Some(*n),
            _ => None,
        }
    }

    /// The parts of a tuple space, or this space alone.
    pub fn parts(&self) -> &[Space] {
        match self {
            Space::Tuple(parts) => parts,
            other => std::slice::from_ref(other),
        }
    }

    /// Samples a flat value (for a discrete space, its index as one `f32`).
    pub fn sample_flat(&self, rng: &mut impl Rng) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.flat_dim());
        self.sample_into(rng, &mut out);
        out
    }

    fn sample_into(&self, rng: &mut impl Rng, out: &mut Vec<f32>) {
        match self {
            Space::Box(b) => out.extend((0..b.len()).map(|i| b.sample_element(i, rng) as f32)),
            Space::Discrete(n) => out.push(rng.random_range(0..(*n).max(1)) as f32),
            Space::Tuple(parts) => parts.iter().for_each(|p| p.sample_into(rng, out)),
        }
    }

    /// Checks a flat value: its length, finiteness and bounds. The error names the first
    /// offending element.
    pub fn check_flat(&self, value: &[f32]) -> Result<()> {
        let expected = self.flat_dim();
        if value.len() != expected {
            return Err(EnvError::ActionShape {
                expected,
                got: value.len(),
            });
        }
        if let Some((index, v)) = value.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteAction {
                index,
                value: f64::from(*v),
            });
        }
        self.check_bounds(value, 0)
    }

    fn check_bounds(&self, value: &[f32], offset: usize) -> Result<()> {
        match self {
            Space::Box(b) => {
                for (i, &v) in value.iter().enumerate() {
                    let (low, high) = (b.low[i], b.high[i]);
                    let v = f64::from(v);
                    // Bounds are compared in f32, as the value is f32.
                    if v < f64::from(low as f32) || v > f64::from(high as f32) {
                        return Err(EnvError::ActionOutOfBounds {
                            index: offset + i,
                            value: v,
                            low,
                            high,
                        });
                    }
                }
                Ok(())
            }
            Space::Discrete(n) => {
                let v = value[0];
                if v < 0.0 || v.fract() != 0.0 || v as usize >= *n {
                    return Err(EnvError::InvalidDiscreteAction {
                        action: v as usize,
                        n: *n,
                    });
                }
                Ok(())
            }
            Space::Tuple(parts) => {
                let mut start = 0;
                for p in parts {
                    let d = p.flat_dim();
                    p.check_bounds(&value[start..start + d], offset + start)?;
                    start += d;
                }
                Ok(())
            }
        }
    }

    /// True if a flat value has the right length, is finite and lies within the bounds.
    pub fn contains_flat(&self, value: &[f32]) -> bool {
        self.check_flat(value).is_ok()
    }
}

/// A value that can belong to a [`Space`]: `Vec<f32>` for box and tuple spaces, `usize`
/// for discrete spaces.
pub trait SpaceValue: Clone + std::fmt::Debug {
    /// Draws a random value of `space`, or `None` if the space holds values of another type.
    fn sample_from(space: &Space, rng: &mut impl Rng) -> Option<Self>;
    /// Checks that `self` belongs to `space`, naming the problem if it does not.
    fn check_in(&self, space: &Space) -> Result<()>;
    /// True if `self` belongs to `space`.
    fn is_in(&self, space: &Space) -> bool {
        self.check_in(space).is_ok()
    }
    /// The value as a flat `f32` vector (a discrete index becomes one element).
    fn to_flat(&self) -> Vec<f32>;
    /// Values that do not belong to `space` and that an env must reject: a wrong
    /// length, a NaN element, an index out of range. Used by [`check_env`](crate::check_env).
    fn malformed(space: &Space) -> Vec<Self>;
}

impl SpaceValue for Vec<f32> {
    fn sample_from(space: &Space, rng: &mut impl Rng) -> Option<Self> {
        match space {
            Space::Discrete(_) => None,
            _ => Some(space.sample_flat(rng)),
        }
    }

    fn check_in(&self, space: &Space) -> Result<()> {
        match space {
            Space::Discrete(_) => Err(EnvError::Invalid(
                "a vector value was given for a discrete space".into(),
            )),
            _ => space.check_flat(self),
        }
    }

    fn to_flat(&self) -> Vec<f32> {
        self.clone()
    }

    fn malformed(space: &Space) -> Vec<Self> {
        let n = space.flat_dim();
        let mut out = vec![vec![0.0; n + 1]];
        if n > 0 {
            out.push(vec![0.0; n - 1]);
            let mut nan = vec![0.0; n];
            nan[0] = f32::NAN;
            out.push(nan);
        }
        out
    }
}

impl SpaceValue for usize {
    fn sample_from(space: &Space, rng: &mut impl Rng) -> Option<Self> {
        match space {
            Space::Discrete(n) => Some(rng.random_range(0..(*n).max(1))),
            _ => None,
        }
    }

    fn check_in(&self, space: &Space) -> Result<()> {
        match space {
            Space::Discrete(n) if self < n => Ok(()),
            Space::Discrete(n) => Err(EnvError::InvalidDiscreteAction {
                action: *self,
                n: *n,
            }),
            _ => Err(EnvError::Invalid(
                "a discrete value was given for a box space".into(),
            )),
        }
    }

    fn to_flat(&self) -> Vec<f32> {
        vec![*self as f32]
    }

    fn malformed(space: &Space) -> Vec<Self> {
        space
            .as_discrete()
            .map(|n| vec![n, usize::MAX])
            .unwrap_or_default()
    }
}

/// How a learner's network reads an observation, as declared by the env's observation
/// space: a `Box` of any shape is a flat vector (an MLP); `Tuple([Box [c, h, w], Box [d]])`
/// is an image in C order followed by a vector in one flat `Vec<f32>` of length
/// `c·h·w + d` (the multi-input net of docs/papers.md §3); a tuple of other boxes is their
/// concatenation. Shared by the Q-networks of kestrel-value and the policies of kestrel-pg.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ObsLayout {
    /// A flat vector of `dim` features.
    Vector {
        /// Number of features.
        dim: usize,
    },
    /// An image `[c, h, w]` (C order) followed by a vector of `vector_dim` features.
    ImageVector {
        /// `(channels, height, width)`.
        image: (usize, usize, usize),
        /// Length of the vector part.
        vector_dim: usize,
    },
}

impl ObsLayout {
    /// The layout declared by an observation space. Discrete observations, empty boxes and
    /// tuples with non-box parts are errors.
    pub fn from_space(space: &Space) -> Result<Self> {
        match space {
            Space::Box(b) if !b.is_empty() => Ok(Self::Vector { dim: b.len() }),
            Space::Tuple(parts) => {
                if let [Space::Box(img), Space::Box(vec)] = parts.as_slice()
                    && img.shape().len() == 3
                    && !vec.is_empty()
                {
                    let s = img.shape();
                    return Ok(Self::ImageVector {
                        image: (s[0], s[1], s[2]),
                        vector_dim: vec.len(),
                    });
                }
                if parts.iter().all(|p| matches!(p, Space::Box(_))) && space.flat_dim() > 0 {
                    return Ok(Self::Vector {
                        dim: space.flat_dim(),
                    });
                }
                Err(EnvError::Invalid(format!(
                    "observation tuple {parts:?}: expected Box parts (image [c, h, w] + vector)"
                )))
            }
            other => Err(EnvError::Invalid(format!(
                "observation space {other:?}: expected a non-empty Box or a Tuple of Boxes"
            ))),
        }
    }

    /// Length of one flat observation.
    pub fn flat_dim(&self) -> usize {
        match *self {
            Self::Vector { dim } => dim,
            Self::ImageVector {
                image: (c, h, w),
                vector_dim,
            } => c * h * w + vector_dim,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::rng_from_seed;
    use proptest::prelude::*;

    #[test]
    fn box_rejects_bad_bounds() {
        assert!(BoxSpace::new(vec![0.0], vec![1.0, 2.0], vec![1]).is_err());
        assert!(BoxSpace::new(vec![2.0], vec![1.0], vec![1]).is_err());
        assert!(BoxSpace::new(vec![f64::NAN], vec![1.0], vec![1]).is_err());
        assert!(BoxSpace::new(vec![0.0; 6], vec![1.0; 6], vec![2, 3]).is_ok());
    }

    #[test]
    fn check_flat_names_the_problem() {
        let s = Space::uniform_box(3, -1.0, 1.0).unwrap();
        assert_eq!(
            s.check_flat(&[0.0, 0.0]),
            Err(EnvError::ActionShape {
                expected: 3,
                got: 2
            })
        );
        assert!(matches!(
            s.check_flat(&[0.0, f32::NAN, 0.0]),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
        assert!(matches!(
            s.check_flat(&[0.0, 0.0, 1.5]),
            Err(EnvError::ActionOutOfBounds { index: 2, .. })
        ));
        assert!(s.check_flat(&[1.0, -1.0, 0.0]).is_ok());
    }

    #[test]
    fn tuple_layout_concatenates_parts() {
        let s = Space::Tuple(vec![
            Space::uniform_box(4, 0.0, 1.0).unwrap(),
            Space::Discrete(3),
            Space::uniform_box(2, -5.0, 5.0).unwrap(),
        ]);
        assert_eq!(s.flat_dim(), 7);
        assert!(s.contains_flat(&[0.5, 0.5, 0.5, 0.5, 2.0, 4.0, -4.0]));
        assert!(matches!(
            s.check_flat(&[0.5, 0.5, 0.5, 0.5, 2.0, 6.0, -4.0]),
            Err(EnvError::ActionOutOfBounds { index: 5, .. })
        ));
        assert!(!s.contains_flat(&[0.5, 0.5, 0.5, 0.5, 3.0, 4.0, -4.0]));
    }

    #[test]
    fn discrete_values() {
        let s = Space::Discrete(4);
        assert!(3usize.is_in(&s));
        assert!(!4usize.is_in(&s));
        assert!(!vec![0.0f32].is_in(&s));
    }

    proptest! {
        #[test]
        fn samples_lie_in_their_space(seed in any::<u64>(), n in 1usize..8, lo in -10.0f64..0.0, w in 0.0f64..10.0) {
            let mut rng = rng_from_seed(seed);
            let bounded = Space::uniform_box(n, lo, lo + w).unwrap();
            let half = Space::Box(BoxSpace::new(vec![lo; n], vec![f64::INFINITY; n], vec![n]).unwrap());
            let free = Space::uniform_box(n, f64::NEG_INFINITY, f64::INFINITY).unwrap();
            for s in [bounded, half, free, Space::Discrete(n)] {
                for _ in 0..20 {
                    let v = s.sample_flat(&mut rng);
                    prop_assert!(s.contains_flat(&v), "{v:?} not in {s:?}");
                }
            }
            let d = Space::Discrete(n);
            let a = usize::sample_from(&d, &mut rng).unwrap();
            prop_assert!(a < n);
        }
    }

    #[test]
    fn obs_layout_follows_the_space() {
        let v = Space::uniform_box(4, -1.0, 1.0).unwrap();
        assert_eq!(
            ObsLayout::from_space(&v).unwrap(),
            ObsLayout::Vector { dim: 4 }
        );
        let img = Space::Box(BoxSpace::new(vec![0.0; 48], vec![1.0; 48], vec![3, 4, 4]).unwrap());
        let t = Space::Tuple(vec![img.clone(), Space::uniform_box(5, -1.0, 1.0).unwrap()]);
        let l = ObsLayout::from_space(&t).unwrap();
        assert_eq!(
            l,
            ObsLayout::ImageVector {
                image: (3, 4, 4),
                vector_dim: 5
            }
        );
        assert_eq!(l.flat_dim(), 53);
        // Two flat boxes are one vector; a discrete part or space is an error.
        let two = Space::Tuple(vec![
            Space::uniform_box(2, -1.0, 1.0).unwrap(),
            Space::uniform_box(3, -1.0, 1.0).unwrap(),
        ]);
        assert_eq!(
            ObsLayout::from_space(&two).unwrap(),
            ObsLayout::Vector { dim: 5 }
        );
        assert!(ObsLayout::from_space(&Space::Discrete(3)).is_err());
        assert!(ObsLayout::from_space(&Space::Tuple(vec![img, Space::Discrete(2)])).is_err());
    }
}
