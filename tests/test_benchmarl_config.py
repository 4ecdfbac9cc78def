"""The card's BenchMARL configuration (train.benchmark.benchmarl_runner; docs/tuning.md): MASAC's
entropy weight, target entropy and target-network update as the built experiment holds them."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("benchmarl")

from train.benchmark import benchmarl_runner as br  # noqa: E402
from train.benchmark.config import (  # noqa: E402
    MASAC_DEFAULTS,
    Args,
    _fingerprints,
    _resolve,
    _train_kwargs,
)

ALPHA, TAU = MASAC_DEFAULTS["sac_alpha_init"], MASAC_DEFAULTS["sac_tau"]


def _quick(**kw) -> Args:
    return _resolve(Args(quick=True, **kw))


@pytest.mark.parametrize("scenario", ["aggregation", "rendezvous"])
def test_masac_loss_has_the_card_alpha_and_auto_target_entropy(tmp_path, scenario):
    """The card's MASAC starts at BenchMARL's α = 1 and tunes α towards minus the action size
    of one robot; its target Q-nets follow at BenchMARL's τ = 0.005."""
    args = _quick()
    kw = _train_kwargs(args, scenario)
    with br._silent():
        exp = br._experiment("masac", "mlp", scenario, kw, 0, args, tmp_path, 1, policy_only=True)
    assert exp.algorithm_config.alpha_init == ALPHA
    assert exp.algorithm_config.target_entropy == "auto"
    assert not exp.algorithm_config.fixed_alpha
    loss = exp.losses["agents"]
    assert math.isclose(float(loss.log_alpha.detach().exp()), ALPHA, rel_tol=1e-6)
    action_size = exp.action_spec["agents", "action"].shape[-1]
    assert float(loss.target_entropy) == -action_size
    assert exp.config.polyak_tau == TAU
    # the target nets' update of the soft-Q loss is the one the experiment applies
    assert math.isclose(exp.target_updaters["agents"].eps, 1 - TAU)


def test_masac_alpha_and_tau_follow_args_when_args_has_the_fields(tmp_path):
    """``--sac-alpha-init`` and ``--sac-tau`` reach the loss and the target-net updater; MASAC
    only: a PPO cell keeps BenchMARL's Polyak weight."""
    args = _quick(sac_alpha_init=0.2, sac_tau=0.05)
    kw = _train_kwargs(args, "aggregation")
    for sub in ("sac", "ppo"):
        (tmp_path / sub).mkdir()
    with br._silent():
        exp = br._experiment("masac", "mlp", "aggregation", kw, 0, args, tmp_path / "sac", 1,
                             policy_only=True)
        ppo = br._experiment("mappo", "mlp", "aggregation", kw, 0, args, tmp_path / "ppo", 1,
                             policy_only=True)
    assert math.isclose(float(exp.losses["agents"].log_alpha.detach().exp()), 0.2,
                        rel_tol=1e-6)
    assert math.isclose(exp.target_updaters["agents"].eps, 1 - 0.05)
    assert ppo.config.polyak_tau == 0.005  # BenchMARL's, untouched


@pytest.mark.parametrize("share", [True, False])
def test_masac_critic_sharing_follows_args(tmp_path, share):
    """``--no-sac-share-param-critic`` gives every robot its own centralised Q-nets (the
    parameters gain a robot dimension after the ensemble's); default: BenchMARL's one shared."""
    args = _quick(sac_share_param_critic=share)
    with br._silent():
        exp = br._experiment("masac", "mlp", "aggregation", _train_kwargs(args, "aggregation"),
                             0, args, tmp_path, 1, policy_only=True)
    assert exp.algorithm.share_param_critic is share
    weight = next(v for k, v in exp.losses["agents"].qvalue_network_params.flatten_keys(
        ".").items() if k.endswith("weight"))
    n = args.n_agents
    assert weight.shape[:2] == ((2, 64) if share else (2, n))  # 2 Q-nets of 64-64 cells
    assert weight.shape[-1] == n * (exp.observation_spec["agents", "observation"].shape[-1] + 2)


def test_masac_fingerprint_records_alpha_and_tau_only_off_their_defaults():
    """Runs trained before the options existed keep their fingerprints (BenchMARL's values);
    a changed α or τ retrains MASAC runs, and nothing else."""
    job = {"scenario": "aggregation", "algorithm": "masac", "model": "mlp", "seed": 0,
           "task_kwargs": {}}
    base, _ = _fingerprints(Args(), job)
    assert "sac_alpha_init" not in base and "sac_tau" not in base
    changed, _ = _fingerprints(Args(sac_alpha_init=0.1, sac_tau=0.05), job)
    assert changed == {**base, "sac_alpha_init": 0.1, "sac_tau": 0.05}
    assert _fingerprints(Args(sac_share_param_critic=False), job)[0] == {
        **base, "sac_share_param_critic": False}
    ppo, _ = _fingerprints(Args(sac_alpha_init=0.1), {**job, "algorithm": "mappo"})
    assert ppo == _fingerprints(Args(), {**job, "algorithm": "mappo"})[0]


def test_gnn_layer_is_in_a_gnn_runs_fingerprint_only_off_gatv2_and_builds_that_layer(tmp_path):
    """The GNN runs trained before --gnn-layer (GATv2) keep their fingerprints; another layer,
    the default included, retrains the GNN runs and no MLP run, and the experiment's policy
    holds that layer."""
    job = {"scenario": "aggregation", "algorithm": "ippo", "model": "gnn", "seed": 0,
           "task_kwargs": {}}
    base, _ = _fingerprints(Args(gnn_layer="gatv2"), job)
    assert "gnn_layer" not in base
    assert Args().gnn_layer == "transformer"
    assert _fingerprints(Args(), job)[0] == {**base, "gnn_layer": "transformer"}
    mlp = {**job, "model": "mlp"}
    assert _fingerprints(Args(gnn_layer="gatv2"), mlp)[0] == _fingerprints(Args(), mlp)[0]
    with pytest.raises(ValueError, match="--gnn-layer must be one of gatv2, graphconv"):
        _resolve(Args(models="gnn", gnn_layer="gat"))
    assert _resolve(Args(models="mlp", gnn_layer="gat")).gnn_layer == "gat"  # not read
    args = _quick()
    exp = br._experiment("ippo", "gnn", "aggregation", _train_kwargs(args, "aggregation"), 0,
                         args, tmp_path, 100, policy_only=True)
    layers = {type(m).__name__ for m in exp.policy.modules()}
    assert "TransformerConv" in layers and "GATv2Conv" not in layers
