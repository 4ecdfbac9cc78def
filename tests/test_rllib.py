"""RLlib client: ``ParallelPettingZooEnv`` over every scenario, and :mod:`train.rllib_ppo`.

The fast tests need no Ray instance: RLlib's wrapper resets and steps each scenario and hands
through exactly what the PettingZoo env returns; the config maps every agent to the one shared
module. The smoke test (``slow``) trains shared-policy PPO for two iterations on a local Ray
instance, resumes from the first iteration's checkpoint, and checks the checkpoint and the
per-iteration results.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

# a local Ray instance on the loopback interface only (Ray's default on Linux advertises the
# machine's network address, for other nodes to join); read once, when ray is imported
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
pytest.importorskip("ray.rllib")
from ray.rllib.env.env_context import EnvContext  # noqa: E402

import swarm_marl  # noqa: E402
from train import rllib_ppo  # noqa: E402

NAMES = swarm_marl.scenario_names()
N = 3


def _seeded_actions(env, rng: np.random.Generator, agents) -> dict:
    space = env.action_space[next(iter(agents))]
    return {a: rng.uniform(space.low, space.high).astype(np.float32) for a in agents}


@pytest.mark.parametrize("name", NAMES)
def test_wrapper_resets_and_steps_like_the_pettingzoo_env(name):
    cfg = EnvContext({"scenario": name, "n_agents": N, "max_cycles": 5, "agent_infos": True},
                     worker_index=1)
    env = rllib_ppo.make_env(cfg)
    raw = swarm_marl.parallel_env(name, n_agents=N, max_cycles=5)
    agents = raw.possible_agents
    assert sorted(env.possible_agents) == agents
    assert set(env.observation_space.spaces) == set(agents)
    assert env.action_space["agent_0"] == raw.action_space("agent_0")

    obs, infos = env.reset(seed=11)
    obs_raw, _ = raw.reset(seed=11)
    assert set(obs) == set(agents) and isinstance(infos, dict)
    for a in agents:
        assert env.observation_space[a].contains(obs[a])
        np.testing.assert_array_equal(obs[a], obs_raw[a])

    rng = np.random.default_rng(0)
    for t in range(5):
        act = _seeded_actions(env, rng, agents)
        obs, rew, term, trunc, infos = env.step(act)
        obs_raw, rew_raw, *_ = raw.step(act)
        for a in agents:
            np.testing.assert_array_equal(obs[a], obs_raw[a])
            assert rew[a] == rew_raw[a] and math.isfinite(rew[a])
        assert term["__all__"] is False
        assert trunc["__all__"] is (t == 4)
        assert set(infos["agent_0"]) >= {"reward_terms", "metrics"}


def test_config_shares_one_module_across_agents():
    args = rllib_ppo.Args(env_kwargs=json.dumps({"n_agents": N}), num_env_runners=1,
                          net_arch="32,16")
    config = rllib_ppo.build_config(args)
    assert set(config.policies) == {rllib_ppo.MODULE_ID}
    assert {config.policy_mapping_fn(f"agent_{i}", None) for i in range(10)} == {"shared"}
    assert config.env == rllib_ppo.ENV_NAME
    assert config.env_config == {"scenario": "aggregation", "n_agents": N}
    assert config.model_config["fcnet_hiddens"] == [32, 16]
    assert config.num_env_runners == 1 and config.seed == args.seed


@pytest.mark.parametrize("flag, value, match", [
    ("--iterations", "0", "iterations"), ("--num-env-runners", "-1", "num-env-runners"),
    ("--scenario", "nope", "scenario"), ("--train-batch-size", "0", "train-batch-size"),
    ("--env-kwargs", "[1]", "env-kwargs"), ("--env-kwargs", '{"n_agents": 0}', "n_agents")])
def test_bad_options_raise_before_ray_starts(flag, value, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        rllib_ppo.main([flag, value, "--runs-dir", str(tmp_path)])
    assert not list(tmp_path.iterdir())


def test_summary_never_holds_nan():
    rec = rllib_ppo.summarize({"training_iteration": 3, "env_runners": {
        "episode_return_mean": float("nan"), "agent_episode_returns_mean": {}}})
    assert rec["iteration"] == 3 and rec["episode_return_mean"] is None
    assert rec["agent_return_mean"] is None and rec["episodes"] == 0


@pytest.fixture
def local_ray():
    import ray

    ray.init(num_cpus=2, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_shared_policy_ppo_trains_checkpoints_and_resumes(local_ray, tmp_path):
    common = ["--env-kwargs", json.dumps({"n_agents": N, "max_cycles": 50}),
              "--num-env-runners", "1", "--train-batch-size", "200", "--minibatch-size", "64",
              "--num-epochs", "2", "--net-arch", "32,32", "--checkpoint-freq", "1",
              "--runs-dir", str(tmp_path), "--seed", "3", "--verbose", "0"]
    out = rllib_ppo.main(common + ["--iterations", "1"])
    run = Path(out["run_dir"])
    assert out["iterations"] == 1 and run.name.startswith("aggregation__rllib_ppo__3__")
    assert (Path(out["checkpoint"]) / "rllib_checkpoint.json").exists()
    first = run / "checkpoints" / "iter_000001"
    assert (first / "rllib_checkpoint.json").exists()

    # resume from the iteration-1 checkpoint: same run folder, one more iteration
    out = rllib_ppo.main(common + ["--iterations", "2", "--resume", str(first)])
    assert out["run_dir"] == str(run) and out["iterations"] == 2
    res = out["results"]
    assert [r["iteration"] for r in res] == [1, 2]
    assert [r["env_steps"] for r in res] == [200, 400]
    for r in res:
        # 200 env steps of 50-step episodes: 4 episodes end per iteration
        assert r["episodes"] == 4 and r["episode_len_mean"] == 50.0
        assert math.isfinite(r["episode_return_mean"])
        # RLlib's episode return sums the agents' returns
        assert r["episode_return_mean"] == pytest.approx(N * r["agent_return_mean"], rel=1e-9)
    assert json.loads((run / "results.json").read_text())["results"] == res
    config = json.loads((run / "config.json").read_text())
    assert config["start_iteration"] == 1 and config["resumed_from"] == str(first)
