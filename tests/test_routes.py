"""Every route is a view of one engine: same seed and actions, same trajectory.

The PettingZoo ParallelEnv and AEC env, the Gymnasium centralized view, the SB3 VecEnv, the
TorchRL env and the engine itself are stepped with the same seed and the same actions on every
scenario (with robot failures, so that the active masks are exercised); positions,
observations and rewards must agree exactly.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import swarm_marl
from swarm_marl.envs.batched import BatchedSwarmEnv
from swarm_marl.envs.registration import gym_id

NAMES = swarm_marl.scenario_names()
N, T, SEED = 5, 12, 7
FAULTS = {"failure_times": [-1, 4, -1, 8, -1]}


def _actions(name):
    size = BatchedSwarmEnv(name, n_agents=N).action_size
    act = np.random.default_rng(1).uniform(-1.2, 1.2, (T, N, size))  # some out of range: clipped
    return act.astype(np.float32).astype(np.float64)  # what float32 policies send


def _engine(name):
    eng = BatchedSwarmEnv(name, seed=SEED, autoreset=False, n_agents=N, faults=FAULTS)
    obs, _ = eng.reset()
    traj = [(eng.state.pos[0].copy(), obs[0].copy(), None, eng.active[0], eng.active[0])]
    for a in _actions(name):
        out = eng.step(a[None])
        traj.append((eng.state.pos[0].copy(), out.obs[0].copy(), out.reward[0].copy(),
                     out.active[0], eng.active[0]))
    return traj


def _parallel(name):
    env = swarm_marl.parallel_env(name, n_agents=N, faults=FAULTS)
    obs, _ = env.reset(seed=SEED)
    full = lambda o: np.stack([o.get(f"agent_{i}", np.zeros_like(next(iter(o.values()))))  # noqa: E731
                               for i in range(N)])
    traj = [(env.positions, full(obs), None)]
    for a in _actions(name):
        obs, rew, *_ = env.step({ag: a[env._index[ag]] for ag in env.agents})
        r = np.array([rew.get(f"agent_{i}", 0.0) for i in range(N)])
        traj.append((env.positions, full(obs), r))
    return traj


def _central(name):
    env = gymnasium.make(gym_id(name), n_agents=N, faults=FAULTS, team_reward="sum").unwrapped
    obs, _ = env.reset(seed=SEED)
    traj = [(env.engine.state.pos[0].copy(), obs.reshape(N, -1), None)]
    for a in _actions(name):
        obs, rew, *_ = env.step(a.reshape(-1))
        traj.append((env.engine.state.pos[0].copy(), obs.reshape(N, -1), rew))
    return traj


def _sb3(name):
    venv = swarm_marl.sb3_vec_env(name, num_swarms=1, seed=SEED, n_agents=N, faults=FAULTS,
                                  max_cycles=500)
    obs = venv.reset()
    traj = [(venv.batched.state.pos[0].copy(), obs, None)]
    for a in _actions(name):
        obs, rew, *_ = venv.step(a)
        traj.append((venv.batched.state.pos[0].copy(), obs, rew))
    return traj


def _torchrl(name):
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    env = swarm_marl.torchrl_env(name, num_swarms=1, seed=SEED, n_agents=N, faults=FAULTS)
    td = env.reset()
    traj = [(env.engine.state.pos[0].copy(), td["agents", "observation"][0].numpy().copy(), None)]
    for a in _actions(name):
        td.set(("agents", "action"), torch.as_tensor(a[None], dtype=torch.float64))
        nxt = env.step(td)["next"]
        traj.append((env.engine.state.pos[0].copy(), nxt["agents", "observation"][0].numpy().copy(),
                     nxt["agents", "reward"][0, :, 0].numpy().copy()))
        td = nxt.clone()
    return traj


@pytest.mark.filterwarnings("ignore:actions outside the action space are clipped")
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("route", ["parallel", "central", "sb3", "torchrl"])
def test_every_route_gives_the_engine_trajectory(name, route):
    ref = _engine(name)
    got = {"parallel": _parallel, "central": _central, "sb3": _sb3, "torchrl": _torchrl}[route](name)
    assert len(got) == len(ref)
    assert not ref[-1][4].all()  # some robots failed on the way
    for t, ((pos, obs, rew), (rpos, robs, rrew, acted, active)) in enumerate(zip(got, ref)):
        np.testing.assert_array_equal(pos, rpos, err_msg=f"positions at step {t}")
        if route == "torchrl":  # every slot, like the engine
            np.testing.assert_array_equal(obs, robs, err_msg=f"observations at step {t}")
            continue
        # PettingZoo returns the robots that acted (a failing robot's last observation too);
        # the central and SB3 views zero every finished robot's slot
        keep = acted if route == "parallel" else active
        np.testing.assert_array_equal(obs[keep], robs[keep], err_msg=f"obs at step {t}")
        np.testing.assert_array_equal(obs[~keep], 0.0)
        if rrew is None:
            continue
        if route == "central":
            assert rew == pytest.approx(rrew.sum(), rel=1e-12, abs=1e-12)
        elif route in ("sb3", "torchrl"):
            np.testing.assert_allclose(rew, rrew.astype(np.float32), rtol=0, atol=0)
        else:
            np.testing.assert_array_equal(rew, rrew)


def test_central_view_stops_acting_for_and_rewarding_failed_robots():
    env = gymnasium.make(gym_id("aggregation"), n_agents=N, faults=FAULTS).unwrapped
    env.reset(seed=0)
    for _ in range(5):
        obs, rew, *_ = env.step(np.ones(2 * N, np.float32))
    eng = env.engine
    assert not eng.active[0, 1]  # failed at step 4
    np.testing.assert_array_equal(obs.reshape(N, -1)[1], 0.0)
    active = eng.last.active[0]
    assert rew == pytest.approx(eng.last.reward[0][active].mean())


def test_metrics_cost_nothing_unless_read_and_keep_the_pre_reset_state(monkeypatch):
    """A step computes the swarm metrics only when someone reads them; read after an auto-reset
    they still describe the step's own (pre-reset) state."""
    from swarm_marl.scenarios.aggregation import Aggregation

    calls = []
    original = Aggregation.metrics
    monkeypatch.setattr(Aggregation, "metrics",
                        lambda self, s, g: calls.append(1) or original(self, s, g))
    venv = swarm_marl.sb3_vec_env("aggregation", num_swarms=2, seed=3, n_agents=4, max_cycles=3)
    twin = BatchedSwarmEnv("aggregation", num_swarms=2, seed=3, n_agents=4, max_cycles=3,
                           autoreset=False)
    venv.reset()
    twin.reset()
    act = np.random.default_rng(0).uniform(-1, 1, (3, 8, 2))
    for a in act:
        _, _, dones, _ = venv.step(a.astype(np.float32))
        twin.step(a.astype(np.float32).astype(np.float64).reshape(2, 4, 2))
    assert dones.all() and not calls  # three steps, an auto-reset, no metric computed
    for key, value in twin.last.metrics.items():  # the twin never reset
        np.testing.assert_array_equal(venv.metrics[key], value)
    assert calls
