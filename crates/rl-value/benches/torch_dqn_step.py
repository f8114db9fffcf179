"""PyTorch anchor for benches/dqn_step.rs: one Double-DQN gradient step.

1. MLP 9 -> 4 x 512 (ReLU) -> 6, batch 64, IS-weighted Huber loss, grad clip 10, Adam
   (the PER sum-tree sampling of the Rust bench is replaced by a uniform index draw and
   given weights: the anchor measures the network step only).
2. Multi-input net: Nature CNN on 1 x 150 x 150 (+ linear 9 -> 16 + ReLU), concat,
   linear -> 6, batch 32; then batch 64 (the corridor's step) on one thread and on two
   (torch.set_num_threads(2)), beside `cnn/ddqn_step_multi_input_cnn_150_b64_frames` and its
   `_2threads` twin (ours samples a `FrameReplay` of u8 frames, this a float tensor).

Single-threaded (torch.set_num_threads(1)), as the Rust bench, except the last line. Prints mean time per step.
Run: /work/main/.venv-anchors/bin/python crates/rl-value/benches/torch_dqn_step.py
"""
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

torch.set_num_threads(1)
torch.manual_seed(0)


def mlp():
    layers, d = [], 9
    for _ in range(4):
        layers += [nn.Linear(d, 512), nn.ReLU()]
        d = 512
    layers.append(nn.Linear(d, 6))
    return nn.Sequential(*layers)


class Multi(nn.Module):
    def __init__(self):
        super().__init__()
        self.cnn = nn.Sequential(
            nn.Conv2d(1, 32, 8, 4), nn.ReLU(), nn.Conv2d(32, 64, 4, 2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, 1), nn.ReLU(), nn.Flatten(), nn.Linear(64 * 15 * 15, 256), nn.ReLU())
        self.vector = nn.Sequential(nn.Linear(9, 16), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(256 + 16, 6))

    def forward(self, x):
        img, vec = x
        return self.head(torch.cat([self.cnn(img), self.vector(vec)], dim=1))


def ddqn_step(q, tgt, opt, obs, act, rew, nxt, disc, w):
    with torch.no_grad():
        a_star = q(nxt).argmax(dim=1, keepdim=True)
        y = rew + disc * tgt(nxt).gather(1, a_star).squeeze(1)
    q_sa = q(obs).gather(1, act.unsqueeze(1)).squeeze(1)
    loss = (w * F.huber_loss(q_sa, y, reduction="none")).mean()
    opt.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(q.parameters(), 10.0)
    opt.step()
    return (q_sa - y).detach().abs()


def bench(name, q, tgt, data, batch, reps):
    opt = torch.optim.Adam(q.parameters(), lr=1e-4)
    n = 20_000 if name.startswith("mlp") else 2_000

    def sample():
        idx = torch.randint(0, n, (batch,))
        obs = tuple(d[idx] for d in data) if isinstance(data, tuple) else data[idx]
        nxt = tuple(d[(idx + 1) % n] for d in data) if isinstance(data, tuple) else data[(idx + 1) % n]
        return obs, torch.randint(0, 6, (batch,)), torch.rand(batch), nxt, torch.full((batch,), 0.99), torch.rand(batch)

    for _ in range(5):
        ddqn_step(q, tgt, opt, *sample())
    t = time.perf_counter()
    for _ in range(reps):
        ddqn_step(q, tgt, opt, *sample())
    dt = (time.perf_counter() - t) / reps
    print(f"torch {name}: {dt * 1e6:.1f} us/step")


q, tgt = mlp(), mlp()
bench("mlp4x512_b64", q, tgt, torch.rand(20_000, 9), 64, 300)
q, tgt = Multi(), Multi()
bench("multi_input_cnn_150_b32", q, tgt, (torch.rand(2_000, 1, 150, 150), torch.rand(2_000, 9)), 32, 10)
data = (torch.rand(2_000, 1, 150, 150), torch.rand(2_000, 9))
q, tgt = Multi(), Multi()
bench("multi_input_cnn_150_b64", q, tgt, data, 64, 10)
torch.set_num_threads(2)
q, tgt = Multi(), Multi()
bench("multi_input_cnn_150_b64_2threads", q, tgt, data, 64, 10)
