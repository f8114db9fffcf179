"""Stable-Baselines3 trains on Kestrel envs (a few hundred steps, no error). Skipped
without stable-baselines3 (scripts/python-ci.sh installs it)."""

import gymnasium
import numpy as np
import pytest

import kestrel_gym  # noqa: F401  (registers the envs)

sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

STEPS = 256


def _train(env_id: str, policy: str, **make_kwargs):
    torch.set_num_threads(1)
    env = gymnasium.make(env_id, **make_kwargs)
    model = sb3.PPO(
        policy, env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0
    )
    model.learn(total_timesteps=STEPS)
    # PPO collects whole rollouts of n_steps: STEPS is a multiple of 64.
    assert model.num_timesteps == STEPS
    fresh = gymnasium.make(env_id, **make_kwargs)
    obs, _ = fresh.reset(seed=123)
    action, _ = model.predict(obs, deterministic=True)
    assert fresh.action_space.contains(
        action if fresh.action_space.shape else int(action)
    ), action
    # the predicted action steps the env
    fresh.step(action if fresh.action_space.shape else int(action))
    return model


def test_ppo_mlp_cartpole():
    model = _train("kestrel/cartpole", "MlpPolicy")
    assert model.observation_space.shape == (4,)


def test_ppo_mlp_quad_target():
    model = _train("kestrel/quad-target", "MlpPolicy")
    assert isinstance(model.action_space, gymnasium.spaces.Box)


def test_ppo_multi_input_corridor_static():
    """The full 150 x 150 corridor, with Dict observations (SB3 takes no Tuple)."""
    model = _train("kestrel/corridor-static", "MultiInputPolicy", obs_dict=True)
    assert set(model.observation_space.spaces) == {"depth", "state"}


@pytest.mark.parametrize(
    "name, kwargs",
    [("cartpole", {}), ("quad-target", {}), ("corridor-static-small", {"obs_dict": True})],
)
def test_sb3_check_env_passes(name, kwargs):
    import warnings

    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's advice (e.g. unbounded Box), not errors
        check_env(kestrel_gym.make(name, **kwargs).unwrapped, warn=True)


def test_sb3_refuses_the_tuple_space():
    """Why obs_dict exists: SB3 does not take the default Tuple observations."""
    env = gymnasium.make("kestrel/corridor-static-small")
    with pytest.raises(NotImplementedError):
        sb3.PPO("MlpPolicy", env, n_steps=64, device="cpu")


def test_dqn_multi_input_corridor_static_small():
    torch.set_num_threads(1)
    env = gymnasium.make("kestrel/corridor-static-small", obs_dict=True)
    model = sb3.DQN(
        "MultiInputPolicy",
        env,
        buffer_size=500,
        learning_starts=100,
        train_freq=4,
        batch_size=32,
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=300)
    assert model.num_timesteps == 300
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
    assert np.isfinite(model.q_net(model.policy.obs_to_tensor(obs)[0]).detach().numpy()).all()
