"""Anchor for the `env_step` bench: gymnasium classic-control steps per second with
random actions drawn up front, resetting at the end of each episode (1 thread)."""
import time

import gymnasium as gym
import numpy as np

for name in ["Pendulum-v1", "CartPole-v1", "MountainCarContinuous-v0"]:
    env = gym.make(name)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1024)]
    n = 100_000
    t = time.perf_counter()
    for i in range(n):
        _, _, term, trunc, _ = env.step(actions[i & 1023])
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t
    print(f"gymnasium {name}: {n / dt:,.0f} steps/s")
