"""BenchMARL tasks for every scenario, over the native TorchRL env.

``SwarmTask`` is a BenchMARL ``Task`` enum (``AGGREGATION``, ``OBSTACLES``, ``PATH_FOLLOWING``,
``RENDEZVOUS``) whose ``TaskClass`` (:class:`SwarmTaskClass`) builds
:func:`swarm_marl.torchrl_env` with the scenario's parameters as the task config::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from swarm_marl.envs.benchmarl_tasks import SwarmTask

    task = SwarmTask.AGGREGATION.get_task({"n_agents": 10, "max_cycles": 200})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
               seed=0, config=ExperimentConfig.get_from_yaml()).run()

``get_task()`` without a config (or ``get_from_yaml()`` without a path) gives the task
defaults: the scenario's, with its ``LEARNER_PARAMS`` on top (``message_bound=10`` on
``rendezvous``, :data:`swarm_marl.scenarios.rendezvous.LEARNER_MESSAGE_BOUND`: BenchMARL's
squashed Gaussians would otherwise broadcast messages of ~1e6). ``get_from_yaml(path)`` reads a YAML file of
scenario parameters; a config's own values override the task defaults. Actions are
continuous (``[-1, 1]``, the velocity command, plus the broadcast message on ``rendezvous``:
the message is learned like the rest of the action, so the policy learns what to send over the
directed communication graph).

What the policy sees: ``("agents", "observation")`` only, the robot's local observation.
Positions and velocities (``("agents", "pos")``, ``("agents", "vel")``; with unicycles the
headings ``("agents", "heading")``, observed as the ``heading`` field) are in the env's output
but not in the task's observation spec, so an MLP policy never takes them as input; a GNN can
still build the visibility graph from them (:func:`gnn_config`: ``topology="from_pos"``,
``position_key="pos"``, ``edge_radius`` = the visibility radius, relative positions as edge
features, absolute positions excluded from the node features; without a compiled radius
search in torch_geometric the edges come from :func:`radius_edges`). The reward terms
(``("agents", "info", <term>)``) are the info spec, logged by BenchMARL, and never stored in
its replay buffers.

BenchMARL imports torch, torchrl and hydra: this module is imported only by code that asks
for it (``pip install 'swarm-marl[benchmarl]'``).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Callable

from benchmarl.environments.common import Task, TaskClass
from torchrl.envs import EnvBase

from swarm_marl.scenarios import get_scenario

__all__ = ["SwarmTask", "SwarmTaskClass", "gnn_config", "radius_edges"]

#: keys of the env's agent group that are not observations of the robot
NOT_OBSERVED = ("pos", "vel", "heading", "info", "cost")


class SwarmTaskClass(TaskClass):
    """A swarm_marl scenario as a BenchMARL task (``self.name`` is the enum member's name)."""

    @property
    def scenario(self) -> str:
        """The registered scenario name (``AGGREGATION`` -> ``"aggregation"``)."""
        return self.name.lower()

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError(f"swarm_marl task {self.name} has continuous actions only; set "
                             "prefer_continuous_actions=True or use a continuous algorithm")
        import swarm_marl

        config = copy.deepcopy(dict(self.config))
        scenario = self.scenario
        return lambda: swarm_marl.torchrl_env(scenario, num_swarms=num_envs, device=device,
                                              seed=seed, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        return int(env.max_cycles)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _group_spec(self, env: EnvBase, keep) -> Any:
        """The env's unbatched observation spec cut to the agent group's keys ``keep(key)``
        (the root swarm metrics are no input to any policy)."""
        spec = env.full_observation_spec_unbatched.clone()
        groups = self.group_map(env)
        for key in list(spec.keys()):
            if key not in groups:
                del spec[key]
        for group in groups:
            for key in list(spec[group].keys()):
                if not keep(key):
                    del spec[(group, key)]
        return spec

    def observation_spec(self, env: EnvBase):
        return self._group_spec(env, lambda key: key not in NOT_OBSERVED)

    def info_spec(self, env: EnvBase):
        return self._group_spec(env, lambda key: key == "info")

    def state_spec(self, env: EnvBase):
        return None

    def action_mask_spec(self, env: EnvBase):
        return None

    def action_spec(self, env: EnvBase):
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "swarm_marl"


class SwarmTask(Task):
    """The four scenarios as BenchMARL tasks (config: the scenario's parameters)."""

    AGGREGATION = None
    OBSTACLES = None
    PATH_FOLLOWING = None
    RENDEZVOUS = None

    @staticmethod
    def associated_class():
        return SwarmTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with ``config`` as its scenario parameters, on top of the scenario's
        ``LEARNER_PARAMS`` (``None``: the task defaults)."""
        merged = {**get_scenario(self.name.lower()).LEARNER_PARAMS, **dict(config or {})}
        return self.associated_class()(name=self.name, config=merged)

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with the scenario parameters in the YAML file ``path``, on top of the
        scenario's ``LEARNER_PARAMS`` (``None``: the task defaults)."""
        if path is None:
            return self.get_task({})
        from benchmarl.utils import _read_yaml_config

        return self.get_task(_read_yaml_config(str(Path(path).resolve())))


def radius_edges(pos, batch, r: float, loop: bool = False, **_ignored):
    """Edges ``[2, E]`` (source, target) between nodes of the same graph within distance ``r``.

    A dense, pure-torch equivalent of ``torch_geometric.nn.pool.radius_graph`` for graphs of
    equal size (BenchMARL batches every env's N robots as one graph): used by
    :class:`SwarmGnn` when torch_geometric has no compiled radius search (``pyg-lib`` or
    ``torch-cluster``, which have no wheels on PyPI). O(N²) memory per graph.
    """
    import torch

    counts = torch.bincount(batch)
    n = int(counts[0])
    if not bool((counts == n).all()):
        raise ValueError("radius_edges needs graphs of equal size")
    g = counts.numel()
    p = pos.reshape(g, n, -1)
    diff = p[:, :, None, :] - p[:, None, :, :]
    adj = (diff * diff).sum(-1) <= float(r) * float(r)
    if not loop:
        adj &= ~torch.eye(n, dtype=torch.bool, device=pos.device)
    gi, tgt, src = adj.nonzero(as_tuple=True)
    return torch.stack([gi * n + src, gi * n + tgt])


def _gnn_classes():
    """``SwarmGnn`` and ``SwarmGnnConfig``, built on first use (BenchMARL's GNN needs PyG)."""
    global SwarmGnn, SwarmGnnConfig
    if "SwarmGnn" in globals():
        return SwarmGnn, SwarmGnnConfig
    from dataclasses import dataclass

    import torch_geometric
    import torch_geometric.nn.pool as pool
    from benchmarl.models.gnn import Gnn, GnnConfig

    class SwarmGnn(Gnn):
        """BenchMARL's ``Gnn``; with ``topology="from_pos"`` and no compiled radius search in
        torch_geometric, the visibility graph comes from :func:`radius_edges` (the same edge
        set), swapped in for ``radius_graph`` only for the duration of a forward pass."""

        def _forward(self, tensordict):
            if self.topology != "from_pos" or torch_geometric.typing.WITH_RADIUS:
                return super()._forward(tensordict)
            original = pool.radius_graph
            pool.radius_graph = radius_edges
            try:
                return super()._forward(tensordict)
            finally:
                pool.radius_graph = original

    @dataclass
    class SwarmGnnConfig(GnnConfig):
        """``GnnConfig`` whose model is :class:`SwarmGnn`."""

        @staticmethod
        def associated_class():
            return SwarmGnn

    globals().update(SwarmGnn=SwarmGnn, SwarmGnnConfig=SwarmGnnConfig)
    return SwarmGnn, SwarmGnnConfig


#: the message-passing layers :func:`gnn_config` builds (``layer=``), each one PyG class
GNN_LAYERS = ("gatv2", "graphconv", "transformer")


def gnn_config(visibility_radius: float, dim: int = 2, layer: str = "transformer",
               **overrides: Any):
    """BenchMARL GNN config for a decentralized policy on the visibility graph.

    Edges join robots within ``visibility_radius`` (built from ``("agents", "pos")`` at every
    forward pass) and the absolute positions are kept out of the node features, so every
    robot's output depends only on its own observation and those of the robots it sees.
    ``layer`` picks the message passing (BenchMARL passes the relative positions and their norm
    as edge features to the layers that take them):

    * ``"gatv2"`` (``GATv2Conv``): a robot's output is an attention-weighted *average* of the
      transformed features of itself and its neighbours; the edge features enter the attention
      weights only;
    * ``"graphconv"`` (``GraphConv``, BenchMARL's default layer, mean aggregation):
      ``W1 x_i + W2 mean_j x_j``, no edge features;
    * ``"transformer"`` (``TransformerConv``, the default): ``W1 x_i + sum_j a_ij (W2 x_j +
      W3 e_ij)``: a robot's own features pass through their own weight and the relative
      positions enter the messages.

    With an MLP head, IPPO on ``aggregation`` (seed 100, 130,000 frames) learns with the
    transformer and graphconv layers and not with gatv2, whose averaging mixes a robot's own
    observation into its neighbours' (docs/tuning.md, seventh pass).
    """
    from torch_geometric.nn import conv

    if layer not in GNN_LAYERS:
        raise ValueError(f"layer must be one of {', '.join(GNN_LAYERS)}, got {layer!r}")
    gnn_class, gnn_kwargs = {"gatv2": (conv.GATv2Conv, {}),
                             "graphconv": (conv.GraphConv, {"aggr": "mean"}),
                             "transformer": (conv.TransformerConv, {})}[layer]
    _, config_cls = _gnn_classes()
    kw = dict(topology="from_pos", self_loops=False, gnn_class=gnn_class, gnn_kwargs=gnn_kwargs,
              position_key="pos", pos_features=dim, velocity_key=None, vel_features=0,
              exclude_pos_from_node_features=True, edge_radius=float(visibility_radius))
    kw.update(overrides)
    return config_cls(**kw)
