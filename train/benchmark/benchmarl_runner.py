"""BenchMARL's side of the card: the ``Experiment`` of a cell (:func:`_experiment`: MAPPO, IPPO or
MASAC with an MLP or a GNN policy at the card's settings), one training run
(:func:`_train_benchmarl`: weights, curve, marl-eval JSON), the trained policy acting in the
PettingZoo env (:class:`BenchmarlPolicy`) and loaded back from its weights, and the marl-eval
files merged (:func:`_merge_marl_eval`); MASAC's entropy weight and target-network update are
set in one place (:func:`_masac` and the experiment config, from the ``Args`` fields
``sac_alpha_init`` and ``sac_tau``; docs/tuning.md), and MAPPO/IPPO's SB3 details (orthogonal
init, state-independent log-std: train.benchmarl_ppo; Adam ε) from ``ppo_orthogonal_init``,
``ppo_state_independent_std`` and ``adam_eps``.
BenchMARL and torch are imported inside the functions."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import shutil
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

import swarm_marl
from train.common import atomic_write_json
from train.common_io import atomic_write

from .config import Args, _cells, _eval_kwargs

# MASAC's entropy weight and target-net update are Args.sac_alpha_init / Args.sac_tau, at
# BenchMARL's 1.0 and 0.005 (config.MASAC_DEFAULTS), kept because no value searched beats
# ``zero`` (docs/tuning.md). At α = 1 the entropy bonus (α·H ≈ 1.4 per robot-step for the
# near-uniform squashed Gaussian) outweighs per-step rewards of about -0.4, so the actor keeps
# ``loc`` ≈ 0 and the deterministic action ``tanh(loc)`` the card evaluates is ~0: the swarm
# does not move; Adam moves log α by about ``lr`` per step, so in the card's 4,550 steps α
# cannot fall below about 0.25. From 0.1 down the swarm moves on the 2-D tasks (at 0.02 and
# below with saturated actions; rendezvous' 37-entry action, entropy up to 106 nats, stays
# still at 0.1), and every such run measured returned less than standing still. At τ = 0.005
# the target nets lag by about 200 gradient steps, so the card's 4,550 steps back the value up
# only about 23 times; at 0.05 the value reaches its scale within the run.


def _masac(base, args: Args):
    """BenchMARL's ``MasacConfig`` ``base`` with the card's initial entropy weight
    ``args.sac_alpha_init`` and ``args.sac_share_param_critic``. The target entropy stays
    BenchMARL's ``"auto"`` (minus the action size of one robot: -2 on the 2-D tasks, -37 on
    rendezvous at n = 10) and α is tuned towards it from there."""
    return dataclasses.replace(base, alpha_init=float(args.sac_alpha_init),
                               share_param_critic=bool(args.sac_share_param_critic))


def _mlp(args: Args, cells: str | None = None):
    from benchmarl.models import MlpConfig

    cfg = MlpConfig.get_from_yaml()
    cfg.num_cells = _cells(args.mlp_cells if cells is None else cells)
    return cfg


def _gnn(args: Args, visibility_radius: float):
    """:func:`~swarm_marl.envs.benchmarl_tasks.gnn_config` (an ``args.gnn_layer`` layer on the
    visibility graph), followed by a per-robot MLP head of ``args.gnn_head`` cells (Tanh)
    unless empty."""
    from benchmarl.models import SequenceModelConfig

    from swarm_marl.envs.benchmarl_tasks import gnn_config

    gnn = gnn_config(visibility_radius, layer=args.gnn_layer)
    head = _cells(args.gnn_head)
    if not head:
        return gnn
    return SequenceModelConfig(model_configs=[gnn, _mlp(args, args.gnn_head)],
                               intermediate_sizes=[head[0]])


def _experiment(algorithm: str, model: str, scenario: str, task_kwargs: dict, seed: int,
                args: Args, folder: Path, frames: int, policy_only: bool = False):
    """A BenchMARL ``Experiment`` of the card's settings (``policy_only``: the smallest one that
    builds the policy for ``task_kwargs``, nothing collected, logged or evaluated)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Experiment, ExperimentConfig

    from swarm_marl.envs.benchmarl_tasks import SwarmTask

    algo_cfg = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[algorithm]
    algorithm_config = algo_cfg.get_from_yaml()
    task = SwarmTask[scenario.upper()].get_task(dict(task_kwargs))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.lr = args.lr
    if algorithm in ("mappo", "ippo"):
        from train.benchmarl_ppo import from_benchmarl

        algorithm_config = from_benchmarl(
            algorithm_config, lmbda=args.ppo_lambda, use_tanh_normal=bool(args.ppo_tanh_normal),
            normalize_advantage=bool(args.ppo_normalize_advantage),
            orthogonal_init=bool(args.ppo_orthogonal_init),
            state_independent_std=bool(args.ppo_state_independent_std))
        cfg.clip_grad_val = args.ppo_clip_grad
        cfg.adam_eps = float(args.adam_eps)
    else:
        algorithm_config = _masac(algorithm_config, args)
        cfg.polyak_tau = float(args.sac_tau)
    cfg.render = False
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
    cfg.save_folder = str(folder)
    if policy_only:
        cfg.loggers, cfg.create_json, cfg.evaluation = [], False, False
        cfg.evaluation_episodes = 1
        fpb, envs = 1, 1
        cfg.off_policy_memory_size = 16
    else:
        cfg.loggers, cfg.create_json, cfg.evaluation = ["csv"], True, True
        cfg.evaluation_episodes = args.curve_episodes
        fpb, envs = args.frames_per_batch, args.n_envs
        cfg.off_policy_memory_size = min(frames, 1_000_000)
    iters = max(1, round(frames / fpb))
    cfg.max_n_frames = iters * fpb
    cfg.evaluation_interval = fpb * max(1, iters // max(args.curve_points, 1))
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = fpb
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = envs
    cfg.on_policy_n_minibatch_iters = args.ppo_epochs
    cfg.on_policy_minibatch_size = min(args.ppo_minibatch, fpb)
    cfg.off_policy_n_optimizer_steps = args.sac_steps
    cfg.off_policy_train_batch_size = args.sac_batch
    radius = swarm_marl.parallel_env(scenario, **task_kwargs).params.visibility_radius
    model_cfg = _mlp(args) if model == "mlp" else _gnn(args, radius)
    exp = Experiment(task=task, algorithm_config=algorithm_config, model_config=model_cfg,
                     critic_model_config=_mlp(args), seed=seed, config=cfg)
    _fast_steps(exp)
    return exp


def _fast_steps(exp) -> None:
    """Adam's multi-tensor step (``foreach``) for every optimizer of ``exp``: torch picks it by
    itself only on CUDA, and on CPU its per-parameter loop costs about 0.4 ms of a MAPPO
    gradient step's two Adam steps; the update is the same to the bit (docs/tuning.md, fourth
    pass)."""
    for optimizers in exp.optimizers.values():
        for optimizer in optimizers.values():
            for group in optimizer.param_groups:
                if not group.get("fused"):
                    group["foreach"] = True


class BenchmarlPolicy:
    """A trained BenchMARL policy as a :func:`train.evaluate.run_episode` policy.

    ``build(env, seed)`` returns ``act(observations) -> actions`` for a PettingZoo env of any n
    whose observation layout is the training one: the policy module is rebuilt for that n (the
    parameters, shared by all robots, do not depend on n) with the trained weights; it acts
    deterministically on the robots' observations, with their positions ``env.positions`` as
    ``("agents", "pos")`` (the GNN's visibility graph) and velocities as ``("agents", "vel")``,
    as the TorchRL env lays them out in training. Robots that finished keep their last
    observation from the engine, as in training.

    Args:
        label: row name, e.g. ``"mappo/gnn"``.
        algorithm, model, scenario: the cell.
        task_kwargs: the scenario parameters of training.
        state_dict: the trained policy's ``state_dict()``.
        args: the card's options (network sizes).
    """

    def __init__(self, label: str, algorithm: str, model: str, scenario: str, task_kwargs: dict,
                 state_dict: dict, args: Args) -> None:
        self.label = label
        self.algorithm, self.model, self.scenario = algorithm, model, scenario
        self.task_kwargs = dict(task_kwargs)
        self.state_dict = state_dict
        self.args = args
        self._modules: dict[int, Any] = {}

    def module(self, n: int):
        """The policy module for n robots, with the trained weights."""
        if n not in self._modules:
            with tempfile.TemporaryDirectory(prefix="card_policy_") as tmp, _silent():
                exp = _experiment(self.algorithm, self.model, self.scenario,
                                  _eval_kwargs(self.task_kwargs, n) | {"compute_lambda2": False},
                                  0, self.args, Path(tmp), 1, policy_only=True)
                policy = exp.policy
                policy.load_state_dict(self.state_dict)
                try:
                    exp.close()
                except Exception:  # noqa: BLE001 - nothing was collected; closing is tidiness
                    pass
            policy.eval()
            self._modules[n] = policy
        return self._modules[n]

    def build(self, env, seed: int) -> Callable[[dict], dict]:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        n = env.params.n_agents
        module = self.module(n)
        index = env._index
        space = env.action_space(env.possible_agents[0])
        # an unsquashed Gaussian's mean may leave the bounds: clipped as the env clips in training
        low, high = space.low, space.high

        def act(obs: dict) -> dict:
            x = np.array(env.engine.obs[0], dtype=np.float32)
            for a, o in obs.items():
                x[index[a]] = o
            # as the TorchRL env lays them out; a GNN finds ("agents", "pos") in the input by
            # name (it is not an observation in the task's spec), an MLP reads only the
            # observation
            group = {"observation": torch.from_numpy(x)[None],
                     "pos": torch.as_tensor(env.positions, dtype=torch.float32)[None],
                     "vel": torch.as_tensor(env.velocities, dtype=torch.float32)[None]}
            td = TensorDict({"agents": TensorDict(group, batch_size=[1, n])}, batch_size=[1])
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                action = np.clip(module(td).get(("agents", "action"))[0].numpy(), low, high)
            return {a: action[index[a]] for a in obs}

        return act


class _silent:
    """Silence BenchMARL's per-run progress bar, torchrl's INFO logs and library warnings."""

    def __enter__(self):
        import benchmarl.experiment.experiment as bexp

        self._bexp, self._tqdm = bexp, bexp.tqdm
        bexp.tqdm = lambda *a, **k: self._tqdm(*a, **{**k, "disable": True})
        self._log = logging.getLogger("torchrl")
        self._level = self._log.level
        self._log.setLevel(logging.WARNING)
        self._warn = warnings.catch_warnings()
        self._warn.__enter__()
        warnings.simplefilter("ignore")
        return self

    def __exit__(self, *exc):
        self._warn.__exit__(*exc)
        self._log.setLevel(self._level)
        self._bexp.tqdm = self._tqdm
        return False


def _train_benchmarl(job: dict, args: Args, run_dir: Path) -> dict:
    """Train one BenchMARL run; returns the policy's state_dict, the curve, the marl-eval JSON."""
    folder = run_dir / "benchmarl"
    shutil.rmtree(folder, ignore_errors=True)  # what an interrupted attempt left
    folder.mkdir(parents=True)
    with _silent():
        exp = _experiment(job["algorithm"], job["model"], job["scenario"], job["task_kwargs"],
                          job["seed"], args, folder, args.frames)
        t0 = time.time()
        exp.run()
        train_s = time.time() - t0
    marl = json.loads((Path(exp.folder_name) / f"{exp.name}.json").read_text())
    run = marl["swarm_marl"][job["scenario"]][exp.algorithm_name][f"seed_{job['seed']}"]
    steps = sorted((v for k, v in run.items() if k.startswith("step_")),
                   key=lambda v: v["step_count"])
    curve = {"frames": [int(s["step_count"]) for s in steps],
             "return": [float(np.mean(s["return"])) for s in steps]}
    # the algorithm key names the model too, so that the card's files merge
    renamed = {"swarm_marl": {job["scenario"]: {f"{job['algorithm']}_{job['model']}": {
        f"seed_{job['seed']}": run}}}}
    return {"state_dict": exp.policy.state_dict(), "train_s": train_s,
            "frames": int(exp.total_frames), "curve": curve, "marl_eval": renamed,
            "benchmarl_folder": str(Path(exp.folder_name).relative_to(run_dir))}


def _load_benchmarl_policy(job: dict, args: Args, run_dir: Path) -> BenchmarlPolicy:
    import torch

    state = torch.load(run_dir / "policy.pt", map_location="cpu", weights_only=True)
    return BenchmarlPolicy(job["label"], job["algorithm"], job["model"], job["scenario"],
                           job["task_kwargs"], state, args)


def _save_torch(path: Path, obj) -> None:
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def _merge_marl_eval(out: Path, names: list[str]) -> Path | None:
    """``marl_eval/all.json``: the marl-eval JSON of the runs ``names`` merged (env → task →
    algorithm → seed)."""
    merged: dict = {}
    files = [p for p in (out / "marl_eval" / f"{n}.json" for n in names) if p.exists()]
    for p in files:
        data = json.loads(p.read_text())
        for env, tasks in data.items():
            for task, algos in tasks.items():
                for algo, seeds in algos.items():
                    merged.setdefault(env, {}).setdefault(task, {}).setdefault(algo, {}).update(seeds)
    return atomic_write_json(merged, out / "marl_eval" / "all.json") if files else None
