"""The JAX engine's starts against the numpy engine's (issue 21, item 1: ``reset`` and its
``options``): a given start gives the numpy start's state and observations; a drawn start
meets the numpy start's constraints (connected proximity graph, obstacle layouts clear of
the start box and the goal, a strongly connected digraph) and follows its distribution."""

from __future__ import annotations

import math

import numpy as np
import pytest

jax = pytest.importorskip("jax")

import swarm_marl  # noqa: E402
from swarm_marl.core.comm import is_strongly_connected  # noqa: E402
from swarm_marl.core.geometry import pairwise_distances  # noqa: E402
from swarm_marl.core.graphs import connected_components, proximity_adjacency  # noqa: E402
from swarm_marl.jax import state_to_numpy  # noqa: E402

#: scenario, config, the extras and observation fields that a given start fixes
GIVEN = {
    "aggregation": ({"n_agents": 5, "dynamics": "unicycle"}, None),
    "obstacles": ({"n_agents": 5}, ("time_to_goal", "goal_distance_prev")),
    "path_following": ({"n_agents": 5, "path": "lemniscate"}, ("path_s", "path_psi_hat")),
    "rendezvous": ({"n_agents": 5, "require_strongly_connected": False},
                   ("initial_values", "target", "delivered", "outbox")),
}


@pytest.mark.parametrize("name", list(GIVEN))
def test_given_start_is_the_numpy_start(name):
    config, keys = GIVEN[name]
    env = swarm_marl.jax_env(name, **config)
    np_sc = env.scenario.np
    p = np_sc.params
    rng = np.random.default_rng(7)
    pos = np_sc.initial_state(rng, 1).pos[0].astype(np.float32).astype(np.float64)
    options = {"initial_positions": pos}
    if np_sc.unicycle:
        options["initial_headings"] = rng.uniform(-3, 3, p.n_agents)
    obs, state = env.reset(jax.random.key(0), options=options)
    want = np_sc.initial_state(np.random.default_rng(1), 1, options)
    got = state_to_numpy(env, state)
    np.testing.assert_allclose(got.pos, want.pos, atol=1e-6)
    assert set(got.extras) == set(want.extras)
    for k, v in want.extras.items():
        assert got.extras[k].shape == v.shape, k
    for k in keys or ():
        np.testing.assert_allclose(got.extras[k], want.extras[k], rtol=1e-5, atol=1e-5,
                                   err_msg=k)
    if keys is None:  # nothing random in the start: the observations are the numpy ones
        graph = np_sc.perceive(want)
        flat = np_sc.layout.flatten(np_sc.observe(want, graph))[0]
        got_obs = np.stack([np.asarray(obs[a]) for a in env.agents])
        np.testing.assert_allclose(got_obs, flat, rtol=1e-5, atol=1e-5)


def _starts(env, count: int, seed: int = 0):
    keys = jax.random.split(jax.random.key(seed), count)
    obs, state = jax.jit(jax.vmap(env.reset))(keys)
    flat = np.stack([np.asarray(obs[a]) for a in env.agents], axis=1)
    assert np.all(np.isfinite(flat))
    return state


def test_drawn_starts_are_connected_and_follow_the_numpy_distribution():
    env = swarm_marl.jax_env("aggregation", n_agents=10)
    p = env.params
    state = _starts(env, 256)
    pos = np.asarray(state.swarm.pos, np.float64)
    s = p.spread
    assert np.all(np.abs(pos) <= s + 1e-6)
    dist = pairwise_distances(pos)
    adj = proximity_adjacency(dist, p.visibility_radius)
    assert np.all(connected_components(adj)[0] == 1)
    assert p.separated_start  # the v1 default: no two robots start inside each other
    assert np.all(dist[:, ~np.eye(p.n_agents, dtype=bool)] >= p.collision_distance)
    want = env.scenario.np.initial_state(np.random.default_rng(0), 256).pos
    # the same distribution: the mean distance to the barycenter within 4 standard errors
    def spread_of(x):
        return np.linalg.norm(x - x.mean(axis=1, keepdims=True), axis=-1).mean(axis=1)
    a, b = spread_of(pos), spread_of(want)
    se = math.sqrt(a.var() / a.size + b.var() / b.size)
    assert abs(a.mean() - b.mean()) < 4 * se


def test_unicycle_headings_are_uniform():
    env = swarm_marl.jax_env("aggregation", n_agents=10, dynamics="unicycle")
    theta = np.asarray(_starts(env, 64).swarm.extras["heading"])
    assert np.all((theta >= -math.pi) & (theta < math.pi))
    assert abs(np.mean(np.cos(theta))) < 0.1 and abs(np.mean(np.sin(theta))) < 0.1


@pytest.mark.parametrize("layout", ["random", pytest.param("clustered", marks=pytest.mark.slow)])
def test_obstacle_layouts_keep_clear_of_start_and_goal(layout):
    env = swarm_marl.jax_env("obstacles", n_agents=6, obstacle_layout=layout)
    p = env.params
    ex = _starts(env, 32).swarm.extras
    start, goal = np.asarray(p.start_center), np.asarray(p.goal)
    gap = max(p.safety_margin, p.collision_distance)
    c = np.asarray(ex["obstacle_disc_centers"], np.float64)
    r = np.asarray(ex["obstacle_disc_radii"], np.float64)
    assert c.shape == (32, p.n_discs, 2)
    assert np.all((r >= p.disc_radius_range[0] - 1e-6) & (r <= p.disc_radius_range[1] + 1e-6))
    box = np.maximum(np.abs(c - start) - p.spread, 0.0)
    assert np.all(np.linalg.norm(box, axis=-1) > r + gap - 1e-5)
    assert np.all(np.linalg.norm(c - goal, axis=-1) - p.goal_radius > r + gap - 1e-5)
    if layout == "clustered":
        sep = np.linalg.norm(c[:, :, None] - c[:, None], axis=-1)
        need = r[:, :, None] + r[:, None] + gap
        off = ~np.eye(p.n_discs, dtype=bool)
        assert np.all(sep[:, off] >= need[:, off] - 1e-5)
    else:
        ends = np.asarray(ex["obstacle_wall_ends"]) - np.asarray(ex["obstacle_wall_starts"])
        length = np.linalg.norm(ends, axis=-1)
        assert np.all((length >= p.wall_length_range[0] - 1e-5)
                      & (length <= p.wall_length_range[1] + 1e-5))


def test_fixed_obstacles_start_outside_them():
    obstacles = {"disc_centers": [[0.0, 0.0]], "disc_radii": [1.0]}
    env = swarm_marl.jax_env("obstacles", n_agents=6, obstacles=obstacles)
    pos = np.asarray(_starts(env, 32).swarm.pos, np.float64)
    assert np.all(np.linalg.norm(pos, axis=-1) > 1.0)


def test_rendezvous_digraph_is_strongly_connected():
    env = swarm_marl.jax_env("rendezvous", n_agents=8, link_model="path_loss")
    ex = _starts(env, 32).swarm.extras
    adj = np.asarray(ex["adjacency"], np.float64)
    assert np.all(is_strongly_connected(adj)) and bool(np.all(ex["strongly_connected"]))
    w = np.asarray(ex["link_weights"])
    lo, hi = env.params.weight_range
    off = ~np.eye(8, dtype=bool)
    assert np.all((w[:, off] >= lo) & (w[:, off] <= hi)) and np.all(w[:, ~off] == 0)
    seeds = np.asarray(ex["link_seed"])
    assert seeds.dtype == np.uint32 and len({tuple(s) for s in seeds}) == 32
