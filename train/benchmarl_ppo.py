"""BenchMARL's MAPPO and IPPO with the PPO options its 1.5 configs do not expose.

``MappoConfig`` / ``IppoConfig`` here are BenchMARL's configs plus

* ``normalize_advantage`` (torchrl's ``ClipPPOLoss(normalize_advantage=True)``: each
  minibatch's advantages are standardised before the clipped objective, as SB3's PPO does).
  BenchMARL 1.5 builds the loss with ``normalize_advantage=False``; MAPPO then stays at the
  level of ``random`` on ``aggregation`` (the measurement is in :mod:`train.benchmark`'s
  docstring);
* ``orthogonal_init``: SB3's initialisation of the policy and the critic (``ActorCriticPolicy``
  with ``ortho_init=True``): every linear layer of their MLPs orthogonal with gain √2, the
  policy's output layer with gain 0.01 and the critic's with gain 1, every bias 0
  (:func:`orthogonal_init_`). Off: PyTorch's default init, as BenchMARL;
* ``state_independent_std``: the Gaussian's scale is ``exp(log_std)``, one learned parameter
  per action entry initialised at ``log_std_init`` (SB3's ``DiagGaussianDistribution``, 0),
  in place of BenchMARL's state-dependent scale from the second half of the policy's logits
  (:class:`StateIndependentScale`). Off: BenchMARL's ``NormalParamExtractor``.

Adam's ε is BenchMARL's ``ExperimentConfig.adam_eps`` (train.benchmark's ``--adam-eps``).
The classes keep BenchMARL's names (``Mappo``, ``Ippo``) so that run folders and marl-eval
JSON name the algorithm as BenchMARL does, and live at module level so that BenchMARL can
pickle the experiment's config.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from typing import Type

import torch
from benchmarl.algorithms import ippo as _ippo
from benchmarl.algorithms import mappo as _mappo
from benchmarl.models.mlp import Mlp
from tensordict.nn import TensorDictModule
from tensordict.nn.distributions import NormalParamExtractor
from torch import nn

__all__ = ["IppoConfig", "MappoConfig", "StateIndependentScale", "from_benchmarl",
           "orthogonal_init_", "HIDDEN_GAIN", "POLICY_OUTPUT_GAIN", "CRITIC_OUTPUT_GAIN"]

#: SB3's orthogonal gains (``ActorCriticPolicy._build``): hidden layers, the policy's output
#: (the Gaussian's mean), the critic's output
HIDDEN_GAIN, POLICY_OUTPUT_GAIN, CRITIC_OUTPUT_GAIN = math.sqrt(2), 0.01, 1.0


def _linear_layers(mlp: Mlp) -> list[tuple[nn.Parameter, nn.Parameter | None, bool]]:
    """``(weight, bias, is_output)`` of every linear layer of a BenchMARL ``Mlp``: the layers
    of each torchrl ``MLP`` inside it (a ``MultiAgentMLP``'s stacked ``params``, or one ``MLP``
    per agent) are its entries ``<i>.weight``, input to output by ``i``; ``is_output`` marks
    the last of each."""
    params = dict(mlp.named_parameters())
    nets: dict[str, dict[int, nn.Parameter]] = {}
    for name, w in params.items():
        m = re.fullmatch(r"(.*?)(\d+)\.weight", name)
        if m and w.ndim >= 2:
            nets.setdefault(m.group(1), {})[int(m.group(2))] = w
    return [(net[i], params.get(f"{prefix}{i}.bias"), i == max(net))
            for prefix, net in nets.items() for i in sorted(net)]


def orthogonal_init_(module: nn.Module, output_gain: float) -> int:
    """SB3's init of every BenchMARL ``Mlp`` in ``module``, in place: each linear weight matrix
    orthogonal with gain :data:`HIDDEN_GAIN`, the output layer of the last ``Mlp`` (the
    module's output) with ``output_gain``, biases 0. Weights stacked over agents
    (``share_params=False``) are initialised per agent. Other layers (a GNN's) keep their init.
    Returns the number of weight matrices initialised (0: ``module`` holds no ``Mlp``)."""
    mlps = [m for m in module.modules() if isinstance(m, Mlp)]
    count = 0
    with torch.no_grad():
        for i, mlp in enumerate(mlps):
            for w, b, is_output in _linear_layers(mlp):
                gain = output_gain if is_output and i == len(mlps) - 1 else HIDDEN_GAIN
                for mat in w.view(-1, *w.shape[-2:]):
                    nn.init.orthogonal_(mat, gain=gain)
                    count += 1
                if b is not None:
                    b.zero_()
    return count


class StateIndependentScale(nn.Module):
    """The Gaussian's ``(loc, scale)`` from the policy's logits with a state-independent scale:
    ``loc`` is the first half of the logits (BenchMARL's layout, ``2 × action size`` entries)
    and ``scale = exp(log_std)``, one learned parameter per action entry shared by every robot
    and state (SB3's ``DiagGaussianDistribution``). The second half of the logits is not read
    (its weights get no gradient)."""

    def __init__(self, action_size: int, log_std_init: float = 0.0) -> None:
        super().__init__()
        self.log_std = nn.Parameter(torch.full((action_size,), float(log_std_init)))

    def forward(self, logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, _ = logits.chunk(2, -1)
        return loc, self.log_std.exp().expand_as(loc)


def _input_keys(net: nn.Module) -> tuple[list, set]:
    """The tensordict entries ``net`` and every module inside it read, and the leaf names that
    a GNN model looks up by name (its ``position_key`` / ``velocity_key``: the robots'
    positions and velocities, which no ``in_keys`` lists)."""
    keys, leaves = list(net.in_keys), set()
    for m in net.modules():
        inner = getattr(m, "in_keys", None)
        if isinstance(inner, (list, tuple)):
            keys.extend(inner)
        leaves.update(k for k in (getattr(m, "position_key", None),
                                  getattr(m, "velocity_key", None)) if k)
    return keys, leaves


def loss_keys(loss, batch) -> list:
    """The entries of ``batch`` that torchrl's ``ClipPPOLoss`` ``loss`` reads once the
    advantage is in it: the inputs of the actor and the critic and of every module inside them
    (a GNN's positions and velocities included), the action, its log-prob at collection, the
    advantage, the value target and the value; only those ``batch`` holds (the inner modules
    also name entries they compute themselves, e.g. the Gaussian's ``loc``)."""
    (actor, a_leaves), (critic, c_leaves) = (_input_keys(loss.actor_network),
                                             _input_keys(loss.critic_network))
    have = list(batch.keys(True, True))
    keys = [*actor, *critic,
            *(getattr(loss.tensor_keys, k) for k in
              ("action", "sample_log_prob", "advantage", "value_target", "value")),
            *(k for k in have if isinstance(k, tuple) and k[0] != "next"
              and k[-1] in a_leaves | c_leaves)]
    have = set(have)
    return [k for k in dict.fromkeys(keys) if k in have]


class _SB3Options:
    """Mixin: pops the options of this module from the config, sets ``normalize_advantage`` on
    the PPO loss, and applies the init and the scale to the modules BenchMARL builds."""

    def __init__(self, normalize_advantage: bool, orthogonal_init: bool,
                 state_independent_std: bool, log_std_init: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.normalize_advantage = bool(normalize_advantage)
        self.orthogonal_init = bool(orthogonal_init)
        self.state_independent_std = bool(state_independent_std)
        self.log_std_init = float(log_std_init)

    def _get_loss(self, *args, **kwargs):
        loss, flag = super()._get_loss(*args, **kwargs)
        loss.normalize_advantage = self.normalize_advantage
        return loss, flag

    def _get_policy_for_loss(self, group, model_config, continuous):
        policy = super()._get_policy_for_loss(group, model_config, continuous)
        if self.state_independent_std and continuous:
            extractors = [m for m in policy.modules() if isinstance(m, TensorDictModule)
                          and isinstance(m.module, NormalParamExtractor)]
            if len(extractors) != 1:  # BenchMARL's layout changed: fail rather than ignore
                raise RuntimeError(f"expected one NormalParamExtractor in {group}'s policy, "
                                   f"found {len(extractors)}")
            size = self.action_spec[group, "action"].shape[-1]
            extractors[0].module = StateIndependentScale(size, self.log_std_init).to(self.device)
        if self.orthogonal_init and not orthogonal_init_(policy, POLICY_OUTPUT_GAIN):
            raise ValueError("orthogonal_init needs an MLP in the policy (a bare GNN has none)")
        return policy

    def get_critic(self, group):
        critic = super().get_critic(group)
        if self.orthogonal_init:
            orthogonal_init_(critic, CRITIC_OUTPUT_GAIN)
        return critic

    def process_batch(self, group, batch):
        """BenchMARL's (GAE over the batch), then only the entries the loss reads
        (:func:`loss_keys`): the replay buffer then stores, and every minibatch gathers and the
        loss clones, 6 entries in place of about 30 (positions, velocities, costs, the next
        observations, the collection's logits...). The minibatches are the same rows, so
        training is the same to the bit; a gradient step costs about 1 ms less
        (docs/tuning.md, fourth pass)."""
        batch = super().process_batch(group, batch)
        return batch.select(*loss_keys(self.get_loss_and_updater(group)[0], batch))


class Mappo(_SB3Options, _mappo.Mappo):
    """BenchMARL's MAPPO with the options of this module."""


class Ippo(_SB3Options, _ippo.Ippo):
    """BenchMARL's IPPO with the options of this module."""


@dataclass
class MappoConfig(_mappo.MappoConfig):
    """BenchMARL's ``MappoConfig`` plus ``normalize_advantage`` (default True),
    ``orthogonal_init``, ``state_independent_std`` (default False) and ``log_std_init``."""

    normalize_advantage: bool = True
    orthogonal_init: bool = False
    state_independent_std: bool = False
    log_std_init: float = 0.0

    @staticmethod
    def associated_class() -> Type[Mappo]:
        return Mappo


@dataclass
class IppoConfig(_ippo.IppoConfig):
    """BenchMARL's ``IppoConfig`` plus ``normalize_advantage`` (default True),
    ``orthogonal_init``, ``state_independent_std`` (default False) and ``log_std_init``."""

    normalize_advantage: bool = True
    orthogonal_init: bool = False
    state_independent_std: bool = False
    log_std_init: float = 0.0

    @staticmethod
    def associated_class() -> Type[Ippo]:
        return Ippo


def from_benchmarl(base, **overrides):
    """The config of this module matching BenchMARL's ``base`` (a ``MappoConfig`` or
    ``IppoConfig``, e.g. from ``get_from_yaml()``), with its values and ``overrides``."""
    cls = {_mappo.MappoConfig: MappoConfig, _ippo.IppoConfig: IppoConfig}.get(type(base))
    if cls is None:
        raise TypeError(f"base must be BenchMARL's MappoConfig or IppoConfig, got {type(base)}")
    values = {f.name: getattr(base, f.name) for f in fields(base)}
    unknown = set(overrides) - {f.name for f in fields(cls)}
    if unknown:
        raise TypeError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
    return cls(**{**values, **overrides})
