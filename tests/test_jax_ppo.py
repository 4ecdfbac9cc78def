"""train.jax_ppo: the run layout, seeding, resuming, the saved policy in train.evaluate, the
hang watchdog and MAPPO's centralised critic (tiny budgets: seconds each, compilation aside)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")
pytest.importorskip("flax")
pytest.importorskip("optax")

from train import evaluate as evaluate_mod  # noqa: E402
from train import jax_policy, jax_ppo  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ENV = {"max_neighbors": 3}
#: a few seconds of training: 4 robots, 2 swarms x 10 steps per update, 4 updates in 2 chunks
TINY = ["--n-agents", "4", "--max-cycles", "20", "--env-kwargs", json.dumps(ENV),
        "--n-envs", "2", "--rollout-steps", "10", "--epochs", "2", "--minibatches", "2",
        "--hidden", "16,16", "--total-agent-steps", "320", "--chunks", "2", "--no-progress"]


def tiny(out: Path, *extra: str) -> list[str]:
    return [*TINY, "--out", str(out), *extra]


def params_of(run_dir: Path) -> dict[str, np.ndarray]:
    with np.load(run_dir / "params.npz") as z:
        return {k: z[k] for k in z.files}


def actor_tree(arrays: dict[str, np.ndarray]) -> dict:
    """The flax parameter tree of the actor from a saved ``params.npz``'s arrays."""
    import jax.numpy as jnp

    tree: dict = {"params": {}}
    for key, v in arrays.items():
        if key.startswith("actor/"):
            *path, leaf = key.split("/")[1:]
            node = tree["params"]
            for name in path:
                node = node.setdefault(name, {})
            node[leaf] = jnp.asarray(v)
    return tree


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("jax_runs")
    results = jax_ppo.main(tiny(out, "--seeds", "0-1", "--eval-episodes", "2"))
    return out, results


def test_the_cli_writes_the_cards_run_layout_atomically(trained):
    out, results = trained
    assert [r["seed"] for r in results] == [0, 1]
    for seed in (0, 1):
        run = out / f"aggregation__jax_ippo_mlp__{seed}"
        assert sorted(p.name for p in run.iterdir()) == ["params.npz", "result.json",
                                                         "trajectory.npz"]
        res = json.loads((run / "result.json").read_text())
        assert (res["scenario"], res["algorithm"], res["model"], res["seed"]) == \
            ("aggregation", "jax_ippo", "mlp", seed)
        assert res["task_kwargs"] == {"n_agents": 4, "max_cycles": 20, **ENV}
        assert res["agent_steps"] == 320 and res["frames"] == 80
        assert res["cpu"] == jax_ppo.cpu_model() and res["cpu"]
        assert len(res["curve"]["return"]) == len(res["curve"]["frames"]) == 4
        rows = res["episodes"]["4"]
        assert [r["seed"] for r in rows] == [1000, 1001]
        assert all(np.isfinite(r["return"]) for r in rows)
        with np.load(run / "trajectory.npz") as z:
            assert z["positions"].shape == (21, 4, 2)
    # nothing half-written, and the checkpoint is gone once every run is finished
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert not list((out / ".jax_ppo").glob("*.npz"))


def test_a_rerun_with_the_same_settings_skips_the_finished_runs(trained):
    out, results = trained
    stamp = (out / "aggregation__jax_ippo_mlp__0" / "result.json").stat().st_mtime_ns
    again = jax_ppo.main(tiny(out, "--seeds", "0-1", "--eval-episodes", "2"))
    assert [r["written"] for r in again] == [r["written"] for r in results]
    assert (out / "aggregation__jax_ippo_mlp__0" / "result.json").stat().st_mtime_ns == stamp


def test_same_seed_same_params_and_an_interrupted_run_resumes_to_them(trained, tmp_path,
                                                                      monkeypatch):
    out, _ = trained
    real = jax_ppo._save_npz
    saved = []

    def interrupt_after_first_checkpoint(path, arrays):
        real(path, arrays)
        if ".jax_ppo" in str(path):
            saved.append(path)
            raise KeyboardInterrupt

    monkeypatch.setattr(jax_ppo, "_save_npz", interrupt_after_first_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        jax_ppo.main(tiny(tmp_path, "--seeds", "0-1", "--eval-episodes", "0"))
    assert len(saved) == 1 and saved[0].exists()
    assert not (tmp_path / "aggregation__jax_ippo_mlp__0" / "result.json").exists()
    monkeypatch.setattr(jax_ppo, "_save_npz", real)
    resumed = jax_ppo.main(tiny(tmp_path, "--seeds", "0-1", "--eval-episodes", "0"))
    assert len(resumed) == 2 and not saved[0].exists()
    for seed in (0, 1):
        a = params_of(out / f"aggregation__jax_ippo_mlp__{seed}")
        b = params_of(tmp_path / f"aggregation__jax_ippo_mlp__{seed}")
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # and two seeds differ
    a0, a1 = (params_of(out / f"aggregation__jax_ippo_mlp__{s}") for s in (0, 1))
    assert not np.array_equal(a0["actor/Dense_0/kernel"], a1["actor/Dense_0/kernel"])


def test_the_evaluation_curve_is_the_saved_policy_on_its_fixed_episodes(trained):
    """After every chunk the deterministic policy plays the same --curve-episodes episodes
    (jax_env starts from PRNGKey(1000)); the last point is the saved policy replayed here on
    those starts with jax_env and the numpy forward pass."""
    import jax

    out, results = trained
    args = jax_ppo.Args()
    for res in results:
        ev = res["eval_curve"]
        assert ev["episodes"] == args.curve_episodes == 10
        assert ev["agent_steps"] == [160, 320] and ev["frames"] == [40, 80]
        assert len(ev["return"]) == len(ev["success"]) == len(ev["cost"]) == 2
        assert res["train_fp"]["curve_episodes"] == 10
        run = out / f"aggregation__jax_ippo_mlp__{res['seed']}"
        policy = jax_policy.load(run)
        env = jax_ppo.make_env(jax_ppo.Args(n_agents=4, max_cycles=20,
                                            env_kwargs=json.dumps(ENV)))
        keys = jax.random.split(jax.random.PRNGKey(jax_ppo.EVAL_SEED0), 10)
        step_keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(jax_ppo.EVAL_SEED0),
                                                        1), 20)
        returns, costs, successes = [], [], []
        for e in range(10):
            obs, state = env.reset(keys[e])
            total = cost = 0.0
            for t in range(20):
                o = np.stack([np.asarray(obs[a]) for a in env.agents])
                act = np.clip(policy(o), -1, 1)
                k = jax.random.split(step_keys[t], 10)[e]
                obs, state, rew, dones, infos = env.step_env(
                    k, state, {a: act[i] for i, a in enumerate(env.agents)})
                total += float(sum(rew[a] for a in env.agents)) / 4
                cost += float(np.sum(infos["cost"]))
                if bool(dones["__all__"]):
                    successes.append(float(infos["success"][0]))
                    break
            returns.append(total)
            costs.append(cost)
        assert ev["return"][-1] == pytest.approx(np.mean(returns), rel=1e-4, abs=1e-4)
        assert ev["cost"][-1] == pytest.approx(np.mean(costs), abs=1e-6)
        assert ev["success"][-1] == pytest.approx(np.mean(successes))


def test_the_evaluation_curve_does_not_change_training(trained, tmp_path):
    """The curve's episodes have their own key: without them the same seed trains the same
    weights, and only the record (the fingerprint, the curve) differs."""
    out, _ = trained
    res = jax_ppo.main(tiny(tmp_path, "--seeds", "0-1", "--eval-episodes", "0",
                            "--curve-episodes", "0"))
    for r in res:
        assert "eval_curve" not in r and "curve_episodes" not in r["train_fp"]
        name = f"aggregation__jax_ippo_mlp__{r['seed']}"
        mine, theirs = params_of(tmp_path / name), params_of(out / name)
        assert mine.keys() == theirs.keys()
        for k in mine:
            np.testing.assert_array_equal(mine[k], theirs[k], err_msg=k)


def test_merge_moments_is_the_moments_of_the_pooled_sample():
    rng = np.random.default_rng(0)
    a, b = rng.normal(3.0, 2.0, 37), rng.normal(-1.0, 0.5, 11)
    mean, var, count = jax_ppo.merge_moments(a.mean(), a.var(), len(a), b.mean(), b.var(), len(b))
    both = np.concatenate([a, b])
    assert (mean, var, count) == pytest.approx((both.mean(), both.var(), len(both)))


def test_normalize_reward_counts_every_robot_step_and_keeps_raw_curves(tmp_path):
    """--normalize-reward: its statistics count every robot-step that acted; the training curve
    and the evaluation curve stay in raw rewards; it is in the fingerprint only when on."""
    import jax

    args = jax_ppo.Args(n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV), n_envs=2,
                        rollout_steps=10, epochs=2, minibatches=2, hidden="16,16",
                        total_agent_steps=320, chunks=2, normalize_reward=True)
    fns = jax_ppo.make_train(args, jax_ppo.make_env(args))
    runner = fns["init"](jax.random.PRNGKey(0))
    assert float(runner.reward_norm.var) == 1.0
    runner, _ = jax.jit(fns["chunk"])(runner)
    # 2 updates x 10 steps x 2 swarms x 4 robots, none fails (plus the prior's 1e-4)
    assert float(runner.reward_norm.count) == pytest.approx(160 + 1e-4)
    assert float(runner.reward_norm.var) > 0
    res = jax_ppo.main(tiny(tmp_path, "--seeds", "0-0", "--eval-episodes", "0",
                            "--normalize-reward"))[0]
    assert res["train_fp"]["normalize_reward"] is True
    assert "normalize_reward" not in jax_ppo.train_fingerprint(jax_ppo.Args(), 0)
    raw = [v for v in res["curve"]["return"] if v is not None]
    assert raw and all(-1000 < v < 0 for v in raw + res["eval_curve"]["return"])


def test_the_saved_policy_is_evaluated_by_train_evaluate(trained):
    out, results = trained
    run = out / "aggregation__jax_ippo_mlp__0"
    res = evaluate_mod.main(["--scenario", "aggregation", "--policies", f"zero,jax:{run}",
                             "--seeds", "1000-1001", "--n-agents", "4", "--max-cycles", "20",
                             "--env-kwargs", json.dumps(ENV), "--no-progress"])
    rows = [r for r in res["rows"] if r["policy"] == "jax(aggregation__jax_ippo_mlp__0)"]
    assert [r["seed"] for r in rows] == [1000, 1001]
    # the same seeded episodes as the trainer's own evaluation
    np.testing.assert_allclose([r["return"] for r in rows],
                               [r["return"] for r in results[0]["episodes"]["4"]])
    # the params file itself works as well, and a layout mismatch is named
    spec = evaluate_mod.PolicySpec(f"jax:{run / 'params.npz'}")
    import swarm_marl

    env = swarm_marl.parallel_env("aggregation", n_agents=4, max_cycles=20, max_neighbors=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="max_neighbors"):
        spec.build(env, 0)


def test_the_numpy_forward_pass_is_the_flax_one(trained):
    import jax.numpy as jnp

    out, _ = trained
    run = out / "aggregation__jax_ippo_mlp__0"
    pol = jax_policy.load(run)
    args = jax_ppo.Args(n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV), hidden="16,16")
    fns = jax_ppo.make_train(args, jax_ppo.make_env(args))
    z = params_of(run)
    actor = {"params": {f"Dense_{i}": {"kernel": jnp.asarray(z[f"actor/Dense_{i}/kernel"]),
                                       "bias": jnp.asarray(z[f"actor/Dense_{i}/bias"])}
                        for i in range(3)}}
    obs = np.random.default_rng(0).normal(size=(7, 4, pol.obs_dim)).astype(np.float32)
    mean = np.asarray(fns["actor"].apply(actor, jnp.asarray(obs)))
    np.testing.assert_allclose(pol(obs), np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)


def test_the_watchdog_names_a_hang_and_exits(tmp_path):
    code = ("import time\nfrom train.jax_ppo import Watchdog\n"
            "dog = Watchdog('Rerun with one seed per device.')\n"
            "with dog.watch('quick call', 5.0):\n    time.sleep(0.1)\n"
            "print('survived the quick call', flush=True)\n"
            "with dog.watch('chunk 3/20 (block_until_ready)', 1.0):\n    time.sleep(60)\n"
            "print('not reached')\n")
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                          timeout=50)
    assert time.time() - t0 < 40
    assert proc.returncode == jax_ppo.EXIT_HANG
    assert "survived the quick call" in proc.stdout and "not reached" not in proc.stdout
    assert "HANG: chunk 3/20 (block_until_ready) has not returned after" in proc.stderr
    assert "Rerun with one seed per device." in proc.stderr
    assert "time.sleep" in proc.stderr or "line 8" in proc.stderr  # the stack of the hang


def lapack_batch_dims(text: str) -> list[int]:
    """The batch dimensions of every LAPACK custom call in a lowered program's text."""
    import re

    return [int(d) for d in re.findall(r'@lapack_\w+\(.*?num_batch_dims = "(\d+)"', text)]


def test_the_seeds_networks_are_initialized_without_a_batched_lapack_call():
    """A batched LAPACK kernel can deadlock jaxlib 0.10's CPU thread pool (docs/jax.md): the
    initialization over seeds holds only unbatched QR factorizations, where vmap would batch
    them; the training chunk holds none."""
    import jax

    args = jax_ppo.Args(n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV), hidden="16,16",
                        n_envs=2)
    fns = jax_ppo.make_train(args, jax_ppo.make_env(args), seed_axis=jax_ppo.SEED_AXIS)
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(5))
    init_seeds, chunk_seeds, eval_seeds = jax_ppo.over_seeds(fns)
    ours = lapack_batch_dims(jax.jit(init_seeds).lower(keys).as_text())
    vmapped = lapack_batch_dims(jax.jit(jax.vmap(fns["init"])).lower(keys).as_text())
    assert len(ours) == len(vmapped) >= 6  # at least one QR per dense layer (3 + 3)
    assert ours == [0] * len(ours)
    assert min(vmapped) >= 1  # what a vmapped initialization would run
    runners = jax.eval_shape(init_seeds, keys)
    assert lapack_batch_dims(jax.jit(chunk_seeds).lower(runners).as_text()) == []
    # nor does the evaluation curve's program, vmapped over the same seeds
    key = jax.random.PRNGKey(jax_ppo.EVAL_SEED0)
    assert lapack_batch_dims(jax.jit(eval_seeds).lower(runners, key).as_text()) == []


@pytest.mark.parametrize("algorithm", ["ippo", "mappo"])
def test_only_mappos_critic_sees_the_other_robots(algorithm):
    import jax
    import jax.numpy as jnp

    args = jax_ppo.Args(algorithm=algorithm, n_agents=4, max_cycles=20,
                        env_kwargs=json.dumps(ENV), hidden="16,16", n_envs=2)
    fns = jax_ppo.make_train(args, jax_ppo.make_env(args))
    runner = fns["init"](jax.random.PRNGKey(0))
    obs = jnp.asarray(np.random.default_rng(1).normal(size=(4, fns["obs_dim"])), jnp.float32)
    other = obs.at[3].add(1.0)  # only robot 3 sees something else
    v, w = (np.asarray(fns["values"](runner.params, o)) for o in (obs, other))
    assert v.shape == (4,)
    if algorithm == "mappo":
        assert np.all(np.abs(v[:3] - w[:3]) > 1e-6)  # every robot's value moved
        kernel = runner.params["critic"]["params"]["Dense_0"]["kernel"]
        assert kernel.shape[0] == 4 * fns["obs_dim"]  # the global state: all observations
    else:
        np.testing.assert_array_equal(v[:3], w[:3])
        assert abs(v[3] - w[3]) > 1e-6


@pytest.mark.parametrize("scenario, groups", [
    ("aggregation", {"neighbor": 4}),
    ("obstacles", {"neighbor": 4}),
    ("path_following", {"neighbor": 4}),
    ("rendezvous", {"message": 36, "neighbor": 4}),
])
def test_slot_groups_split_the_observation_into_own_features_and_slots(scenario, groups):
    import swarm_marl

    env = swarm_marl.parallel_env(scenario, n_agents=10, max_neighbors=9)
    layout = env.observation_layout
    g = jax_policy.slot_groups(layout)
    stems = sorted(f.name[:-len("_mask")] for f in layout.fields
                   if f.name.endswith("_mask") and layout.shapes[f.name] == (9,))
    assert stems == sorted(groups)
    assert [x.shape for x in g.slots] == [(9, groups[s]) for s in stems]
    # every entry of the observation is used exactly once: own, a slot's feature or a mask
    used = np.concatenate([g.own, *(x.ravel() for x in g.slots), *g.masks])
    assert sorted(used.tolist()) == list(range(layout.size))
    # a neighbour slot holds that neighbour's relative position and velocity, in that order
    k = stems.index("neighbor")
    pos, vel = layout.slices["neighbor_rel_pos"], layout.slices["neighbor_rel_vel"]
    np.testing.assert_array_equal(g.slots[k][3], [pos.start + 6, pos.start + 7,
                                                  vel.start + 6, vel.start + 7])
    np.testing.assert_array_equal(g.masks[k], np.arange(layout.slices["neighbor_mask"].start,
                                                        layout.slices["neighbor_mask"].stop))


def test_deepsets_ignores_slot_order_and_empty_slots_and_loads_in_numpy(tmp_path):
    """The deepsets policy: permuting the filled neighbour slots, or changing what an empty
    slot holds, leaves the action unchanged; the numpy forward pass of train.evaluate's
    jax:PATH equals the flax one."""
    import jax
    import jax.numpy as jnp

    results = jax_ppo.main(tiny(tmp_path, "--seeds", "0-0", "--model", "deepsets",
                                "--encoder", "8,8", "--eval-episodes", "1"))
    run = tmp_path / "aggregation__jax_ippo_deepsets__0"
    assert results[0]["label"] == "jax_ippo/deepsets" and (run / "params.npz").is_file()
    pol = jax_policy.load(run)
    assert pol.model == "deepsets" and len(pol.encoders) == 1
    args = jax_ppo.Args(n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV), hidden="16,16",
                        model="deepsets", encoder="8,8")
    env = jax_ppo.make_env(args)
    fns = jax_ppo.make_train(args, env)
    params = fns["init"](jax.random.PRNGKey(3)).params["actor"]
    lay = env.observation_layout
    pos, vel, mask = (lay.slices[k] for k in ("neighbor_rel_pos", "neighbor_rel_vel",
                                               "neighbor_mask"))
    rng = np.random.default_rng(0)
    o = rng.normal(size=fns["obs_dim"]).astype(np.float32)
    o[mask] = [1, 1, 0]  # two filled slots, one empty
    swapped = o.copy()
    for sl, d in ((pos, 2), (vel, 2)):
        block = o[sl].reshape(3, d)
        swapped[sl] = block[[1, 0, 2]].ravel()
    emptied = o.copy()
    emptied[pos.start + 4:pos.start + 6] = 7.0  # what the empty slot holds
    a, b, c = (np.asarray(fns["actor"].apply(params, jnp.asarray(x)))
               for x in (o, swapped, emptied))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a, c, rtol=1e-5, atol=1e-6)
    other = o.copy()
    other[pos.start] += 0.5  # a filled slot moved: the action does
    assert np.abs(np.asarray(fns["actor"].apply(params, jnp.asarray(other))) - a).max() > 1e-6
    # numpy forward == flax forward, on the saved parameters
    tree = actor_tree(params_of(run))
    batch = rng.normal(size=(5, 4, fns["obs_dim"])).astype(np.float32)
    batch[..., mask] = rng.integers(0, 2, size=(5, 4, 3))
    mean = np.asarray(fns["actor"].apply(tree, jnp.asarray(batch)))
    np.testing.assert_allclose(pol(batch), np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)


def _rotate(obs: np.ndarray, layout, rot: np.ndarray) -> np.ndarray:
    """``obs`` with every world-frame vector field (``ObsField.vector``) turned by ``rot``."""
    out = obs.copy()
    for f in layout.fields:
        if f.vector:
            sl = layout.slices[f.name]
            v = obs[..., sl].reshape(obs.shape[:-1] + (-1, 2))
            out[..., sl] = (v @ rot.T).reshape(obs.shape[:-1] + (-1,))
    return out


def test_vector_groups_rotate_world_vectors_only():
    import swarm_marl

    lay = swarm_marl.parallel_env("path_following", n_agents=10, max_neighbors=9).observation_layout
    g = jax_policy.vector_groups(lay, 2)
    vec = {f.name for f in lay.fields if f.vector}
    # path_error is (along-track, cross-track) of the path's frame: a scalar pair, not rotated
    assert vec == {"velocity", "guidance_velocity", "neighbor_rel_pos", "neighbor_rel_vel"}
    sl = lay.slices
    np.testing.assert_array_equal(g.own_vec, [np.arange(sl["velocity"].start, sl["velocity"].stop),
                                              np.arange(sl["guidance_velocity"].start,
                                                        sl["guidance_velocity"].stop)])
    assert set(g.own_scalar.tolist()) == set(range(sl["path_error"].start, sl["path_error"].stop)) \
        | {sl["neighbor_count"].start}
    assert g.slot_vec[0].shape == (2, 9, 2) and g.slot_scalar[0].shape == (9, 0)
    np.testing.assert_array_equal(g.slot_vec[0][1, 3], [sl["neighbor_rel_vel"].start + 6,
                                                        sl["neighbor_rel_vel"].start + 7])
    used = np.concatenate([g.own_vec.ravel(), g.own_scalar, *(v.ravel() for v in g.slot_vec),
                           *g.masks])
    assert sorted(used.tolist()) == list(range(lay.size))
    # with the unicycle's body frame nothing is a world-frame vector
    body = swarm_marl.parallel_env("aggregation", dynamics="unicycle", body_frame=True)
    assert not any(f.vector for f in body.observation_layout.fields)


# obstacles (own vectors beside the slots' and a second slot group) is the slow twin: each
# parametrization compiles a trainer
@pytest.mark.parametrize("scenario", ["aggregation", pytest.param("obstacles",
                                                                  marks=pytest.mark.slow)])
def test_equivariant_policy_turns_with_the_scene_and_loads_in_numpy(tmp_path, scenario):
    """``--model equivariant``: rotating or reflecting every world-frame vector of the
    observation rotates the action the same way; the slots' order and the empty slots do not
    matter; train.evaluate's numpy forward pass equals the flax one."""
    import jax
    import jax.numpy as jnp

    results = jax_ppo.main(tiny(tmp_path, "--scenario", scenario, "--seeds", "0-0",
                                "--model", "equivariant", "--encoder", "8,8",
                                "--eval-episodes", "1"))
    run = tmp_path / f"{scenario}__jax_ippo_equivariant__0"
    assert results[0]["label"] == "jax_ippo/equivariant"
    pol = jax_policy.load(run)
    assert pol.model == "equivariant"
    tree = actor_tree(params_of(run))
    args = jax_ppo.Args(scenario=scenario, n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV),
                        hidden="16,16", model="equivariant", encoder="8,8")
    env = jax_ppo.make_env(args)
    fns = jax_ppo.make_train(args, env)
    # random weights too: the trained ones moved little in 4 updates
    for params in (tree, fns["init"](jax.random.PRNGKey(3)).params["actor"]):
        lay = env.observation_layout
        rng = np.random.default_rng(0)
        o = rng.normal(size=(6, fns["obs_dim"])).astype(np.float32)
        mask = lay.slices["neighbor_mask"]
        o[:, mask] = [1, 1, 0]

        def mean(x, params=params):
            return np.asarray(fns["actor"].apply(params, jnp.asarray(x)))

        a = mean(o)
        assert np.abs(a).max() > 1e-4
        t = 0.7
        for rot in (np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]),
                    np.array([[1.0, 0.0], [0.0, -1.0]])):
            np.testing.assert_allclose(mean(_rotate(o, lay, rot)), a @ rot.T, rtol=1e-4,
                                       atol=1e-6)
        swapped, emptied = o.copy(), o.copy()
        for name in ("neighbor_rel_pos", "neighbor_rel_vel"):
            sl = lay.slices[name]
            swapped[:, sl] = o[:, sl].reshape(6, 3, 2)[:, [1, 0, 2]].reshape(6, 6)
        emptied[:, lay.slices["neighbor_rel_pos"].start + 4] = 7.0
        np.testing.assert_allclose(mean(swapped), a, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(mean(emptied), a, rtol=1e-4, atol=1e-6)
        moved = o.copy()
        moved[:, lay.slices["neighbor_rel_pos"].start] += 0.5
        assert np.abs(mean(moved) - a).max() > 1e-6
    batch = rng.normal(size=(5, 4, fns["obs_dim"])).astype(np.float32)
    np.testing.assert_allclose(pol(batch), np.clip(np.asarray(fns["actor"].apply(
        tree, jnp.asarray(batch))), -1, 1), rtol=1e-4, atol=1e-6)


def test_saturate_norm_keeps_the_direction_below_unit_length():
    """``saturate_norm``: ``u tanh(|u|) / |u|`` in numpy and jax alike, finite (with a finite
    gradient) at ``u = 0``, and it commutes with rotations."""
    import jax
    import jax.numpy as jnp

    u = np.array([[3.0, 0.5], [0.0, 0.0], [1e-9, 0.0], [-0.2, 0.1]])
    got = jax_policy.saturate_norm(np, u)
    r = np.linalg.norm(u, axis=-1)
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), np.tanh(r), rtol=1e-9, atol=1e-12)
    # the direction kept: (3, 0.5) stays at 9.5 degrees, where the box clip gives (1, 0.5)
    np.testing.assert_allclose(got[0] / np.linalg.norm(got[0]), u[0] / r[0], rtol=1e-12)
    np.testing.assert_array_equal(got[1], [0.0, 0.0])
    np.testing.assert_allclose(np.asarray(jax_policy.saturate_norm(jnp, jnp.asarray(u, jnp.float32))),
                               got, rtol=1e-5, atol=1e-7)
    grad = jax.grad(lambda x: jax_policy.saturate_norm(jnp, x).sum())(jnp.zeros(2))
    np.testing.assert_allclose(np.asarray(grad), [1.0, 1.0], rtol=1e-5)
    t = 1.1
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    np.testing.assert_allclose(jax_policy.saturate_norm(np, u @ rot.T), got @ rot.T, atol=1e-12)


def test_saturate_mean_is_trained_saved_and_loaded(tmp_path):
    """``--saturate-mean``: the saved policy acts with the saturated mean of its actor (numpy
    equal to flax), the option is in the run's fingerprint only when on (a run without it
    keeps its print), and it is recorded in ``params.npz``."""
    import jax.numpy as jnp

    jax_ppo.main(tiny(tmp_path, "--seeds", "0-0", "--eval-episodes", "0", "--saturate-mean"))
    run = tmp_path / "aggregation__jax_ippo_mlp__0"
    arrays = params_of(run)
    assert bool(arrays["meta/saturate_mean"])
    pol = jax_policy.load(run)
    assert pol.saturate_mean
    args = jax_ppo.Args(n_agents=4, max_cycles=20, env_kwargs=json.dumps(ENV), hidden="16,16",
                        saturate_mean=True)
    fns = jax_ppo.make_train(args, jax_ppo.make_env(args))
    batch = (5 * np.random.default_rng(1).normal(size=(6, fns["obs_dim"]))).astype(np.float32)
    raw = np.asarray(fns["actor"].apply(actor_tree(arrays), jnp.asarray(batch)), np.float64)
    mean = np.asarray(fns["policy"]({"actor": actor_tree(arrays), "log_std": jnp.zeros(2)},
                                    jnp.asarray(batch))[0])
    np.testing.assert_allclose(mean, jax_policy.saturate_norm(np, raw), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(pol(batch), mean, rtol=1e-4, atol=1e-6)
    assert np.linalg.norm(pol(batch), axis=-1).max() < 1.0
    off = jax_ppo.train_fingerprint(jax_ppo.Args(), 0)
    assert "saturate_mean" not in off
    assert jax_ppo.train_fingerprint(jax_ppo.Args(saturate_mean=True), 0) == {
        **off, "saturate_mean": True}


def test_equivariant_needs_world_frame_velocities(tmp_path):
    with pytest.raises(ValueError, match="--model equivariant needs single-integrator"):
        jax_ppo.main(tiny(tmp_path, "--model", "equivariant", "--env-kwargs",
                          json.dumps({**ENV, "dynamics": "unicycle"})))


def test_deepsets_needs_slots(tmp_path):
    with pytest.raises(ValueError, match="--model"):
        jax_ppo.main(tiny(tmp_path, "--model", "gnn"))
    with pytest.raises(ValueError, match="--encoder"):
        jax_ppo.main(tiny(tmp_path, "--model", "deepsets", "--encoder", "0"))


@pytest.mark.parametrize("bad, match", [
    (["--algorithm", "qmix"], "--algorithm"),
    (["--minibatches", "3"], "--minibatches"),
    (["--epochs", "0"], "--epochs"),
    (["--hidden", "64,x"], "invalid literal|--hidden"),
])
def test_bad_settings_fail_early_naming_the_parameter(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        jax_ppo.main(tiny(tmp_path, *bad))


@pytest.mark.slow
def test_ippo_learns_aggregation_at_the_cards_budget(tmp_path):
    """Two seeds at the card's budget and env (1.31M agent-steps, 10 robots, 200-step episodes)
    with the defaults: on the card's evaluation episodes each policy is far above standing still
    (zero: about -69) and near the best law (about -16.6; docs/jax.md: -20.5 over 10 seeds)."""
    env = {"max_neighbors": 9}
    results = jax_ppo.main(["--max-cycles", "200", "--env-kwargs", json.dumps(env),
                            "--seeds", "0-1", "--eval-episodes", "10", "--no-progress",
                            "--out", str(tmp_path)])
    learned = [np.mean([r["return"] for r in res["episodes"]["10"]]) for res in results]
    zero = evaluate_mod.evaluate("aggregation", ["zero"], list(range(1000, 1010)),
                                 {"n_agents": 10, "max_cycles": 200, **env}, progress=False)
    zero = np.mean([r["return"] for r in zero])
    assert min(learned) > zero + 30, (learned, zero)
    assert min(learned) > -30, learned
