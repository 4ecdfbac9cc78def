"""A policy trained by :mod:`train.jax_ppo`, as a numpy function for :mod:`train.evaluate`.

``python -m train.evaluate --policies jax:PATH`` (PATH: a run folder or its ``params.npz``)
builds :class:`JaxPolicy` from the saved weights and acts with the deterministic action: the
mean of the Gaussian, clipped into the action bounds the policy was trained with. The forward
pass is plain numpy (no JAX needed to evaluate), the same dense layers as the trainer's flax
``MLP`` (tested against it).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["JaxPolicy", "load", "mlp_forward", "params_path", "policy_label"]

PARAMS_FILE = "params.npz"


def params_path(path: str | os.PathLike) -> Path:
    """The ``params.npz`` of a run folder (or the file itself)."""
    p = Path(path)
    if p.is_dir():
        p = p / PARAMS_FILE
    if not p.is_file():
        raise FileNotFoundError(f"jax:{path}: no {PARAMS_FILE} there (a train.jax_ppo run folder "
                                "or its params file)")
    return p


def policy_label(path: str | os.PathLike) -> str:
    """``jax(<run folder name>)``, the row name of the policy in a table."""
    p = Path(path)
    return f"jax({(p.parent if p.suffix == '.npz' else p).name})"


def _layers(arrays, prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    idx = sorted({int(k.split("/")[1].split("_")[1]) for k in arrays
                  if k.startswith(prefix + "/Dense_")})
    return [(np.asarray(arrays[f"{prefix}/Dense_{i}/kernel"], np.float64),
             np.asarray(arrays[f"{prefix}/Dense_{i}/bias"], np.float64)) for i in idx]


def mlp_forward(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray,
                activation: str = "tanh") -> np.ndarray:
    """Dense layers ``x @ W + b`` with ``activation`` between them (none after the last)."""
    act = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0)}[activation]
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = act(x)
    return x


class JaxPolicy:
    """The saved actor of one :mod:`train.jax_ppo` run.

    Attributes:
        path: the ``params.npz`` read.
        algorithm, obs_dim, act_dim, n_agents: what it was trained with.
        low, high: the action bounds the mean is clipped into.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = params_path(path)
        with np.load(self.path) as z:
            arrays = {k: z[k] for k in z.files}
        self.layers = _layers(arrays, "actor")
        if not self.layers:
            raise ValueError(f"{self.path}: no actor weights (actor/Dense_*)")
        self.algorithm = str(arrays["meta/algorithm"])
        self.activation = str(arrays["meta/activation"])
        self.obs_dim = int(arrays["meta/obs_dim"])
        self.act_dim = int(arrays["meta/act_dim"])
        self.n_agents = int(arrays["meta/n_agents"])
        self.low = np.asarray(arrays["meta/action_low"], np.float64)
        self.high = np.asarray(arrays["meta/action_high"], np.float64)
        self.label = policy_label(self.path)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions ``(..., act_dim)`` float32 for observations ``(..., obs_dim)``."""
        mean = mlp_forward(self.layers, np.asarray(obs, np.float64), self.activation)
        return np.clip(mean, self.low, self.high).astype(np.float32)

    def build(self, env, seed: int) -> Callable[[dict], dict]:
        """An ``act(observations) -> actions`` callable for the PettingZoo ``env``
        (:class:`train.evaluate.PolicySpec`'s contract)."""
        del seed  # deterministic
        have = env.observation_space(env.possible_agents[0]).shape
        if have != (self.obs_dim,):
            raise ValueError(f"jax:{self.path}: the policy expects observations of shape "
                             f"({self.obs_dim},), the env gives {have}; match the layout with "
                             "--env-kwargs (e.g. the same max_neighbors as in training)")
        space = env.action_space(env.possible_agents[0])
        if space.shape != (self.act_dim,):
            raise ValueError(f"jax:{self.path}: the policy acts in {self.act_dim} dimensions, the "
                             f"env's actions have shape {space.shape}")

        def act(obs: dict) -> dict:
            agents = list(obs)
            actions = self(np.stack([obs[a] for a in agents]))
            return {a: actions[i] for i, a in enumerate(agents)}
        return act


_CACHE: dict[tuple[str, float], JaxPolicy] = {}


def load(path: str | os.PathLike) -> JaxPolicy:
    """:class:`JaxPolicy` of ``path``, read once per file version."""
    p = params_path(path).resolve()
    key = (str(p), p.stat().st_mtime)
    if key not in _CACHE:
        _CACHE[key] = JaxPolicy(p)
    return _CACHE[key]
