"""The batched engine: B independent swarms of one scenario, under every adapter.

:class:`BatchedSwarmEnv` (also exported as :data:`SwarmEngine`) owns a
:class:`~swarm_marl.scenarios.SwarmState` of shape ``(B, N, d)`` and advances all swarms with
**one** call of the scenario's pure :meth:`~swarm_marl.scenarios.Scenario.step` (no Python loop
over swarms or agents in a step). It holds everything that belongs to an adapter and not to a
scenario, once, so that the adapters agree by construction:

* scenario construction from a name or an instance plus parameters (:func:`build_scenario`);
* action checking: shape, NaN/inf (always an error), out-of-range (``out_of_bounds="clip"``
  clips and warns once per engine, ``"error"`` raises) — :meth:`BatchedSwarmEnv.check_actions`;
* the active/termination/truncation masks: a robot whose episode ended (it terminated, or
  failed: ``alive`` became false) stays in its slot, *inactive* until its swarm resets; its
  actions are ignored (zero velocity) and its rewards are 0; a swarm's episode ends when every
  robot has finished or at ``max_cycles`` steps;
* auto-reset per swarm (``autoreset=True``; the PettingZoo, Gymnasium and TorchRL views reset
  themselves instead), seeding, episode returns and lengths, the saturation counts;
* the last step's reward terms ``(B, N)`` and metrics ``(B,)`` as arrays
  (:attr:`BatchedSwarmEnv.last`), and λ2 on demand (:meth:`BatchedSwarmEnv.lambda2`);
* rendering of one swarm (:meth:`BatchedSwarmEnv.render_swarm`).

The PettingZoo parallel/AEC env (B = 1), the Gymnasium centralized view, the SB3 ``VecEnv``
and the TorchRL ``EnvBase`` are thin views over it: the same seed and actions give the same
trajectory through every route (tested).

Randomness: swarm ``b`` draws its starts from its own generator
``np.random.default_rng(np.random.SeedSequence(seed).spawn(B)[b])``. A spawned child's stream
depends only on ``(seed, b)``, so swarm ``b``'s sequence of episodes is the same for every
``B > b`` and independent of the other swarms. Stochastic fault options (random failures,
sensing or actuation noise, :mod:`swarm_marl.core.faults`) draw their per-step noise for the
whole batch from one more generator, ``SeedSequence(seed, spawn_key=(NOISE_KEY,))`` (one batched
draw per step), so with those options a swarm's trajectory depends on B too (its starts
still do not). ``seed=None`` draws fresh OS entropy (never a fixed seed);
:attr:`BatchedSwarmEnv.seed_entropy` records it so such a run can be replayed.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from gymnasium import spaces

from swarm_marl.core._validate import check_choice, check_int
from swarm_marl.core.context import LocalGraph
from swarm_marl.scenarios import Scenario, SwarmState, get_scenario

__all__ = ["BatchedStep", "BatchedSwarmEnv", "EngineView", "NOISE_KEY", "OUT_OF_BOUNDS", "RENDER_MODES",
           "SwarmEngine", "build_scenario", "check_render_mode", "concat_states"]

OUT_OF_BOUNDS = ("clip", "error")
RENDER_MODES = ("human", "rgb_array")
#: spawn key of the generator of the per-step noise (far above any swarm index)
NOISE_KEY = 2**32 - 1
#: reset options every scenario understands (scenarios add theirs in ``Scenario.reset_options``)
BASE_RESET_OPTIONS = ("initial_positions",)


def build_scenario(scenario: str | Scenario, params: Mapping[str, Any]) -> Scenario:
    """A scenario from a registered name or an instance, with ``params`` applied (validated)."""
    if isinstance(scenario, Scenario):
        return type(scenario)(scenario.params, **params) if params else scenario
    if isinstance(scenario, str):
        return get_scenario(scenario)(**params)
    raise ValueError(f"scenario must be a registered name or a Scenario, got "
                     f"{type(scenario).__name__}")


def check_render_mode(render_mode: str | None) -> str | None:
    """``None`` or one of :data:`RENDER_MODES` (else a ``ValueError`` naming them)."""
    if render_mode is not None:
        check_choice("render_mode", render_mode, RENDER_MODES)
    return render_mode


def concat_states(states: Sequence[SwarmState]) -> SwarmState:
    """Stack swarm states along the batch axis (``extras`` must have the same keys)."""
    if len(states) == 1:
        return states[0]
    first = states[0]
    extras = {k: np.concatenate([s.extras[k] for s in states]) for k in first.extras}
    return SwarmState(np.concatenate([s.pos for s in states]),
                      np.concatenate([s.vel for s in states]),
                      np.concatenate([s.alive for s in states]),
                      np.concatenate([s.t for s in states]), extras)


class EngineView:
    """The accessors every view over the engine shares (each view holds it as ``engine``)."""

    engine: "BatchedSwarmEnv"

    @property
    def params(self):
        """The scenario's validated parameters."""
        return self.engine.scenario.params

    @property
    def observation_layout(self):
        """Named slices of the flat observation (an ``ObservationLayout``)."""
        return self.engine.scenario.layout

    @property
    def max_cycles(self) -> int:
        """Episode length in steps (truncation), shared by every swarm; settable."""
        return self.engine.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.engine.max_cycles = value

    @property
    def out_of_bounds(self) -> str:
        """What the engine does with actions outside the action space (``"clip"``/``"error"``)."""
        return self.engine.out_of_bounds


@dataclass
class BatchedStep:
    """What one :meth:`BatchedSwarmEnv.step` returns (B swarms, N agent slots, D = obs size).

    Attributes:
        obs: ``(B, N, D)`` float32 observations to act on next; with auto-reset, for the swarms
            in ``done`` these are the first observations of their new episode.
        reward: ``(B, N)`` float64 weighted rewards; 0 for slots inactive in this step.
        terminated: ``(B, N)`` agents whose episode ended by termination (or failure) now.
        truncated: ``(B, N)`` agents whose episode was cut at ``max_cycles`` now.
        done: ``(B,)`` swarms whose episode ended now (reset already if auto-reset is on).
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
        graph: the post-step :class:`~swarm_marl.core.LocalGraph` (λ2 and the dense matrices
            are computed from it only when read).
        cost: ``(B, N)`` safety cost of the step (the sum of ``cost_terms``; 0 for slots
            inactive in this step); never part of ``reward`` (docs/theory.md §7.7).
        cost_terms: the cost components ``{name: (B, N)}`` (same masking).
        success: ``(B,)`` the scenario's success criterion after the step (before any reset).
        episode_cost: ``(B, N)`` each agent's cost so far, this step included (before reset).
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
    graph: LocalGraph | None = None
    cost: np.ndarray | None = None
    cost_terms: dict[str, np.ndarray] | None = None
    success: np.ndarray | None = None
    episode_cost: np.ndarray | None = None

    def swarm_metrics(self) -> list[dict[str, float]]:
        """The metrics as one dict of Python scalars per swarm (length B)."""
        names = list(self.metrics)
        if not names:
            return [{} for _ in range(len(self.done))]
        cols = [np.asarray(self.metrics[k]).tolist() for k in names]
        return [dict(zip(names, row, strict=True)) for row in zip(*cols, strict=True)]

    def agent_terms(self) -> list[list[dict[str, float]]]:
        """The reward terms as one dict of Python floats per agent, ``[b][i]``."""
        names = list(self.terms)
        if not names:
            return [[{} for _ in row] for row in self.reward]
        cols = [self.terms[k].tolist() for k in names]
        return [[dict(zip(names, v)) for v in zip(*rows)] for rows in zip(*cols)]


class BatchedSwarmEnv:
    """``num_swarms`` independent swarms of one scenario, stepped as one batch (the engine).

    Args:
        scenario: a registered scenario name or a :class:`~swarm_marl.scenarios.Scenario`.
        num_swarms: number of swarms B (>= 1).
        seed: root seed of the per-swarm generators (``None``: fresh entropy); see the module
            docstring for how swarms are seeded.
        out_of_bounds: finite actions outside the action space (``[-1, 1]`` for the motion
            part) are ``"clip"``-ped (with one warning per engine: the Gaussian policies of RL
            libraries sample outside the box all the time) or raise (``"error"``). NaN/inf
            actions always raise.
        autoreset: reset a swarm inside :meth:`step` as soon as its episode ends (the SB3
            route); ``False`` leaves it ended until :meth:`reset_swarms` (PettingZoo, TorchRL).
        **params: scenario parameters (validated by the scenario's params dataclass), e.g.
            ``n_agents``, ``max_cycles``.

    Attributes:
        scenario: the scenario instance (shared by all swarms).
        observation_space, action_space: the single-agent spaces (flat float32 ``Box``).
        last: the last :class:`BatchedStep` (``None`` before the first step and after a full
            reset): its ``terms`` ``(B, N)`` and ``metrics`` ``(B,)`` are the arrays that the
            adapters' infos are cut from.
    """

    def __init__(self, scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                 seed: int | None = None, out_of_bounds: str = "clip", autoreset: bool = True,
                 **params: Any) -> None:
        scenario = build_scenario(scenario, params)
        self.scenario = scenario
        self.num_swarms = check_int("num_swarms", num_swarms, low=1)
        self.out_of_bounds = check_choice("out_of_bounds", out_of_bounds, OUT_OF_BOUNDS)
        if not isinstance(autoreset, (bool, np.bool_)):
            raise ValueError(f"autoreset must be a bool, got {autoreset!r}")
        self.autoreset = bool(autoreset)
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
        # every component's range contains [max(low), min(high)]: inside it, no per-entry check
        self._inner_low = float(self._act_low.max())
        self._inner_high = float(self._act_high.min())
        self.reset_options = BASE_RESET_OPTIONS + tuple(getattr(scenario, "reset_options", ()))
        self._max_cycles = p.max_cycles
        self._state: SwarmState | None = None
        self._graph: LocalGraph | None = None
        self._obs: np.ndarray | None = None
        self.last: BatchedStep | None = None
        shape = (self.num_swarms, self.n_agents)
        self._finished = np.zeros(shape, bool)
        self._terminated = np.zeros(shape, bool)
        self._return = np.zeros(shape)
        self._cost = np.zeros(shape)
        self._length = np.zeros(shape, np.int64)
        self._sat_count = np.zeros(shape)
        self._warned_clip = False
        self._renderer = None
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
    def headings(self) -> np.ndarray | None:
        """Copy of the unicycle headings θ ``(B, N)`` (radians in ``[-π, π)``), or ``None``
        with ``dynamics="single_integrator"``."""
        theta = self.state.heading
        return None if theta is None else theta.copy()

    @property
    def graph(self) -> LocalGraph:
        """The :class:`~swarm_marl.core.LocalGraph` of the current state."""
        self.state  # noqa: B018  (raises before the first reset)
        if self._graph is None:
            self._graph = self.scenario.perceive(self._state)
        return self._graph

    @property
    def obs(self) -> np.ndarray:
        """``(B, N, D)`` float32 observations of the current state (the live array)."""
        self.state  # noqa: B018
        return self._obs

    @property
    def active(self) -> np.ndarray:
        """``(B, N)`` slots still in their episode (copy)."""
        return ~self._finished

    @property
    def finished(self) -> np.ndarray:
        """``(B, N)`` slots whose episode has ended (terminated, failed or truncated; live)."""
        return self._finished

    @property
    def terminated_mask(self) -> np.ndarray:
        """``(B, N)`` slots whose episode ended by termination or failure (live array)."""
        return self._terminated

    @property
    def saturation_rate(self) -> np.ndarray:
        """``(B, N)`` share of this episode's steps in which each agent's command saturated."""
        return self._sat_count / np.maximum(self.state.t, 1)[:, None]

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
                With ``dynamics="unicycle"``, ``"initial_headings"`` (radians) may be ``(N,)``
                or ``(B, N)`` likewise. Unknown keys (those neither ``initial_positions`` nor
                in the scenario's ``reset_options``) are ignored with a warning naming the
                known ones.
        """
        if seed is not None:
            self.seed(seed)
        self._state = None
        self.last = None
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

    def _reset_swarms(self, idx: np.ndarray, options) -> np.ndarray:
        per_swarm = self._split_options(options)
        sc, lay = self.scenario, self.scenario.layout
        # one generator per swarm: each start is drawn from its swarm's generator
        # (Scenario.initial_states; the base connected start checks all the swarms at once);
        # their graph and observations are then one batched call, unless sensing noise must
        # draw from each swarm's own generator too
        if sc.faults.exact_sensing:
            sub = concat_states(sc.initial_states([self._rngs[b] for b in idx],
                                                  [per_swarm(b) for b in idx]))
            graph = sc.perceive(sub)
            obs = lay.flatten(sc.observe(sub, graph))
        else:
            parts = [sc.reset(self._rngs[b], 1, per_swarm(b)) for b in idx]
            sub = concat_states([st for st, _, _ in parts])
            graph = parts[0][1] if len(parts) == 1 else None
            obs = np.concatenate([lay.flatten(fields) for _, _, fields in parts])
        if self._state is None:
            self._state, self._obs, self._graph = sub, obs, graph
        else:
            # a new state object: the last step's state (read by its lazy metrics, and by
            # whoever kept it) stays as it was
            self._state = self._state.copy()
            self._state.assign(idx, sub)
            self._obs = self._obs.copy()
            self._obs[idx] = obs
            self._graph = None
        # fresh arrays, never in-place writes: views handed out earlier (e.g. TorchRL tensors
        # sharing memory with these masks) keep the values of their step
        self._finished = self._finished.copy()
        self._finished[idx] = ~sub.alive
        self._terminated = self._terminated.copy()
        self._terminated[idx] = ~sub.alive
        self._return[idx] = 0.0
        self._cost[idx] = 0.0
        self._length[idx] = 0
        self._sat_count[idx] = 0.0
        return obs

    def _split_options(self, options):
        """A function ``b -> options`` for swarm ``b`` (slices per-swarm start arrays)."""
        batch = self.num_swarms
        if isinstance(options, (list, tuple)):
            if len(options) != batch:
                raise ValueError(f"options given as a list must have one dict per swarm "
                                 f"({batch}), got {len(options)}")
            opts = [self._known_options(o) for o in options]
            return lambda b: opts[b]
        options = self._known_options(options)
        per_swarm = {}
        for key, value in options.items():
            single = self._option_shapes.get(key)
            if single is None or value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape == (batch,) + single and batch > 1:
                per_swarm[key] = arr
            elif arr.shape != single:
                allowed = f"{single}" if batch == 1 else f"{single} or {(batch,) + single}"
                raise ValueError(f"options[{key!r}] must have shape {allowed}, got {arr.shape}")
        if not per_swarm:
            return lambda b: options
        return lambda b: {**options, **{k: v[b] for k, v in per_swarm.items()}}

    @property
    def _option_shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-swarm shape of each array-valued reset option."""
        n, d = self.n_agents, self.dim
        return {"initial_positions": (n, d), "initial_headings": (n,)}

    def _known_options(self, options) -> dict:
        options = dict(options or {})
        unknown = sorted(set(options) - set(self.reset_options))
        if unknown:
            warnings.warn(f"reset() ignores unknown options {unknown}; known: "
                          f"{sorted(self.reset_options)}", stacklevel=4)
            options = {k: v for k, v in options.items() if k in self.reset_options}
        return options

    # -- step -----------------------------------------------------------------------------
    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate actions ``(B, N, action_size)``: finite, inside the action space.

        Returns them as float64 (clipped into the action space with ``out_of_bounds="clip"``).
        """
        shape = (self.num_swarms, self.n_agents, self.action_size)
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != shape:
            raise ValueError(f"actions must have shape {shape} (num_swarms, n_agents, "
                             f"action_size), got {act.shape}")
        lo, hi = act.min(), act.max()
        if not (np.isfinite(lo) and np.isfinite(hi)):
            bad = np.argwhere(~np.isfinite(act).all(axis=-1))[:5].tolist()
            names = [f"agent_{i}" if self.num_swarms == 1 else f"swarm {b} agent_{i}"
                     for b, i in bad]
            raise ValueError(f"actions must be finite; got NaN/inf for {names}")
        inside = lo >= self._inner_low and hi <= self._inner_high
        if not inside and ((act < self._act_low).any() or (act > self._act_high).any()):
            if self.out_of_bounds == "error":
                raise ValueError("actions must lie inside the action space (motion part in "
                                 f"[-1, 1]; out_of_bounds='error'); got range "
                                 f"[{lo:.4g}, {hi:.4g}]")
            if not self._warned_clip:
                warnings.warn("actions outside the action space are clipped "
                              "(out_of_bounds='clip'; pass out_of_bounds='error' to refuse them)",
                              stacklevel=3)
                self._warned_clip = True
            act = np.clip(act, self._act_low, self._act_high)
        return act

    def step(self, actions: Any) -> BatchedStep:
        """Advance all swarms by one period with ``actions (B, N, action_size)``.

        With ``autoreset`` the swarms whose episode ends (all agents finished, or
        ``max_cycles`` reached) are reset before returning; see :class:`BatchedStep`.
        """
        state = self.state
        act = self.check_actions(actions)
        active = ~self._finished
        all_active = bool(active.all())
        if not all_active:
            act = act * active[..., None]
        res = self.scenario.step(state, act, self._noise_rng)
        new = res.state
        reward = res.reward if all_active else np.where(active, res.reward, 0.0)
        cost, cost_terms = res.cost, res.cost_terms
        if not all_active:
            cost = np.where(active, cost, 0.0)
            cost_terms = {k: np.where(active, v, 0.0) for k, v in cost_terms.items()}
        self._return += reward
        self._cost += cost
        self._length += active
        self._sat_count += res.saturated
        terminated = res.terminated | ~new.alive
        if not all_active:
            terminated &= active
        finished = self._finished | terminated
        self._terminated = self._terminated | terminated
        at_limit = new.t >= self._max_cycles
        truncated = at_limit[:, None] & ~finished
        done = at_limit | finished.all(axis=-1)
        self._finished = finished | truncated
        self._state, self._graph = new, res.graph
        final_obs = self.scenario.layout.flatten(res.obs)
        self._obs = final_obs
        obs = final_obs
        any_done = bool(done.any())
        if any_done:
            ep_return, ep_length = self._return.copy(), self._length.copy()
            ep_cost = self._cost.copy()
        else:
            ep_return, ep_length, ep_cost = self._return, self._length, self._cost
        out = BatchedStep(obs=obs, reward=reward, terminated=terminated, truncated=truncated,
                          done=done, final_obs=final_obs, active=active, alive=new.alive.copy(),
                          episode_return=ep_return, episode_length=ep_length,
                          swarm_length=new.t, terms=res.terms, metrics=res.metrics,
                          saturated=res.saturated, graph=res.graph, cost=cost,
                          cost_terms=cost_terms, success=res.success, episode_cost=ep_cost)
        if any_done and self.autoreset:
            idx = np.flatnonzero(done)
            out.swarm_length = new.t.copy()
            self._reset_swarms(idx, None)
            out.obs = self._obs
        self.last = out
        return out

    # -- on-demand quantities --------------------------------------------------------------
    def lambda2(self) -> np.ndarray:
        """Algebraic connectivity λ2 of each swarm's current proximity graph ``(B,)``.

        Computed when called (a dense eigen-decomposition up to 400 robots, sparse Lanczos
        above), never as part of a step; 0 for a disconnected graph.
        """
        return np.asarray(self.graph.lambda2, dtype=float)

    # -- rendering ------------------------------------------------------------------------
    def render_swarm(self, b: int = 0, mode: str = "rgb_array"):
        """Swarm ``b`` drawn as ``uint8 (H, W, 3)`` (``rgb_array``) or in a window (``human``)."""
        check_choice("render mode", mode, RENDER_MODES)
        from swarm_marl.render import SwarmRenderer

        if self._renderer is None or self._renderer.mode != mode:
            self.close()
            self._renderer = SwarmRenderer(self.scenario, mode=mode)
        if self.num_swarms == 1:
            return self._renderer.draw(self.state, self.graph, index=0)
        sub = self.state.select(slice(b, b + 1))
        return self._renderer.draw(sub, self.scenario.perceive(sub), index=0)

    def close(self) -> None:
        """Close the renderer's window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["_renderer"] = None
        return d

    def __repr__(self) -> str:
        return (f"BatchedSwarmEnv({self.scenario.name!r}, num_swarms={self.num_swarms}, "
                f"n_agents={self.n_agents}, max_cycles={self._max_cycles})")


#: the engine under every adapter (the same class)
SwarmEngine = BatchedSwarmEnv
