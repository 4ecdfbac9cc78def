"""BenchMARL tasks (``swarm_marl.envs.benchmarl_tasks``): the task contract, the GNN's
visibility graph, and MAPPO / IPPO / MASAC training on every scenario with a tiny budget."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("benchmarl")
torch = pytest.importorskip("torch")

from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import MlpConfig  # noqa: E402

import swarm_marl  # noqa: E402
from swarm_marl.envs.benchmarl_tasks import GNN_LAYERS, SwarmTask, gnn_config, radius_edges  # noqa: E402
from swarm_marl.scenarios import get_scenario  # noqa: E402
from swarm_marl.scenarios.rendezvous import LEARNER_MESSAGE_BOUND  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning",
                                        "ignore::UserWarning")
ALGOS = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}


def _config(tmp_path) -> ExperimentConfig:
    cfg = ExperimentConfig.get_from_yaml()
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json = [], False, False, False
    cfg.max_n_frames = 120
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = 120
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = 4
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 1, 60
    cfg.off_policy_n_optimizer_steps, cfg.off_policy_train_batch_size = 2, 32
    cfg.checkpoint_at_end, cfg.save_folder = False, str(tmp_path)
    return cfg


def test_every_scenario_is_a_task_with_its_parameters_as_config():
    assert {t.name.lower() for t in SwarmTask} == set(swarm_marl.scenario_names())
    task = SwarmTask.OBSTACLES.get_task({"n_agents": 5, "max_cycles": 30})
    assert task.config == {"n_agents": 5, "max_cycles": 30}
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == torch.Size([3]) and env.n_agents == 5
    assert task.max_steps(env) == 30
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(5)]}
    # the policy sees only the local observation (no absolute positions, no infos)
    assert set(task.observation_spec(env)["agents"].keys()) == {"observation"}
    assert set(task.info_spec(env)["agents", "info"].keys()) == set(
        env.full_observation_spec["agents", "info"].keys())
    assert task.action_spec(env)["agents", "action"].shape == (5, 2)
    assert SwarmTask.AGGREGATION.get_task().config == {}
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_rendezvous_task_bounds_messages_for_squashed_policies(tmp_path):
    # BenchMARL's tanh-Gaussians fill the action bounds: the task default keeps messages at ±10
    task = SwarmTask.RENDEZVOUS.get_task({"n_agents": 4})
    assert task.config == {"message_bound": LEARNER_MESSAGE_BOUND, "n_agents": 4}
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    spec = task.action_spec(env)["agents", "action"]
    np.testing.assert_array_equal(spec.space.high[..., 2:], LEARNER_MESSAGE_BOUND)
    np.testing.assert_array_equal(spec.space.high[..., :2], 1.0)
    assert SwarmTask.RENDEZVOUS.get_from_yaml().config == {"message_bound": LEARNER_MESSAGE_BOUND}
    # the user's value wins, from a dict or a YAML file
    assert SwarmTask.RENDEZVOUS.get_task({"message_bound": 1e6}).config == {"message_bound": 1e6}
    path = tmp_path / "task.yaml"
    path.write_text("message_bound: 50.0\nn_agents: 3\n")
    assert SwarmTask.RENDEZVOUS.get_from_yaml(str(path)).config == {"message_bound": 50.0,
                                                                     "n_agents": 3}
    # only rendezvous sets learner parameters
    assert {name: dict(get_scenario(name).LEARNER_PARAMS) for name in swarm_marl.scenario_names()
            if get_scenario(name).LEARNER_PARAMS} == {
        "rendezvous": {"message_bound": LEARNER_MESSAGE_BOUND}}


def test_radius_edges_is_the_visibility_graph():
    rng = np.random.default_rng(0)
    g, n, r = 5, 7, 1.3
    pos = torch.as_tensor(rng.uniform(-2, 2, (g * n, 2)))
    batch = torch.repeat_interleave(torch.arange(g), n)
    got = set(map(tuple, radius_edges(pos, batch, r).T.tolist()))
    want = {(k * n + j, k * n + i) for k in range(g) for i in range(n) for j in range(n)
            if i != j and np.linalg.norm(pos[k * n + i] - pos[k * n + j]) <= r}
    assert got == want


@pytest.mark.parametrize("algo", sorted(ALGOS))
@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_algorithm_trains_on_every_scenario(name, algo, tmp_path):
    task = SwarmTask[name.upper()].get_task({"n_agents": 3, "max_cycles": 15})
    exp = Experiment(task=task, algorithm_config=ALGOS[algo].get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                     config=_config(tmp_path))
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.total_frames >= 120
    after = list(exp.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before))  # the policy learned
    assert all(torch.isfinite(p).all() for p in after)


@pytest.mark.parametrize("layer", GNN_LAYERS)
def test_gnn_policy_trains_on_the_visibility_graph(layer, tmp_path):
    task = SwarmTask.AGGREGATION.get_task({"n_agents": 4, "max_cycles": 15})
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=gnn_config(3.0, layer=layer),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                     config=_config(tmp_path))
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.total_frames >= 120
    after = list(exp.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before))
    assert all(torch.isfinite(p).all() for p in after)


@pytest.mark.parametrize("layer", GNN_LAYERS)
def test_a_gnn_robot_hears_the_robots_it_sees_and_no_other(layer, tmp_path):
    """Every layer of gnn_config is local: robot 0's action distribution changes with the
    observation of a robot inside the visibility radius and not with one outside it."""
    task = SwarmTask.AGGREGATION.get_task({"n_agents": 4, "max_cycles": 15})
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=gnn_config(3.0, layer=layer),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                     config=_config(tmp_path))
    td = exp.test_env.reset()
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [50.0, 50.0]])
    td["agents", "pos"] = pos.expand_as(td["agents", "pos"]).clone()

    def loc(td):
        with torch.no_grad():
            return exp.policy(td.clone())["agents", "loc"]

    base = loc(td)
    for robot, heard in ((1, True), (3, False)):
        other = td.clone()
        other["agents", "observation"][..., robot, :] += 1.0
        out = loc(other)
        assert not torch.equal(out[..., robot, :], base[..., robot, :])
        assert torch.equal(out[..., 0, :], base[..., 0, :]) is not heard, (robot, layer)


def test_gnn_config_names_its_layers():
    assert gnn_config(3.0).gnn_class.__name__ == "TransformerConv"
    assert gnn_config(3.0, layer="gatv2").gnn_class.__name__ == "GATv2Conv"
    with pytest.raises(ValueError, match="layer must be one of gatv2, graphconv, transformer"):
        gnn_config(3.0, layer="gcn")


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
@pytest.mark.parametrize("normalize", [True, False])
def test_card_ppo_configs_set_the_loss_advantage_standardisation(algo, normalize, tmp_path):
    """train.benchmarl_ppo: BenchMARL's MAPPO/IPPO config with its values, plus a loss that
    standardises advantages when asked (BenchMARL 1.5 hard-codes False); it trains."""
    from train.benchmarl_ppo import from_benchmarl

    base = ALGOS[algo].get_from_yaml()
    cfg = from_benchmarl(base, normalize_advantage=normalize, lmbda=0.95)
    assert (cfg.normalize_advantage, cfg.lmbda, cfg.clip_epsilon) == (normalize, 0.95,
                                                                       base.clip_epsilon)
    assert cfg.associated_class().__name__.lower() == algo and cfg.on_policy()
    task = SwarmTask.AGGREGATION.get_task({"n_agents": 3, "max_cycles": 15})
    exp = Experiment(task=task, algorithm_config=cfg, model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                     config=_config(tmp_path))
    assert exp.losses["agents"].normalize_advantage is normalize
    exp.run()
    assert all(torch.isfinite(p).all() for p in exp.policy.parameters())


def test_card_ppo_configs_refuse_other_configs_and_unknown_fields():
    from train.benchmarl_ppo import from_benchmarl

    with pytest.raises(TypeError, match="MappoConfig or IppoConfig"):
        from_benchmarl(MasacConfig.get_from_yaml())
    with pytest.raises(TypeError, match="unknown"):
        from_benchmarl(MappoConfig.get_from_yaml(), normalise_advantage=True)
