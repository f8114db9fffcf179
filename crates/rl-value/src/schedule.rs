//! Exploration schedules ε(t) for ε-greedy acting.

use serde::{Deserialize, Serialize};

use crate::error::{ValueError, config_err};

/// How ε evolves with the env step `t` over a run of `T` total steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub enum EpsilonSchedule {
    /// ε(t) = start + (end − start) · min(1, t / (fraction · T)): linear over the first
    /// `fraction` of training, then constant (Mnih et al. 2015; SB3's
    /// `exploration_fraction`). docs/papers.md §3: 0.9 → 0.01 over 0.6; §4: 1.0 → 0.05 over 0.9.
    Linear {
        /// ε at step 0.
        start: f64,
        /// ε after the decay.
        end: f64,
        /// Fraction of the total steps over which ε decays, in (0, 1].
        fraction: f64,
    },
    /// ε(t) = end + (start − end) · decay^t: exponential decay per env step.
    Exponential {
        /// ε at step 0.
        start: f64,
        /// Asymptotic ε.
        end: f64,
        /// Per-step factor in (0, 1].
        decay: f64,
    },
    /// A constant ε.
    Constant(f64),
}

impl Default for EpsilonSchedule {
    /// Mnih et al. 2015: 1.0 → 0.1 (here over the first 10% of training).
    fn default() -> Self {
        Self::linear(1.0, 0.1, 0.1)
    }
}

impl EpsilonSchedule {
    /// A linear schedule.
    pub const fn linear(start: f64, end: f64, fraction: f64) -> Self {
        Self::Linear {
            start,
            end,
            fraction,
        }
    }

    /// An exponential schedule.
    pub const fn exponential(start: f64, end: f64, decay: f64) -> Self {
        Self::Exponential { start, end, decay }
    }

    /// Checks that every ε is in [0, 1] and the shape parameters in range.
    pub fn validate(&self) -> Result<(), ValueError> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        match *self {
            Self::Linear {
                start,
                end,
                fraction,
            } => {
                if !unit(start) || !unit(end) {
                    return Err(config_err(
                        "exploration",
                        self,
                        "start and end must be in [0, 1]",
                    ));
                }
                if !(fraction > 0.0 && fraction <= 1.0) {
                    return Err(config_err(
                        "exploration.fraction",
                        &fraction,
                        "must be in (0, 1]",
                    ));
                }
            }
            Self::Exponential { start, end, decay } => {
                if !unit(start) || !unit(end) {
                    return Err(config_err(
                        "exploration",
                        self,
                        "start and end must be in [0, 1]",
                    ));
                }
                if !(decay > 0.0 && decay <= 1.0) {
                    return Err(config_err("exploration.decay", &decay, "must be in (0, 1]"));
                }
            }
            Self::Constant(e) => {
                if !unit(e) {
                    return Err(config_err("exploration", &e, "must be in [0, 1]"));
                }
            }
        }
        Ok(())
    }

    /// ε at env step `step` of a run of `total_steps`.
    pub fn value(&self, step: u64, total_steps: u64) -> f64 {
        match *self {
            Self::Linear {
                start,
                end,
                fraction,
            } => {
                let horizon = fraction * total_steps as f64;
                let progress = if horizon <= 0.0 {
                    1.0
                } else {
                    (step as f64 / horizon).min(1.0)
                };
                start + (end - start) * progress
            }
            Self::Exponential { start, end, decay } => {
                end + (start - end) * decay.powf(step as f64)
            }
            Self::Constant(e) => e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_hits_its_end_points() {
        // docs/papers.md §3: 0.9 -> 0.01 over 60% of 50k steps = 30k steps.
        let s = EpsilonSchedule::linear(0.9, 0.01, 0.6);
        assert_eq!(s.value(0, 50_000), 0.9);
        assert!((s.value(15_000, 50_000) - 0.455).abs() < 1e-12);
        assert!((s.value(30_000, 50_000) - 0.01).abs() < 1e-12);
        assert!((s.value(49_999, 50_000) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn exponential_decays_to_end() {
        let s = EpsilonSchedule::exponential(1.0, 0.01, 0.5);
        assert_eq!(s.value(0, 10), 1.0);
        assert!((s.value(1, 10) - (0.01 + 0.99 * 0.5)).abs() < 1e-12);
        assert!((s.value(3, 10) - (0.01 + 0.99 * 0.125)).abs() < 1e-12);
        assert!((s.value(10_000, 10) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn bad_schedules_are_errors() {
        assert!(EpsilonSchedule::linear(1.5, 0.1, 0.5).validate().is_err());
        assert!(EpsilonSchedule::linear(1.0, 0.1, 0.0).validate().is_err());
        assert!(
            EpsilonSchedule::exponential(1.0, 0.1, 1.5)
                .validate()
                .is_err()
        );
        assert!(EpsilonSchedule::Constant(f64::NAN).validate().is_err());
        assert!(EpsilonSchedule::default().validate().is_ok());
    }
}
