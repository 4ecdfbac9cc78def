"""A native Stable-Baselines3 ``VecEnv`` over :class:`~swarm_marl.envs.batched.BatchedSwarmEnv`.

Every agent of every swarm is one SB3 environment slot (parameter sharing): with B swarms of
N robots, ``num_envs = B * N`` and slot ``k`` is agent ``k % N`` of swarm ``k // N``. One
``step`` is one batched :meth:`~swarm_marl.scenarios.Scenario.step` of all B swarms.

Contract with SB3 (``stable_baselines3.common.vec_env.base_vec_env.VecEnv``; the per-slot
semantics are those of ``DummyVecEnv``):

* ``reset()`` returns ``(B*N, obs_dim)`` float32; ``step`` takes actions
  ``(B*N, action_size)`` (``action_size = d`` unless the scenario adds action channels), which
  are clipped to the action space, ``[-1, 1]`` for the motion part (NaN/inf raise
  ``ValueError``), and returns
  ``(obs, rewards float32 (B*N,), dones bool (B*N,), infos list[dict])``.
* Auto-reset per swarm: when a swarm's episode ends, its N slots are done, their
  ``infos[k]["terminal_observation"]`` holds the true last observation, and ``obs[k]`` is
  already the first observation of the new episode. ``infos[k]["TimeLimit.truncated"]`` is
  ``True`` exactly when the agent's episode was cut at ``max_cycles`` without terminating (so
  SB3 bootstraps from the terminal observation), ``False`` otherwise.
* An agent that terminates (or dies) before its swarm's episode ends is done on that step and
  then, until its swarm resets, sees a zero observation, gets reward 0 and its actions are
  ignored (SuperSuit's "black death"); its slot is done again, without ``"episode"``, when the
  swarm resets.
* ``infos[k]["episode"] = {"r", "l", "t"}`` (the agent's return, its length, seconds since
  the VecEnv was created) when the agent's episode ends, so SB3 logs ``rollout/ep_rew_mean``
  without a ``Monitor`` (the return is summed in float64; VecMonitor sums float32).
  ``VecMonitor`` also works and gives the same numbers, except that it reports the
  black-death stretch of an agent that finished early as one more, zero-return episode.
* Lean infos (default): a slot's info holds its safety ``cost`` of the step (one float, never
  part of the reward) and what SB3 reads — ``terminal_observation``, ``TimeLimit.truncated``
  and ``episode`` (with the episode's cost as ``"c"``) on the steps where the slot is done.
  The reward terms and metrics stay reachable as arrays:
  ``venv.reward_terms`` (``{term: (B, N)}``, unweighted), ``venv.metrics`` (``{name: (B,)}``)
  and ``venv.last_step`` (the engine's whole :class:`~swarm_marl.envs.batched.BatchedStep`) of
  the last step; slot ``k`` is ``[k // N, k % N]``. With ``agent_infos=True`` every slot's info
  also carries per-slot copies (``metrics``: its swarm's metrics as a dict of floats,
  ``reward_terms``: its own terms, ``saturated``, ``TimeLimit.truncated``) for callbacks that
  want them, at the cost of B·N dicts per step.
* Seeding: ``seed(s)`` (what ``PPO(seed=s)`` calls) takes effect at the next ``reset()``:
  swarm ``b`` then draws from ``default_rng(SeedSequence(s).spawn(B)[b])``, so its starts
  depend only on ``(s, b)``, not on B (the per-step noise of stochastic fault options is one
  batched draw: see :mod:`swarm_marl.envs.batched`). It returns ``[s] * num_envs``, the root seed of every
  slot (not ``s + k``: the N slots of a swarm share one generator).
* ``get_attr(name)`` returns one value per slot: swarm-level values (``params``,
  ``scenario``, ``observation_layout``, ``max_cycles``, ``positions``, ``velocities``,
  ``headings`` (unicycle θ, ``None`` for the single integrator), ``alive``,
  ``t``, ``np_random``, ``render_mode``; unknown names fall back to the scenario, then its
  params, e.g. ``"n_agents"``) are repeated for the N slots of a swarm; ``swarm_index``,
  ``agent_index``, ``agent_id``, ``position``, ``velocity`` and ``heading`` are per slot. ``set_attr``
  changes ``max_cycles`` (for all slots at once only: it is shared) or stores a per-slot user
  attribute. ``env_method("render")`` renders the slot's swarm. ``env_is_wrapped`` is all
  ``False``.
* ``render()`` returns swarm 0 as an ``uint8 (H, W, 3)`` image (matplotlib, imported lazily).

torch and stable_baselines3 are imported only when :func:`sb3_vec_env` is first called.
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Any, Iterable, Sequence

import numpy as np

from swarm_marl.envs.batched import BatchedSwarmEnv, EngineView, check_render_mode
from swarm_marl.scenarios import Scenario

# ``SwarmVecEnv`` (the class) is public too but built lazily by the module ``__getattr__``, so
# it stays out of ``__all__``: a star-import must not import SB3/torch.
__all__ = ["sb3_vec_env"]

#: attributes that only ``set_attr`` on all slots at once may change (shared by all swarms)
_SHARED_SETTABLE = ("max_cycles",)


def sb3_vec_env(scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                seed: int | None = None, render_mode: str | None = "rgb_array",
                obs_mode: str = "flat", agent_infos: bool = False, **config: Any):
    """The scenario as a Stable-Baselines3 ``VecEnv``, one slot per agent (B·N slots).

    Args:
        scenario: a registered scenario name (:func:`swarm_marl.scenario_names`) or instance.
        num_swarms: number of independent swarms B (>= 1).
        seed: root seed for the first ``reset()`` (see the module docstring); ``None`` draws
            fresh entropy. ``PPO(seed=...)`` re-seeds through :meth:`VecEnv.seed`.
        render_mode: ``"rgb_array"`` (default: ``render()`` returns swarm 0 as an image),
            ``"human"`` (a matplotlib window) or ``None``.
        obs_mode: only ``"flat"`` is supported (the flat float32 ``Box``; the field slices are
            in ``venv.observation_layout``). For ``"dict"`` observations use the PettingZoo
            env through SuperSuit.
        agent_infos: also put per-slot copies of the metrics and reward terms into every
            slot's info (off by default: the arrays are in ``venv.reward_terms`` and
            ``venv.metrics``).
        **config: scenario parameters (``n_agents``, ``max_cycles``, ``reward_weights``, …)
            and ``out_of_bounds`` (``"clip"``, the default, or ``"error"``).

    Returns:
        A :class:`SwarmVecEnv` (a subclass of ``stable_baselines3.common.vec_env.VecEnv``).

    Example::

        from stable_baselines3 import PPO
        venv = swarm_marl.sb3_vec_env("aggregation", num_swarms=8, n_agents=4, seed=0)
        PPO("MlpPolicy", venv, seed=0).learn(10_000)
    """
    if obs_mode != "flat":
        raise ValueError(f"sb3_vec_env supports obs_mode='flat' only, got {obs_mode!r}; for "
                         "obs_mode='dict' use supersuit.pettingzoo_env_to_vec_env_v1("
                         "swarm_marl.parallel_env(name, obs_mode='dict'))")
    return _vec_env_class()(scenario, num_swarms=num_swarms, seed=seed,
                            render_mode=render_mode, agent_infos=agent_infos, **config)


class _SlotView:
    """What ``get_attr``/``env_method`` see for slot ``k`` (agent ``k % N`` of swarm ``k // N``)."""

    def __init__(self, venv: "_SwarmVecEnvImpl", slot: int) -> None:
        self._venv = venv
        self.slot = slot
        self.swarm_index, self.agent_index = divmod(slot, venv.n_agents)

    agent_id = property(lambda self: f"agent_{self.agent_index}")
    params = property(lambda self: self._venv.batched.params)
    scenario = property(lambda self: self._venv.batched.scenario)
    observation_layout = property(lambda self: self._venv.batched.observation_layout)
    max_cycles = property(lambda self: self._venv.batched.max_cycles)
    render_mode = property(lambda self: self._venv.render_mode)
    observation_space = property(lambda self: self._venv.observation_space)
    action_space = property(lambda self: self._venv.action_space)
    np_random = property(lambda self: self._venv.batched.rngs[self.swarm_index])
    positions = property(lambda self: self._venv.batched.state.pos[self.swarm_index].copy())
    velocities = property(lambda self: self._venv.batched.state.vel[self.swarm_index].copy())
    headings = property(lambda self: None if (h := self._venv.batched.state.heading) is None
                        else h[self.swarm_index].copy())
    alive = property(lambda self: self._venv.batched.state.alive[self.swarm_index].copy())
    t = property(lambda self: int(self._venv.batched.state.t[self.swarm_index]))
    position = property(lambda self: self.positions[self.agent_index])
    velocity = property(lambda self: self.velocities[self.agent_index])
    heading = property(lambda self: None if (h := self.headings) is None
                       else float(h[self.agent_index]))

    def render(self):
        """An ``uint8 (H, W, 3)`` image of this slot's swarm."""
        return self._venv._render_swarm(self.swarm_index)

    def get_wrapper_attr(self, name: str) -> Any:
        """Gymnasium-style attribute lookup (what ``DummyVecEnv.get_attr`` calls)."""
        return getattr(self, name)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        custom = self._venv._custom_attrs[self.slot]
        if name in custom:
            return custom[name]
        sc = self._venv.batched.scenario
        if hasattr(sc, name):
            return getattr(sc, name)
        if hasattr(sc.params, name):
            return getattr(sc.params, name)
        raise AttributeError(f"swarm VecEnv slots have no attribute {name!r}")


_VIEW_NAMES = frozenset({n for n in dir(_SlotView) if not n.startswith("_")}
                        | {"slot", "swarm_index", "agent_index"})


class _SwarmVecEnvImpl(EngineView):
    """The implementation of :class:`SwarmVecEnv`; combined with SB3's ``VecEnv`` lazily."""

    def __init__(self, scenario: str | Scenario = "aggregation", num_swarms: int = 1,
                 seed: int | None = None, render_mode: str | None = "rgb_array",
                 agent_infos: bool = False, **config: Any) -> None:
        check_render_mode(render_mode)
        if not isinstance(agent_infos, (bool, np.bool_)):
            raise ValueError(f"agent_infos must be a bool, got {agent_infos!r}")
        self.agent_infos = bool(agent_infos)
        self.batched = BatchedSwarmEnv(scenario, num_swarms=num_swarms, seed=seed, **config)
        self.engine = self.batched  # the name every view uses
        b = self.batched
        self.num_swarms, self.n_agents = b.num_swarms, b.n_agents
        n_envs = b.num_swarms * b.n_agents
        self.render_mode = render_mode
        self._custom_attrs: list[dict[str, Any]] = [{} for _ in range(n_envs)]
        self._actions: np.ndarray | None = None
        self._pending_seed: tuple[int | None] | None = None
        self._t0 = time.time()
        super().__init__(n_envs, b.observation_space, b.action_space)
        self.metadata = {**self.metadata, "render_fps": 20,
                         "name": f"{b.scenario.name}_v{b.scenario.version}"}

    # -- properties ---------------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        """The scenario shared by all swarms."""
        return self.batched.scenario

    @property
    def last_step(self):
        """The engine's :class:`~swarm_marl.envs.batched.BatchedStep` of the last step."""
        if self.batched.last is None:
            raise RuntimeError("no step taken since the last reset()")
        return self.batched.last

    @property
    def reward_terms(self) -> dict[str, np.ndarray]:
        """The last step's unweighted reward terms ``{term: (B, N)}`` (slot k = [k // N, k % N])."""
        return self.last_step.terms

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """The last step's swarm metrics ``{name: (B,)}``."""
        return self.last_step.metrics

    def lambda2(self) -> np.ndarray:
        """λ2 of each swarm's current proximity graph ``(B,)``, computed now."""
        return self.batched.lambda2()

    def slot(self, swarm: int, agent: int) -> int:
        """The slot index of agent ``agent`` of swarm ``swarm`` (``swarm * N + agent``)."""
        return swarm * self.n_agents + agent

    # -- SB3 API ------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed every swarm at the next ``reset()`` from ``SeedSequence(seed).spawn(B)``."""
        if seed is not None and (isinstance(seed, bool) or int(seed) != seed or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self._pending_seed = (None if seed is None else int(seed),)
        return [self._pending_seed[0]] * self.num_envs

    def reset(self) -> np.ndarray:
        if self._pending_seed is not None:
            self.batched.seed(self._pending_seed[0])
            self._pending_seed = None
        opts = [self._options[self.slot(b, 0)] for b in range(self.num_swarms)]
        obs, _ = self.batched.reset(options=opts if any(opts) else None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._actions = None
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        act = np.asarray(actions)
        d = self.batched.action_size
        if act.shape != (self.num_envs, d):
            raise ValueError(f"actions must have shape ({self.num_envs}, {d}) (num_envs = "
                             f"num_swarms * n_agents, action_size), got {act.shape}")
        self._actions = act.reshape(self.num_swarms, self.n_agents, d)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async() (or before reset())")
        act, self._actions = self._actions, None
        out = self.batched.step(act)
        n_envs, n = self.num_envs, self.n_agents
        final = out.final_obs.reshape(n_envs, -1)
        obs = out.obs.reshape(n_envs, -1)
        terminated = out.terminated.reshape(-1)
        ended = terminated | out.truncated.reshape(-1)
        dones = ended | np.repeat(out.done, n)
        # black death: slots finished before their swarm (zero obs until the swarm resets)
        dead = ~self.batched.active.reshape(-1)
        if dead.any():
            obs = obs.copy()  # never write into the engine's observation array
            obs[dead] = 0.0
        rewards = out.reward.reshape(-1).astype(np.float32)
        if self.agent_infos:
            metrics = out.swarm_metrics()
            terms = [t for row in out.agent_terms() for t in row]
            trunc = out.truncated.reshape(-1).tolist()
            sat = out.saturated.reshape(-1).tolist()
            cost = out.cost.reshape(-1).tolist()
            infos = [{"cost": cost[k], "metrics": dict(metrics[k // n]), "reward_terms": terms[k],
                      "saturated": sat[k], "TimeLimit.truncated": trunc[k]}
                     for k in range(n_envs)]
        else:
            infos = [{"cost": c} for c in out.cost.reshape(-1).tolist()]
        done_idx = np.flatnonzero(dones)
        if done_idx.size:
            was_active = out.active.reshape(-1)
            trunc_flat = out.truncated.reshape(-1)
            ret = out.episode_return.reshape(-1)
            ep_cost = out.episode_cost.reshape(-1)
            length = out.episode_length.reshape(-1)
            elapsed = round(time.time() - self._t0, 6)
            for k in done_idx.tolist():
                info = infos[k]
                info["TimeLimit.truncated"] = bool(trunc_flat[k])
                if was_active[k]:
                    info["terminal_observation"] = final[k].copy()
                else:
                    info["terminal_observation"] = np.zeros_like(final[k])
                if ended[k]:
                    info["episode"] = {"r": float(ret[k]), "l": int(length[k]), "t": elapsed,
                                       "c": float(ep_cost[k])}
        return obs, rewards, dones, infos

    def close(self) -> None:
        self.batched.close()

    # -- attributes -----------------------------------------------------------------------
    def _indices(self, indices) -> list[int]:
        idx = list(self._get_indices(indices))
        for k in idx:
            if not 0 <= int(k) < self.num_envs:
                raise ValueError(f"env indices must lie in [0, {self.num_envs - 1}], got {k}")
        return [int(k) for k in idx]

    def get_attr(self, attr_name: str, indices: Iterable[int] | int | None = None) -> list[Any]:
        """One value per slot (see the module docstring for what each name means)."""
        if attr_name == "render_mode":  # read by VecEnv.__init__ before anything else
            return [self.render_mode] * len(self._indices(indices))
        return [getattr(_SlotView(self, k), attr_name) for k in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any,
                 indices: Iterable[int] | int | None = None) -> None:
        """Set ``max_cycles`` (all slots at once) or a per-slot user attribute."""
        idx = self._indices(indices)
        if attr_name in _SHARED_SETTABLE:
            if sorted(idx) != list(range(self.num_envs)):
                raise ValueError(f"{attr_name!r} is shared by all swarms: set it for all "
                                 f"{self.num_envs} slots (indices=None), got indices {idx[:8]}…")
            setattr(self.batched, attr_name, value)
            return
        if attr_name in _VIEW_NAMES:
            raise ValueError(f"{attr_name!r} is read-only in a swarm VecEnv (it is derived from "
                             "the swarm state or configuration); settable: "
                             f"{list(_SHARED_SETTABLE)} or any new attribute name")
        for k in idx:
            self._custom_attrs[k][attr_name] = value

    def env_method(self, method_name: str, *method_args, indices=None,
                   **method_kwargs) -> list[Any]:
        """Call ``method_name`` on each slot's view (e.g. ``"render"``) or stored attribute."""
        return [getattr(_SlotView(self, k), method_name)(*method_args, **method_kwargs)
                for k in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """No slot is wrapped in a Gymnasium wrapper."""
        return [False] * len(self._indices(indices))

    # -- rendering ------------------------------------------------------------------------
    def _render_swarm(self, b: int, mode: str | None = None):
        return self.batched.render_swarm(b, mode or self.render_mode or "rgb_array")

    def render(self, mode: str | None = None):
        """Swarm 0 as ``uint8 (H, W, 3)`` (``rgb_array``), or drawn in a window (``human``)."""
        mode = mode or self.render_mode
        if mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "or 'human' to sb3_vec_env", stacklevel=2)
            return None
        check_render_mode(mode)
        return self._render_swarm(0, mode)

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One image per slot (each swarm drawn once; its N slots share the image)."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but get_images() needs "
                          "'rgb_array'", stacklevel=2)
            return [None] * self.num_envs
        frames = [self._render_swarm(b, "rgb_array") for b in range(self.num_swarms)]
        return [frames[k // self.n_agents] for k in range(self.num_envs)]

    def __repr__(self) -> str:
        b = self.batched
        return (f"SwarmVecEnv({b.scenario.name!r}, num_swarms={b.num_swarms}, "
                f"n_agents={b.n_agents}, num_envs={self.num_envs})")


@functools.cache
def _vec_env_class() -> type:
    """Build ``SwarmVecEnv`` (``_SwarmVecEnvImpl`` + SB3's ``VecEnv``) on first use."""
    try:
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("sb3_vec_env needs stable-baselines3: pip install "
                          "'swarm-marl[train]'") from exc
    cls = type("SwarmVecEnv", (_SwarmVecEnvImpl, VecEnv), {
        "__module__": __name__, "__qualname__": "SwarmVecEnv",
        "__doc__": "A swarm scenario as an SB3 ``VecEnv`` (see :mod:`swarm_marl.envs.sb3`)."})
    return cls


def __getattr__(name: str) -> Any:
    # ``SwarmVecEnv`` is created lazily so that importing this module imports no SB3/torch
    if name == "SwarmVecEnv":
        return _vec_env_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
