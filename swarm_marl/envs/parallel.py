"""The PettingZoo ParallelEnv adapter over one swarm of any registered scenario.

This is the only layer that knows agent names and dicts; the physics is the scenario's
batched :meth:`~swarm_marl.scenarios.Scenario.step` with a batch of one swarm.
"""

from __future__ import annotations

import warnings
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_marl.core._validate import check_choice, check_int
from swarm_marl.scenarios import Scenario, get_scenario

__all__ = ["SwarmParallelEnv", "OBS_MODES"]

OBS_MODES = ("flat", "dict")
OUT_OF_BOUNDS = ("clip", "error")
_SELF_FIELDS_EXCLUDED = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_mask")


class SwarmParallelEnv(ParallelEnv):
    """A swarm scenario as a PettingZoo ``ParallelEnv`` (agents ``agent_0`` … ``agent_{n-1}``).

    Args:
        scenario: a registered scenario name (see :func:`swarm_marl.scenario_names`) or a
            :class:`~swarm_marl.scenarios.Scenario` instance.
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        obs_mode: ``"flat"`` (one float32 ``Box``, layout in :attr:`observation_layout`) or
            ``"dict"`` (``{"self", "neighbors", "mask"}`` for GNN/attention policies).
        out_of_bounds: what to do with finite actions outside ``[-1, 1]``: ``"clip"`` (clip and
            warn once) or ``"error"``. NaN/inf actions always raise.
        **params: scenario parameters (validated; see the scenario's docstring).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "name": "swarm_v0",
                "is_parallelizable": True, "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "aggregation", render_mode: str | None = None,
                 obs_mode: str = "flat", out_of_bounds: str = "clip", **params: Any) -> None:
        if isinstance(scenario, Scenario):
            if params:
                scenario = type(scenario)(scenario.params, **params)
            self.scenario = scenario
        else:
            self.scenario = get_scenario(scenario)(**params)
        if render_mode is not None:
            check_choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        self.render_mode = render_mode
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        self.out_of_bounds = check_choice("out_of_bounds", out_of_bounds, OUT_OF_BOUNDS)
        self.metadata = dict(self.metadata, name=f"{self.scenario.name}_v{self.scenario.version}")
        p = self.params
        self.possible_agents = [f"agent_{i}" for i in range(p.n_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._max_cycles = p.max_cycles
        lo, hi = self.scenario.action_bounds()
        self._action_space = spaces.Box(lo, hi, (self.scenario.action_size,), np.float32)
        self._act_low = lo.astype(np.float64)
        self._act_high = hi.astype(np.float64)
        self._obs_space = self._build_observation_space()
        self._state_space = spaces.Box(-np.inf, np.inf, (2 * p.n_agents * p.dim,), np.float32)
        self._rng: np.random.Generator | None = None
        self._state = None
        self._graph = None
        self._sat_count = np.zeros(p.n_agents)
        self._warned_clip = False
        self._renderer = None

    # -- properties ---------------------------------------------------------------------
    @property
    def params(self):
        """The scenario's validated parameters."""
        return self.scenario.params

    @property
    def observation_layout(self):
        """Named slices of the flat observation (see :class:`~swarm_marl.scenarios.ObservationLayout`)."""
        return self.scenario.layout

    @property
    def max_cycles(self) -> int:
        """Episode length in steps; settable (PettingZoo's test-suite sets it)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._max_cycles = check_int("max_cycles", value, low=1)

    @property
    def positions(self) -> np.ndarray:
        """Copy of the current positions ``(n, d)``."""
        return self._require_state().pos[0].copy()

    @property
    def velocities(self) -> np.ndarray:
        """Copy of the velocities applied in the last step ``(n, d)``."""
        return self._require_state().vel[0].copy()

    @property
    def swarm_state(self):
        """Copy of the full batched :class:`~swarm_marl.scenarios.SwarmState` (batch of 1)."""
        return self._require_state().copy()

    @property
    def np_random(self) -> np.random.Generator:
        """The env's own generator (seeded by ``reset(seed=...)``)."""
        if self._rng is None:
            self._rng = np.random.default_rng()
        return self._rng

    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._action_space

    @property
    def state_space(self) -> spaces.Space:
        """Space of :meth:`state`: all positions then all velocities, flattened."""
        return self._state_space

    # -- API ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        known = {"initial_positions"}
        unknown = sorted(set(options) - known)
        if unknown:
            warnings.warn(f"reset() ignores unknown options {unknown}; known: {sorted(known)}",
                          stacklevel=2)
            options = {k: v for k, v in options.items() if k in known}
        state, graph, fields = self.scenario.reset(self.np_random, 1, options)
        self._state, self._graph = state, graph
        self._sat_count[:] = 0
        self.agents = list(self.possible_agents)
        obs = self._pack_obs(fields)
        infos = {a: {} for a in self.agents}
        return obs, infos

    def step(self, actions: Mapping[str, Any]):
        state = self._require_state()
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        act = self._actions_to_array(actions)
        res = self.scenario.step(state, act[None], self.np_random)
        self._state, self._graph = res.state, res.graph
        agents = self.agents
        idx = [self._index[a] for a in agents]
        obs = self._pack_obs(res.obs, agents)
        reward = res.reward[0].tolist()
        rewards = {a: reward[i] for a, i in zip(agents, idx)}
        term = res.terminated[0] | ~res.state.alive[0]
        truncate = int(res.state.t[0]) >= self._max_cycles
        terminations = {a: bool(term[i]) for a, i in zip(agents, idx)}
        truncations = {a: truncate for a in agents}
        sat = res.saturated[0]
        self._sat_count += sat
        metrics = {k: _scalar(v[0]) for k, v in res.metrics.items()}
        names = list(res.terms)
        values = np.stack([res.terms[k][0] for k in names], axis=-1).tolist()
        sat_l = sat.tolist()
        steps = float(res.state.t[0])
        rate = (self._sat_count / steps).tolist()
        infos = {a: {"reward_terms": dict(zip(names, values[i])), "metrics": metrics,
                     "saturated": sat_l[i], "saturation_rate": rate[i]}
                 for a, i in zip(agents, idx)}
        self.agents = [a for a, i in zip(agents, idx) if not (term[i] or truncate)]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state for centralized critics: positions then velocities, float32."""
        st = self._require_state()
        return np.concatenate([st.pos[0].ravel(), st.vel[0].ravel()]).astype(np.float32)

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "or 'human' to the constructor", stacklevel=2)
            return None
        from swarm_marl.render import SwarmRenderer

        if self._renderer is None:
            self._renderer = SwarmRenderer(self.scenario, mode=self.render_mode)
        st = self._require_state()
        return self._renderer.draw(st, self._graph, index=0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers --------------------------------------------------------------------------
    def _require_state(self):
        if self._state is None:
            raise RuntimeError("call reset() before step(), state() or reading positions")
        return self._state

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise KeyError(f"unknown agent id {agent!r}; agents are agent_0 … "
                           f"agent_{len(self.possible_agents) - 1}")

    def _actions_to_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        p = self.params
        size = self.scenario.action_size
        arr = np.zeros((p.n_agents, size))
        live = self._live_set()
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
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(f"missing actions for agents {missing}; every agent in env.agents acts")
        if not np.isfinite(arr).all():
            bad = [self.possible_agents[i] for i in np.nonzero(~np.isfinite(arr).all(axis=1))[0]]
            raise ValueError(f"actions must be finite; got NaN/inf for {bad}")
        if (arr < self._act_low).any() or (arr > self._act_high).any():
            if self.out_of_bounds == "error":
                raise ValueError("actions must lie inside the action space (motion part in "
                                 "[-1, 1]; out_of_bounds='error')")
            if not self._warned_clip:
                warnings.warn("actions outside the action space are clipped (out_of_bounds='clip')",
                              stacklevel=3)
                self._warned_clip = True
            np.clip(arr, self._act_low, self._act_high, out=arr)
        return arr

    def _live_set(self):
        if len(self.agents) == len(self.possible_agents):
            return self._index
        return set(self.agents)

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

    def _pack_obs(self, fields: Mapping[str, np.ndarray], agents: list[str] | None = None):
        agents = self.agents if agents is None else agents
        lay = self.scenario.layout
        flat = lay.flatten(fields)[0]
        if self.obs_mode == "flat":
            if len(agents) == len(self.possible_agents):
                return dict(zip(agents, flat))
            return {a: flat[self._index[a]] for a in agents}
        self_names = [f.name for f in lay.fields if f.name not in _SELF_FIELDS_EXCLUDED]
        selfv = np.concatenate([flat[:, lay.slices[nm]] for nm in self_names], axis=1)
        nb = np.concatenate([fields["neighbor_rel_pos"][0], fields["neighbor_rel_vel"][0]],
                            axis=-1).astype(np.float32)
        mask = fields["neighbor_mask"][0].astype(np.int8)
        return {a: {"self": selfv[self._index[a]], "neighbors": nb[self._index[a]],
                    "mask": mask[self._index[a]]} for a in agents}

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_renderer"] = None
        return d


def _scalar(v):
    v = v.item() if hasattr(v, "item") else v
    return v
