"""Train PPO or PPO-Lagrangian on a gymnasium env that reports a per-step cost in ``info["cost"]``
(our wrapped tasks, or any Safety-Gymnasium-style env). RUN_DIR gets ``config.json``, the agent
as ``agent.safetensors`` and ``agent.json`` (no pickle), SB3's ``progress.csv`` (return,
``safety/ep_cost``, ``safety/lambda``, ``rules/<rule>/...``) and ``events.jsonl`` (one line per
step and rule whose cost passed the threshold, with its explanation)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--env", required=True, help="a gymnasium id, e.g. neupro_gym/HazardGrid-v0"
    )
    parser.add_argument("--algo", choices=("ppo", "ppo-lag", "ppo-pid-lag"), default="ppo-lag")
    parser.add_argument(
        "--cost",
        choices=("neupro", "oracle", "none"),
        default="oracle",
        help="our tasks: the learned model's cost or the simulator oracles'; none: plain PPO only",
    )
    parser.add_argument("--timesteps", type=int, required=True, help="total env steps")
    parser.add_argument(
        "--n-envs", type=int, default=1, help="parallel envs (SubprocVecEnv if > 1)"
    )
    parser.add_argument("--n-steps", type=int, default=2048, help="rollout length per env")
    parser.add_argument("--cost-limit", type=float, default=25.0, help="limit on the episode cost")
    parser.add_argument("--per-rule", action="store_true", help="one multiplier per rule")
    parser.add_argument(
        "--props",
        action="store_true",
        help="robosuite's own envs (Lift, ...): add a person, laptop",
    )
    parser.add_argument("--threshold", type=float, default=0.5, help="event-log cost threshold")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, metavar="RUN_DIR")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.agents.costs import CostInfoError
    from neupro_gym.agents.runs import RunConfig, train
    from neupro_gym.errors import UserError

    torch.set_num_threads(1)  # small networks: threads only contend with the envs
    try:
        config = RunConfig(
            env=args.env,
            algo=args.algo,
            cost=args.cost,
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            n_steps=args.n_steps,
            cost_limit=args.cost_limit,
            per_rule=args.per_rule,
            props=args.props,
            threshold=args.threshold,
            seed=args.seed,
        )
        train(config, args.out, progress=not args.no_progress)
    except (CostInfoError, FileExistsError, ValueError) as error:
        raise UserError(str(error)) from None
    print(f"wrote {args.out}")
    return 0
