"""Registration of every scenario with PettingZoo's and Gymnasium's registries.

Called once on ``import swarm_marl``:

* PettingZoo (where the installed version has a registry, ``pettingzoo.register``):
  ``pettingzoo.make("parallel", "SwarmMARL/aggregation-v0", n_agents=10)`` and the ``"aec"`` form;
* Gymnasium: ``gymnasium.make("SwarmMARL/Aggregation-v0", n_agents=10)``, the centralized
  single-agent view (:class:`~swarm_marl.envs.central.CentralizedSwarmEnv`).

Ids carry the scenario's version (bumped whenever dynamics, observations or rewards change).
"""

from __future__ import annotations

from functools import partial

from swarm_marl.scenarios import get_scenario, scenario_names

__all__ = ["register_all", "gym_id", "pettingzoo_id"]

NAMESPACE = "SwarmMARL"


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def gym_id(scenario: str) -> str:
    """The Gymnasium id of a scenario's centralized view, e.g. ``SwarmMARL/Aggregation-v0``."""
    return f"{NAMESPACE}/{_camel(scenario)}-v{get_scenario(scenario).version}"


def pettingzoo_id(scenario: str) -> str:
    """The PettingZoo registry id of a scenario, e.g. ``SwarmMARL/aggregation-v0``."""
    return f"{NAMESPACE}/{scenario}-v{get_scenario(scenario).version}"


def register_all() -> None:
    """Register every scenario (idempotent)."""
    import gymnasium

    from swarm_marl.envs import factory

    for name in scenario_names():
        gid = gym_id(name)
        if gid not in gymnasium.registry:
            gymnasium.register(id=gid, entry_point="swarm_marl.envs.central:CentralizedSwarmEnv",
                               kwargs={"scenario": name}, disable_env_checker=False)
        try:
            import pettingzoo

            registries = {"parallel": pettingzoo.parallel_registry, "aec": pettingzoo.aec_registry}
        except (ImportError, AttributeError):  # pettingzoo without a registry (< 1.27)
            continue
        pid = pettingzoo_id(name)
        for kind, fn in (("parallel", factory.parallel_env), ("aec", factory.env)):
            if pid not in registries[kind]:
                pettingzoo.register(kind, pid, entry_point=partial(fn, name))
