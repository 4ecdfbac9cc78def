"""The JaxMARL ``MultiAgentEnv`` view of a swarm scenario (the JAX engine's only adapter).

:class:`SwarmJaxEnv` follows JaxMARL's interface so that its wrappers (``LogWrapper``, the
rollout managers) and PureJaxRL-style trainers take it unchanged:

* ``agents`` are the PettingZoo names ``agent_0`` … ``agent_{n-1}``; ``num_agents``;
* ``reset(key, options=None) -> (obs, state)`` and ``step(key, state, actions) -> (obs,
  state, rewards, dones, infos)``, pure and jittable, vmappable over keys; ``step`` resets a
  swarm whose episode ended (``dones["__all__"]``), JaxMARL's auto-reset, with the values of
  :meth:`MultiAgentEnv.step` but drawing the new start only when one is needed (tested);
* ``observation_space(agent)``, ``action_space(agent)``: :class:`jaxmarl.environments.spaces.Box`
  with the numpy env's bounds.

``obs[agent]`` is the PettingZoo env's flat float32 observation (same fields, same order);
actions are in the same bounds (motion part ``[-1, 1]``). The adapter rules are those of the
numpy engine (:mod:`swarm_marl.envs.batched`): a robot whose episode ended (it failed) stays
in its slot, its actions are ignored and its rewards are 0; ``max_cycles`` truncates. Inside a
jitted function nothing can raise, so actions are clipped into the action space (what
``out_of_bounds="clip"`` does) and a non-finite component counts as 0; the numpy engine, which
refuses NaN, is the place to debug a policy that emits them.

``infos`` holds arrays of shape ``(num_agents,)`` (JaxMARL's baselines reshape every info leaf
to ``(num_envs · num_agents,)``): the safety ``cost`` of the step and its ``cost_terms``
``{component: (N,)}`` (kept out of the reward, 0 for slots that did not act; docs/theory.md
§7.7), ``success`` (the scenario's success criterion after the step, repeated for every
agent; read it on the final step), ``reward_terms`` ``{term: (N,)}`` (unweighted), ``metrics``
``{name: (N,)}`` (the swarm metrics, repeated for every agent), ``saturated``, ``terminated``
and ``truncated``.
"""

from __future__ import annotations

import contextlib
import io
import sys
import warnings
from functools import partial
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from swarm_marl.core.dynamics import wrap_heading as np_wrap_heading
from swarm_marl.envs.batched import BASE_RESET_OPTIONS, build_scenario
from swarm_marl.jax.core.dynamics import wrap_heading
from swarm_marl.jax.core.perception import DENSE_MAX_N
from swarm_marl.jax.scenarios import SwarmState, jax_scenario_for
from swarm_marl.jax.scenarios.base import JaxScenario


@contextlib.contextmanager
def _quiet_stdout():
    """Swallow what is printed meanwhile. JaxMARL prints two lines about its optional
    submodules on import, and one of its modules resets ``sys.stdout`` to
    ``sys.__stdout__`` (so ``contextlib.redirect_stdout`` alone does not hold): both point at
    the sink here, and are restored after."""
    saved = sys.stdout, sys.__stdout__
    sys.stdout = sys.__stdout__ = io.StringIO()
    try:
        yield
    finally:
        sys.stdout, sys.__stdout__ = saved


try:
    with _quiet_stdout():
        from jaxmarl.environments.multi_agent_env import MultiAgentEnv as _Base
        from jaxmarl.environments.spaces import Box
    HAVE_JAXMARL = True
except ImportError:  # pragma: no cover - exercised only without jaxmarl
    HAVE_JAXMARL = False
    _Base = object
    Box = None

__all__ = ["EnvState", "HAVE_JAXMARL", "SwarmJaxEnv", "jax_env"]

#: the numpy adapters' keywords and the values the JAX engine supports
ADAPTER_KEYWORDS = {"render_mode": (None,), "obs_mode": ("flat",), "out_of_bounds": ("clip",),
                    "agent_infos": (False, True)}


@struct.dataclass
class EnvState:
    """The env's state of one swarm: the scenario state plus the adapter's masks.

    Attributes:
        swarm: the scenario's :class:`~swarm_marl.jax.scenarios.SwarmState`.
        obs: ``(N, D)`` the current observations (what :meth:`SwarmJaxEnv.get_obs` returns).
        finished: ``(N,)`` agents whose episode has ended (failed, terminated or truncated).
        done: whether the swarm's episode has ended.
        step: steps since reset (JaxMARL's ``State.step``; equals ``swarm.t``).
    """

    swarm: SwarmState
    obs: jnp.ndarray
    finished: jnp.ndarray
    done: jnp.ndarray
    step: jnp.ndarray


class _FallbackBase:  # pragma: no cover - used only without jaxmarl
    """JaxMARL's ``MultiAgentEnv`` contract where jaxmarl is not installed: the same auto-reset."""

    def __init__(self, num_agents: int) -> None:
        self.num_agents = num_agents
        self.agents = [f"agent_{i}" for i in range(num_agents)]

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key, state, actions, reset_state=None):
        key, key_reset = jax.random.split(key)
        obs_st, states_st, rewards, dones, infos = self.step_env(key, state, actions)
        if reset_state is None:
            obs_re, states_re = self.reset(key_reset)
        else:
            states_re, obs_re = reset_state, self.get_obs(reset_state)
        pick = partial(jax.tree.map, lambda x, y: jax.lax.select(dones["__all__"], x, y))
        return pick(obs_re, obs_st), pick(states_re, states_st), rewards, dones, infos

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]


class _Box:  # pragma: no cover - used only without jaxmarl
    """JaxMARL's ``spaces.Box`` (low, high, shape, dtype) where jaxmarl is not installed."""

    def __init__(self, low, high, shape, dtype=jnp.float32) -> None:
        self.low, self.high, self.shape, self.dtype = low, high, shape, dtype

    def sample(self, rng):
        return jax.random.uniform(rng, self.shape, minval=self.low, maxval=self.high).astype(self.dtype)

    def contains(self, x):
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))


class SwarmJaxEnv(_Base if HAVE_JAXMARL else _FallbackBase):
    """A swarm scenario as a JaxMARL ``MultiAgentEnv`` (see the module docstring).

    Args:
        scenario: a registered scenario name or a numpy :class:`~swarm_marl.scenarios.Scenario`.
        **config: the scenario's parameters, as for :func:`swarm_marl.parallel_env`
            (validated by the numpy params dataclass), and the adapter keywords
            ``render_mode`` (``None`` only), ``obs_mode`` (``"flat"`` only),
            ``out_of_bounds`` (``"clip"`` only: nothing raises inside ``jit``) and
            ``agent_infos`` (accepted; the JAX infos are always arrays).

    Attributes:
        scenario: the :class:`~swarm_marl.jax.scenarios.JaxScenario` port.
        max_cycles: episode length (truncation).
        reset_options: the reset options understood (``initial_positions``, the scenario's,
            ``initial_headings`` with the unicycle).
    """

    def __init__(self, scenario: Any = "aggregation", **config: Any) -> None:
        adapter = {k: config.pop(k) for k in list(config) if k in ADAPTER_KEYWORDS}
        for key, value in adapter.items():
            if value not in ADAPTER_KEYWORDS[key]:
                raise ValueError(f"{key} must be one of {list(ADAPTER_KEYWORDS[key])} in the JAX "
                                 f"engine, got {value!r} (use parallel_env for the others)")
        np_scenario = build_scenario(scenario, config)
        self.scenario: JaxScenario = jax_scenario_for(np_scenario)
        p = np_scenario.params
        super().__init__(num_agents=p.n_agents)
        self.agents = [f"agent_{i}" for i in range(p.n_agents)]
        self.possible_agents = list(self.agents)
        self.max_cycles = p.max_cycles
        lay = np_scenario.layout
        self.obs_dim = lay.size
        self.observation_spaces = {a: (Box or _Box)(lay.low, lay.high, (lay.size,), jnp.float32)
                                   for a in self.agents}
        sc = self.scenario
        self.action_spaces = {a: (Box or _Box)(sc.action_low, sc.action_high,
                                               (sc.action_size,), jnp.float32)
                              for a in self.agents}
        self.reset_options = BASE_RESET_OPTIONS + tuple(np_scenario.reset_options)
        if p.n_agents > DENSE_MAX_N:
            warnings.warn(f"n_agents={p.n_agents}: the JAX engine's dense perception costs "
                          f"O(N^2)-O(N^3 log N) per swarm and step, the right choice up to about "
                          f"{DENSE_MAX_N} robots; parallel_env (numba cell lists) scales further",
                          stacklevel=3)
        _check_start(np_scenario)

    # -- JaxMARL metadata -----------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"{self.scenario.name}_v{self.scenario.np.version}"

    @property
    def agent_classes(self) -> dict:
        return {"robot": list(self.agents)}

    @property
    def params(self):
        """The scenario's validated (numpy) parameters."""
        return self.scenario.params

    @property
    def observation_layout(self):
        """Named slices of the flat observation (the numpy ``ObservationLayout``)."""
        return self.scenario.layout

    # -- API ------------------------------------------------------------------------------
    def reset(self, key, options: Mapping[str, Any] | None = None):
        """``(obs {agent: (D,)}, state)`` of a new episode.

        Args:
            key: a PRNG key.
            options: as the numpy reset's: ``initial_positions`` ``(n, d)``, with the unicycle
                ``initial_headings`` ``(n,)`` (radians), and the scenario's own (unknown keys
                are ignored with a warning naming the known ones). One swarm per call:
                ``jax.vmap`` over the options' leading axis for per-swarm starts.
        """
        return self._reset(key, self._check_options(options))

    @partial(jax.jit, static_argnums=(0,))
    def _reset(self, key, options):
        swarm, obs = self.scenario.reset(key, options)
        return self._obs_dict(obs), self._env_state(swarm, obs)

    def _env_state(self, swarm: SwarmState, obs) -> EnvState:
        return EnvState(swarm, obs, ~swarm.alive, jnp.bool_(False), swarm.t)

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key, state: EnvState, actions, reset_state: EnvState | None = None):
        """One step with JaxMARL's auto-reset: ``(obs, state, rewards, dones, infos)``, a swarm
        whose episode ended (``dones["__all__"]``) starting again from ``reset(key_reset)``
        (or from ``reset_state``), exactly as :meth:`MultiAgentEnv.step` (the same keys, the
        same values).

        The new start is drawn inside a ``while_loop`` that runs once for a swarm whose
        episode ended and not at all otherwise: under ``vmap`` the loop runs when any swarm of
        the batch needs it, so the start (rejection-sampled: connected, separated, obstacle
        layouts, strongly connected digraphs) is not computed in every step only to be
        discarded, as a ``select`` between the two would.
        """
        key, key_reset = jax.random.split(key)
        obs_st, states_st, rewards, dones, infos = self.step_env(key, state, actions)
        done = dones["__all__"]
        if reset_state is not None:
            obs_re = self.get_obs(reset_state)
            pick = partial(jax.tree.map, lambda x, y: jax.lax.select(done, x, y))
            return pick(obs_re, obs_st), pick(reset_state, states_st), rewards, dones, infos

        def body(carry):
            # the key travels in the carry (and changes) so that XLA cannot hoist the start
            # out of the loop as loop-invariant code, which would draw it in every step again
            obs_re, states_re = self.reset(carry[3])
            return obs_re, states_re, jnp.bool_(False), jax.random.fold_in(carry[3], 1)

        obs, states, _, _ = jax.lax.while_loop(lambda c: c[2], body,
                                               (obs_st, states_st, done, key_reset))
        return obs, states, rewards, dones, infos

    @partial(jax.jit, static_argnums=(0,))
    def step_env(self, key, state: EnvState, actions):
        """One step without auto-reset (JaxMARL's ``step_env``)."""
        sc = self.scenario
        act = self.actions_array(actions)
        active = ~state.finished
        act = act * active[:, None]
        out = sc.step(state.swarm, act, key)
        new = out.state
        reward = jnp.where(active, out.reward, 0.0)
        terminated = (out.terminated | ~new.alive) & active
        finished = state.finished | terminated
        at_limit = new.t >= self.max_cycles
        truncated = at_limit & ~finished
        done = at_limit | finished.all()
        finished = finished | truncated
        n = sc.n
        infos = {
            "cost": jnp.where(active, out.cost, 0.0),
            "cost_terms": {k: jnp.where(active, v, 0.0) for k, v in out.cost_terms.items()},
            "success": jnp.broadcast_to(out.success, (n,)),
            "reward_terms": out.terms,
            "metrics": {k: jnp.broadcast_to(v, (n,)) for k, v in out.metrics.items()},
            "saturated": out.saturated,
            "terminated": terminated,
            "truncated": truncated,
        }
        dones = {a: finished[i] for i, a in enumerate(self.agents)}
        dones["__all__"] = done
        rewards = {a: reward[i] for i, a in enumerate(self.agents)}
        state = EnvState(new, out.obs, finished, done, new.t)
        return self._obs_dict(out.obs), state, rewards, dones, infos

    @partial(jax.jit, static_argnums=(0,))
    def observe_state(self, swarm: SwarmState, key) -> jnp.ndarray:
        """The observations ``(N, D)`` of a scenario state (sensing noise drawn from ``key``)."""
        sc = self.scenario
        return sc.observe(swarm, sc.perceive(swarm), key)

    def get_obs(self, state: EnvState):
        """The observations held in ``state`` ``{agent: (D,)}``."""
        return self._obs_dict(state.obs)

    def actions_array(self, actions) -> jnp.ndarray:
        """``{agent: (A,)}`` (or an ``(N, A)`` array) as ``(N, A)`` float32, clipped into the
        action space, non-finite components set to 0."""
        if isinstance(actions, Mapping):
            act = jnp.stack([jnp.asarray(actions[a], jnp.float32) for a in self.agents])
        else:
            act = jnp.asarray(actions, jnp.float32)
        sc = self.scenario
        act = jnp.where(jnp.isfinite(act), act, 0.0)
        return jnp.clip(act, sc.action_low, sc.action_high)

    def _obs_dict(self, obs):
        return {a: obs[i] for i, a in enumerate(self.agents)}

    # -- options --------------------------------------------------------------------------
    def _check_options(self, options) -> dict:
        options = dict(options or {})
        unknown = sorted(set(options) - set(self.reset_options))
        if unknown:
            warnings.warn(f"reset() ignores unknown options {unknown}; known: "
                          f"{sorted(self.reset_options)}", stacklevel=3)
        n, d = self.scenario.n, self.scenario.d
        shapes = {"initial_positions": (n, d), "initial_headings": (n,)}
        out = {}
        for key in self.reset_options:
            value = options.get(key)
            if value is None:
                continue
            arr = value if isinstance(value, jax.Array) else np.asarray(value, np.float64)
            want = shapes.get(key)
            if want is not None and tuple(arr.shape) != want:
                raise ValueError(f"options[{key!r}] must have shape {want}, got {tuple(arr.shape)}")
            if isinstance(arr, np.ndarray):
                if not np.all(np.isfinite(arr)):
                    raise ValueError(f"options[{key!r}] must be finite")
                if key == "initial_headings":
                    arr = np_wrap_heading(arr)
            elif key == "initial_headings":
                arr = wrap_heading(arr)
            out[key] = jnp.asarray(arr, jnp.float32)
        return out

    def __repr__(self) -> str:
        return f"SwarmJaxEnv({self.scenario.name!r}, n_agents={self.num_agents})"


def _check_start(np_scenario) -> None:
    """Draw one numpy start: a setting whose start cannot be drawn (a connected start in
    ``max_init_tries``, an obstacle layout, a strongly connected digraph) fails here, with the
    numpy engine's message, instead of silently inside ``jit``."""
    np_scenario.initial_state(np.random.default_rng(0), 1)


def jax_env(scenario: Any = "aggregation", **config: Any) -> SwarmJaxEnv:
    """The scenario as a JaxMARL ``MultiAgentEnv`` (see :class:`SwarmJaxEnv`)."""
    return SwarmJaxEnv(scenario, **config)
