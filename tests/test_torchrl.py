"""TorchRL client: ``PettingZooWrapper`` over every scenario's ``parallel_env``.

TorchRL groups the agents ``agent_0 … agent_{n-1}`` into one group ``"agent"`` (its naming
rule ``<group>_<int>``), so a rollout's tensors are ``(T, n, ...)``. Checked per scenario:
TorchRL's ``check_env_specs`` (reset/step outputs match the specs), the rollout shapes and
dtypes, that the wrapped data is exactly what the PettingZoo env returns for the same seed
and actions (a replay), truncation at ``max_cycles``, and the global ``state``.
"""

from __future__ import annotations

import numpy as np
import pytest

torchrl = pytest.importorskip("torchrl")
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from torchrl.envs import SerialEnv  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_marl  # noqa: E402

NAMES = swarm_marl.scenario_names()
N = 4
STEPS = 10

# TorchRL warns that it is tested with PettingZoo 1.24.3 only
pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")


def _wrapped(name: str, **kwargs) -> PettingZooWrapper:
    return PettingZooWrapper(swarm_marl.parallel_env(name, n_agents=N, **kwargs), seed=0)


class LinearTanhPolicy:
    """Deterministic policy ``a = tanh(o W)`` per agent (W from a seeded Generator)."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int = 0) -> None:
        w = np.random.default_rng(seed).normal(0.0, 0.3, (obs_dim, act_dim))
        self.w = torch.as_tensor(w, dtype=torch.float32)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("agent", "action"), torch.tanh(td.get(("agent", "observation")) @ self.w))
        return td


@pytest.mark.parametrize("name", NAMES)
def test_specs_group_all_agents(name):
    env = _wrapped(name)
    raw = swarm_marl.parallel_env(name, n_agents=N)
    obs_dim = raw.observation_space("agent_0").shape[0]
    act_dim = raw.action_space("agent_0").shape[0]
    assert env.group_map == {"agent": [f"agent_{i}" for i in range(N)]}
    assert env.batch_size == torch.Size([])
    assert env.full_observation_spec["agent", "observation"].shape == (N, obs_dim)
    assert env.full_observation_spec["agent", "observation"].dtype == torch.float32
    act_spec = env.full_action_spec["agent", "action"]
    assert act_spec.shape == (N, act_dim) and act_spec.dtype == torch.float32
    np.testing.assert_array_equal(act_spec.space.low[0].numpy(), raw.action_space("agent_0").low)
    np.testing.assert_array_equal(act_spec.space.high[0].numpy(),
                                  raw.action_space("agent_0").high)
    assert env.full_reward_spec["agent", "reward"].shape == (N, 1)
    check_env_specs(env, seed=0)


@pytest.mark.parametrize("name", NAMES)
def test_rollout_shapes_and_replay_match_the_pettingzoo_env(name):
    env = _wrapped(name, max_cycles=50)
    obs_dim = env.full_observation_spec["agent", "observation"].shape[-1]
    act_dim = env.full_action_spec["agent", "action"].shape[-1]
    td = env.rollout(STEPS, policy=LinearTanhPolicy(obs_dim, act_dim),
                     tensordict=env.reset(seed=7), auto_reset=False)

    assert td.batch_size == torch.Size([STEPS])
    assert td["agent", "observation"].shape == (STEPS, N, obs_dim)
    assert td["agent", "action"].shape == (STEPS, N, act_dim)
    assert td["next", "agent", "observation"].shape == (STEPS, N, obs_dim)
    assert td["next", "agent", "reward"].shape == (STEPS, N, 1)
    assert td["next", "agent", "done"].shape == (STEPS, N, 1)
    assert td["next", "done"].shape == (STEPS, 1)
    assert not td["next", "done"].any()
    for key in (("next", "agent", "observation"), ("next", "agent", "reward")):
        assert torch.isfinite(td[key]).all()
    # the next observation of step t is the observation of step t + 1
    torch.testing.assert_close(td["next", "agent", "observation"][:-1],
                               td["agent", "observation"][1:], rtol=0, atol=0)

    raw = swarm_marl.parallel_env(name, n_agents=N, max_cycles=50)
    agents = raw.possible_agents
    obs, _ = raw.reset(seed=7)
    np.testing.assert_array_equal(td["agent", "observation"][0].numpy(),
                                  np.stack([obs[a] for a in agents]))
    for t in range(STEPS):
        act = td["agent", "action"][t].numpy()
        obs, rew, *_ = raw.step({a: act[i] for i, a in enumerate(agents)})
        np.testing.assert_array_equal(td["next", "agent", "observation"][t].numpy(),
                                      np.stack([obs[a] for a in agents]))
        np.testing.assert_allclose(td["next", "agent", "reward"][t, :, 0].numpy(),
                                   np.array([rew[a] for a in agents], np.float32), rtol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_truncation_at_max_cycles_ends_the_rollout(name):
    env = _wrapped(name, max_cycles=4)
    td = env.rollout(STEPS, tensordict=env.reset(seed=1), auto_reset=False,
                     break_when_any_done=True)
    assert td.batch_size == torch.Size([4])
    truncated = td["next", "truncated"][:, 0].tolist()
    assert truncated == [False, False, False, True]
    assert td["next", "agent", "truncated"][-1].all()
    assert not td["next", "terminated"].any()


def test_global_state_is_positions_then_velocities():
    raw = swarm_marl.parallel_env("aggregation", n_agents=N)
    env = PettingZooWrapper(raw, seed=0, return_state=True)
    td = env.rollout(3, tensordict=env.reset(seed=2), auto_reset=False)
    dim = raw.params.dim
    assert td["next", "state"].shape == (3, 2 * N * dim)
    np.testing.assert_allclose(td["next", "state"][-1].numpy(),
                               np.concatenate([raw.positions.ravel(), raw.velocities.ravel()]),
                               rtol=1e-6)


def test_serial_env_batches_swarms():
    env = SerialEnv(2, lambda: _wrapped("aggregation", max_cycles=50))
    env.set_seed(3)
    td = env.rollout(5)
    assert td.batch_size == torch.Size([2, 5])
    assert td["next", "agent", "observation"].shape[:3] == (2, 5, N)
    # two differently seeded swarms start differently
    assert not torch.equal(td["agent", "observation"][0, 0], td["agent", "observation"][1, 0])
    env.close()
