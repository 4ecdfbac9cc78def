"""BenchMARL's MAPPO and IPPO with the one PPO option its 1.5 loss does not expose.

``MappoConfig`` / ``IppoConfig`` here are BenchMARL's configs plus ``normalize_advantage``
(torchrl's ``ClipPPOLoss(normalize_advantage=True)``: each minibatch's advantages are
standardised before the clipped objective, as SB3's PPO does). BenchMARL 1.5 builds the loss
with ``normalize_advantage=False``; MAPPO then stays at the level of ``random`` on
``aggregation`` (the measurement is in :mod:`train.benchmark`'s docstring). The classes keep
BenchMARL's names (``Mappo``, ``Ippo``) so that run folders and marl-eval JSON name the
algorithm as BenchMARL does, and live at module level so that BenchMARL can pickle the
experiment's config.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Type

from benchmarl.algorithms import ippo as _ippo
from benchmarl.algorithms import mappo as _mappo

__all__ = ["IppoConfig", "MappoConfig", "from_benchmarl"]


class _NormalizedAdvantage:
    """Mixin: pops ``normalize_advantage`` from the config and sets it on the PPO loss."""

    def __init__(self, normalize_advantage: bool, **kwargs) -> None:
        super().__init__(**kwargs)
        self.normalize_advantage = bool(normalize_advantage)

    def _get_loss(self, *args, **kwargs):
        loss, flag = super()._get_loss(*args, **kwargs)
        loss.normalize_advantage = self.normalize_advantage
        return loss, flag


class Mappo(_NormalizedAdvantage, _mappo.Mappo):
    """BenchMARL's MAPPO with ``normalize_advantage``."""


class Ippo(_NormalizedAdvantage, _ippo.Ippo):
    """BenchMARL's IPPO with ``normalize_advantage``."""


@dataclass
class MappoConfig(_mappo.MappoConfig):
    """BenchMARL's ``MappoConfig`` plus ``normalize_advantage`` (default True)."""

    normalize_advantage: bool = True

    @staticmethod
    def associated_class() -> Type[Mappo]:
        return Mappo


@dataclass
class IppoConfig(_ippo.IppoConfig):
    """BenchMARL's ``IppoConfig`` plus ``normalize_advantage`` (default True)."""

    normalize_advantage: bool = True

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
