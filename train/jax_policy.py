"""A policy trained by :mod:`train.jax_ppo`, as a numpy function for :mod:`train.evaluate`.

``python -m train.evaluate --policies jax:PATH`` (PATH: a run folder or its ``params.npz``)
builds :class:`JaxPolicy` from the saved weights and acts with the deterministic action: the
mean of the Gaussian, clipped into the action bounds the policy was trained with. The forward
pass is plain numpy (no JAX needed to evaluate), the same layers as the trainer's flax modules
(tested against them): ``--model mlp``'s dense layers, or ``--model deepsets``'s per-slot encoder,
masked sum over slots and dense head (:func:`slot_groups` splits the observation for both).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

__all__ = ["JaxPolicy", "SlotGroups", "deepsets_forward", "load", "mlp_forward", "params_path",
           "policy_label", "slot_groups"]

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


def _layers(arrays, dense: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ``(kernel, bias)`` of the layers ``<dense>0``, ``<dense>1``, ... in order."""
    idx = sorted({int(k[len(dense):].split("/")[0]) for k in arrays if k.startswith(dense)})
    return [(np.asarray(arrays[f"{dense}{i}/kernel"], np.float64),
             np.asarray(arrays[f"{dense}{i}/bias"], np.float64)) for i in idx]


def mlp_forward(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray,
                activation: str = "tanh") -> np.ndarray:
    """Dense layers ``x @ W + b`` with ``activation`` between them (none after the last)."""
    act = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0)}[activation]
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = act(x)
    return x


class SlotGroups(NamedTuple):
    """Index arrays into the flat observation for ``--model deepsets``.

    Attributes:
        own: ``(S,)`` the robot's own features (every field outside a slot group).
        slots: per group, ``(K, F)``: slot k's F features (e.g. a neighbour's relative position
            and velocity).
        masks: per group, ``(K,)``: the index of slot k's fill flag (1 filled, 0 empty).
    """

    own: np.ndarray
    slots: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]


def slot_groups(layout) -> SlotGroups:
    """The observation's slot groups, read from its ``ObservationLayout``.

    A group is named by a ``<stem>_mask`` field of shape ``(K,)``; its members are the other
    fields whose name starts with the stem and whose first axis has the K slots (``(K, F)``, or
    ``(K,)`` when K > 1): ``neighbor_rel_pos``, ``neighbor_rel_vel`` with ``neighbor_mask``;
    rendezvous' ``messages`` and ``message_weights`` with ``message_mask``. Every other field
    (own velocity, counts, goal or path features) is the robot's own."""
    fields = list(layout.fields)
    used: set[str] = set()
    slots, masks = [], []
    for f in fields:
        if not (f.name.endswith("_mask") and len(f.shape) == 1):
            continue
        k, stem = f.shape[0], f.name[:-len("_mask")]
        members = [g for g in fields if g.name != f.name and g.name.startswith(stem)
                   and g.shape and g.shape[0] == k
                   and (len(g.shape) == 2 or (len(g.shape) == 1 and k > 1))]
        if not members:
            continue
        cols = [np.arange(layout.slices[g.name].start, layout.slices[g.name].stop).reshape(k, -1)
                for g in members]
        sl = layout.slices[f.name]
        slots.append(np.concatenate(cols, axis=1))
        masks.append(np.arange(sl.start, sl.stop))
        used.update([f.name, *(g.name for g in members)])
    if not slots:
        raise ValueError("the observation has no slot group (a '<stem>_mask' field of shape (K,) "
                         "with fields '<stem>...' of K slots): --model deepsets needs one; use "
                         "--model mlp")
    own = np.concatenate([np.arange(layout.slices[f.name].start, layout.slices[f.name].stop)
                          for f in fields if f.name not in used] or [np.zeros(0, int)])
    return SlotGroups(own.astype(np.int64), tuple(x.astype(np.int64) for x in slots),
                      tuple(m.astype(np.int64) for m in masks))


def deepsets_forward(encoders: list[list[tuple[np.ndarray, np.ndarray]]],
                     head: list[tuple[np.ndarray, np.ndarray]], groups: SlotGroups,
                     x: np.ndarray, activation: str = "tanh") -> np.ndarray:
    """The ``--model deepsets`` network: each group's slots through its encoder (``activation``
    after every layer), summed over the filled slots and divided by K, concatenated after the
    own features, then the dense ``head``."""
    act = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0)}[activation]
    parts = [x[..., groups.own]]
    for layers, idx, mask in zip(encoders, groups.slots, groups.masks):
        h = x[..., idx]
        for w, b in layers:
            h = act(h @ w + b)
        parts.append((h * x[..., mask][..., None]).sum(-2) / idx.shape[0])
    return mlp_forward(head, np.concatenate(parts, axis=-1), activation)


class JaxPolicy:
    """The saved actor of one :mod:`train.jax_ppo` run.

    Attributes:
        path: the ``params.npz`` read.
        model: ``mlp`` or ``deepsets`` (files written before the option: ``mlp``).
        algorithm, obs_dim, act_dim, n_agents: what it was trained with.
        low, high: the action bounds the mean is clipped into.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = params_path(path)
        with np.load(self.path) as z:
            arrays = {k: z[k] for k in z.files}
        self.model = str(arrays["meta/model"]) if "meta/model" in arrays else "mlp"
        if self.model == "deepsets":
            self.groups = SlotGroups(
                arrays["meta/own_idx"],
                tuple(arrays[f"meta/slot_idx_{g}"] for g in range(int(arrays["meta/groups"]))),
                tuple(arrays[f"meta/mask_idx_{g}"] for g in range(int(arrays["meta/groups"]))))
            self.encoders = [_layers(arrays, f"actor/encoder_{g}_Dense_")
                             for g in range(len(self.groups.slots))]
            self.layers = _layers(arrays, "actor/head/Dense_")
        else:
            self.layers = _layers(arrays, "actor/Dense_")
        if not self.layers:
            raise ValueError(f"{self.path}: no actor weights (actor/Dense_* or actor/head/Dense_*)")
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
        x = np.asarray(obs, np.float64)
        if self.model == "deepsets":
            mean = deepsets_forward(self.encoders, self.layers, self.groups, x, self.activation)
        else:
            mean = mlp_forward(self.layers, x, self.activation)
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
