"""Weights from Rust to torch: a policy trained by `kestrel train --run-dir` loads into a
`torch.nn.Sequential` (kestrel_gym.torch_policy) and flies the same episodes as the Rust
greedy policy of `kestrel eval` (same reset seeds: episode k is reset with seed + k).

Needs torch, safetensors and the CLI (the repo's release build or $KESTREL_BIN): the Rust
policy's episodes come from the Rust code path, `kestrel eval`'s per-episode CSV."""

import csv
import os
import subprocess

import numpy as np
import pytest

import kestrel_gym
from conftest import REPO_ROOT

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

EXE = os.environ.get("KESTREL_BIN", str(REPO_ROOT / "target" / "release" / "kestrel"))
needs_cli = pytest.mark.skipif(not os.access(EXE, os.X_OK), reason=f"no CLI build at {EXE}")

EVAL_SEED = 4242


def _kestrel(*args) -> str:
    return subprocess.run([EXE, *args], capture_output=True, text=True, check=True).stdout


def _train(tmp_path_factory, env, algo, steps, config_edit=None):
    run = tmp_path_factory.mktemp(f"{algo}-{env}")
    args = ["train", "--env", env, "--algo", algo, "--steps", str(steps), "--seed", "3",
            "--eval-every", str(steps), "--eval-episodes", "1", "--run-dir", str(run / "run")]
    if config_edit is not None:
        cfg = _kestrel("train", "--env", env, "--algo", algo, "--print-config")
        edited = config_edit(cfg)
        assert edited != cfg
        (run / "config.toml").write_text(edited)
        args += ["--config", str(run / "config.toml")]
    _kestrel(*args)
    return run / "run"


def _rust_episodes(run, episodes):
    out = run / "eval.csv.rust"
    _kestrel("eval", str(run), "--episodes", str(episodes), "--seed", str(EVAL_SEED),
             "--csv", str(out))
    with open(out) as f:
        return [(int(r["seed"]), float(r["return"]), int(r["length"])) for r in csv.DictReader(f)]


def _python_episodes(policy, seeds):
    env = kestrel_gym.make(policy.env)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        ret, length = 0.0, 0
        while True:
            obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
            ret += reward
            length += 1
            if terminated or truncated:
                break
        out.append((seed, ret, length))
    return out


CASES = {
    # name: (env, algo, steps, config edit, episodes)
    "dqn": ("cartpole", "dqn", 2000, None, 5),
    "ddqn-dueling": (
        "cartpole", "ddqn", 2000, lambda c: c.replace("dueling = false", "dueling = true"), 5),
    "td3": ("pendulum", "td3", 2500, None, 3),
    "sac": ("pendulum", "sac", 2500, None, 3),
    "ddpg": ("mountain-car-continuous", "ddpg", 1500, None, 2),
    # the corridor's multi-input CNN Q-network, 300 gradient steps (learning from step 100,
    # lr 1e-3): episodes of different lengths, one of them reaching the goal
    "dqn-corridor": (
        "corridor-static-small", "dqn", 400,
        lambda c: c.replace("learning_starts = 1000", "learning_starts = 100")
        .replace("lr = 0.0001", "lr = 0.001"), 4),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def trained(request, tmp_path_factory):
    if not os.access(EXE, os.X_OK):
        pytest.skip(f"no CLI build at {EXE}")
    env, algo, steps, edit, episodes = CASES[request.param]
    return request.param, _train(tmp_path_factory, env, algo, steps, edit), episodes


def test_torch_policy_flies_the_rust_policys_episodes(trained):
    case, run, episodes = trained
    policy = kestrel_gym.torch_policy(run)
    if policy.image is None:
        assert isinstance(policy.net, torch.nn.Sequential)
    else:
        assert policy.image == (1, 40, 40)
        for part in (policy.net.cnn, policy.net.vector, policy.net.head):
            assert isinstance(part, torch.nn.Sequential)
    assert policy.env == CASES[case][0] and policy.algo == CASES[case][1]
    last = [m for m in policy.net.modules() if isinstance(m, torch.nn.Linear)][-1]
    if case == "ddqn-dueling":  # [V | A] then the aggregation
        assert last.out_features == 3 and type(policy.net[-1]).__name__ == "DuelingAggregate"
    elif policy.kind == "q":
        assert last.out_features == policy.n_actions == (6 if policy.image else 2)
    rust = _rust_episodes(run, episodes)
    ours = _python_episodes(policy, [s for s, _, _ in rust])
    assert [s for s, _, _ in rust] == [EVAL_SEED + k for k in range(episodes)]
    for (seed, r_ret, r_len), (_, p_ret, p_len) in zip(rust, ours):
        assert p_len == r_len, (case, seed)
        assert p_ret == pytest.approx(r_ret, rel=1e-5, abs=1e-6), (case, seed)


def test_the_episodes_depend_on_the_weights(trained):
    """The comparison above can fail: with the last layer's weights perturbed, the
    episodes differ."""
    case, run, episodes = trained
    policy = kestrel_gym.torch_policy(run)
    last = [m for m in policy.net.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(-1.0)
        last.bias.mul_(-1.0)
    rust = _rust_episodes(run, episodes)
    ours = _python_episodes(policy, [s for s, _, _ in rust])
    assert [(r, n) for _, r, n in ours] != [(r, n) for _, r, n in rust]


def test_the_state_dict_is_the_checkpoints(trained):
    """The Sequential's state_dict holds the checkpoint's tensors under the same
    torch.nn.Sequential names (the checkpoint's prefix stripped)."""
    from safetensors.torch import load_file

    case, run, _ = trained
    policy = kestrel_gym.torch_policy(run)
    tensors = load_file(str(run / "checkpoint" / "agent.safetensors"))
    prefix = "q." if policy.kind == "q" else "actor"
    state = policy.net.state_dict()
    assert state
    for k, v in state.items():
        torch.testing.assert_close(v, tensors[prefix + k], rtol=0, atol=0)


def test_continuous_actions_are_within_bounds(trained):
    case, run, _ = trained
    policy = kestrel_gym.torch_policy(run)
    env = kestrel_gym.make(policy.env)
    obs, _ = env.reset(seed=0)
    a = policy.act(obs)
    assert env.action_space.contains(a if policy.kind != "q" else int(a))
    if policy.kind == "q":
        assert a == int(np.argmax(policy.q_values(obs)))
    else:
        np.testing.assert_array_equal(policy.low, env.action_space.low)
        np.testing.assert_array_equal(policy.high, env.action_space.high)


def test_not_a_run_dir_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="not a kestrel run directory"):
        kestrel_gym.torch_policy(tmp_path)


@pytest.mark.parametrize("trained", ["dqn-corridor"], indirect=True)
def test_corridor_policy_takes_tuple_dict_and_flat_obs(trained):
    _, run, _ = trained
    policy = kestrel_gym.torch_policy(run)
    (depth, state), _ = kestrel_gym.make(policy.env).reset(seed=5)
    q = policy.q_values((depth, state))
    assert q.shape == (6,)
    np.testing.assert_array_equal(policy.q_values({"depth": depth, "state": state}), q)
    np.testing.assert_array_equal(policy.q_values(np.concatenate([depth.ravel(), state])), q)
    with pytest.raises(ValueError, match="missing"):
        policy.act({"depth": depth})
    with pytest.raises(ValueError, match="2 parts"):
        policy.act((depth,))


@needs_cli
def test_ppo_run_is_refused(tmp_path):
    run = tmp_path / "run"
    _kestrel("train", "--env", "cartpole", "--algo", "ppo", "--steps", "256",
             "--eval-every", "256", "--eval-episodes", "1", "--run-dir", str(run))
    with pytest.raises(ValueError, match="is a ppo run"):
        kestrel_gym.torch_policy(run)


def test_a_wrong_observation_is_a_value_error(trained):
    _, run, _ = trained
    policy = kestrel_gym.torch_policy(run)
    with pytest.raises(ValueError, match="elements, expected"):
        policy.act(np.zeros(policy.obs_dim + 1, np.float32))
    with pytest.raises(ValueError, match="not finite"):
        policy.act(np.full(policy.obs_dim, np.nan, np.float32))
