"""The card's JAX cells, the no-communication ablation and the update-budget statement
(train.benchmark; issue 22).

One tiny card on ``rendezvous`` (the scenario with a message channel) with one JAX IPPO seed and
one BenchMARL MAPPO seed, on the --quick budget, in this process (about 1-2 min here, most of
it the JAX program's start and compilation)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl")
pytest.importorskip("jax")
pytest.importorskip("flax")
pytest.importorskip("optax")

import swarm_marl  # noqa: E402
from train import benchmark as bm  # noqa: E402
from train import jax_ppo  # noqa: E402
from train.benchmark import card as card_module  # noqa: E402
from train.benchmark import config  # noqa: E402
from train.evaluate import PolicySpec  # noqa: E402

SC = "rendezvous"
ARGV = ["--quick", "--jax-seeds", "1", "--scenarios", SC, "--algorithms", "jax_ippo,mappo",
        "--models", "mlp", "--seeds", "1", "--jobs", "1", "--quiet"]
JAX_RUN = f"{SC}__jax_ippo_mlp__0"


@pytest.fixture(scope="module")
def card(tmp_path_factory):
    out = tmp_path_factory.mktemp("card_cells")
    return out, bm.main([*ARGV, "--out", str(out)])


def _result(out: Path, name: str) -> dict:
    return json.loads((out / "runs" / name / "result.json").read_text())


def test_the_jax_cell_is_a_run_of_the_card(card):
    out, res = card
    assert res["counts"] == {"trained": 2, "evaluated": 0, "skipped": 0, "failed": 0}
    run = out / "runs" / JAX_RUN
    assert {"params.npz", "result.json", "trajectory.npz"} <= {p.name for p in run.iterdir()}
    r = _result(out, JAX_RUN)
    args = bm._resolve(bm.parse_args(bm.Args, ARGV))
    # the card's env (n_agents, horizon, max_neighbors, message_bound) and budget
    assert r["task_kwargs"] == bm._train_kwargs(args, SC)
    assert (r["label"], r["algorithm"], r["model"], r["seed"]) == ("jax_ippo/mlp", "jax_ippo",
                                                                   "mlp", 0)
    jf = config.jax_frames(args, SC)  # 5 x --frames on rendezvous (trained to a plateau)
    assert jf == 1000 and r["agent_steps"] == jf * args.n_agents and r["frames"] == jf
    assert r["train_fp"] == config.jax_fingerprint(args, SC, "jax_ippo", 0)
    md = (out / "card.md").read_text()
    assert f"the JAX cells {jf} (`--jax-frames`" in md  # the budget section states it
    assert r["update_budget"] == bm.update_budget(args, "jax_ippo", SC)
    # evaluated on the laws' seeded episodes
    data = json.loads((out / "card.json").read_text())
    n = str(args.n_agents)
    assert [e["seed"] for e in r["episodes"][n]] == list(range(1000, 1000 + args.eval_episodes))
    assert r["starts"][n] == data["analytic"][SC]["policies"]["random"]["starts"][n]
    assert {"jax_ippo/mlp", "mappo/mlp"} <= {rec["policy"] for rec in
                                            data["scenarios"][SC]["summary"]}
    assert "jax_ippo" in {r["algorithm"] for r in data["runs"]}


def test_a_rerun_skips_the_jax_cell_by_its_fingerprint(card, monkeypatch):
    out, _ = card
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/result.json")}

    def no_training(*a, **k):
        raise AssertionError("a finished JAX cell was trained again")

    monkeypatch.setattr(bm, "_train_jax", no_training)
    again = bm.main([*ARGV, "--out", str(out)])
    assert again["counts"] == {"trained": 0, "evaluated": 0, "skipped": 2, "failed": 0}
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # train.jax_ppo itself skips it too: its fingerprint is the one the card checks
    args = bm._resolve(bm.parse_args(bm.Args, ARGV))
    jax_argv = config.jax_argv(args, SC, "jax_ippo", [0], out / "runs")
    assert jax_ppo.main(jax_argv)[0]["written"] == _result(out, JAX_RUN)["written"]


def test_new_evaluation_settings_evaluate_the_jax_weights_again(card, tmp_path, monkeypatch):
    import shutil

    out, _ = card
    copy = tmp_path / "card"
    shutil.copytree(out, copy)
    monkeypatch.setattr(bm, "_train_jax", lambda *a, **k: pytest.fail("trained again"))
    res = bm.main([*ARGV, "--out", str(copy), "--eval-episodes", "3", "--algorithms",
                   "jax_ippo"])
    assert res["counts"] == {"trained": 0, "evaluated": 1, "skipped": 0, "failed": 0}
    r = _result(copy, JAX_RUN)
    assert len(r["episodes"]["4"]) == 3 and len(r["nocomm"]["episodes"]["4"]) == 3
    assert r["train_fp"] == _result(out, JAX_RUN)["train_fp"]


def test_every_learned_cell_has_its_nocomm_rows_on_rendezvous(card):
    out, _ = card
    results = [_result(out, JAX_RUN), _result(out, f"{SC}__mappo_mlp__0")]
    rows = bm.nocomm_results(results)
    assert sorted(r["label"] for r in rows) == ["jax_ippo/mlp+nocomm", "mappo/mlp+nocomm"]
    for r, row in zip(results, rows):
        assert row["label"] == r["label"] + bm.NOCOMM and row["seed"] == r["seed"]
        # the same seeded episodes and starts (no message is in flight at the start)
        assert row["starts"] == {"4": r["starts"]["4"]}
        assert [e["seed"] for e in row["episodes"]["4"]] == [e["seed"] for e in r["episodes"]["4"]]
        assert r["eval_fp"]["comm_ablation"] == bm.NOCOMM
    assert "jax_ippo/mlp+nocomm" in bm.cell_labels(bm._resolve(bm.parse_args(bm.Args, ARGV)))
    # a scenario without a message channel has none
    assert not bm.comm_ablation(bm.Args(), "aggregation") and bm.comm_ablation(bm.Args(), SC)
    assert not bm.comm_ablation(bm.Args(comm_ablation=False), SC)


class _Seen:
    """A policy that records the observations its inner policy is shown."""

    def __init__(self, inner) -> None:
        self.inner, self.label, self.seen = inner, inner.label, []

    def build(self, env, seed):
        act = self.inner.build(env, seed)

        def record(obs):
            self.seen.append(np.stack([obs[a] for a in sorted(obs)]))
            return act(obs)

        return record


def _episode(policy, kwargs: dict) -> tuple[np.ndarray, object]:
    env = swarm_marl.parallel_env(SC, **kwargs)
    obs, _ = env.reset(seed=1000)
    act = policy.build(env, 1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while env.agents:
            obs, *_ = env.step(act({a: obs[a] for a in env.agents}))
    lay = env.observation_layout
    env.close()
    return lay


def test_zeroing_the_sent_messages_empties_what_the_policy_reads(card):
    out, _ = card
    kwargs = _result(out, JAX_RUN)["task_kwargs"]
    talk = _Seen(PolicySpec(f"jax:{out / 'runs' / JAX_RUN}"))
    mute = _Seen(PolicySpec(f"jax:{out / 'runs' / JAX_RUN}"))
    lay = _episode(talk, kwargs)
    _episode(bm.NoComm(mute), kwargs)
    assert bm.NoComm(mute).label == mute.label + "+nocomm"
    msgs = lay.slices["messages"]
    talked, muted = np.stack(talk.seen), np.stack(mute.seen)
    assert talked.shape == muted.shape
    # the trained policy's messages reach its neighbours; muted, every slot holds 0
    assert np.abs(talked[1:, :, msgs]).max() > 1e-3
    assert not muted[:, :, msgs].any()
    # the first observation (no message sent yet) and the links are the same
    np.testing.assert_array_equal(talked[0], muted[0])
    for field in ("message_mask", "message_weights"):
        sl = lay.slices[field]
        np.testing.assert_array_equal(talked[1, :, sl], muted[1, :, sl])
    assert (talked[1:, :, lay.slices["message_mask"]] > 0).any()


def test_gradient_steps_per_frame_of_every_cell():
    args = bm.Args()
    ub = bm.update_budget
    # BenchMARL PPO: epochs x ceil(frames_per_batch / minibatch) per batch
    # the default: an update budget comparable to SB3 PPO's (0.2 against its 0.39, issue 22)
    assert ub(args, "mappo")["grad_steps_per_frame"] == 10 * 40 / 2000 == 0.2
    assert ub(args, "ippo")["frames_per_grad_step"] == 50
    assert ub(args, "ippo")["agent_steps_per_grad_step"] == 500
    assert ub(args, "mappo")["grad_steps"] == 65 * 400 == 26_000
    assert ub(args, "sb3_ppo")["grad_steps_per_frame"] == 10 * 80 / 2048
    assert ub(args, "mappo")["grad_steps_per_frame"] >= ub(args, "sb3_ppo")["grad_steps_per_frame"] / 2
    # the v0 card's (BenchMARL's) minibatch of 400 frames
    assert ub(bm.Args(ppo_minibatch=400), "mappo")["grad_steps_per_frame"] == 10 * 5 / 2000
    odd = bm.Args(ppo_minibatch=300, ppo_epochs=4, frames_per_batch=2000)
    assert ub(odd, "mappo")["grad_steps_per_update"] == 4 * 7
    assert ub(odd, "mappo")["grad_steps_per_frame"] == 28 / 2000
    assert ub(bm.Args(ppo_minibatch=5000), "ippo")["frames_per_grad_step"] == 2000
    # MASAC: sac_steps per batch of sac_batch frames
    assert ub(args, "masac")["grad_steps_per_frame"] == 70 / 2000
    assert ub(args, "masac")["frames_per_grad_step"] == 256
    assert ub(args, "masac")["grad_steps"] == 65 * 70
    # SB3: n_epochs x ceil(num_swarms n_steps n_agents / batch) per num_swarms n_steps frames
    sb3 = ub(args, "sb3_ppo")
    assert sb3["grad_steps_per_frame"] == 10 * (16 * 128 * 10 / 256) / (16 * 128) == 0.390625
    assert sb3["agent_steps_per_grad_step"] == 256 and sb3["epochs"] == 10
    assert ub(bm.Args(sb3_batch_size=300), "sb3_ppo")["grad_steps_per_update"] == 10 * 69
    # JAX: train.jax_ppo's defaults, epochs x minibatches per n_envs rollout_steps frames
    d = jax_ppo.Args()
    jx = ub(args, "jax_ippo")
    assert jx["grad_steps_per_frame"] == d.epochs * d.minibatches / (d.n_envs * d.rollout_steps)
    assert jx["grad_steps_per_frame"] == 4 * 64 / 2048 == 0.125
    # 2.5 x 1.3M agent-steps (the JAX cells' budget) rounded up to whole updates of 20,480
    assert jx["updates"] == 160
    # twice that on path_following (horizon 1000), at the same rate
    jo = ub(args, "jax_ippo", "path_following")
    assert jo["updates"] == 320 and jo["grad_steps_per_frame"] == jx["grad_steps_per_frame"]
    # four times on obstacles (JAX MAPPO still rose by 22.5 % of its range at twice)
    assert ub(args, "jax_mappo", "obstacles")["updates"] == 640
    assert ub(args, "jax_ippo", "rendezvous")["updates"] == 320
    tuned = bm.Args(jax_args="--epochs 10 --minibatches 32")
    assert ub(tuned, "jax_mappo")["grad_steps_per_frame"] == 320 / 2048
    with pytest.raises(ValueError, match="no update budget"):
        ub(args, "dqn")


def test_the_jax_cells_train_on_the_cards_env_and_budget():
    for argv in ([], ["--quick"], ["--max-cycles", "200"]):
        args = bm._resolve(bm.parse_args(bm.Args, argv))
        for sc in bm.SCENARIOS:
            ja = config.jax_args(args, sc, "jax_mappo", [0, 1], "/tmp/x")
            assert jax_ppo.task_kwargs(ja) == bm._train_kwargs(args, sc), (argv, sc)
            assert ja.total_agent_steps == config.jax_frames(args, sc) * args.n_agents
            assert (ja.algorithm, ja.hidden, ja.eval_episodes) == ("mappo", args.mlp_cells, 0)
            assert ja.max_cycles == args.max_cycles
            # the default horizon is the scenario's own, in the JAX engine too
            if args.max_cycles is None:
                from swarm_marl.jax import jax_env

                env = jax_env(sc, **jax_ppo.task_kwargs(ja))
                assert env.max_cycles == swarm_marl.parallel_env(sc).max_cycles
    # one seed s is "s-s" (train.jax_ppo reads a bare "s" as seeds 0..s-1)
    assert config.jax_args(bm.Args(), SC, "jax_ippo", [3], ".").seeds == "3-3"
    jobs = bm._jobs(bm._resolve(bm.Args(scenarios=SC, algorithms="jax_ippo,ippo")))
    jax_jobs = [j for j in jobs if "seeds" in j]
    assert [j["name"] for j in jax_jobs] == [f"{SC}__jax_ippo_mlp"]
    assert jax_jobs[0]["names"] == [f"{SC}__jax_ippo_mlp__{s}" for s in range(10)]
    assert len(jobs) == 1 + 2 * 3  # ippo: mlp and gnn, 3 seeds each
    assert not [j for j in bm._jobs(bm._resolve(bm.Args(quick=True))) if "seeds" in j]
    with pytest.raises(ValueError, match="--jax-args may not set"):
        bm._resolve(bm.Args(jax_args="--seeds 4"))
    with pytest.raises(ValueError, match="minibatches"):
        bm._resolve(bm.Args(jax_args="--minibatches 7"))
    with pytest.raises(ValueError, match="not train.jax_ppo options"):
        bm._resolve(bm.Args(jax_args="--no-such-option 1"))


def test_comm_effect_says_whether_messages_beat_none():
    def run(seed, comm, silent):
        eps = [{"seed": 1000 + i, "return": v} for i, v in enumerate(comm)]
        ab = [{"seed": 1000 + i, "return": v} for i, v in enumerate(silent)]
        return {"scenario": SC, "label": "mappo/mlp", "seed": seed, "episodes": {"4": eps},
                "nocomm": {"label": "mappo/mlp+nocomm", "episodes": {"4": ab}}}

    results = [run(0, [-10, -12], [-20, -22]), run(1, [-11, -11], [-21, -21]),
               run(2, [-12, -10], [-23, -19])]
    law = {SC: {"policies": {"consensus_rendezvous": {"episodes": {"4": [
        {"seed": 1000, "return": -2.0}, {"seed": 1001, "return": -4.0}]}}}}}
    e = bm.comm_effect(results, law, 4)["mappo/mlp"]
    assert e["seeds"] == [0, 1, 2] and e["gain"]["mean"] == pytest.approx(10.0)
    assert e["gain"]["low"] == e["gain"]["high"] == pytest.approx(10.0)  # the same gain per seed
    assert e["verdict"] == "messages help"
    assert e["gap"]["mean"] == pytest.approx(-3.0 + 11.0)
    assert e["gap_nocomm"]["mean"] == pytest.approx(-3.0 + 21.0)
    assert e["gap"]["low"] < 8.0 < e["gap"]["high"]
    line = bm.comm_effect_lines({"mappo/mlp": e})[0]
    assert line.startswith("* mappo/mlp: messages help: +10 [+10, +10] return")
    one = bm.comm_effect(results[:1], law, 4)["mappo/mlp"]
    assert one["verdict"] == "no difference resolved" and one["gain"]["low"] is None
    import json as _json  # card.json stays strict JSON with one seed

    _json.dumps(one, allow_nan=False)
    assert "+10 (no interval)" in bm.comm_effect_lines({"mappo/mlp": one})[0]


def test_the_jax_budget_follows_frames_unless_given():
    assert config.jax_frames(bm.Args(), "aggregation") == 325_000
    # path_following and rendezvous get twice the budget (they still rose at 325,000),
    # obstacles four times (JAX MAPPO still rose at 650,000)
    assert config.jax_frames(bm.Args(), "rendezvous") == 650_000
    assert config.jax_frames(bm.Args(), "obstacles") == 1_300_000
    assert config.jax_frames(bm.Args(), "path_following") == 650_000
    assert config.jax_frames(bm.Args(frames=10_000), "aggregation") == 25_000
    assert config.jax_frames(bm.Args(frames=10_000), "obstacles") == 100_000
    assert set(config.JAX_BUDGET_FACTOR) == set(config.SCENARIOS)
    # a scenario registered by a user gets the default factor, not a KeyError
    assert config.jax_frames(bm.Args(frames=10_000), "my_scenario") == 25_000
    for sc in config.SCENARIOS:  # --jax-frames sets every scenario's
        assert config.jax_frames(bm.Args(frames=10_000, jax_frames=7), sc) == 7
    args = bm._resolve(bm.parse_args(bm.Args, []))
    assert config.jax_args(args, "obstacles", "jax_mappo", [0], "/tmp/x").total_agent_steps \
        == 13_000_000
    assert card_module._jax_budget_text(args, ["aggregation", "obstacles"]) == \
        "325000 on aggregation, 1300000 on obstacles"
    assert card_module._jax_budget_text(args, ["path_following", "rendezvous"]) == "650000"
    args = bm._resolve(bm.parse_args(bm.Args, ["--jax-frames", "400000"]))
    assert config.jax_args(args, "aggregation", "jax_ippo", [0], "/tmp/x").total_agent_steps \
        == 4_000_000
    with pytest.raises(ValueError, match="--jax-frames must be >= 1"):
        bm._resolve(bm.parse_args(bm.Args, ["--jax-frames", "0"]))


def test_the_jax_trainer_gets_a_relative_out_under_the_repository(monkeypatch, tmp_path):
    """A card under the repository records no machine path in its runs' results."""
    import subprocess

    from train.benchmark import jax_runner

    seen = {}

    def fake_run(argv, **kw):
        seen["argv"], seen["cwd"] = argv, kw["cwd"]
        return subprocess.CompletedProcess(argv, 0)

    monkeypatch.setattr(jax_runner.subprocess, "run", fake_run)
    args = bm._resolve(bm.parse_args(bm.Args, ["--quick"]))
    job = {"name": "aggregation__jax_ippo_mlp", "scenario": SC, "algorithm": "jax_ippo",
           "seeds": [0]}
    out = jax_runner.ROOT / "runs" / f"relative_out_{tmp_path.name}"
    try:
        jax_runner._train_jax(job, args, out)
        got = seen["argv"][seen["argv"].index("--out") + 1]
        assert got == str(Path("runs") / out.name / "runs") and seen["cwd"] == jax_runner.ROOT
        jax_runner._train_jax(job, args, tmp_path)  # outside the repository: absolute
        assert seen["argv"][seen["argv"].index("--out") + 1] == str((tmp_path / "runs").resolve())
    finally:
        import shutil

        shutil.rmtree(out, ignore_errors=True)
