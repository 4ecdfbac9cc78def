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
from swarm_marl.envs.batched import RENDER_MODES, BatchedSwarmEnv, EngineView, check_render_mode
from swarm_marl.scenarios import Scenario

__all__ = ["CentralizedSwarmEnv"]


class CentralizedSwarmEnv(EngineView, gym.Env):
    """One swarm as a single-agent ``gymnasium.Env`` (a view over the batched engine, B = 1).

    Args:
        scenario: registered scenario name or a :class:`~swarm_marl.scenarios.Scenario`.
        team_reward: ``"mean"`` (default) or ``"sum"`` of the rewards of the robots that acted
            in the step (robots that terminated or failed earlier no longer act nor count).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        out_of_bounds: ``"clip"`` (default, warns once) or ``"error"`` for actions outside the
            action space; NaN/inf always raise (the rules every adapter shares).
        **params: scenario parameters (validated).

    Observation: ``Box`` of shape ``(n · obs_dim,)``; robot i's local observation is the slice
    ``[i·obs_dim, (i+1)·obs_dim)`` (layout: ``env.unwrapped.observation_layout``). The slices of
    robots that finished (terminated or failed) are zero. Action: ``Box`` of shape
    ``(n · action_size,)``, robot i's action likewise; the actions of finished robots are
    ignored. Episode end: terminated when every robot has terminated or failed; truncated at
    ``max_cycles``. Info: ``metrics`` (swarm metrics), ``reward_terms`` (each term's mean over
    the robots that acted).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(self, scenario: str | Scenario = "aggregation", team_reward: str = "mean",
                 render_mode: str | None = None, out_of_bounds: str = "clip",
                 **params: Any) -> None:
        self.engine = BatchedSwarmEnv(scenario, num_swarms=1, out_of_bounds=out_of_bounds,
                                      autoreset=False, **params)
        self.scenario = self.engine.scenario
        self.team_reward = check_choice("team_reward", team_reward, ("mean", "sum"))
        self.render_mode = check_render_mode(render_mode)
        p = self.scenario.params
        lay = self.scenario.layout
        n = p.n_agents
        self.observation_space = spaces.Box(np.tile(lay.low, n), np.tile(lay.high, n),
                                            (n * lay.size,), np.float32)
        lo, hi = self.scenario.action_bounds()
        self.action_space = spaces.Box(np.tile(lo, n), np.tile(hi, n),
                                       (n * self.scenario.action_size,), np.float32)

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.engine.seed(seed)
        obs, _ = self.engine.reset(options=options)
        return self._joint_obs(obs), {}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        self.engine.state  # noqa: B018  (raises before the first reset)
        out = self.engine.step(a.reshape(1, self.scenario.params.n_agents, -1))
        acted = out.active[0]
        rew = out.reward[0][acted]
        reward = float(rew.mean() if self.team_reward == "mean" else rew.sum()) if rew.size else 0.0
        truncated = bool(out.truncated[0].any())
        terminated = bool(out.done[0]) and not truncated
        info = {"metrics": out.swarm_metrics()[0],
                "reward_terms": {k: float(v[0][acted].mean()) if acted.any() else 0.0
                                 for k, v in out.terms.items()}}
        if self.render_mode == "human":
            self.render()
        return self._joint_obs(out.obs), reward, terminated, truncated, info

    def lambda2(self) -> float:
        """λ2 of the current proximity graph, computed now (never part of a step)."""
        return float(self.engine.lambda2()[0])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None")
            return None
        return self.engine.render_swarm(0, self.render_mode)

    def close(self) -> None:
        self.engine.close()

    def _joint_obs(self, obs: np.ndarray) -> np.ndarray:
        flat = obs[0] * self.engine.active[0][:, None]
        return flat.reshape(-1).astype(np.float32, copy=False)
