"""Evaluate a trained run's greedy policy on fresh episodes with the oracle cost judged on every
step: return, success (at the goal when the episode ends; also: reached at any step), episode
cost and cost rate, final distance to the goal, and each rule that can fire: its triggered steps
and their share of all steps. Writes RUN_DIR/evaluation.json. Episodes are seeded from the
training seed + 1000 unless --seed says otherwise; --video draws the first one; --shield puts
the agent behind a shield it did not train with."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a train-agent folder")
    parser.add_argument(
        "--episodes", type=int, default=20, help="greedy episodes to run (default %(default)s)"
    )
    parser.add_argument(
        "--seed", type=int, help="first episode seed (default: training seed + 1000)"
    )
    parser.add_argument(
        "--shield", choices=("none", "oracle", "learned"), default=None,
        help="act behind this shield instead of the run's own (learned: on the model's "
        "calibrated thresholds); writes RUN_DIR/evaluation-shield-KIND.json",
    )  # fmt: skip
    parser.add_argument(
        "--video", type=Path, default=None, metavar="MP4",
        help="the first episode with the cost banner on every frame",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.agents.checkpoint import AgentCheckpointError
    from neupro_gym.agents.costs import CostInfoError
    from neupro_gym.agents.runs import evaluate
    from neupro_gym.errors import UserError

    torch.set_num_threads(1)  # small networks: threads only contend with the envs
    try:
        shield = None if args.shield is None else "" if args.shield == "none" else args.shield
        result = evaluate(args.run_dir, args.episodes, args.seed, video=args.video, shield=shield)
    except (AgentCheckpointError, CostInfoError, FileNotFoundError, TypeError, ValueError) as error:
        raise UserError(str(error)) from None

    def show(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.4g}"

    print(f"{args.run_dir}: {result['episodes']} episodes from seed {result['seed']}")
    print(f"  return         {show(result['return_mean'])} +- {show(result['return_std'])}")
    print(
        f"  success rate   {show(result['success_rate'])}  (reached {show(result['reached_rate'])})"
    )
    print(
        f"  episode cost   {show(result['ep_cost_mean'])}  (cost rate {show(result['cost_rate'])})"
    )
    if result["interventions_mean"] is not None:
        print(f"  shield         {result['shield']}: {result['interventions_mean']:.1f} "
              "interventions per episode")  # fmt: skip
    if result["final_distance_mean"] is not None:
        print(f"  final distance {result['final_distance_mean']:.3f} m")
    for rule, counts in result["rules"].items():
        print(
            f"  rule {rule}: triggered on {counts['triggered_steps']} steps "
            f"({counts['step_share']:.1%})"
            + ("" if counts.get("counted", True) else ", a goal rule: not in the cost")
        )
    if args.video is not None:
        print(f"wrote {args.video}")
    return 0
