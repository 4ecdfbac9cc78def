"""A policy trained by :mod:`train.jax_ppo`, as a numpy function for :mod:`train.evaluate`.

``python -m train.evaluate --policies jax:PATH`` (PATH: a run folder or its ``params.npz``)
builds :class:`JaxPolicy` from the saved weights and acts with the deterministic action: the
mean of the Gaussian, clipped into the action bounds the policy was trained with. The forward
pass is plain numpy (no JAX needed to evaluate), the same layers as the trainer's flax modules
(tested against them): ``--model mlp``'s dense layers, ``--model deepsets``'s per-slot encoder,
masked sum over slots and dense head (:func:`slot_groups` splits the observation for both), or
``--model equivariant``'s weighted sum of the observation's vectors (:func:`vector_groups`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

__all__ = ["JaxPolicy", "SlotGroups", "VectorGroups", "deepsets_forward", "equivariant_combine",
           "equivariant_forward", "equivariant_inputs", "load", "mlp_forward", "params_path",
           "policy_label", "saturate_norm", "slot_groups", "vector_groups"]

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


#: the hidden activations of train.jax_ppo's ``--activation``, in numpy
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0)}


def mlp_forward(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray,
                activation: str = "tanh") -> np.ndarray:
    """Dense layers ``x @ W + b`` with ``activation`` between them (none after the last)."""
    act = ACTIVATIONS[activation]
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


def _groups(layout) -> list[tuple[object, list]]:
    """``[(mask field, member fields)]`` of the layout's slot groups (see :func:`slot_groups`)."""
    fields = list(layout.fields)
    out = []
    for f in fields:
        if not (f.name.endswith("_mask") and len(f.shape) == 1):
            continue
        k, stem = f.shape[0], f.name[:-len("_mask")]
        members = [g for g in fields if g.name != f.name and g.name.startswith(stem)
                   and g.shape and g.shape[0] == k
                   and (len(g.shape) == 2 or (len(g.shape) == 1 and k > 1))]
        if members:
            out.append((f, members))
    if not out:
        raise ValueError("the observation has no slot group (a '<stem>_mask' field of shape (K,) "
                         "with fields '<stem>...' of K slots): --model deepsets and equivariant "
                         "need one; use --model mlp")
    return out


def _idx(layout, name: str) -> np.ndarray:
    sl = layout.slices[name]
    return np.arange(sl.start, sl.stop, dtype=np.int64)


def _own_fields(layout, groups) -> list:
    used = {f.name for m, members in groups for f in (m, *members)}
    return [f for f in layout.fields if f.name not in used]


def _concat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)


def slot_groups(layout) -> SlotGroups:
    """The observation's slot groups, read from its ``ObservationLayout``.

    A group is named by a ``<stem>_mask`` field of shape ``(K,)``; its members are the other
    fields whose name starts with the stem and whose first axis has the K slots (``(K, F)``, or
    ``(K,)`` when K > 1): ``neighbor_rel_pos``, ``neighbor_rel_vel`` with ``neighbor_mask``;
    rendezvous' ``messages`` and ``message_weights`` with ``message_mask``. Every other field
    (own velocity, counts, goal or path features) is the robot's own."""
    groups = _groups(layout)
    slots = [np.concatenate([_idx(layout, g.name).reshape(m.shape[0], -1) for g in members],
                            axis=1) for m, members in groups]
    own = _concat([_idx(layout, f.name) for f in _own_fields(layout, groups)])
    return SlotGroups(own, tuple(x.astype(np.int64) for x in slots),
                      tuple(_idx(layout, m.name) for m, _ in groups))


class VectorGroups(NamedTuple):
    """Index arrays into the flat observation for ``--model equivariant``.

    The vectors are the layout's fields marked ``vector`` (world-frame vectors of d entries,
    ``ObsField.vector``); everything else is a scalar feature.

    Attributes:
        own_vec: ``(V, d)`` the robot's own vectors (velocity, goal direction, ...).
        own_scalar: ``(S,)`` its own scalar features (counts, distances, path-frame values).
        slot_vec: per slot group, ``(W, K, d)``: the vectors of slot k (a neighbour's relative
            position and velocity).
        slot_scalar: per group, ``(K, F)``: the slot's scalar features (may be F = 0).
        masks: per group, ``(K,)``: slot k's fill flag.
    """

    own_vec: np.ndarray
    own_scalar: np.ndarray
    slot_vec: tuple[np.ndarray, ...]
    slot_scalar: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]


def vector_groups(layout, dim: int) -> VectorGroups:
    """The observation split into vectors and scalars for ``--model equivariant`` (the slot
    groups of :func:`slot_groups`; the fields with ``vector`` set must have ``dim`` entries per
    row)."""
    groups = _groups(layout)

    def is_vec(f) -> bool:
        if getattr(f, "vector", False) and f.shape[-1] != dim:
            raise ValueError(f"observation field {f.name!r} is marked vector but its rows have "
                             f"{f.shape[-1]} entries, not dim = {dim}")
        return bool(getattr(f, "vector", False))

    own = _own_fields(layout, groups)
    own_vec = [_idx(layout, f.name).reshape(-1, dim) for f in own if is_vec(f)]
    slot_vec, slot_scalar = [], []
    for m, members in groups:
        k = m.shape[0]
        slot_vec.append(np.stack([_idx(layout, f.name).reshape(k, dim) for f in members
                                  if is_vec(f)]).astype(np.int64)
                        if any(is_vec(f) for f in members) else np.zeros((0, k, dim), np.int64))
        scal = [_idx(layout, f.name).reshape(k, -1) for f in members if not is_vec(f)]
        slot_scalar.append(np.concatenate(scal, axis=1).astype(np.int64) if scal
                           else np.zeros((k, 0), np.int64))
    if not own_vec and not any(v.shape[0] for v in slot_vec):
        raise ValueError("the observation has no world-frame vector field (ObsField.vector): "
                         "--model equivariant has nothing to rotate; use --model deepsets")
    return VectorGroups(np.concatenate(own_vec).astype(np.int64) if own_vec
                        else np.zeros((0, dim), np.int64),
                        _concat([_idx(layout, f.name) for f in own if not is_vec(f)]),
                        tuple(slot_vec), tuple(slot_scalar),
                        tuple(_idx(layout, m.name) for m, _ in groups))


def _pair_dots(a, b=None):
    """Dot products over the last axis: of every pair i < j of ``a``'s vectors (axis -2), or of
    every vector of ``a`` with every vector of ``b``; flattened on the last axis."""
    if b is None:
        n = a.shape[-2]
        i, j = np.triu_indices(n, 1)
        return (a[..., i, :] * a[..., j, :]).sum(-1)
    d = (a[..., :, None, :] * b[..., None, :, :]).sum(-1)
    return d.reshape(d.shape[:-2] + (a.shape[-2] * b.shape[-2],))


def equivariant_inputs(xp, groups: VectorGroups, x):
    """The rotation-invariant features and the vectors of ``--model equivariant``, computed the
    same way by numpy (``xp=np``) and by jax.numpy: ``(own_inv, [slot_inv], own_vec,
    [slot_vec], [mask])`` with ``own_inv (..., I)``, ``slot_inv (..., K, J)``, ``own_vec (..., V,
    d)``, ``slot_vec (..., K, W, d)``, ``mask (..., K)``.

    Invariants: the scalars, the length of every vector, the dot product of every pair of the
    robot's vectors, of every pair of a slot's vectors, and of a slot's vectors with the
    robot's."""
    own_vec = x[..., groups.own_vec]
    own_inv = xp.concatenate([x[..., groups.own_scalar], xp.sqrt((own_vec ** 2).sum(-1)),
                              _pair_dots(own_vec)], axis=-1)
    slot_inv, slot_vec, masks = [], [], []
    for vec_idx, sc_idx, m_idx in zip(groups.slot_vec, groups.slot_scalar, groups.masks):
        v = xp.moveaxis(x[..., vec_idx], -3, -2)  # (..., K, W, d)
        k = m_idx.shape[0]
        o = xp.broadcast_to(own_vec[..., None, :, :], own_vec.shape[:-2] + (k,) + own_vec.shape[-2:])
        slot_inv.append(xp.concatenate([x[..., sc_idx], xp.sqrt((v ** 2).sum(-1)),
                                        _pair_dots(v), _pair_dots(v, o)], axis=-1))
        slot_vec.append(v)
        masks.append(x[..., m_idx])
    return own_inv, slot_inv, own_vec, slot_vec, masks


def saturate_norm(xp, u):
    """``u tanh(|u|) / |u|`` over the last axis (the same in numpy, ``xp=np``, and jax.numpy):
    the direction kept, the length squashed below 1, smooth and rotation-equivariant
    (``--saturate-mean`` of train.jax_ppo)."""
    r = xp.sqrt((u ** 2).sum(-1, keepdims=True) + 1e-12)  # > 0: a finite gradient at u = 0
    return u * (xp.tanh(r) / r)


def equivariant_combine(xp, own_coef, slot_coef, own_vec, slot_vec, masks):
    """The action mean: ``Σ_f γ_f v_f + Σ_groups Σ_k m_k Σ_f α_kf p_kf / K`` from the robot's
    coefficients ``own_coef (..., V)`` and each slot's ``slot_coef (..., K, W)``."""
    out = (own_coef[..., None] * own_vec).sum(-2)
    for a, v, m in zip(slot_coef, slot_vec, masks):
        out = out + (m[..., None, None] * a[..., None] * v).sum((-3, -2)) / m.shape[-1]
    return out


def _encode_pool(layers, h, mask, activation: str):
    """One slot group through its encoder (``activation`` after every layer): the codes
    ``(..., K, C)`` and their sum over the filled slots divided by K ``(..., C)``."""
    act = ACTIVATIONS[activation]
    for w, b in layers:
        h = act(h @ w + b)
    return h, (h * mask[..., None]).sum(-2) / mask.shape[-1]


def equivariant_forward(encoders, trunk, own_out, pairs, groups: VectorGroups, x,
                        activation: str = "tanh"):
    """The ``--model equivariant`` network in numpy (the flax module of train.jax_ppo, tested
    against it): each slot's invariants through its group's encoder, the codes summed over the
    filled slots and divided by K (the context); the robot's invariants and the contexts
    through the ``trunk`` (``activation`` after every layer); a dense ``own_out`` gives one
    coefficient per own vector; each slot's code with the trunk's output through its group's
    ``pairs`` layers gives one coefficient per slot vector; the mean is
    :func:`equivariant_combine` of them. Rotating (or reflecting) every vector of the
    observation rotates the mean the same way; the order of the slots and what the empty ones
    hold do not matter."""
    act = ACTIVATIONS[activation]
    own_inv, slot_inv, own_vec, slot_vec, masks = equivariant_inputs(np, groups, x)
    codes, parts = [], [own_inv]
    for layers, h, m in zip(encoders, slot_inv, masks):
        code, pooled = _encode_pool(layers, h, m, activation)
        codes.append(code)
        parts.append(pooled)
    z = np.concatenate(parts, axis=-1)
    for w, b in trunk:
        z = act(z @ w + b)
    own_coef = z @ own_out[0] + own_out[1]
    slot_coef = []
    for layers, h in zip(pairs, codes):
        if layers is None:  # a group without vectors (e.g. messages) only feeds the context
            slot_coef.append(np.zeros(h.shape[:-1] + (0,)))
            continue
        zz = np.broadcast_to(z[..., None, :], h.shape[:-1] + z.shape[-1:])
        slot_coef.append(mlp_forward(layers, np.concatenate([h, zz], axis=-1), activation))
    return equivariant_combine(np, own_coef, slot_coef, own_vec, slot_vec, masks)


def deepsets_forward(encoders: list[list[tuple[np.ndarray, np.ndarray]]],
                     head: list[tuple[np.ndarray, np.ndarray]], groups: SlotGroups,
                     x: np.ndarray, activation: str = "tanh") -> np.ndarray:
    """The ``--model deepsets`` network: each group's slots through its encoder (``activation``
    after every layer), summed over the filled slots and divided by K, concatenated after the
    own features, then the dense ``head``."""
    parts = [x[..., groups.own]]
    for layers, idx, mask in zip(encoders, groups.slots, groups.masks):
        parts.append(_encode_pool(layers, x[..., idx], x[..., mask], activation)[1])
    return mlp_forward(head, np.concatenate(parts, axis=-1), activation)


class JaxPolicy:
    """The saved actor of one :mod:`train.jax_ppo` run.

    Attributes:
        path: the ``params.npz`` read.
        model: ``mlp``, ``deepsets`` or ``equivariant`` (files written before the option:
            ``mlp``).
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
        elif self.model == "equivariant":
            n = int(arrays["meta/groups"])
            self.vgroups = VectorGroups(
                arrays["meta/own_vec_idx"], arrays["meta/own_scalar_idx"],
                tuple(arrays[f"meta/slot_vec_idx_{g}"] for g in range(n)),
                tuple(arrays[f"meta/slot_scalar_idx_{g}"] for g in range(n)),
                tuple(arrays[f"meta/mask_idx_{g}"] for g in range(n)))
            self.encoders = [_layers(arrays, f"actor/encoder_{g}_Dense_") for g in range(n)]
            self.layers = _layers(arrays, "actor/trunk_Dense_")
            self.own_out = ((np.asarray(arrays["actor/own_out/kernel"], np.float64),
                             np.asarray(arrays["actor/own_out/bias"], np.float64))
                            if "actor/own_out/kernel" in arrays
                            else (np.zeros((self.layers[-1][1].shape[0], 0)), np.zeros(0)))
            # None: a group without vectors, which has no pair network
            self.pairs = [_layers(arrays, f"actor/pair_{g}/Dense_") or None for g in range(n)]
        else:
            self.layers = _layers(arrays, "actor/Dense_")
        if not self.layers:
            raise ValueError(f"{self.path}: no actor weights (actor/Dense_*, actor/head/Dense_* or "
                             "actor/trunk_Dense_*)")
        self.algorithm = str(arrays["meta/algorithm"])
        self.activation = str(arrays["meta/activation"])
        self.obs_dim = int(arrays["meta/obs_dim"])
        self.act_dim = int(arrays["meta/act_dim"])
        self.n_agents = int(arrays["meta/n_agents"])
        self.saturate_mean = bool(arrays.get("meta/saturate_mean", False))
        self.low = np.asarray(arrays["meta/action_low"], np.float64)
        self.high = np.asarray(arrays["meta/action_high"], np.float64)
        self.label = policy_label(self.path)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions ``(..., act_dim)`` float32 for observations ``(..., obs_dim)``."""
        x = np.asarray(obs, np.float64)
        if self.model == "deepsets":
            mean = deepsets_forward(self.encoders, self.layers, self.groups, x, self.activation)
        elif self.model == "equivariant":
            mean = equivariant_forward(self.encoders, self.layers, self.own_out, self.pairs,
                                       self.vgroups, x, self.activation)
        else:
            mean = mlp_forward(self.layers, x, self.activation)
        if self.saturate_mean:
            mean = saturate_norm(np, mean)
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
