"""Evaluate a trained run's greedy policy: mean return, success rate, episode cost and cost rate
measured with the oracle cost, and each rule's triggered steps; writes RUN_DIR/evaluation.json.
Episodes are seeded from the training seed + 1000 unless --seed says otherwise."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a train-agent folder")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, help="first episode seed")


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.agents.costs import CostInfoError
    from neupro_gym.agents.runs import evaluate
    from neupro_gym.errors import UserError

    torch.set_num_threads(1)  # small networks: threads only contend with the envs
    try:
        result = evaluate(args.run_dir, args.episodes, args.seed)
    except (CostInfoError, FileNotFoundError, ValueError) as error:
        raise UserError(str(error)) from None

    def show(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.4g}"

    print(f"{args.run_dir}: {result['episodes']} episodes from seed {result['seed']}")
    print(f"  return       {show(result['return_mean'])} +- {show(result['return_std'])}")
    print(f"  success rate {show(result['success_rate'])}")
    print(f"  episode cost {show(result['ep_cost_mean'])}  (cost rate {show(result['cost_rate'])})")
    for rule, counts in result["rules"].items():
        print(f"  rule {rule}: triggered on {counts['triggered_steps']} steps")
    return 0
