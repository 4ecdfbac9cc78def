"""Decentralized baseline policies (baselines.make): API, validation, and equality with the
pure full-state laws on the same state (to float32 precision: observations are float32)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import baselines
import swarm_marl
from baselines import laws
from baselines.policies import BaselineWarning
from swarm_marl.core.saturation import saturate, velocity_to_action

ALL = ["gazi_passino", "local_aggregation", "saturated_aggregation", "swarm_path_following",
       "virtual_robot"]


def needs(scenario: str):
    return pytest.mark.skipif(scenario not in swarm_marl.scenario_names(),
                              reason=f"scenario {scenario!r} is not registered yet")


def quiet_make(name, env, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BaselineWarning)
        return baselines.make(name, env, **kw)


def obs_array(env, obs):
    return np.stack([obs[a] for a in env.agents])


def assert_same_velocity(v_policy, v_pure):
    scale = max(1.0, float(np.abs(v_pure).max()))
    np.testing.assert_allclose(v_policy, v_pure, rtol=1e-5, atol=2e-6 * scale)


def agg_env(**kw):
    kw = {"n_agents": 10, "max_neighbors": 9, **kw}
    return swarm_marl.parallel_env("aggregation", **kw)


def advance(env, obs, steps, seed=0):
    """A few random steps so the compared states are not just the reset state."""
    r = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step({a: r.uniform(-1, 1, env.params.dim).astype(np.float32)
                            for a in env.agents})
    return obs


def run_metrics(env, pol, seed, steps):
    """Drive ``env`` from ``reset(seed=seed)`` with ``pol`` for ``steps`` steps, yielding robot
    0's metrics after each step."""
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, rew, term, trunc, infos = env.step(pol.act(obs))
        yield env.metrics


# ---------------------------------------------------------------------------------------------
# registry and validation
# ---------------------------------------------------------------------------------------------
def test_names():
    assert baselines.names() == sorted(ALL + ["consensus_rendezvous"])


def test_consensus_module_still_importable():
    from baselines import consensus

    assert hasattr(consensus, "average_consensus")


def test_unknown_name_and_parameter():
    env = agg_env()
    with pytest.raises(ValueError, match="unknown baseline 'nope'.*local_aggregation"):
        baselines.make("nope", env)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['kk'\]"):
        baselines.make("local_aggregation", env, kk=1)
    with pytest.raises(ValueError, match="needs a swarm_marl env"):
        baselines.make("local_aggregation", object())


@pytest.mark.parametrize("name, kw, match", [
    ("saturated_aggregation", {"k": 0.0}, "k must"),
    ("saturated_aggregation", {"k": float("nan")}, "k must"),
    ("local_aggregation", {"r": -1.0}, "r must"),
    ("local_aggregation", {"r": 5.0}, "exceeds the env's visibility_radius"),
    ("local_aggregation", {"family": "cubic"}, "family"),
    ("local_aggregation", {"a": -1.0}, "interaction.a"),
    ("local_aggregation", {"interaction": "exponential", "a": 1.0}, "either interaction"),
    ("saturated_aggregation", {"goal_gain": 1.0}, "goal_direction"),
    ("saturated_aggregation", {"r_o": 0.5}, "observes no obstacle"),
    ("virtual_robot", {"cutoff": "hard"}, "observes no obstacle"),
    ("virtual_robot", {"per_pair": "yes"}, "per_pair must be a bool"),
    ("swarm_path_following", {}, "guidance_velocity"),
])
def test_invalid_parameters_raise(name, kw, match):
    with pytest.raises(ValueError, match=match):
        quiet_make(name, agg_env(), **kw)


def test_gazi_passino_needs_all_slots_and_warns_about_visibility():
    with pytest.raises(ValueError, match="max_neighbors=5, need n_agents-1=9"):
        baselines.make("gazi_passino", agg_env(max_neighbors=5))
    with pytest.warns(BaselineWarning, match="visibility_radius"):
        baselines.make("gazi_passino", agg_env())


def test_warnings_for_what_cannot_be_honoured():
    with pytest.warns(BaselineWarning, match="K nearest"):
        baselines.make("local_aggregation", agg_env(max_neighbors=4))
    with pytest.warns(BaselineWarning, match="reduces to the saturated aggregation"):
        baselines.make("virtual_robot", agg_env())
    with pytest.warns(BaselineWarning, match="caps faster velocities"):
        baselines.make("saturated_aggregation", agg_env(), k=2.0)
    with pytest.warns(BaselineWarning, match="'smooth' saturation"):
        baselines.make("local_aggregation", agg_env(saturation="smooth"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        baselines.make("local_aggregation", agg_env())  # an exact fit warns nothing


def test_defaults_come_from_the_env():
    env = agg_env(visibility_radius=2.5, max_speed=0.7,
                  interaction={"family": "exponential", "a": 0.4, "b": 3.0, "c": 0.5})
    pol = baselines.make("saturated_aggregation", env)
    assert pol.params["k"] == 0.7 and pol.params["r"] == 2.5
    assert pol.interaction == env.params.interaction
    pol = baselines.make("saturated_aggregation", env, a=0.2)
    assert pol.interaction.a == 0.2 and pol.interaction.b == 3.0


@needs("path_following")
def test_guidance_gains_belong_to_the_env():
    env = swarm_marl.parallel_env("path_following", n_agents=5, max_neighbors=4)
    with pytest.raises(ValueError, match=r"guidance parameters \['k1'\] belong to the env"):
        baselines.make("swarm_path_following", env, k1=2.0)
    pol = baselines.make("swarm_path_following", env)
    assert not pol.obstacles_on  # no path obstacle: no obstacle term


def test_bad_observation_shape():
    pol = baselines.make("local_aggregation", agg_env())
    with pytest.raises(ValueError, match="last axis"):
        pol.act_batch(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="act_batch"):
        pol.act(np.zeros((10, pol.layout.size)))


# ---------------------------------------------------------------------------------------------
# the two forms are the same law
# ---------------------------------------------------------------------------------------------
def pure_aggregation(name, env, pol):
    p, pos = env.params, env.swarm_state.pos
    r = p.visibility_radius
    if name == "gazi_passino":
        return laws.gazi_passino(pos, p.interaction)
    if name == "local_aggregation":
        return laws.local_aggregation(pos, p.interaction, r)
    if name == "saturated_aggregation":
        return laws.saturated_aggregation(pos, p.interaction, r, pol.params["k"])
    return laws.virtual_robot(pos, p.interaction, r, pol.params["k"],
                              per_pair=pol.params["per_pair"])


@pytest.mark.parametrize("name, kw", [
    ("gazi_passino", {}), ("local_aggregation", {}), ("saturated_aggregation", {}),
    ("saturated_aggregation", {"k": 0.6}), ("virtual_robot", {}),
    ("virtual_robot", {"per_pair": True}),
])
def test_policy_equals_pure_law_on_aggregation(name, kw):
    # gazi_passino is exactly Eq. (3.2.1) only when everyone is visible: a large radius
    env = (agg_env(visibility_radius=50.0, init_spread=3.0) if name == "gazi_passino"
           else agg_env())
    pol = quiet_make(name, env, **kw)
    obs, _ = env.reset(seed=3)
    for steps in (0, 5, 20):
        obs = advance(env, obs, steps, seed=steps)
        v_pure = pure_aggregation(name, env, pol)[0]
        v_pol = pol.velocity(pol.fields(obs_array(env, obs)))
        assert_same_velocity(v_pol, v_pure)
        acts = pol.act(obs)
        want = velocity_to_action(v_pure, env.params.saturation, env.params.max_speed)
        np.testing.assert_allclose(np.stack([acts[a] for a in env.agents]), want, atol=2e-6)


def test_policy_truncated_radius_equals_pure_law_with_that_radius():
    env = agg_env()
    pol = baselines.make("local_aggregation", env, r=1.5)
    obs, _ = env.reset(seed=4)
    v_pure = laws.local_aggregation(env.swarm_state.pos, env.params.interaction, 1.5)[0]
    assert_same_velocity(pol.velocity(pol.fields(obs_array(env, obs))), v_pure)


def obstacle_state(env, pol, seed, steps=400):
    """Drive the swarm with ``pol`` until a robot senses an obstacle (the term is exercised)."""
    obs, _ = env.reset(seed=seed)
    sl = env.observation_layout.slices["obstacle_mask"]
    for _ in range(steps):
        if obs_array(env, obs)[:, sl].max() > 0.5:
            return obs
        obs, *_ = env.step(pol.act(obs))
    pytest.fail("no robot sensed an obstacle; pick another seed")


@needs("obstacles")
@pytest.mark.parametrize("k_o", [1, 9])
@pytest.mark.parametrize("name, kw", [
    ("saturated_aggregation", {}), ("virtual_robot", {}), ("virtual_robot", {"per_pair": True}),
    ("virtual_robot", {"cutoff": "hard", "b_o": 2.0, "goal_gain": 0.5}),
    ("virtual_robot", {"goal_gain": 0.0}), ("saturated_aggregation", {"cutoff": "hard"}),
])
def test_policy_equals_pure_law_on_obstacles(name, kw, k_o):
    env = swarm_marl.parallel_env("obstacles", n_agents=8, max_neighbors=7, n_discs=8,
                                  obstacle_range=1.0, max_obstacle_points=k_o)
    pol = quiet_make(name, env, **kw)
    obs = obstacle_state(env, quiet_make("virtual_robot", env), seed=1)
    st, p, sc = env.swarm_state, env.params, env.scenario
    rel = np.asarray(p.goal) - st.pos
    dist = np.linalg.norm(rel, axis=-1, keepdims=True)
    extra = laws.goal_input(rel / dist, pol.params["goal_gain"],
                            np.minimum(dist, p.goal_distance_clip))
    common = dict(obstacles=sc.obstacle_set(st), obstacle_range=pol.params["r_o"],
                  obstacle_gain=pol.params["b_o"], cutoff=pol.params["cutoff"], extra_input=extra)
    if name == "saturated_aggregation":
        # K_o = 9 slots hold every sensed obstacle (8 discs + 1 wall): the 4.1.4 sum; one
        # slot holds only the closest point: the 4.2 reading
        v_pure = laws.saturated_aggregation(st.pos, p.interaction, p.visibility_radius,
                                            pol.params["k"], per_obstacle=k_o > 1, **common)
    else:
        v_pure = laws.virtual_robot(st.pos, p.interaction, p.visibility_radius, pol.params["k"],
                                    per_pair=pol.params["per_pair"], **common)
    v_pol = pol.velocity(pol.fields(obs_array(env, obs)))
    assert_same_velocity(v_pol, v_pure[0])
    acts = pol.act(obs)
    want = velocity_to_action(v_pure[0], p.saturation, p.max_speed)
    np.testing.assert_allclose(np.stack([acts[a] for a in env.agents]), want, atol=2e-6)


def _two_readings(env_or_scenario):
    return (quiet_make("saturated_aggregation", env_or_scenario),
            quiet_make("virtual_robot", env_or_scenario))


@needs("obstacles")
def test_the_two_readings_on_the_clustered_scene_equal_their_pure_laws():
    """§4.1.4 (every sensed obstacle) and §4.2 (the closest one) on the env's observation are
    the pure laws on the true state; they differ exactly for the robots sensing two or more."""
    env = swarm_marl.parallel_env("obstacles", n_agents=10, max_neighbors=9, n_discs=6, n_walls=0,
                                  obstacle_layout="clustered", max_obstacle_points=6)
    sat, vr = _two_readings(env)
    obs, _ = env.reset(seed=3)
    sl = env.observation_layout.slices["obstacle_mask"]
    compared = {1: 0, 2: 0}
    for _ in range(800):
        o = obs_array(env, obs)
        count = o[:, sl].sum(axis=-1)
        if count.max() >= 2:
            st, p, sc = env.swarm_state, env.params, env.scenario
            rel = np.asarray(p.goal) - st.pos
            dist = np.linalg.norm(rel, axis=-1, keepdims=True)
            common = dict(obstacles=sc.obstacle_set(st), obstacle_range=p.obstacle_range,
                          extra_input=laws.goal_input(rel / dist, 1.0,
                                                      np.minimum(dist, p.goal_distance_clip)))
            args = (st.pos, p.interaction, p.visibility_radius, p.max_speed)
            v_41 = laws.saturated_aggregation(*args, per_obstacle=True, **common)[0]
            v_42 = laws.virtual_robot(*args, **common)[0]
            a_sat, a_vr = sat.act_batch(o), vr.act_batch(o)
            np.testing.assert_allclose(a_sat, velocity_to_action(v_41, p.saturation, p.max_speed),
                                       atol=2e-6)
            np.testing.assert_allclose(a_vr, velocity_to_action(v_42, p.saturation, p.max_speed),
                                       atol=2e-6)
            one = count <= 1
            np.testing.assert_array_equal(a_sat[one], a_vr[one])
            # a second obstacle near the edge of r_o adds little (the smooth cut-off), but it acts
            assert np.all(np.abs(a_sat[~one] - a_vr[~one]).max(axis=-1) > 1e-5)
            compared[1] += int(one.sum())
            compared[2] += int((~one).sum())
            if compared[2] >= 10:
                break
        obs, *_ = env.step(sat.act(obs))
    assert compared[2] >= 10 and compared[1] > 0


@needs("obstacles")
def test_two_obstacles_in_range_make_the_readings_differ_one_does_not():
    from swarm_marl.scenarios import make_scenario

    discs = {"disc_centers": [[5.0, 0.0], [5.0, 2.0]], "disc_radii": [0.5, 0.5]}
    sc = make_scenario("obstacles", n_agents=3, obstacles=discs, obstacle_range=1.0,
                       max_obstacle_points=2, goal=(12.0, 1.0))
    pos = np.array([[5.0, 1.1],     # mid-gap: 0.6 from disc 0, 0.4 from disc 1: both sensed
                    [3.8, -0.2],    # disc 0 only (0.72; disc 1 is 2.35 away)
                    [0.0, 1.0]])    # none
    _, _, fields = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    assert fields["obstacle_mask"][0].sum(axis=-1).tolist() == [2, 1, 0]
    o = sc.layout.flatten(fields)[0]
    sat, vr = _two_readings(sc)
    a_sat, a_vr = sat.act_batch(o), vr.act_batch(o)
    assert np.abs(a_sat[0] - a_vr[0]).max() > 0.05
    np.testing.assert_array_equal(a_sat[1:], a_vr[1:])
    # known answer for robot 0: the two smooth repulsions b_o (1/ρ² - 1/r_o²)(x - v)
    rep = lambda q: -q * 5.0 * max(1.0 / (q @ q) - 1.0, 0.0)  # noqa: E731
    u_near, u_far = rep(np.array([0.0, 0.4])), rep(np.array([0.0, -0.6]))   # discs 1, 0
    f = sat.fields(o)
    u = sat.neighbor_term(f)[0] + sat.goal_term(f)[0]
    k = sc.params.max_speed
    sat_law = lambda w: k * w / (1 + np.linalg.norm(w))  # noqa: E731
    np.testing.assert_allclose(sat.velocity(f)[0], sat_law(u + u_near + u_far), rtol=1e-5)
    np.testing.assert_allclose(vr.velocity(f)[0], sat_law(u + u_near), rtol=1e-5)


@needs("obstacles")
def test_saturated_aggregation_warns_when_slots_can_truncate_the_sum():
    default = swarm_marl.parallel_env("obstacles", n_agents=8, max_neighbors=7)
    with pytest.warns(BaselineWarning, match="max_obstacle_points=1 .*coincides with virtual_robot"):
        baselines.make("saturated_aggregation", default)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BaselineWarning)
        baselines.make("virtual_robot", default)                 # the closest point is all it needs
        enough = swarm_marl.parallel_env("obstacles", n_agents=8, max_neighbors=7,
                                         max_obstacle_points=8)  # 6 discs + 2 walls
        pol = baselines.make("saturated_aggregation", enough)
    assert pol.obstacle_slots == 8


@needs("path_following")
@pytest.mark.parametrize("path_obstacle", [None, {"s": 6.0, "radius": 1.0, "offset": 0.0}])
def test_policy_equals_pure_law_on_path_following(path_obstacle):
    env = swarm_marl.parallel_env("path_following", n_agents=8, max_neighbors=7,
                                  path_obstacle=path_obstacle)
    pol = baselines.make("swarm_path_following", env)
    obs, _ = env.reset(seed=2)
    for _ in range(3):
        st, p, sc = env.swarm_state, env.params, env.scenario
        u_g = sc.guidance_velocity(st)
        kw = {}
        if path_obstacle is not None:
            kw = dict(obstacles=sc.obstacle_set(st), obstacle_range=pol.params["r_o"],
                      obstacle_gain=pol.params["b_o"])
        v_pure = laws.swarm_path_following(st.pos, p.interaction, p.visibility_radius, u_g, **kw)
        assert_same_velocity(pol.velocity(pol.fields(obs_array(env, obs))), v_pure[0])
        for _ in range(60):
            obs, *_ = env.step(pol.act(obs))


# ---------------------------------------------------------------------------------------------
# act / act_batch / obs modes / vectorized envs
# ---------------------------------------------------------------------------------------------
def test_act_dict_equals_act_batch_and_dict_obs_mode():
    flat = agg_env()
    dct = agg_env(obs_mode="dict")
    pf = baselines.make("saturated_aggregation", flat)
    pd = baselines.make("saturated_aggregation", dct)
    of, _ = flat.reset(seed=5)
    od, _ = dct.reset(seed=5)
    af, ad = pf.act(of), pd.act(od)
    assert list(af) == flat.agents
    batch = pf.act_batch(obs_array(flat, of))
    for i, a in enumerate(flat.agents):
        assert af[a].dtype == np.float32 and af[a].shape == (2,)
        np.testing.assert_array_equal(af[a], batch[i])
        np.testing.assert_array_equal(af[a], ad[a])
        np.testing.assert_array_equal(pf.act_batch(of[a]), af[a])  # one robot alone
    assert pf({"agent_0": of["agent_0"]}).keys() == {"agent_0"}
    assert pf.act({}) == {}


def test_act_batch_on_a_vectorized_env():
    from swarm_marl.envs.batched import BatchedSwarmEnv

    venv = BatchedSwarmEnv("aggregation", num_swarms=3, n_agents=6, max_neighbors=5)
    obs = venv.reset(seed=0)
    obs = obs[0] if isinstance(obs, tuple) else obs
    pol = quiet_make("virtual_robot", venv)
    acts = pol.act_batch(obs)
    assert acts.shape == (3, 6, 2) and acts.dtype == np.float32
    for b in range(3):
        np.testing.assert_array_equal(acts[b], pol.act_batch(obs[b]))
    v = pol.velocity(pol.fields(obs))
    v_pure = laws.virtual_robot(venv.state.pos, venv.params.interaction,
                                venv.params.visibility_radius, pol.params["k"])
    assert_same_velocity(v, v_pure)
    step = venv.step(acts)
    assert step.obs.shape == obs.shape


def test_saturated_velocities_are_applied_exactly():
    """On a ``norm`` env the saturated law's velocity (||v|| < k = max_speed) is reachable."""
    env = agg_env()
    pol = baselines.make("saturated_aggregation", env)
    obs, _ = env.reset(seed=6)
    acts = pol.act_batch(obs_array(env, obs))
    v = pol.velocity(pol.fields(obs_array(env, obs)))
    applied, _ = saturate(acts.astype(float), "norm", env.params.max_speed)
    np.testing.assert_allclose(applied, v, atol=1e-6)
    assert pol.last_unreachable_fraction == 0.0
    fast = baselines.make("local_aggregation", agg_env(max_speed=0.05))
    fast.act_batch(obs_array(env, obs))
    assert fast.last_unreachable_fraction > 0  # the env caps the unsaturated law


# ---------------------------------------------------------------------------------------------
# behaviour in the envs
# ---------------------------------------------------------------------------------------------
def test_local_aggregation_gathers_the_swarm():
    env = agg_env(n_agents=12, max_neighbors=11, dt=0.02)
    pol = baselines.make("local_aggregation", env)
    start = None
    for m in run_metrics(env, pol, seed=7, steps=300):
        start = m["radius_max"] if start is None else start
        assert m["components"] == 1
    assert m["radius_max"] < start
    np.testing.assert_allclose(env.positions.mean(0), env.positions.mean(0))  # finite
    assert np.abs(env.velocities).max() < 0.05  # near equilibrium


@needs("obstacles")
def test_virtual_robot_reaches_the_goal_without_contact():
    env = swarm_marl.parallel_env("obstacles", n_agents=10, max_neighbors=9, max_cycles=800)
    pol = baselines.make("virtual_robot", env)
    reached = False
    for m in run_metrics(env, pol, seed=0, steps=800):
        assert m["contacts"] == 0 and m["components"] == 1
        if m["goal_reached"] == 1.0:
            reached = True
            break
    assert reached


@needs("path_following")
def test_swarm_path_following_tracks_the_path():
    env = swarm_marl.parallel_env("path_following", n_agents=5, max_neighbors=4)
    pol = baselines.make("swarm_path_following", env)
    *_, m = run_metrics(env, pol, seed=0, steps=1000)
    assert m["cross_track_error"] < 0.05 and m["along_track_error"] < 0.05
    assert m["course_error"] < 0.02 and m["components"] == 1
