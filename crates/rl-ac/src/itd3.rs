//! I-TD3: TD3 with segregated success/failure replay (docs/papers.md §1, seeds/itd3-obstacle-avoidance.txt).
//!
//! The learner is [`crate::td3`] unchanged; what differs is the replay, kestrel-replay's
//! [`DualGoal`](kestrel_replay::DualGoal) buffer with [`DualGoalConfig::itd3`]:
//!
//! - every step enters M_temp, a FIFO of α = 10 steps; when it is full, its oldest step
//!   moves to M_success;
//! - at episode end the whole of M_temp goes to M_success if the episode succeeded
//!   (`Info::success()` of the last step), else to M_failure; a time-out is a failure;
//! - each batch of m rows takes n_failure = round(β·m) rows uniformly from M_failure
//!   (β = 0.05) and the rest from M_success by proportional PER;
//! - the success rows' priorities are the twin-critic TD errors `(|δ1| + |δ2|)/2` (ours:
//!   the paper says "TD error from the twin critics" without the combination), and the
//!   critic loss is weighted by the PER importance weights (failure rows weigh 1).
//!
//! The env supplies the asymmetric reward; the learner only manages the buffers.

use kestrel_core::SeedStream;
use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_replay::{DualGoalConfig, NStep, PerConfig, SuccessSampling, Window};
use serde::{Deserialize, Serialize};

use crate::common::{AcError, config_err};
use crate::offpolicy::{ActorCritic, ContinuousEnv, EnvDims, ReplaySpec, Setup};
use crate::td3::{Td3, Td3Config};

/// I-TD3 hyper-parameters. `Default` is docs/papers.md §1 (paper values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct Itd3Config {
    /// The TD3 learner (paper: γ 0.99, lr 1e-3 both, τ 0.005, batch 64, 400-300).
    pub td3: Td3Config,
    /// M_temp length α (paper: 10).
    pub temp_window: usize,
    /// Fraction β of each batch from M_failure (paper: 0.05).
    pub failure_ratio: f64,
    /// PER of M_success (α 0.6, β 0.4 → 1; kestrel-replay's defaults).
    pub per: PerConfig,
}

impl Default for Itd3Config {
    fn default() -> Self {
        Self {
            td3: Td3Config::itd3_paper(),
            temp_window: 10,
            failure_ratio: 0.05,
            per: PerConfig::default(),
        }
    }
}

impl Itd3Config {
    /// The dual-goal buffer config this implies (sizes filled in by the loop).
    pub fn buffer(&self) -> DualGoalConfig {
        DualGoalConfig {
            window: Window::Steps(self.temp_window),
            failure_ratio: self.failure_ratio,
            success_sampling: SuccessSampling::Prioritized(self.per),
            ..DualGoalConfig::itd3(self.td3.off.buffer_size, 1, 1)
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.td3.validate()?;
        if !(0.0..=1.0).contains(&self.failure_ratio) {
            return Err(config_err(
                "failure_ratio",
                self.failure_ratio,
                "must be in [0, 1]",
            ));
        }
        self.buffer().validate()?;
        Ok(())
    }
}

fn setup(config: &Itd3Config, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    config.validate()?;
    let mut learner = Td3::new(&config.td3, dims.obs_dim, dims.act_dim(), seeds)?;
    learner.prioritized = true;
    Ok(Setup {
        algo: "itd3",
        learner: Box::new(learner),
        off: config.td3.off.clone(),
        replay: ReplaySpec::DualGoal(config.buffer()),
        nstep: NStep::new(1, config.td3.off.gamma)?,
    })
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for Itd3Config {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offpolicy::Buffer;
    use kestrel_replay::{Batch, Part, Transition};

    /// Composition of an I-TD3 batch: after one successful and one failed episode, a batch
    /// of 64 has round(0.05·64) = 3 failure rows (uniform, weight 1) and 61 success rows,
    /// and the rows come from the episode their side says.
    #[test]
    fn itd3_batch_composition() {
        let cfg = Itd3Config::default();
        let mut buf = Buffer::new(
            &ReplaySpec::DualGoal(cfg.buffer()),
            1000,
            1,
            1,
            NStep::default(),
        )
        .unwrap();
        // Episode A (success): obs = +1 marker; 30 steps. Episode B (failure): obs = −1; 25 steps.
        for (marker, len, ok) in [(1.0f32, 30, true), (-1.0, 25, false)] {
            for t in 0..len {
                buf.push(&Transition {
                    obs: &[marker],
                    action: &[0.0],
                    reward: 0.0,
                    next_obs: &[marker],
                    terminated: t == len - 1,
                    truncated: false,
                })
                .unwrap();
            }
            buf.end_episode(ok, true);
        }
        // Of B's 25 steps, the first 15 left M_temp early (to success); the last 10 failed.
        let Buffer::Dual(d) = &buf else {
            panic!("not a dual buffer")
        };
        assert_eq!((d.success().len(), d.failure().len()), (45, 10));
        let mut batch = Batch::new(64, 1, 1);
        let mut rng = kestrel_core::seed::rng_from_seed(1);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        let fails = batch
            .parts()
            .iter()
            .filter(|p| **p == Part::Failure)
            .count();
        assert_eq!(fails, 3);
        for i in 0..64 {
            if batch.parts()[i] == Part::Failure {
                assert_eq!(batch.obs_row(i), &[-1.0]);
                assert_eq!(batch.weights()[i], 1.0);
            } else {
                assert_eq!(batch.parts()[i], Part::Success);
            }
        }
    }
}
