"""SAC (Stable-Baselines3) on a swarm scenario, one policy shared by all agents.

SAC's tanh-squashed Gaussian suits the saturated actuators of the thesis (actions live in
``[-1, 1]`` and the good ones often sit on the boundary). Usage::

    python -m train.sac --scenario aggregation --total-timesteps 200000 --seed 1 \\
        --num-swarms 4 --env-kwargs '{"n_agents": 10}'
    python -m train.sac --resume runs/<name>/checkpoints/sac_100000_steps.zip \\
        --total-timesteps 400000   # also reloads sac_replay_buffer_100000_steps.pkl if saved

Writes ``runs/{scenario}__sac__{seed}__{timestamp}/`` like :mod:`train.ppo`. SB3 counts one
timestep per agent per step; with ``train_freq=1`` and ``gradient_steps=1`` SAC takes one
gradient step per VecEnv step, i.e. per ``num_swarms * n_agents`` timesteps (raise
``--gradient-steps`` for a higher replay ratio).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from stable_baselines3 import SAC

from train.common import CommonArgs, net_arch, parse_args, start_run, train_and_save

__all__ = ["Args", "main", "replay_buffer_path"]

ALGO = "sac"


@dataclass
class Args(CommonArgs):
    """SAC on a swarm scenario (Stable-Baselines3, parameter sharing across agents)."""

    num_swarms: int = 4
    """B, swarms simulated together; the VecEnv has B * n_agents slots (one per agent)"""
    net_arch: str = "256,256"
    """hidden layer sizes of the actor and critics, comma-separated"""
    learning_rate: float = 3e-4
    """Adam learning rate (actor, critics, entropy coefficient)"""
    buffer_size: int = 300_000
    """replay buffer capacity (timesteps)"""
    learning_starts: int = 10_000
    """timesteps of random actions before learning starts"""
    batch_size: int = 256
    """minibatch size"""
    tau: float = 0.005
    """target network soft-update coefficient"""
    gamma: float = 0.99
    """discount factor"""
    train_freq: int = 1
    """update the model every this many VecEnv steps"""
    gradient_steps: int = 1
    """gradient steps per update (-1: as many as timesteps collected)"""
    ent_coef: str = "auto"
    """entropy coefficient: a number, 'auto' or 'auto_<init>' (learned)"""
    save_replay_buffer: bool = False
    """save the replay buffer with each checkpoint (big), so --resume restores it"""


def replay_buffer_path(checkpoint: str | Path) -> Path:
    """Where :class:`~train.common.AtomicCheckpointCallback` put the buffer of ``checkpoint``
    (``sac_N_steps.zip`` -> ``sac_replay_buffer_N_steps.pkl``)."""
    p = Path(checkpoint)
    prefix, _, rest = p.stem.partition("_")
    return p.with_name(f"{prefix}_replay_buffer_{rest}.pkl")


def _ent_coef(text: str) -> str | float:
    if text == "auto" or text.startswith("auto_"):
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--ent-coef must be a number, 'auto' or 'auto_<init>', got "
                         f"{text!r}") from None


def main(argv: list[str] | None = None) -> SAC:
    args = parse_args(Args, argv)

    venv, paths, tb = start_run(args, ALGO)  # seeding, vec env, run folder
    if args.resume:
        model = SAC.load(args.resume, env=venv, device=args.device, tensorboard_log=tb)
        buffer = replay_buffer_path(args.resume)
        if buffer.exists():
            model.load_replay_buffer(buffer)
        model.set_random_seed(args.seed + model.num_timesteps)
    else:
        model = SAC("MlpPolicy", venv, learning_rate=args.learning_rate,
                    buffer_size=args.buffer_size, learning_starts=args.learning_starts,
                    batch_size=args.batch_size, tau=args.tau, gamma=args.gamma,
                    train_freq=args.train_freq, gradient_steps=args.gradient_steps,
                    ent_coef=_ent_coef(args.ent_coef),
                    policy_kwargs={"net_arch": net_arch(args.net_arch)},
                    tensorboard_log=tb, seed=args.seed, device=args.device,
                    verbose=args.verbose)
    return train_and_save(model, venv, args, ALGO, paths,
                          save_replay_buffer=args.save_replay_buffer)


if __name__ == "__main__":
    main(sys.argv[1:])
