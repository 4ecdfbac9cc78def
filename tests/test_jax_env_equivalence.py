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
from swarm_marl.core.metrics import cohesion_metrics  # noqa: E402
from swarm_marl.jax import jax_env, state_from_numpy  # noqa: E402
from swarm_marl.scenarios import SwarmState  # noqa: E402

#: float32 tolerance of a comparison with the float64 reference
RTOL, ATOL = 2e-4, 2e-4
#: how close to a discontinuity a state may come
MARGIN = 1e-4

SETTINGS = settings(max_examples=16, deadline=None, derandomize=True,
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
def _engine(case: str):
    """``(env, jitted scenario step)`` of a case of :data:`CASES`, shared by its examples."""
    env = jax_env(case.split("-")[0], **CASES[case])
    return env, jax.jit(env.scenario.step)


def _f32(x):
    return np.asarray(x, np.float64).astype(np.float32).astype(np.float64)


def _random_state(np_sc, seed: int, squeeze: float, shift: float, dead: tuple,
                  t: int) -> SwarmState:
    """A numpy state of one swarm: a seeded start, squeezed about its barycenter and moved by
    ``shift`` of the way to the goal (around the path, out of the rendezvous arena), random
    velocities and headings, some robots dead; float32-representable. ``squeeze = 0`` puts the
    swarm in a safe formation where the task is done (a ring at the goal, on the virtual
    target, around the consensus target), so that success criteria hold."""
    rng = np.random.default_rng(seed)
    st0 = np_sc.initial_state(rng, 1)
    p = np_sc.params
    n, d = p.n_agents, p.dim
    c = st0.pos.mean(axis=1, keepdims=True)
    pos = c + squeeze * (st0.pos - c)
    if getattr(p, "goal", None) is not None:
        pos = pos + shift * (np.asarray(p.goal) - np.asarray(p.start_center))
    elif getattr(p, "path", None) is not None:
        # to the path point ahead of the start (the path obstacle sits there)
        target = p.path.point(p.start_abscissa + 10.0 * shift)
        pos = pos + shift * (target - c[0, 0])
    elif "target" in st0.extras:
        pos = pos + shift * 2.5 * p.spread * np.eye(d)[0]  # robots leave the arena
    if squeeze == 0.0:
        angle = 2 * np.pi * np.arange(n) / n + rng.uniform(0, 1)
        ring = np.zeros((n, d))
        ring[:, 0], ring[:, 1] = np.cos(angle), np.sin(angle)
        if getattr(p, "goal", None) is not None:
            centre = np.asarray(p.goal)
        elif getattr(p, "path", None) is not None:
            centre = p.path.point(st0.extras["path_s"][0])
        elif "target" in st0.extras and p.target == "positions":
            centre = st0.extras["target"][0]
        else:
            centre = c[0, 0]
        radius = 0.05 if "target" in st0.extras else 0.25 / max(np.sin(np.pi / n), 0.2)
        pos = (centre + radius * ring + rng.normal(0.0, 0.1 * radius, (n, d)))[None]
    pos = _f32(pos)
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
    if squeeze == 0.0:  # at rest in the formation (a velocity is the next step's, not zero)
        vel = _f32(vel * 0.05)
    if "heading" in extras:
        extras["heading"] = _f32(rng.uniform(-math.pi, math.pi, (1, n)))
    if "faults" in extras:
        h = rng.normal(size=(1, n, d))
        extras["faults"][:, :, 0, :] = _f32(h / np.linalg.norm(h, axis=-1, keepdims=True))
    if "path_s" in extras and squeeze != 0.0:  # the virtual target off the foot point
        extras["path_s"] = _f32(extras["path_s"] + rng.uniform(-3.0, 3.0, 1))
        extras["path_psi_hat"] = _f32(extras["path_psi_hat"] + rng.uniform(-1.0, 1.0, 1))
    if "outbox" in extras:  # messages in flight
        bound = min(p.message_bound, 100.0)
        for k in ("outbox", "message_ring"):
            if k in extras:
                extras[k] = _f32(rng.uniform(-bound, bound, extras[k].shape))
        if "sent_ring" in extras:
            extras["sent_ring"] = rng.random(extras["sent_ring"].shape) < 0.7
        extras["delivered"] = extras["adjacency"] * (rng.random(extras["adjacency"].shape) < 0.7)
    if "success_streak" in extras:  # somewhere into a success window, often at its end
        w = p.success_window
        extras["success_streak"] = np.array([rng.choice([w - 1, w - 1, w, 0,
                                                         rng.integers(0, w)])])
        extras["success_violated"] = rng.random(1) < 0.15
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
    if hasattr(np_sc, "obstacle_set"):
        _, sd = np_sc.obstacle_set(new).query(new.pos)
        sd = sd[0]
        for edge in (0.0, p.obstacle_range):
            if np.any(np.abs(sd - edge) < MARGIN):
                return False
        srt = np.sort(sd, axis=-1)
        if srt.shape[-1] > 1 and np.min(np.diff(srt, axis=-1)) < MARGIN:
            return False
    if hasattr(np_sc, "comm_adjacency") and p.comm_topology == "position":
        links = {k: new.extras[k] for k in ("ranges", "link_weights", "shadowing")}
        if p.link_model == "range":
            edge = dist - new.extras["ranges"][0][None, :]
        else:
            ne, d0 = p.path_loss_exponent, 0.1
            edge = (10 * ne * np.log10(new.extras["ranges"][0] / d0)[None, :]
                    - 10 * ne * np.log10(np.maximum(dist, d0) / d0) + links["shadowing"][0])
        if np.any(np.abs(edge[off]) < MARGIN):
            return False
    if not _task_well_posed(np_sc, new):
        return False
    goal = getattr(p, "goal", None)
    if goal is not None and not hasattr(p, "path"):
        xb = new.pos[0][new.alive[0]].mean(axis=0)
        if abs(np.linalg.norm(xb - np.asarray(goal)) - p.goal_radius) < MARGIN:
            return False
        if np.any(np.abs(np.linalg.norm(new.pos[0] - np.asarray(goal), axis=-1)
                         - p.goal_radius) < MARGIN):
            return False
    return True


def _task_well_posed(np_sc, new: SwarmState) -> bool:
    """No success threshold within :data:`MARGIN` (docs/theory.md §7.7 criteria)."""
    p = np_sc.params
    alive = new.alive[0]
    near = []
    if hasattr(p, "radius_tolerance"):
        metric, bound = p.interaction.swarm_radius_bound(alive.sum())
        radius = cohesion_metrics(new.pos, new.alive)[metric][0]
        near.append(radius - (1.0 + p.radius_tolerance) * bound)
    if hasattr(p, "track_tolerance"):
        s1, y1, _ = np_sc.path_errors(new)
        near += [abs(s1[0]) - p.track_tolerance, abs(y1[0]) - p.track_tolerance]
    if hasattr(p, "consensus_tolerance"):
        err, dis = np_sc._errors(new)
        tol = p.consensus_tolerance * p.value_scale
        near += list(err[0][alive] - tol) + list(dis[0][alive] - tol)
        near += list((np.abs(new.pos[0]) - p.arena_half_width).ravel())
    return not np.any(np.abs(np.asarray(near, float)) < MARGIN)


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


def check_step(case: str, seed: int, squeeze: float, shift: float, dead: tuple, t: int,
               actions_u: np.ndarray, key_seed: int) -> None:
    """One step from the same state in both engines, every output compared."""
    env, step = _engine(case)
    sc = env.scenario
    np_sc = sc.np
    p = np_sc.params
    state = _random_state(np_sc, seed, squeeze, shift, dead, t)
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
        if k in ("heading", "path_psi_hat"):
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
    assert set(got.cost_terms) == set(want.cost_terms)
    for k, v in want.cost_terms.items():
        _close(f"cost_terms[{k!r}]", got.cost_terms[k], v[0])
    _close("cost", got.cost, want.cost[0])
    assert bool(got.success) == bool(want.success[0])
    _close("terminated", got.terminated, want.terminated[0])
    metrics = dict(want.metrics)
    assert set(got.metrics) == set(metrics)
    for k, v in metrics.items():
        _close(f"metrics[{k!r}]", got.metrics[k], np.asarray(v)[0])


def _example(n: int):
    """The hypothesis strategy of one step's random inputs for ``n`` robots."""
    return st.tuples(
        st.integers(0, 2**31 - 1),                               # numpy start seed
        st.sampled_from([0.0, 1.0, 0.35, 0.08, 1.6]),            # squeeze (0: formation)
        st.sampled_from([0.0, 0.3, 0.5, 0.7]),                   # shift towards the goal
        st.lists(st.integers(0, n - 1), max_size=3).map(tuple),  # dead robots
        st.integers(0, 40),                                      # step counter
        st.integers(0, 2**31 - 1),                               # action seed
        st.integers(0, 2**31 - 1),                               # JAX key seed
    )


def run_equivalence(case: str, example) -> None:
    seed, squeeze, shift, dead, t, act_seed, key_seed = example
    env, _ = _engine(case)
    size = env.scenario.n * env.scenario.action_size
    u = np.random.default_rng(act_seed).uniform(-0.1, 1.1, size)  # some at the bounds
    u = np.clip(u, 0.0, 1.0)
    check_step(case, seed, squeeze, shift, dead, t, u, key_seed)


# ---------------------------------------------------------------------------------------------
# the matrix: every scenario, both dynamics
# ---------------------------------------------------------------------------------------------
CASES = {
    "aggregation": {"n_agents": 7},
    "aggregation_v0": {"n_agents": 7},
    "aggregation-box-3d": {"n_agents": 6, "dim": 3, "saturation": "box", "max_neighbors": 3},
    "aggregation-unicycle": {"n_agents": 6, "dynamics": "unicycle", "saturation": "smooth"},
    "aggregation-unicycle-body": {"n_agents": 6, "dynamics": "unicycle", "body_frame": True,
                                  "reverse": False},
    "obstacles": {"n_agents": 6},
    "obstacles_v0": {"n_agents": 6},
    "obstacles-points-unicycle": {"n_agents": 5, "max_obstacle_points": 3, "n_discs": 3,
                                  "n_walls": 2, "dynamics": "unicycle", "body_frame": True},
    "obstacles-clustered": {"n_agents": 5, "obstacle_layout": "clustered",
                            "max_obstacle_points": 2},
    "obstacles-fixed-3d": {"n_agents": 5, "dim": 3, "obstacles": {
        "disc_centers": [[6.0, 0.0, 0.0]], "disc_radii": [1.0],
        "box_lows": [[8.0, -1.0, -1.0]], "box_highs": [[9.0, 1.0, 0.5]],
        "wall_starts": [[5.0, 2.0, 0.0]], "wall_ends": [[7.0, 3.0, 0.0]],
        "wall_half_widths": [0.2]}},
    "path_following": {"n_agents": 6},
    "path_following_v0": {"n_agents": 6},
    "path_following-obstacle-unicycle": {"n_agents": 5, "dynamics": "unicycle",
                                         "path_obstacle": {"radius": 1.5, "offset": 0.5}},
    "path_following-line-body": {"n_agents": 5, "path": {"kind": "line", "heading": 0.3},
                                 "dynamics": "unicycle", "body_frame": True,
                                 "path_obstacle": {"s": 6.0}},
    "path_following-lemniscate": {"n_agents": 5, "path": {"kind": "lemniscate",
                                                         "form": "bernoulli"}},
    "path_following-waypoints": {"n_agents": 5, "path": {
        "kind": "waypoints", "points": [[0, 0], [12, 0], [12, 9], [0, 6]], "closed": True}},
    "rendezvous": {"n_agents": 6},
    "rendezvous-measurement-delay-loss": {"n_agents": 5, "target": "measurement",
                                          "measurement_dim": 2, "message_delay": 2,
                                          "packet_loss": 0.3, "max_in_neighbors": 2},
    "rendezvous-position-pathloss-unicycle": {"n_agents": 5, "comm_topology": "position",
                                              "link_model": "path_loss", "packet_loss": 0.5,
                                              "dynamics": "unicycle", "message_size": 3},
    "rendezvous-adjacency-3d": {"n_agents": 4, "dim": 3, "message_size": 2, "adjacency": [
        [0, 0.5, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0, 1.0], [0.25, 0.5, 0, 0]]},
    "aggregation-lambda2-smooth": {"n_agents": 6, "compute_lambda2": True,
                                   "saturation": "smooth", "interaction": "exponential"},
    # faults: failures, actuation and sensing noise, field of view
    "aggregation-faults-drift": {"n_agents": 6, "faults": {
        "failure_rate": 0.3, "failure_times": [3, -1, 0, -1, 5, -1], "failure_mode": "drift",
        "max_failures": 3, "actuation_noise": 0.2, "position_noise": 0.1,
        "range_noise_db": 3.0}},
    "aggregation-faults-box-fov": {"n_agents": 6, "saturation": "box", "faults": {
        "failure_rate": 0.1, "actuation_noise": 0.3, "min_speed": 0.4,
        "field_of_view": 2.5}},
    "obstacles-faults-unicycle-fov": {"n_agents": 5, "dynamics": "unicycle", "faults": {
        "field_of_view": 3.5, "position_noise": 0.2, "failure_times": [2, 2, -1, -1, -1],
        "failure_mode": "drift"}},
    "path_following-faults": {"n_agents": 5, "faults": {
        "failure_rate": 0.2, "min_speed": 0.2, "range_noise_db": 6.0}},
    "rendezvous-faults": {"n_agents": 5, "packet_loss": 0.2, "faults": {
        "failure_rate": 0.2, "actuation_noise": 0.1, "position_noise": 0.05,
        "field_of_view": 4.0}},
}


#: the default run: every scenario under both dynamics, and faults; the other cases (layouts,
#: paths, link models, every fault option) are marked slow
CORE = ("aggregation", "aggregation_v0", "aggregation-unicycle-body", "obstacles",
        "obstacles-points-unicycle", "path_following", "path_following-obstacle-unicycle", "rendezvous",
        "rendezvous-position-pathloss-unicycle", "aggregation-faults-drift")


@pytest.mark.parametrize("case", [c if c in CORE else pytest.param(c, marks=pytest.mark.slow)
                                  for c in CASES])
@SETTINGS
@given(example=_example(8))
def test_step_matches_numpy(case, example):
    run_equivalence(case, example)
