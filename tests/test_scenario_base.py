"""The scenario extension point (``swarm_marl.scenarios.base``): batched == per-swarm steps,
state containers, the observation layout, starting states and parameter validation.

Generic checks run over every registered scenario (``swarm_marl.scenario_names()``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pytest

import swarm_marl
from swarm_marl.core import (
    Interaction,
    accel,
    connected_components,
    pairwise_distances,
    proximity_adjacency,
)
from swarm_marl.scenarios import (
    MAX_NEIGHBORS_CAP,
    ObservationLayout,
    ObsField,
    ScenarioParams,
    SwarmState,
    get_scenario,
    make_scenario,
)
from swarm_marl.scenarios.base import ObsFields

NAMES = swarm_marl.scenario_names()
N = 6


def _assert_tree_close(a, b, what=""):
    if isinstance(a, Mapping):  # dicts and the steps' LazyMetrics
        assert a.keys() == b.keys(), what
        for k in a:
            _assert_tree_close(a[k], b[k], f"{what}.{k}")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    if a.dtype.kind in "fc":
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=what)
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


def _state_tree(s: SwarmState) -> dict:
    return {"pos": s.pos, "vel": s.vel, "alive": s.alive, "t": s.t, "extras": dict(s.extras)}


# ------------------------------------------------------------------- batched == per swarm


@pytest.mark.parametrize("name", NAMES)
def test_batched_step_equals_single_swarm_steps(name):
    sc = make_scenario(name, n_agents=N)
    rng = np.random.default_rng(0)
    batch = 4
    state, _, _ = sc.reset(rng, batch)
    d = sc.params.dim
    for _ in range(6):
        actions = rng.uniform(-1.3, 1.3, (batch, N, d))
        before = state.copy()
        res = sc.step(state, actions)
        _assert_tree_close(_state_tree(state), _state_tree(before), "step modified its input")
        for b in range(batch):
            one = sc.step(state.select([b]), actions[b:b + 1])
            sl = slice(b, b + 1)
            _assert_tree_close(one.obs, {k: v[sl] for k, v in res.obs.items()}, "obs")
            _assert_tree_close(one.reward, res.reward[sl], "reward")
            _assert_tree_close(one.terms, {k: v[sl] for k, v in res.terms.items()}, "terms")
            _assert_tree_close(one.terminated, res.terminated[sl], "terminated")
            _assert_tree_close(one.metrics, {k: v[sl] for k, v in res.metrics.items()}, "metrics")
            _assert_tree_close(one.saturated, res.saturated[sl], "saturated")
            _assert_tree_close(_state_tree(one.state), _state_tree(res.state.select([b])),
                               "state")
        state = res.state


@pytest.mark.parametrize("name", NAMES)
def test_step_result_shapes_and_weighted_reward(name):
    sc = make_scenario(name, n_agents=N)
    state, graph, obs = sc.reset(np.random.default_rng(1), 3)
    res = sc.step(state, np.full((3, N, sc.params.dim), 0.3))
    assert res.reward.shape == (3, N) and res.terminated.shape == (3, N)
    assert res.saturated.shape == (3, N)
    assert set(res.terms) <= set(sc.params.reward_weights)
    want = sum(sc.params.reward_weights[k] * v for k, v in res.terms.items())
    np.testing.assert_allclose(res.reward, want, rtol=1e-12, atol=1e-12)
    for v in res.metrics.values():
        assert np.shape(v) == (3,)
    assert set(obs) == {f.name for f in sc.layout.fields} == set(res.obs)
    for f in sc.layout.fields:
        assert res.obs[f.name].shape == (3, N) + f.shape
    np.testing.assert_array_equal(res.state.t, [1, 1, 1])


def test_dead_robots_do_not_move_or_connect():
    sc = make_scenario("aggregation", n_agents=4)
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1.0]]])
    state, _, _ = sc.reset(np.random.default_rng(0), 1, {"initial_positions": pos})
    state.alive[0, 3] = False
    res = sc.step(state, np.full((1, 4, 2), 2.0))
    np.testing.assert_array_equal(res.state.pos[0, 3], [1.0, 1.0])
    np.testing.assert_array_equal(res.state.vel[0, 3], 0.0)
    assert not res.saturated[0, 3] and res.saturated[0, :3].all()
    assert not res.graph.adj[0, 3].any() and not res.graph.adj[0, :, 3].any()
    assert res.metrics["alive"][0] == 3
    assert res.metrics["saturation_fraction"][0] == pytest.approx(1.0)


# ------------------------------------------------------------------------- SwarmState


def _random_state(rng, b=4, n=3, d=2):
    return SwarmState(pos=rng.normal(size=(b, n, d)), vel=rng.normal(size=(b, n, d)),
                      alive=rng.random((b, n)) < 0.5, t=np.arange(b),
                      extras={"goal": rng.normal(size=(b, d))})


def test_swarm_state_copy_select_assign(rng):
    s = _random_state(rng)
    c = s.copy()
    _assert_tree_close(_state_tree(c), _state_tree(s))
    c.pos[:] = 0
    c.extras["goal"][:] = 0
    c.alive[:] = True
    assert np.abs(s.pos).sum() > 0 and np.abs(s.extras["goal"]).sum() > 0
    for index in (slice(1, 3), np.array([True, False, True, False]), np.array([3, 0])):
        sub = s.select(index)
        for key, arr in _state_tree(s).items():
            got = _state_tree(sub)[key]
            if key == "extras":
                np.testing.assert_array_equal(got["goal"], arr["goal"][index])
            else:
                np.testing.assert_array_equal(got, arr[index])
        sub.pos[:] = 99.0
        sub.extras["goal"][:] = 99.0
        assert not np.any(s.pos == 99.0) and not np.any(s.extras["goal"] == 99.0)
    other = _random_state(np.random.default_rng(7), b=2)
    target = s.copy()
    target.assign(np.array([1, 3]), other)
    for key in ("pos", "vel", "alive", "t"):
        np.testing.assert_array_equal(getattr(target, key)[[1, 3]], getattr(other, key))
        np.testing.assert_array_equal(getattr(target, key)[[0, 2]], getattr(s, key)[[0, 2]])
    np.testing.assert_array_equal(target.extras["goal"][[1, 3]], other.extras["goal"])
    np.testing.assert_array_equal(target.extras["goal"][[0, 2]], s.extras["goal"][[0, 2]])


# ------------------------------------------------------------------ ObservationLayout


def test_observation_layout_known_slices_and_round_trip(rng):
    fields = [ObsField("a", (2,), -1.0, 1.0), ObsField("b", (3, 2), -5.0, 5.0),
              ObsField("c", (1,), 0.0, 7.0)]
    lay = ObservationLayout(fields)
    assert lay.size == 9
    assert lay.slices == {"a": slice(0, 2), "b": slice(2, 8), "c": slice(8, 9)}
    assert lay.shapes == {"a": (2,), "b": (3, 2), "c": (1,)}
    np.testing.assert_array_equal(lay.low, [-1, -1] + [-5] * 6 + [0])
    np.testing.assert_array_equal(lay.high, [1, 1] + [5] * 6 + [7])
    assert lay.low.dtype == lay.high.dtype == np.float32
    values = {f.name: rng.uniform(f.low, f.high, (2, 4) + f.shape) for f in fields}
    flat = lay.flatten(values)
    assert flat.shape == (2, 4, 9) and flat.dtype == np.float32
    np.testing.assert_array_equal(flat[..., 2:8].reshape(2, 4, 3, 2),
                                  values["b"].astype(np.float32))
    back = lay.unflatten(flat)
    for f in fields:
        np.testing.assert_array_equal(back[f.name], values[f.name].astype(np.float32))
    # any leading shape
    one = lay.unflatten(flat[0, 1])
    assert one["b"].shape == (3, 2)
    table = lay.table()
    assert all(f"`{f.name}`" in table for f in fields)
    assert ObservationLayout([]).size == 0


@pytest.mark.parametrize("name", NAMES)
def test_scenario_layout_is_contiguous_and_round_trips(name):
    sc = make_scenario(name, n_agents=N)
    lay = sc.layout
    start = 0
    for f in lay.fields:
        sl = lay.slices[f.name]
        assert (sl.start, sl.stop) == (start, start + f.size)
        assert np.isfinite(f.low) and np.isfinite(f.high) and f.low <= f.high
        np.testing.assert_array_equal(lay.low[sl], np.float32(f.low))
        np.testing.assert_array_equal(lay.high[sl], np.float32(f.high))
        start = sl.stop
    assert lay.size == start == lay.low.size == lay.high.size
    _, _, obs = sc.reset(np.random.default_rng(0), 2)
    back = lay.unflatten(lay.flatten(obs))
    for k, v in obs.items():
        np.testing.assert_array_equal(back[k], v.astype(np.float32))


@pytest.mark.parametrize("saturation", ["norm", "box", "smooth"])
@pytest.mark.parametrize("name", NAMES)
def test_observations_stay_within_layout_bounds(name, saturation):
    sc = make_scenario(name, n_agents=N, saturation=saturation)
    rng = np.random.default_rng(3)
    state, _, obs = sc.reset(rng, 3)
    d = sc.params.dim
    for step in range(40):
        for f in sc.layout.fields:
            v = obs[f.name]
            assert np.isfinite(v).all(), f.name
            assert v.min(initial=f.low) >= f.low and v.max(initial=f.high) <= f.high, (
                f"{name}/{saturation} step {step}: {f.name} outside [{f.low}, {f.high}]")
        flat = sc.layout.flatten(obs)
        assert np.all(flat >= sc.layout.low) and np.all(flat <= sc.layout.high)
        # mix of uniform actions and box corners (the largest speeds each model allows)
        actions = rng.uniform(-1, 1, (3, N, d))
        if step % 2:
            actions = np.sign(actions)
        res = sc.step(state, actions)
        state, obs = res.state, res.obs


# ---------------------------------------------------------------------- starting states


@pytest.mark.parametrize("name", NAMES)
def test_connected_start(name):
    sc = make_scenario(name, n_agents=8, connected_start=True)
    for seed in range(5):
        state, graph, _ = sc.reset(np.random.default_rng(seed), 6)
        assert np.all(np.isfinite(state.pos))
        adj = proximity_adjacency(pairwise_distances(state.pos), sc.params.visibility_radius)
        np.testing.assert_array_equal(connected_components(adj)[0], 1)
        np.testing.assert_array_equal(graph.components, 1)
        np.testing.assert_array_equal(state.vel, 0.0)
        np.testing.assert_array_equal(state.t, 0)
        assert state.alive.all()


def test_impossible_connected_start_raises_clearly():
    sc = make_scenario("aggregation", n_agents=10, visibility_radius=0.1, init_spread=100.0,
                       max_init_tries=3)
    with pytest.raises(ValueError, match="max_init_tries"):
        sc.reset(np.random.default_rng(0), 2)
    loose = make_scenario("aggregation", n_agents=10, visibility_radius=0.1, init_spread=100.0,
                          connected_start=False)
    state, _, _ = loose.reset(np.random.default_rng(0), 2)
    assert np.abs(state.pos).max() <= 100.0


def _assert_states_equal(a: SwarmState, b: SwarmState) -> None:
    for f in ("pos", "vel", "alive", "t"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.extras.keys() == b.extras.keys()
    for key in a.extras:
        x, y = a.extras[key], b.extras[key]
        if isinstance(x, Mapping):
            assert x.keys() == y.keys(), key
            for sub in x:
                np.testing.assert_array_equal(x[sub], y[sub], err_msg=f"{key}/{sub}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_initial_states_equal_one_initial_state_per_swarm(name, dynamics):
    """The engine's reset draws every swarm's start with ``initial_states``: each swarm gets
    exactly the state ``initial_state(its generator, 1, its options)`` gives, batched or not."""
    sc = make_scenario(name, n_agents=8, dynamics=dynamics)
    given = sc.initial_state(np.random.default_rng(99), 1).pos[0]
    options = [None, {}, {"initial_positions": given}, None, None]
    seeds = np.random.SeedSequence(7).spawn(len(options))
    batched = sc.initial_states([np.random.default_rng(s) for s in seeds], options)
    for s, o, got in zip(seeds, options, batched):
        _assert_states_equal(got, sc.initial_state(np.random.default_rng(s), 1, o))
    np.testing.assert_array_equal(batched[2].pos[0], given)


def test_batched_connected_start_resamples_each_swarm_from_its_own_generator():
    # a wide start: about 60 % of first draws are disconnected, so the batched resampling runs
    sc = make_scenario("aggregation", n_agents=8, init_spread=3.5, max_init_tries=500)
    seeds = np.random.SeedSequence(3).spawn(16)
    batched = sc.initial_states([np.random.default_rng(s) for s in seeds], [None] * 16)
    first = np.stack([np.random.default_rng(s).uniform(-3.5, 3.5, (8, 2)) for s in seeds])
    redrawn = [not np.array_equal(st.pos[0], f) for st, f in zip(batched, first)]
    assert 0 < sum(redrawn) < 16  # some kept their first draw, some were drawn again
    for s, got in zip(seeds, batched):
        _assert_states_equal(got, sc.initial_state(np.random.default_rng(s), 1))
        adj = proximity_adjacency(pairwise_distances(got.pos), sc.params.visibility_radius)
        assert connected_components(adj)[0][0] == 1
    tight = make_scenario("aggregation", n_agents=10, visibility_radius=0.1, init_spread=100.0,
                          max_init_tries=3)
    with pytest.raises(ValueError, match="max_init_tries"):
        tight.initial_states([np.random.default_rng(0), np.random.default_rng(1)], [None, None])


@pytest.mark.parametrize("name", NAMES)
def test_initial_positions_are_honoured(name, rng):
    sc = make_scenario(name, n_agents=N)
    d = sc.params.dim
    start = rng.uniform(-1, 1, (N, d))
    state, _, _ = sc.reset(np.random.default_rng(0), 3, {"initial_positions": start})
    np.testing.assert_array_equal(state.pos, np.broadcast_to(start, (3, N, d)))
    per = rng.uniform(-1, 1, (3, N, d))
    state, _, _ = sc.reset(np.random.default_rng(0), 3, {"initial_positions": per})
    np.testing.assert_array_equal(state.pos, per)
    per[:] = 0.0  # the scenario keeps its own copy
    assert np.abs(state.pos).sum() > 0
    for bad in (np.zeros((N + 1, d)), np.zeros((N, d + 1)), np.zeros((2, N, d)), np.zeros(N)):
        with pytest.raises(ValueError, match="initial_positions"):
            sc.reset(np.random.default_rng(0), 3, {"initial_positions": bad})
    nan = start.copy()
    nan[0, 0] = np.nan
    with pytest.raises(ValueError, match="initial_positions"):
        sc.reset(np.random.default_rng(0), 3, {"initial_positions": nan})


# ------------------------------------------------------------------ parameter validation

INVALID = [
    (dict(n_agents=0), "n_agents"),
    (dict(n_agents=2.5), "n_agents"),
    (dict(n_agents=True), "n_agents"),
    (dict(dim=1), "dim"),
    (dict(dim=4), "dim"),
    (dict(visibility_radius=0.0), "visibility_radius"),
    (dict(visibility_radius=-1.0), "visibility_radius"),
    (dict(visibility_radius=float("nan")), "visibility_radius"),
    (dict(visibility_radius=float("inf")), "visibility_radius"),
    (dict(max_speed=0.0), "max_speed"),
    (dict(max_speed=-2.0), "max_speed"),
    (dict(dt=0.0), "dt"),
    (dict(dt=-0.05), "dt"),
    (dict(max_cycles=0), "max_cycles"),
    (dict(n_agents=5, max_neighbors=5), "max_neighbors"),
    (dict(max_neighbors=-1), "max_neighbors"),
    (dict(saturation="tanh"), "saturation"),
    (dict(interaction={"family": "exponential", "a": 1.0, "b": 0.5}), "interaction.b"),
    (dict(interaction={"family": "exponential", "a": 1.0, "b": 1.0}), "interaction.b"),
    (dict(interaction={"a": 0.0}), "interaction.a"),
    (dict(interaction={"family": "inverse_square", "a": -1.0}), "interaction.a"),
    (dict(interaction="lennard_jones"), "interaction.family"),
    (dict(interaction={"family": "morse"}), "interaction.family"),
    (dict(reward_weights={"no_such_term": 1.0}), "reward_weights"),
    (dict(reward_weights={"cohesion": float("nan")}), "reward_weights"),
    (dict(reward_weights={"cohesion": float("inf")}), "reward_weights"),
    (dict(reward_weights=[1.0]), "reward_weights"),
    (dict(collision_distance=0.0), "collision_distance"),
    (dict(collision_distance=-0.1), "collision_distance"),
    (dict(init_spread=0.0), "init_spread"),
    (dict(connected_start="yes"), "connected_start"),
    (dict(max_init_tries=0), "max_init_tries"),
    (dict(compute_lambda2=1), "compute_lambda2"),
    (dict(backend="torch"), "backend"),
    (dict(backend=None), "backend"),
]


@pytest.mark.parametrize("kwargs, param", INVALID, ids=[f"{p}-{i}" for i, (_, p) in
                                                        enumerate(INVALID)])
@pytest.mark.parametrize("name", NAMES)
def test_invalid_params_raise_naming_the_parameter(name, kwargs, param):
    params_cls = get_scenario(name).Params
    with pytest.raises(ValueError, match=param.replace(".", r"\.")):
        params_cls(**kwargs)
    with pytest.raises(ValueError, match=param.replace(".", r"\.")):
        make_scenario(name, **kwargs)


@pytest.mark.parametrize("kwargs, value", [
    (dict(n_agents=0), "0"), (dict(dim=4), "4"), (dict(dt=-0.05), "-0.05"),
    (dict(visibility_radius=-1.0), "-1"), (dict(saturation="tanh"), "tanh"),
    (dict(n_agents=5, max_neighbors=5), "5"), (dict(max_cycles=0), "0"),
])
def test_invalid_params_message_names_value_and_range(kwargs, value):
    with pytest.raises(ValueError) as err:
        ScenarioParams(**kwargs)
    msg = str(err.value)
    assert value in msg
    assert any(tok in msg for tok in (">=", "in [", "in (", "one of")), msg


@pytest.mark.parametrize("name", NAMES)
def test_unknown_parameter_name_raises(name):
    with pytest.raises(ValueError, match="bogus_param"):
        get_scenario(name).Params.from_kwargs(bogus_param=1)
    with pytest.raises(ValueError, match="bogus_param"):
        make_scenario(name, bogus_param=1)
    with pytest.raises(ValueError, match="bogus_param"):
        swarm_marl.parallel_env(name, bogus_param=1)
    with pytest.raises(ValueError, match="no_such_scenario"):
        make_scenario("no_such_scenario")


def test_param_defaults_and_normalisation():
    p = ScenarioParams()
    assert (p.n_agents, p.dim, p.visibility_radius, p.max_speed, p.dt, p.max_cycles) == (
        10, 2, 3.0, 1.0, 0.05, 500)
    assert p.max_neighbors == 9
    assert ScenarioParams(n_agents=40).max_neighbors == MAX_NEIGHBORS_CAP
    assert ScenarioParams(n_agents=1).max_neighbors == 0
    assert isinstance(p.interaction, Interaction) and p.interaction.family == "exponential"
    assert p.reward_weights == ScenarioParams.DEFAULT_REWARD_WEIGHTS
    q = ScenarioParams(reward_weights={"effort": 0.5})
    assert q.reward_weights == {**ScenarioParams.DEFAULT_REWARD_WEIGHTS, "effort": 0.5}
    assert p.spread > 0 and ScenarioParams(n_agents=1).spread > 0
    assert ScenarioParams(init_spread=2.5).spread == 2.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.n_agents = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="dt"):
        p.replace(dt=0.0)
    assert p.replace(dt=0.1).dt == 0.1
    assert ScenarioParams(dim=3, n_agents=1).dim == 3


def test_replace_n_agents_keeps_default_neighbor_slots():
    p = ScenarioParams()
    assert p.replace(n_agents=3).max_neighbors == 2
    sc = make_scenario("aggregation")
    assert type(sc)(sc.params, n_agents=3).params.max_neighbors == 2


# ------------------------------------------------------------------- backend choice


def test_backend_is_resolved_once_per_scenario(monkeypatch):
    monkeypatch.delenv(accel.BACKEND_ENV, raising=False)
    auto = "numba" if accel.AVAILABLE else "numpy"
    assert make_scenario("aggregation").backend == auto
    assert make_scenario("aggregation").params.backend == "auto"  # the choice, not its result
    assert make_scenario("aggregation", backend="numpy").backend == "numpy"
    env = swarm_marl.parallel_env("aggregation", n_agents=4, backend="numpy")
    assert env.scenario.backend == "numpy"
    env.reset(seed=0)
    assert not env.engine.graph.compiled
    # the environment variable overrides what "auto" picks, not an explicit choice
    monkeypatch.setenv(accel.BACKEND_ENV, "numpy")
    assert make_scenario("aggregation").backend == "numpy"
    if accel.AVAILABLE:
        assert make_scenario("aggregation", backend="numba").backend == "numba"
    monkeypatch.setenv(accel.BACKEND_ENV, "fortran")
    with pytest.raises(ValueError, match=accel.BACKEND_ENV):
        make_scenario("aggregation")


def test_numba_backend_without_numba_fails_naming_the_parameter_and_extra(monkeypatch):
    monkeypatch.delenv(accel.BACKEND_ENV, raising=False)
    monkeypatch.setattr(accel, "AVAILABLE", False)
    with pytest.raises(ImportError, match=r"backend='numba'.*'fast' extra"):
        make_scenario("aggregation", backend="numba")
    with pytest.raises(ImportError, match="backend='numba'"):
        swarm_marl.parallel_env("aggregation", backend="numba")
    assert make_scenario("aggregation").backend == "numpy"  # "auto" falls back
    monkeypatch.setenv(accel.BACKEND_ENV, "numba")
    with pytest.raises(ImportError, match=accel.BACKEND_ENV):
        make_scenario("aggregation")


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("faults", [None, {"position_noise": 0.1}])
@pytest.mark.parametrize("name", NAMES)
def test_observe_returns_packed_obs_fields_on_both_backends(name, backend, faults):
    if backend == "numba" and not accel.AVAILABLE:
        pytest.skip("numba (the 'fast' extra) not installed")
    sc = make_scenario(name, n_agents=N, backend=backend, faults=faults)
    rng = np.random.default_rng(0)
    state, graph, obs = sc.reset(rng, 2)
    res = sc.step(state, np.full((2, N, sc.action_size), 0.3), rng)
    lay = sc.layout
    for o in (obs, res.obs, sc.observe(res.state, res.graph, rng)):
        assert isinstance(o, ObsFields) and list(o) == [f.name for f in lay.fields]
        assert o.flat.shape == (2, N, lay.size) and o.flat.dtype == np.float32
        assert lay.flatten(o) is o.flat
        for name_, view in o.items():
            assert np.shares_memory(view, o.flat), name_
            np.testing.assert_array_equal(view, lay.unflatten(o.flat)[name_])
