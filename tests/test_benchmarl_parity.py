"""MAPPO/IPPO's SB3 details as card options (train.benchmarl_ppo; docs/tuning.md, fourth pass):
``--ppo-orthogonal-init``, ``--ppo-state-independent-std`` and ``--adam-eps`` reach the built
experiment's policy, critic and optimizers, and its fingerprint; off, BenchMARL's build. They
are the card's defaults since issue 22's fair configuration (the v0 card ran them off)."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("benchmarl")

from tensordict import TensorDict  # noqa: E402

from train.benchmark import benchmarl_runner as br  # noqa: E402
from train.benchmark.config import (  # noqa: E402
    PPO_DEFAULTS,
    Args,
    _fingerprints,
    _resolve,
    _train_kwargs,
)
from train.benchmarl_ppo import CRITIC_OUTPUT_GAIN, HIDDEN_GAIN, POLICY_OUTPUT_GAIN  # noqa: E402

SB3 = dict(ppo_orthogonal_init=True, ppo_state_independent_std=True, adam_eps=1e-5)
#: the same options at BenchMARL's values (the v0 card's)
OFF = dict(ppo_orthogonal_init=False, ppo_state_independent_std=False, adam_eps=1e-6)


def _build(tmp_path, algorithm="mappo", model="mlp", **kw):
    args = _resolve(Args(quick=True, ppo_tanh_normal=False, **kw))
    with br._silent():
        return br._experiment(algorithm, model, "aggregation", _train_kwargs(args, "aggregation"),
                              0, args, tmp_path, 1, policy_only=True)


def _weights(params) -> list:
    """The weight matrices of a loss's parameter TensorDict, input to output."""
    flat = params.flatten_keys(".")
    names = sorted((k for k in flat.keys() if k.endswith("weight")),
                   key=lambda k: int(k.split(".")[-2]))
    return [flat[k].detach() for k in names]


def _singular_values_at(w, gain) -> bool:
    s = torch.linalg.svdvals(w.reshape(-1, *w.shape[-2:]))
    return bool(torch.allclose(s, torch.full_like(s, gain), rtol=1e-4, atol=1e-5))


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_orthogonal_init_puts_every_singular_value_at_its_gain(tmp_path, algorithm):
    """SB3's init: hidden layers √2, the policy's output 0.01, the critic's 1, biases 0, in the
    parameters the loss trains (and the collection policy acts with); not without the option."""
    loss = _build(tmp_path, algorithm, ppo_orthogonal_init=True).losses["agents"]
    for params, out_gain in ((loss.actor_network_params, POLICY_OUTPUT_GAIN),
                             (loss.critic_network_params, CRITIC_OUTPUT_GAIN)):
        ws = _weights(params)
        assert len(ws) == 3  # --mlp-cells 64,64
        gains = [HIDDEN_GAIN] * (len(ws) - 1) + [out_gain]
        assert all(_singular_values_at(w, g) for w, g in zip(ws, gains))
        biases = [v for k, v in params.flatten_keys(".").items() if k.endswith("bias")]
        assert all(float(b.detach().abs().max()) == 0 for b in biases)
    (tmp_path / "off").mkdir()
    off = _build(tmp_path / "off", algorithm, ppo_orthogonal_init=False).losses["agents"]
    ws = _weights(off.actor_network_params)
    assert not any(_singular_values_at(w, g) for w, g in
                   zip(ws, [HIDDEN_GAIN, HIDDEN_GAIN, POLICY_OUTPUT_GAIN]))


def test_state_independent_std_is_a_trained_parameter_and_sets_the_scale(tmp_path):
    """One log-std per action entry, at 0, in the actor's optimizer; the policy's scale is
    exp(log_std) whatever the observation; without the option there is no such parameter."""
    exp = _build(tmp_path, ppo_state_independent_std=True)
    named = dict(exp.policy.named_parameters())
    log_std = [p for k, p in named.items() if k.endswith("log_std")]
    assert len(log_std) == 1 and torch.equal(log_std[0].detach(), torch.zeros(2))
    actor_opt = exp.optimizers["agents"]["loss_objective"]
    in_opt = [p for g in actor_opt.param_groups for p in g["params"]]
    loss_log_std = exp.losses["agents"].actor_network_params.flatten_keys(".")
    key = [k for k in loss_log_std.keys() if k.endswith("log_std")]
    assert len(key) == 1 and any(p is loss_log_std[key[0]] for p in in_opt)
    assert sum(p.numel() for p in in_opt) == sum(
        v.numel() for v in loss_log_std.values())
    n, size = exp.observation_spec["agents", "observation"].shape[-2:]
    obs = TensorDict({"agents": TensorDict({"observation": torch.randn(5, n, size)}, [5, n])}, [5])
    assert torch.equal(exp.policy(obs)["agents", "scale"], torch.ones(5, n, 2))
    (tmp_path / "off").mkdir()
    off = _build(tmp_path / "off", ppo_state_independent_std=False)
    assert not [k for k, _ in off.policy.named_parameters() if k.endswith("log_std")]


@pytest.mark.parametrize("eps", [1e-6, None])
def test_adam_eps_reaches_both_optimizers(tmp_path, eps):
    """--adam-eps is the ε of the actor's and the critic's Adam; default SB3's 1e-5
    (BenchMARL's 1e-6)."""
    assert Args().adam_eps == 1e-5 and PPO_DEFAULTS["adam_eps"] == 1e-6
    exp = _build(tmp_path, **({} if eps is None else {"adam_eps": eps}))
    opts = exp.optimizers["agents"]
    assert set(opts) == {"loss_objective", "loss_critic"}
    want = Args().adam_eps if eps is None else eps
    assert all(math.isclose(g["eps"], want) for o in opts.values() for g in o.param_groups)


def test_adam_eps_must_be_positive():
    for bad in (0.0, -1e-5, float("nan")):
        with pytest.raises(ValueError, match="--adam-eps"):
            _resolve(Args(adam_eps=bad))


def test_fingerprint_records_the_options_only_off_their_defaults():
    """Runs trained before the options keep their fingerprints; a MAPPO/IPPO run with any of
    them is trained again (the card's defaults record all three); the other cells do not
    change."""
    job = {"scenario": "aggregation", "algorithm": "mappo", "model": "mlp", "seed": 0,
           "task_kwargs": {}}
    base, _ = _fingerprints(Args(**OFF), job)
    assert not set(SB3) & set(base)
    for k, v in SB3.items():
        changed, _ = _fingerprints(Args(**{**OFF, k: v}), job)
        assert changed == {**base, k: v}
    assert _fingerprints(Args(), job)[0] == {**base, **SB3}
    for algo in ("masac", "sb3_ppo"):
        other = {**job, "algorithm": algo}
        assert _fingerprints(Args(**SB3), other) == _fingerprints(Args(**OFF), other)


def test_options_build_the_policy_the_evaluation_loads(tmp_path):
    """A trained state_dict with the log-std loads into the policy BenchmarlPolicy rebuilds."""
    args = _resolve(Args(quick=True, ppo_tanh_normal=False, **SB3))
    exp = _build(tmp_path, **SB3)
    policy = br.BenchmarlPolicy("mappo/mlp", "mappo", "mlp", "aggregation",
                                _train_kwargs(args, "aggregation"), exp.policy.state_dict(), args)
    module = policy.module(args.n_agents)
    assert any(k.endswith("log_std") for k in module.state_dict())


@pytest.mark.parametrize("algorithm, model", [("mappo", "mlp"), ("ippo", "mlp"), ("mappo", "gnn")])
def test_process_batch_keeps_the_loss_entries_and_their_values(tmp_path, algorithm, model):
    """The buffer gets only what the PPO loss reads, with BenchMARL's values (GAE included);
    the GNN's positions too, which only its inner model names."""
    from benchmarl.algorithms import ippo as _ippo
    from benchmarl.algorithms import mappo as _mappo

    from train.benchmarl_ppo import loss_keys

    exp = _build(tmp_path, algorithm, model)
    batch = next(iter(exp.collector)).exclude(*exp._get_excluded_keys("agents"))
    ours = exp.algorithm.process_batch("agents", batch.clone())
    base = {"mappo": _mappo.Mappo, "ippo": _ippo.Ippo}[algorithm]
    theirs = base.process_batch(exp.algorithm, "agents", batch.clone())
    keys = loss_keys(exp.losses["agents"], theirs)
    assert set(ours.keys(True, True)) == set(keys) and len(keys) < len(list(theirs.keys(True, True)))
    assert all(torch.equal(ours[k], theirs[k]) for k in keys)
    if model == "gnn":
        assert any(isinstance(k, tuple) and k[-1] == "pos" for k in keys), keys
        # the loss runs on what the buffer keeps
        exp.losses["agents"](ours[:8])
    exp.collector.shutdown()


def test_adam_takes_its_multi_tensor_step(tmp_path):
    exp = _build(tmp_path)
    assert all(g["foreach"] for o in exp.optimizers["agents"].values() for g in o.param_groups)


def test_an_sb3_runs_fingerprint_ignores_benchmarls_ppo_options():
    """SB3 PPO reads none of BenchMARL's PPO options (λ, clip, squashing, minibatch...): a
    card that changes them keeps its SB3 runs; SB3's own options do retrain them."""
    job = {"scenario": "aggregation", "algorithm": "sb3_ppo", "model": "mlp", "seed": 0,
           "task_kwargs": {}}
    base, _ = _fingerprints(Args(), job)
    other = Args(ppo_lambda=0.5, ppo_clip_grad=9.0, ppo_tanh_normal=True,
                 ppo_normalize_advantage=False, ppo_minibatch=7, ppo_epochs=3, **OFF)
    assert _fingerprints(other, job)[0] == base
    assert not {"ppo_lambda", "ppo_clip_grad", "ppo_tanh_normal", "ppo_minibatch"} & set(base)
    assert _fingerprints(Args(sb3_batch_size=128), job)[0] != base
    assert _fingerprints(Args(lr=1e-3), job)[0] != base
