"""Every registered env is a working gymnasium env with the Rust env's spaces."""

import os
import subprocess
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import kestrel_gym
from conftest import ALL_NAMES, REPO_ROOT


def test_registry_has_every_env():
    names = kestrel_gym.env_names()
    assert len(names) == 46 == len(set(names))
    descriptions = kestrel_gym.env_descriptions()
    assert set(descriptions) == set(names)
    for name in names:
        assert f"kestrel/{name}" in gymnasium.registry


def test_names_equal_the_cli_registry():
    """The CLI's `kestrel list` (the repo's release build, or $KESTREL_BIN) lists the same
    envs in the same order, with the same descriptions."""
    exe = os.environ.get("KESTREL_BIN", str(REPO_ROOT / "target" / "release" / "kestrel"))
    if not os.access(exe, os.X_OK):
        pytest.skip(f"no CLI build at {exe}")
    out = subprocess.run([exe, "list"], capture_output=True, text=True, check=True).stdout
    rows = [line for line in out.splitlines()[1:] if line.strip()]
    cli = [row.split()[0] for row in rows]
    assert cli == ALL_NAMES
    for row, name in zip(rows, cli):
        assert row.rstrip().endswith(kestrel_gym.env_descriptions()[name]), row


def test_check_env_passes(any_name):
    env = gymnasium.make(f"kestrel/{any_name}")
    with warnings.catch_warnings():
        # Unbounded Box observations draw a warning from the checker, not a failure.
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    env.close()


def test_check_env_passes_with_rendering():
    env = gymnasium.make("kestrel/corridor-dynamic-small", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)


@pytest.mark.parametrize(
    "name, gym_id",
    [("pendulum", "Pendulum-v1"), ("mountain-car-continuous", "MountainCarContinuous-v0")],
)
def test_classic_spaces_equal_gymnasium(name, gym_id):
    ours, ref = kestrel_gym.make(name), gymnasium.make(gym_id)
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space


def test_cartpole_spaces():
    ours, ref = kestrel_gym.make("cartpole"), gymnasium.make("CartPole-v1")
    assert ours.action_space == ref.action_space == gymnasium.spaces.Discrete(2)
    o, r = ours.observation_space, ref.observation_space
    assert o.dtype == r.dtype == np.float32 and o.shape == r.shape == (4,)
    # The bounded dimensions (x, theta) are equal; the velocities are unbounded in both,
    # as float32's largest value in Kestrel (gymnasium before 1.x) and inf in gymnasium now.
    np.testing.assert_array_equal(o.high[[0, 2]], r.high[[0, 2]])
    np.testing.assert_array_equal(o.low[[0, 2]], r.low[[0, 2]])
    big = np.finfo(np.float32).max
    assert np.all(o.high[[1, 3]] == big) and np.all(o.low[[1, 3]] == -big)


@pytest.mark.parametrize(
    "name, image, vector, action",
    [
        ("corridor-static", (1, 150, 150), 69, gymnasium.spaces.Discrete(6)),
        ("corridor-static-continuous", (1, 150, 150), 9, None),
        ("corridor-dynamic", (3, 150, 150), 69, gymnasium.spaces.Discrete(6)),
        ("corridor-dynamic-shuffled-small", (3, 40, 40), 69, gymnasium.spaces.Discrete(6)),
        ("corridor-static-continuous-small", (1, 40, 40), 9, None),
    ],
)
def test_corridor_spaces_are_image_vector_tuples(name, image, vector, action):
    env = kestrel_gym.KestrelEnv(name)
    space = env.observation_space
    assert isinstance(space, gymnasium.spaces.Tuple) and len(space.spaces) == 2
    img, vec = space.spaces
    assert img.shape == image and img.dtype == np.float32
    assert np.all(img.low == 0.0) and np.all(img.high == 1.0)
    assert vec.shape == (vector,) and vec.dtype == np.float32
    # velocity first, in [-1, 1] m/s
    np.testing.assert_array_equal(vec.low[:3], -1.0)
    np.testing.assert_array_equal(vec.high[:3], 1.0)
    if action is None:
        assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
    else:
        assert env.action_space == action


@pytest.mark.parametrize(
    "name, obs_dim, action",
    [
        ("quad-target", 36, gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)),
        ("quad-target-hover-rates-explore-linear-r10", 150, gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)),
        ("channel", 24, gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)),
        ("tracking", 17, gymnasium.spaces.Discrete(4)),
        ("tracking-continuous", 17, gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)),
        ("di-s4", 12, gymnasium.spaces.Discrete(6)),
        ("di2d-s2-cont", 6, gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)),
    ],
)
def test_box_spaces(name, obs_dim, action):
    env = kestrel_gym.KestrelEnv(name)
    assert env.observation_space.shape == (obs_dim,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space == action


def test_observations_and_infos_have_python_types():
    env = kestrel_gym.make("corridor-static-small")
    obs, info = env.reset(seed=1)
    assert isinstance(obs, tuple) and obs[0].dtype == np.float32 and obs[1].dtype == np.float32
    assert info["success"] is False and info["collision"] is False
    assert isinstance(info["level"], float) and isinstance(info["progress"], float)
    obs, reward, terminated, truncated, info = env.step(0)
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert info["steps"] == 1.0
    di = kestrel_gym.make("di-s1")
    di.reset(seed=0)
    _, _, _, _, info = di.step(0)
    for value in info.values():
        assert type(value) in (float, bool)


def test_render_is_the_newest_depth_frame():
    env = kestrel_gym.make("corridor-dynamic-small", render_mode="rgb_array")
    obs, _ = env.reset(seed=3)
    for _ in range(3):
        obs, *_ = env.step(0)
    frame = env.render()
    assert frame.shape == (40, 40, 3) and frame.dtype == np.uint8
    expected = np.clip(np.rint(obs[0][2] * 255.0), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(frame[:, :, 0], expected)
    np.testing.assert_array_equal(frame[:, :, 0], frame[:, :, 2])
    # A corridor view has both near obstacles and the far range in it.
    assert frame.min() < 128 < frame.max()
    # One frame per 0.5 s agent step.
    assert env.unwrapped.metadata["render_fps"] == 2.0


def test_render_without_a_renderer_returns_none():
    env = kestrel_gym.KestrelEnv("pendulum", render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render() is None
    assert env.metadata["render_modes"] == []
    assert kestrel_gym.KestrelEnv("corridor-static-small").render() is None
    with pytest.raises(ValueError, match="render_mode"):
        kestrel_gym.KestrelEnv("pendulum", render_mode="human")
