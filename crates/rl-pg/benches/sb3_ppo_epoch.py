"""Anchor for benches/ppo_epoch.rs: SB3 PPO, one epoch (n_epochs=1) of minibatch-64 updates over a
2048-step Pendulum-v1 rollout with the default 64-64 tanh MlpPolicy, 1 CPU thread.
Usage: python sb3_ppo_epoch.py [REPEATS]. Prints the median time of one `model.train()` call."""
import sys, time, statistics, torch
from stable_baselines3 import PPO

torch.set_num_threads(1)
reps = int(sys.argv[1]) if len(sys.argv) > 1 else 20
model = PPO("MlpPolicy", "Pendulum-v1", n_steps=2048, batch_size=64, n_epochs=1, seed=0, device="cpu")
model.learn(total_timesteps=2048)  # fills the rollout buffer and runs one update (warm-up)
times = []
for _ in range(reps):
    t = time.perf_counter()
    model.train()
    times.append(time.perf_counter() - t)
print(f"sb3 ppo one epoch over 2048 steps (batch 64, 64-64): median {statistics.median(times)*1e3:.2f} ms over {reps}")
