"""Bad input raises ValueError with a clear message, never a panic or a crash."""

import gymnasium
import numpy as np
import pytest

import kestrel_gym


@pytest.fixture
def pendulum():
    env = kestrel_gym.KestrelEnv("pendulum")
    env.reset(seed=0)
    return env


@pytest.fixture
def cartpole():
    env = kestrel_gym.KestrelEnv("cartpole")
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(2, dtype=np.float32), r"shape \(2,\), expected \(1,\)"),
        (np.zeros((1, 1), dtype=np.float32), r"shape \(1, 1\), expected \(1,\)"),
        (np.float32(0.5), r"shape \(\), expected \(1,\)"),
        ([], r"shape \(0,\)"),
        (np.array([np.nan], dtype=np.float32), "not finite"),
        (np.array([np.inf]), "not finite"),
        (["a"], "numeric"),
        (None, "numeric|shape"),
    ],
)
def test_bad_box_actions(pendulum, action, message):
    state = pendulum.get_state()
    with pytest.raises(ValueError, match=message):
        pendulum.step(action)
    # Nothing moved.
    np.testing.assert_array_equal(pendulum.get_state(), state)
    pendulum.step(np.array([0.0], dtype=np.float32))


@pytest.mark.parametrize(
    "action, message",
    [
        (2, "out of range 0..2"),
        (-1, "out of range 0..2"),
        (2**70, "out of range"),
        (1.0, "integer"),
        (0.5, "integer"),
        ("1", "integer"),
        (True, "integer"),
        (np.array([0, 1]), "scalar"),
        (np.array(1.0), "integer"),
    ],
)
def test_bad_discrete_actions(cartpole, action, message):
    with pytest.raises(ValueError, match=message):
        cartpole.step(action)
    cartpole.step(np.int64(1))
    cartpole.step(np.array(0))


def test_the_rust_core_refuses_bad_actions_too():
    """The core checks what the Python layer checks, should it be called directly."""
    core = kestrel_gym._core._RustEnv("pendulum")
    core.reset(0)
    with pytest.raises(ValueError, match="length 2, expected 1"):
        core.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="not finite"):
        core.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match="float32"):
        core.step(np.zeros(1, dtype=np.float64))
    cp = kestrel_gym._core._RustEnv("cartpole")
    cp.reset(0)
    with pytest.raises(ValueError, match="out of range 0..2"):
        cp.step(7)
    with pytest.raises(ValueError, match="out of range 0..2"):
        cp.step(-3)
    with pytest.raises(ValueError, match="integer"):
        cp.step("x")


def test_step_after_the_end_needs_a_reset():
    env = kestrel_gym.KestrelEnv("cartpole")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    while True:
        _, _, te, tr, _ = env.step(0)
        if te or tr:
            break
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset()
    env.step(0)


def test_corridor_actions():
    env = kestrel_gym.KestrelEnv("corridor-static-small")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range 0..6"):
        env.step(6)
    cont = kestrel_gym.KestrelEnv("corridor-static-continuous-small")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        cont.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="not finite"):
        cont.step(np.array([0.0, np.nan, 0.0], dtype=np.float32))


def test_unknown_names_and_bad_arguments():
    with pytest.raises(ValueError, match="unknown env `nope`; known envs: pendulum"):
        kestrel_gym.KestrelEnv("nope")
    with pytest.raises(gymnasium.error.NameNotFound):
        gymnasium.make("kestrel/nope")
    with pytest.raises(ValueError, match="unknown env"):
        kestrel_gym.make_vec("nope", 2)
    with pytest.raises(ValueError, match="positive"):
        kestrel_gym.make_vec("cartpole", 0)
    env = kestrel_gym.KestrelEnv("cartpole")
    for seed in (-1, 2**64, 1.5, "0"):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=seed)


def test_state_setter_errors():
    env = kestrel_gym.KestrelEnv("pendulum")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2 elements, got 3"):
        env.set_state([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not finite"):
        env.set_state([np.nan, 0.0])
    di = kestrel_gym.KestrelEnv("di-s1")
    with pytest.raises(ValueError, match="no state setter"):
        di.get_state()
    with pytest.raises(ValueError, match="no state setter"):
        di.set_state([0.0])


def test_vector_env_bad_actions_move_no_env():
    v = kestrel_gym.make_vec("cartpole", 3)
    v.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\), expected \(3,\)"):
        v.step(np.array([0, 1]))
    with pytest.raises(ValueError, match="integers"):
        v.step(np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="env 2: discrete action 5 is out of range 0..2"):
        v.step(np.array([0, 1, 5]))
    # The refused steps changed nothing: the next step equals a fresh env's first step.
    ref = kestrel_gym.make_vec("cartpole", 3)
    ref.reset(seed=0)
    a = np.array([1, 0, 1])
    np.testing.assert_array_equal(v.step(a)[0], ref.step(a)[0])
    c = kestrel_gym.make_vec("pendulum", 2)
    c.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\), expected \(2, 1\)"):
        c.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="env 1: action element 0 is not finite"):
        c.step(np.array([[0.0], [np.nan]], dtype=np.float32))
    with pytest.raises(ValueError, match="expected 2 seeds"):
        c.reset(seed=[1, 2, 3])


def test_a_refused_vector_step_draws_no_reset_seed():
    """Env 0 is pending autoreset when env 1 gets a bad action: the refused step must not
    consume env 0's reset seed, so what follows equals a vector env never given it."""
    a, b = kestrel_gym.make_vec("cartpole", 2), kestrel_gym.make_vec("cartpole", 2)
    for v in (a, b):
        v.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(500):
        act = np.array([0, rng.integers(0, 2)])
        _, _, te, tr, _ = a.step(act)
        b.step(act)
        if te[0] and not (te[1] or tr[1]):
            break
    assert a._env.autoreset == [True, False]
    with pytest.raises(ValueError, match="env 1"):
        a.step(np.array([0, 9]))
    for _ in range(20):
        oa, ra, *_ = a.step(np.array([1, 1]))
        ob, rb, *_ = b.step(np.array([1, 1]))
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
