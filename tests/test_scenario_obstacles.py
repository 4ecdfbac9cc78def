"""The ``obstacles`` scenario: API, virtual-robot observation, rewards (docs/theory.md §4.1.4-§4.2, §10.6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test

from swarm_marl.core.obstacles import ObstacleSet, box_query, closest_boundary
from swarm_marl.envs import obstacles_v0
from swarm_marl.scenarios import make_scenario

# a fixed layout with every obstacle kind, clear of the start box of n = 8 (half-side ≈ 2.84)
LAYOUT = {
    "disc_centers": [[5.0, 0.0], [8.0, 3.0]],
    "disc_radii": [1.0, 0.5],
    "box_lows": [[5.0, -4.0]],
    "box_highs": [[6.0, -3.0]],
    "wall_starts": [[10.0, -2.0]],
    "wall_ends": [[10.0, 2.0]],
    "wall_half_widths": [0.2],
}


def _boundary_samples(obs: ObstacleSet, m: int = 20000) -> np.ndarray:
    """Dense samples of every obstacle boundary (a brute-force reference, 2-D)."""
    th = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
    circ = np.stack([np.cos(th), np.sin(th)], axis=-1)
    t = np.linspace(0.0, 1.0, m)[:, None]
    pts = []
    for c, r in zip(np.reshape(obs.disc_centers, (-1, 2)), np.ravel(obs.disc_radii), strict=True):
        pts.append(c + r * circ)
    for lo, hi in zip(np.reshape(obs.box_lows, (-1, 2)), np.reshape(obs.box_highs, (-1, 2)),
                      strict=True):
        corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]], lo]
        for a, b in zip(corners[:-1], corners[1:], strict=True):
            pts.append(np.asarray(a) + t * (np.asarray(b) - np.asarray(a)))
    for a, b, w in zip(np.reshape(obs.wall_starts, (-1, 2)), np.reshape(obs.wall_ends, (-1, 2)),
                       np.ravel(obs.wall_half_widths), strict=True):
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])
        side = a + t * (b - a)
        cand = np.concatenate([side + w * n, side - w * n, a + w * circ, b + w * circ])
        # keep the capsule's boundary: distance to the segment equal to w
        tt = np.clip((cand - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        dseg = np.linalg.norm(cand - (a + tt[:, None] * (b - a)), axis=1)
        pts.append(cand[dseg > w - 1e-9])
    return np.concatenate(pts)


def _reference_obstacle_obs(obs: ObstacleSet, pos: np.ndarray, r_o: float):
    """Slow double loop: per robot, the nearest boundary sample, if within r_o."""
    samples = _boundary_samples(obs)
    rel = np.zeros_like(pos)
    mask = np.zeros(len(pos))
    dist = np.zeros(len(pos))
    for i, x in enumerate(pos):
        d = np.linalg.norm(samples - x, axis=1)
        k = int(np.argmin(d))
        dist[i] = d[k]
        if d[k] <= r_o:
            rel[i] = samples[k] - x
            mask[i] = 1.0
    return rel, mask, dist


def _step_zero(sc, state):
    return sc.step(state, np.zeros(state.pos.shape))


# ---------------------------------------------------------------------------------------------
# PettingZoo contracts
# ---------------------------------------------------------------------------------------------
def test_parallel_api():
    parallel_api_test(obstacles_v0.parallel_env(n_agents=5), num_cycles=60)


def test_parallel_api_dict_obs_fixed_layout():
    parallel_api_test(obstacles_v0.parallel_env(n_agents=4, obs_mode="dict", obstacles=LAYOUT),
                      num_cycles=30)


def test_aec_api():
    api_test(obstacles_v0.env(n_agents=4), num_cycles=30)


def test_max_cycles():
    max_cycles_test(obstacles_v0)


def test_parallel_seed():
    parallel_seed_test(lambda: obstacles_v0.parallel_env(n_agents=4), num_cycles=20)


def test_seeded_rollouts_are_deterministic_and_layouts_differ():
    def rollout(seed):
        env = obstacles_v0.parallel_env(n_agents=6)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        out = [np.stack(list(obs.values()))]
        for _ in range(40):
            obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            out.append(np.stack(list(obs.values())))
        lay = env.scenario.obstacles_for(env.swarm_state, 0)
        return np.stack(out), lay.disc_centers
    a, la = rollout(3)
    b, lb = rollout(3)
    c, lc = rollout(4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(la, lb)
    assert not np.allclose(la, lc)


# ---------------------------------------------------------------------------------------------
# virtual-robot observations
# ---------------------------------------------------------------------------------------------
def test_obstacle_observation_is_closest_boundary_point_within_range():
    r_o = 1.0
    sc = make_scenario("obstacles", n_agents=8, obstacles=LAYOUT, obstacle_range=r_o)
    pos = np.array([
        [3.5, 0.2],      # 0.5 from disc 0
        [5.0, 1.8],      # 0.8 above disc 0 (closest: disc 0, top)
        [8.1, 3.9],      # 0.4 from disc 1
        [5.5, -2.3],     # 0.7 above the box
        [6.6, -4.6],     # 0.6·sqrt(2) from the box corner (6, -4): 0.85
        [9.2, 0.3],      # 0.6 from the wall's side
        [10.1, 2.9],     # beyond the wall's end cap: 0.9 - 0.2 = 0.7... from (10, 2)
        [0.0, 0.0],      # 4 from disc 0: beyond r_o
    ])
    state, graph, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    ref_rel, ref_mask, ref_dist = _reference_obstacle_obs(sc.params.obstacles, pos, r_o)
    assert ref_mask.tolist() == [1, 1, 1, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(obs["obstacle_rel_pos"][0], ref_rel, atol=2e-3)
    np.testing.assert_array_equal(obs["obstacle_mask"][0, :, 0], ref_mask)
    # exact analytic disc formula v = C + R (x - C)/||x - C||
    c, r = np.array([5.0, 0.0]), 1.0
    for i in (0, 1):
        v = c + r * (pos[i] - c) / np.linalg.norm(pos[i] - c)
        np.testing.assert_allclose(obs["obstacle_rel_pos"][0, i], v - pos[i], atol=1e-12)
    # the signed distance reported in the metrics agrees with the reference
    res = _step_zero(sc, state)
    assert res.metrics["min_clearance"][0] == pytest.approx(ref_dist.min(), abs=1e-6)


def test_obstacle_observation_matches_bruteforce_on_random_layouts(rng):
    r_o = 1.2
    sc = make_scenario("obstacles", n_agents=12, obstacle_range=r_o, n_discs=5, n_walls=3,
                       visibility_radius=3.0)
    B = 3
    state, _, _ = sc.reset(rng, B)
    # robots scattered around the obstacles, outside all of them
    layouts = [sc.obstacles_for(state, b) for b in range(B)]
    pos = np.empty((B, 12, 2))
    for b, lay in enumerate(layouts):
        centres = np.concatenate([lay.disc_centers, 0.5 * (lay.wall_starts + lay.wall_ends)])
        k = 0
        while k < 12:
            x = centres[rng.integers(len(centres))] + rng.uniform(-2.5, 2.5, 2)
            if closest_boundary(lay, x[None])[1][0] > 0.02:
                pos[b, k] = x
                k += 1
    state.pos = pos
    obs = sc.observe(state, sc.perceive(state))
    sensed_any = missed_any = 0
    for b in range(B):
        lay = sc.obstacles_for(state, b)
        ref_rel, ref_mask, _ = _reference_obstacle_obs(lay, pos[b], r_o)
        np.testing.assert_array_equal(obs["obstacle_mask"][b, :, 0], ref_mask)
        np.testing.assert_allclose(obs["obstacle_rel_pos"][b], ref_rel, atol=2e-3)
        assert np.all(obs["obstacle_rel_pos"][b][ref_mask == 0] == 0.0)
        sensed_any = sensed_any + ref_mask.sum()
        missed_any = missed_any + (1 - ref_mask).sum()
    assert sensed_any > 0 and missed_any > 0     # both cases are exercised


def test_far_obstacle_has_no_effect():
    """Theory §9 item 10 / §10.6: an obstacle beyond r_o of every robot changes nothing."""
    far = dict(LAYOUT)
    far["disc_centers"] = LAYOUT["disc_centers"] + [[0.0, 200.0]]
    far["disc_radii"] = LAYOUT["disc_radii"] + [3.0]
    runs = []
    for layout in (LAYOUT, far):
        sc = make_scenario("obstacles", n_agents=6, obstacles=layout)
        state, _, obs = sc.reset(np.random.default_rng(5), 2)
        act = np.random.default_rng(9)
        seq = [obs]
        rewards = []
        for _ in range(30):
            res = sc.step(state, act.uniform(-1, 1, state.pos.shape))
            state = res.state
            seq.append(res.obs)
            rewards.append(res.reward)
        runs.append((seq, rewards, state.pos))
    (s1, r1, p1), (s2, r2, p2) = runs
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(np.stack(r1), np.stack(r2))
    for o1, o2 in zip(s1, s2, strict=True):
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])


def test_goal_fields_known_answer():
    sc = make_scenario("obstacles", n_agents=3, goal=(10.0, 0.0), goal_radius=1.0,
                       obstacles={"disc_centers": [[5.0, 5.0]], "disc_radii": [0.5]})
    pos = np.array([[0.0, 0.0], [10.0, 3.0], [10.0, 0.0]])
    _, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    np.testing.assert_allclose(obs["goal_direction"][0], [[1, 0], [0, -1], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(obs["goal_distance"][0, :, 0], [10.0, 3.0, 0.0], atol=1e-12)
    # far away: clipped to goal_distance_clip
    pos = np.array([[-500.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    _, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert obs["goal_distance"][0, 0, 0] == sc.params.goal_distance_clip


# ---------------------------------------------------------------------------------------------
# rewards and metrics
# ---------------------------------------------------------------------------------------------
def test_clearance_penalty_and_contacts():
    m, pen = 0.4, 10.0
    sc = make_scenario("obstacles", n_agents=4, obstacles={"disc_centers": [[5.0, 0.0]],
                                                           "disc_radii": [1.0]},
                       safety_margin=m, contact_penalty=pen)
    pos = np.array([[5.2, 0.1],      # inside: contact
                    [6.0, 0.0],      # on the boundary: contact (signed distance 0)
                    [6.2, 0.0],      # σ = 0.2 = m/2 inside the margin
                    [3.0, 0.0]])     # σ = 1.0 > m: no penalty
    state, _, _ = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    res = _step_zero(sc, state)
    np.testing.assert_allclose(res.terms["clearance"][0], [-pen, -pen, -0.25, 0.0], atol=1e-12)
    assert res.metrics["contacts"][0] == 2
    assert res.metrics["min_clearance"][0] == pytest.approx(-(1.0 - math.hypot(0.2, 0.1)))
    # a robot inside senses the obstacle; its rel-pos points to the boundary
    assert res.obs["obstacle_mask"][0, 0, 0] == 1.0
    np.testing.assert_allclose(np.linalg.norm(res.obs["obstacle_rel_pos"][0, 0]),
                               1.0 - math.hypot(0.2, 0.1), atol=1e-12)


def test_progress_and_time_to_goal():
    p = dict(n_agents=2, goal=(10.0, 0.0), goal_radius=1.0, n_discs=0, n_walls=0, dt=0.1,
             max_speed=1.0)
    sc = make_scenario("obstacles", **p)
    pos = np.array([[8.55, 0.5], [8.55, -0.5]])   # barycenter 1.45 from the goal centre
    state, _, _ = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert state.extras["time_to_goal"][0] == -1
    act = np.zeros((1, 2, 2))
    act[..., 0] = 1.0                              # full speed along +x
    ttg = []
    for _ in range(8):
        res = sc.step(state, act)
        state = res.state
        ttg.append(int(res.metrics["time_to_goal"][0]))
    # barycenter x = 8.55 + 0.1 k enters |x - 10| <= 1 at k = 5 (x = 9.05)
    assert ttg == [-1, -1, -1, -1, 5, 5, 5, 5]
    # moving at full speed exactly towards the goal: progress = 1; perpendicular: ~0
    sc = make_scenario("obstacles", **p)
    pos = np.array([[0.0, 0.0], [0.0, 1.0]])
    state, _, _ = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    act = np.array([[[1.0, 0.0], [0.0, 0.0]]])
    res = sc.step(state, act)
    assert res.terms["progress"][0, 0] == pytest.approx(1.0, abs=1e-12)
    assert res.terms["progress"][0, 1] == pytest.approx(0.0, abs=1e-12)
    assert res.metrics["goal_reached"][0] == 0.0
    pos = np.array([[10.0, 0.5], [0.0, 0.0]])
    state, _, _ = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert _step_zero(sc, state).metrics["goal_reached"][0] == 0.5


# ---------------------------------------------------------------------------------------------
# layouts, bounds, batching, validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_random_layouts_clear_start_and_goal(dim, rng):
    sc = make_scenario("obstacles", n_agents=10, dim=dim)
    p = sc.params
    state, _, _ = sc.reset(rng, 16)
    ex = state.extras
    assert ex["obstacle_disc_centers"].shape == (16, p.n_discs, dim)
    assert ex["obstacle_wall_starts"].shape == (16, p.n_walls, dim)
    start, goal, s = np.asarray(p.start_center), np.asarray(p.goal), p.spread
    gap = max(p.safety_margin, p.collision_distance)
    c = ex["obstacle_disc_centers"].reshape(-1, dim)
    r = ex["obstacle_disc_radii"].ravel()
    _, d_box = box_query(c[:, None, :], (start - s)[None], (start + s)[None])
    assert np.all(d_box[:, 0, 0] > r + gap)
    assert np.all(np.linalg.norm(c - goal, axis=1) > p.goal_radius + r + gap)
    a, b = ex["obstacle_wall_starts"].reshape(-1, dim), ex["obstacle_wall_ends"].reshape(-1, dim)
    mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1) + p.wall_half_width
    assert np.all(np.linalg.norm(mid - goal, axis=1) > p.goal_radius + half + gap)
    # every swarm has its own layout, no robot starts inside or near an obstacle
    assert not np.allclose(ex["obstacle_disc_centers"][0], ex["obstacle_disc_centers"][1])
    res = _step_zero(sc, state)
    assert np.all(res.metrics["contacts"] == 0)
    assert np.all(np.all(res.terms["clearance"] == 0.0, axis=-1))


def test_observations_stay_inside_the_declared_space(rng):
    for kw in ({}, {"saturation": "box", "obstacle_range": 0.7}, {"dim": 3},
               {"saturation": "smooth", "n_agents": 5}, {"max_obstacle_points": 4},
               {"max_obstacle_points": 3, "dim": 3}):
        env = obstacles_v0.parallel_env(n_discs=10, n_walls=3, field_half_width=4.0, **kw)
        space = env.observation_space(env.possible_agents[0])
        obs, _ = env.reset(seed=int(rng.integers(1000)))
        seen = 0
        for t in range(200):
            # random actions, with a bias towards the goal so robots meet the obstacles
            lay = env.observation_layout
            acts = {}
            for a in env.agents:
                g = lay.unflatten(obs[a])["goal_direction"]
                acts[a] = np.clip(0.7 * g + rng.uniform(-0.6, 0.6, g.shape), -1, 1)
            obs, *_ = env.step(acts)
            for a, o in obs.items():
                assert space.contains(o), (kw, t, a)
                seen += lay.unflatten(o)["obstacle_mask"][0]
        assert seen > 0, kw                      # robots did sense obstacles


def test_batched_step_equals_per_swarm_steps(rng):
    sc = make_scenario("obstacles", n_agents=7)
    state, _, _ = sc.reset(rng, 3)
    act = rng.uniform(-1, 1, state.pos.shape)
    for _ in range(5):
        res = sc.step(state, act)
        for b in range(3):
            one = sc.step(state.select(slice(b, b + 1)), act[b:b + 1])
            np.testing.assert_allclose(one.state.pos[0], res.state.pos[b])
            np.testing.assert_allclose(one.reward[0], res.reward[b])
            for k in res.obs:
                np.testing.assert_allclose(one.obs[k][0], res.obs[k][b])
            for k in res.metrics:
                np.testing.assert_allclose(one.metrics[k][0], res.metrics[k][b])
        state = res.state


def test_metrics_and_terms_are_finite_without_obstacles():
    sc = make_scenario("obstacles", n_agents=4, n_discs=0, n_walls=0)
    state, _, obs = sc.reset(np.random.default_rng(0), 2)
    res = sc.step(state, np.zeros(state.pos.shape))
    for v in list(res.metrics.values()) + list(res.terms.values()) + list(res.obs.values()):
        assert np.all(np.isfinite(v))
    assert np.all(res.obs["obstacle_mask"] == 0)
    assert np.all(res.metrics["min_clearance"] == sc.params.goal_distance_clip)


def test_rgb_render_draws_layout():
    env = obstacles_v0.parallel_env(n_agents=4, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("kw, name", [
    ({"obstacle_range": 3.5}, "obstacle_range"),            # r_o > r = 3
    ({"obstacle_range": 0.0}, "obstacle_range"),
    ({"goal_radius": 0.0}, "goal_radius"),
    ({"goal_radius": -1.0}, "goal_radius"),
    ({"safety_margin": 1.5}, "safety_margin"),               # > r_o = 1
    ({"goal": (1.0, 0.0)}, "goal"),                          # overlaps the start box
    ({"goal": (1.0, 0.0, 0.0)}, "goal"),                     # wrong shape
    ({"start_center": (np.nan, 0.0)}, "start_center"),
    ({"n_discs": -1}, "n_discs"),
    ({"disc_radius_range": (0.5, 0.1)}, "disc_radius_range"),
    ({"wall_length_range": 3.0}, "wall_length_range"),
    ({"contact_penalty": -1.0}, "contact_penalty"),
    ({"obstacles": ObstacleSet(dim=3)}, "obstacles"),
    ({"obstacles": {"disc_centres": [[1, 1]]}}, "obstacles"),
    ({"obstacles": "many"}, "obstacles"),
    ({"reward_weights": {"clearence": 1.0}}, "clearence"),
    ({"goal_distance_clip": 0.0}, "goal_distance_clip"),
])
def test_invalid_params_raise_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        make_scenario("obstacles", **kw)


def test_fixed_layout_start_is_resampled_outside_obstacles():
    # a big disc covering part of the start box: swarms touching it are resampled
    sc = make_scenario("obstacles", n_agents=5, init_spread=2.0, connected_start=False,
                       obstacles={"disc_centers": [[2.0, 2.0]], "disc_radii": [1.0]})
    state, _, _ = sc.reset(np.random.default_rng(3), 20)
    res = _step_zero(sc, state)
    assert np.all(res.metrics["contacts"] == 0)
    bad = make_scenario("obstacles", n_agents=5, init_spread=2.0, max_init_tries=3,
                        obstacles={"disc_centers": [[0.0, 0.0]], "disc_radii": [5.0]})
    with pytest.raises(ValueError, match="outside the obstacles"):
        bad.reset(np.random.default_rng(0), 1)


# ---------------------------------------------------------------------------------------------
# every sensed obstacle: K_o = max_obstacle_points slots (theory §4.1.4)
# ---------------------------------------------------------------------------------------------
V0_FIELDS = [("velocity", (2,)), ("obstacle_rel_pos", (2,)), ("obstacle_mask", (1,)),
             ("goal_direction", (2,)), ("goal_distance", (1,)), ("neighbor_count", (1,)),
             ("neighbor_rel_pos", (7, 2)), ("neighbor_rel_vel", (7, 2)), ("neighbor_mask", (7,))]


def _reference_points(obs: ObstacleSet, pos: np.ndarray, r_o: float, k: int):
    """Slow loops: per robot and obstacle the nearest boundary sample; the sensed ones sorted."""
    singles = []
    for c, r in zip(np.reshape(obs.disc_centers, (-1, 2)), np.ravel(obs.disc_radii), strict=True):
        singles.append(ObstacleSet(disc_centers=[c], disc_radii=[r]))
    for lo, hi in zip(np.reshape(obs.box_lows, (-1, 2)), np.reshape(obs.box_highs, (-1, 2)),
                      strict=True):
        singles.append(ObstacleSet(box_lows=[lo], box_highs=[hi]))
    for a, b, w in zip(np.reshape(obs.wall_starts, (-1, 2)), np.reshape(obs.wall_ends, (-1, 2)),
                       np.ravel(obs.wall_half_widths), strict=True):
        singles.append(ObstacleSet(wall_starts=[a], wall_ends=[b], wall_half_widths=[w]))
    samples = [_boundary_samples(s) for s in singles]
    rel = np.zeros((len(pos), k, 2))
    mask = np.zeros((len(pos), k))
    for i, x in enumerate(pos):
        found = []
        for smp in samples:
            d = np.linalg.norm(smp - x, axis=1)
            j = int(np.argmin(d))
            if d[j] <= r_o:
                found.append((d[j], smp[j] - x))
        found.sort(key=lambda t: t[0])
        for slot, (_, v) in enumerate(found[:k]):
            rel[i, slot], mask[i, slot] = v, 1.0
    return rel, mask


def test_default_layout_is_the_v0_layout():
    for kw in ({}, {"max_obstacle_points": 1}):
        sc = make_scenario("obstacles", n_agents=8, **kw)
        assert [(f.name, f.shape) for f in sc.layout.fields] == V0_FIELDS
    sc = make_scenario("obstacles", n_agents=8, max_obstacle_points=3)
    assert sc.layout.shapes["obstacle_rel_pos"] == (3, 2)
    assert sc.layout.shapes["obstacle_mask"] == (3,)
    assert [f.name for f in sc.layout.fields] == [n for n, _ in V0_FIELDS]
    r_o = sc.params.obstacle_range
    for f in sc.layout.fields[1:3]:
        assert (f.low, f.high) == ((-r_o, r_o) if f.name == "obstacle_rel_pos" else (0.0, 1.0))
    assert np.all(np.isfinite(sc.layout.low)) and np.all(np.isfinite(sc.layout.high))


def test_obstacle_points_one_per_sensed_obstacle_nearest_first():
    r_o, k = 1.2, 3
    sc = make_scenario("obstacles", n_agents=6, obstacles=LAYOUT, obstacle_range=r_o,
                       max_obstacle_points=k)
    pos = np.array([
        [5.05, -1.95],   # disc 0 (0.95) and the box (1.05): two, the disc first
        [6.6, -3.2],     # the box only (0.6; disc 0 is 2.58 away)
        [9.2, 1.2],      # the wall only (0.6; disc 1 is 1.66 away)
        [3.5, 0.2],      # disc 0 only (0.51)
        [0.0, 0.0],      # nothing within r_o: zeros, masked
        [9.2, 2.6],      # disc 1 (0.77) and the wall's end cap (0.8): two, the disc first
    ])
    _, _, obs = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    ref_rel, ref_mask = _reference_points(sc.params.obstacles, pos, r_o, k)
    np.testing.assert_array_equal(obs["obstacle_mask"][0], ref_mask)
    np.testing.assert_allclose(obs["obstacle_rel_pos"][0], ref_rel, atol=2e-3)
    assert ref_mask.sum(axis=1).tolist() == [2, 1, 1, 1, 0, 2]
    assert np.all(obs["obstacle_rel_pos"][0][ref_mask == 0] == 0.0)
    # nearest first: the slots' distances do not decrease
    dist = np.linalg.norm(obs["obstacle_rel_pos"][0], axis=-1)
    for d, m in zip(dist, ref_mask > 0, strict=True):
        assert np.all(np.diff(d[m]) >= 0) and m.tolist() == sorted(m.tolist(), reverse=True)


def test_obstacle_points_match_bruteforce_on_random_layouts(rng):
    r_o, k = 1.5, 4
    sc = make_scenario("obstacles", n_agents=12, obstacle_range=r_o, n_discs=6, n_walls=3,
                       obstacle_layout="clustered", max_obstacle_points=k)
    state, _, _ = sc.reset(rng, 2)
    for b in range(2):
        lay = sc.obstacles_for(state, b)
        centres = np.concatenate([lay.disc_centers, 0.5 * (lay.wall_starts + lay.wall_ends)])
        i = 0
        while i < 12:
            x = centres[rng.integers(len(centres))] + rng.uniform(-2.0, 2.0, 2)
            if closest_boundary(lay, x[None])[1][0] > 0.02:
                state.pos[b, i] = x
                i += 1
    obs = sc.observe(state, sc.perceive(state))
    multi = 0
    for b in range(2):
        ref_rel, ref_mask = _reference_points(sc.obstacles_for(state, b), state.pos[b], r_o, k)
        np.testing.assert_array_equal(obs["obstacle_mask"][b], ref_mask)
        np.testing.assert_allclose(obs["obstacle_rel_pos"][b], ref_rel, atol=2e-3)
        multi += int((ref_mask.sum(axis=1) >= 2).sum())
    assert multi > 0                                 # several obstacles per robot exercised


def test_more_sensed_obstacles_than_slots_keeps_the_nearest():
    discs = {"disc_centers": [[5.0, 0.0], [5.0, 1.6], [5.0, -1.7]], "disc_radii": [0.5] * 3}
    pos = np.array([[5.0, 0.8], [0.0, 0.0]])       # 0.3, 0.3 and 2.0 from the three discs
    full = make_scenario("obstacles", n_agents=2, obstacles=discs, obstacle_range=2.0,
                         max_obstacle_points=3)
    two = make_scenario("obstacles", n_agents=2, obstacles=discs, obstacle_range=2.0,
                        max_obstacle_points=2)
    _, _, of = full.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    _, _, o2 = two.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert of["obstacle_mask"][0, 0].tolist() == [1, 1, 1]
    # equal distances: the lower index first (disc 0 below, disc 1 above)
    np.testing.assert_allclose(of["obstacle_rel_pos"][0, 0], [[0, -0.3], [0, 0.3], [0, -2.0]],
                               atol=1e-12)
    np.testing.assert_array_equal(o2["obstacle_rel_pos"][0, 0], of["obstacle_rel_pos"][0, 0, :2])
    assert o2["obstacle_mask"][0, 0].tolist() == [1, 1]
    assert of["obstacle_mask"][0, 1].tolist() == [0, 0, 0]


def test_slot_zero_is_the_v0_observation_and_nothing_else_changes(rng):
    kw = dict(n_agents=8, n_discs=8, n_walls=2)  # the v0 scene this was measured on
    one = make_scenario("obstacles_v0", **kw)
    many = make_scenario("obstacles_v0", max_obstacle_points=5, **kw)
    s1, _, _ = one.reset(np.random.default_rng(2), 3)
    s5, _, _ = many.reset(np.random.default_rng(2), 3)
    sensed = 0
    for _ in range(150):
        act = np.clip(rng.uniform(-1, 1, s1.pos.shape) + [0.7, 0.0], -1, 1)
        r1, r5 = one.step(s1, act), many.step(s5, act)
        s1, s5 = r1.state, r5.state
        np.testing.assert_array_equal(r1.state.pos, r5.state.pos)
        np.testing.assert_array_equal(r1.obs["obstacle_rel_pos"], r5.obs["obstacle_rel_pos"][..., 0, :])
        np.testing.assert_array_equal(r1.obs["obstacle_mask"][..., 0], r5.obs["obstacle_mask"][..., 0])
        np.testing.assert_array_equal(r1.reward, r5.reward)
        for key in r1.metrics:
            np.testing.assert_array_equal(r1.metrics[key], r5.metrics[key])
        sensed += int(r5.obs["obstacle_mask"][..., 1:].sum())
    assert sensed > 0


def test_obstacle_slots_in_the_pettingzoo_spaces():
    parallel_api_test(obstacles_v0.parallel_env(n_agents=4, max_obstacle_points=3,
                                                obstacle_layout="clustered"), num_cycles=30)
    parallel_api_test(obstacles_v0.parallel_env(n_agents=4, obs_mode="dict", obstacles=LAYOUT,
                                                max_obstacle_points=2), num_cycles=20)
    env = obstacles_v0.parallel_env(n_agents=4, n_discs=0, n_walls=0, max_obstacle_points=3)
    obs, _ = env.reset(seed=0)
    lay = env.observation_layout
    for o in obs.values():
        f = lay.unflatten(o)
        assert np.all(f["obstacle_mask"] == 0) and np.all(f["obstacle_rel_pos"] == 0)
    space = env.observation_space(env.possible_agents[0])
    assert space.dtype == np.float32 and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))


# ---------------------------------------------------------------------------------------------
# the clustered layout
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_clustered_layout_packs_discs_across_the_route(dim, rng):
    sc = make_scenario("obstacles", n_agents=10, dim=dim, obstacle_layout="clustered",
                       n_discs=6, n_walls=1, disc_radius_range=(0.3, 0.6))
    p = sc.params
    state, _, _ = sc.reset(rng, 32)
    ex = state.extras
    c, r = ex["obstacle_disc_centers"], ex["obstacle_disc_radii"]
    assert c.shape == (32, 6, dim) and ex["obstacle_wall_starts"].shape == (32, 1, dim)
    gap = max(p.safety_margin, p.collision_distance)
    sep = np.linalg.norm(c[:, :, None] - c[:, None], axis=-1) - r[:, :, None] - r[:, None]
    off = ~np.eye(6, dtype=bool)
    assert np.all(sep[:, off] >= gap)                    # no overlap, a gap of at least `gap`
    start, goal, s = np.asarray(p.start_center), np.asarray(p.goal), p.spread
    _, d_box = box_query(c.reshape(-1, dim)[:, None], (start - s)[None], (start + s)[None])
    assert np.all(d_box[:, 0, 0] > r.ravel() + gap)
    assert np.all(np.linalg.norm(c - goal, axis=-1) > p.goal_radius + r + gap)
    # compact: every centre within 2 R_c of the cluster's mean, and the route crosses it
    mean = c.mean(axis=1, keepdims=True)
    assert np.all(np.linalg.norm(c - mean, axis=-1) <= 2 * p.cluster_radius)
    e = (goal - start) / np.linalg.norm(goal - start)
    lateral = (mean[:, 0] - start) - ((mean[:, 0] - start) @ e)[:, None] * e
    assert np.all(np.linalg.norm(lateral, axis=-1) <= 2 * p.cluster_radius)
    assert not np.allclose(c[0], c[1])                   # one layout per swarm
    res = _step_zero(sc, state)
    assert np.all(res.metrics["contacts"] == 0)
    again, _, _ = sc.reset(np.random.default_rng(7), 2)
    twice, _, _ = sc.reset(np.random.default_rng(7), 2)
    np.testing.assert_array_equal(again.extras["obstacle_disc_centers"],
                                  twice.extras["obstacle_disc_centers"])


@pytest.mark.parametrize("kw, name", [
    ({"max_obstacle_points": 0}, "max_obstacle_points"),
    ({"max_obstacle_points": 65}, "max_obstacle_points"),
    ({"max_obstacle_points": 2.5}, "max_obstacle_points"),
    ({"obstacle_layout": "grid"}, "obstacle_layout"),
    ({"obstacle_layout": "clustered", "obstacles": LAYOUT}, "obstacle_layout"),
    ({"cluster_radius": 0.0}, "cluster_radius"),
])
def test_invalid_obstacle_point_params_raise_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        make_scenario("obstacles", **kw)


def test_a_cluster_that_cannot_hold_its_discs_raises():
    sc = make_scenario("obstacles", n_agents=5, obstacle_layout="clustered", n_discs=30,
                       cluster_radius=0.5, max_init_tries=5)
    with pytest.raises(ValueError, match="cluster_radius"):
        sc.reset(np.random.default_rng(0), 1)
