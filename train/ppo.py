"""PPO (Stable-Baselines3) on a swarm scenario, one policy shared by all agents.

Usage::

    python -m train.ppo --scenario aggregation --total-timesteps 100000 --seed 1 \\
        --num-swarms 8 --env-kwargs '{"n_agents": 10}'
    python -m train.ppo --resume runs/<name>/checkpoints/ppo_50000_steps.zip \
        --total-timesteps 200000
    python -m train.ppo --help

Writes ``runs/{scenario}__ppo__{seed}__{timestamp}/``: ``config.json``, TensorBoard logs in
``tb/``, atomic checkpoints in ``checkpoints/`` and the final ``model.zip``. SB3 counts one
timestep per agent per step (each agent is a VecEnv slot), so ``--total-timesteps`` is in
agent-steps and one PPO rollout holds ``n_steps * num_swarms * n_agents`` of them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from stable_baselines3 import PPO

from train.common import CommonArgs, net_arch, parse_args, start_run, train_and_save

__all__ = ["Args", "main"]

ALGO = "ppo"


@dataclass
class Args(CommonArgs):
    """PPO on a swarm scenario (Stable-Baselines3, parameter sharing across agents)."""

    learning_rate: float = 3e-4
    """Adam learning rate"""
    n_steps: int = 128
    """VecEnv steps per rollout (the rollout has n_steps * num_envs timesteps)"""
    batch_size: int = 256
    """minibatch size (timesteps)"""
    n_epochs: int = 10
    """passes over each rollout"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clipping parameter"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient clipping norm"""
    target_kl: float | None = None
    """stop an update early when the approximate KL exceeds this (None: never)"""
    log_std_init: float = 0.0
    """initial log standard deviation of the Gaussian policy"""


def main(argv: list[str] | None = None) -> PPO:
    args = parse_args(Args, argv)

    venv, paths, tb = start_run(args, ALGO)  # seeding, vec env, run folder
    if args.resume:
        model = PPO.load(args.resume, env=venv, device=args.device, tensorboard_log=tb)
        # a new seed so the resumed run does not replay the first episodes
        model.set_random_seed(args.seed + model.num_timesteps)
    else:
        model = PPO("MlpPolicy", venv, learning_rate=args.learning_rate, n_steps=args.n_steps,
                    batch_size=args.batch_size, n_epochs=args.n_epochs, gamma=args.gamma,
                    gae_lambda=args.gae_lambda, clip_range=args.clip_range,
                    ent_coef=args.ent_coef, vf_coef=args.vf_coef,
                    max_grad_norm=args.max_grad_norm, target_kl=args.target_kl,
                    policy_kwargs={"net_arch": net_arch(args.net_arch),
                                   "log_std_init": args.log_std_init},
                    tensorboard_log=tb, seed=args.seed, device=args.device,
                    verbose=args.verbose)
    return train_and_save(model, venv, args, ALGO, paths)


if __name__ == "__main__":
    main(sys.argv[1:])
