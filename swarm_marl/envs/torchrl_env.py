"""A native TorchRL environment over the batched engine, laid out like TorchRL's ``VmasEnv``.

``swarm_marl.torchrl_env("aggregation", num_swarms=B, n_agents=N)`` is a
``torchrl.envs.EnvBase`` with ``batch_size=[B]`` whose one step is one batched step of the
engine (:class:`~swarm_marl.envs.batched.BatchedSwarmEnv`): no loop over swarms or agents, no
PettingZoo dicts. Code written for ``VmasEnv`` runs unchanged: one group,
``env.group_map == {"agents": ["agent_0", ..., "agent_{N-1}"]}``, and the keys

==============================================  ===============  ==============================
key                                             shape            meaning
==============================================  ===============  ==============================
``("agents", "observation")``                   ``[B, N, D]``    each robot's local observation
                                                                 (float32; layout:
                                                                 ``env.observation_layout``)
``("agents", "action")``                        ``[B, N, A]``    actions in ``[-1, 1]`` (motion;
                                                                 plus the scenario's extra
                                                                 channels, e.g. a message)
``("agents", "reward")``                        ``[B, N, 1]``    weighted reward (0 for robots
                                                                 that finished earlier)
``("agents", "done")``, ``("agents",            ``[B, N, 1]``    per robot: its episode ended
"terminated")``                                                  (it terminated, failed, or the
                                                                 swarm was truncated)
``"done"``, ``"terminated"``, ``"truncated"``   ``[B, 1]``       per swarm (truncated: at
                                                                 ``max_cycles``)
``("agents", "cost")``                          ``[B, N, 1]``    the safety cost of the step (0
                                                                 for robots that did not act;
                                                                 never part of the reward)
``("agents", "info", <term>)``                  ``[B, N, 1]``    each unweighted reward term
``("info", <metric>)``                          ``[B, 1]``       with ``swarm_metrics=True``:
                                                                 the swarm metrics (radius,
                                                                 min distance, components, …)
``("agents", "pos")``, ``("agents", "vel")``    ``[B, N, d]``    robot positions and velocities
                                                                 (float32), for building a
                                                                 visibility graph (e.g. a GNN's
                                                                 ``from_pos`` topology); **not**
                                                                 part of the observation
``("agents", "heading")``                       ``[B, N, 1]``    unicycle headings θ (radians,
                                                                 float32; only with
                                                                 ``dynamics="unicycle"``)
==============================================  ===============  ==============================

Partial resets follow TorchRL's ``"_reset"`` mask (``[B, 1]``): only those swarms are reset,
each from its own generator. ``env.reset(options={...})`` passes the engine's reset options
(``initial_positions``, with the unicycle ``initial_headings``; see
:meth:`swarm_marl.envs.batched.BatchedSwarmEnv.reset`).
``env.set_seed(s)`` re-seeds the engine (swarm ``b`` draws from
``SeedSequence(s).spawn(B)[b]``, as on every route), so the same seed and actions give the
same trajectories as the PettingZoo, Gymnasium and SB3 views. ``env.lambda2()`` computes λ2
of each swarm's current graph on request.

Device: the engine runs on the CPU (numpy, optionally numba). On ``device="cpu"`` the
observation and done tensors share memory with the engine's arrays (no copy); with
``device="cuda"`` every output is moved to the GPU and actions are moved back, while the state
stays on the CPU.

torch, tensordict and torchrl are imported only when this module is imported (the
:func:`swarm_marl.torchrl_env` factory imports it on first call).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_marl.envs.batched import BatchedSwarmEnv, EngineView, check_render_mode
from swarm_marl.scenarios import Scenario

__all__ = ["GROUP", "SwarmTorchRLEnv", "torchrl_env"]

#: the name of the one agent group (as ``VmasEnv`` names it)
GROUP = "agents"


def _new_td(items: dict, batch_size: torch.Size, device) -> TensorDict:
    """A TensorDict of already-checked entries (tensordict's unchecked constructor if present)."""
    unsafe = getattr(TensorDict, "_new_unsafe", None)
    if unsafe is not None:
        return unsafe(items, batch_size=batch_size, device=device)
    return TensorDict(items, batch_size=batch_size, device=device)  # pragma: no cover


def torchrl_env(scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                device: Any = "cpu", seed: int | None = None, swarm_metrics: bool = False,
                **config: Any) -> "SwarmTorchRLEnv":
    """The scenario as a batched TorchRL ``EnvBase`` (``batch_size=[num_swarms]``).

    Args:
        scenario: a registered scenario name (:func:`swarm_marl.scenario_names`) or instance.
        num_swarms: number of independent swarms B (>= 1): the env's batch size.
        device: where the output tensors live (``"cpu"`` or a CUDA device; the state stays on
            the CPU).
        seed: root seed (``None``: fresh entropy); ``env.set_seed`` re-seeds later.
        swarm_metrics: also output the swarm metrics under ``("info", <metric>)`` every step
            (off by default: a step then computes none of them; ``env.engine.last.metrics``
            has them on request).
        **config: scenario parameters (``n_agents``, ``max_cycles``, ``reward_weights``, …) and
            ``out_of_bounds`` (``"clip"``, the default, or ``"error"``).

    Example::

        env = swarm_marl.torchrl_env("aggregation", num_swarms=64, n_agents=10, seed=0)
        td = env.rollout(100)            # td["next", "agents", "reward"]: [64, 100, 10, 1]
    """
    return SwarmTorchRLEnv(scenario, num_swarms=num_swarms, device=device, seed=seed,
                           swarm_metrics=swarm_metrics, **config)


class SwarmTorchRLEnv(EngineView, EnvBase):
    """B swarms of one scenario as a TorchRL ``EnvBase`` (see the module docstring)."""

    def __init__(self, scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                 device: Any = "cpu", seed: int | None = None, swarm_metrics: bool = False,
                 **config: Any) -> None:
        if not isinstance(swarm_metrics, (bool, np.bool_)):
            raise ValueError(f"swarm_metrics must be a bool, got {swarm_metrics!r}")
        engine = BatchedSwarmEnv(scenario, num_swarms=num_swarms, seed=seed, autoreset=False,
                                 **config)
        super().__init__(device=device, batch_size=torch.Size([engine.num_swarms]))
        self.engine = engine
        self.scenario = engine.scenario
        n = engine.n_agents
        self.n_agents = n
        self.agent_names = [f"agent_{i}" for i in range(n)]
        self.group_map = {GROUP: list(self.agent_names)}
        self._cpu = self.device is None or torch.device(self.device).type == "cpu"
        names = self._probe_metric_names()
        self._metric_names = names if swarm_metrics else []
        self._make_specs()

    # -- specs --------------------------------------------------------------------------
    def _probe_metric_names(self) -> list[str]:
        """The metric names a step reports (fixed by the scenario and its parameters)."""
        probe = BatchedSwarmEnv(self.scenario, num_swarms=1, seed=0, autoreset=False)
        probe.reset()
        out = probe.step(np.zeros((1, self.n_agents, probe.action_size)))
        self._term_names = list(out.terms)
        return list(out.metrics)

    def _make_specs(self) -> None:
        e, dev = self.engine, self.device
        b, n, d = e.num_swarms, e.n_agents, e.dim
        lay = e.observation_layout
        low = torch.as_tensor(np.broadcast_to(lay.low, (b, n, lay.size)).copy())
        high = torch.as_tensor(np.broadcast_to(lay.high, (b, n, lay.size)).copy())
        lo, hi = e.action_space.low, e.action_space.high
        a_low = torch.as_tensor(np.broadcast_to(lo, (b, n, e.action_size)).copy())
        a_high = torch.as_tensor(np.broadcast_to(hi, (b, n, e.action_size)).copy())
        info = Composite({k: Unbounded((b, n, 1), device=dev) for k in self._term_names},
                         shape=(b, n), device=dev)
        group_obs = Composite({
            "observation": Bounded(low, high, (b, n, lay.size), device=dev, dtype=torch.float32),
            "pos": Unbounded((b, n, d), device=dev),
            "vel": Unbounded((b, n, d), device=dev),
            **({"heading": Unbounded((b, n, 1), device=dev)} if self.scenario.unicycle else {}),
            "info": info,
            "cost": Unbounded((b, n, 1), device=dev),
        }, shape=(b, n), device=dev)
        metrics = Composite({k: Unbounded((b, 1), device=dev) for k in self._metric_names},
                            shape=(b,), device=dev)
        root = {GROUP: group_obs, **({"info": metrics} if self._metric_names else {})}
        self.observation_spec = Composite(root, shape=(b,), device=dev)
        self.action_spec = Composite({GROUP: Composite({
            "action": Bounded(a_low, a_high, (b, n, e.action_size), device=dev,
                              dtype=torch.float32)}, shape=(b, n), device=dev)}, shape=(b,),
            device=dev)
        self.reward_spec = Composite({GROUP: Composite({
            "reward": Unbounded((b, n, 1), device=dev)}, shape=(b, n), device=dev)},
            shape=(b,), device=dev)
        flag = lambda *shape: Categorical(2, shape, dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite({
            "done": flag(b, 1), "terminated": flag(b, 1), "truncated": flag(b, 1),
            GROUP: Composite({"done": flag(b, n, 1), "terminated": flag(b, n, 1)},
                             shape=(b, n), device=dev),
        }, shape=(b,), device=dev)

    # -- properties ---------------------------------------------------------------------
    @property
    def num_swarms(self) -> int:
        return self.engine.num_swarms

    def lambda2(self) -> torch.Tensor:
        """λ2 of each swarm's current proximity graph ``[B]``, computed now."""
        return self._out(self.engine.lambda2().astype(np.float32))

    # -- EnvBase hooks --------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.engine.seed(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        e = self.engine
        mask = None if tensordict is None else tensordict.get("_reset", None)
        # env.reset(options={...}): the engine's reset options (initial_positions, ...)
        options = kwargs.get("options")
        if mask is None or e._state is None:
            e.reset(options=options)
        else:
            idx = np.flatnonzero(mask.reshape(e.num_swarms, -1).any(-1).cpu().numpy())
            if len(idx) == e.num_swarms:
                e.reset(options=options)
            elif len(idx):
                e.reset_swarms(idx, options)
        finished = e.finished
        zeros_b = np.zeros((e.num_swarms, 1), bool)
        agent_done = finished[..., None]
        group = {"observation": e.obs, "done": agent_done,
                 "terminated": e.terminated_mask[..., None],
                 "cost": np.zeros((e.num_swarms, self.n_agents, 1), np.float32)}
        group.update(self._state_entries())
        if e.last is not None:
            group["info"] = self._terms_td(e.last)
        else:
            group["info"] = {k: np.zeros((e.num_swarms, self.n_agents, 1), np.float32)
                             for k in self._term_names}
        out = {GROUP: group, "done": zeros_b, "terminated": zeros_b.copy(),
               "truncated": zeros_b.copy(), **self._metrics_entries(e.last)}
        return self._td(out)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        e = self.engine
        action = tensordict.get((GROUP, "action"))
        act = action.detach()
        act = (act if act.device.type == "cpu" else act.cpu()).numpy()
        out = e.step(act)
        finished = e.finished
        truncated = out.truncated.any(axis=-1) & out.done
        terminated = out.done & ~truncated
        agent_term = e.terminated_mask[..., None]
        group = {"observation": out.obs,
                 "reward": out.reward[..., None].astype(np.float32),
                 "done": finished[..., None], "terminated": agent_term,
                 "cost": out.cost[..., None].astype(np.float32),
                 "info": self._terms_td(out)}
        group.update(self._state_entries())
        td = {GROUP: group, "done": out.done[:, None], "terminated": terminated[:, None],
              "truncated": truncated[:, None], **self._metrics_entries(out)}
        return self._td(td)

    # -- helpers --------------------------------------------------------------------------
    def _state_entries(self) -> dict[str, np.ndarray]:
        st = self.engine.state
        out = {"pos": st.pos.astype(np.float32), "vel": st.vel.astype(np.float32)}
        if st.heading is not None:
            out["heading"] = st.heading[..., None].astype(np.float32)
        return out

    def _terms_td(self, out) -> dict[str, np.ndarray]:
        return {k: out.terms[k][..., None].astype(np.float32) for k in self._term_names}

    def _metrics_entries(self, out) -> dict[str, dict[str, np.ndarray]]:
        """``{"info": {metric: (B, 1)}}`` with ``swarm_metrics=True``, else nothing (no metric
        is computed)."""
        if not self._metric_names:
            return {}
        b = self.engine.num_swarms
        if out is None:
            return {"info": {k: np.zeros((b, 1), np.float32) for k in self._metric_names}}
        return {"info": {k: np.asarray(out.metrics[k], np.float32).reshape(b, 1)
                         for k in self._metric_names}}

    def _out(self, x: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(x))
        return t if self._cpu else t.to(self.device, non_blocking=True)

    def _td(self, source: dict) -> TensorDict:
        """Nested dict of numpy arrays -> TensorDict laid out like the specs (no copies on CPU).

        The shapes are right by construction (the specs are built from the same engine), so
        the tensordicts are assembled without tensordict's per-entry validation.
        """
        b, n = self.engine.num_swarms, self.n_agents
        sizes = {(b,): torch.Size((b,)), (b, n): torch.Size((b, n))}
        device = None if self.device is None else torch.device(self.device)

        def build(d: dict, batch) -> TensorDict:
            items = {}
            for k, v in d.items():
                if isinstance(v, dict):
                    sub_batch = (b, n) if k == GROUP or batch == (b, n) else (b,)
                    items[k] = build(v, sub_batch)
                else:
                    items[k] = self._out(v)
            return _new_td(items, sizes[batch], device)

        return build(source, (b,))

    def render(self, mode: str = "rgb_array", env_index: int = 0):
        """Swarm ``env_index`` as an ``uint8 (H, W, 3)`` image (``rgb_array``) or in a window."""
        check_render_mode(mode)
        return self.engine.render_swarm(env_index, mode)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.engine.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (f"SwarmTorchRLEnv({self.scenario.name!r}, num_swarms={self.num_swarms}, "
                f"n_agents={self.n_agents}, device={self.device})")
