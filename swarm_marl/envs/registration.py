"""Registration of every scenario with PettingZoo's and Gymnasium's registries.

Called once on ``import swarm_marl``:

* PettingZoo (where the installed version has a registry, ``pettingzoo.register``):
  ``pettingzoo.make("parallel", "SwarmMARL/aggregation-v1", n_agents=10)`` and the ``"aec"`` form;
* Gymnasium: ``gymnasium.make("SwarmMARL/Aggregation-v1", n_agents=10)``, the centralized
  single-agent view (:class:`~swarm_marl.envs.central.CentralizedSwarmEnv`).

Ids carry the scenario's version (bumped whenever dynamics, observations, rewards, defaults or
terminations change); every version stays registered (``-v0`` keeps the earlier defaults).
"""

from __future__ import annotations

from functools import partial

from swarm_marl.scenarios import get_scenario, scenario_names, scenario_versions

__all__ = ["register_all", "gym_id", "pettingzoo_id"]

NAMESPACE = "SwarmMARL"


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _split(scenario: str) -> tuple[str, int]:
    cls = get_scenario(scenario)
    return cls.name, cls.version


def gym_id(scenario: str) -> str:
    """The Gymnasium id of a scenario's centralized view, e.g. ``SwarmMARL/Aggregation-v1``
    (``scenario`` is a name, the latest version, or ``name_vN``)."""
    name, version = _split(scenario)
    return f"{NAMESPACE}/{_camel(name)}-v{version}"


def pettingzoo_id(scenario: str) -> str:
    """The PettingZoo registry id of a scenario, e.g. ``SwarmMARL/aggregation-v1``."""
    name, version = _split(scenario)
    return f"{NAMESPACE}/{name}-v{version}"


def register_all() -> None:
    """Register every version of every scenario (idempotent)."""
    import gymnasium

    from swarm_marl.envs import factory

    for base in scenario_names():
        for version in scenario_versions(base):
            name = f"{base}_v{version}"
            gid = gym_id(name)
            if gid not in gymnasium.registry:
                gymnasium.register(id=gid, entry_point="swarm_marl.envs.central:CentralizedSwarmEnv",
                                   kwargs={"scenario": name}, disable_env_checker=False)
            try:
                import pettingzoo

                registries = {"parallel": pettingzoo.parallel_registry,
                              "aec": pettingzoo.aec_registry}
            except (ImportError, AttributeError):  # pettingzoo without a registry (< 1.27)
                continue
            pid = pettingzoo_id(name)
            for kind, fn in (("parallel", factory.parallel_env), ("aec", factory.env)):
                if pid not in registries[kind]:
                    pettingzoo.register(kind, pid, entry_point=partial(fn, name))
