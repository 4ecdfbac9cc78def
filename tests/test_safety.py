"""The safety cost and the success criterion (docs/theory.md §7.7) on every scenario and route."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_marl
from swarm_marl.core import LocalGraph, safety
from swarm_marl.core.faults import FieldOfView
from swarm_marl.scenarios.base import SUCCESS_STREAK_KEY, SUCCESS_VIOLATED_KEY
from train.evaluate import GOAL_SEEKER, PolicySpec, run_episode

NAMES = swarm_marl.scenario_names()


def _dense_proximity(pos, alive, d_c):
    B, N, _ = pos.shape
    out = np.zeros((B, N), bool)
    for b in range(B):
        for i in range(N):
            for j in range(N):
                if i != j and alive[b, i] and alive[b, j] and \
                        np.linalg.norm(pos[b, i] - pos[b, j]) < d_c:
                    out[b, i] = True
    return out


@pytest.mark.parametrize("k", [0, 1, 3])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_proximity_violation_matches_a_double_loop(k, backend):
    rng = np.random.default_rng(k)
    pos = rng.uniform(-1, 1, (6, 7, 2))
    alive = rng.uniform(size=(6, 7)) > 0.2
    for d_c in (0.05, 0.3, 2.5):  # the last one beyond r: the slots cannot see every pair
        g = LocalGraph(pos, alive, 2.0, k, backend=backend)
        np.testing.assert_array_equal(safety.proximity_violation(g, d_c),
                                      _dense_proximity(pos, alive, d_c))
    # a field of view restricts what robots sense, never what they touch
    fov = FieldOfView(heading=np.broadcast_to([1.0, 0.0], (6, 7, 2)), width=1.0)
    g = LocalGraph(pos, alive, 2.0, k, visible=fov, backend="numpy")
    np.testing.assert_array_equal(safety.proximity_violation(g, 0.3),
                                  _dense_proximity(pos, alive, 0.3))


def test_contact_and_arena_kernels():
    alive = np.array([[True, True, False]])
    np.testing.assert_array_equal(safety.obstacle_contact(np.array([[0.0, 0.1, -1.0]]), alive),
                                  [[True, False, False]])
    pos = np.array([[[0.0, 0.0], [2.1, 0.0], [5.0, 5.0]]])
    np.testing.assert_array_equal(safety.outside_box(pos, np.zeros(2), 2.0, alive),
                                  [[False, True, False]])


@pytest.mark.parametrize("name", NAMES)
def test_cost_is_reported_on_every_route_and_never_enters_the_reward(name):
    sc = swarm_marl.make_scenario(name, n_agents=5)
    state, _, _ = sc.reset(np.random.default_rng(0), 3)
    act = np.random.default_rng(1).uniform(-1, 1, (3, 5, sc.action_size))
    res = sc.step(state, act)
    assert set(res.cost_terms) <= set(sc.COST_COMPONENTS) and res.cost_terms
    np.testing.assert_array_equal(res.cost, sum(res.cost_terms.values()))
    np.testing.assert_array_equal(res.reward, sc.weighted_reward(res.terms))
    for v in res.cost_terms.values():
        assert v.shape == (3, 5) and set(np.unique(v)) <= {0.0, 1.0}
    assert res.success.shape == (3,) and res.success.dtype == bool

    env = swarm_marl.parallel_env(name, n_agents=5)
    obs, _ = env.reset(seed=0)
    obs, rew, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.costs.shape == (5,) and np.isfinite(env.costs).all()
    np.testing.assert_array_equal(env.costs, sum(env.cost_terms.values()))
    assert [infos[a]["cost"] for a in env.possible_agents] == env.costs.tolist()
    assert isinstance(env.success, bool)


def test_cost_arrays_agree_across_sb3_and_torchrl_routes():
    torch = pytest.importorskip("torch")
    # large bodies that may start touching: some robots pay
    kw = dict(n_agents=4, collision_distance=0.9, separated_start=False, init_spread=0.5)
    venv = swarm_marl.sb3_vec_env("aggregation", num_swarms=3, seed=5, **kw)
    venv.reset()
    act = np.random.default_rng(2).uniform(-1, 1, (12, 2)).astype(np.float32)
    _, _, _, infos = venv.step(act)
    cost = np.array([i["cost"] for i in infos])
    np.testing.assert_array_equal(cost, venv.last_step.cost.reshape(-1))
    assert cost.sum() > 0
    env = swarm_marl.torchrl_env("aggregation", num_swarms=3, seed=5, **kw)
    td = env.reset()
    assert td["agents", "cost"].shape == (3, 4, 1) and not td["agents", "cost"].any()
    td["agents", "action"] = torch.as_tensor(act.reshape(3, 4, 2))
    out = env.step(td)["next"]
    np.testing.assert_allclose(out["agents", "cost"][..., 0].numpy(),
                               env.engine.last.cost.astype(np.float32))


def test_success_needs_the_whole_window_and_an_unbroken_episode_constraint():
    sc = swarm_marl.make_scenario("obstacles", n_agents=3, success_window=3)
    state, _, _ = sc.reset(np.random.default_rng(0), 2)
    graph = sc.perceive(state)
    sc.task_done = lambda s, g: np.array([True, True])  # the task met; only cost decides
    zero = {"proximity": np.zeros((2, 3)), "contact": np.zeros((2, 3))}
    hit = {"proximity": np.zeros((2, 3)), "contact": np.array([[0, 1.0, 0], [0, 0, 0]])}
    for _ in range(2):
        state = sc.track_success(state, graph, zero)
    assert not sc.success(state).any()  # two steps < the window of three
    state = sc.track_success(state, graph, hit)  # swarm 0 touches an obstacle
    np.testing.assert_array_equal(state.extras[SUCCESS_STREAK_KEY], [0, 3])
    np.testing.assert_array_equal(sc.success(state), [False, True])
    for _ in range(5):
        state = sc.track_success(state, graph, zero)
    # swarm 0's streak is back, but a contact anywhere in the episode fails it
    np.testing.assert_array_equal(state.extras[SUCCESS_VIOLATED_KEY], [True, False])
    np.testing.assert_array_equal(sc.success(state), [False, True])


def test_proximity_is_transient_for_success_while_contact_is_not():
    sc = swarm_marl.make_scenario("aggregation", n_agents=3, success_window=2)
    state, _, _ = sc.reset(np.random.default_rng(0), 1)
    graph = sc.perceive(state)
    sc.task_done = lambda s, g: np.array([True])
    state = sc.track_success(state, graph, {"proximity": np.array([[1.0, 1.0, 0]])})
    for _ in range(2):
        state = sc.track_success(state, graph, {"proximity": np.zeros((1, 3))})
    assert sc.success(state).all() and not state.extras[SUCCESS_VIOLATED_KEY].any()


def test_a_reset_clears_the_success_counters():
    env = swarm_marl.parallel_env("aggregation", n_agents=4, max_cycles=30, success_window=1)
    env.reset(seed=0, options={"initial_positions": [[0, 0], [0.8, 0], [0, 0.8], [0.8, 0.8]]})
    while env.agents:
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert env.engine.state.extras[SUCCESS_STREAK_KEY][0] > 0
    env.reset(seed=1)
    assert env.engine.state.extras[SUCCESS_STREAK_KEY][0] == 0 and not env.success


def test_rendezvous_counts_leaving_the_arena_not_meeting():
    env = swarm_marl.parallel_env("rendezvous", n_agents=4, arena_half_width=2.0,
                                  init_spread=1.0)
    env.reset(seed=0, options={"initial_positions": np.zeros((4, 2))})  # all at one point
    size = env.action_space("agent_0").shape[0]
    env.step({a: np.zeros(size, np.float32) for a in env.agents})
    assert not env.costs.any()
    env.reset(seed=0, options={"initial_positions": [[1.99, 0], [0, 0], [0, 1], [1, 0]]})
    push = np.zeros(size, np.float32)
    push[0] = 1.0
    env.step({a: push if a == "agent_0" else np.zeros(size, np.float32) for a in env.agents})
    assert env.cost_terms["arena"].tolist() == [1.0, 0.0, 0.0, 0.0]


def test_evaluate_reports_success_and_cost():
    row = run_episode("aggregation", PolicySpec("zero"), 0, {"n_agents": 5, "max_cycles": 20})
    assert row["success"] == 0.0 and row["cost"] >= 0 and "cost_proximity" in row
    row = run_episode("obstacles", PolicySpec(GOAL_SEEKER), 0, {"n_agents": 5, "max_cycles": 20})
    assert {"success", "cost", "cost_proximity", "cost_contact", "return"} <= set(row)
    with pytest.raises(ValueError, match="needs a scenario with a goal"):
        run_episode("aggregation", PolicySpec(GOAL_SEEKER), 0, {"n_agents": 5, "max_cycles": 5})


# ---------------------------------------------------------------------------------------------
# acceptance: the scoring agrees with the laws (train.scoring; the README's table, 20 episodes)
# ---------------------------------------------------------------------------------------------
def _check_acceptance(records, episodes):
    by = {(r["scenario"], r["config"], r["policy"]): r for r in records}
    for (scenario, config, policy), r in by.items():
        law = swarm_marl.get_scenario(scenario).REFERENCE_LAW
        if policy == law:
            assert r["success"] >= 0.9, (scenario, config, r["success"])
            if "cost_contact" in r:  # the §4.1/§4.2 laws never touch an obstacle
                assert r["cost_contact"] == 0.0, (scenario, config)
        elif policy in ("random", "zero"):
            assert r["success"] <= 0.1, (scenario, config, policy, r["success"])
        elif policy == GOAL_SEEKER:  # the field stands in the way: it touches obstacles
            assert r["contact_episodes"] > 0.5, (scenario, config)
            assert r["success"] < by[(scenario, config, law)]["success"]
    assert all(r["episodes"] == episodes for r in records)


def test_the_laws_succeed_safely_where_random_and_standing_still_do_not():
    from train.scoring import score

    records = []
    for scenario in NAMES:
        records += score(scenario, "defaults", episodes=4 if scenario != "obstacles" else 3)
    by = {(r["scenario"], r["policy"]): r for r in records}
    for scenario in NAMES:
        law = swarm_marl.get_scenario(scenario).REFERENCE_LAW
        assert by[(scenario, law)]["success"] == 1.0, scenario
        assert by[(scenario, "random")]["success"] == 0.0
        assert by[(scenario, "zero")]["success"] == 0.0
    assert by[("obstacles", "saturated_aggregation")]["cost_contact"] == 0.0
    assert by[("obstacles", GOAL_SEEKER)]["cost_contact"] > 0.0


@pytest.mark.slow
def test_acceptance_on_twenty_episodes_in_both_configurations():
    from train.scoring import CONFIGS, score

    records = [r for sc in NAMES for cfg in CONFIGS for r in score(sc, cfg, episodes=20)]
    _check_acceptance(records, 20)


def test_the_committed_scoring_table_meets_the_acceptance_and_is_the_readmes():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    records = json.loads((root / "results" / "scoring" / "scoring.json").read_text())
    _check_acceptance(records, 20)
    assert {(r["scenario"], r["config"]) for r in records} == {
        (sc, cfg) for sc in NAMES for cfg in ("defaults", "card")}
    readme = (root / "README.md").read_text()
    table = (root / "results" / "scoring" / "table.md").read_text()
    for line in table.splitlines():
        if line.startswith("| ") and " | defaults | " in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            short = " | ".join([cells[0], cells[2], cells[4], cells[5], cells[8], cells[9]])
            assert f"| {short} |" in readme, short
