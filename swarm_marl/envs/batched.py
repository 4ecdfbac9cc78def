"""B independent swarms of one scenario stepped together: the batched core of the SB3 adapter.

:class:`BatchedSwarmEnv` owns a :class:`~swarm_marl.scenarios.SwarmState` of shape
``(B, N, d)`` and advances all swarms with **one** call of the scenario's pure
:meth:`~swarm_marl.scenarios.Scenario.step` (no Python loop over swarms or agents in a step).
It adds what belongs to an adapter and not to a scenario (STYLE.md practice 7): a time limit
(``max_cycles``) per swarm, per-swarm auto-reset, episode returns and lengths, action checks.

Randomness: swarm ``b`` draws its starts from its own generator
``np.random.default_rng(np.random.SeedSequence(seed).spawn(B)[b])``. A spawned child's stream
depends only on ``(seed, b)``, so swarm ``b``'s sequence of episodes is the same for every
``B > b`` and independent of the other swarms. Stochastic fault options (random failures,
sensing or actuation noise, :mod:`swarm_marl.core.faults`) draw their per-step noise for the
whole batch from one more generator, ``SeedSequence(seed, spawn_key=(NOISE_KEY,))`` (one batched
draw per step), so with those options a swarm's trajectory depends on B too (its starts
still do not). ``seed=None`` draws fresh OS entropy (never a fixed seed);
:attr:`BatchedSwarmEnv.seed_entropy` records it so such a run can be replayed.

Agent slots are fixed: agent ``i`` of swarm ``b`` is always ``[b, i]``. An agent whose episode
ends before its swarm's (it terminated, or died: ``alive`` became false) stays in its slot and
is *inactive* until the swarm resets: its actions are ignored (zero velocity, as the PettingZoo
adapter does for agents no longer in ``env.agents``) and its rewards are 0. A swarm's episode
ends when every agent has finished or at ``max_cycles`` steps; the swarm is then reset at once,
and :attr:`BatchedStep.final_obs` keeps the true last observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from gymnasium import spaces

from swarm_marl.core._validate import check_choice, check_int
from swarm_marl.scenarios import Scenario, SwarmState, get_scenario

__all__ = ["BatchedStep", "BatchedSwarmEnv", "NOISE_KEY", "concat_states"]

OUT_OF_BOUNDS = ("clip", "error")
#: spawn key of the generator of the per-step noise (far above any swarm index)
NOISE_KEY = 2**32 - 1


def concat_states(states: Sequence[SwarmState]) -> SwarmState:
    """Stack swarm states along the batch axis (``extras`` must have the same keys)."""
    first = states[0]
    extras = {k: np.concatenate([s.extras[k] for s in states]) for k in first.extras}
    return SwarmState(np.concatenate([s.pos for s in states]),
                      np.concatenate([s.vel for s in states]),
                      np.concatenate([s.alive for s in states]),
                      np.concatenate([s.t for s in states]), extras)


@dataclass
class BatchedStep:
    """What one :meth:`BatchedSwarmEnv.step` returns (B swarms, N agent slots, D = obs size).

    Attributes:
        obs: ``(B, N, D)`` float32 observations to act on next; for the swarms in ``done`` these
            are the first observations of their new episode (auto-reset).
        reward: ``(B, N)`` float64 weighted rewards; 0 for slots inactive in this step.
        terminated: ``(B, N)`` agents whose episode ended by termination (or death) now.
        truncated: ``(B, N)`` agents whose episode was cut at ``max_cycles`` now.
        done: ``(B,)`` swarms whose episode ended now (they have been reset).
        final_obs: ``(B, N, D)`` float32 observations right after the step, before any reset:
            the terminal observations of the swarms in ``done``.
        active: ``(B, N)`` slots that acted in this step (not finished before it).
        alive: ``(B, N)`` alive mask after the step (before any reset).
        episode_return: ``(B, N)`` each agent's return so far, this step included (before reset).
        episode_length: ``(B, N)`` steps each agent has acted in its episode (before reset).
        swarm_length: ``(B,)`` steps of each swarm's episode (before reset).
        terms: reward terms ``{term: (B, N)}`` (unweighted, as the scenario computed them).
        metrics: swarm metrics ``{name: (B,)}`` of the post-step state.
        saturated: ``(B, N)`` agents whose command hit the actuator limit.
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    done: np.ndarray
    final_obs: np.ndarray
    active: np.ndarray
    alive: np.ndarray
    episode_return: np.ndarray
    episode_length: np.ndarray
    swarm_length: np.ndarray
    terms: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    saturated: np.ndarray

    def swarm_metrics(self) -> list[dict[str, float]]:
        """The metrics as one dict of Python scalars per swarm (length B)."""
        names = list(self.metrics)
        if not names:
            return [{} for _ in range(len(self.done))]
        cols = [np.asarray(self.metrics[k]).tolist() for k in names]
        return [dict(zip(names, row, strict=True)) for row in zip(*cols, strict=True)]


class BatchedSwarmEnv:
    """``num_swarms`` independent swarms of one scenario, stepped as one batch.

    Args:
        scenario: a registered scenario name or a :class:`~swarm_marl.scenarios.Scenario`.
        num_swarms: number of swarms B (>= 1).
        seed: root seed of the per-swarm generators (``None``: fresh entropy); see the module
            docstring for how swarms are seeded.
        out_of_bounds: finite actions outside the action space (``[-1, 1]`` for the motion
            part) are ``"clip"``-ped silently (the Gaussian policies of SB3 sample outside the
            box all the time) or raise (``"error"``). NaN/inf actions always raise.
        **params: scenario parameters (validated by the scenario's params dataclass), e.g.
            ``n_agents``, ``max_cycles``.

    Attributes:
        scenario: the scenario instance (shared by all swarms).
        observation_space, action_space: the single-agent spaces (flat float32 ``Box``).
    """

    def __init__(self, scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                 seed: int | None = None, out_of_bounds: str = "clip", **params: Any) -> None:
        if isinstance(scenario, Scenario):
            if params:
                scenario = type(scenario)(scenario.params, **params)
        elif isinstance(scenario, str):
            scenario = get_scenario(scenario)(**params)
        else:
            raise ValueError(f"scenario must be a registered name or a Scenario, got "
                             f"{type(scenario).__name__}")
        self.scenario = scenario
        self.num_swarms = check_int("num_swarms", num_swarms, low=1)
        self.out_of_bounds = check_choice("out_of_bounds", out_of_bounds, OUT_OF_BOUNDS)
        p = scenario.params
        self.n_agents, self.dim = p.n_agents, p.dim
        self.action_size = int(scenario.action_size)
        lay = scenario.layout
        self.obs_dim = lay.size
        self.observation_space = spaces.Box(lay.low, lay.high, (lay.size,), np.float32)
        lo, hi = scenario.action_bounds()
        self.action_space = spaces.Box(lo, hi, (self.action_size,), np.float32)
        self._act_low = np.asarray(lo, np.float64)
        self._act_high = np.asarray(hi, np.float64)
        self._max_cycles = p.max_cycles
        self._state: SwarmState | None = None
        self._finished = np.zeros((self.num_swarms, self.n_agents), bool)
        self._return = np.zeros((self.num_swarms, self.n_agents))
        self._length = np.zeros((self.num_swarms, self.n_agents), np.int64)
        self.seed(seed)

    # -- properties ---------------------------------------------------------------------
    @property
    def params(self):
        """The scenario's validated parameters (shared by all swarms)."""
        return self.scenario.params

    @property
    def observation_layout(self):
        """Named slices of the flat observation (an ``ObservationLayout``)."""
        return self.scenario.layout

    @property
    def max_cycles(self) -> int:
        """Episode length in steps, applied to every swarm (settable)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._max_cycles = check_int("max_cycles", value, low=1)

    @property
    def state(self) -> SwarmState:
        """The current batched state (the live object: treat it as read-only)."""
        if self._state is None:
            raise RuntimeError("call reset() before step() or reading the state")
        return self._state

    @property
    def active(self) -> np.ndarray:
        """``(B, N)`` slots still in their episode (copy)."""
        return ~self._finished

    @property
    def rngs(self) -> list[np.random.Generator]:
        """The per-swarm generators of the starts (swarm ``b`` uses ``rngs[b]``)."""
        return self._rngs

    @property
    def noise_rng(self) -> np.random.Generator:
        """The generator of the per-step noise of stochastic fault options (whole batch)."""
        return self._noise_rng

    # -- seeding and reset --------------------------------------------------------------
    def seed(self, seed: int | None = None) -> None:
        """Re-create the per-swarm generators from ``SeedSequence(seed).spawn(B)`` (now)."""
        if seed is not None:
            seed = check_int("seed", seed, low=0)
        root = np.random.SeedSequence(seed)
        self.seed_entropy = root.entropy
        self._rngs = [np.random.default_rng(s) for s in root.spawn(self.num_swarms)]
        self._noise_rng = np.random.default_rng(
            np.random.SeedSequence(root.entropy, spawn_key=(NOISE_KEY,)))

    def reset(self, seed: int | None = None,
              options: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every swarm; returns ``(obs (B, N, D) float32, info)``.

        Args:
            seed: if given, re-seed the per-swarm generators first (see :meth:`seed`).
            options: passed to the scenario's ``initial_state``: one dict for all swarms, in
                which ``"initial_positions"`` may be ``(N, d)`` (the same start for every
                swarm) or ``(B, N, d)`` (one per swarm), or a list of B dicts (one per swarm).
        """
        if seed is not None:
            self.seed(seed)
        self._state = None
        obs = self._reset_swarms(np.arange(self.num_swarms), options)
        return obs, {}

    def reset_swarms(self, index: Sequence[int] | np.ndarray,
                     options: Mapping[str, Any] | None = None) -> np.ndarray:
        """Reset only the swarms ``index`` (each from its own generator); returns their obs."""
        self.state  # noqa: B018  (raises before the first reset)
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_swarms):
            raise ValueError(f"swarm indices must lie in [0, {self.num_swarms - 1}], got "
                             f"{idx.tolist()}")
        return self._reset_swarms(idx, options)

    def _reset_swarms(self, idx: np.ndarray, options: Mapping[str, Any] | None) -> np.ndarray:
        per_swarm = _split_options(options, self.num_swarms, self.n_agents, self.dim)
        # one generator per swarm: a loop over the swarms being reset (at reset time only)
        parts = [self.scenario.reset(self._rngs[b], 1, per_swarm(b)) for b in idx]
        sub = concat_states([st for st, _, _ in parts])
        lay = self.scenario.layout
        obs = np.concatenate([lay.flatten(fields) for _, _, fields in parts])
        if self._state is None:
            self._state = sub
        else:
            self._state.assign(idx, sub)
        self._finished[idx] = ~sub.alive
        self._return[idx] = 0.0
        self._length[idx] = 0
        return obs

    # -- step -----------------------------------------------------------------------------
    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate actions ``(B, N, action_size)``: finite, inside the action space."""
        shape = (self.num_swarms, self.n_agents, self.action_size)
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != shape:
            raise ValueError(f"actions must have shape {shape} (num_swarms, n_agents, "
                             f"action_size), got {act.shape}")
        if not np.isfinite(act).all():
            bad = np.argwhere(~np.isfinite(act).all(axis=-1))[:5].tolist()
            raise ValueError(f"actions must be finite; got NaN/inf at [swarm, agent] {bad}")
        if (act < self._act_low).any() or (act > self._act_high).any():
            if self.out_of_bounds == "error":
                raise ValueError("actions must lie inside the action space (motion part in "
                                 f"[-1, 1]; out_of_bounds='error'); got range "
                                 f"[{act.min():.4g}, {act.max():.4g}]")
            act = np.clip(act, self._act_low, self._act_high)
        return act

    def step(self, actions: Any) -> BatchedStep:
        """Advance all swarms by one period with ``actions (B, N, action_size)``.

        Swarms whose episode ends (all agents finished, or ``max_cycles`` reached) are reset
        before returning; see :class:`BatchedStep` for the outputs.
        """
        state = self.state
        act = self.check_actions(actions)
        active = ~self._finished
        if not active.all():
            act = act * active[..., None]
        res = self.scenario.step(state, act, self._noise_rng)
        new = res.state
        reward = np.where(active, res.reward, 0.0)
        self._return += reward
        self._length += active
        terminated = (res.terminated | ~new.alive) & active
        finished = self._finished | terminated
        at_limit = new.t >= self._max_cycles
        truncated = at_limit[:, None] & ~finished
        done = at_limit | finished.all(axis=-1)
        self._finished = finished | truncated
        self._state = new
        final_obs = self.scenario.layout.flatten(res.obs)
        ep_return, ep_length = self._return.copy(), self._length.copy()
        obs = final_obs
        if done.any():
            idx = np.flatnonzero(done)
            obs = final_obs.copy()
            obs[idx] = self._reset_swarms(idx, None)
        return BatchedStep(obs=obs, reward=reward, terminated=terminated, truncated=truncated,
                           done=done, final_obs=final_obs, active=active, alive=new.alive.copy(),
                           episode_return=ep_return, episode_length=ep_length,
                           swarm_length=new.t.copy(), terms=res.terms, metrics=res.metrics,
                           saturated=res.saturated)

    def __repr__(self) -> str:
        return (f"BatchedSwarmEnv({self.scenario.name!r}, num_swarms={self.num_swarms}, "
                f"n_agents={self.n_agents}, max_cycles={self._max_cycles})")


def _split_options(options: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None, batch: int,
                   n: int, d: int):
    """A function ``b -> options`` for swarm ``b`` (slices per-swarm initial positions)."""
    if isinstance(options, (list, tuple)):
        if len(options) != batch:
            raise ValueError(f"options given as a list must have one dict per swarm "
                             f"({batch}), got {len(options)}")
        return lambda b: dict(options[b] or {})
    options = dict(options or {})
    given = options.get("initial_positions")
    if given is None:
        return lambda b: options
    pos = np.asarray(given, dtype=float)
    if pos.shape == (n, d):
        return lambda b: options
    if pos.shape != (batch, n, d):
        raise ValueError(f"options['initial_positions'] must have shape ({n}, {d}) or "
                         f"({batch}, {n}, {d}), got {pos.shape}")
    return lambda b: {**options, "initial_positions": pos[b]}
