"""Seeding: one generator per env, seeded by ``reset(seed)``; no global RNG.

PettingZoo's own ``parallel_seed_test`` stops after one step, so the trajectories here are
compared over a whole 500-step episode, every output at every step.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import swarm_marl

NAMES = swarm_marl.scenario_names()
SMALL = {"n_agents": 6}


def _rollout(env, seed, steps, action_seed=0):
    """Every output of ``steps`` steps after ``reset(seed)``, with seeded actions."""
    gen = np.random.default_rng(action_seed)
    out = [env.reset(seed=seed), env.positions]
    for _ in range(steps):
        if not env.agents:
            break
        actions = {a: gen.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
        out.append((env.step(actions), env.positions, env.velocities, env.state()))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_trajectory_over_500_steps(name):
    kw = dict(SMALL, max_cycles=500)
    a = _rollout(swarm_marl.parallel_env(name, **kw), 11, 500)
    b = _rollout(swarm_marl.parallel_env(name, **kw), 11, 500)
    assert len(a) == len(b) == 502
    for t, (x, y) in enumerate(zip(a, b, strict=True)):
        assert data_equivalence(x, y), f"trajectories differ at step {t}"
    # the last step truncated everyone
    (_, _, _, truncs, _), *_ = a[-1]
    assert all(truncs.values())


@pytest.mark.parametrize("name", NAMES)
def test_reseeding_the_same_env_repeats_the_episode(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    a = _rollout(env, 3, 30)
    b = _rollout(env, 3, 30)
    assert all(data_equivalence(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", NAMES)
def test_different_seeds_give_different_starts(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    starts = []
    for seed in range(5):
        env.reset(seed=seed)
        starts.append(env.positions)
    for i in range(5):
        for j in range(i + 1, 5):
            assert not np.allclose(starts[i], starts[j])


@pytest.mark.parametrize("name", NAMES)
def test_unseeded_reset_is_not_a_fixed_seed(name):
    """``reset(seed=None)`` draws fresh entropy, and later seedless resets continue the stream."""
    e1 = swarm_marl.parallel_env(name, **SMALL)
    e2 = swarm_marl.parallel_env(name, **SMALL)
    e1.reset()
    e2.reset()
    assert not np.allclose(e1.positions, e2.positions)
    for fixed in (0, 42):  # not secretly a common default seed
        assert not np.allclose(e1.positions, _positions_after_reset(name, fixed))
    env = swarm_marl.parallel_env(name, **SMALL)
    env.reset(seed=5)
    first = env.positions
    env.reset()
    assert not np.allclose(env.positions, first)


def _positions_after_reset(name, seed):
    env = swarm_marl.parallel_env(name, **SMALL)
    env.reset(seed=seed)
    return env.positions


@pytest.mark.parametrize("name", NAMES)
def test_no_global_rng_use(name):
    """Seeding numpy's / Python's global RNG changes nothing, and the env never draws from it."""
    np.random.seed(0)  # noqa: NPY002  (the point of the test)
    random.seed(0)
    a = _rollout(swarm_marl.parallel_env(name, **SMALL), 21, 40)
    np.random.seed(12345)  # noqa: NPY002
    random.seed(12345)
    np_state = np.random.get_state()  # noqa: NPY002
    py_state = random.getstate()
    b = _rollout(swarm_marl.parallel_env(name, **SMALL), 21, 40)
    assert all(data_equivalence(x, y) for x, y in zip(a, b, strict=True))
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == np_state[0] and np.array_equal(after[1], np_state[1])
    assert after[2:] == np_state[2:]
    assert random.getstate() == py_state
