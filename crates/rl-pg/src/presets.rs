//! The named presets of PPO and TRPO, beside the algorithms: the corridor thesis's rows of
//! docs/papers.md (`corridor`) and the tuned CartPole / Pendulum settings (`cartpole`,
//! `pendulum`). Each algorithm file keeps only its `Default` (SB3's / sb3-contrib's
//! values), so that it reads config → networks → update.

use crate::ppo::{LrSchedule, PpoConfig};
use crate::trainer::RolloutConfig;
use crate::trpo::TrpoConfig;

// ppo

impl PpoConfig {
    /// docs/papers.md §3 (the depth-camera corridor thesis): batch 128, lr 1e-4, clip 0.1,
    /// max grad norm 0.5; the rest SB3's.
    pub fn corridor() -> Self {
        Self {
            batch_size: 128,
            learning_rate: 1e-4,
            clip_range: 0.1,
            max_grad_norm: 0.5,
            ..Self::default()
        }
    }

    /// docs/papers.md §2 (the ETGL-DDPG quadcopter comparison's PPO row): 400-300 ReLU
    /// networks, lr 1e-4 (the paper's actor lr; PPO's one optimizer trains both heads), batch
    /// 64; rollouts, epochs, clip and GAE are SB3's (the paper gives none of them).
    pub fn etgl_paper() -> Self {
        let mut c = Self {
            batch_size: 64,
            learning_rate: 1e-4,
            ..Self::default()
        };
        c.rollout.net.hidden = vec![400, 300];
        c.rollout.net.activation = kestrel_nn::Activation::Relu;
        c
    }

    /// rl-zoo's tuned CartPole-v1 hyper-parameters: 8 envs × 32 steps, batch 256, 20
    /// epochs, γ 0.98, λ 0.8, lr 1e-3 falling linearly, clip 0.2, no entropy bonus.
    pub fn cartpole() -> Self {
        Self {
            rollout: RolloutConfig {
                n_envs: 8,
                n_steps: 32,
                gamma: 0.98,
                gae_lambda: 0.8,
                ..RolloutConfig::default()
            },
            batch_size: 256,
            n_epochs: 20,
            learning_rate: 1e-3,
            lr_schedule: LrSchedule::Linear,
            clip_range: 0.2,
            ent_coef: 0.0,
            ..Self::default()
        }
    }

    /// rl-zoo's tuned Pendulum-v1 hyper-parameters (without gSDE): 4 envs × 1024 steps,
    /// γ 0.9, λ 0.95, 10 epochs, lr 1e-3, clip 0.2.
    pub fn pendulum() -> Self {
        Self {
            rollout: RolloutConfig {
                n_envs: 4,
                n_steps: 1024,
                gamma: 0.9,
                gae_lambda: 0.95,
                ..RolloutConfig::default()
            },
            n_epochs: 10,
            learning_rate: 1e-3,
            clip_range: 0.2,
            ent_coef: 0.0,
            ..Self::default()
        }
    }
}

// trpo

impl TrpoConfig {
    /// docs/papers.md §3 (the depth-camera corridor thesis): batch 128, lr 1e-4; the rest SB3's.
    pub fn corridor() -> Self {
        Self {
            batch_size: 128,
            learning_rate: 1e-4,
            ..Self::default()
        }
    }

    /// Tuned for CartPole-v1 (ours, after rl-zoo): 2 envs × 512 steps, γ 0.99, λ 0.95,
    /// 20 value epochs.
    pub fn cartpole() -> Self {
        Self {
            rollout: RolloutConfig {
                n_envs: 2,
                n_steps: 512,
                gamma: 0.99,
                gae_lambda: 0.95,
                ..RolloutConfig::default()
            },
            batch_size: 128,
            n_critic_updates: 20,
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trainer::Algorithm;

    /// The `config.toml` a run directory gets for `c`.
    fn toml_of(c: &impl serde::Serialize) -> String {
        let dir = tempfile::tempdir().unwrap();
        kestrel_core::RunDir::create(dir.path().join("run"), c).unwrap();
        std::fs::read_to_string(dir.path().join("run/config.toml")).unwrap()
    }

    /// Every preset validates and reads back from the `config.toml` of its run directory (with the `[rollout]`
    /// table) unchanged.
    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        fn check<C: Algorithm + PartialEq + std::fmt::Debug>(name: &str, c: &C) {
            c.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            let text = toml_of(c);
            assert!(text.contains("[rollout]"), "{name}: {text}");
            assert!(text.contains("[rollout.net]"), "{name}: {text}");
            let back: C = kestrel_core::config::from_toml(&text).unwrap();
            assert_eq!(&back, c, "{name}");
        }
        for (name, c) in [
            ("ppo default", PpoConfig::default()),
            ("ppo corridor", PpoConfig::corridor()),
            ("ppo cartpole", PpoConfig::cartpole()),
            ("ppo pendulum", PpoConfig::pendulum()),
        ] {
            check(name, &c);
        }
        for (name, c) in [
            ("trpo default", TrpoConfig::default()),
            ("trpo corridor", TrpoConfig::corridor()),
            ("trpo cartpole", TrpoConfig::cartpole()),
        ] {
            check(name, &c);
        }
    }

    /// Unknown keys are rejected in every table, named by their path.
    #[test]
    fn unknown_keys_are_named_with_their_table() {
        let text = toml_of(&PpoConfig::cartpole());
        for (table, path) in [
            ("[rollout]\n", "rollout.lrr"),
            ("[rollout.net]\n", "rollout.net.lrr"),
        ] {
            let bad = text.replacen(table, &format!("{table}lrr = 3\n"), 1);
            let e = kestrel_core::config::from_toml::<PpoConfig>(&bad).unwrap_err();
            assert!(e.to_string().contains(path), "{e}");
        }
        // The old flat layout is an error naming the key, not silently ignored.
        let e = kestrel_core::config::from_toml::<TrpoConfig>(&format!(
            "n_envs = 2\n{}",
            toml_of(&TrpoConfig::default())
        ))
        .unwrap_err();
        assert!(e.to_string().contains("n_envs"), "{e}");
    }

    /// A value out of range in the shared table is named by its full path.
    #[test]
    fn rollout_errors_name_the_nested_field() {
        let mut c = TrpoConfig::cartpole();
        c.rollout.gamma = 1.5;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("rollout.gamma")
        );
        let mut c = PpoConfig::pendulum();
        c.rollout.n_steps = 0;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("rollout.n_steps")
        );
        c.rollout.n_steps = 1;
        c.rollout.net.hidden = vec![8, 0];
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("rollout.net.hidden")
        );
    }
}
