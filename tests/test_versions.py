"""Scenario versions: ``*_v0`` keeps the v0 behaviour exactly, the bare name is the latest.

``tests/data/v0_first_steps.json`` holds the first steps of every scenario recorded on the v0
code (before the v1 defaults existed): seeded reset, three seeded random actions, n = 6. The
``*_v0`` scenarios must reproduce them, so saved models and published numbers stay
reproducible.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import swarm_marl

DATA = json.loads((Path(__file__).parent / "data" / "v0_first_steps.json").read_text())


def _replay(scenario: str) -> dict:
    env = swarm_marl.parallel_env(scenario, n_agents=6)
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(11)
    out = {"obs0": np.stack([obs[a] for a in env.possible_agents]), "steps": []}
    for _ in range(3):
        act = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
               for a in env.agents}
        obs, rew, *_ = env.step(act)
        out["steps"].append({
            "obs": np.stack([obs[a] for a in env.possible_agents]),
            "reward": [rew[a] for a in env.possible_agents],
            "terms": dict(env.reward_terms), "metrics": dict(env.metrics),
            "positions": env.positions})
    return out


@pytest.mark.parametrize("name", sorted(DATA))
def test_v0_reproduces_its_first_steps(name):
    want, got = DATA[name], _replay(f"{name}_v0")
    np.testing.assert_array_equal(got["obs0"], np.asarray(want["obs0"], np.float32))
    for w, g in zip(want["steps"], got["steps"], strict=True):
        np.testing.assert_array_equal(g["obs"], np.asarray(w["obs"], np.float32))
        np.testing.assert_allclose(g["positions"], w["positions"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(g["reward"], w["reward"], rtol=1e-12, atol=1e-12)
        assert set(g["terms"]) == set(w["terms"])
        for k, v in w["terms"].items():
            np.testing.assert_allclose(g["terms"][k], v, rtol=1e-12, atol=1e-12)
        for k, v in w["metrics"].items():  # v0's metrics are all still there, unchanged
            np.testing.assert_allclose(g["metrics"][k], v, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["aggregation", "obstacles", "path_following"])
def test_v1_changes_what_its_version_history_says(name):
    v0, v1 = swarm_marl.get_scenario(f"{name}_v0")(), swarm_marl.get_scenario(name)()
    assert (v0.version, v1.version) == (0, 1)
    assert v0.params.interaction.family == "exponential"
    assert v1.params.interaction.family == "inverse_square"
    assert v0.params.collision_distance == 0.25
    assert v1.params.collision_distance == pytest.approx(v1.params.interaction.delta / 4) == 0.25
    if name == "obstacles":
        assert (v0.params.n_discs, v0.params.n_walls, v0.params.max_cycles) == (4, 1, 800)
        assert (v1.params.n_discs, v1.params.n_walls, v1.params.max_cycles) == (6, 2, 1000)


def test_derived_collision_distance_follows_the_interaction():
    sc = swarm_marl.make_scenario("aggregation", interaction={"family": "inverse_square",
                                                              "a": 1.0, "b": 4.0},
                                  visibility_radius=6.0)
    assert sc.params.collision_distance == pytest.approx(2.0 / 4)  # δ = sqrt(b/a) = 2
    short = sc.params.replace(visibility_radius=0.3)  # r < 3δ: the bodies follow r
    assert short.collision_distance == pytest.approx(0.1 / 4)
    sc = swarm_marl.make_scenario("aggregation", interaction={"family": "inverse_square",
                                                              "a": 1.0, "b": 4.0})
    again = sc.params.replace(interaction="inverse_square")
    assert again.collision_distance == pytest.approx(0.25)
    fixed = sc.params.replace(collision_distance=0.1, interaction="inverse_square")
    assert fixed.collision_distance == 0.1
