use crate::env::{Env, Info, Step};
use crate::error::{EnvError, Result};
use crate::space::Space;

/// Truncates episodes after `max_steps` steps. It sets `truncated`, never `terminated`:
/// the last state of a time-limited episode still has a value.
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    env: E,
    max_steps: usize,
    elapsed: usize,
    live: bool,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `env`. Errors if `max_steps` is zero.
    pub fn new(env: E, max_steps: usize) -> Result<Self> {
        if max_steps == 0 {
            return Err(EnvError::Config(
                "TimeLimit max_steps must be at least 1".into(),
            ));
        }
        Ok(Self {
            env,
            max_steps,
            elapsed: 0,
            live: false,
        })
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// The step limit.
    pub fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// The wrapped env, mutably.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// Unwraps.
    pub fn into_inner(self) -> E {
        self.env
    }
}

impl<E: Env> Env for TimeLimit<E> {
    type Obs = E::Obs;
    type Action = E::Action;

    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }

    fn action_space(&self) -> &Space {
        self.env.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(E::Obs, Info)> {
        let out = self.env.reset(seed)?;
        self.elapsed = 0;
        self.live = true;
        Ok(out)
    }

    fn step(&mut self, action: &E::Action) -> Result<Step<E::Obs>> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let mut step = self.env.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_steps && !step.terminated {
            step.truncated = true;
        }
        self.live = !step.done();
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
        fn truncates_at_the_limit_and_never_terminates(limit in 1usize..30, term in 1usize..30) {
            let mut env = TimeLimit::new(Counter::new(term), limit).unwrap();
            env.reset(Some(0)).unwrap();
            let mut n = 0;
            loop {
                let s = env.step(&vec![0.0]).unwrap();
                n += 1;
                if n < term {
                    prop_assert!(!s.terminated);
                }
                if s.terminated {
                    // Termination comes from the inner env only, and wins over truncation.
                    prop_assert_eq!(n, term);
                    prop_assert!(!s.truncated);
                }
                if s.truncated {
                    prop_assert_eq!(n, limit);
                    prop_assert!(limit < term);
                }
                if s.done() { break; }
                prop_assert!(n < limit);
            }
            prop_assert_eq!(n, limit.min(term));
            prop_assert_eq!(env.step(&vec![0.0]), Err(EnvError::NeedsReset));
        }
    }

    #[test]
    fn zero_limit_is_an_error() {
        assert!(TimeLimit::new(Counter::new(3), 0).is_err());
    }
}
