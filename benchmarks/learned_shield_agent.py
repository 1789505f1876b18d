"""A trained agent behind the learned shield at several thresholds, the oracle judging every
executed step: the share of executed steps that break a rule, success, return.

The run folder is copied to a temporary folder first, so the agent's own evaluation stays as it
is. The shield is ``NeuproShield(perception="learned", threshold=T, stop=K)`` in front of the
env the agent trained on; ``--stop K`` has it also judge K steps of no move after each action.

    python benchmarks/learned_shield_agent.py [--run RUN_DIR] [--thresholds calibrated 0.5]
                                              [--stop 0] [--episodes 3] [--seed 1000]
                                              [--json out.json]

``--run`` defaults to the shipped unconstrained SAC agent of ``CarryPastPerson`` (seed 0).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
RUN = "benchmarks/results/safe_rl/agents/CarryPastPerson/sac_s0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default=RUN, help="a run folder train-agent wrote")
    parser.add_argument("--thresholds", nargs="+", default=["calibrated", "0.5"])
    parser.add_argument("--stop", type=int, default=0, help="the shield's stop steps")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000, help="first episode seed")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    import torch

    from neupro_gym.agents.runs import evaluate, load_run, make_env

    torch.set_num_threads(1)
    results = {}
    print(
        "| threshold | stop | executed steps breaking a rule | steps stepped in | success "
        "| return |"
    )
    print("|---|---|---|---|---|---|")
    for text in args.thresholds:
        threshold = text if text == "calibrated" else float(text)
        with tempfile.TemporaryDirectory() as folder:
            run = Path(folder) / "run"
            shutil.copytree(args.run, run)
            config, _ = load_run(run)

            def factory(config=config, threshold=threshold):
                return make_env(config.env, "oracle", shield="learned",
                                shield_threshold=threshold, shield_stop=args.stop)  # fmt: skip

            result = evaluate(run, episodes=args.episodes, seed=args.seed, env_factory=factory)
        results[text] = result
        stepped_in = result["interventions_mean"] / result["ep_len_mean"]
        print(
            f"| {text} | {args.stop} | {result['cost_rate']:.1%} | {stepped_in:.1%} "
            f"| {result['success_rate']:.2f} | {result['return_mean']:.1f} |"
        )
    if args.json:
        Path(args.json).write_text(
            json.dumps({"settings": vars(args), "results": results}, indent=2)
        )


if __name__ == "__main__":
    main()
