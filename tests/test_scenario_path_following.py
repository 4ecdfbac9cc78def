"""The ``path_following`` scenario: guidance broadcast, virtual target, thesis law (docs/theory.md §3.4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test

from swarm_marl.core import barycenter, interaction_forces, velocity_to_action
from swarm_marl.core.guidance import frenet_errors, guidance_step
from swarm_marl.core.paths import Circle, make_path
from swarm_marl.envs import path_following_v0
from swarm_marl.scenarios import make_scenario

WAYPOINTS = {"kind": "waypoints", "points": [[0, 0], [20, 0], [20, 20], [0, 20]],
             "closed": True, "corner_radius": 4.0}


def test_parallel_api():
    parallel_api_test(path_following_v0.parallel_env(n_agents=5), num_cycles=60)


def test_parallel_api_with_obstacle_and_dict_obs():
    parallel_api_test(path_following_v0.parallel_env(n_agents=4, obs_mode="dict",
                                                     path_obstacle={"radius": 1.0}),
                      num_cycles=30)


def test_aec_api():
    api_test(path_following_v0.env(n_agents=4, path="lemniscate"), num_cycles=30)


def test_max_cycles():
    max_cycles_test(path_following_v0)


def test_parallel_seed():
    parallel_seed_test(lambda: path_following_v0.parallel_env(n_agents=4), num_cycles=20)


def test_seeded_rollouts_are_deterministic():
    def rollout(seed):
        env = path_following_v0.parallel_env(n_agents=5, path="line")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(2)
        out = [np.stack(list(obs.values()))]
        for _ in range(30):
            obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            out.append(np.stack(list(obs.values())))
        return np.stack(out)
    np.testing.assert_array_equal(rollout(1), rollout(1))
    assert not np.array_equal(rollout(1), rollout(2))


@pytest.mark.parametrize("path", ["circle", "line", "lemniscate", WAYPOINTS])
def test_guidance_observation_equals_guidance_step_of_true_barycenter(path, rng):
    sc = make_scenario("path_following", n_agents=6, path=path)
    p = sc.params
    state, _, obs = sc.reset(rng, 3)
    for _ in range(25):
        xb = barycenter(state.pos, state.alive)
        s, psi = state.extras["path_s"], state.extras["path_psi_hat"]
        ug, s_next, psi_next, info = guidance_step(p.path, p.gains, s, psi, xb, p.dt)
        # every agent observes u_g of the current state and the barycenter's (s1, y1)
        np.testing.assert_allclose(obs["guidance_velocity"],
                                   np.broadcast_to(ug[:, None], obs["guidance_velocity"].shape),
                                   atol=1e-12)
        s1, y1, _ = frenet_errors(p.path, s, xb, psi)
        E = p.path_error_clip
        want = np.clip(np.stack([s1, y1], -1), -E, E)
        np.testing.assert_allclose(obs["path_error"], np.broadcast_to(want[:, None],
                                                                      obs["path_error"].shape),
                                   atol=1e-12)
        np.testing.assert_allclose([info["s1"], info["y1"]], [s1, y1], atol=1e-12)
        res = sc.step(state, rng.uniform(-1, 1, state.pos.shape))
        # the virtual target advanced by exactly that guidance step
        np.testing.assert_allclose(res.state.extras["path_s"], s_next, atol=1e-12)
        np.testing.assert_allclose(res.state.extras["path_psi_hat"], psi_next, atol=1e-12)
        # positions follow the base integration x' = x + dt·v
        np.testing.assert_allclose(res.state.pos, state.pos + p.dt * res.state.vel, atol=1e-12)
        state, obs = res.state, res.obs


def test_initial_virtual_target_and_start_offset():
    sc = make_scenario("path_following", n_agents=8, path={"kind": "circle", "radius": 15.0},
                       start_offset=-3.0)
    p = sc.params
    np.testing.assert_allclose(p.start_center, [18.0, 0.0], atol=1e-12)
    state, _, obs = sc.reset(np.random.default_rng(0), 4)
    xb = barycenter(state.pos, state.alive)
    s = state.extras["path_s"]
    # the target starts at the closest abscissa, heading along the path (ψ̃ = 0, s1 = 0)
    np.testing.assert_allclose(s, p.path.project(xb), atol=1e-12)
    s1, y1, pt = frenet_errors(p.path, s, xb, state.extras["path_psi_hat"])
    np.testing.assert_allclose(s1, 0.0, atol=1e-9)
    np.testing.assert_allclose(pt, 0.0, atol=1e-12)
    np.testing.assert_allclose(y1, 15.0 - np.linalg.norm(xb, axis=-1), atol=1e-9)
    assert np.all(y1 < 0)          # outside the CCW circle = right of the path


def test_thesis_swarm_law_follows_the_path():
    """Eq. (3.4.5) ẋ_i = Σ_j g(x_i − x_j) + u_g under the env's max speed (theory §3.4.2, §9 item 14)."""
    for path in ("circle", WAYPOINTS):
        sc = make_scenario("path_following", n_agents=10, path=path, compute_lambda2=False)
        p = sc.params
        state, graph, obs = sc.reset(np.random.default_rng(4), 2)
        worst_components = 1
        for _ in range(p.max_cycles):
            u = interaction_forces(p.interaction, state.pos, graph.dist, graph.adj)
            v = u + obs["guidance_velocity"]
            res = sc.step(state, velocity_to_action(v, p.saturation, p.max_speed))
            state, graph, obs = res.state, res.graph, res.obs
            worst_components = max(worst_components, int(res.metrics["components"].max()))
        m = res.metrics
        assert worst_components == 1                        # cohesive throughout
        assert np.all(m["cross_track_error"] < 0.05), m["cross_track_error"]
        assert np.all(m["along_track_error"] < 0.05), m["along_track_error"]
        assert np.all(m["course_error"] < 2e-2), m["course_error"]
        # rewards of the tracking terms are then almost 0
        assert np.all(res.terms["cross_track"] > -0.005)


def test_tracking_rewards_known_answer():
    sc = make_scenario("path_following", n_agents=3, path="line", path_error_clip=10.0)
    pos = np.array([[0.0, 4.0], [1.0, 4.0], [2.0, 4.0]])     # barycenter (1, 4): y1 = 4
    state, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    np.testing.assert_allclose(obs["path_error"][0], [[0.0, 4.0]] * 3, atol=1e-12)
    state.extras["path_s"] = np.array([-2.0])               # target 3 behind: s1 = 3
    res = sc.step(state, np.zeros((1, 3, 2)))
    # the robots stay put; the target moves by dt·ṡ = dt (U cos ψ̃ + k2 s1) with ψ̃ = 0
    p = sc.params
    s1 = 3.0 - p.dt * (p.guidance_speed + p.k2 * 3.0)
    np.testing.assert_allclose(res.terms["cross_track"][0], -0.4, atol=1e-12)
    np.testing.assert_allclose(res.terms["along_track"][0], -s1 / 10.0, atol=1e-12)
    assert res.metrics["cross_track_error"][0] == pytest.approx(4.0)
    assert res.metrics["along_track_error"][0] == pytest.approx(s1)
    # beyond the clip the observation and the reward saturate
    pos = pos + np.array([0.0, 50.0])
    state, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert obs["path_error"][0, 0, 1] == 10.0
    res = sc.step(state, np.zeros((1, 3, 2)))
    np.testing.assert_allclose(res.terms["cross_track"][0], -1.0)


def test_path_obstacle_observations_and_contact():
    r_o = 1.0
    sc = make_scenario("path_following", n_agents=3, path="line",
                       path_obstacle={"s": 10.0, "radius": 1.0}, obstacle_range=r_o,
                       contact_penalty=10.0)
    c = np.array([10.0, 0.0])
    np.testing.assert_allclose(sc.params.obstacle_center, c)
    pos = np.array([[8.5, 0.0], [10.3, 0.2], [13.0, 1.0]])
    state, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    v0 = c + (pos[0] - c) / np.linalg.norm(pos[0] - c)
    np.testing.assert_allclose(obs["obstacle_rel_pos"][0, 0], v0 - pos[0], atol=1e-12)
    np.testing.assert_array_equal(obs["obstacle_mask"][0, :, 0], [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(obs["obstacle_rel_pos"][0, 2], [0.0, 0.0])
    res = sc.step(state, np.zeros((1, 3, 2)))
    assert res.terms["clearance"][0, 1] == -10.0            # inside the disc: contact
    assert res.terms["clearance"][0, 2] == 0.0
    assert res.metrics["contacts"][0] == 1
    assert res.metrics["min_clearance"][0] < 0
    # without a path obstacle there are no obstacle fields or clearance terms
    plain = make_scenario("path_following", n_agents=3)
    assert "obstacle_rel_pos" not in plain.layout.slices
    state, _, _ = plain.reset(np.random.default_rng(0), 1)
    assert "clearance" not in plain.step(state, np.zeros((1, 3, 2))).terms


@pytest.mark.parametrize("kw", [{}, {"path": "lemniscate", "saturation": "box"},
                                {"path_obstacle": {"radius": 1.5}, "saturation": "smooth"},
                                {"path": WAYPOINTS, "guidance_speed": 1.0}])
def test_observations_stay_inside_the_declared_space(kw, rng):
    env = path_following_v0.parallel_env(n_agents=6, **kw)
    space = env.observation_space(env.possible_agents[0])
    obs, _ = env.reset(seed=int(rng.integers(1000)))
    for t in range(120):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        for a, o in obs.items():
            assert space.contains(o), (kw, t, a)


def test_batched_step_equals_per_swarm_steps(rng):
    sc = make_scenario("path_following", n_agents=5, path="lemniscate",
                       path_obstacle={"radius": 0.8})
    state, _, _ = sc.reset(rng, 3)
    for _ in range(4):
        act = rng.uniform(-1, 1, state.pos.shape)
        res = sc.step(state, act)
        for b in range(3):
            one = sc.step(state.select(slice(b, b + 1)), act[b:b + 1])
            np.testing.assert_allclose(one.state.pos[0], res.state.pos[b])
            np.testing.assert_allclose(one.state.extras["path_s"][0],
                                       res.state.extras["path_s"][b])
            for k in res.obs:
                np.testing.assert_allclose(one.obs[k][0], res.obs[k][b])
            np.testing.assert_allclose(one.reward[0], res.reward[b])
        state = res.state


def test_rgb_render():
    env = path_following_v0.parallel_env(n_agents=4, render_mode="rgb_array",
                                         path_obstacle={"radius": 1.0})
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
    img = env.render()
    assert img.ndim == 3 and img.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("kw, name", [
    ({"psi_a": math.pi / 2}, "psi_a"),
    ({"psi_a": 0.0}, "psi_a"),
    ({"k1": 0.0}, "k1"),
    ({"k2": -1.0}, "k2"),
    ({"k_phi": 0.0}, "k_phi"),
    ({"guidance_speed": 0.0}, "guidance_speed"),
    ({"guidance_speed": 1.5}, "guidance_speed"),              # > max_speed = 1
    ({"dim": 3}, "dim"),
    ({"path": {"kind": "waypoints", "points": []}}, "path.points"),
    ({"path": "spiral"}, "path"),
    ({"path": {"kind": "circle", "radius": -1.0}}, "path.radius"),
    ({"obstacle_range": 3.5}, "obstacle_range"),              # > r = 3
    ({"safety_margin": 2.0}, "safety_margin"),
    ({"path_error_clip": 0.0}, "path_error_clip"),
    ({"path_obstacle": {"s": 0.0, "radius": 1.0}}, "path_obstacle"),   # on the start box
    ({"path_obstacle": {"size": 1.0}}, "path_obstacle"),
    ({"path_obstacle": {"radius": 0.0}}, "path_obstacle.radius"),
    ({"path_obstacle": 3.0}, "path_obstacle"),
    ({"reward_weights": {"crosstrack": 1.0}}, "crosstrack"),
])
def test_invalid_params_raise_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        make_scenario("path_following", **kw)


def test_params_resolve_path_and_gains():
    p = make_scenario("path_following").params
    assert p.path == Circle(radius=15.0)
    assert p.gains.speed == p.guidance_speed == 0.4
    assert p.max_cycles == 1000
    p2 = p.replace(path=make_path("line"))
    assert p2.path == make_path("line")
