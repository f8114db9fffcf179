"""``obs_dict=True``: the image + vector envs with Dict observations (for Stable-Baselines3),
the same arrays as the default Tuple ones."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import kestrel_gym

TUPLE_NAMES = [
    n
    for n in kestrel_gym.env_names()
    if isinstance(kestrel_gym.KestrelEnv(n).observation_space, spaces.Tuple)
]


def test_every_tuple_env_is_a_corridor():
    assert len(TUPLE_NAMES) == 12
    assert all(n.startswith("corridor-") for n in TUPLE_NAMES)


@pytest.mark.parametrize("name", ["corridor-static", "corridor-dynamic-small"])
def test_dict_space_is_the_tuple_space(name):
    t = kestrel_gym.make(name).observation_space
    d = kestrel_gym.make(name, obs_dict=True).observation_space
    assert isinstance(d, spaces.Dict)
    assert list(d.spaces) == ["depth", "state"] == list(kestrel_gym.DICT_KEYS)
    assert d["depth"] == t[0] and len(d["depth"].shape) == 3
    assert d["state"] == t[1] and len(d["state"].shape) == 1


@pytest.mark.parametrize("name", ["corridor-static-small", "corridor-static-continuous-small"])
def test_dict_obs_equal_tuple_obs(name):
    a = kestrel_gym.make(name)
    b = gymnasium.make(f"kestrel/{name}", obs_dict=True)
    (depth, state), _ = a.reset(seed=3)
    obs, _ = b.reset(seed=3)
    assert set(obs) == {"depth", "state"}
    np.testing.assert_array_equal(obs["depth"], depth)
    np.testing.assert_array_equal(obs["state"], state)
    # the two parts are views of one array, not copies
    assert obs["depth"].base is not None and obs["depth"].base is obs["state"].base
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = a.action_space.sample() if a.action_space.shape else int(rng.integers(a.action_space.n))
        (depth, state), r1, t1, u1, _ = a.step(act)
        obs, r2, t2, u2, _ = b.step(act)
        assert obs in b.observation_space
        np.testing.assert_array_equal(obs["depth"], depth)
        np.testing.assert_array_equal(obs["state"], state)
        assert (r1, t1, u1) == (r2, t2, u2)
        if t1 or u1:
            a.reset(seed=4)
            b.reset(seed=4)


@pytest.mark.parametrize("name", ["corridor-static", "corridor-dynamic-small"])
def test_check_env_passes_with_dict_obs(name):
    env = gymnasium.make(f"kestrel/{name}", obs_dict=True, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape[2] == 3 and frame.dtype == np.uint8


def test_obs_dict_on_an_env_without_image_is_a_value_error():
    with pytest.raises(ValueError, match="obs_dict=True applies to the image"):
        kestrel_gym.make("cartpole", obs_dict=True)
    with pytest.raises(ValueError, match="obs_dict=True applies to the image"):
        kestrel_gym.make_vec("pendulum", 2, obs_dict=True)


def test_obs_dict_must_be_a_bool():
    with pytest.raises(ValueError, match="obs_dict must be True or False"):
        kestrel_gym.make("corridor-static-small", obs_dict="yes")
    with pytest.raises(ValueError, match="obs_dict must be True or False"):
        kestrel_gym.make_vec("corridor-static-small", 2, obs_dict=1)


def test_vec_dict_obs_equal_tuple_obs():
    a = kestrel_gym.make_vec("corridor-static-small", 3)
    b = kestrel_gym.make_vec("corridor-static-small", 3, obs_dict=True)
    assert isinstance(b.single_observation_space, spaces.Dict)
    assert b.observation_space["depth"].shape == (3, 1, 40, 40)
    (depth, state), _ = a.reset(seed=9)
    obs, _ = b.reset(seed=9)
    assert obs in b.observation_space
    np.testing.assert_array_equal(obs["depth"], depth)
    np.testing.assert_array_equal(obs["state"], state)
    for k in range(40):
        acts = np.array([k % 3, 1, 2])
        (depth, state), r1, t1, u1, _ = a.step(acts)
        obs, r2, t2, u2, _ = b.step(acts)
        np.testing.assert_array_equal(obs["depth"], depth)
        np.testing.assert_array_equal(obs["state"], state)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(t1 | u1, t2 | u2)


def test_gymnasium_make_vec_passes_obs_dict():
    v = gymnasium.make_vec(
        "kestrel/corridor-static-small",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        obs_dict=True,
    )
    obs, _ = v.reset(seed=0)
    assert obs["depth"].shape == (2, 1, 40, 40) and obs["state"].shape == (2, 69)
