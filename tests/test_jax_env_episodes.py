"""Seeded episodes of each scenario's best analytic law in both engines (issue 21, item 2):
the same seeded start (the numpy engine draws it, the JAX engine takes it over through
:func:`~swarm_marl.jax.state_from_numpy`), the same law acting on each engine's own
observations, and the same summary metrics at the end, within float32 tolerance.

The two trajectories are not bit-identical (float32 against float64) and a law's neighbour
sets can change a step apart near the visibility radius, so the comparison is on what an
evaluation reports (final radii, closest approach, collisions, goal and path errors,
consensus error), with tolerances that such a one-step shift leaves intact, and the task
outcome (goal reached, connected) exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")

import baselines  # noqa: E402
import swarm_marl  # noqa: E402
from swarm_marl.envs.batched import BatchedSwarmEnv  # noqa: E402
from swarm_marl.jax import state_from_numpy  # noqa: E402

#: scenario -> (its best law, config, steps; None: the whole episode, max_cycles)
EPISODES = {
    "aggregation": ("local_aggregation", {"n_agents": 8}, 300),
    "obstacles": ("saturated_aggregation", {"n_agents": 6}, None),
    "path_following": ("swarm_path_following", {"n_agents": 6}, None),
    "rendezvous": ("consensus_rendezvous", {"n_agents": 6}, 150),
}


def _summary(metrics: list[dict], rewards: list[np.ndarray], costs: list[np.ndarray],
             success: bool) -> dict:
    last = metrics[-1]
    out = {
        "radius_max": float(last["radius_max"]),
        "radius_rms": float(last["radius_rms"]),
        "min_distance": min(float(m["min_distance"]) for m in metrics),
        "components": int(last["components"]),
        "return": float(np.mean(np.sum(rewards, axis=0))),
    }
    for k in ("goal_distance", "cross_track_error", "along_track_error", "consensus_error",
              "disagreement"):
        if k in last:
            out[k] = float(last[k])
    if "time_to_goal" in last:
        out["reached_goal"] = int(last["time_to_goal"]) >= 0
    out["cost"] = float(np.sum(costs))
    out["success"] = bool(success)
    return out


def _episode(name: str, seed: int):
    law, config, steps = EPISODES[name]
    engine = BatchedSwarmEnv(name, num_swarms=1, seed=seed, autoreset=False, **config)
    engine.reset()
    steps = steps or engine.max_cycles
    env = swarm_marl.jax_env(name, **config)
    jstate = state_from_numpy(env, engine.state)
    step = jax.jit(env.step_env)
    pol_np, pol_jax = baselines.make(law, engine), baselines.make(law, engine)
    runs = {"numpy": ([], [], [], None), "jax": ([], [], [], None)}
    key = jax.random.key(seed)
    for _ in range(steps):
        out = engine.step(pol_np.act_batch(engine.obs))
        runs["numpy"][0].append({k: np.asarray(v)[0] for k, v in out.metrics.items()})
        runs["numpy"][1].append(out.reward[0])
        runs["numpy"][2].append(out.cost[0])
        act = pol_jax.act_batch(np.asarray(jstate.obs)[None])[0]
        key, sub = jax.random.split(key)
        _, jstate, rew, _, infos = step(sub, jstate, act)
        runs["jax"][0].append({k: np.asarray(v)[0] for k, v in infos["metrics"].items()})
        runs["jax"][1].append(np.array([float(rew[a]) for a in env.agents]))
        runs["jax"][2].append(np.asarray(infos["cost"]))
    runs["numpy"] = runs["numpy"][:3] + (bool(out.success[0]),)
    runs["jax"] = runs["jax"][:3] + (bool(infos["success"][0]),)
    return {k: _summary(*v) for k, v in runs.items()}


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", list(EPISODES))
def test_best_law_episodes_agree(name, seed):
    got = _episode(name, seed)
    want, mine = got["numpy"], got["jax"]
    assert want["success"], f"{name}: the reference law should succeed (seed {seed})"
    assert set(mine) == set(want)
    for k, v in want.items():
        if isinstance(v, (bool, int)) and not isinstance(v, float):
            assert mine[k] == v, (name, seed, k, mine[k], v)
        else:
            np.testing.assert_allclose(mine[k], v, rtol=1e-3, atol=1e-4,
                                       err_msg=f"{name} seed {seed}: {k}")
