"""Kestrel's classic-control envs equal gymnasium's own, step by step.

Both envs are put in the same state (gymnasium's ``env.unwrapped.state``, Kestrel's
``set_state``), then take the same random actions; observations, rewards, terminations
and truncations (gymnasium's registered TimeLimit against Kestrel's) must agree.

Free-running comparisons hold for whole random episodes. Long ones drift apart by the
last bit of a cos or sin (NumPy's float64 cos/sin and Rust's libm differ by an ulp now and
then, and the dynamics amplify it), so those are compared with ``resync``: gymnasium's
state is set to Kestrel's before every step, and each single step must agree.
"""

import gymnasium
import numpy as np
import pytest

import kestrel_gym

# Observations are float32 in both; both compute in float64 (float32 for the mountain car)
# the same way, so they agree to the last bit but for libm differences in cos / sin.
OBS_ATOL = 1e-6
# Pendulum's torque cost: gymnasium squares the float32 torque with NumPy's ``u**2``,
# which can differ from Kestrel's ``u * u`` in the last float32 bit (about 1e-11 of reward).
REWARD_ATOL = 1e-9


def run_pair(name, gym_id, state, actions, gym_state=None, resync=False):
    """Steps both envs from ``state`` with ``actions`` until either ends; returns the
    number of steps taken and whether the episode ended. ``resync``: copy Kestrel's state
    into gymnasium's before each step."""
    ours = kestrel_gym.make(name)
    ref = gymnasium.make(gym_id)
    ours.reset(seed=0)
    ref.reset(seed=0)
    ours.unwrapped.set_state(state)
    ref.unwrapped.state = np.array(state if gym_state is None else gym_state)
    np.testing.assert_array_equal(ours.unwrapped.get_state(), np.asarray(state, dtype=np.float64))
    dtype = np.asarray(ref.unwrapped.state).dtype
    for t, a in enumerate(actions):
        if resync:
            ref.unwrapped.state = ours.unwrapped.get_state().astype(dtype)
        o1, r1, te1, tr1, _ = ours.step(a)
        o2, r2, te2, tr2, _ = ref.step(a)
        assert o1.dtype == o2.dtype == np.float32
        np.testing.assert_allclose(o1, o2, rtol=0, atol=OBS_ATOL, err_msg=f"{name} step {t}")
        assert abs(r1 - float(r2)) <= REWARD_ATOL, (name, t, r1, r2)
        assert (te1, tr1) == (bool(te2), bool(tr2)), (name, t)
        if te1 or tr1:
            return t + 1, True
    return len(actions), False


@pytest.mark.parametrize("episode", range(8))
def test_pendulum_equals_gymnasium(episode):
    rng = np.random.default_rng(100 + episode)
    state = [rng.uniform(-np.pi, np.pi), rng.uniform(-8.0, 8.0)]
    # Torques beyond [-2, 2] are clipped by both.
    actions = rng.uniform(-3.0, 3.0, size=(200, 1)).astype(np.float32)
    steps, ended = run_pair("pendulum", "Pendulum-v1", state, actions)
    # Pendulum never terminates; both truncate at 200 steps.
    assert (steps, ended) == (200, True)


@pytest.mark.parametrize("episode", range(8))
def test_cartpole_equals_gymnasium(episode):
    rng = np.random.default_rng(200 + episode)
    state = list(rng.uniform(-0.2, 0.2, size=4))
    actions = [int(a) for a in rng.integers(0, 2, size=500)]
    steps, ended = run_pair("cartpole", "CartPole-v1", state, actions)
    # Random pushes drop the pole long before the 500-step limit.
    assert ended and steps < 500


def test_cartpole_runs_to_the_time_limit_equally():
    # Pushing against the pole's lean keeps it up for all 500 steps in both envs.
    ours, ref = kestrel_gym.make("cartpole"), gymnasium.make("CartPole-v1")
    ours.reset(seed=0)
    ref.reset(seed=0)
    ours.unwrapped.set_state([0.0, 0.0, 0.01, 0.0])
    ref.unwrapped.state = np.array([0.0, 0.0, 0.01, 0.0])
    obs = np.array([0.0, 0.0, 0.01, 0.0], dtype=np.float32)
    for t in range(500):
        a = int(obs[2] + 0.3 * obs[3] > 0)
        ref.unwrapped.state = ours.unwrapped.get_state()
        o1, r1, te1, tr1, _ = ours.step(a)
        o2, r2, te2, tr2, _ = ref.step(a)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=OBS_ATOL)
        assert (r1, te1, tr1) == (float(r2), te2, tr2)
        obs = o1
    assert tr1 and not te1


@pytest.mark.parametrize("episode", range(6))
def test_mountain_car_equals_gymnasium(episode):
    rng = np.random.default_rng(300 + episode)
    # The state is float32 in both after a step; start from a float32 state.
    state = np.array([rng.uniform(-1.2, 0.5), rng.uniform(-0.07, 0.07)], dtype=np.float32)
    actions = rng.uniform(-1.0, 1.0, size=(999, 1)).astype(np.float32)
    run_pair("mountain-car-continuous", "MountainCarContinuous-v0", state.astype(np.float64), actions, state)


@pytest.mark.parametrize("episode", range(4))
def test_mountain_car_clips_like_gymnasium(episode):
    # Forces beyond [-1, 1] are clipped by both; gymnasium then adds the clipped force's
    # term in float64 and Kestrel in float32, which may differ in the last float32 bit of
    # the velocity: compared step by step.
    rng = np.random.default_rng(400 + episode)
    state = np.array([rng.uniform(-1.2, 0.5), rng.uniform(-0.07, 0.07)], dtype=np.float32)
    actions = rng.uniform(-2.0, 2.0, size=(999, 1)).astype(np.float32)
    run_pair(
        "mountain-car-continuous", "MountainCarContinuous-v0", state.astype(np.float64), actions, state,
        resync=True,
    )


def test_mountain_car_reaches_the_goal_equally():
    state = np.array([0.40, 0.04], dtype=np.float32)
    actions = np.ones((50, 1), dtype=np.float32)
    steps, ended = run_pair(
        "mountain-car-continuous", "MountainCarContinuous-v0", state.astype(np.float64), actions, state
    )
    assert ended and steps < 50


def test_mountain_car_truncates_at_999_equally():
    state = np.array([-0.5, 0.0], dtype=np.float32)
    actions = np.zeros((1000, 1), dtype=np.float32)
    steps, ended = run_pair(
        "mountain-car-continuous", "MountainCarContinuous-v0", state.astype(np.float64), actions, state
    )
    assert (steps, ended) == (999, True)
