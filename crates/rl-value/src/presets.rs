//! The named presets of [`DqnConfig`], beside the algorithm: the paper rows of
//! docs/papers.md (§3 corridor, §4 kinodynamic, §5 tracking) and rl-zoo's CartPole values.
//! `dqn.rs` keeps the `Default` (Mnih et al. 2015), so that it reads config → networks →
//! update → act; results live in docs/results/.

use kestrel_replay::PerConfig;

use crate::dqn::{DqnConfig, EarlyStop, KINODYNAMIC_SMALL_STEPS, TargetUpdate};
use crate::qnet::QNetConfig;
use crate::schedule::EpsilonSchedule;

impl DqnConfig {
    /// docs/papers.md §3 (corridor thesis): 50k steps, ε 0.9 → 0.01 over 60%, lr 1e-4, batch
    /// 64, buffer 50k (paper); multi-input Nature CNN + linear 16 when the env declares an
    /// image; early stopping (10 evaluations, minimum 40k; evaluate every 500 steps). The
    /// rest is ours: learning starts 1000, train every 4 steps, target copy every 1000.
    pub fn corridor() -> Self {
        Self {
            lr: 1e-4,
            batch_size: 64,
            buffer_size: 50_000,
            learning_starts: 1_000,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(0.9, 0.01, 0.6),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            early_stop: Some(EarlyStop::thesis()),
            ..Self::default()
        }
    }

    /// docs/papers.md §4 (kinodynamic planning): 4 × 512 ReLU MLP, Adam lr 5e-4, γ 0.9, ε 1.0 →
    /// 0.05 over 90%, PER α 0.6 β 0.4 with max-normalized IS weights, an update after every
    /// 1024 new experiences (paper). Ours: 64 gradient steps of batch 64 per update, buffer
    /// 100k, learning starts 1024, target copy every 2048 steps (the paper copies every
    /// 30 000 episodes of a 25M-episode run), β annealed to 1, and the Huber loss (δ = 1) of
    /// the default: the paper's eq. 9 is the MSE, but on eq. 3's ±1000 rewards the MSE learns
    /// a nearly constant Q and fails (docs/results/kinodynamic.md has the numbers).
    /// For a run of a few hundred thousand steps use [`DqnConfig::kinodynamic_small`].
    pub fn kinodynamic() -> Self {
        Self {
            gamma: 0.9,
            lr: 5e-4,
            batch_size: 64,
            buffer_size: 100_000,
            learning_starts: 1_024,
            train_freq: 1_024,
            gradient_steps: 64,
            target_update: TargetUpdate::Hard { every: 2_048 },
            exploration: EpsilonSchedule::linear(1.0, 0.05, 0.9),
            per: Some(PerConfig::default()),
            ..Self::default()
        }
    }

    /// docs/papers.md §4 at a test-sized budget: [`KINODYNAMIC_SMALL_STEPS`] = 300 000 env steps
    /// (about 5000 episodes; the paper trains 25M episodes) for scenario 2 of the double
    /// integrator with normalized observations and relative goals (its results:
    /// docs/results/kinodynamic.md).
    ///
    /// | field | value | source |
    /// |---|---|---|
    /// | γ | 0.9 | paper |
    /// | Adam lr | 5e-4 | paper |
    /// | PER α, β0 | 0.6, 0.4, weights over their buffer max | paper |
    /// | ε | 1.0 → 0.05 over 50% | paper's end points; ours: 50% (paper 90%) |
    /// | net | 128-128 ReLU MLP | ours (paper 4 × 512) |
    /// | loss | Huber δ = 1 | ours (paper MSE) |
    /// | updates | 16 steps of batch 64 every 64 env steps | ours (paper: every 1024) |
    /// | target | hard copy every 1000 env steps | ours |
    /// | β annealing | 0.4 → 1 over the run's 75 000 batches | ours |
    /// | buffer, learning starts | 300 000 (the whole run), 1024 | ours |
    ///
    /// Why each of ours (the experiments, with their numbers): docs/results/kinodynamic.md,
    /// "Why the `kinodynamic_small` preset".
    pub fn kinodynamic_small() -> Self {
        Self {
            net: QNetConfig {
                hidden: vec![128, 128],
                ..QNetConfig::default()
            },
            buffer_size: KINODYNAMIC_SMALL_STEPS as usize,
            train_freq: 64,
            gradient_steps: 16,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(1.0, 0.05, 0.5),
            per: Some(PerConfig {
                beta_steps: KINODYNAMIC_SMALL_STEPS * 16 / 64,
                ..PerConfig::default()
            }),
            ..Self::kinodynamic()
        }
    }

    /// docs/papers.md §5 (navigation and tracking): lr 1e-3, γ 0.99, buffer 50k, batch 32, ε 1.0
    /// → 0.01 (paper). Ours: over 50% of training, 2 × 256 MLP, learning starts 1000,
    /// target copy every 1000 steps.
    pub fn tracking() -> Self {
        Self {
            lr: 1e-3,
            batch_size: 32,
            buffer_size: 50_000,
            learning_starts: 1_000,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(1.0, 0.01, 0.5),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            ..Self::default()
        }
    }

    /// rl-baselines3-zoo's tuned CartPole-v1 DQN: 256-256 MLP, lr 2.3e-3, batch 64, buffer
    /// 100k, learning starts 1000, train every 256 steps with 128 gradient steps, target
    /// copy every 10 steps, ε 1.0 → 0.04 over 16%, Huber, grad clip 10.
    pub fn cartpole() -> Self {
        Self {
            lr: 2.3e-3,
            batch_size: 64,
            buffer_size: 100_000,
            learning_starts: 1_000,
            train_freq: 256,
            gradient_steps: 128,
            target_update: TargetUpdate::Hard { every: 10 },
            exploration: EpsilonSchedule::linear(1.0, 0.04, 0.16),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            ..Self::default()
        }
    }
}
