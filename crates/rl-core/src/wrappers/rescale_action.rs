use crate::env::{Env, Info, Step};
use crate::error::{EnvError, Result};
use crate::space::{BoxSpace, Space};
use crate::wrappers::require_box;

/// Exposes box actions in `[min, max]` per element (usually `[-1, 1]`) and maps them
/// linearly onto the inner env's bounds, which must be finite.
#[derive(Debug, Clone)]
pub struct RescaleAction<E> {
    env: E,
    /// Per element: inner = offset + scale · outer.
    scale: Vec<f64>,
    offset: Vec<f64>,
    space: Space,
    buf: Vec<f32>,
}

impl<E: Env<Action = Vec<f32>>> RescaleAction<E> {
    /// Wraps `env`, exposing actions in `[min, max]`. Errors if the inner bounds are not
    /// finite or `min >= max`.
    pub fn new(env: E, min: f64, max: f64) -> Result<Self> {
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(EnvError::Config(format!(
                "RescaleAction range [{min}, {max}] is invalid"
            )));
        }
        let b = require_box(env.action_space(), "RescaleAction")?;
        if !b.is_bounded() {
            return Err(EnvError::Config(
                "RescaleAction needs finite inner action bounds".into(),
            ));
        }
        let scale: Vec<f64> = b
            .low()
            .iter()
            .zip(b.high())
            .map(|(l, h)| (h - l) / (max - min))
            .collect();
        let offset: Vec<f64> = b
            .low()
            .iter()
            .zip(&scale)
            .map(|(l, s)| l - s * min)
            .collect();
        let n = b.len();
        let space = Space::Box(BoxSpace::new(
            vec![min; n],
            vec![max; n],
            b.shape().to_vec(),
        )?);
        Ok(Self {
            env,
            scale,
            offset,
            space,
            buf: Vec::with_capacity(n),
        })
    }

    /// Maps an outer action to the inner env's range (no checks).
    pub fn to_inner(&self, action: &[f32]) -> Vec<f32> {
        action
            .iter()
            .zip(self.scale.iter().zip(&self.offset))
            .map(|(&a, (s, o))| (o + s * f64::from(a)) as f32)
            .collect()
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }
}

impl<E: Env<Action = Vec<f32>>> Env for RescaleAction<E> {
    type Obs = E::Obs;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }

    fn action_space(&self) -> &Space {
        &self.space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(E::Obs, Info)> {
        self.env.reset(seed)
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<E::Obs>> {
        self.space.check_flat(action)?;
        let b = require_box(self.env.action_space(), "RescaleAction")?;
        self.buf.clear();
        for (i, &a) in action.iter().enumerate() {
            // Clamp to the inner bounds so that f32 round-off never leaves them.
            let v = (self.offset[i] + self.scale[i] * f64::from(a)).clamp(b.low()[i], b.high()[i]);
            self.buf.push(v as f32);
        }
        self.env.step(&self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wrappers::testenv::Counter;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn maps_linearly_onto_the_inner_bounds(a in -1.0f32..=1.0) {
            let mut env = RescaleAction::new(Counter::new(10), -1.0, 1.0).unwrap();
            env.reset(None).unwrap();
            let s = env.step(&vec![a]).unwrap();
            // Counter's bounds are [-2, 2]: inner = 2a.
            prop_assert!((s.obs[1] - 2.0 * a).abs() < 1e-6);
        }
    }

    #[test]
    fn endpoints_map_to_endpoints_and_outside_is_an_error() {
        let mut env = RescaleAction::new(Counter::new(10), 0.0, 1.0).unwrap();
        assert_eq!(env.to_inner(&[0.0, 1.0][..1]), vec![-2.0]);
        assert_eq!(env.to_inner(&[1.0]), vec![2.0]);
        env.reset(None).unwrap();
        assert!(matches!(
            env.step(&vec![1.5]),
            Err(EnvError::ActionOutOfBounds { .. })
        ));
        assert!(RescaleAction::new(Counter::new(1), 1.0, 1.0).is_err());
    }
}
