"""Every Kestrel env as a gymnasium env, simulated in Rust.

Importing this package registers each env of the Kestrel registry with gymnasium under
the namespace ``kestrel``::

    import gymnasium, kestrel_gym
    env = gymnasium.make("kestrel/corridor-static-small")
    obs, info = env.reset(seed=0)          # obs: (depth image [c, h, w], vector)

``kestrel_gym.make(name)`` does the same, and ``kestrel_gym.make_vec(name, n)`` builds a
``gymnasium.vector.VectorEnv`` whose ``n`` envs are stepped in Rust with the GIL released.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from ._core import FLAG_KEYS, _RustEnv, _RustVecEnv, env_descriptions, env_names

__all__ = [
    "KestrelEnv",
    "KestrelVecEnv",
    "NAMESPACE",
    "env_descriptions",
    "env_names",
    "make",
    "make_vec",
    "FLAG_KEYS",
    "DICT_KEYS",
    "TorchPolicy",
    "torch_policy",
]

#: The gymnasium namespace the envs are registered under (``kestrel/<name>``).
NAMESPACE = "kestrel"

_SEED_HIGH = 2**63 - 1


def _space(desc) -> spaces.Space:
    """Turns the Rust core's space description into a gymnasium space."""
    kind = desc[0]
    if kind == "box":
        _, low, high, shape = desc
        shape = tuple(shape)
        return spaces.Box(
            low=np.asarray(low, dtype=np.float32).reshape(shape),
            high=np.asarray(high, dtype=np.float32).reshape(shape),
            shape=shape,
            dtype=np.float32,
        )
    if kind == "discrete":
        return spaces.Discrete(int(desc[1]))
    if kind == "tuple":
        return spaces.Tuple([_space(p) for p in desc[1]])
    raise ValueError(f"unknown space kind {kind!r}")


def _layout(space: spaces.Space):
    """How a flat observation splits into the space's parts: a list of
    ``(start, stop, shape or None for a discrete part)``, or ``None`` for a plain Box."""
    if isinstance(space, spaces.Box):
        return None
    if isinstance(space, spaces.Discrete):
        return [(0, 1, None)]
    parts, start = [], 0
    for p in space.spaces:
        if isinstance(p, spaces.Box):
            n = int(np.prod(p.shape))
            parts.append((start, start + n, p.shape))
            start += n
        elif isinstance(p, spaces.Discrete):
            parts.append((start, start + 1, None))
            start += 1
        else:  # pragma: no cover - the Rust core only builds Box, Discrete and Tuple
            raise ValueError(f"unsupported observation part {p}")
    return parts


def _unflatten(flat: np.ndarray, space: spaces.Space, layout) -> Any:
    """One flat observation in the shape of ``space`` (views, no copy)."""
    if layout is None:
        return flat.reshape(space.shape)
    if isinstance(space, spaces.Discrete):
        return np.int64(flat[0])
    out = []
    for start, stop, shape in layout:
        if shape is None:
            out.append(np.int64(flat[start]))
        else:
            out.append(flat[start:stop].reshape(shape))
    return tuple(out)


def _unflatten_batch(flat: np.ndarray, space: spaces.Space, layout) -> Any:
    """A batch ``(n, flat_dim)`` of observations in the shape of ``batch_space(space)``
    (views into the one batch array)."""
    n = flat.shape[0]
    if layout is None:
        return flat.reshape((n,) + space.shape)
    if isinstance(space, spaces.Discrete):
        return flat[:, 0].astype(np.int64)
    out = []
    for start, stop, shape in layout:
        if shape is None:
            out.append(flat[:, start].astype(np.int64))
        else:
            out.append(flat[:, start:stop].reshape((n,) + tuple(shape)))
    return tuple(out)


def _image_part(space: spaces.Space) -> Optional[int]:
    """Index of the depth image (a 3-D Box ``[c, h, w]``) in a Tuple observation."""
    if isinstance(space, spaces.Tuple):
        for i, p in enumerate(space.spaces):
            if isinstance(p, spaces.Box) and len(p.shape) == 3:
                return i
    return None


#: The keys of the Dict observation of the image + vector envs with ``obs_dict=True``:
#: ``"depth"`` the depth image ``[c, h, w]``, ``"state"`` the vector.
DICT_KEYS = ("depth", "state")


def _dict_keys(space: spaces.Space, name: str) -> tuple:
    """The Dict key of each part of an image + vector Tuple observation space, in the
    Tuple's order; ``ValueError`` for any other space."""
    if isinstance(space, spaces.Tuple) and len(space.spaces) == 2:
        image = _image_part(space)
        other = 1 - image if image is not None else None
        if other is not None:
            p = space.spaces[other]
            if isinstance(p, spaces.Box) and len(p.shape) == 1:
                return ("depth", "state") if image == 0 else ("state", "depth")
    raise ValueError(
        f"obs_dict=True applies to the image + vector envs (the corridors); kestrel/{name} "
        f"has the observation space {space}"
    )


def _check_obs_dict(obs_dict) -> bool:
    if not isinstance(obs_dict, (bool, np.bool_)):
        raise ValueError(f"obs_dict must be True or False, got {obs_dict!r}")
    return bool(obs_dict)


def _dict_space(space: spaces.Tuple, keys: tuple) -> spaces.Dict:
    return spaces.Dict({k: p for k, p in zip(keys, space.spaces)})


def _check_seed(seed) -> Optional[int]:
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be in [0, 2**64), got {seed}")
    return seed


def _discrete_action(action, n: int) -> int:
    """A discrete action as a Python int; ``ValueError`` for anything but an integer in
    ``0..n`` (a float such as ``1.0`` is refused, as are bools)."""
    if isinstance(action, np.ndarray):
        if action.shape not in ((), (1,)):
            raise ValueError(f"a discrete action must be a scalar, got shape {action.shape}")
        action = action.reshape(()).item() if np.issubdtype(action.dtype, np.integer) else action
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"a discrete action must be an integer in 0..{n}, got {action!r}")
    action = int(action)
    if not 0 <= action < n:
        raise ValueError(f"discrete action {action} is out of range 0..{n}")
    return action


def _box_action(action, shape: tuple) -> np.ndarray:
    """A box action as a flat contiguous float32 array; ``ValueError`` for a wrong shape,
    a value that is not numeric, or NaN / inf."""
    try:
        a = np.asarray(action, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"a box action must be numeric with shape {shape}: {e}") from None
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a.reshape(-1)))[0])
        raise ValueError(f"action element {i} is not finite ({a.reshape(-1)[i]})")
    return np.ascontiguousarray(a.reshape(-1))


class KestrelEnv(gymnasium.Env):
    """One Kestrel env as a ``gymnasium.Env``.

    ``name`` is a registry name (``kestrel_gym.env_names()``). Spaces are the Rust env's,
    exactly: ``Box`` (float32, same bounds and shape), ``Discrete``, or for the corridor
    envs ``Tuple((Box [c, h, w] depth image, Box vector))``, or with ``obs_dict=True``
    ``Dict({"depth": Box [c, h, w], "state": Box vector})`` (the same arrays, for libraries
    such as Stable-Baselines3 that take Dict but not Tuple observations; ``ValueError`` for
    the envs without an image). ``render_mode="rgb_array"``
    renders the newest depth frame as an ``(h, w, 3)`` uint8 image for the envs with a
    depth image, and returns ``None`` for the others (they have no renderer).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, name: str, render_mode: Optional[str] = None, obs_dict: bool = False):
        self._env = _RustEnv(name)
        self.name = name
        space = _space(self._env.observation_space)
        self._tuple_space = space
        self._layout = _layout(space)
        self._image = _image_part(space)
        self._keys = _dict_keys(space, name) if _check_obs_dict(obs_dict) else None
        self.observation_space = _dict_space(space, self._keys) if obs_dict else space
        self.action_space = _space(self._env.action_space)
        self._discrete = self._env.discrete
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'"
            )
        self.render_mode = render_mode
        dt = self._env.agent_dt
        self.metadata = {
            "render_modes": ["rgb_array"] if self._image is not None else [],
            # one frame per agent step (corridor: 0.5 s of simulated time)
            "render_fps": 1.0 / dt if dt else 30,
        }
        if render_mode is not None and self._image is None:
            gymnasium.logger.warn(
                f"kestrel/{name} has no renderer: render() returns None"
            )
        self._last_obs = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode. ``seed`` reseeds the Rust env (and ``self.np_random``); with
        ``seed=None`` the Rust seed is drawn from ``self.np_random``, so that ``reset()``
        after ``reset(seed=s)`` is reproducible. Returns ``(obs, info)``."""
        seed = _check_seed(seed)
        super().reset(seed=seed)
        rust_seed = seed if seed is not None else int(self.np_random.integers(0, _SEED_HIGH))
        flat, info = self._env.reset(rust_seed)
        obs = self._obs(flat)
        self._last_obs = obs
        return obs, info

    def _obs(self, flat: np.ndarray):
        obs = _unflatten(flat, self._tuple_space, self._layout)
        if self._keys is not None:
            return dict(zip(self._keys, obs))
        return obs

    def step(self, action):
        """Applies ``action``; returns ``(obs, reward, terminated, truncated, info)``.
        ``ValueError`` for an action of the wrong shape or type, NaN / inf, or a discrete
        index out of range; ``RuntimeError`` for a step after the episode ended."""
        if self._discrete:
            a = _discrete_action(action, self.action_space.n)
        else:
            a = _box_action(action, self.action_space.shape)
        flat, reward, terminated, truncated, info = self._env.step(a)
        obs = self._obs(flat)
        self._last_obs = obs
        return obs, reward, terminated, truncated, info

    def render(self):
        """The newest depth frame of the last observation as an ``(h, w, 3)`` uint8 image
        (black: no range, white: the camera's maximum range), or ``None`` for envs without
        a depth image, or when ``render_mode`` is ``None`` or before the first reset."""
        if self.render_mode != "rgb_array" or self._image is None or self._last_obs is None:
            return None
        key = self._image if self._keys is None else self._keys[self._image]
        return depth_to_rgb(self._last_obs[key], self._tuple_space.spaces[self._image])

    def get_state(self) -> np.ndarray:
        """The physical state of a classic-control env (pendulum ``[theta, theta_dot]``,
        cartpole ``[x, x_dot, theta, theta_dot]``, mountain car ``[position, velocity]``);
        ``ValueError`` for the other envs."""
        return np.asarray(self._env.state(), dtype=np.float64)

    def set_state(self, state: Sequence[float]) -> None:
        """Sets the physical state of a classic-control env and continues the episode from
        it (call ``reset`` first; the time limit's step count is kept)."""
        self._env.set_state([float(v) for v in np.asarray(state, dtype=np.float64).reshape(-1)])


def depth_to_rgb(image: np.ndarray, space: spaces.Box) -> np.ndarray:
    """The newest frame (last channel) of a ``[c, h, w]`` depth observation as an
    ``(h, w, 3)`` uint8 grey image, scaled by the space's upper bound."""
    frame = np.asarray(image[-1], dtype=np.float32)
    high = float(np.max(space.high))
    scale = 255.0 / high if high > 0 else 0.0
    grey = np.clip(np.rint(frame * scale), 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


class KestrelVecEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of one Kestrel env as a ``gymnasium.vector.VectorEnv``.

    All copies step in Rust with the GIL released (on a thread pool if ``parallel``),
    with gymnasium 1.x ``NEXT_STEP`` autoreset: the step after the one that ended a copy's
    episode resets that copy and returns its first observation, reward 0 and both flags
    ``False`` (its action is ignored). Copy ``i`` behaves exactly like a ``KestrelEnv``
    reset with the same seed and reset with ``seed=None`` after each episode.
    Observations, rewards and flags are NumPy arrays, one allocation per batch. With
    ``obs_dict=True`` the image + vector envs' observations are ``Dict({"depth": ...,
    "state": ...})`` batches (views into the same batch array), as ``KestrelEnv``'s.
    """

    metadata = {"render_modes": [], "autoreset_mode": None}

    def __init__(
        self,
        name: str,
        num_envs: int,
        parallel: bool = False,
        obs_dict: bool = False,
        **kwargs,
    ):
        if kwargs.get("render_mode") is not None:
            raise ValueError("KestrelVecEnv does not render")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self._env = _RustVecEnv(name, int(num_envs), bool(parallel))
        self.name = name
        self.num_envs = int(num_envs)
        self.render_mode = None
        space = _space(self._env.observation_space)
        self._tuple_space = space
        self._keys = _dict_keys(space, name) if _check_obs_dict(obs_dict) else None
        self.single_observation_space = _dict_space(space, self._keys) if obs_dict else space
        self.single_action_space = _space(self._env.action_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._layout = _layout(space)
        self._discrete = self._env.discrete
        mode = getattr(gymnasium.vector, "AutoresetMode", None)
        self.metadata = {
            "render_modes": [],
            "autoreset_mode": mode.NEXT_STEP if mode is not None else "NextStep",
        }
        self._generators: list = [None] * self.num_envs

    def _generator(self, i: int) -> np.random.Generator:
        if self._generators[i] is None:
            self._generators[i], _ = gymnasium.utils.seeding.np_random()
        return self._generators[i]

    def _draw(self, i: int) -> int:
        return int(self._generator(i).integers(0, _SEED_HIGH))

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[dict] = None,
    ):
        """Resets every copy: ``seed`` an int (copy ``i`` gets ``seed + i``), a list of one
        seed (or ``None``) per copy, or ``None``. Returns ``(obs, infos)``, batched."""
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(
                    f"expected {self.num_envs} seeds, got {len(seeds)}"
                )
        seeds = [_check_seed(s) for s in seeds]
        rust_seeds = []
        for i, s in enumerate(seeds):
            if s is not None:
                self._generators[i], _ = gymnasium.utils.seeding.np_random(s)
                rust_seeds.append(s)
            else:
                rust_seeds.append(self._draw(i))
        flat, infos = self._env.reset(rust_seeds)
        return self._obs(flat), infos

    def _obs(self, flat: np.ndarray):
        obs = _unflatten_batch(flat, self._tuple_space, self._layout)
        if self._keys is not None:
            return dict(zip(self._keys, obs))
        return obs

    def step(self, actions):
        """Steps every copy (see the class docstring for autoreset). ``actions``: shape
        ``(num_envs,)`` integers, or ``(num_envs, *action_shape)`` floats. Returns
        ``(obs, rewards, terminated, truncated, infos)``, batched."""
        pending = [i for i, p in enumerate(self._env.autoreset) if p]
        # The seeds of this step's autoresets are drawn now; a refused step puts the
        # generators back, so that it changes nothing.
        saved = {i: self._generator(i).bit_generator.state for i in pending}
        reset_seeds = [None] * self.num_envs
        for i in pending:
            reset_seeds[i] = self._draw(i)
        try:
            return self._step(actions, reset_seeds)
        except Exception:
            for i, state in saved.items():
                self._generators[i].bit_generator.state = state
            raise

    def _step(self, actions, reset_seeds):
        if self._discrete:
            try:
                a = np.asarray(actions)
            except (TypeError, ValueError) as e:
                raise ValueError(f"actions must be integers: {e}") from None
            if a.shape != (self.num_envs,):
                raise ValueError(f"actions have shape {a.shape}, expected ({self.num_envs},)")
            if not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"discrete actions must be integers, got dtype {a.dtype}")
            a = np.ascontiguousarray(a, dtype=np.int64)
        else:
            shape = (self.num_envs,) + self.single_action_space.shape
            try:
                a = np.asarray(actions, dtype=np.float32)
            except (TypeError, ValueError) as e:
                raise ValueError(f"actions must be numeric with shape {shape}: {e}") from None
            if a.shape != shape:
                raise ValueError(f"actions have shape {a.shape}, expected {shape}")
            a = np.ascontiguousarray(a.reshape(self.num_envs, -1))
        flat, rewards, terminated, truncated, infos = self._env.step(a, reset_seeds)
        return self._obs(flat), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs):
        """Nothing to release: the Rust envs are freed with the object."""


def make(name: str, **kwargs) -> gymnasium.Env:
    """``gymnasium.make("kestrel/<name>", **kwargs)``: one env, with gymnasium's usual
    wrappers (order enforcing, passive env checker). ``env.unwrapped`` is the
    ``KestrelEnv``. ``obs_dict=True`` gives the image + vector envs Dict observations
    ``{"depth": image, "state": vector}`` instead of the Tuple (for Stable-Baselines3)."""
    return gymnasium.make(f"{NAMESPACE}/{name}", **kwargs)


def make_vec(
    name: str, n: int, parallel: bool = False, obs_dict: bool = False
) -> KestrelVecEnv:
    """``n`` copies of the env ``name`` as one vector env, stepped in Rust with the GIL
    released (on a thread pool if ``parallel``), with next-step autoreset.
    ``obs_dict=True``: Dict observations ``{"depth", "state"}`` for the image + vector
    envs, as ``make(name, obs_dict=True)``."""
    return KestrelVecEnv(name, n, parallel=parallel, obs_dict=obs_dict)


def torch_policy(run_dir, best: bool = False):
    """The greedy policy of a ``kestrel train --run-dir`` run as a ``torch.nn.Sequential``
    (``.net``) with ``.act(obs)``, the env action exactly as ``kestrel eval`` takes it:
    DQN / DDQN (MLP Q-network, or the corridors' CNN + vector Q-network; argmax),
    DDPG / TD3 / I-TD3 / ETGL-DDPG (tanh actor) and SAC (tanh of the mean), scaled to the
    action bounds. Needs torch and safetensors; see
    ``kestrel_gym._torchpolicy``."""
    from ._torchpolicy import torch_policy as load

    return load(run_dir, best=best)


def __getattr__(name: str):
    if name == "TorchPolicy":
        from ._torchpolicy import TorchPolicy

        return TorchPolicy
    raise AttributeError(f"module 'kestrel_gym' has no attribute {name!r}")


def _register() -> None:
    for name in env_names():
        env_id = f"{NAMESPACE}/{name}"
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="kestrel_gym:KestrelEnv",
            vector_entry_point="kestrel_gym:KestrelVecEnv",
            kwargs={"name": name},
        )


_register()
