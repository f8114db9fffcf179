//! The named presets of every actor-critic config, beside the algorithms: the paper rows of
//! docs/papers.md (`itd3_paper`, `etgl_paper`, `tracking_paper`), our Pendulum-sized `fast`
//! presets, and ETGL's ablations. Each algorithm file keeps only its `Default` (the paper's
//! values), so that it reads config → networks → update → act.

use crate::common::NoiseConfig;
use crate::ddpg::DdpgConfig;
use crate::etgl::{EtglConfig, NStepMode};
use crate::itd3::Itd3Config;
use crate::offpolicy::OffPolicyConfig;
use crate::sac::SacConfig;
use crate::sd3::Sd3Config;
use crate::td3::Td3Config;

/// The action penalty of the `channel` presets (ours; OpenAI baselines' DDPG+HER value).
pub const CHANNEL_ACTION_L2: f32 = 1.0;

impl Itd3Config {
    /// docs/papers.md §1 on `channel`: the paper's I-TD3 (the `Default`) with the TD3 part's
    /// action penalty of [`Td3Config::channel`] (ours).
    pub fn channel() -> Self {
        Self {
            td3: Td3Config::channel(),
            ..Self::default()
        }
    }
}

// ddpg

impl DdpgConfig {
    /// Our Pendulum-sized preset (ours): 64-64 nets, batch 128, γ 0.98, both lr 1e-3,
    /// τ 0.005, no weight decay, Gaussian σ 0.1 exploration.
    pub fn fast() -> Self {
        Self {
            off: OffPolicyConfig::fast(),
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            critic_weight_decay: 0.0,
            tau: 0.005,
            final_layer_init: Some(3e-3),
            exploration: NoiseConfig::Gaussian { sigma: 0.1 },
            action_l2: 0.0,
            clipped_double_q: false,
        }
    }

    /// docs/papers.md §2: actor lr 1e-4, critic lr 1e-3, batch 64, 400-300, OU σ 0.2 (θ 0.15,
    /// dt 1e-2, no decay), τ 0.005 and no weight decay (ours; the seed gives neither).
    pub fn etgl_paper() -> Self {
        Self {
            critic_weight_decay: 0.0,
            tau: 0.005,
            ..Self::default()
        }
    }

    /// docs/papers.md §1 (the I-TD3 paper's DDPG row): γ 0.99, actor and critic lr 1e-3,
    /// τ 0.005, batch 64.
    pub fn itd3_paper() -> Self {
        Self {
            actor_lr: 1e-3,
            critic_weight_decay: 0.0,
            tau: 0.005,
            ..Self::default()
        }
    }

    /// docs/papers.md §1 on `channel`: [`DdpgConfig::itd3_paper`] with `action_l2 = 1` (ours;
    /// see [`Td3Config::channel`]).
    pub fn channel() -> Self {
        Self {
            action_l2: CHANNEL_ACTION_L2,
            ..Self::itd3_paper()
        }
    }

    /// docs/papers.md §5 (tracking): lr 1e-3, γ 0.99, buffer 50k, batch 32.
    pub fn tracking_paper() -> Self {
        let mut c = Self {
            actor_lr: 1e-3,
            ..Self::default()
        };
        c.off.buffer_size = 50_000;
        c.off.batch_size = 32;
        c
    }
}

// td3

impl Td3Config {
    /// Our Pendulum-sized preset (ours): 64-64 nets, batch 128, γ 0.98, lr 1e-3,
    /// 1000 random steps; the TD3 mechanics unchanged.
    pub fn fast() -> Self {
        Self {
            off: OffPolicyConfig::fast(),
            ..Self::default()
        }
    }

    /// docs/papers.md §1 (I-TD3 paper's TD3 row): γ 0.99, actor and critic lr 1e-3, τ 0.005,
    /// batch 64, 400-300 nets.
    pub fn itd3_paper() -> Self {
        let mut c = Self::default();
        c.off.batch_size = 64;
        c
    }

    /// docs/papers.md §1 on `channel`: [`Td3Config::itd3_paper`] with an action penalty
    /// `action_l2 = 1` (ours). Without it the actor of I-TD3, TD3 and DDPG sits at the action
    /// bounds for 91–100% of states after 6000 steps and its evaluations stop changing (issue
    /// 18; `tests/saturation.rs`); with it, none (seed 0, one 40k-step run per λ: λ 0 froze at
    /// return 2.76 from step 5k on, λ 0.1 and 1 reached 8.7 and 8.3 with 32- and 57-step
    /// episodes, no success yet).
    pub fn channel() -> Self {
        Self {
            action_l2: CHANNEL_ACTION_L2,
            ..Self::itd3_paper()
        }
    }

    /// docs/papers.md §2 (the extra TD3 row): actor lr 1e-4, critic lr 1e-3, batch 64, 400-300.
    pub fn etgl_paper() -> Self {
        let mut c = Self::default();
        c.off.batch_size = 64;
        c.actor_lr = 1e-4;
        c
    }

    /// `quad-hover-crazyflie` in as little wall time as we could (ours; issue 17, "learning
    /// to fly in seconds", in the spirit of RLtools, Eschmann et al. 2023: TD3, small nets,
    /// the previous action already in the observation): 64-64 ReLU nets, batch 64, γ 0.99,
    /// lr 1e-3 (both), τ 0.005, policy delay 2, 2000 random steps, one update per env step,
    /// buffer 300k, exploration N(0, 0.1²), target smoothing σ̃ 0.1 clipped at 0.3 (TD3's
    /// 0.2 / 0.5 halved). All values are ours, not the paper's.
    ///
    /// Chosen by single runs on tuning seed 100 only (150k env steps, greedy success on 100
    /// starts reset from 900_000 + k, evaluated every 10k steps; the held-out starts of
    /// `examples/hover_in_seconds.rs` were never used): this config was the only one to pass
    /// 50% (72% at 130k steps, then 0% again at 140k); the same with TD3's 0.2 / 0.5 smoothing
    /// peaked at 30% (130k); γ 0.98 and γ 0.95, actor lr 3e-4, or exploration σ 0.05 never
    /// passed 1%; batch 256 was at 0% at 60k steps and cost 2.3 ms of wall time per step,
    /// against 0.8 ms at batch 64 (on a loaded 2-core AMD EPYC). The cost of the gradient
    /// step dominates the wall time; the env step and acting are a few µs. On the held-out
    /// measurement (`examples/hover_in_seconds.rs`, training seeds 0–4, 200k steps) no seed
    /// reached 95% success (best evaluation 76%): the goal of RLtools' 18 s is not met.
    pub fn hover() -> Self {
        Self {
            off: OffPolicyConfig {
                gamma: 0.99,
                buffer_size: 300_000,
                batch_size: 64,
                learning_starts: 2_000,
                train_freq: 1,
                gradient_steps: 1,
                actor_hidden: vec![64, 64],
                critic_hidden: vec![64, 64],
            },
            target_noise: 0.1,
            target_noise_clip: 0.3,
            ..Self::default()
        }
    }

    /// [`Td3Config::hover`] with actor lr 3e-4 (ours), for `quad-hover-crazyflie-linear-r2`
    /// (`kestrel_quad::HoverConfig::linear_r2`: a linear distance cost, and each action held
    /// for 20 ms).
    ///
    /// Chosen on tuning seeds 100 and 101 (evaluation starts reset from 900 000 + k, never
    /// the held-out starts): on that env, actor lr 3e-4 reached 95% greedy success at 70k
    /// (seed 100) and 120k (seed 101) env steps; lr 1e-3 (the `hover` preset) at 170k (seed
    /// 100). At 100 Hz decisions, actor lr 3e-4, 1e-4, batch 128 or a 128-128 critic with the
    /// linear cost peaked at 41–85% and fell back: the hover point wandered.
    pub fn hover_r2() -> Self {
        Self {
            actor_lr: 3e-4,
            ..Self::hover()
        }
    }
}

// sd3

impl Sd3Config {
    /// Our Pendulum-sized preset (ours): 64-64 nets, batch 128, γ 0.98, K = 10; each
    /// pair trained every second step, so that the gradient-step count equals TD3's.
    pub fn fast() -> Self {
        let mut off = OffPolicyConfig::fast();
        off.train_freq = 2;
        Self {
            off,
            num_noise_samples: 10,
            ..Self::default()
        }
    }

    /// docs/papers.md §2: 400-300, actor lr 1e-4, critic lr 1e-3, batch 64, OU σ 0.2
    /// (θ 0.15, dt 1e-2), K = 50.
    pub fn etgl_paper() -> Self {
        let mut c = Self::default();
        c.off.batch_size = 64;
        c.actor_lr = 1e-4;
        c.exploration = NoiseConfig::ou();
        c
    }
}

// sac

impl SacConfig {
    /// Our Pendulum-sized preset (ours): 64-64 nets, batch 128, γ 0.98, lr 1e-3.
    pub fn fast() -> Self {
        Self {
            off: OffPolicyConfig::fast(),
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            alpha_lr: 1e-3,
            ..Self::default()
        }
    }

    /// docs/papers.md §2: 400-300 nets, actor lr 1e-4, critic lr 1e-3, batch 64.
    pub fn etgl_paper() -> Self {
        let mut c = Self::default();
        c.off.actor_hidden = vec![400, 300];
        c.off.critic_hidden = vec![400, 300];
        c.off.batch_size = 64;
        c.actor_lr = 1e-4;
        c.critic_lr = 1e-3;
        c
    }

    /// docs/papers.md §5 (tracking): lr 1e-3, γ 0.99, buffer 50k, batch 32.
    pub fn tracking_paper() -> Self {
        let mut c = Self::default();
        c.off.buffer_size = 50_000;
        c.off.batch_size = 32;
        c.actor_lr = 1e-3;
        c.critic_lr = 1e-3;
        c.alpha_lr = 1e-3;
        c
    }
}

// etgl

impl EtglConfig {
    /// Ablation: a fixed n (Table 3 rows "fixed n = 5", "fixed n = 3").
    pub fn fixed_n(n: usize) -> Self {
        Self {
            n_step: NStepMode::Fixed { n },
            ..Self::default()
        }
    }

    /// Ablation: one-step targets (Table 3 row "n = 1").
    pub fn one_step() -> Self {
        Self {
            n_step: NStepMode::One,
            ..Self::default()
        }
    }

    /// Ablation: one uniform buffer (Table 3 row "w/o dual buffer").
    pub fn without_dual_buffer() -> Self {
        Self {
            dual_buffer: false,
            ..Self::default()
        }
    }

    /// Our small preset (ours): DDPG's `fast` loop (64-64, batch 128, lr 1e-3) with OU
    /// exploration and the ETGL mechanisms at their paper values.
    pub fn fast() -> Self {
        let mut ddpg = DdpgConfig::fast();
        ddpg.exploration = crate::common::NoiseConfig::ou();
        ddpg.off = OffPolicyConfig::fast();
        Self {
            ddpg,
            ..Self::default()
        }
    }
}
