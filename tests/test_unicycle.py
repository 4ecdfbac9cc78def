"""Unicycle dynamics on every planar scenario (``dynamics="unicycle"``; docs/theory.md §11.8).

* parameters: validated, 3-D refused, single-integrator layouts unchanged;
* the kernel: the exact arc against a fine Euler reference, no sideways motion, action scaling,
  ``reverse=False``;
* reset options (``initial_headings``) and ``headings`` on every view;
* observations: ``heading``, and the body frame's rotation invariance on aggregation, obstacles
  and path following (rotating the world and every heading by one angle changes nothing);
* faults: the field of view follows the heading; failed robots stop turning; noise stays in bounds;
* every route (engine, PettingZoo parallel and AEC, Gymnasium central view, SB3, TorchRL) gives
  the engine's trajectory;
* the analytic baselines through the off-axis linearization: the mapping is exact where
  reachable; aggregation, obstacle clearance, path following and rendezvous with the tolerances
  that the controlled point ℓ ahead of the axle costs (each test says why).
"""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest

import baselines
import swarm_marl
from baselines.laws import unicycle_action
from baselines.policies import BaselineWarning
from swarm_marl.core.dynamics import (
    HEADING_KEY,
    chord_velocity,
    from_body_frame,
    heading_vectors,
    off_axis_velocity,
    to_body_frame,
    unicycle_commands,
    unicycle_step,
    wrap_heading,
)
from swarm_marl.envs.batched import BatchedSwarmEnv
from swarm_marl.envs.registration import gym_id

PLANAR = swarm_marl.scenario_names()
BODY = [n for n in PLANAR if n != "rendezvous"]
UNI = {"dynamics": "unicycle"}
ELL = 1.0 / math.pi  # the baselines' default offset k / ω_max at k = 1, ω_max = π


def quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **kw)


def rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------------------------------
# parameters and layouts
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    ({"dynamics": "bicycle"}, "dynamics must be one of"),
    ({"dynamics": "unicycle", "dim": 3}, r"dynamics='unicycle' is planar: it needs dim=2, got dim=3"),
    ({"dynamics": "unicycle", "max_turn_rate": 0.0}, "max_turn_rate"),
    ({"dynamics": "unicycle", "max_turn_rate": float("inf")}, "max_turn_rate"),
    ({"reverse": False}, "reverse=False needs dynamics='unicycle'"),
    ({"dynamics": "unicycle", "reverse": "no"}, "reverse must be a bool"),
    ({"body_frame": True}, "body_frame=True needs dynamics='unicycle'"),
])
def test_parameters_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        BatchedSwarmEnv("aggregation", **kw)


def test_rendezvous_refuses_the_body_frame_and_3d_scenarios_refuse_the_unicycle():
    with pytest.raises(ValueError, match="body_frame=True is not available in RendezvousParams"):
        BatchedSwarmEnv("rendezvous", dynamics="unicycle", body_frame=True)
    for name in PLANAR:
        with pytest.raises(ValueError, match="dynamics='unicycle' is planar.*dim=3"):
            BatchedSwarmEnv(name, dim=3, dynamics="unicycle")


@pytest.mark.parametrize("name", PLANAR)
def test_single_integrator_layout_is_unchanged_and_the_unicycle_adds_heading(name):
    si = BatchedSwarmEnv(name, n_agents=4)
    uni = BatchedSwarmEnv(name, n_agents=4, **UNI)
    assert "heading" not in si.observation_layout.slices
    assert si.scenario.reset_options == si.scenario.RESET_OPTIONS
    si.reset(seed=0)
    assert HEADING_KEY not in si.state.extras and si.state.heading is None
    names = [f.name for f in uni.observation_layout.fields]
    assert names[:2] == ["velocity", "heading"]
    assert [n for n in names if n != "heading"] == [f.name for f in si.observation_layout.fields]
    assert uni.observation_layout.slices["heading"] == slice(2, 4)
    assert uni.action_space.shape == si.action_space.shape
    assert "initial_headings" in uni.reset_options
    with pytest.warns(UserWarning, match="ignores unknown options"):
        si.reset(options={"initial_headings": np.zeros(4)})


# ---------------------------------------------------------------------------------------------
# the kernel
# ---------------------------------------------------------------------------------------------
def test_exact_arc_matches_a_fine_euler_reference():
    r = np.random.default_rng(0)
    pos, theta = r.normal(size=(50, 2)), r.uniform(-math.pi, math.pi, 50)
    v, omega, dt = r.uniform(-1, 1, 50), r.uniform(-4, 4, 50), 0.3
    omega[:5] = 0.0  # straight lines (sinc at 0)
    x, th = pos.copy(), theta.copy()
    m = 20000
    for _ in range(m):
        x += dt / m * v[:, None] * heading_vectors(th)
        th += dt / m * omega
    got_x, got_th = unicycle_step(pos, theta, v, omega, dt)
    np.testing.assert_allclose(got_x, x, atol=1e-4)
    np.testing.assert_allclose(heading_vectors(got_th), heading_vectors(th), atol=1e-9)
    assert np.all((got_th >= -math.pi) & (got_th < math.pi))
    # the chord velocity is never faster than |v|
    assert np.all(np.linalg.norm(chord_velocity(theta, v, omega, dt), axis=-1) <= np.abs(v) + 1e-15)


def test_body_frame_rotations_and_wrapping():
    r = np.random.default_rng(1)
    y, th = r.normal(size=(7, 2)), r.uniform(-4, 4, 7)
    h = heading_vectors(th)
    body = to_body_frame(y, h)
    np.testing.assert_allclose(body[:, 0], np.einsum("ij,ij->i", y, h))
    np.testing.assert_allclose(from_body_frame(body, h), y, atol=1e-15)
    np.testing.assert_allclose(to_body_frame(h, h), np.tile([1.0, 0.0], (7, 1)), atol=1e-15)
    inside = np.array([-math.pi, 0.3, 0.6, math.pi - 1e-12])
    assert np.array_equal(wrap_heading(inside), inside)  # exact inside [-π, π)
    np.testing.assert_allclose(wrap_heading([math.pi, 3 * math.pi / 2]), [-math.pi, -math.pi / 2])


@pytest.mark.parametrize("saturation", ["norm", "box", "smooth"])
def test_actions_scale_to_speed_and_turn_rate(saturation):
    a = np.array([[0.5, 0.0], [0.0, -0.5], [1.0, 1.0], [-1.0, 0.2]])
    v, w, active = unicycle_commands(a, saturation, 2.0, 3.0)
    from swarm_marl.core.saturation import saturate
    ref, ref_active = saturate(a, saturation, 1.0)
    np.testing.assert_allclose(v, 2.0 * ref[:, 0])
    np.testing.assert_allclose(w, 3.0 * ref[:, 1])
    assert np.array_equal(active, ref_active)
    v, w, _ = unicycle_commands(a, saturation, 2.0, 3.0, reverse=False)
    assert np.all(v >= 0) and v[3] == 0.0  # backward commands are clipped, the turn stays
    assert w[3] == unicycle_commands(np.array([0.0, 0.2]), saturation, 2.0, 3.0)[1]


def test_a_unicycle_moves_along_its_heading_only():
    env = BatchedSwarmEnv("aggregation", n_agents=3, seed=0, max_speed=2.0, max_turn_rate=2.0,
                          connected_start=False, **UNI)
    env.reset(options={"initial_headings": [0.0, math.pi / 2, -3.0]})
    p0, th0 = env.state.pos[0].copy(), env.state.heading[0].copy()
    act = np.array([[[1.0, 0.0], [0.0, 1.0], [0.6, -0.8]]])
    env.step(act)
    dt = env.params.dt
    d = env.state.pos[0] - p0
    np.testing.assert_allclose(d[0], [2.0 * dt, 0.0], atol=1e-15)  # straight ahead at k
    np.testing.assert_allclose(d[1], 0.0, atol=1e-15)               # turns in place
    np.testing.assert_allclose(env.state.heading[0, :2], [0.0, math.pi / 2 + 2.0 * dt])
    # robot 2 drives an arc: the chord points along the mean heading, no sideways component
    mean = th0[2] - 0.5 * 0.8 * 2.0 * dt
    h_perp = np.array([-math.sin(mean), math.cos(mean)])
    assert abs(d[2] @ h_perp) < 1e-15 and d[2] @ heading_vectors(mean) > 0
    x, th = unicycle_step(p0[2], th0[2], 1.2, -1.6, dt)
    np.testing.assert_allclose(env.state.pos[0, 2], x, atol=1e-15)
    np.testing.assert_allclose(env.state.heading[0, 2], th)
    np.testing.assert_allclose(env.state.vel[0], d / dt, atol=1e-12)  # vel = chord velocity


# ---------------------------------------------------------------------------------------------
# reset options and the views
# ---------------------------------------------------------------------------------------------
def test_initial_headings_option_and_random_headings():
    env = BatchedSwarmEnv("aggregation", num_swarms=3, n_agents=4, seed=2, **UNI)
    env.reset()
    h = env.state.heading
    assert h.shape == (3, 4) and np.all((h >= -math.pi) & (h < math.pi)) and np.unique(h).size == 12
    same = BatchedSwarmEnv("aggregation", num_swarms=3, n_agents=4, seed=2)
    same.reset()
    np.testing.assert_array_equal(env.state.pos, same.state.pos)  # headings are drawn last
    per = np.arange(12.0).reshape(3, 4) / 10
    env.reset(options={"initial_headings": per})
    np.testing.assert_array_equal(env.state.heading, per)
    env.reset(options={"initial_headings": [0.1, 0.2, 0.3, 7.0]})
    np.testing.assert_allclose(env.state.heading,
                               np.tile([0.1, 0.2, 0.3, 7.0 - 2 * math.pi], (3, 1)))
    fields = env.scenario.layout.unflatten(env.obs)
    np.testing.assert_allclose(fields["heading"], heading_vectors(env.state.heading), atol=1e-7)
    with pytest.raises(ValueError, match="initial_headings"):
        env.reset(options={"initial_headings": np.zeros(5)})
    with pytest.raises(ValueError, match="must be finite"):
        env.reset(options={"initial_headings": [0.0, np.nan, 0.0, 0.0]})


def test_engine_headings_are_a_copy_and_none_for_the_single_integrator():
    env = BatchedSwarmEnv("aggregation", num_swarms=2, n_agents=3, seed=0, **UNI)
    env.reset()
    h = env.headings
    np.testing.assert_array_equal(h, env.state.heading)
    h[:] = 0.0
    assert np.abs(env.state.heading).max() > 0  # a copy
    si = BatchedSwarmEnv("aggregation", n_agents=3, seed=0)
    si.reset()
    assert si.headings is None


def test_every_view_exposes_the_headings():
    theta = [0.5, -1.0, 2.0]
    par = swarm_marl.parallel_env("aggregation", n_agents=3, **UNI)
    par.reset(seed=0, options={"initial_headings": theta})
    np.testing.assert_array_equal(par.headings, theta)
    assert par.state().shape == par.state_space.shape == (3 * 2 * 2 + 3 * 2,)
    np.testing.assert_allclose(par.state()[-6:], heading_vectors(theta).ravel(), atol=1e-7)
    assert swarm_marl.parallel_env("aggregation", n_agents=3).state_space.shape == (12,)
    venv = swarm_marl.sb3_vec_env("aggregation", num_swarms=2, n_agents=3, seed=0, **UNI)
    venv.set_options({"initial_headings": theta})
    venv.reset()
    assert venv.get_attr("heading") == theta * 2
    np.testing.assert_array_equal(venv.get_attr("headings", [4])[0], theta)
    pytest.importorskip("torchrl")
    env = swarm_marl.torchrl_env("aggregation", num_swarms=2, n_agents=3, seed=0, **UNI)
    td = env.reset(options={"initial_headings": np.array([theta, theta[::-1]])})
    np.testing.assert_allclose(td["agents", "heading"][..., 0].numpy(), [theta, theta[::-1]],
                               rtol=1e-7)
    assert ("agents", "heading") not in swarm_marl.torchrl_env("aggregation", n_agents=3
                                                               ).observation_spec.keys(True)


# ---------------------------------------------------------------------------------------------
# the body frame: rotation invariance
# ---------------------------------------------------------------------------------------------
def _rotated_kwargs(name, phi):
    """Scenario parameters of a world rotated by ``phi`` (layouts that rotate exactly)."""
    R = rot(phi)
    if name == "obstacles":
        return {"obstacles": {"disc_centers": [R @ [1.2, 1.0]], "disc_radii": [0.5],
                              "wall_starts": [R @ [-1.0, -1.6]], "wall_ends": [R @ [1.0, -1.4]],
                              "wall_half_widths": [0.1]},
                "start_center": R @ [0.0, 0.0], "goal": R @ [12.0, 0.5]}
    return {}  # aggregation: nothing; path_following: the default circle is centred at 0


@pytest.mark.parametrize("name", BODY)
def test_body_frame_observations_are_rotation_invariant(name):
    n, steps = 6, 15
    r = np.random.default_rng(3)
    pos = r.uniform(-1.5, 1.5, (n, 2))
    if name == "path_following":
        pos = pos + [0.0, -12.0]
    theta = r.uniform(-math.pi, math.pi, n)
    acts = r.uniform(-1, 1, (steps, 1, n, 2))
    runs = {}
    for phi in (0.0, 1.1, -2.7):
        for bf in (True, False):
            env = BatchedSwarmEnv(name, n_agents=n, seed=0, body_frame=bf, connected_start=False,
                                  **UNI, **_rotated_kwargs(name, phi))
            obs, _ = env.reset(options={"initial_positions": pos @ rot(phi).T,
                                        "initial_headings": theta + phi})
            traj, rew = [obs.copy()], []
            for a in acts:
                out = env.step(a)
                traj.append(out.obs.copy())
                rew.append(out.reward.copy())
            runs[phi, bf] = (np.array(traj), np.array(rew))
    lay = env.observation_layout
    ref_obs, ref_rew = runs[0.0, True]
    assert np.abs(lay.unflatten(ref_obs)["neighbor_mask"]).sum() > 0
    if name != "aggregation":  # something scenario-specific to rotate
        key = "obstacle_rel_pos" if name == "obstacles" else "guidance_velocity"
        assert np.abs(lay.unflatten(ref_obs)[key]).max() > 0.1
    for phi in (1.1, -2.7):
        obs, rew = runs[phi, True]
        np.testing.assert_allclose(obs, ref_obs, rtol=1e-5, atol=2e-5, err_msg=f"phi={phi}")
        np.testing.assert_allclose(rew, ref_rew, rtol=1e-9, atol=1e-9)
        # the world-frame observation does change (the test would notice no rotation)
        assert np.abs(runs[phi, False][0] - runs[0.0, False][0]).max() > 0.1
    f = lay.unflatten(ref_obs)
    np.testing.assert_array_equal(f["heading"], np.broadcast_to([1.0, 0.0], f["heading"].shape))


def test_body_frame_fields_are_the_world_fields_rotated():
    kw = dict(n_agents=5, seed=4, **UNI)
    world = BatchedSwarmEnv("obstacles", **kw)
    body = BatchedSwarmEnv("obstacles", body_frame=True, **kw)
    ow, _ = world.reset()
    ob, _ = body.reset()
    fw, fb = world.observation_layout.unflatten(ow), body.observation_layout.unflatten(ob)
    h = heading_vectors(world.state.heading)
    for name in ("velocity", "neighbor_rel_pos", "neighbor_rel_vel", "obstacle_rel_pos",
                 "goal_direction"):
        w = fw[name].astype(float)
        axes = h.reshape(h.shape[:2] + (1,) * (w.ndim - 3) + (2,))
        np.testing.assert_allclose(fb[name], to_body_frame(w, axes), atol=1e-6, err_msg=name)
    for name in ("neighbor_count", "neighbor_mask", "obstacle_mask", "goal_distance"):
        np.testing.assert_array_equal(fb[name], fw[name])


# ---------------------------------------------------------------------------------------------
# faults
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_field_of_view_follows_the_unicycle_heading(backend):
    pytest.importorskip("numba") if backend == "numba" else None
    env = BatchedSwarmEnv("aggregation", n_agents=3, backend=backend, connected_start=False,
                          faults={"field_of_view": math.pi / 2}, **UNI)
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    for theta0, seen in ((0.0, [1.0, 0.0]), (math.pi / 2, [0.0, 1.0])):
        obs, _ = env.reset(options={"initial_positions": pos, "initial_headings": [theta0, 0, 0]})
        f = env.observation_layout.unflatten(obs)
        assert f["neighbor_count"][0, 0, 0] == 1
        np.testing.assert_allclose(f["neighbor_rel_pos"][0, 0, 0], seen, atol=1e-7)
    # turning in place (no motion) moves the cone: back to +x after a quarter turn clockwise
    turns = np.zeros((1, 3, 2))
    turns[0, 0, 1] = -1.0
    for _ in range(int(round((math.pi / 2) / (math.pi * env.params.dt)))):
        out = env.step(turns)
    f = env.observation_layout.unflatten(out.obs)
    assert abs(env.state.heading[0, 0]) < 1e-9
    np.testing.assert_allclose(f["neighbor_rel_pos"][0, 0, 0], [1.0, 0.0], atol=1e-7)


def test_failed_robots_stop_turning_and_noise_stays_in_bounds():
    faults = {"failure_times": [3, -1, -1, -1], "actuation_noise": 0.3}
    env = BatchedSwarmEnv("aggregation", num_swarms=2, n_agents=4, seed=5, saturation="box",
                          faults=faults, **UNI)
    env.reset()
    r = np.random.default_rng(0)
    for t in range(8):
        env.step(r.uniform(-1, 1, (2, 4, 2)))
        speed = np.linalg.norm(env.state.vel, axis=-1)
        assert np.all(speed <= env.params.max_speed * (1 + 1e-12))  # box on (v, ω): ||c|| <= k
        if t == 3:
            frozen = env.state.heading[:, 0].copy(), env.state.pos[:, 0].copy()
    assert not env.state.alive[:, 0].any()
    np.testing.assert_array_equal(env.state.heading[:, 0], frozen[0])
    np.testing.assert_array_equal(env.state.pos[:, 0], frozen[1])


def test_drifting_failed_robots_keep_their_heading():
    env = BatchedSwarmEnv("aggregation", n_agents=3, seed=6,
                          faults={"failure_times": [1, -1, -1], "failure_mode": "drift"}, **UNI)
    env.reset()
    for _ in range(4):
        env.step(np.ones((1, 3, 2)))
    h = env.state.heading[0, 0]
    p = env.state.pos[0, 0].copy()
    env.step(np.ones((1, 3, 2)))
    assert env.state.heading[0, 0] == h
    assert np.linalg.norm(env.state.pos[0, 0] - p) > 0  # adrift (sideways if it must)


# ---------------------------------------------------------------------------------------------
# every route gives the engine's trajectory (as tests/test_routes.py, with unicycles)
# ---------------------------------------------------------------------------------------------
N, T, SEED = 5, 12, 7
FAULTS = {"failure_times": [-1, 4, -1, 8, -1], "field_of_view": 4.0}
KW = {"n_agents": N, "faults": FAULTS, **UNI}


def _actions(name):
    size = BatchedSwarmEnv(name, n_agents=N, **UNI).action_size
    act = np.random.default_rng(1).uniform(-1.2, 1.2, (T, N, size))
    return act.astype(np.float32).astype(np.float64)


def _engine(name):
    eng = BatchedSwarmEnv(name, seed=SEED, autoreset=False, **KW)
    obs, _ = eng.reset()
    st = eng.state
    traj = [(st.pos[0].copy(), st.heading[0].copy(), obs[0].copy(), eng.active[0])]
    for a in _actions(name):
        out = eng.step(a[None])
        st = eng.state
        # the slots still active after the step: the central and SB3 views zero the others
        traj.append((st.pos[0].copy(), st.heading[0].copy(), out.obs[0].copy(), eng.active[0]))
    return traj


def _parallel(name):
    env = swarm_marl.parallel_env(name, **KW)
    obs, _ = env.reset(seed=SEED)
    traj = [(env.positions, env.headings, obs)]
    for a in _actions(name):
        obs, *_ = env.step({ag: a[env._index[ag]] for ag in env.agents})
        traj.append((env.positions, env.headings, obs))
    return traj


def _aec(name):
    env = swarm_marl.env(name, **KW)
    env.reset(seed=SEED)
    par = env.unwrapped  # the SwarmParallelEnv under the AEC wrappers
    traj = [(par.positions, par.headings, {a: env.observe(a) for a in env.agents})]
    for a in _actions(name):
        acting = list(env.agents)
        for agent in acting:
            *_, term, trunc, _ = env.last()
            env.step(None if (term or trunc) else a[par._index[agent]])
        while env.agents and (env.terminations[env.agent_selection]
                              or env.truncations[env.agent_selection]):
            env.step(None)  # retire the robots that failed in this round
        traj.append((par.positions, par.headings, {ag: env.observe(ag) for ag in acting}))
    return traj


def _central(name):
    env = gymnasium.make(gym_id(name), team_reward="sum", **KW).unwrapped
    obs, _ = env.reset(seed=SEED)
    st = env.engine.state
    traj = [(st.pos[0].copy(), st.heading[0].copy(), obs.reshape(N, -1))]
    for a in _actions(name):
        obs, *_ = env.step(a.reshape(-1))
        st = env.engine.state
        traj.append((st.pos[0].copy(), st.heading[0].copy(), obs.reshape(N, -1)))
    return traj


def _sb3(name):
    venv = swarm_marl.sb3_vec_env(name, num_swarms=1, seed=SEED, max_cycles=500, **KW)
    obs = venv.reset()
    traj = [(venv.get_attr("positions", [0])[0], venv.get_attr("headings", [0])[0], obs)]
    for a in _actions(name):
        obs, *_ = venv.step(a)
        traj.append((venv.get_attr("positions", [0])[0], venv.get_attr("headings", [0])[0], obs))
    return traj


def _torchrl(name):
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    env = swarm_marl.torchrl_env(name, num_swarms=1, seed=SEED, **KW)
    td = env.reset()
    heading = lambda td: td["agents", "heading"][0, :, 0].numpy().astype(float)  # noqa: E731
    traj = [(env.engine.state.pos[0].copy(), heading(td), td["agents", "observation"][0].numpy())]
    for a in _actions(name):
        td.set(("agents", "action"), torch.as_tensor(a[None], dtype=torch.float64))
        nxt = env.step(td)["next"]
        traj.append((env.engine.state.pos[0].copy(), heading(nxt),
                     nxt["agents", "observation"][0].numpy().copy()))
        td = nxt.clone()
    return traj


ROUTES = {"parallel": _parallel, "aec": _aec, "central": _central, "sb3": _sb3,
          "torchrl": _torchrl}


@pytest.mark.filterwarnings("ignore:actions outside the action space are clipped")
@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("route", list(ROUTES))
def test_every_route_gives_the_engine_trajectory_with_unicycles(name, route):
    ref = _engine(name)
    got = ROUTES[route](name)
    assert len(got) == len(ref)
    assert not ref[-1][3].all()  # some robots failed on the way
    for t, ((pos, head, obs), (rpos, rhead, robs, active)) in enumerate(zip(got, ref)):
        np.testing.assert_array_equal(pos, rpos, err_msg=f"positions at step {t}")
        if route == "torchrl":  # float32 headings, every observation slot
            np.testing.assert_allclose(head, rhead, rtol=1e-6, atol=1e-6)
            np.testing.assert_array_equal(obs, robs, err_msg=f"observations at step {t}")
            continue
        np.testing.assert_array_equal(head, rhead, err_msg=f"headings at step {t}")
        if isinstance(obs, dict):  # PettingZoo: the robots that acted
            for agent, o in obs.items():
                np.testing.assert_array_equal(o, robs[int(agent.split("_")[1])])
        else:  # central, SB3: finished robots' slots are zero
            np.testing.assert_array_equal(obs[active], robs[active], err_msg=f"obs at step {t}")
            np.testing.assert_array_equal(obs[~active], 0.0)


# ---------------------------------------------------------------------------------------------
# the off-axis linearization
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("saturation", ["norm", "box", "smooth"])
@pytest.mark.parametrize("offset", [None, 0.3, 0.8])
def test_off_axis_mapping_is_exact_where_reachable(saturation, offset):
    r = np.random.default_rng(7)
    k, wmax = 1.5, 2.0
    ell = k / wmax if offset is None else offset
    h = heading_vectors(r.uniform(-math.pi, math.pi, 400))
    u = r.normal(size=(400, 2)) * r.uniform(0.01, 2.0, (400, 1))
    a = unicycle_action(u, h, max_speed=k, max_turn_rate=wmax, saturation=saturation,
                        offset=offset)
    assert np.all(np.abs(a) <= 1.0 + 1e-12)
    v, w, _ = unicycle_commands(a, saturation, k, wmax)
    got = off_axis_velocity(v, w, h, ell)
    # reachable: the normalised command (uᵀh/k, uᵀh⊥/(ℓ ω_max)) inside the model's set
    cmd = np.stack([np.einsum("ij,ij->i", u, h),
                    (u[:, 1] * h[:, 0] - u[:, 0] * h[:, 1]) * k / (ell * wmax)], axis=-1) / k
    reach = {"norm": np.linalg.norm(cmd, axis=-1) <= 1,
             "box": np.abs(cmd).max(axis=-1) <= 1,
             "smooth": np.abs(cmd / np.maximum(1 - np.linalg.norm(cmd, axis=-1), 1e-12)[:, None]
                              ).max(axis=-1) <= 1}[saturation]
    reach &= np.linalg.norm(cmd, axis=-1) < 1  # (smooth is singular at 1)
    assert reach.sum() > 50 and (~reach).sum() > 50
    np.testing.assert_allclose(got[reach], u[reach], rtol=1e-9, atol=1e-12)
    # unreachable commands are scaled down: same curvature v/ω, ṗ keeps uᵀh's sign
    cross = cmd[~reach, 0] * (w[~reach] / wmax) - cmd[~reach, 1] * (v[~reach] / k)
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    if offset is None and saturation == "norm":  # ℓ = k/ω_max: the single integrator's disc
        np.testing.assert_allclose(np.linalg.norm(got, axis=-1),
                                   np.minimum(np.linalg.norm(u, axis=-1), k), rtol=1e-9)


def test_off_axis_mapping_without_reverse_turns_in_place():
    h = np.array([[1.0, 0.0]] * 3)
    u = np.array([[-0.5, 0.1], [-0.5, -0.1], [0.4, 0.3]])
    a = unicycle_action(u, h, max_speed=1.0, max_turn_rate=math.pi, saturation="norm",
                        reverse=False)
    assert a[0, 0] == 0 and a[1, 0] == 0 and a[0, 1] > 0 > a[1, 1]
    np.testing.assert_allclose(np.abs(a[:2, 1]), np.linalg.norm(u[:2], axis=-1))
    np.testing.assert_allclose(a[2], u[2])  # ahead: unchanged


def test_policies_need_the_heading_and_validate_offset():
    uni = BatchedSwarmEnv("aggregation", n_agents=4, **UNI)
    pol = baselines.make("local_aggregation", uni)
    assert pol.params["offset"] == pytest.approx(ELL)
    assert baselines.make("local_aggregation", uni, offset=0.5).offset == 0.5
    with pytest.raises(ValueError, match="offset"):
        baselines.make("local_aggregation", uni, offset=0.0)
    with pytest.raises(ValueError, match="offset is the off-axis point of a unicycle"):
        baselines.make("local_aggregation", BatchedSwarmEnv("aggregation", n_agents=4),
                       offset=0.5)
    with pytest.warns(BaselineWarning, match="heading loop"):
        baselines.make("local_aggregation", uni, offset=0.01)


def _run(name, law, steps, *, B=4, seed=0, **kw):
    eng = BatchedSwarmEnv(name, num_swarms=B, seed=seed, autoreset=False, max_cycles=10**6, **kw)
    pol = quiet(baselines.make, law, eng.scenario if law == "consensus_rendezvous" else eng)
    obs, _ = eng.reset()
    hist = []
    for _ in range(steps):
        out = eng.step(pol.act_batch(obs))
        obs = out.obs
        hist.append(out.metrics)
    return eng, {k: np.array([h[k] for h in hist]) for k in hist[0]}


@pytest.mark.parametrize("law", ["local_aggregation", "saturated_aggregation"])
def test_laws_aggregate_unicycles_near_the_single_integrator_equilibrium(law):
    """At rest every u_i(x) = 0, and u reads the axles' relative positions, so the axles sit at
    an equilibrium of the single-integrator law: the radius lands within 3 % of the single
    integrator's from the same start (measured: 0.5-1 % after 2000 steps at n = 10; the heading
    dynamics θ̇ = uᵀh⊥/ℓ still creep, max speed ~1e-3·k).

    Connectivity is not preserved as well: while the robots first turn towards their commands
    the axles move along (uᵀh) h, not u, and a weak starting link can break (1 of 32 swarms
    at n = 10, against 0 of 32 single integrators); such a swarm aggregates in two parts, so
    the comparison is over the swarms that stay connected (at least 3 of these 4)."""
    kw = {"n_agents": 10, "max_neighbors": 9}  # the exponential law, as measured (v0 defaults)
    _, si = _run("aggregation_v0", law, 2000, **kw)
    eng, uni = _run("aggregation_v0", law, 2000, **kw, **UNI)
    assert np.all(si["components"] == 1)
    kept = (uni["components"] == 1).all(axis=0)
    assert kept.sum() >= 3
    r_si, r_uni = si["radius_max"][-1][kept], uni["radius_max"][-1][kept]
    np.testing.assert_allclose(r_uni, r_si, rtol=0.03)
    assert np.all(uni["radius_max"][-200:, kept].max(0) <= 1.03 * r_si)  # and stays there
    assert np.linalg.norm(eng.state.vel[kept], axis=-1).max() < 0.01 * eng.params.max_speed
    assert np.all(uni["min_distance"][-1] > eng.params.collision_distance)


def test_body_frame_baseline_gives_the_world_frame_trajectory():
    """The law is rotation-equivariant, so on body-frame observations (heading (1, 0)) it gives
    the world-frame actions; only float32 rounding of the rotated fields differs."""
    kw = {"n_agents": 8, "max_neighbors": 7, **UNI}
    world, _ = _run("aggregation", "saturated_aggregation", 300, **kw)
    body, _ = _run("aggregation", "saturated_aggregation", 300, body_frame=True, **kw)
    np.testing.assert_allclose(body.state.pos, world.state.pos, atol=1e-4)


def test_obstacle_clearance_stays_positive_with_unicycles():
    """A disc on the route and a wall: no contact, every swarm reaches the goal. The repulsion
    acts on the point ℓ ahead of the axle, so the robots' clearance may be up to ℓ below the
    single integrator's (measured: 0.75 against 0.79; asserted >= SI - ℓ and > 0)."""
    obst = {"disc_centers": [[6.0, 0.4]], "disc_radii": [1.2], "wall_starts": [[9.0, -2.5]],
            "wall_ends": [[9.0, -0.8]], "wall_half_widths": [0.1]}
    kw = {"n_agents": 10, "max_neighbors": 9, "obstacles": obst}
    _, si = _run("obstacles", "virtual_robot", 1000, **kw)
    _, uni = _run("obstacles", "virtual_robot", 1000, **kw, **UNI)
    assert uni["contacts"].max() == 0
    clear_si, clear_uni = si["min_clearance"].min(0), uni["min_clearance"].min(0)
    assert np.all(clear_uni > 0) and np.all(clear_uni >= clear_si - ELL)
    assert np.all(uni["time_to_goal"][-1] >= 0)  # reached (about 10 % later than the SI)


def test_unicycles_follow_the_path():
    """The guidance law steers the barycenter of the axles, which trail the controlled points
    by ℓ: the cross-track error settles near ℓ/4 (0.08; the single integrator's: 0.012), so
    the test asserts ℓ/2 over the last 200 steps, and the course error < 0.05."""
    kw = {"n_agents": 5, "max_neighbors": 4, **UNI}
    _, m = _run("path_following", "swarm_path_following", 1000, **kw)
    assert m["cross_track_error"][-200:].max() < ELL / 2
    assert m["along_track_error"][-1].max() < 0.05 and m["course_error"][-1].max() < 0.05
    assert np.all(m["components"][-1] == 1)


def test_consensus_rendezvous_with_unicycles():
    """The motion law v = gain·(x̂ - x_i) drives the off-axis point with the axle's error; the
    axle then converges (V = ||x_i - x̂||² decreases, LaSalle) but only asymptotically while
    the heading turns: 0.0105 after 500 steps (the single integrator's: 1e-7). Asserted: 0.05."""
    _, m = _run("rendezvous", "consensus_rendezvous", 500, B=4, n_agents=8, **UNI)
    assert m["consensus_error"][-1].max() < 0.05
    assert np.all(m["consensus_error"][-1] < 0.1 * m["consensus_error"][0])
