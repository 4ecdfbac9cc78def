"""The native TorchRL env (:func:`swarm_marl.torchrl_env`): VmasEnv's layout over the engine.

Checked on every scenario: TorchRL's ``check_env_specs``, the group map and key shapes, that a
rollout is exactly the engine's trajectory for the same seed and actions, partial resets via
``"_reset"``, seeding, per-agent done flags with failures and truncation, the GNN keys
(positions and velocities outside the observation), memory sharing on the CPU, and a collector.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")
from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_marl  # noqa: E402
from swarm_marl.envs.batched import BatchedSwarmEnv  # noqa: E402

NAMES = swarm_marl.scenario_names()
B, N = 3, 4


class TanhPolicy:
    """Deterministic ``a = tanh(o W)`` per agent (W from a seeded generator)."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int = 0) -> None:
        w = np.random.default_rng(seed).normal(0.0, 0.5, (obs_dim, act_dim))
        self.w = torch.as_tensor(w, dtype=torch.float32)

    def __call__(self, td):
        td.set(("agents", "action"), torch.tanh(td.get(("agents", "observation")) @ self.w))
        return td


def _env(name, **kw):
    kw.setdefault("n_agents", N)
    kw.setdefault("max_cycles", 6)
    return swarm_marl.torchrl_env(name, num_swarms=kw.pop("num_swarms", B),
                                  seed=kw.pop("seed", 0), **kw)


@pytest.mark.parametrize("name", NAMES)
def test_specs_layout_like_vmas_and_check_env_specs(name):
    env = _env(name)
    eng = BatchedSwarmEnv(name, num_swarms=B, n_agents=N)
    d, a = eng.obs_dim, eng.action_size
    assert env.batch_size == torch.Size([B])
    assert env.group_map == {"agents": [f"agent_{i}" for i in range(N)]}
    obs = env.full_observation_spec
    assert obs["agents", "observation"].shape == (B, N, d)
    assert obs["agents", "observation"].dtype == torch.float32
    assert obs["agents", "pos"].shape == (B, N, 2) and obs["agents", "vel"].shape == (B, N, 2)
    assert env.full_action_spec["agents", "action"].shape == (B, N, a)
    np.testing.assert_array_equal(env.full_action_spec["agents", "action"].space.low[0, 0],
                                  eng.action_space.low)
    assert env.full_reward_spec["agents", "reward"].shape == (B, N, 1)
    done = env.full_done_spec
    for key in ("done", "terminated", "truncated"):
        assert done[key].shape == (B, 1) and done[key].dtype == torch.bool
    for key in ("done", "terminated"):
        assert done["agents", key].shape == (B, N, 1)
    eng.reset(seed=0)
    terms = set(eng.step(np.zeros((B, N, a))).terms)
    assert set(obs["agents", "info"].keys()) == terms
    check_env_specs(env, seed=0)


@pytest.mark.parametrize("name", NAMES)
def test_rollout_is_the_engine_trajectory(name):
    T = 9  # crosses one truncation at max_cycles = 6 and its partial auto-reset
    env = _env(name, seed=5, swarm_metrics=True)
    pol = TanhPolicy(env.full_observation_spec["agents", "observation"].shape[-1],
                     env.full_action_spec["agents", "action"].shape[-1])
    td = env.rollout(T, policy=pol, break_when_any_done=False)
    eng = BatchedSwarmEnv(name, num_swarms=B, seed=5, n_agents=N, max_cycles=6, autoreset=True)
    obs, _ = eng.reset()
    for t in range(T):
        np.testing.assert_array_equal(td["agents", "observation"][:, t].numpy(), obs)
        act = td["agents", "action"][:, t].numpy()
        np.testing.assert_allclose(act, np.tanh(obs @ pol.w.numpy()), atol=1e-5)
        out = eng.step(act)
        nxt = td["next"]
        np.testing.assert_array_equal(nxt["agents", "observation"][:, t].numpy(), out.final_obs)
        np.testing.assert_allclose(nxt["agents", "reward"][:, t, :, 0].numpy(),
                                   out.reward.astype(np.float32))
        np.testing.assert_array_equal(nxt["done"][:, t, 0].numpy(), out.done)
        for term, v in out.terms.items():
            np.testing.assert_allclose(nxt["agents", "info", term][:, t, :, 0].numpy(),
                                       v.astype(np.float32))
        for m, v in out.metrics.items():
            np.testing.assert_allclose(nxt["info", m][:, t, 0].numpy(), np.float32(v))
        obs = out.obs
    assert td["next", "truncated"][:, 5].all() and not td["next", "done"][:, :5].any()


def test_positions_and_velocities_are_the_state_and_not_in_the_observation():
    env = _env("aggregation")
    td = env.reset()
    st = env.engine.state
    np.testing.assert_array_equal(td["agents", "pos"].numpy(), st.pos.astype(np.float32))
    td = env.rand_step(td)
    np.testing.assert_array_equal(td["next", "agents", "vel"].numpy(),
                                  env.engine.state.vel.astype(np.float32))
    assert td["agents", "observation"].shape[-1] == env.observation_layout.size
    assert "velocity" in env.observation_layout.slices and "pos" not in env.observation_layout.slices


def test_partial_reset_resets_only_the_masked_swarms():
    env = _env("aggregation", num_swarms=4, max_cycles=50)
    env.reset()
    for _ in range(3):
        env.rand_step()
    before = env.engine.state.copy()
    mask = torch.tensor([[True], [False], [True], [False]])
    td = env.reset(TensorDict({"_reset": mask}, batch_size=[4]))
    after = env.engine.state
    np.testing.assert_array_equal(after.t, [0, 3, 0, 3])
    np.testing.assert_array_equal(after.pos[[1, 3]], before.pos[[1, 3]])
    assert not np.allclose(after.pos[[0, 2]], before.pos[[0, 2]])
    assert not td["done"].any()
    # TorchRL keeps the caller's entries for the swarms not reset; the reset ones are new
    np.testing.assert_array_equal(td["agents", "observation"][[0, 2]].numpy(),
                                  env.engine.obs[[0, 2]])


def test_set_seed_reproduces_rollouts_and_different_seeds_differ():
    def run(seed):
        env = _env("obstacles", seed=None)
        env.set_seed(seed)
        torch.manual_seed(0)  # rand_action draws from torch's global generator
        return env.rollout(8, break_when_any_done=False)

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a["next", "agents", "observation"], b["next", "agents", "observation"])
    assert not torch.equal(a["agents", "observation"][:, 0], c["agents", "observation"][:, 0])


def test_failures_and_truncation_set_per_agent_flags():
    env = _env("aggregation", num_swarms=2, max_cycles=5, faults={"failure_times": [2, -1, -1, -1]})
    td = env.rollout(5, break_when_any_done=False)
    done = td["next", "agents", "done"][..., 0]
    term = td["next", "agents", "terminated"][..., 0]
    # agent 0 fails at step 2 and stays done (terminated) until the swarm ends
    assert not done[:, :1, 0].any() and done[:, 2:, 0].all() and term[:, 2:, 0].all()
    assert not term[:, :, 1:].any()
    rew = td["next", "agents", "reward"][..., 0]
    assert (rew[:, 3:, 0] == 0).all()
    # the swarm ends at max_cycles: truncated, every agent done
    assert td["next", "truncated"][:, 4].all() and not td["next", "terminated"].any()
    assert done[:, 4].all()


def test_cpu_outputs_share_memory_with_the_engine():
    env = _env("aggregation")
    td = env.rand_step(env.reset())
    assert np.shares_memory(td["next", "agents", "observation"].numpy(), env.engine.obs)


def test_metrics_and_lambda2_on_request_only():
    env = _env("aggregation")
    td = env.rand_step(env.reset())
    assert "info" not in td["next"].keys()  # no swarm metric computed by default
    assert "lambda2" not in env.engine.last.metrics  # ... but there on request
    assert env.engine.last.metrics["radius_max"].shape == (B,)
    lam = env.lambda2()
    assert lam.shape == (B,) and (lam >= 0).all()
    with_metrics = _env("aggregation", swarm_metrics=True)
    td = with_metrics.rand_step(with_metrics.reset())
    assert "radius_max" in td["next", "info"].keys() and "lambda2" not in td["next", "info"].keys()


def test_bad_actions_follow_the_shared_rules():
    env = _env("aggregation", out_of_bounds="error")
    td = env.reset()
    td.set(("agents", "action"), torch.full((B, N, 2), 2.0))
    with pytest.raises(ValueError, match="action space"):
        env.step(td)
    td.set(("agents", "action"), torch.full((B, N, 2), float("nan")))
    with pytest.raises(ValueError, match="finite"):
        env.step(td)


def test_collector_gathers_frames():
    from torchrl.collectors import SyncDataCollector

    env = _env("path_following", max_cycles=10)
    col = SyncDataCollector(env, policy=None, frames_per_batch=B * 20, total_frames=B * 40)
    batches = list(col)
    col.shutdown()
    assert len(batches) == 2
    assert batches[0]["next", "agents", "reward"].shape == (B, 20, N, 1)
    assert torch.isfinite(batches[0]["next", "agents", "observation"]).all()
