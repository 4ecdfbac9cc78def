"""Multi-agent PPO in JAX (IPPO, MAPPO): every seed of a run in one vectorized program.

A single-file trainer in the shape of PureJaxRL's continuous-action PPO and JaxMARL's IPPO/MAPPO
baselines: the rollout (``lax.scan`` over :func:`swarm_marl.jax_env`), GAE and the minibatch
epochs are one jitted update, scanned over a chunk of updates and vectorized over seeds
(``vmap`` within a host device, ``pmap`` across host devices). One policy is shared by every
robot (parameter sharing), with a diagonal Gaussian over the continuous actions; the env clips
the sample into ``[-1, 1]``, the evaluation acts with the clipped mean.

* ``ippo``: the critic sees the robot's own observation (independent PPO).
* ``mappo``: a centralised critic sees the global state, the observations of every robot in
  agent order, and returns one value per robot.

Usage::

    python -m train.jax_ppo --scenario aggregation --algorithm ippo --seeds 0-9 \\
        --max-cycles 200 --env-kwargs '{"max_neighbors": 9}'      # the card's env and budget
    python -m train.evaluate --scenario aggregation --max-cycles 200 \\
        --env-kwargs '{"max_neighbors": 9}' --seeds 20 \\
        --policies local_aggregation,jax:results/jax/runs/aggregation__jax_ippo_mlp__0

Writes one folder per seed in the card's run layout (``train.benchmark``),
``<out>/<scenario>__jax_<algorithm>_mlp__<seed>/``: ``params.npz`` (the actor and critic
weights as numpy arrays, read by :mod:`train.jax_policy`), ``trajectory.npz`` (the positions of
evaluation episode 1000) and ``result.json`` (the run's settings, its training curve and its
evaluation episodes on seeds 1000, 1001, ... with :mod:`train.evaluate`'s metrics), written
atomically and last: a folder with a ``result.json`` is finished, and a rerun with the same
settings skips it. Training runs in ``--chunks`` jitted pieces; after each, the progress bar
moves and a checkpoint of every seed is written atomically (``<out>/.jax_ppo/``), from which
an interrupted run resumes.

Hangs. jaxlib 0.10's CPU LAPACK kernels split a batched factorization over XLA's intra-op
thread pool and block on a counter until the pieces are done, from inside that same pool: when
every worker of the pool (2 on a 2-core machine) runs such a kernel, each waits for pieces no
worker is free to run, and the program never returns, every thread idle. The orthogonal
initialization of the networks is a QR factorization, batched when the initialization is
vmapped over seeds; so the seeds' networks are initialized one after the other
(``lax.map``), one QR per call, and only the training is vmapped (docs/jax.md has the
investigation and the native stacks). A watchdog thread guards every call into XLA: when one
has not returned after ``--watchdog-s`` seconds (later chunks: 20 times the slowest one so
far), it prints what hung, the Python stacks and the workaround, and exits with status
:data:`EXIT_HANG` instead of waiting forever; a rerun resumes from the last checkpoint.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import hashlib
import io
import json
import os
import sys
import threading
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np

from train.common_io import atomic_write, atomic_write_text

__all__ = ["ALGORITHMS", "Args", "EXIT_HANG", "Watchdog", "main", "make_train", "run_name",
           "train_fingerprint"]

ALGORITHMS = ("ippo", "mappo")
MODELS = ("mlp", "deepsets", "equivariant")
#: exit status when the watchdog names a hang
EXIT_HANG = 3
#: first evaluation seed (the card's): evaluation episode i uses seed 1000 + i
EVAL_SEED0 = 1000


@dataclass
class Args:
    """Multi-agent PPO in JAX (IPPO or MAPPO), all seeds in one vectorized program."""

    scenario: str = "aggregation"
    """scenario (swarm_marl.jax_env), or jaxmarl:ENV_ID for a JaxMARL env (e.g.
    jaxmarl:MPE_simple_spread_v3, continuous actions)"""
    algorithm: str = "ippo"
    """ippo (critic on the robot's observation) or mappo (centralised critic on the global
    state: every robot's observation)"""
    seeds: str = "1"
    """training seeds: N (seeds 0..N-1), A-B (e.g. 0-9; one seed: 3-3), or a comma list; they
    train together as one program"""
    total_agent_steps: int = 1_300_000
    """budget per seed in agent-steps (one step of one robot; the card's: 130,000 frames of 10
    robots), rounded up to whole updates"""
    n_agents: int = 10
    """robots per swarm"""
    max_cycles: int | None = None
    """episode length in steps (None: the scenario's default; the card trains with 200)"""
    env_kwargs: str = "{}"
    """JSON dict of scenario parameters, on top of the scenario's LEARNER_PARAMS"""
    n_envs: int = 16
    """swarms stepped side by side per seed"""
    rollout_steps: int = 128
    """steps of each swarm per update (an update learns from n_envs * rollout_steps frames)"""
    epochs: int = 4
    """passes over each rollout"""
    minibatches: int = 64
    """minibatches per pass (each holds rollout frames / minibatches frames, every robot of
    them)"""
    lr: float = 1e-3
    """Adam learning rate"""
    anneal_lr: bool = False
    """decay the learning rate linearly to 0 over the budget"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_eps: float = 0.2
    """PPO ratio clip"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    max_grad_norm: float = 0.5
    """gradient-norm clip, of the policy's and of the critic's gradients apart"""
    normalize_reward: bool = False
    """divide the rewards the critic and the advantages see by the running standard deviation
    of the discounted return (PureJaxRL's NormalizeVecReward; per seed, over every robot that
    acts); the curves and the evaluation keep the raw rewards"""
    model: str = "mlp"
    """policy network (and IPPO's critic): mlp (dense layers on the flat observation) or
    deepsets (a shared encoder per neighbour slot, a masked sum over the slots, a dense head;
    swarm_marl scenarios only), or equivariant (deepsets on rotation-invariant features whose
    action is a weighted sum of the observation's world-frame vectors, e.g. Σ_j α_j (x_j - x_i)
    as the thesis' laws: rotating the scene rotates the action; single-integrator swarm_marl
    scenarios; IPPO's critic is then deepsets)"""
    saturate_mean: bool = False
    """pass the action mean through the norm saturation u tanh(|u|) / |u| (train.jax_policy
    .saturate_norm): a large command keeps its direction at a length below 1, as the thesis'
    saturated laws do (Sec. 4.1), where clipping into the action box turns it towards a
    diagonal"""
    encoder: str = "32,32"
    """hidden layers of the per-slot encoder of deepsets and equivariant (its code is the last
    layer's width)"""
    hidden: str = "64,64"
    """hidden layer sizes of the actor and of the critic"""
    activation: str = "tanh"
    """hidden activation: tanh or relu"""
    log_std_init: float = 0.0
    """initial log standard deviation of the Gaussian policy"""
    bootstrap_truncation: bool = True
    """at a time limit, add gamma * V(last observation) to the reward (SB3's handling of
    truncation) instead of treating the episode end as terminal"""
    chunks: int = 20
    """the budget runs in this many jitted pieces: the progress bar, the checkpoint and the
    watchdog tick once per piece"""
    devices: int = 0
    """host devices the seeds are spread over with pmap (0: one per CPU core, at most one per
    seed; 1: every seed vmapped on one device)"""
    watchdog_s: float = 900.0
    """longest wait for the first chunk (compilation included); later chunks may take 20
    times the slowest one so far, at most this; 0: no watchdog"""
    curve_episodes: int = 10
    """episodes of the deterministic policy (the clipped mean) after every chunk, the same
    episodes each time (jax_env starts drawn from PRNGKey(1000)): the run's evaluation curve
    (``eval_curve``); 0: none"""
    eval_episodes: int = 10
    """evaluation episodes per seed after training (train.evaluate on the numpy env, seeds
    1000, 1001, ...); 0: none"""
    out: str = "results/jax/runs"
    """folder of the run folders"""
    resume: bool = True
    """continue from the checkpoint of an interrupted run with the same settings"""
    progress: bool = True
    """progress bar on the terminal (stderr)"""


# -- settings ---------------------------------------------------------------------------------
#: the fields that change what is trained (the run's fingerprint)
TRAIN_KEYS = ("scenario", "algorithm", "total_agent_steps", "n_envs", "rollout_steps", "epochs",
              "minibatches", "lr", "anneal_lr", "gamma", "gae_lambda", "clip_eps", "vf_coef",
              "ent_coef", "max_grad_norm", "hidden", "activation", "log_std_init",
              "bootstrap_truncation", "chunks")


def _hidden(text: str, name: str = "--hidden") -> tuple[int, ...]:
    sizes = tuple(int(s) for s in text.split(",") if s.strip())
    if not sizes or min(sizes) < 1:
        raise ValueError(f"{name} must be a comma list of positive sizes, got {text!r}")
    return sizes


def check_args(args: Args) -> None:
    """Fail early, naming the parameter, on a setting the trainer cannot run."""
    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm must be one of {ALGORITHMS}, got {args.algorithm!r}")
    for name in ("total_agent_steps", "n_agents", "n_envs", "rollout_steps", "epochs",
                 "minibatches", "chunks"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    frames = args.n_envs * args.rollout_steps
    if frames % args.minibatches:
        raise ValueError(f"--minibatches ({args.minibatches}) must divide the frames of a rollout, "
                         f"n_envs * rollout_steps = {frames}")
    if args.model not in MODELS:
        raise ValueError(f"--model must be one of {MODELS}, got {args.model!r}")
    if args.activation not in ("tanh", "relu"):
        raise ValueError(f"--activation must be tanh or relu, got {args.activation!r}")
    if not (0 < args.gamma <= 1 and 0 <= args.gae_lambda <= 1):
        raise ValueError(f"--gamma must be in (0, 1] and --gae-lambda in [0, 1], got {args.gamma}, "
                         f"{args.gae_lambda}")
    if args.lr <= 0 or args.clip_eps <= 0 or args.max_grad_norm <= 0:
        raise ValueError("--lr, --clip-eps and --max-grad-norm must be > 0")
    if args.devices < 0 or args.watchdog_s < 0 or args.eval_episodes < 0 or \
            args.curve_episodes < 0:
        raise ValueError("--devices, --watchdog-s, --eval-episodes and --curve-episodes must be "
                         f">= 0, got {args.devices}, {args.watchdog_s}, {args.eval_episodes}, "
                         f"{args.curve_episodes}")
    _hidden(args.hidden)
    _hidden(args.encoder, "--encoder")
    if not isinstance(json.loads(args.env_kwargs), dict):
        raise ValueError(f"--env-kwargs must be a JSON dict, got {args.env_kwargs!r}")


def updates_per_chunk(args: Args, n_agents: int) -> tuple[int, int]:
    """``(updates per chunk, chunks)``: at most ``args.chunks`` chunks of the same number of
    updates, the budget rounded up to whole updates (and by less than a chunk to whole chunks)."""
    per_update = args.n_envs * args.rollout_steps * n_agents
    updates = -(-args.total_agent_steps // per_update)
    per_chunk = -(-updates // min(args.chunks, updates))
    return per_chunk, -(-updates // per_chunk)


def task_kwargs(args: Args) -> dict[str, Any]:
    """The scenario parameters of training: the scenario's ``LEARNER_PARAMS``, ``n_agents``,
    ``max_cycles`` (when given) and ``--env-kwargs`` on top."""
    kw: dict[str, Any] = {}
    if not args.scenario.startswith("jaxmarl:"):
        from swarm_marl.scenarios import get_scenario

        kw.update(get_scenario(args.scenario).LEARNER_PARAMS)
    kw["n_agents"] = args.n_agents
    if args.max_cycles is not None:
        kw["max_cycles"] = args.max_cycles
    kw.update(json.loads(args.env_kwargs))
    return kw


def run_name(scenario: str, algorithm: str, seed: int, model: str = "mlp") -> str:
    """The card's run-folder name: ``<scenario>__jax_<algorithm>_<model>__<seed>``."""
    return f"{scenario.replace(':', '_')}__jax_{algorithm}_{model}__{seed}"


def make_env(args: Args):
    """The JaxMARL-style env of ``args.scenario`` with :func:`task_kwargs`."""
    kw = task_kwargs(args)
    if args.scenario.startswith("jaxmarl:"):
        import contextlib

        with contextlib.redirect_stdout(io.StringIO()):
            import jaxmarl
        kw = {k: v for k, v in kw.items() if k not in ("n_agents", "max_cycles")}
        if args.scenario.split(":", 1)[1].startswith("MPE_"):
            kw.setdefault("action_type", "Continuous")
            kw.setdefault("num_agents", args.n_agents)
            if args.max_cycles is not None:
                kw.setdefault("max_steps", args.max_cycles)
        return jaxmarl.make(args.scenario.split(":", 1)[1], **kw)
    from swarm_marl.jax import jax_env

    return jax_env(args.scenario, **kw)


# -- the algorithm ------------------------------------------------------------------------------
class Runner(NamedTuple):
    """Everything one seed carries from update to update (a pytree of arrays)."""

    params: Any            # {"actor": ..., "log_std": (A,), "critic": ...}
    opt_state: Any
    env_state: Any         # (E, ...) one state per swarm
    obs: Any               # (E, N, D)
    active: Any            # (E, N) robots whose episode goes on
    ep_return: Any         # (E,) return so far of each swarm's episode (mean over robots)
    key: Any
    update: Any            # updates done
    reward_norm: Any = None  # --normalize-reward: RewardNorm, else None (no leaves)


class RewardNorm(NamedTuple):
    """The running statistics of ``--normalize-reward`` (one seed)."""

    ret: Any    # (E, N) discounted return so far of each robot's episode
    mean: Any   # () running mean of ret over the robot-steps that acted
    var: Any    # () running variance
    count: Any  # () robot-steps counted


def merge_moments(mean, var, count, b_mean, b_var, b_count):
    """Mean, (population) variance and count of two samples from theirs (Chan et al.'s
    parallel update, as PureJaxRL's running normalizers): ``--normalize-reward``'s running
    statistics after one more batch. Works on numpy and jax arrays alike."""
    total = count + b_count
    delta = b_mean - mean
    new_mean = mean + delta * b_count / total
    new_var = (var * count + b_var * b_count + delta ** 2 * count * b_count / total) / total
    return new_mean, new_var, total


class Transition(NamedTuple):
    obs: Any        # (E, N, D)
    action: Any     # (E, N, A) the unclipped Gaussian sample
    log_prob: Any   # (E, N)
    value: Any      # (E, N)
    reward: Any     # (E, N) with gamma * V(last observation) added at a time limit
    done: Any       # (E, N) the robot's episode ended with this step
    active: Any     # (E, N) the robot acted in this step
    ep_end: Any     # (E,) the swarm's episode ended with this step
    ep_return: Any  # (E,) the ended episode's return (mean over robots)


def _where_swarm(end, new, old):
    """``new`` for the swarms whose episode ended (``end``: ``(E,)``), else ``old``."""
    import jax.numpy as jnp

    return jnp.where(end.reshape(end.shape + (1,) * (new.ndim - end.ndim)), new, old)


def make_train(args: Args, env, seed_axis: str | None = None) -> dict[str, Any]:
    """The pure functions of one seed's training: ``init(key) -> Runner`` and
    ``chunk(runner) -> (runner, metrics)`` (``updates`` PPO updates; metrics stacked over
    them), plus the networks and sizes (``actor``, ``critic``, ``obs_dim``, ...).

    ``seed_axis``: the name of the vmap axis over seeds that ``chunk`` runs under (see
    :func:`over_seeds`), or None for one seed."""
    import distrax
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
    import optax

    from train.jax_policy import saturate_norm

    agents = list(env.agents)
    n = len(agents)
    space = env.action_space(agents[0])
    act_dim = int(np.prod(space.shape))
    low = jnp.broadcast_to(jnp.asarray(space.low, jnp.float32), (act_dim,))
    high = jnp.broadcast_to(jnp.asarray(space.high, jnp.float32), (act_dim,))
    obs_dim = int(np.prod(env.observation_space(agents[0]).shape))
    hidden = _hidden(args.hidden)
    act_fn = {"tanh": nn.tanh, "relu": nn.relu}[args.activation]
    mappo = args.algorithm == "mappo"
    E, T = args.n_envs, args.rollout_steps
    per_chunk, chunks = updates_per_chunk(args, n)
    n_updates = per_chunk * chunks
    mb_frames = E * T // args.minibatches

    class MLP(nn.Module):
        """Dense layers with orthogonal init (PureJaxRL's), ``act_fn`` between them."""

        sizes: tuple[int, ...]
        out: int
        out_scale: float

        @nn.compact
        def __call__(self, x):
            for h in self.sizes:
                x = act_fn(nn.Dense(h, kernel_init=nn.initializers.orthogonal(np.sqrt(2)),
                                    bias_init=nn.initializers.zeros)(x))
            return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_scale),
                            bias_init=nn.initializers.zeros)(x)

    def encode_pool(h, mask, g: int):
        """Slot group ``g`` through its shared encoder (``--encoder`` layers; called inside a
        module's compact call, whose parameters they become): the codes ``(..., K, C)`` and
        their sum over the filled slots divided by K (:func:`train.jax_policy._encode_pool`)."""
        for j, size in enumerate(encoder):
            h = act_fn(nn.Dense(size, kernel_init=nn.initializers.orthogonal(np.sqrt(2)),
                                bias_init=nn.initializers.zeros, name=f"encoder_{g}_Dense_{j}")(h))
        return h, jnp.sum(h * mask[..., None], axis=-2) / mask.shape[-1]

    class DeepSets(nn.Module):
        """``--model deepsets``: each slot group's slots (e.g. the visible neighbours) through
        one shared encoder per group (``--encoder`` layers), a masked sum over the slots divided
        by K, then the own features and the pooled codes through an :class:`MLP` head of
        ``sizes`` (a sum over neighbours of one pair function, as in the thesis' laws; it
        ignores the slots' order and what the empty slots hold)."""

        sizes: tuple[int, ...]
        out: int
        out_scale: float

        @nn.compact
        def __call__(self, x):
            parts = [x[..., groups.own]]
            for g, (idx, mask) in enumerate(zip(groups.slots, groups.masks)):
                parts.append(encode_pool(x[..., idx], x[..., mask], g)[1])
            return MLP(self.sizes, self.out, self.out_scale, name="head")(
                jnp.concatenate(parts, axis=-1))

    class Equivariant(nn.Module):
        """``--model equivariant``: the slots' rotation-invariant features (lengths and dot
        products of the vectors, the scalars; :func:`train.jax_policy.equivariant_inputs`)
        through one shared encoder per group, pooled as in :class:`DeepSets`; the robot's
        invariants and the pooled codes through a trunk of ``sizes``; from it one coefficient
        per own vector, and from each slot's code with the trunk's output one per slot vector;
        the mean is their weighted sum of the vectors (:func:`~train.jax_policy
        .equivariant_combine`), so rotating or reflecting the scene rotates the action."""

        sizes: tuple[int, ...]
        out: int
        out_scale: float

        @nn.compact
        def __call__(self, x):
            from train.jax_policy import equivariant_combine, equivariant_inputs

            own_inv, slot_inv, own_vec, slot_vec, masks = equivariant_inputs(jnp, vgroups, x)
            codes, parts = [], [own_inv]
            for g, (h, m) in enumerate(zip(slot_inv, masks)):
                code, pooled = encode_pool(h, m, g)
                codes.append(code)
                parts.append(pooled)
            z = jnp.concatenate(parts, axis=-1)
            for i, size in enumerate(self.sizes):
                z = act_fn(nn.Dense(size, kernel_init=nn.initializers.orthogonal(np.sqrt(2)),
                                    bias_init=nn.initializers.zeros, name=f"trunk_Dense_{i}")(z))
            n_own = own_vec.shape[-2]
            own_coef = (nn.Dense(n_own, kernel_init=nn.initializers.orthogonal(self.out_scale),
                                 bias_init=nn.initializers.zeros, name="own_out")(z)
                        if n_own else jnp.zeros(z.shape[:-1] + (0,)))
            slot_coef = []
            for g, (h, v) in enumerate(zip(codes, slot_vec)):
                if not v.shape[-2]:
                    slot_coef.append(jnp.zeros(h.shape[:-1] + (0,)))
                    continue
                zz = jnp.broadcast_to(z[..., None, :], h.shape[:-1] + z.shape[-1:])
                slot_coef.append(MLP(self.sizes[-1:], v.shape[-2], self.out_scale,
                                     name=f"pair_{g}")(jnp.concatenate([h, zz], axis=-1)))
            return equivariant_combine(jnp, own_coef, slot_coef, own_vec, slot_vec, masks)

    groups = vgroups = None
    net = MLP
    if args.model in ("deepsets", "equivariant"):
        from train.jax_policy import slot_groups, vector_groups

        layout = getattr(env, "observation_layout", None)
        if layout is None:
            raise ValueError(f"--model {args.model} needs a swarm_marl scenario (its observation "
                             f"layout names the slots); {args.scenario} has none: use --model mlp")
        groups, encoder = slot_groups(layout), _hidden(args.encoder, "--encoder")
        net = DeepSets
        if args.model == "equivariant":
            dim = env.params.dim
            if env.params.dynamics != "single_integrator" or act_dim != dim:
                raise ValueError("--model equivariant needs single-integrator dynamics (an "
                                 "action that is a world-frame velocity); "
                                 f"{args.scenario} has dynamics={env.params.dynamics!r}: use "
                                 "--model deepsets")
            vgroups = vector_groups(layout, dim)
    actor = (Equivariant if vgroups is not None else net)(hidden, act_dim, 0.01)
    # IPPO: V(o_i) per robot (the actor's architecture; deepsets for equivariant, a value being
    # invariant); MAPPO: an MLP on V(o_1, ..., o_N) -> one value per robot
    critic = MLP(hidden, n, 1.0) if mappo else net(hidden, 1, 1.0)

    def policy(params, obs):
        """Mean and log-std of the Gaussian over actions, ``(..., N, A)``."""
        mean = actor.apply(params["actor"], obs)
        return (saturate_norm(jnp, mean) if args.saturate_mean else mean), params["log_std"]

    def values(params, obs):
        """``(..., N)`` values of ``obs`` ``(..., N, D)``."""
        if mappo:
            return critic.apply(params["critic"], obs.reshape(obs.shape[:-2] + (n * obs_dim,)))
        return critic.apply(params["critic"], obs)[..., 0]

    def pi(mean, log_std):
        """The diagonal Gaussian policy (distrax, as in PureJaxRL's continuous PPO)."""
        return distrax.MultivariateNormalDiag(mean, jnp.broadcast_to(jnp.exp(log_std),
                                                                     mean.shape))

    def log_prob(action, mean, log_std):
        return pi(mean, log_std).log_prob(action)

    def schedule(count):
        done = count // (args.epochs * args.minibatches)
        return args.lr * (1.0 - done / n_updates) if args.anneal_lr else args.lr

    # one Adam per network, each with its own gradient-norm clip (JaxMARL's MAPPO keeps
    # separate train states): under one global norm the critic's gradient, large while the
    # values are far off, would shrink the policy's
    def adam():
        return optax.chain(optax.clip_by_global_norm(args.max_grad_norm),
                           optax.adam(schedule, eps=1e-5))

    tx = optax.multi_transform(
        {"policy": adam(), "critic": adam()},
        lambda p: {"actor": jax.tree.map(lambda _: "policy", p["actor"]), "log_std": "policy",
                   "critic": jax.tree.map(lambda _: "critic", p["critic"])})

    def stack(d):
        return jnp.stack([d[a] for a in agents], axis=-2 if d[agents[0]].ndim else -1)

    def step_stacked(key, state, action):
        """One swarm's step without reset, on ``(N, ...)`` arrays: ``(obs, state, reward,
        dones, infos)`` (``dones`` the env's dict, with ``"__all__"``)."""
        obs, state, rew, dones, infos = env.step_env(
            key, state, {a: action[i] for i, a in enumerate(agents)})
        return stack(obs), state, stack(rew), dones, infos

    def env_step(key, state, action):
        """One swarm's step, without reset: ``(last obs, state, reward, done, truncated,
        ep_end)``."""
        obs, state, rew, dones, infos = step_stacked(key, state, action)
        done = stack(dones)
        truncated = infos["truncated"] if "truncated" in infos else jnp.zeros_like(done)
        return obs, state, rew, done, truncated & args.bootstrap_truncation, dones["__all__"]

    def reset(key):
        obs, state = env.reset(key)
        return stack(obs), state

    v_env_step, v_reset = jax.vmap(env_step), jax.vmap(reset)

    def init(key):
        k_actor, k_critic, k_env, key = jax.random.split(key, 4)
        params = {"actor": actor.init(k_actor, jnp.zeros((obs_dim,))),
                  "log_std": jnp.full((act_dim,), args.log_std_init, jnp.float32),
                  "critic": critic.init(k_critic, jnp.zeros(((n * obs_dim) if mappo else obs_dim,)))}
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_env, E))
        norm = (RewardNorm(jnp.zeros((E, n)), jnp.float32(0.0), jnp.float32(1.0),
                           jnp.float32(1e-4)) if args.normalize_reward else None)
        return Runner(params, tx.init(params), env_state, stack(obs), jnp.ones((E, n), bool),
                      jnp.zeros((E,)), key, jnp.int32(0), norm)

    def rollout_step(runner: Runner, _):
        key, k_act, k_env, k_reset = jax.random.split(runner.key, 4)
        mean, log_std = policy(runner.params, runner.obs)
        action = pi(mean, log_std).sample(seed=k_act)
        last, env_state, reward, done, truncated, end = v_env_step(
            jax.random.split(k_env, E), runner.env_state, jnp.clip(action, low, high))
        # Auto-reset. A reset costs twice a step (the connected start is a rejection loop), so
        # new starts (and the values of the last observations, for the truncation bootstrap)
        # are computed only in the steps where an episode ended: a real branch, also under
        # the vmap over seeds, whose seeds share the flag (seed_axis).
        any_end = jnp.any(end)
        if seed_axis is not None:
            any_end = jax.lax.psum(any_end.astype(jnp.int32), seed_axis) > 0
        fresh_obs, fresh_state, last_value = jax.lax.cond(
            any_end,
            lambda: (*v_reset(jax.random.split(k_reset, E)), values(runner.params, last)),
            lambda: (last, env_state, jnp.zeros((E, n))))
        pick = partial(_where_swarm, end)
        env_state = jax.tree.map(pick, fresh_state, env_state)
        ep_return = runner.ep_return + jnp.sum(reward * runner.active, -1) / n
        boot = jnp.where(truncated, args.gamma * last_value, 0.0)
        norm, scaled = runner.reward_norm, reward
        if args.normalize_reward:  # the running std of the discounted return (Welford, merged)
            ret = norm.ret * args.gamma + reward
            w = runner.active.astype(jnp.float32)
            b_count = jnp.maximum(w.sum(), 1.0)
            b_mean = jnp.sum(ret * w) / b_count
            b_var = jnp.sum((ret - b_mean) ** 2 * w) / b_count
            new_mean, new_var, total = merge_moments(norm.mean, norm.var, norm.count,
                                                     b_mean, b_var, b_count)
            norm = RewardNorm(jnp.where(done, 0.0, ret), new_mean, new_var, total)
            scaled = reward / jnp.sqrt(new_var + 1e-8)
        tr = Transition(runner.obs, action, log_prob(action, mean, log_std),
                        values(runner.params, runner.obs), scaled + boot, done, runner.active,
                        end, ep_return)
        active = jnp.where(end[:, None], True, ~done)
        runner = runner._replace(env_state=env_state, obs=pick(fresh_obs, last), active=active,
                                 ep_return=jnp.where(end, 0.0, ep_return), key=key,
                                 reward_norm=norm)
        return runner, tr

    def gae(traj: Transition, last_value):
        def back(carry, tr):
            adv, next_value = carry
            delta = tr.reward + args.gamma * next_value * (1 - tr.done) - tr.value
            adv = delta + args.gamma * args.gae_lambda * (1 - tr.done) * adv
            return (adv, tr.value), adv

        _, adv = jax.lax.scan(back, (jnp.zeros_like(last_value), last_value), traj, reverse=True)
        return adv, adv + traj.value

    def loss_fn(params, mb):
        traj, adv, target = mb
        mean, log_std = policy(params, traj.obs)
        lp = log_prob(traj.action, mean, log_std)
        w = traj.active.astype(jnp.float32)
        count = jnp.maximum(w.sum(), 1.0)
        adv_mean = jnp.sum(adv * w) / count
        adv_std = jnp.sqrt(jnp.sum((adv - adv_mean) ** 2 * w) / count)
        adv = (adv - adv_mean) / (adv_std + 1e-8)
        ratio = jnp.exp(lp - traj.log_prob)
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - args.clip_eps, 1 + args.clip_eps) * adv)
        vf = 0.5 * (values(params, traj.obs) - target) ** 2
        entropy = pi(jnp.zeros_like(log_std), log_std).entropy()
        pg, vf = jnp.sum(pg * w) / count, jnp.sum(vf * w) / count
        approx_kl = jnp.sum(((ratio - 1) - (lp - traj.log_prob)) * w) / count
        total = pg + args.vf_coef * vf - args.ent_coef * entropy
        return total, {"policy_loss": pg, "value_loss": vf, "entropy": entropy,
                       "approx_kl": approx_kl}

    def update(runner: Runner, _):
        runner, traj = jax.lax.scan(rollout_step, runner, None, T)
        adv, target = gae(traj, values(runner.params, runner.obs))

        def epoch(carry, _):
            params, opt_state, key = carry
            key, k_perm = jax.random.split(key)
            # (T, E, ...) -> frames (T * E, ...) -> shuffled minibatches of frames
            perm = jax.random.permutation(k_perm, T * E)
            batch = jax.tree.map(
                lambda x: x.reshape((T * E,) + x.shape[2:])[perm].reshape(
                    (args.minibatches, mb_frames) + x.shape[2:]), (traj, adv, target))

            def minibatch(carry, mb):
                params, opt_state = carry
                grads, info = jax.grad(loss_fn, has_aux=True)(params, mb)
                upd, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, upd), opt_state), info

            (params, opt_state), info = jax.lax.scan(minibatch, (params, opt_state), batch)
            return (params, opt_state, key), info

        key, k_epochs = jax.random.split(runner.key)
        (params, opt_state, _), info = jax.lax.scan(
            epoch, (runner.params, runner.opt_state, k_epochs), None, args.epochs)
        ends = traj.ep_end.sum()
        metrics = {k: v.mean() for k, v in info.items()}
        metrics["episodes"] = ends
        metrics["episode_return"] = jnp.where(
            ends > 0, jnp.sum(traj.ep_return * traj.ep_end) / jnp.maximum(ends, 1), jnp.nan)
        runner = runner._replace(params=params, opt_state=opt_state, key=key,
                                 update=runner.update + 1)
        return runner, metrics

    def chunk(runner: Runner):
        return jax.lax.scan(update, runner, None, per_chunk)

    horizon = int(getattr(env, "max_cycles", 0) or getattr(env, "max_steps", 0))
    if args.curve_episodes and horizon < 1:
        raise ValueError(f"--curve-episodes needs an env with an episode length (max_cycles or "
                         f"max_steps); {args.scenario} has none: use --curve-episodes 0")

    def evaluate(params, key):
        """The evaluation curve's point: the deterministic policy (the clipped mean, as the
        card evaluates) on ``--curve-episodes`` episodes started from ``key``, each run to its
        end (``horizon`` steps at most, nothing counted after it). Returns their mean
        ``return`` (per robot, as the training curve's), ``success`` (the criterion on the
        last step) and ``cost`` (robot-steps, as train.evaluate's). A pure function of
        ``params``: training does not see it, its key is its own."""
        C = max(args.curve_episodes, 1)
        obs, state = jax.vmap(reset)(jax.random.split(key, C))

        def one(k, state, action):
            o, state, rew, dones, infos = step_stacked(k, state, action)
            cost = infos["cost"] if "cost" in infos else jnp.zeros((n,))
            success = infos["success"][0] if "success" in infos else jnp.asarray(False)
            return o, state, rew, dones["__all__"], jnp.sum(cost), success

        def step(carry, k):
            obs, state, ended, ret, cost, success = carry
            mean, _ = policy(params, obs)
            obs, state, rew, end, c, ok = jax.vmap(one)(jax.random.split(k, C), state,
                                                        jnp.clip(mean, low, high))
            live = ~ended
            ret = ret + jnp.where(live, rew.sum(-1) / n, 0.0)
            cost = cost + jnp.where(live, c, 0.0)
            success = jnp.where(live & end, ok, success)
            return (obs, state, ended | end, ret, cost, success), None

        zeros = jnp.zeros((C,))
        carry = (obs, state, jnp.zeros((C,), bool), zeros, zeros, jnp.zeros((C,), bool))
        _, _, _, ret, cost, success = jax.lax.scan(
            step, carry, jax.random.split(jax.random.fold_in(key, 1), horizon))[0]
        return {"curve_return": ret.mean(), "curve_success": success.mean(),
                "curve_cost": cost.mean()}

    return {"init": init, "chunk": chunk, "evaluate": evaluate, "actor": actor, "critic": critic,
            "policy": policy,
            "values": values, "obs_dim": obs_dim, "act_dim": act_dim, "n_agents": n,
            "action_low": np.asarray(low), "action_high": np.asarray(high),
            "updates_per_chunk": per_chunk, "chunks": chunks, "groups": groups,
            "vector_groups": vgroups,
            "agent_steps_per_update": E * T * n}


# -- the watchdog -------------------------------------------------------------------------------
class Watchdog:
    """Names a wait on the device that never returns, instead of waiting forever.

    ``with dog.watch("what", limit_s):`` arms it around one blocking call; a background thread
    that sees the call still running after ``limit_s`` prints the message (what hung, for how
    long, the Python stacks, the workaround) to stderr and ends the process with
    :data:`EXIT_HANG` (``os._exit``: a thread wedged inside XLA cannot be interrupted).
    """

    def __init__(self, hint: str = "", exit_code: int = EXIT_HANG, stream=None) -> None:
        self.hint, self.exit_code = hint, exit_code
        self.stream = stream
        self._lock = threading.Lock()
        self._armed: tuple[str, float, float] | None = None
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="jax_ppo-watchdog", daemon=True)
        self._thread.start()

    class _Watch:
        def __init__(self, dog: Watchdog, what: str, limit_s: float) -> None:
            self.dog, self.what, self.limit_s = dog, what, limit_s

        def __enter__(self):
            if self.limit_s > 0:
                with self.dog._lock:
                    self.dog._armed = (self.what, time.monotonic(), self.limit_s)
                self.dog._wake.set()
            return self

        def __exit__(self, *exc):
            with self.dog._lock:
                self.dog._armed = None
            return False

    def watch(self, what: str, limit_s: float) -> Watchdog._Watch:
        """A context manager that arms the watchdog for ``limit_s`` seconds (0: not at all)."""
        return self._Watch(self, what, limit_s)

    def _run(self) -> None:
        while True:
            with self._lock:
                armed = self._armed
            if armed is None:
                self._wake.wait(1.0)
                self._wake.clear()
                continue
            what, t0, limit = armed
            waited = time.monotonic() - t0
            if waited < limit:
                time.sleep(min(1.0, limit - waited))
                continue
            self._fire(what, waited)

    def _fire(self, what: str, waited: float) -> None:
        stream = self.stream or sys.stderr
        msg = (f"\njax_ppo: HANG: {what} has not returned after {waited:.0f} s, with no "
               f"progress. This is the XLA CPU hang seen when a jitted program that runs "
               f"several seeds never returns from block_until_ready (every thread idle; "
               f"docs/jax.md). {self.hint}\n")
        stream.write(msg)
        stream.write("Python stacks at the hang:\n")
        stream.flush()
        try:
            faulthandler.dump_traceback(file=stream, all_threads=True)
        except (ValueError, io.UnsupportedOperation):  # a stream without a file descriptor
            pass
        stream.flush()
        os._exit(self.exit_code)


# -- vectorizing over seeds -------------------------------------------------------------------
def setup_devices(devices: int, n_seeds: int) -> int:
    """Ask XLA for host CPU devices before its backend starts; returns how many the seeds will
    be spread over (``devices``; 0: one per core, at most one per seed). Once JAX has started
    (e.g. inside another program) the devices it has are used."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    want = devices or min(cores or 1, n_seeds)
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", want)
    except RuntimeError:  # the backend is up already: its devices stay
        pass
    return max(1, min(want, len(jax.devices("cpu"))))


#: the vmap axis over seeds (make_train's seed_axis)
SEED_AXIS = "seeds"


def over_seeds(fns: dict[str, Any]) -> tuple[Callable, Callable, Callable]:
    """``init``, ``chunk`` and ``evaluate`` (of ``make_train(..., seed_axis=SEED_AXIS)``) over
    a leading axis of seeds (``evaluate(runners, key)``: every seed's policy on the same
    episodes).

    ``chunk`` and ``evaluate`` are vmapped; ``init`` runs the seeds one after the other
    (``lax.map``): vmapped, the orthogonal initialization would be one batched QR
    factorization, the jaxlib 0.10 CPU kernel that can deadlock XLA's thread pool (see the
    module docstring).
    """
    import jax

    return (lambda keys: jax.lax.map(fns["init"], keys)), \
        jax.vmap(fns["chunk"], axis_name=SEED_AXIS), \
        jax.vmap(lambda runner, key: fns["evaluate"](runner.params, key), in_axes=(0, None))


def _fingerprint(args: Args, kw: dict, seed: int) -> dict:
    fp = {k: getattr(args, k) for k in TRAIN_KEYS}
    fp.update(task_kwargs=kw, seed=seed, model=args.model)
    if args.model != "mlp":
        fp["encoder"] = args.encoder
    if args.saturate_mean:  # absent when off: runs trained before the option keep their print
        fp["saturate_mean"] = True
    if args.normalize_reward:  # absent when off, as saturate_mean
        fp["normalize_reward"] = True
    if args.curve_episodes:  # the run's record holds its evaluation curve
        fp["curve_episodes"] = args.curve_episodes
    return fp


def train_fingerprint(args: Args, seed: int) -> dict:
    """The ``train_fp`` a finished run of ``seed`` records (a rerun with an equal one skips it);
    train.benchmark computes it to know which of its JAX runs are trained."""
    return _fingerprint(args, task_kwargs(args), seed)


def _ckpt_path(args: Args, seeds: list[int], kw: dict) -> Path:
    fps = [_fingerprint(args, kw, s) for s in seeds]
    digest = hashlib.sha1(json.dumps(fps, sort_keys=True).encode()).hexdigest()[:12]
    group = run_name(args.scenario, args.algorithm, "group", args.model)
    return Path(args.out) / ".jax_ppo" / f"{group}_{digest}.npz"


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def _flat_params(tree, prefix: str) -> dict[str, np.ndarray]:
    """``{"prefix/Dense_0/kernel": array, ...}`` of a flax parameter tree."""
    out = {}
    for k, v in tree.items():
        key = f"{prefix}/{k}"
        if isinstance(v, dict) or hasattr(v, "items"):
            out.update(_flat_params(v, key))
        else:
            out[key] = np.asarray(v)
    return out


def save_params(path: Path, params, meta: dict) -> None:
    """The actor's and the critic's weights as numpy arrays plus the architecture
    (:mod:`train.jax_policy` reads them back without JAX)."""
    arrays = {**_flat_params(params["actor"]["params"], "actor"),
              **_flat_params(params["critic"]["params"], "critic"),
              "log_std": np.asarray(params["log_std"])}
    arrays.update({f"meta/{k}": np.asarray(v) for k, v in meta.items()})
    _save_npz(path, arrays)


# -- main -----------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> list[dict]:
    from train.cli import parse_args
    from train.evaluate import _parse_seeds

    args = parse_args(Args, argv, description=__doc__.split("\n\n")[0])
    check_args(args)
    seeds = _parse_seeds(args.seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must name distinct seeds (N: seeds 0..N-1; A-B; one seed: "
                         f"A-A), got {args.seeds!r}")
    kw = task_kwargs(args)
    out = Path(args.out)

    # -- skip the seeds already trained with these settings ---------------------------------
    todo = []
    results: dict[int, dict] = {}
    for s in seeds:
        path = out / run_name(args.scenario, args.algorithm, s, args.model) / "result.json"
        old = json.loads(path.read_text()) if path.exists() else None
        if old is not None and old.get("train_fp") == _fingerprint(args, kw, s):
            results[s] = old
        else:
            todo.append(s)
    if not todo:
        print(f"jax_ppo: every seed of {seeds} is trained already in {out}", file=sys.stderr)
        return [results[s] for s in seeds]

    # -- devices: must be settled before JAX starts ---------------------------------------------
    n_dev = setup_devices(args.devices, len(todo))
    import jax
    import jax.numpy as jnp

    env = make_env(args)
    fns = make_train(args, env, seed_axis=SEED_AXIS)
    per_dev = -(-len(todo) // n_dev)
    padded = todo + [todo[-1]] * (per_dev * n_dev - len(todo))  # pads are dropped at the end

    # -- seeding: the seed alone fixes a run --------------------------------------------------
    keys = jnp.stack([jax.random.PRNGKey(s) for s in padded]).reshape(n_dev, per_dev, -1)
    devs = jax.devices("cpu")[:n_dev]
    init_seeds, chunk_seeds, eval_seeds = over_seeds(fns)
    init = jax.pmap(init_seeds, devices=devs)
    chunk = jax.pmap(chunk_seeds, devices=devs, donate_argnums=0)
    curve_eval = jax.pmap(eval_seeds, devices=devs, in_axes=(0, None))
    curve_key = jax.random.PRNGKey(EVAL_SEED0)

    hint = (f"It ran {per_dev} seed(s) per device on {n_dev} device(s). A kernel that waits on "
            f"XLA's CPU thread pool from inside it (jaxlib 0.10's batched LAPACK kernels) is the "
            f"known cause: run one seed per device (--devices {len(todo)}), or a jaxlib that runs "
            f"them inline. Rerunning the same command resumes from the last checkpoint.")
    dog = Watchdog(hint) if args.watchdog_s > 0 else None

    def wait(what: str, limit: float, fn: Callable[[], Any]) -> Any:
        if dog is None:
            return fn()
        with dog.watch(what, limit):
            return fn()

    ckpt = _ckpt_path(args, todo, kw)
    # every call into XLA is watched: compilation, dispatch and the wait for the result
    runner = wait("init (compilation and first call)", args.watchdog_s,
                  lambda: jax.block_until_ready(init(keys)))
    history: list[dict[str, np.ndarray]] = []
    start_chunk = 0
    if args.resume and ckpt.exists():
        saved = np.load(ckpt)
        leaves, treedef = jax.tree.flatten(runner)
        if int(saved["n_leaves"]) == len(leaves):
            # numpy leaves with the (device, seed) leading axes: pmap shards them
            runner = jax.tree.unflatten(treedef, [saved[f"leaf_{i}"] for i in range(len(leaves))])
            start_chunk = int(saved["chunk"])
            history = [{k[len(f"hist_{c}_"):]: saved[k] for k in saved.files
                        if k.startswith(f"hist_{c}_")} for c in range(start_chunk)]
            print(f"jax_ppo: resuming {ckpt.name} after chunk {start_chunk}", file=sys.stderr)
    total_chunks = fns["chunks"]
    steps_per_chunk = fns["updates_per_chunk"] * fns["agent_steps_per_update"]
    bar = _progress(args, total_chunks * steps_per_chunk, start_chunk * steps_per_chunk,
                    f"jax_{args.algorithm} {args.scenario} seeds {todo}")
    t_train = time.time()
    chunk_s: list[float] = []
    trained = (total_chunks - start_chunk) * steps_per_chunk * len(todo)  # this invocation
    for c in range(start_chunk, total_chunks):
        t0 = time.time()
        # the first chunk compiles; later ones may take 20 times the slowest so far
        limit = args.watchdog_s if not chunk_s else min(args.watchdog_s, max(60.0, 20 * max(chunk_s)))
        runner, metrics = wait(f"chunk {c + 1}/{total_chunks} (dispatch and block_until_ready)",
                               limit, lambda r=runner: jax.block_until_ready(chunk(r)))
        if args.curve_episodes:
            point = wait(f"evaluation curve after chunk {c + 1}", limit,
                         lambda r=runner: jax.block_until_ready(curve_eval(r, curve_key)))
            metrics = {**metrics, **{k: v[..., None] for k, v in point.items()}}
        leaves = wait("checkpoint (device_get)", limit,
                      lambda r=runner, m=metrics: jax.device_get((jax.tree.leaves(r), m)))
        chunk_s.append(time.time() - t0)
        leaves, metrics = leaves
        history.append({k: np.asarray(v) for k, v in metrics.items()})
        last = history[-1]["episode_return"][..., -1]
        if bar is not None:
            bar.update(steps_per_chunk)
            post = f"return {np.nanmean(last):.2f}" if np.isfinite(last).any() else ""
            if args.curve_episodes:
                post += f" eval {np.mean(history[-1]['curve_return']):.2f}"
            bar.set_postfix_str(post.strip())
        # checkpoint: every seed's runner and the curve so far
        arrays = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves)}
        arrays.update({f"hist_{k}_{name}": v for k, h in enumerate(history) for name, v in h.items()})
        arrays.update(n_leaves=np.asarray(len(leaves)), chunk=np.asarray(c + 1))
        _save_npz(ckpt, arrays)
    if bar is not None:
        bar.close()
    wall = time.time() - t_train

    # -- per seed: params, evaluation, result.json (last) ----------------------------------------
    params = jax.device_get(runner.params)
    meta = {"algorithm": args.algorithm, "model": args.model, "hidden": args.hidden,
            "encoder": args.encoder, "saturate_mean": args.saturate_mean,
            "activation": args.activation,
            "obs_dim": fns["obs_dim"], "act_dim": fns["act_dim"], "n_agents": fns["n_agents"],
            "action_low": fns["action_low"], "action_high": fns["action_high"]}
    if fns["groups"] is not None:
        g = fns["groups"]
        meta.update({"own_idx": g.own, "groups": len(g.slots),
                     **{f"slot_idx_{i}": x for i, x in enumerate(g.slots)},
                     **{f"mask_idx_{i}": x for i, x in enumerate(g.masks)}})
    if fns["vector_groups"] is not None:
        v = fns["vector_groups"]
        meta.update({"own_vec_idx": v.own_vec, "own_scalar_idx": v.own_scalar,
                     **{f"slot_vec_idx_{i}": x for i, x in enumerate(v.slot_vec)},
                     **{f"slot_scalar_idx_{i}": x for i, x in enumerate(v.slot_scalar)}})
    curve = {k: np.concatenate([h[k] for h in history], axis=-1).reshape(len(padded), -1)
             for k in history[0]}
    chunk_steps = [(c + 1) * steps_per_chunk for c in range(total_chunks)]
    updates = curve["episode_return"].shape[-1]
    agent_steps = (np.arange(1, updates + 1) * fns["agent_steps_per_update"]).tolist()
    for i, s in enumerate(todo):
        run_dir = out / run_name(args.scenario, args.algorithm, s, args.model)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "result.json").unlink(missing_ok=True)
        d, j = divmod(i, per_dev)
        save_params(run_dir / "params.npz", jax.tree.map(lambda x, d=d, j=j: x[d, j], params), meta)
        result = {
            "scenario": args.scenario, "algorithm": f"jax_{args.algorithm}", "model": args.model,
            "seed": s, "label": f"jax_{args.algorithm}/{args.model}", "task_kwargs": kw,
            "train_fp": _fingerprint(args, kw, s), "args": dataclasses.asdict(args),
            "frames": updates * fns["agent_steps_per_update"] // fns["n_agents"],
            "agent_steps": updates * fns["agent_steps_per_update"],
            "train_s": wall / len(todo), "train_wall_s": wall, "chunk_s": chunk_s,
            "trained_with_seeds": todo,
            "devices": n_dev, "seeds_per_device": per_dev, "jax": jax.__version__,
            "cpu": cpu_model(),
            "curve": {"frames": [a / fns["n_agents"] for a in agent_steps],
                      "agent_steps": agent_steps,
                      "return": [None if not np.isfinite(v) else float(v)
                                 for v in curve["episode_return"][i]],
                      "kind": "training episodes (stochastic actions), mean over the episodes "
                              "that ended in each update"},
            "losses": {k: curve[k][i].astype(float).tolist()
                       for k in ("policy_loss", "value_loss", "entropy", "approx_kl")},
            **({"eval_curve": {
                "frames": [a / fns["n_agents"] for a in chunk_steps], "agent_steps": chunk_steps,
                "return": curve["curve_return"][i].astype(float).tolist(),
                "success": curve["curve_success"][i].astype(float).tolist(),
                "cost": curve["curve_cost"][i].astype(float).tolist(),
                "episodes": args.curve_episodes,
                "kind": f"evaluation: the deterministic policy (clipped mean) after every chunk "
                        f"on the same {args.curve_episodes} episodes (jax_env starts from "
                        f"PRNGKey({EVAL_SEED0}))"}} if args.curve_episodes else {}),
            "weights": "params.npz",
        }
        if args.eval_episodes and not args.scenario.startswith("jaxmarl:"):
            t0 = time.time()
            result.update(_evaluate(args, kw, run_dir))
            result["eval_s"] = time.time() - t0
        result["written"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        atomic_write_text(run_dir / "result.json", json.dumps(result, indent=1))
        results[s] = result
        ev = result.get("episodes", {}).get(str(args.n_agents))
        tail = f", evaluation return {np.mean([r['return'] for r in ev]):.2f}" if ev else ""
        print(f"jax_ppo: {run_dir}{tail}", file=sys.stderr)
    ckpt.unlink(missing_ok=True)
    if trained:
        print(f"jax_ppo: {len(todo)} seed(s) x {updates * fns['agent_steps_per_update']} "
              f"agent-steps; this invocation trained {trained} in {wall:.1f} s on {n_dev} "
              f"device(s) ({per_dev} seed(s) each): {trained / wall:.0f} agent-steps/s",
              file=sys.stderr)
    return [results[s] for s in seeds]


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else :func:`platform.processor`): XLA compiles
    for the CPU it runs on, so a seed's weights are bit for bit the same on one CPU model, not
    across models (docs/jax.md, Reproducibility)."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _progress(args: Args, total: int, done: int, desc: str):
    if not args.progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=done, desc=desc, unit=" agent-steps", unit_scale=True,
                file=sys.stderr, dynamic_ncols=True)


def _evaluate(args: Args, kw: dict, run_dir: Path) -> dict:
    """The card's evaluation of one run at its own n: ``train.evaluate`` episodes on seeds
    1000, 1001, ... and the positions of episode 1000."""
    import warnings

    import swarm_marl
    from train.evaluate import PolicySpec, evaluate

    spec = PolicySpec(f"jax:{run_dir}")
    seeds = list(range(EVAL_SEED0, EVAL_SEED0 + args.eval_episodes))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = evaluate(args.scenario, [spec], seeds, kw, progress=False)
        env = swarm_marl.parallel_env(args.scenario, **kw)
        obs, _ = env.reset(seed=EVAL_SEED0)
        act = spec.build(env, EVAL_SEED0)
        traj = [env.positions]
        while env.agents:
            obs, *_ = env.step(act({a: obs[a] for a in env.agents}))
            traj.append(env.positions)
        env.close()
    label = f"jax_{args.algorithm}/{args.model}"
    for r in rows:
        r["policy"] = label
    buf = io.BytesIO()
    np.savez_compressed(buf, positions=np.stack(traj), seed=np.array(EVAL_SEED0))
    atomic_write(run_dir / "trajectory.npz", lambda f: f.write(buf.getvalue()))
    n = str(kw["n_agents"])
    return {"episodes": {n: rows}, "env_kwargs": {n: kw},
            "eval_fp": {"eval_episodes": args.eval_episodes, "eval_seed0": EVAL_SEED0}}


if __name__ == "__main__":
    try:
        main()
    except ValueError as exc:  # a bad setting: the message names it
        sys.exit(f"jax_ppo: {exc}")
