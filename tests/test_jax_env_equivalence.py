"""The JAX engine against the numpy reference, step for step (issue 21, item 2).

From the same state and actions, one step of :class:`swarm_marl.jax.scenarios.JaxScenario`
must give the numpy :meth:`Scenario.step`'s next state, observations, reward terms and
metrics within float32 tolerance, on every scenario and both dynamics, with and without
faults. States come from hypothesis: a seeded numpy start (which draws every scenario extra:
obstacle layouts, communication digraphs, path targets), squeezed or spread by a drawn factor
(so that collisions, contacts and disconnected graphs occur), random velocities, headings,
dead robots, step counters and actions, all rounded to float32 so that both engines start from
the very same numbers. The random draws of stochastic faults are the JAX engine's, handed to
the numpy step through a generator stand-in (:class:`DrawsRng`), so that noise too is compared
draw for draw.

A discontinuity (a distance within 1e-4 of the visibility radius, two neighbours at nearly the
same distance) can flip between float32 and float64; such states are rejected with
``assume`` (rarely: the states are continuous random draws).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

jax = pytest.importorskip("jax")
jnp = pytest.importorskip("jax.numpy")

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from swarm_marl.core.geometry import pairwise_distances  # noqa: E402
from swarm_marl.jax import jax_env, state_from_numpy  # noqa: E402
from swarm_marl.scenarios import SwarmState  # noqa: E402

#: float32 tolerance of a comparison with the float64 reference
RTOL, ATOL = 2e-4, 2e-4
#: how close to a discontinuity a state may come
MARGIN = 1e-4

SETTINGS = settings(max_examples=12, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


class DrawsRng:
    """A stand-in for the numpy step's generator that returns the JAX engine's draws.

    The numpy fault layer asks, in this order: ``random((B, N))`` (random failures),
    ``normal(size=...)`` (drift directions, only when a robot fails), then
    ``normal(0, σ, size)`` for actuation noise, range noise and position noise.
    """

    def __init__(self, step_draws: dict, sensing_draws: dict) -> None:
        self.u = step_draws.get("failure_u")
        self.drift = step_draws.get("drift_z")
        self.scaled = [d[k] for d, k in ((step_draws, "actuation_z"), (sensing_draws, "range_z"),
                                          (sensing_draws, "position_z")) if k in d]

    def random(self, size=None):
        assert self.u is not None, "numpy drew a uniform the JAX engine did not"
        return np.asarray(self.u, np.float64).reshape(size)

    def normal(self, loc=None, scale=None, size=None):
        if loc is None:
            assert self.drift is not None, "numpy drew a drift the JAX engine did not"
            return np.asarray(self.drift, np.float64).reshape(size)
        assert self.scaled, "numpy drew more normals than the JAX engine"
        z = np.asarray(self.scaled.pop(0), np.float64).reshape(size)
        return loc + scale * z


@lru_cache(maxsize=None)
def _engine(scenario: str, config: tuple):
    """``(env, jitted scenario step)`` per configuration, shared by the examples."""
    env = jax_env(scenario, **_thaw(config))
    sc = env.scenario
    return env, jax.jit(sc.step)


def _thaw(config: tuple) -> dict:
    return {k: (dict(v) if isinstance(v, tuple) and v and isinstance(v[0], tuple) else v)
            for k, v in config}


def _freeze(config: dict) -> tuple:
    return tuple(sorted((k, tuple(sorted(v.items())) if isinstance(v, dict) else v)
                        for k, v in config.items()))


def _f32(x):
    return np.asarray(x, np.float64).astype(np.float32).astype(np.float64)


def _random_state(np_sc, seed: int, squeeze: float, dead: tuple, t: int) -> SwarmState:
    """A numpy state of one swarm: a seeded start, squeezed about its barycenter, random
    velocities and headings, some robots dead; float32-representable."""
    rng = np.random.default_rng(seed)
    st0 = np_sc.initial_state(rng, 1)
    p = np_sc.params
    n, d = p.n_agents, p.dim
    c = st0.pos.mean(axis=1, keepdims=True)
    pos = _f32(c + squeeze * (st0.pos - c))
    vel = _f32(rng.uniform(-p.max_speed, p.max_speed, (1, n, d)) / math.sqrt(d))
    alive = np.ones((1, n), bool)
    for i in dead:
        alive[0, i % n] = False
    if alive.sum() == 0:
        alive[0, 0] = True
    extras = {}
    for k, v in st0.extras.items():
        v = np.array(v)
        if v.dtype.kind == "f":
            v = _f32(v)
        extras[k] = v
    if "heading" in extras:
        extras["heading"] = _f32(rng.uniform(-math.pi, math.pi, (1, n)))
    if "faults" in extras:
        h = rng.normal(size=(1, n, d))
        extras["faults"][:, :, 0, :] = _f32(h / np.linalg.norm(h, axis=-1, keepdims=True))
    vel[~alive] = 0.0
    return SwarmState(pos, vel, alive, np.array([t], np.int64), extras)


def _well_posed(np_sc, new: SwarmState) -> bool:
    """No discontinuity within :data:`MARGIN` in the post-step perception."""
    p = np_sc.params
    dist = pairwise_distances(new.pos)[0]
    n = dist.shape[0]
    off = ~np.eye(n, dtype=bool)
    dd = dist[off]
    if np.any(np.abs(dd - p.visibility_radius) < MARGIN):
        return False
    if np.any(np.abs(dd - p.collision_distance) < MARGIN):
        return False
    for i in range(n):
        row = np.sort(dist[i][off[i] & (dist[i] <= p.visibility_radius)])
        if row.size > 1 and np.min(np.diff(row)) < MARGIN:
            return False
    return True


def _close(name, got, want, rtol=RTOL, atol=ATOL):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{name}: shape {got.shape} != {want.shape}"
    if want.dtype == bool or got.dtype == bool:
        np.testing.assert_array_equal(got, want, err_msg=name)
        return
    got, want = got.astype(np.float64), want.astype(np.float64)
    assert np.all(np.isfinite(got) == np.isfinite(want)), f"{name}: {got} != {want}"
    fin = np.isfinite(want)
    np.testing.assert_array_equal(got[~fin], want[~fin], err_msg=name)
    err = np.abs(got[fin] - want[fin])
    bad = err > atol + rtol * np.abs(want[fin])
    assert not bad.any(), f"{name}: max error {err.max():.3g}\n got  {got}\n want {want}"


def _angle_close(name, got, want):
    diff = np.angle(np.exp(1j * (np.asarray(got, np.float64) - np.asarray(want, np.float64))))
    np.testing.assert_allclose(diff, 0.0, atol=1e-4, err_msg=name)


def check_step(scenario: str, config: dict, seed: int, squeeze: float, dead: tuple, t: int,
               actions_u: np.ndarray, key_seed: int) -> None:
    """One step from the same state in both engines, every output compared."""
    env, step = _engine(scenario, _freeze(config))
    sc = env.scenario
    np_sc = sc.np
    p = np_sc.params
    state = _random_state(np_sc, seed, squeeze, dead, t)
    lo, hi = sc.action_low.astype(np.float64), sc.action_high.astype(np.float64)
    act = _f32(lo + (hi - lo) * actions_u[: p.n_agents * sc.action_size].reshape(
        1, p.n_agents, sc.action_size))
    key = jax.random.key(key_seed)
    draws, k_obs = sc.step_draws(key)
    rng = DrawsRng(draws, sc.sensing_draws(k_obs))
    want = np_sc.step(state.copy(), act.copy(), rng)
    assume(_well_posed(np_sc, want.state))
    jstate = state_from_numpy(env, state).swarm
    got = step(jstate, jnp.asarray(act[0], jnp.float32), key)
    # the next state
    _close("pos", got.state.pos, want.state.pos[0])
    _close("vel", got.state.vel, want.state.vel[0])
    _close("alive", got.state.alive, want.state.alive[0])
    assert int(got.state.t) == int(want.state.t[0])
    assert set(got.state.extras) == set(want.state.extras)
    for k, v in want.state.extras.items():
        g = sc.extras_to_numpy({k: np.asarray(got.state.extras[k])})[k]
        if k == "heading":
            _angle_close(k, g, v[0])
        else:
            _close(f"extras[{k!r}]", g, v[0])
    # observations, reward terms, reward, terminations, metrics
    lay = np_sc.layout
    obs_want = lay.flatten(want.obs)[0]
    obs_got = np.asarray(got.obs)
    for f in lay.fields:
        sl = lay.slices[f.name]
        _close(f"obs[{f.name!r}]", obs_got[:, sl], obs_want[:, sl])
    assert set(got.terms) == set(want.terms)
    for k, v in want.terms.items():
        _close(f"terms[{k!r}]", got.terms[k], v[0])
    _close("reward", got.reward, want.reward[0])
    _close("terminated", got.terminated, want.terminated[0])
    metrics = dict(want.metrics)
    assert set(got.metrics) == set(metrics)
    for k, v in metrics.items():
        _close(f"metrics[{k!r}]", got.metrics[k], np.asarray(v)[0])


def _example(n: int):
    """The hypothesis strategy of one step's random inputs for ``n`` robots."""
    return st.tuples(
        st.integers(0, 2**31 - 1),                               # numpy start seed
        st.sampled_from([1.0, 0.35, 0.08, 1.6]),                 # squeeze of the start
        st.lists(st.integers(0, n - 1), max_size=3).map(tuple),  # dead robots
        st.integers(0, 40),                                      # step counter
        st.integers(0, 2**31 - 1),                               # action seed
        st.integers(0, 2**31 - 1),                               # JAX key seed
    )


def run_equivalence(scenario: str, config: dict, example) -> None:
    seed, squeeze, dead, t, act_seed, key_seed = example
    env, _ = _engine(scenario, _freeze(config))
    size = env.scenario.n * env.scenario.action_size
    u = np.random.default_rng(act_seed).uniform(-0.1, 1.1, size)  # some outside the bounds
    u = np.clip(u, 0.0, 1.0)
    check_step(scenario, config, seed, squeeze, dead, t, u, key_seed)


# ---------------------------------------------------------------------------------------------
# the matrix: every scenario, both dynamics
# ---------------------------------------------------------------------------------------------
CASES = {
    "aggregation": {"n_agents": 7},
    "aggregation-box-3d": {"n_agents": 6, "dim": 3, "saturation": "box", "max_neighbors": 3},
    "aggregation-unicycle": {"n_agents": 6, "dynamics": "unicycle", "saturation": "smooth"},
    "aggregation-unicycle-body": {"n_agents": 6, "dynamics": "unicycle", "body_frame": True,
                                  "reverse": False},
}


@pytest.mark.parametrize("case", list(CASES))
@SETTINGS
@given(example=_example(8))
def test_step_matches_numpy(case, example):
    run_equivalence(case.split("-")[0], CASES[case], example)
