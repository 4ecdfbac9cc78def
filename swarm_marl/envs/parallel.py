"""The PettingZoo ParallelEnv adapter over one swarm of any registered scenario.

This is the only layer that knows agent names and dicts; everything else (the scenario, action
rules, masks, seeding, rendering) is the batched engine with a batch of one swarm.
"""

from __future__ import annotations

import warnings
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_marl.core._validate import check_choice
from swarm_marl.core.dynamics import heading_vectors
from swarm_marl.envs.batched import RENDER_MODES, BatchedSwarmEnv, EngineView, check_render_mode
from swarm_marl.scenarios import Scenario

__all__ = ["SwarmParallelEnv", "OBS_MODES"]

OBS_MODES = ("flat", "dict")
_SELF_FIELDS_EXCLUDED = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_mask")


class SwarmParallelEnv(EngineView, ParallelEnv):
    """A swarm scenario as a PettingZoo ``ParallelEnv`` (agents ``agent_0`` … ``agent_{n-1}``).

    A thin view over the batched engine (:class:`~swarm_marl.envs.batched.BatchedSwarmEnv`
    with one swarm and no auto-reset): actions are checked, masked and clipped there, with the
    same rules as every other adapter.

    Args:
        scenario: a registered scenario name (see :func:`swarm_marl.scenario_names`) or a
            :class:`~swarm_marl.scenarios.Scenario` instance.
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        obs_mode: ``"flat"`` (one float32 ``Box``, layout in :attr:`observation_layout`) or
            ``"dict"`` (``{"self", "neighbors", "mask"}`` for GNN/attention policies).
        out_of_bounds: what to do with finite actions outside ``[-1, 1]``: ``"clip"`` (clip and
            warn once) or ``"error"``. NaN/inf actions always raise.
        agent_infos: ``False`` (default, lean): each agent's info holds only its safety
            ``cost`` of the step (one float) and the step's other numbers are arrays on the
            env, :attr:`reward_terms` ``{term: (n,)}``, :attr:`costs`, :attr:`cost_terms` and
            :attr:`metrics` (computed only when read); ``True``: every agent's info also holds
            ``reward_terms`` (its own unweighted terms), ``metrics`` (the swarm's metrics: one
            dict, shared by all agents' infos), ``saturated`` and ``saturation_rate``.
        **params: scenario parameters (validated; see the scenario's docstring).

    Attributes:
        engine: the batched engine (one swarm) this view reads.
    """

    metadata = {"render_modes": list(RENDER_MODES), "name": "swarm_v0",
                "is_parallelizable": True, "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "aggregation", render_mode: str | None = None,
                 obs_mode: str = "flat", out_of_bounds: str = "clip", agent_infos: bool = False,
                 **params: Any) -> None:
        self.engine = BatchedSwarmEnv(scenario, num_swarms=1, out_of_bounds=out_of_bounds,
                                      autoreset=False, **params)
        self.scenario = self.engine.scenario
        self.render_mode = check_render_mode(render_mode)
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        if not isinstance(agent_infos, (bool, np.bool_)):
            raise ValueError(f"agent_infos must be a bool, got {agent_infos!r}")
        self.agent_infos = bool(agent_infos)
        self.metadata = dict(self.metadata, name=f"{self.scenario.name}_v{self.scenario.version}")
        p = self.params
        self.possible_agents = [f"agent_{i}" for i in range(p.n_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._action_space = self.engine.action_space
        self._obs_space = self._build_observation_space()
        state_size = 2 * p.n_agents * p.dim + (2 * p.n_agents if self.scenario.unicycle else 0)
        self._state_space = spaces.Box(-np.inf, np.inf, (state_size,), np.float32)

    # -- properties ---------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """Copy of the current positions ``(n, d)``."""
        return self.engine.state.pos[0].copy()

    @property
    def velocities(self) -> np.ndarray:
        """Copy of the velocities applied in the last step ``(n, d)``."""
        return self.engine.state.vel[0].copy()

    @property
    def headings(self) -> np.ndarray | None:
        """Copy of the unicycle headings θ ``(n,)`` in radians, ``[-π, π)``; ``None`` with
        ``dynamics="single_integrator"``. ``reset(options={"initial_headings": (n,)})`` sets
        them."""
        theta = self.engine.state.heading
        return None if theta is None else theta[0].copy()

    @property
    def swarm_state(self):
        """Copy of the full batched :class:`~swarm_marl.scenarios.SwarmState` (batch of 1)."""
        return self.engine.state.copy()

    @property
    def reward_terms(self) -> dict[str, np.ndarray]:
        """The last step's unweighted reward terms ``{term: (n,)}`` (every slot)."""
        return {k: v[0] for k, v in self._last().terms.items()}

    @property
    def metrics(self) -> dict[str, float]:
        """The last step's swarm metrics ``{name: float}``."""
        return self._last().swarm_metrics()[0]

    @property
    def costs(self) -> np.ndarray:
        """The last step's safety cost per agent ``(n,)`` (every slot; 0 for robots that did
        not act), kept out of the reward (docs/theory.md §7.7)."""
        return self._last().cost[0]

    @property
    def cost_terms(self) -> dict[str, np.ndarray]:
        """The last step's cost components ``{name: (n,)}`` (they sum to :attr:`costs`)."""
        return {k: v[0] for k, v in self._last().cost_terms.items()}

    @property
    def episode_cost(self) -> float:
        """The cost summed over the episode's steps and robots so far."""
        return float(self._last().episode_cost[0].sum())

    @property
    def success(self) -> bool:
        """Whether the episode meets the scenario's success criterion now (read it after the
        final step; see the scenario's docstring)."""
        return bool(self.scenario.success(self.engine.state)[0])

    def lambda2(self) -> float:
        """λ2 of the current proximity graph, computed now (never part of a step)."""
        return float(self.engine.lambda2()[0])

    @property
    def np_random(self) -> np.random.Generator:
        """The generator of the starts (seeded by ``reset(seed=...)``)."""
        return self.engine.rngs[0]

    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._action_space

    @property
    def state_space(self) -> spaces.Space:
        """Space of :meth:`state`: all positions then all velocities, flattened (then, with the
        unicycle, every robot's ``(cos θ, sin θ)``)."""
        return self._state_space

    # -- API ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        if seed is not None:
            self.engine.seed(seed)
        obs, _ = self.engine.reset(options=options)
        self.agents = list(self.possible_agents)
        obs = self._pack_obs(obs[0], self.agents)
        return obs, {a: {} for a in self.agents}

    def step(self, actions: Mapping[str, Any]):
        self.engine.state  # noqa: B018  (raises before the first reset)
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        agents = self.agents
        out = self.engine.step(self._actions_to_array(actions)[None])
        full = len(agents) == len(self.possible_agents)
        idx = range(len(agents)) if full else [self._index[a] for a in agents]
        obs = self._pack_obs(out.obs[0], agents)
        reward = out.reward[0].tolist()
        term = out.terminated[0].tolist()
        trunc = bool(out.truncated[0].any())
        rewards = dict(zip(agents, [reward[i] for i in idx])) if not full else dict(zip(agents, reward))
        terminations = dict(zip(agents, [term[i] for i in idx])) if not full else dict(zip(agents, term))
        truncations = dict.fromkeys(agents, trunc)
        cost = out.cost[0].tolist()
        if self.agent_infos:
            metrics = out.swarm_metrics()[0]
            terms = out.agent_terms()[0]
            sat = out.saturated[0].tolist()
            rate = self.engine.saturation_rate[0].tolist()
            infos = {a: {"cost": cost[i], "reward_terms": terms[i], "metrics": metrics,
                         "saturated": sat[i], "saturation_rate": rate[i]}
                     for a, i in zip(agents, idx)}
        else:
            infos = {a: {"cost": cost[i]} for a, i in zip(agents, idx)}
        if out.done[0]:
            self.agents = []
        elif any(term):
            self.agents = [a for a, i in zip(agents, idx) if not term[i]]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state for centralized critics: positions then velocities, float32 (then,
        with the unicycle, every robot's ``(cos θ, sin θ)``)."""
        st = self.engine.state
        parts = [st.pos[0].ravel(), st.vel[0].ravel()]
        if st.heading is not None:
            parts.append(heading_vectors(st.heading[0]).ravel())
        return np.concatenate(parts).astype(np.float32)

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "or 'human' to the constructor", stacklevel=2)
            return None
        return self.engine.render_swarm(0, self.render_mode)

    def close(self) -> None:
        self.engine.close()

    # -- helpers --------------------------------------------------------------------------
    def _last(self):
        if self.engine.last is None:
            raise RuntimeError("no step taken since the last reset()")
        return self.engine.last

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise KeyError(f"unknown agent id {agent!r}; agents are agent_0 … "
                           f"agent_{len(self.possible_agents) - 1}")

    def _actions_to_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        """The action dict as ``(n, action_size)`` (zeros for agents no longer acting); the
        engine checks values (finite, in range) with the rules every adapter shares."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        size = self.scenario.action_size
        agents = self.agents
        if len(actions) == len(agents) == len(self.possible_agents):
            try:
                arr = np.array([actions[a] for a in agents], dtype=np.float64)
            except (KeyError, ValueError):
                arr = None
            if arr is not None and arr.shape == (len(agents), size):
                return arr
        arr = np.zeros((len(self.possible_agents), size))
        live = set(agents)
        for agent, a in actions.items():
            i = self._index.get(agent)
            if i is None:
                raise KeyError(f"unknown agent id {agent!r} in actions")
            if agent not in live:
                raise ValueError(f"action given for {agent!r}, which is done (terminated or "
                                 "truncated); send actions only for env.agents")
            v = np.asarray(a, dtype=np.float64)
            if v.shape != (size,):
                raise ValueError(f"action for {agent!r} must have shape ({size},), got {v.shape}")
            arr[i] = v
        if len(actions) != len(live):
            missing = [a for a in agents if a not in actions]
            raise ValueError(f"missing actions for agents {missing}; every agent in env.agents acts")
        return arr

    def _build_observation_space(self) -> spaces.Space:
        lay = self.scenario.layout
        if self.obs_mode == "flat":
            return spaces.Box(lay.low, lay.high, (lay.size,), np.float32)
        p = self.params
        k, d = p.max_neighbors, p.dim
        self_fields = [f for f in lay.fields if f.name not in _SELF_FIELDS_EXCLUDED]
        lo = np.concatenate([np.full(f.size, f.low, np.float32) for f in self_fields])
        hi = np.concatenate([np.full(f.size, f.high, np.float32) for f in self_fields])
        r, v = p.visibility_radius, p.max_speed
        nb_lo = np.concatenate([np.full((k, d), -r), np.full((k, d), -2 * v)], axis=1).astype(np.float32)
        return spaces.Dict({
            "self": spaces.Box(lo, hi, (lo.size,), np.float32),
            "neighbors": spaces.Box(nb_lo, -nb_lo, (k, 2 * d), np.float32),
            "mask": spaces.MultiBinary(k) if k > 0 else spaces.Box(0, 1, (0,), np.int8),
        })

    def _pack_obs(self, flat: np.ndarray, agents: list[str]):
        """Per-agent observations cut from the swarm's packed ``(n, D)`` float32 array."""
        if self.obs_mode == "flat":
            if len(agents) == len(self.possible_agents):
                return dict(zip(agents, flat))
            return {a: flat[self._index[a]] for a in agents}
        lay = self.scenario.layout
        fields = lay.unflatten(flat)
        self_names = [f.name for f in lay.fields if f.name not in _SELF_FIELDS_EXCLUDED]
        selfv = np.concatenate([flat[:, lay.slices[nm]] for nm in self_names], axis=1)
        nb = np.concatenate([fields["neighbor_rel_pos"], fields["neighbor_rel_vel"]], axis=-1)
        mask = fields["neighbor_mask"].astype(np.int8)
        return {a: {"self": selfv[self._index[a]], "neighbors": nb[self._index[a]],
                    "mask": mask[self._index[a]]} for a in agents}


