"""Bad input at the environment fails early and clearly; the env never returns NaN.

Invalid scenario parameters are covered in ``test_scenario_base.py``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import swarm_marl

NAMES = swarm_marl.scenario_names()
SMALL = {"n_agents": 4}


def _size(env):
    """Length of one action (motion, plus any scenario extras such as a message)."""
    return env.action_space(env.possible_agents[0]).shape[0]


def _zeros(env):
    return {a: np.zeros(_size(env), np.float32) for a in env.agents}


@pytest.fixture(params=NAMES)
def env(request):
    e = swarm_marl.parallel_env(request.param, **SMALL)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(env, bad):
    actions = _zeros(env)
    actions["agent_2"] = np.zeros(_size(env))
    actions["agent_2"][:2] = [0.1, bad]
    with pytest.raises(ValueError, match="agent_2"):
        env.step(actions)
    # the env is unchanged and still usable
    assert env.swarm_state.t[0] == 0
    env.step(_zeros(env))


@pytest.mark.parametrize("shape", [(), (1,), (3, 1), (4,), (1, 2)])
def test_wrong_action_shape_raises(env, shape):
    if shape == (_size(env),):
        pytest.skip("valid shape for this dim")
    actions = _zeros(env)
    actions["agent_1"] = np.zeros(shape)
    with pytest.raises(ValueError, match="shape"):
        env.step(actions)


def test_non_numeric_and_non_dict_actions_raise(env):
    actions = _zeros(env)
    actions["agent_0"] = ["left", "up"]
    with pytest.raises(ValueError):
        env.step(actions)
    with pytest.raises(TypeError, match="dict"):
        env.step(np.zeros((4, env.params.dim)))


def test_unknown_agent_raises_key_error(env):
    actions = _zeros(env)
    actions["agent_99"] = np.zeros(_size(env))
    with pytest.raises(KeyError, match="agent_99"):
        env.step(actions)
    with pytest.raises(KeyError):
        env.step({**_zeros(env), "robot": np.zeros(_size(env))})


def test_missing_agents_raise(env):
    actions = _zeros(env)
    del actions["agent_3"]
    with pytest.raises(ValueError, match="agent_3"):
        env.step(actions)
    with pytest.raises(ValueError):
        env.step({})


@pytest.mark.parametrize("name", NAMES)
def test_before_reset_raises_runtime_error(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    zeros = {a: np.zeros(_size(env)) for a in env.possible_agents}
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zeros)
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    with pytest.raises(RuntimeError, match="reset"):
        _ = env.positions


@pytest.mark.parametrize("name", NAMES)
def test_step_after_episode_end_raises_runtime_error(name):
    env = swarm_marl.parallel_env(name, max_cycles=2, **SMALL)
    env.reset(seed=0)
    zeros = _zeros(env)
    env.step(zeros)
    env.step(zeros)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zeros)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_out_of_range_actions_are_clipped_with_a_warning(env):
    other = swarm_marl.parallel_env(env.scenario.name, **SMALL)
    other.reset(seed=0)
    space = env.action_space("agent_0")
    big = {a: np.full(_size(env), 5.0 * (-1) ** i) for i, a in enumerate(env.agents)}
    clipped = {a: np.clip(v, space.low, space.high) for a, v in big.items()}
    with pytest.warns(UserWarning, match="clip"):
        out_big = env.step(big)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out_clip = other.step(clipped)  # in range: no warning
    np.testing.assert_array_equal(env.positions, other.positions)
    np.testing.assert_array_equal(env.velocities, other.velocities)
    for a in out_big[0]:
        np.testing.assert_array_equal(out_big[0][a], out_clip[0][a])
        assert out_big[1][a] == out_clip[1][a]


def test_out_of_range_actions_raise_with_error_mode():
    for name in NAMES:
        env = swarm_marl.parallel_env(name, out_of_bounds="error", **SMALL)
        env.reset(seed=0)
        actions = _zeros(env)
        d = env.params.dim
        big = np.zeros(env.action_space("agent_0").shape, np.float32)
        big[:d] = 1.0001  # the motion part is in [-1, 1]; a scenario may add a message part
        actions["agent_0"] = big
        with pytest.raises(ValueError, match=r"\[-1, 1\]"):
            env.step(actions)
        big[:d] = 1.0  # the bound itself is allowed
        env.step(actions)


@pytest.mark.parametrize("kwargs, param", [
    (dict(render_mode="ansi"), "render_mode"),
    (dict(render_mode="rgb"), "render_mode"),
    (dict(obs_mode="graph"), "obs_mode"),
    (dict(out_of_bounds="wrap"), "out_of_bounds"),
])
@pytest.mark.parametrize("name", NAMES)
def test_invalid_adapter_options_raise(name, kwargs, param):
    with pytest.raises(ValueError, match=param):
        swarm_marl.parallel_env(name, **kwargs)


def test_bad_reset_options(env):
    d = env.params.dim
    with pytest.raises(ValueError, match="initial_positions"):
        env.reset(seed=0, options={"initial_positions": np.zeros((5, d))})
    bad = np.zeros((4, d))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="initial_positions"):
        env.reset(seed=0, options={"initial_positions": bad})
    with pytest.warns(UserWarning, match="unknown options"):
        env.reset(seed=0, options={"initial_positon": np.zeros((4, d))})
    with pytest.raises(ValueError, match="max_cycles"):
        env.max_cycles = 0


def _assert_finite(tree, where):
    if isinstance(tree, dict):
        for k, v in tree.items():
            _assert_finite(v, f"{where}.{k}")
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            _assert_finite(v, f"{where}[{i}]")
    elif isinstance(tree, (bool, str)) or tree is None:
        return
    else:
        arr = np.asarray(tree, dtype=float)
        assert not np.isnan(arr).any(), where


@pytest.mark.parametrize("saturation", ["norm", "box", "smooth"])
@pytest.mark.parametrize("family", ["exponential", "inverse_square"])
@pytest.mark.parametrize("name", NAMES)
def test_never_nan_even_from_coincident_robots(name, family, saturation):
    env = swarm_marl.parallel_env(name, n_agents=5, interaction=family, saturation=saturation,
                                  max_cycles=40)
    rng = np.random.default_rng(8)
    d = env.params.dim
    start = np.zeros((5, d))
    start[2:] = rng.uniform(-0.5, 0.5, (1, d))  # robots 2-4 coincide, robots 0-1 coincide
    for seed, options in ((0, {"initial_positions": start}), (1, None)):
        obs, infos = env.reset(seed=seed, options=options)
        _assert_finite(obs, "reset obs")
        space = env.observation_space("agent_0")
        assert all(space.contains(o) for o in obs.values())
        step = 0
        while env.agents:
            mode = step % 3
            if mode == 0:
                actions = _zeros(env)  # coincident robots stay coincident
            else:
                actions = {a: rng.uniform(-1, 1, _size(env)) * (1 if mode == 1 else 1e-9)
                           for a in env.agents}
            out = env.step(actions)
            _assert_finite(out, f"{name}/{family}/{saturation} step {step}")
            assert all(space.contains(o) for o in out[0].values())
            _assert_finite(env.state(), "state")
            step += 1
