use crate::env::{Env, Info, Step};
use crate::error::Result;
use crate::space::{BoxSpace, Space};
use crate::wrappers::require_box;

/// Clips box actions to the inner env's bounds. The exposed action space is unbounded;
/// a wrong length or a NaN is still an error.
#[derive(Debug, Clone)]
pub struct ClipAction<E> {
    env: E,
    low: Vec<f32>,
    high: Vec<f32>,
    space: Space,
    buf: Vec<f32>,
}

impl<E: Env<Action = Vec<f32>>> ClipAction<E> {
    /// Wraps `env`, whose action space must be a box.
    pub fn new(env: E) -> Result<Self> {
        let b = require_box(env.action_space(), "ClipAction")?;
        let low: Vec<f32> = b.low().iter().map(|&x| x as f32).collect();
        let high: Vec<f32> = b.high().iter().map(|&x| x as f32).collect();
        let n = low.len();
        let space = Space::Box(BoxSpace::new(
            vec![f64::NEG_INFINITY; n],
            vec![f64::INFINITY; n],
            b.shape().to_vec(),
        )?);
        Ok(Self {
            env,
            low,
            high,
            space,
            buf: Vec::with_capacity(n),
        })
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }
}

impl<E: Env<Action = Vec<f32>>> Env for ClipAction<E> {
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
        self.buf.clear();
        self.buf.extend(
            action
                .iter()
                .zip(self.low.iter().zip(&self.high))
                .map(|(&a, (&l, &h))| a.clamp(l, h)),
        );
        self.env.step(&self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::EnvError;
    use crate::wrappers::testenv::Counter;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn clips_to_the_bounds(a in -100.0f32..100.0) {
            let mut env = ClipAction::new(Counter::new(10)).unwrap();
            env.reset(None).unwrap();
            let s = env.step(&vec![a]).unwrap();
            prop_assert_eq!(s.obs[1], a.clamp(-2.0, 2.0));
        }
    }

    #[test]
    fn nan_and_shape_are_still_errors() {
        let mut env = ClipAction::new(Counter::new(10)).unwrap();
        env.reset(None).unwrap();
        assert!(matches!(
            env.step(&vec![f32::NAN]),
            Err(EnvError::NonFiniteAction { .. })
        ));
        assert!(matches!(
            env.step(&vec![0.0, 0.0]),
            Err(EnvError::ActionShape { .. })
        ));
    }
}
