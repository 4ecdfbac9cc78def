"""A centralized single-agent Gymnasium view of a scenario (joint observation and action).

``gymnasium.make("SwarmMARL/Aggregation-v0", n_agents=10)`` gives one ``gymnasium.Env`` whose
observation is every robot's local observation concatenated (robot-major), whose action is
every robot's action concatenated, and whose reward is the team's mean (or sum) reward. It is
the same physics as the multi-agent envs (the scenario's batched step with one swarm); use it
with single-agent libraries such as plain SB3.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_marl.core._validate import check_choice
from swarm_marl.scenarios import Scenario, get_scenario

__all__ = ["CentralizedSwarmEnv"]


class CentralizedSwarmEnv(gym.Env):
    """One swarm as a single-agent ``gymnasium.Env``.

    Args:
        scenario: registered scenario name or a :class:`~swarm_marl.scenarios.Scenario`.
        team_reward: ``"mean"`` (default) or ``"sum"`` of the per-robot rewards.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        **params: scenario parameters (validated).

    Observation: ``Box`` of shape ``(n · obs_dim,)``; robot i's local observation is the slice
    ``[i·obs_dim, (i+1)·obs_dim)`` (layout: ``env.unwrapped.observation_layout``). Failed robots'
    slices are zero. Action: ``Box`` of shape ``(n · action_size,)``, robot i's action likewise.
    Episode end: terminated when every robot has terminated or failed; truncated at ``max_cycles``.
    Info: ``metrics`` (swarm metrics), ``reward_terms`` (each term's mean over robots).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "aggregation", team_reward: str = "mean",
                 render_mode: str | None = None, **params: Any) -> None:
        if isinstance(scenario, Scenario):
            self.scenario = type(scenario)(scenario.params, **params) if params else scenario
        else:
            self.scenario = get_scenario(scenario)(**params)
        self.team_reward = check_choice("team_reward", team_reward, ("mean", "sum"))
        if render_mode is not None:
            check_choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        self.render_mode = render_mode
        p = self.scenario.params
        lay = self.scenario.layout
        n = p.n_agents
        self.observation_space = spaces.Box(np.tile(lay.low, n), np.tile(lay.high, n),
                                            (n * lay.size,), np.float32)
        lo, hi = self.scenario.action_bounds()
        self.action_space = spaces.Box(np.tile(lo, n), np.tile(hi, n),
                                       (n * self.scenario.action_size,), np.float32)
        self._state = None
        self._graph = None
        self._renderer = None

    @property
    def observation_layout(self):
        """Per-robot layout of each ``obs_dim`` slice."""
        return self.scenario.layout

    @property
    def params(self):
        return self.scenario.params

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        state, graph, fields = self.scenario.reset(self.np_random, 1, options)
        self._state, self._graph = state, graph
        return self._joint_obs(fields, state), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        p = self.scenario.params
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action must be finite (no NaN or inf)")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        res = self.scenario.step(self._state, a.reshape(1, p.n_agents, -1), self.np_random)
        self._state, self._graph = res.state, res.graph
        alive = res.state.alive[0]
        live = alive & ~res.terminated[0]
        rew = res.reward[0][alive]
        reward = float(rew.mean() if self.team_reward == "mean" else rew.sum()) if rew.size else 0.0
        terminated = not live.any()
        truncated = int(res.state.t[0]) >= p.max_cycles
        info = {"metrics": {k: v[0].item() for k, v in res.metrics.items()},
                "reward_terms": {k: float(v[0][alive].mean()) if alive.any() else 0.0
                                 for k, v in res.terms.items()}}
        if self.render_mode == "human":
            self.render()
        return self._joint_obs(res.obs, res.state), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None")
            return None
        from swarm_marl.render import SwarmRenderer

        if self._renderer is None:
            self._renderer = SwarmRenderer(self.scenario, mode=self.render_mode)
        return self._renderer.draw(self._state, self._graph, index=0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _joint_obs(self, fields, state) -> np.ndarray:
        flat = self.scenario.layout.flatten(fields)[0]
        flat *= state.alive[0][:, None]
        return flat.reshape(-1)
