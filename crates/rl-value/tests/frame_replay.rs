//! DQN's frame replay (`DqnConfig::frame_replay`, kestrel-replay's `FrameReplay`) is a
//! drop-in for the `f32` buffer: on an env whose depth pixels are exact 8-bit levels
//! (`kestrel_replay::frames::dequantize(q)`), where quantization loses nothing, training with either buffer gives
//! bit-identical networks. So the frame buffer samples the same rows, in the same order,
//! with the same targets; only the storage differs.

use kestrel_core::{BoxSpace, Env, EnvError, Info, Space, Step, TrainOptions};
use kestrel_nn::Parameters;
use kestrel_value::{DqnConfig, QNetConfig, TargetRule, TargetUpdate};

const H: usize = 36;
const W: usize = 36;
const CELLS: usize = 8;

/// A corridor of `CELLS` cells seen through a 36 × 36 "depth" image whose pixels are levels
/// `dequantize(k)` that depend on the cell, plus the normalized cell as a vector. Action 1 moves
/// on, action 0 back; the last cell is the goal (+1, terminal); 40 steps truncate.
struct LevelCorridor {
    space: Space,
    actions: Space,
    cell: usize,
    t: usize,
}

impl LevelCorridor {
    fn new() -> Self {
        let image = BoxSpace::new(vec![0.0; H * W], vec![1.0; H * W], vec![1, H, W]).unwrap();
        let vector = BoxSpace::new(vec![0.0], vec![1.0], vec![1]).unwrap();
        Self {
            space: Space::Tuple(vec![Space::Box(image), Space::Box(vector)]),
            actions: Space::Discrete(2),
            cell: 0,
            t: 0,
        }
    }

    fn obs(&self) -> Vec<f32> {
        let mut o: Vec<f32> = (0..H * W)
            .map(|i| kestrel_replay::frames::dequantize(((i * 7 + self.cell * 31) % 256) as u8))
            .collect();
        o.push(self.cell as f32 / CELLS as f32);
        o
    }
}

impl Env for LevelCorridor {
    type Obs = Vec<f32>;
    type Action = usize;

    fn observation_space(&self) -> &Space {
        &self.space
    }

    fn action_space(&self) -> &Space {
        &self.actions
    }

    fn reset(&mut self, _seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        self.cell = 0;
        self.t = 0;
        Ok((self.obs(), Info::new()))
    }

    fn step(&mut self, action: &usize) -> Result<Step<Vec<f32>>, EnvError> {
        if *action >= 2 {
            return Err(EnvError::InvalidDiscreteAction {
                action: *action,
                n: 2,
            });
        }
        self.cell = if *action == 1 {
            self.cell + 1
        } else {
            self.cell.saturating_sub(1)
        };
        self.t += 1;
        let terminated = self.cell == CELLS - 1;
        Ok(Step {
            obs: self.obs(),
            reward: if terminated { 1.0 } else { -0.01 },
            terminated,
            truncated: !terminated && self.t == 40,
            info: Info::new(),
        })
    }
}

fn config(frame_replay: bool) -> DqnConfig {
    let mut c = DqnConfig::corridor();
    c.target = TargetRule::Double;
    c.frame_replay = frame_replay;
    c.buffer_size = 300; // wraps during the run
    c.learning_starts = 100;
    c.batch_size = 16;
    c.n_step = 2;
    c.target_update = TargetUpdate::Hard { every: 50 };
    c.early_stop = None;
    c.net = QNetConfig {
        hidden: vec![16],
        ..c.net
    };
    c
}

fn train(frame_replay: bool) -> Vec<f32> {
    let opts = TrainOptions {
        total_steps: 800,
        seed: 11,
        eval_every: 400,
        eval_episodes: 1,
        ..TrainOptions::default()
    };
    let (agent, _) = kestrel_value::train(
        &config(frame_replay),
        LevelCorridor::new(),
        LevelCorridor::new(),
        &opts,
    )
    .unwrap();
    agent.q_network().flat_params()
}

#[test]
fn frame_replay_trains_exactly_as_the_f32_buffer_on_exact_levels() {
    let (a, b) = (train(true), train(false));
    assert_eq!(a.len(), b.len());
    assert!(a == b, "the two buffers trained different networks");
    // And the run moved the network at all (the test would pass for an agent that never
    // learns otherwise).
    let init = {
        let (agent, _) = kestrel_value::train(
            &config(true),
            LevelCorridor::new(),
            LevelCorridor::new(),
            &TrainOptions {
                total_steps: 1,
                seed: 11,
                eval_every: 0,
                eval_episodes: 1,
                ..TrainOptions::default()
            },
        )
        .unwrap();
        agent.q_network().flat_params()
    };
    assert!(init != a);
}
