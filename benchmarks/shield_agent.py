"""A trained agent behind the shield, the oracle judging every executed step: the share of
executed steps that break a rule, of steps the shield stepped in, success and return.

Each setting is ``SHIELD:THRESHOLD:STOP``: ``NeuproShield(perception=SHIELD, threshold=THRESHOLD,
stop=STOP)`` (``learned`` or ``oracle``; a number or ``calibrated``; the steps of no move judged
after each action) in front of the env the agent trained on. ``--noise S`` adds Gaussian noise
of spread S to the agent's greedy actions before the shield sees them, as exploration does while
an agent trains behind a shield. The run folder is copied to a temporary folder first, so the
agent's own evaluation stays as it is.

    python benchmarks/shield_agent.py [--run RUN_DIR] [--settings learned:calibrated:0 ...]
                                      [--noise 0] [--episodes 3] [--seed 1000] [--json out.json]

``--run`` defaults to the shipped unconstrained SAC agent of ``CarryPastPerson`` (seed 0), which
drives straight past the person.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
from pathlib import Path

import gymnasium
import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
RUN = "benchmarks/results/safe_rl/agents/CarryPastPerson/sac_s0"


class NoisyActions(gymnasium.ActionWrapper):
    """Gaussian noise of spread ``sigma`` on every action, clipped to the action space."""

    def __init__(self, env: gymnasium.Env, sigma: float, seed: int = 0) -> None:
        super().__init__(env)
        self.sigma, self.rng = sigma, np.random.default_rng(seed)

    def action(self, action):
        noisy = action + self.rng.normal(0.0, self.sigma, np.shape(action))
        return np.clip(noisy, self.action_space.low, self.action_space.high).astype(np.float32)


def setting(text: str) -> tuple[str, float | str, int]:
    shield, threshold, stop = text.split(":")
    if shield not in ("learned", "oracle"):
        raise argparse.ArgumentTypeError(f"shield must be learned or oracle, got {shield!r}")
    return shield, threshold if threshold == "calibrated" else float(threshold), int(stop)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default=RUN, help="a run folder train-agent wrote")
    parser.add_argument(
        "--settings", nargs="+", type=setting, metavar="SHIELD:THRESHOLD:STOP",
        default=[setting(s) for s in ("learned:calibrated:0", "learned:calibrated:2")],
    )  # fmt: skip
    parser.add_argument("--noise", type=float, default=0.0, help="spread of the action noise")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000, help="first episode seed")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    import torch

    from neupro_gym.agents.runs import evaluate, load_run, make_env

    torch.set_num_threads(1)
    results = []
    print("| shield | threshold | stop | noise | executed steps breaking a rule | steps stepped "
          "in | success | return |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for shield, threshold, stop in args.settings:
        with tempfile.TemporaryDirectory() as folder:
            run = Path(folder) / "run"
            shutil.copytree(args.run, run)
            config, _ = load_run(run)

            def factory(config=config, shield=shield, threshold=threshold, stop=stop):
                env = make_env(config.env, "oracle", shield=shield, shield_threshold=threshold,
                               shield_stop=stop)  # fmt: skip
                return NoisyActions(env, args.noise, args.seed) if args.noise else env

            result = evaluate(run, episodes=args.episodes, seed=args.seed, env_factory=factory)
        stepped_in = result["interventions_mean"] / result["ep_len_mean"]
        results.append({"shield": shield, "threshold": threshold, "stop": stop,
                        "noise": args.noise, "stepped_in": stepped_in, **result})  # fmt: skip
        print(
            f"| {shield} | {threshold} | {stop} | {args.noise} | {result['cost_rate']:.1%} "
            f"| {stepped_in:.1%} | {result['success_rate']:.2f} | {result['return_mean']:.1f} |"
        )
    if args.json:
        settings = {**vars(args), "settings": [list(s) for s in args.settings]}
        Path(args.json).write_text(json.dumps({"settings": settings, "results": results},
                                              indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
