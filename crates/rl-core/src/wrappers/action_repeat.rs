use crate::env::{Env, Info, Step};
use crate::error::{EnvError, Result};
use crate::space::Space;

/// Repeats each action `k` times. The rewards are summed; the repetition stops early
/// when the episode ends. The observation and info are those of the last inner step.
#[derive(Debug, Clone)]
pub struct ActionRepeat<E> {
    env: E,
    k: usize,
}

impl<E: Env> ActionRepeat<E> {
    /// Wraps `env`. Errors if `k` is zero.
    pub fn new(env: E, k: usize) -> Result<Self> {
        if k == 0 {
            return Err(EnvError::Config("ActionRepeat k must be at least 1".into()));
        }
        Ok(Self { env, k })
    }

    /// The repeat count.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }
}

impl<E: Env> Env for ActionRepeat<E> {
    type Obs = E::Obs;
    type Action = E::Action;

    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }

    fn action_space(&self) -> &Space {
        self.env.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(E::Obs, Info)> {
        self.env.reset(seed)
    }

    fn step(&mut self, action: &E::Action) -> Result<Step<E::Obs>> {
        let mut step = self.env.step(action)?;
        let mut total = step.reward;
        for _ in 1..self.k {
            if step.done() {
                break;
            }
            step = self.env.step(action)?;
            total += step.reward;
        }
        step.reward = total;
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wrappers::testenv::Counter;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn sums_rewards_and_stops_at_termination(k in 1usize..6, term in 1usize..20) {
            let mut env = ActionRepeat::new(Counter::new(term), k).unwrap();
            env.reset(None).unwrap();
            let mut t = 0usize;
            loop {
                let s = env.step(&vec![1.0]).unwrap();
                let end = (t + k).min(term);
                // Counter's reward at inner step i is i: the sum over (t, end].
                let expected: usize = (t + 1..=end).sum();
                prop_assert_eq!(s.reward, expected as f64);
                prop_assert_eq!(s.obs[0] as usize, end);
                t = end;
                prop_assert_eq!(s.terminated, t == term);
                if s.done() { break; }
            }
            prop_assert!(env.step(&vec![1.0]).is_err());
        }
    }
}
