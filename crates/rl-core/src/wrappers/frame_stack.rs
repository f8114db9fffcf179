use std::collections::VecDeque;

use crate::env::{Env, Info, Step};
use crate::error::{EnvError, Result};
use crate::space::{BoxSpace, Space};
use crate::wrappers::require_box;

/// Stacks the last `k` observations, oldest first, along the first axis: an
/// observation of shape `[c, h, w]` becomes `[k·c, h, w]`. At reset the stack is filled
/// with the first observation (as gymnasium does).
#[derive(Debug, Clone)]
pub struct FrameStack<E> {
    env: E,
    k: usize,
    frames: VecDeque<Vec<f32>>,
    space: Space,
}

impl<E: Env<Obs = Vec<f32>>> FrameStack<E> {
    /// Wraps `env`, whose observation space must be a box. Errors if `k` is zero.
    pub fn new(env: E, k: usize) -> Result<Self> {
        if k == 0 {
            return Err(EnvError::Config("FrameStack k must be at least 1".into()));
        }
        let b = require_box(env.observation_space(), "FrameStack")?;
        let mut shape = b.shape().to_vec();
        if shape.is_empty() {
            shape.push(1);
        }
        shape[0] *= k;
        let low = b.low().repeat(k);
        let high = b.high().repeat(k);
        let space = Space::Box(BoxSpace::new(low, high, shape)?);
        Ok(Self {
            env,
            k,
            frames: VecDeque::with_capacity(k),
            space,
        })
    }

    fn stacked(&self) -> Vec<f32> {
        let n: usize = self.frames.iter().map(Vec::len).sum();
        let mut out = Vec::with_capacity(n);
        for f in &self.frames {
            out.extend_from_slice(f);
        }
        out
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }
}

impl<E: Env<Obs = Vec<f32>>> Env for FrameStack<E> {
    type Obs = Vec<f32>;
    type Action = E::Action;

    fn observation_space(&self) -> &Space {
        &self.space
    }

    fn action_space(&self) -> &Space {
        self.env.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info)> {
        let (obs, info) = self.env.reset(seed)?;
        self.frames.clear();
        for _ in 0..self.k {
            self.frames.push_back(obs.clone());
        }
        Ok((self.stacked(), info))
    }

    fn step(&mut self, action: &E::Action) -> Result<Step<Vec<f32>>> {
        let step = self.env.step(action)?;
        if self.frames.len() == self.k {
            self.frames.pop_front();
        }
        let Step {
            obs,
            reward,
            terminated,
            truncated,
            info,
        } = step;
        self.frames.push_back(obs);
        Ok(Step {
            obs: self.stacked(),
            reward,
            terminated,
            truncated,
            info,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wrappers::testenv::Counter;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn frames_are_oldest_first(k in 1usize..5, steps in 0usize..12) {
            let mut env = FrameStack::new(Counter::new(100), k).unwrap();
            let (obs, _) = env.reset(Some(3)).unwrap();
            prop_assert_eq!(obs.len(), 2 * k);
            prop_assert!(obs.chunks(2).all(|c| c == [0.0, 3.0]));
            let mut last = obs;
            for _ in 1..=steps {
                last = env.step(&vec![1.0]).unwrap().obs;
            }
            // Frame j (oldest first) holds inner step max(0, steps - (k - 1 - j)).
            for j in 0..k {
                let t = steps.saturating_sub(k - 1 - j);
                prop_assert_eq!(last[2 * j], t as f32);
                prop_assert_eq!(last[2 * j + 1], 3.0 + t as f32);
            }
            prop_assert!(env.observation_space().contains_flat(&last));
        }
    }

    #[test]
    fn stacked_shape_multiplies_the_first_axis() {
        let mut inner = Counter::new(5);
        let _ = inner.reset(None);
        let env = FrameStack::new(inner, 3).unwrap();
        assert_eq!(env.observation_space().as_box().unwrap().shape(), &[6]);
    }
}
