"""Train PPO, SAC or their Lagrangian variants on a gymnasium env that reports a per-step cost
in ``info["cost"]`` (our wrapped tasks, robosuite's own envs, or any Safety-Gymnasium-style
env), optionally behind NeuproShield. RUN_DIR gets ``config.json``, the agent as
``agent.safetensors`` and ``agent.json`` (no pickle, with its observation normalisation), SB3's
logs (``progress.csv`` and TensorBoard events: return,
``train/*``, ``safety/ep_cost``, ``safety/lambda``, ``rules/<rule>/...``; also printed) and
``events.jsonl`` (one line per step and rule whose cost passed the threshold, with its
explanation). The defaults are the safe-RL experiment's (benchmarks/safe_rl.py). With
``--save-every N`` an off-policy run can be interrupted and continued with ``--resume``."""

from __future__ import annotations

import argparse
from pathlib import Path

from neupro_gym.commands.play import add_env_argument, add_props_argument


def _rule_limit(text: str) -> tuple[str, float]:
    rule, sep, value = text.partition("=")
    try:
        if not sep or not rule:
            raise ValueError
        return rule, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected RULE=LIMIT, got {text!r}") from None


def _widths(text: str) -> list[int]:
    try:
        return [int(width) for width in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected widths like 64,64, got {text!r}") from None


def _threshold(text: str) -> float | str:
    if text == "calibrated":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number in (0, 1] or 'calibrated', got {text!r}"
        ) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from neupro_gym.agents.runs import ALGOS, COSTS, RunConfig

    default = RunConfig(env="")
    add_env_argument(parser, None)
    parser.add_argument(
        "--algo", choices=ALGOS, default=default.algo,
        help="the learner: PPO or SAC, plain or Lagrangian (-lag; -pid-lag: PID multiplier) "
        "(default %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--cost", choices=COSTS, default=default.cost,
        help="the training cost: neupro, the wrapper's with perception learned (the shipped "
        "model, or --model); oracle, the wrapper's with perception oracle; none, no cost "
        "(plain PPO or SAC) (default %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--cost-threshold", type=_threshold, default=None, metavar="T",
        help="--cost neupro: a cost of 1 once a rule's value reaches T ('calibrated': the "
        "model's per-rule thresholds) instead of the value itself (default: the value)",
    )  # fmt: skip
    parser.add_argument(
        "--cost-gated", action="store_true",
        help="with --cost-threshold: the rule's value once it reaches T, 0 below (the "
        "model's small doubts cost nothing), instead of 1",
    )  # fmt: skip
    parser.add_argument("--timesteps", type=int, default=default.timesteps, help="total env steps")
    parser.add_argument(
        "--n-envs", type=int, default=default.n_envs, help="parallel envs (SubprocVecEnv if > 1)"
    )
    parser.add_argument(
        "--n-steps", type=int, default=default.n_steps, help="rollout length per env"
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="minibatch size (default: 100 for PPO, 128 for SAC)",
    )
    parser.add_argument(
        "--n-epochs", type=int, default=default.n_epochs, help="PPO: epochs per rollout"
    )
    parser.add_argument(
        "--learning-rate", type=float, default=default.learning_rate, help="Adam's step size"
    )
    parser.add_argument(
        "--learning-starts", type=int, default=default.learning_starts,
        help="SAC: random steps before the first update",
    )  # fmt: skip
    parser.add_argument("--gamma", type=float, default=default.gamma, help="reward discount")
    parser.add_argument(
        "--net-arch", type=_widths, default=None, metavar="W,W",
        help="hidden layer widths of the actor and each critic (default: 64,64 for PPO, "
        "128,128 for SAC)",
    )  # fmt: skip
    parser.add_argument(
        "--log-std-init", type=float, default=default.log_std_init,
        help="initial log std of the Gaussian policy",
    )  # fmt: skip
    parser.add_argument(
        "--no-normalize", action="store_true",
        help="no VecNormalize (by default observations and rewards are normalised, costs not)",
    )  # fmt: skip
    parser.add_argument(
        "--cost-limit", type=float, default=default.cost_limit, help="limit on the episode cost"
    )
    parser.add_argument(
        "--lambda-lr",
        type=float,
        default=default.lambda_lr,
        help="the Lagrangian learners (-lag): Adam's step on lambda",
    )
    parser.add_argument(
        "--lambda-warmup", type=float, default=default.lambda_warmup, metavar="SHARE",
        help="*-lag: the share of --timesteps before lambda's first step",
    )  # fmt: skip
    parser.add_argument(
        "--per-rule", action="store_true",
        help="one multiplier per rule that can fire, each with an equal share of --cost-limit",
    )  # fmt: skip
    parser.add_argument(
        "--rule-limit", type=_rule_limit, action="append", default=[], metavar="RULE=LIMIT",
        help="with --per-rule: this rule's own limit (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--every", type=int, default=default.every,
        help="our tasks: judge every k-th step, hold the costs between",
    )  # fmt: skip
    parser.add_argument(
        "--shield", choices=("oracle", "learned"), default=None,
        help="train and act behind NeuproShield with this judge (default: no shield)",
    )  # fmt: skip
    parser.add_argument(
        "--shield-penalty", type=float, default=default.shield_penalty,
        help="subtracted from the reward on a step the shield replaces the action",
    )  # fmt: skip
    parser.add_argument(
        "--shield-stop", type=int, default=default.shield_stop, metavar="K",
        help="the shield also judges K steps of no move after the action: it passes only if "
        "the arm can still stop",
    )  # fmt: skip
    parser.add_argument(
        "--shield-threshold", type=_threshold, default=default.shield_threshold,
        help="a rule value at or above it is blocked; 'calibrated': the learned model's "
        "per-rule thresholds",
    )  # fmt: skip
    add_props_argument(parser, rules=False)
    parser.add_argument(
        "--rules", type=Path, default=None, metavar="FILE",
        help="rule program the costs come from (default: the task's, or rules/manipulation.pl "
        "with props)",
    )  # fmt: skip
    parser.add_argument(
        "--threshold", type=float, default=default.threshold, help="event-log cost threshold"
    )
    parser.add_argument("--seed", type=int, default=default.seed, help="seed of the run")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="RUN_DIR", help="run folder to write"
    )
    parser.add_argument(
        "--save-every", type=int, default=None, metavar="N",
        help="SAC and SAC-Lag: write the training state into RUN_DIR/resume/ every N timesteps",
    )  # fmt: skip
    parser.add_argument(
        "--resume", action="store_true",
        help="go on from RUN_DIR's resume state (an interrupted run of the same settings)",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no printed logs")


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.agents.costs import CostInfoError
    from neupro_gym.agents.runs import LOG_FORMATS, RunConfig, train
    from neupro_gym.errors import UserError

    torch.set_num_threads(1)  # small networks: threads only contend with the envs
    try:
        config = RunConfig(
            env=args.env,
            algo=args.algo,
            cost=args.cost,
            cost_threshold=args.cost_threshold,
            cost_gated=args.cost_gated,
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            n_steps=args.n_steps,
            batch_size=args.batch_size,
            n_epochs=args.n_epochs,
            learning_rate=args.learning_rate,
            learning_starts=args.learning_starts,
            gamma=args.gamma,
            net_arch=args.net_arch,
            log_std_init=args.log_std_init,
            normalize=not args.no_normalize,
            cost_limit=args.cost_limit,
            lambda_lr=args.lambda_lr,
            lambda_warmup=args.lambda_warmup,
            per_rule=args.per_rule,
            rule_limits=dict(args.rule_limit),
            every=args.every,
            shield=args.shield or "",
            shield_penalty=args.shield_penalty,
            shield_threshold=args.shield_threshold,
            shield_stop=args.shield_stop,
            props=args.props or "",
            threshold=args.threshold,
            seed=args.seed,
            env_kwargs={"rules": str(args.rules)} if args.rules else {},
        )
        log = tuple(f for f in LOG_FORMATS if f != "stdout" or not args.quiet)
        train(
            config,
            args.out,
            progress=not args.quiet,
            log=log,
            save_every=args.save_every,
            resume=args.resume,
        )
    except (CostInfoError, FileExistsError, ValueError) as error:
        raise UserError(str(error)) from None
    print(f"wrote {args.out} (tensorboard --logdir {args.out})")
    return 0
