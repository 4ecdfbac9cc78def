"""Defaults that depend on other parameters follow what the user set.

A parameter the user did not give must never be the reason a configuration is refused: its
default is derived from the parameters it depends on (``guidance_speed`` from ``max_speed``,
``obstacle_range`` from ``visibility_radius``, ``safety_margin`` from ``obstacle_range``, ...).
Only an explicit value can be refused, with a message naming it. With nothing set, the
derived defaults equal the historical constants, so earlier results hold.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm_marl
from swarm_marl.scenarios import make_scenario
from swarm_marl.scenarios.obstacles import ObstaclesParams
from swarm_marl.scenarios.path_following import PathFollowingParams


def _construct_and_step(name: str, **cfg):
    """Build ``parallel_env(name, **cfg)``, reset with seed 0 and take one step."""
    env = swarm_marl.parallel_env(name, **cfg)
    try:
        env.reset(seed=0)
        gen = np.random.default_rng(0)
        actions = {a: gen.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                   for a in env.agents}
        obs, rewards, _, _, _ = env.step(actions)
        assert set(obs) == set(actions)
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert all(np.isfinite(r) for r in rewards.values())
    finally:
        env.close()
    return env


# ---------------------------------------------------------------------------------------------
# (i) the configurations that used to fail on a parameter the user never set
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, cfg", [
    ("path_following", {"max_speed": 0.3}),
    ("path_following", {"visibility_radius": 0.5}),
    ("obstacles", {"visibility_radius": 0.5}),
    ("rendezvous", {"visibility_radius": 8.0}),
])
def test_reported_configurations_construct_and_step(name, cfg):
    _construct_and_step(name, **cfg)


def test_derived_values_follow_the_settings():
    p = PathFollowingParams(max_speed=0.3)
    assert p.guidance_speed == pytest.approx(0.4 * 0.3)
    p = PathFollowingParams(visibility_radius=0.5)
    assert p.obstacle_range == pytest.approx(0.5 / 3) and p.obstacle_range <= 0.5
    assert p.safety_margin == pytest.approx(0.3 * p.obstacle_range)
    o = ObstaclesParams(visibility_radius=0.5)
    assert o.obstacle_range == pytest.approx(0.5 / 3)
    assert o.safety_margin == pytest.approx(0.3 * o.obstacle_range)
    o = ObstaclesParams(obstacle_range=0.2)                 # the margin follows an explicit r_o
    assert o.safety_margin == pytest.approx(0.06)
    # the observation bounds follow too
    sc = make_scenario("path_following", max_speed=0.3)
    bounds = {f.name: f.high for f in sc.layout.fields}
    assert bounds["guidance_velocity"] == pytest.approx(0.12)


def test_defaults_are_unchanged_when_nothing_is_set():
    """Bit-for-bit the historical constants (so earlier results hold)."""
    o, p = ObstaclesParams(), PathFollowingParams()
    assert (o.obstacle_range, o.safety_margin) == (1.0, 0.3)
    assert (p.guidance_speed, p.obstacle_range, p.safety_margin) == (0.4, 1.0, 0.3)


def test_replace_derives_again_and_keeps_explicit_values():
    o = ObstaclesParams()
    q = o.replace(visibility_radius=0.6)
    assert q.obstacle_range == pytest.approx(0.2) and q.safety_margin == pytest.approx(0.06)
    assert q.goal != o.goal                                 # the start box (hence goal) grew
    kept = ObstaclesParams(obstacle_range=0.5).replace(visibility_radius=2.0)
    assert kept.obstacle_range == 0.5 and kept.safety_margin == pytest.approx(0.15)
    p = PathFollowingParams(path_obstacle={"radius": 1.0})
    q = p.replace(max_speed=0.25, start_abscissa=4.0)
    assert q.guidance_speed == pytest.approx(0.1)
    assert q.path_obstacle.s == pytest.approx(14.0)         # start_abscissa + 10 again
    assert PathFollowingParams(guidance_speed=0.2).replace(max_speed=3.0).guidance_speed == 0.2
    # a scenario built from params plus overrides goes through replace
    sc = make_scenario("path_following", params=PathFollowingParams(), max_speed=0.3)
    assert sc.params.guidance_speed == pytest.approx(0.12)


# ---------------------------------------------------------------------------------------------
# (ii) random valid common settings are (almost) never refused
# ---------------------------------------------------------------------------------------------
COMMON = st.fixed_dictionaries({
    "n_agents": st.integers(1, 60),
    "max_speed": st.floats(0.05, 5.0),
    "dt": st.floats(0.005, 0.2),
    "visibility_radius": st.floats(0.3, 10.0),
})


@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_random_valid_settings_are_rarely_refused(name):
    """~100 random (n, k, dt, r) per scenario: at most 1 configuration in 20 is refused."""
    tried: list[dict] = []
    refused: list[tuple[dict, str]] = []

    @settings(max_examples=100, derandomize=True, database=None, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(cfg=COMMON)
    def run(cfg):
        tried.append(cfg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                _construct_and_step(name, **cfg)
            except ValueError as err:
                refused.append((cfg, str(err)))

    run()
    assert len(tried) >= 50
    assert 20 * len(refused) <= len(tried), (
        f"{name}: {len(refused)} of {len(tried)} valid configurations refused, e.g. "
        f"{refused[:3]}")


# ---------------------------------------------------------------------------------------------
# (iii) an explicit out-of-range value is still refused, naming it
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, cfg, param", [
    ("path_following", {"max_speed": 0.3, "guidance_speed": 0.4}, "guidance_speed"),
    ("path_following", {"guidance_speed": 0.0}, "guidance_speed"),
    ("path_following", {"visibility_radius": 0.5, "obstacle_range": 0.6}, "obstacle_range"),
    ("path_following", {"obstacle_range": 0.5, "safety_margin": 0.6}, "safety_margin"),
    ("obstacles", {"visibility_radius": 0.5, "obstacle_range": 1.0}, "obstacle_range"),
    ("obstacles", {"obstacle_range": -1.0}, "obstacle_range"),
    ("obstacles", {"obstacle_range": 0.2, "safety_margin": 0.3}, "safety_margin"),
    ("aggregation", {"visibility_radius": -1.0}, "visibility_radius"),
    ("rendezvous", {"max_speed": 0.0}, "max_speed"),
])
def test_explicit_out_of_range_value_is_refused_naming_it(name, cfg, param):
    with pytest.raises(ValueError, match=param):
        swarm_marl.parallel_env(name, **cfg)
