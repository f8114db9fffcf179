"""Python-side env steps per second: kestrel_gym (one env, and make_vec) beside gymnasium's
own Pendulum-v1 / CartPole-v1 and the Rust figure (`kestrel bench-env`), in one run.

    python crates/python/bench/steps_per_second.py [--seconds 2] [--n 16] [--kestrel BIN]

Random actions, drawn before the timed loop (their sampling is not timed); each episode's end
resets the env (vector envs: their own autoreset). One vector step counts as n env steps.
Prints a markdown table. BIN defaults to $KESTREL_BIN, else target/release/kestrel.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import re
import subprocess
import time

import gymnasium
import numpy as np

import kestrel_gym

ROOT = pathlib.Path(__file__).resolve().parents[3]


def _actions(space, count, rng):
    if isinstance(space, gymnasium.spaces.Discrete):
        return [int(a) for a in rng.integers(0, space.n, size=count)]
    low, high = space.low, space.high
    return list(rng.uniform(low, high, size=(count,) + space.shape).astype(np.float32))


def single(env, seconds: float) -> float:
    """Steps per second of one env (gymnasium API, reset at each episode's end)."""
    rng = np.random.default_rng(0)
    acts = _actions(env.action_space, 4096, rng)
    env.reset(seed=0)
    steps, t0 = 0, time.perf_counter()
    deadline = t0 + seconds
    while True:
        for a in acts:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        steps += len(acts)
        if time.perf_counter() >= deadline:
            break
    return steps / (time.perf_counter() - t0)


def vector(env, seconds: float) -> float:
    """Env steps per second of a vector env (num_envs per call, autoreset)."""
    rng = np.random.default_rng(0)
    n = env.num_envs
    batches = [np.asarray(_actions(env.single_action_space, n, rng)) for _ in range(256)]
    env.reset(seed=0)
    calls, t0 = 0, time.perf_counter()
    deadline = t0 + seconds
    while True:
        for a in batches:
            env.step(a)
        calls += len(batches)
        if time.perf_counter() >= deadline:
            break
    return calls * n / (time.perf_counter() - t0)


def rust(bin_path: str, name: str) -> float | None:
    if not os.access(bin_path, os.X_OK):
        return None
    out = subprocess.run(
        [bin_path, "bench-env", name, "--steps", "20000000"],
        capture_output=True, text=True, check=True,
    ).stdout
    m = re.search(r"= ([0-9.]+) steps/s", out)
    return float(m.group(1)) if m else None


def fmt(rate: float | None) -> str:
    if rate is None:
        return "—"
    if rate >= 1e6:
        return f"{rate / 1e6:.2f} M/s"
    return f"{rate / 1e3:.1f} k/s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    ap.add_argument("--n", type=int, default=16, help="copies in the vector envs")
    ap.add_argument(
        "--kestrel",
        default=os.environ.get("KESTREL_BIN", str(ROOT / "target" / "release" / "kestrel")),
        help="the kestrel CLI, for its bench-env figure",
    )
    args = ap.parse_args()
    s, n = args.seconds, args.n
    load = os.getloadavg()[0]
    pairs = [("pendulum", "Pendulum-v1"), ("cartpole", "CartPole-v1")]
    rows = []
    for ours, theirs in pairs:
        r = {
            "env": f"`{ours}` / `{theirs}`",
            "rust": rust(args.kestrel, ours),
            "k1": single(kestrel_gym.make(ours), s),
            "k1raw": single(kestrel_gym.KestrelEnv(ours), s),
            "kn": vector(kestrel_gym.make_vec(ours, n), s),
            "knp": vector(kestrel_gym.make_vec(ours, n, parallel=True), s),
            "g1": single(gymnasium.make(theirs), s),
            "gn": vector(gymnasium.make_vec(theirs, n, vectorization_mode="sync"), s),
        }
        try:
            r["gvec"] = vector(
                gymnasium.make_vec(theirs, n, vectorization_mode="vector_entry_point"), s
            )
        except Exception:  # no NumPy-vectorized implementation of this env
            r["gvec"] = None
        rows.append(r)

    print(
        f"gymnasium {gymnasium.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}; {s:g} s per figure, n = {n}; "
        f"load average at the start {load:.1f}, at the end {os.getloadavg()[0]:.1f}\n"
    )
    print(
        f"| env (kestrel / gymnasium) | Rust `kestrel bench-env` | kestrel_gym `make` | "
        f"`KestrelEnv` (no wrappers) | `make_vec` n={n} | `make_vec` n={n} parallel | "
        f"gymnasium `make` | gymnasium sync n={n} | gymnasium vector_entry_point n={n} |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cells = [r["rust"], r["k1"], r["k1raw"], r["kn"], r["knp"], r["g1"], r["gn"], r["gvec"]]
        print(f"| {r['env']} | " + " | ".join(fmt(c) for c in cells) + " |")


if __name__ == "__main__":
    main()
