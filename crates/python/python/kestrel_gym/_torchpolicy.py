"""A policy trained by ``kestrel train --run-dir DIR`` as a ``torch.nn.Sequential``.

``kestrel train`` writes ``DIR/checkpoint/agent.safetensors`` (and, for the off-policy
runs, ``DIR/best/agent.safetensors``): safetensors weights under ``torch.nn.Sequential``
names (``<prefix><layer>.weight`` / ``.bias``) with JSON metadata. This module rebuilds the
policy network from them and maps an observation to the env action exactly as the Rust
greedy policy (``kestrel eval``) does:

* **DQN / DDQN** (MLP Q-network, ``q.`` tensors): ``Linear, ReLU, ..., Linear`` (and the
  dueling aggregation ``Q = V + A - mean A`` when the run's config has ``dueling``); the
  action is ``argmax_a Q(s, a)``, the first on ties.
* **DQN / DDQN on the corridors** (image + vector observations): a ``MultiInputQ`` module
  whose children are three ``torch.nn.Sequential``: ``cnn`` (the Nature CNN), ``vector``
  (Linear + ReLU) and ``head`` (an MLP on their concatenation), then the same argmax.
* **DDPG / TD3 / I-TD3 / ETGL-DDPG** (deterministic actor, ``actor`` tensors):
  ``Linear, ReLU, ..., Linear, Tanh``, a unit action ``u`` in ``[-1, 1]``.
* **SAC** (``actor`` tensors, output ``[mean | log sigma]``): ``u = tanh(mean)``.

The continuous unit action maps to the env's bounds as the Rust ``ActionScaler`` does:
``clip(low + (clip(u, -1, 1) + 1) / 2 * (high - low), low, high)`` in float32.

Not supported (``ValueError``): SD3's two actors and PPO / TRPO runs.

Needs ``torch`` and ``safetensors`` (``pip install torch safetensors``); ``kestrel_gym``
itself imports without them.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any, Optional, Union

import numpy as np

__all__ = ["TorchPolicy", "torch_policy", "sequential_from_state_dict"]

AGENT_FILE = "agent.safetensors"

_Q_ALGOS = ("dqn", "ddqn")
_AC_ALGOS = ("ddpg", "td3", "itd3", "etgl", "sac")


def _import_torch():
    try:
        import torch
        from safetensors.torch import load_file, safe_open  # noqa: F401
    except ImportError as e:  # pragma: no cover - the tests skip without torch
        raise ImportError(
            "kestrel_gym.torch_policy needs torch and safetensors: "
            "pip install torch safetensors"
        ) from e
    return torch


def _run_algo_env(run_dir: str) -> tuple:
    """``(algo, env)`` of a run directory, from its ``run.toml``."""
    path = os.path.join(run_dir, "run.toml")
    if not os.path.isfile(path):
        raise ValueError(
            f"{run_dir!r} is not a kestrel run directory: no run.toml "
            "(written by `kestrel train --run-dir`)"
        )
    fields = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            m = re.match(r'^\s*(algo|env)\s*=\s*"([^"]*)"', line)
            if m:
                fields[m.group(1)] = m.group(2)
    if "algo" not in fields or "env" not in fields:
        raise ValueError(f"{path}: no algo or env field")
    return fields["algo"], fields["env"]


class _Dueling:
    """Built lazily (needs torch): the dueling aggregation as a parameter-free module."""

    cls = None

    @classmethod
    def make(cls, torch, n_actions: int):
        if cls.cls is None:

            class DuelingAggregate(torch.nn.Module):
                """``[V | A_1 .. A_n] -> V + A - mean(A)`` (Wang et al. 2016, eq. 9)."""

                def __init__(self, n: int):
                    super().__init__()
                    self.n = n

                def forward(self, raw):
                    v, a = raw[..., :1], raw[..., 1:]
                    return v + a - a.mean(dim=-1, keepdim=True)

                def extra_repr(self) -> str:
                    return f"n_actions={self.n}"

            cls.cls = DuelingAggregate
        return cls.cls(n_actions)


class _MultiInput:
    """Built lazily (needs torch): the corridor's multi-input Q-network as a torch module
    with three ``torch.nn.Sequential`` children ``cnn``, ``vector`` and ``head``."""

    cls = None

    @classmethod
    def make(cls, torch, cnn, vector, head, image: tuple):
        if cls.cls is None:

            class MultiInputQ(torch.nn.Module):
                """``(image [b, c, h, w], vector [b, d]) -> head(cat(cnn(image),
                vector(vector)))``: the Nature CNN trunk, a Linear + ReLU vector branch,
                and an MLP head on their concatenation (kestrel-nn's ``MultiInputNet``)."""

                def __init__(self, cnn, vector, head, image):
                    super().__init__()
                    self.cnn, self.vector, self.head = cnn, vector, head
                    self.image = tuple(image)

                def forward(self, image, vector):
                    return self.head(torch.cat([self.cnn(image), self.vector(vector)], dim=1))

            cls.cls = MultiInputQ
        return cls.cls(cnn, vector, head, image)


def _nature_cnn(torch, state: dict):
    """The Nature CNN trunk (Mnih et al. 2015) of kestrel-nn's ``Sequential::nature_cnn``:
    convs 8x8 stride 4, 4x4 stride 2, 3x3 stride 1 (no padding), ReLUs, Flatten, Linear 256,
    ReLU, with the weights of ``state`` (``0.``, ``2.``, ``4.``, ``7.``)."""
    nn = torch.nn
    want = {f"{i}.{p}" for i in (0, 2, 4, 7) for p in ("weight", "bias")}
    if set(state) != want:
        raise ValueError(f"not a Nature CNN state dict: {sorted(state)}")
    convs = []
    for i, stride in ((0, 4), (2, 2), (4, 1)):
        out_c, in_c, kh, kw = state[f"{i}.weight"].shape
        convs.append(nn.Conv2d(in_c, out_c, (kh, kw), stride=stride, padding=0))
    out_f, in_f = state["7.weight"].shape
    net = nn.Sequential(
        convs[0], nn.ReLU(), convs[1], nn.ReLU(), convs[2], nn.ReLU(),
        nn.Flatten(), nn.Linear(in_f, out_f), nn.ReLU(),
    )
    net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    return net


def sequential_from_state_dict(state: dict, output: Optional[str] = None):
    """A ``torch.nn.Sequential`` of ``Linear`` layers at the indices of ``state``'s
    ``<i>.weight`` / ``<i>.bias`` tensors with ``ReLU`` between them (the Rust MLPs put
    each hidden activation at the index after its Linear), then ``output``
    (``"tanh"`` or ``None``), with the weights loaded (``strict``)."""
    torch = _import_torch()
    idx = sorted({int(k.split(".")[0]) for k in state})
    if not idx or set(state) != {f"{i}.{p}" for i in idx for p in ("weight", "bias")}:
        raise ValueError(f"not an MLP state dict: {sorted(state)}")
    layers = []
    for j, i in enumerate(idx):
        if len(layers) != i:
            raise ValueError(f"layer indices {idx}: expected one activation between Linears")
        out_f, in_f = state[f"{i}.weight"].shape
        layers.append(torch.nn.Linear(in_f, out_f))
        if j + 1 < len(idx):
            layers.append(torch.nn.ReLU())
    if output == "tanh":
        layers.append(torch.nn.Tanh())
    elif output is not None:
        raise ValueError(f"unknown output activation {output!r}")
    net = torch.nn.Sequential(*layers)
    net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    net.eval()
    return net


def _strip(tensors: dict, prefix: str) -> dict:
    """The tensors named ``<prefix><i>.<param>`` or ``<prefix>.<i>.<param>``, renamed
    ``<i>.<param>``."""
    pat = re.compile(rf"^{re.escape(prefix)}\.?(\d+\.(?:weight|bias))$")
    out = {}
    for k, v in tensors.items():
        m = pat.match(k)
        if m:
            out[m.group(1)] = v
    return out


class TorchPolicy:
    """The greedy policy of a kestrel run, in torch.

    ``net`` is the ``torch.nn.Sequential`` (the Q-network or the actor); ``act(obs)`` maps
    one observation to the env action as ``kestrel eval`` does (an ``int`` for DQN /
    DDQN, a float32 array in the action bounds for the actor-critics); ``algo``, ``env``
    (the run's registered env name), ``kind`` (``"q"``, ``"deterministic"``,
    ``"tanh_gaussian"``), ``low`` / ``high`` (continuous action bounds), ``obs_dim`` (the
    flat observation's length) and ``image`` (``(c, h, w)`` for the corridors' multi-input
    Q-network, else ``None``). For the corridors ``act`` takes the Tuple observation
    ``(depth, state)``, the Dict of ``obs_dict=True``, or the flat concatenation.
    """

    def __init__(self, net, algo: str, env: str, kind: str, obs_dim: int,
                 n_actions: Optional[int] = None, low=None, high=None,
                 image: Optional[tuple] = None):
        self.net = net
        self.image = None if image is None else tuple(int(v) for v in image)
        self.algo = algo
        self.env = env
        self.kind = kind
        self.obs_dim = obs_dim
        self.n_actions = n_actions
        self.low = None if low is None else np.asarray(low, dtype=np.float32)
        self.high = None if high is None else np.asarray(high, dtype=np.float32)

    def _inputs(self, obs) -> tuple:
        """The network's input tensors for one observation."""
        if self.image is None:
            return (self._tensor(obs),)
        if isinstance(obs, dict):
            missing = {"depth", "state"} - set(obs)
            if missing:
                raise ValueError(f"a Dict observation needs the keys depth and state, "
                                 f"missing {sorted(missing)}")
            obs = (obs["depth"], obs["state"])
        if isinstance(obs, (tuple, list)):
            if len(obs) != 2:
                raise ValueError(f"a Tuple observation has 2 parts (depth, state), got {len(obs)}")
            obs = np.concatenate([np.asarray(p, dtype=np.float32).reshape(-1) for p in obs])
        x = self._tensor(obs)
        c, h, w = self.image
        return (x[:, : c * h * w].reshape(1, c, h, w), x[:, c * h * w :])

    def _tensor(self, obs):
        torch = _import_torch()
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if x.shape[0] != self.obs_dim:
            raise ValueError(f"observation has {x.shape[0]} elements, expected {self.obs_dim}")
        if not np.all(np.isfinite(x)):
            raise ValueError("observation is not finite")
        return torch.from_numpy(np.ascontiguousarray(x)).reshape(1, -1)

    def q_values(self, obs) -> np.ndarray:
        """``Q(s, .)`` of one observation (DQN / DDQN runs)."""
        if self.kind != "q":
            raise ValueError(f"a {self.algo} policy has no Q-values")
        torch = _import_torch()
        with torch.no_grad():
            return self.net(*self._inputs(obs)).numpy()[0]

    def unit_action(self, obs) -> np.ndarray:
        """The actor's action in ``[-1, 1]`` before scaling (actor-critic runs)."""
        if self.kind == "q":
            raise ValueError(f"a {self.algo} policy has no continuous action")
        torch = _import_torch()
        with torch.no_grad():
            h = self.net(self._tensor(obs)).numpy()[0]
        if self.kind == "tanh_gaussian":
            return np.tanh(h[: h.shape[0] // 2]).astype(np.float32)
        return h.astype(np.float32)

    def act(self, obs) -> Union[int, np.ndarray]:
        """The greedy env action for one (flat) observation."""
        if self.kind == "q":
            q = self.q_values(obs)
            return int(np.argmax(q))  # the first maximum, as the Rust argmax
        u = np.clip(self.unit_action(obs), np.float32(-1), np.float32(1))
        low, high = self.low, self.high
        half = np.float32(0.5)
        a = low + (u + np.float32(1)) * half * (high - low)
        return np.clip(a, low, high).astype(np.float32)

    __call__ = act


def torch_policy(run_dir: Union[str, os.PathLike], best: bool = False) -> TorchPolicy:
    """The greedy policy of the run in ``run_dir`` (written by ``kestrel train --run-dir``)
    as a :class:`TorchPolicy`, from ``run_dir/checkpoint/agent.safetensors`` (or
    ``run_dir/best/`` with ``best=True``, as ``kestrel eval --best``)."""
    torch = _import_torch()
    from safetensors import safe_open

    run_dir = os.fspath(run_dir)
    algo, env = _run_algo_env(run_dir)
    folder = "best" if best else "checkpoint"
    path = os.path.join(run_dir, folder, AGENT_FILE)
    if algo not in _Q_ALGOS + _AC_ALGOS:
        raise ValueError(
            f"torch_policy supports the runs of {', '.join(_Q_ALGOS + _AC_ALGOS)}; "
            f"{run_dir!r} is a {algo} run"
        )
    if not os.path.isfile(path):
        raise ValueError(f"no policy at {path} (has the run finished? best=True needs "
                         "an off-policy run with evaluations)")
    with safe_open(path, framework="pt") as f:
        meta: dict = f.metadata() or {}
        tensors: dict[str, Any] = {k: f.get_tensor(k) for k in f.keys()}

    if algo in _Q_ALGOS:
        layout = json.loads(meta["layout"])
        config = json.loads(meta["config"])
        n_actions = int(meta["n_actions"])
        dueling = config.get("net", {}).get("dueling", False)
        if "Vector" in layout:
            net = sequential_from_state_dict(_strip(tensors, "q"))
            if dueling:
                net.append(_Dueling.make(torch, n_actions))
            obs_dim = int(layout["Vector"]["dim"])
            if net[0].in_features != obs_dim:
                raise ValueError(
                    f"{path}: first layer takes {net[0].in_features}, layout {obs_dim}"
                )
            return TorchPolicy(net, algo, env, "q", obs_dim, n_actions=n_actions)
        if "ImageVector" not in layout:
            raise ValueError(f"{path}: unknown observation layout {layout}")
        image = tuple(int(v) for v in layout["ImageVector"]["image"])
        vector_dim = int(layout["ImageVector"]["vector_dim"])
        cnn = _nature_cnn(torch, _strip(tensors, "q.cnn"))
        vec_state = _strip(tensors, "q.vector")
        if set(vec_state) != {"0.weight", "0.bias"}:
            raise ValueError(f"{path}: the vector branch is not one Linear: {sorted(vec_state)}")
        vector = torch.nn.Sequential(
            torch.nn.Linear(vec_state["0.weight"].shape[1], vec_state["0.weight"].shape[0]),
            torch.nn.ReLU(),
        )
        vector.load_state_dict({k: v.to(torch.float32) for k, v in vec_state.items()})
        head = sequential_from_state_dict(_strip(tensors, "q.head"))
        if dueling:
            head.append(_Dueling.make(torch, n_actions))
        if vector[0].in_features != vector_dim:
            raise ValueError(f"{path}: vector branch takes {vector[0].in_features}, "
                             f"layout {vector_dim}")
        net = _MultiInput.make(torch, cnn, vector, head, image).eval()
        obs_dim = image[0] * image[1] * image[2] + vector_dim
        return TorchPolicy(net, algo, env, "q", obs_dim, n_actions=n_actions, image=image)

    kind = meta.get("kestrel_ac.kind")
    if kind not in ("deterministic", "tanh_gaussian"):
        raise ValueError(f"{path}: policy kind {kind!r} is not supported (SD3's two actors)")
    scaler = json.loads(meta["kestrel_ac.scaler"])
    obs_dim = int(meta["kestrel_ac.obs_dim"])
    net = sequential_from_state_dict(
        _strip(tensors, "actor"), output="tanh" if kind == "deterministic" else None
    )
    if net[0].in_features != obs_dim:
        raise ValueError(f"{path}: first layer takes {net[0].in_features}, obs_dim {obs_dim}")
    return TorchPolicy(net, algo, env, kind, obs_dim, low=scaler["low"], high=scaler["high"])
