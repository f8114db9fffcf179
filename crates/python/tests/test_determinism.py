"""Seeds, and the vector env: same seed, same trajectory; make_vec's env i equals a single
env with the same seeds; next-step autoreset as gymnasium defines it."""

import time

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

import kestrel_gym
from conftest import FAST_NAMES


def flat(obs):
    if isinstance(obs, tuple):
        return np.concatenate([np.asarray(o).reshape(-1) for o in obs])
    return np.asarray(obs).reshape(-1)


def trajectory(env, seed, steps, action_seed):
    """Observations, rewards and flags of ``steps`` steps from ``reset(seed=seed)``, with
    random actions, resetting with ``seed=None`` at episode ends."""
    env.action_space.seed(action_seed)
    obs, _ = env.reset(seed=seed)
    out = [flat(obs)]
    for _ in range(steps):
        obs, r, te, tr, _ = env.step(env.action_space.sample())
        out.append(np.concatenate([flat(obs), [r, te, tr]]))
        if te or tr:
            obs, _ = env.reset()
            out.append(flat(obs))
    return out


@pytest.mark.parametrize("name", FAST_NAMES)
def test_same_seed_same_trajectory(name):
    a = trajectory(kestrel_gym.make(name), 7, 60, 0)
    b = trajectory(kestrel_gym.make(name), 7, 60, 0)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("name", ["pendulum", "cartpole", "quad-target-hover-rates-explore", "di-s2", "corridor-dynamic-small", "tracking"])
def test_different_seeds_differ_and_reset_after_seed_is_reproducible(name):
    env = kestrel_gym.make(name)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not np.array_equal(flat(o1), flat(o2))
    env.reset(seed=5)
    n1, _ = env.reset()
    env.reset(seed=5)
    n2, _ = env.reset()
    np.testing.assert_array_equal(flat(n1), flat(n2))
    # reset() draws a new seed: not the seeded start again.
    s5, _ = env.reset(seed=5)
    assert not np.array_equal(flat(s5), flat(n1))


def run_ours(name, n, seed, actions, parallel=False):
    v = kestrel_gym.make_vec(name, n, parallel=parallel)
    obs, infos = v.reset(seed=seed)
    out = [(flat_batch(obs), None)]
    for a in actions:
        obs, r, te, tr, info = v.step(a)
        out.append((flat_batch(obs), (r, te, tr, info)))
    return v, out


def flat_batch(obs):
    if isinstance(obs, tuple):
        n = obs[0].shape[0]
        return np.concatenate([o.reshape(n, -1) for o in obs], axis=1)
    return obs.reshape(obs.shape[0], -1)


def random_actions(space, steps, seed):
    space.seed(seed)
    return [space.sample() for _ in range(steps)]


@pytest.mark.parametrize(
    "name, n, steps",
    [("cartpole", 4, 300), ("pendulum", 3, 450), ("di2d-s2", 3, 300), ("corridor-static-small", 2, 40)],
)
def test_vector_env_equals_gymnasium_sync_vector_env(name, n, steps):
    """gymnasium's own SyncVectorEnv (NEXT_STEP autoreset) over single KestrelEnvs is the
    reference: every obs, reward, flag and info of every step must be equal."""
    mode = gymnasium.vector.AutoresetMode.NEXT_STEP
    ref = SyncVectorEnv([lambda: kestrel_gym.KestrelEnv(name) for _ in range(n)], autoreset_mode=mode)
    ours = kestrel_gym.make_vec(name, n)
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.single_action_space == ref.single_action_space
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    assert ours.metadata["autoreset_mode"] == mode
    o1, i1 = ours.reset(seed=11)
    o2, i2 = ref.reset(seed=11)
    np.testing.assert_array_equal(flat_batch(o1), flat_batch(o2))
    ends = 0
    for t, a in enumerate(random_actions(ours.action_space, steps, 3)):
        o1, r1, te1, tr1, i1 = ours.step(a)
        o2, r2, te2, tr2, i2 = ref.step(a)
        np.testing.assert_array_equal(flat_batch(o1), flat_batch(o2), err_msg=f"step {t}")
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
        assert set(i1) == set(i2), (i1, i2)
        for k in i1:
            np.testing.assert_array_equal(i1[k], i2[k], err_msg=k)
        ends += int(np.sum(te1 | tr1))
        assert o1 in ours.observation_space
    if name != "corridor-static-small":
        assert ends >= n  # the autoreset path was exercised


def test_vector_env_sub_env_equals_single_env():
    n, seed = 3, 20
    v = kestrel_gym.make_vec("cartpole", n)
    singles = [kestrel_gym.KestrelEnv("cartpole") for _ in range(n)]
    obs, _ = v.reset(seed=seed)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=seed + i)
        np.testing.assert_array_equal(obs[i], o)
    done = [False] * n
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(200):
        a = rng.integers(0, 2, size=n)
        obs, r, te, tr, _ = v.step(a)
        for i, e in enumerate(singles):
            if done[i]:
                o, _ = e.reset()
                resets += 1
                assert (r[i], te[i], tr[i]) == (0.0, False, False)
                done[i] = False
            else:
                o, ri, tei, tri, _ = e.step(int(a[i]))
                assert (r[i], te[i], tr[i]) == (ri, tei, tri)
                done[i] = tei or tri
            np.testing.assert_array_equal(obs[i], o)
    assert resets >= n


def test_autoreset_step_ignores_the_action_and_returns_the_reset():
    v = kestrel_gym.make_vec("mountain-car-continuous", 2)
    v.reset(seed=0)
    # Zero force never reaches the goal: both truncate at step 999 together.
    for t in range(999):
        obs, r, te, tr, info = v.step(np.zeros((2, 1), dtype=np.float32))
    assert list(tr) == [True, True] and list(te) == [False, False]
    # The next step resets; even a NaN action is ignored for a resetting env.
    obs, r, te, tr, info = v.step(np.full((2, 1), np.nan, dtype=np.float32))
    assert list(r) == [0.0, 0.0] and not te.any() and not tr.any()
    # MountainCarContinuous starts at rest, at a position in [-0.6, -0.4].
    assert np.all(obs[:, 1] == 0.0) and np.all((-0.6 <= obs[:, 0]) & (obs[:, 0] <= -0.4))
    # Then it steps again, and now a NaN is refused.
    with pytest.raises(ValueError):
        v.step(np.full((2, 1), np.nan, dtype=np.float32))
    obs, r, te, tr, info = v.step(np.ones((2, 1), dtype=np.float32))
    assert np.all(r == pytest.approx(-0.1))


@pytest.mark.parametrize("name", ["cartpole", "corridor-dynamic-small", "channel"])
def test_parallel_equals_sequential(name):
    v = kestrel_gym.make_vec(name, 3)
    actions = random_actions(v.action_space, 60, 5)
    _, seq = run_ours(name, 3, 9, actions, parallel=False)
    _, par = run_ours(name, 3, 9, actions, parallel=True)
    for (o1, s1), (o2, s2) in zip(seq, par):
        np.testing.assert_array_equal(o1, o2)
        if s1 is not None:
            for x, y in zip(s1[:3], s2[:3]):
                np.testing.assert_array_equal(x, y)


def test_vector_outputs_are_batched_arrays():
    v = kestrel_gym.make_vec("corridor-static-small", 3)
    obs, info = v.reset(seed=0)
    img, vec = obs
    assert img.shape == (3, 1, 40, 40) and vec.shape == (3, 69)
    # Both parts are views into one batch allocation.
    def root(a):
        while isinstance(a, np.ndarray) and a.base is not None:
            a = a.base
        return a

    assert root(img) is root(vec) and not isinstance(root(img), np.ndarray)
    obs, r, te, tr, info = v.step(np.array([0, 1, 5]))
    assert r.dtype == np.float64 and r.shape == (3,)
    assert te.dtype == np.bool_ and tr.dtype == np.bool_
    assert info["success"].dtype == np.bool_ and info["_success"].all()
    assert info["level"].dtype == np.float64
    assert obs in v.observation_space


def test_gymnasium_make_vec_uses_the_rust_vector_env():
    v = gymnasium.make_vec("kestrel/cartpole", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(v.unwrapped, kestrel_gym.KestrelVecEnv)
    obs, _ = v.reset(seed=0)
    assert obs.shape == (3, 4)


def test_vector_step_releases_the_gil():
    """While one thread is inside a long Rust step (64 envs with a 150 x 150 depth camera),
    another thread keeps running Python code: the step holds no GIL."""
    import sys
    import threading

    v = kestrel_gym.make_vec("corridor-static", 64)
    v.reset(seed=0)
    actions = np.full(64, 5, dtype=np.int64)  # hover: no episode ends in three steps
    durations = []
    started = threading.Event()

    def stepper():
        started.wait()
        for _ in range(3):
            t = time.perf_counter()
            v.step(actions)
            durations.append(time.perf_counter() - t)

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.001)
    try:
        thread = threading.Thread(target=stepper)
        thread.start()
        stamps = []
        started.set()
        while thread.is_alive():
            stamps.append(time.perf_counter())
        thread.join()
    finally:
        sys.setswitchinterval(old)
    gap = float(np.max(np.diff(stamps)))
    # Were the GIL held for a whole step, this loop would stall for a whole step at least
    # once; released, it waits only for the GIL switches between steps.
    assert gap < 0.5 * min(durations), (gap, durations)
