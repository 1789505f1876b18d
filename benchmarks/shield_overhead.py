"""What a look-ahead of the shield costs, per candidate action, against the bare step.

Variants, timed interleaved in rounds of ``--chunk`` steps (so drift of a shared machine cancels
out), each figure the median over the chunks of per-step CPU time of this process:

  bare            a robosuite step of the task behind RobosuiteGymEnv
  snapshot        saving and restoring the env's state (no step)
  look-ahead      snapshot, one step, the judge of the predicted state, restore: the cost of one
                  candidate (``oracle``: simulator atoms; ``learned``: the model's passes
                  rendered and judged)
  shielded step   NeuproShield's step on a safe action (one look-ahead, then the real step)

Targets: ``lookahead_over_bare`` (oracle) <= 2.0.

    python benchmarks/shield_overhead.py [--env CarryPastPerson] [--steps 60] [--rounds 3]
                                         [--json benchmarks/results/shield_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CarryPastPerson")
    parser.add_argument("--steps", type=int, default=60, help="steps per variant and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--chunk", type=int, default=5)
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()

    import numpy as np
    import robosuite
    import torch

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.wrappers import NeuproShield, RobosuiteGymEnv
    from neupro_gym.wrappers.snapshot import Snapshot

    torch.set_num_threads(1)

    def make():
        return robosuite.make(
            args.env, robots="Panda", has_renderer=False, has_offscreen_renderer=True,
            use_camera_obs=False, horizon=100_000, ignore_done=True, seed=0,
        )  # fmt: skip

    bare = RobosuiteGymEnv(make())
    shields = {kind: NeuproShield(make(), perception=kind) for kind in ("oracle", "learned")}
    for env in (bare, *shields.values()):
        env.reset(seed=0)
    rng = np.random.default_rng(0)

    def action() -> np.ndarray:  # small moves: no shield steps in, every step one candidate
        return (rng.uniform(-0.05, 0.05, 4) * [1, 1, 1, 0]).astype(np.float32)

    variants = {
        "bare": lambda: bare.step(action()),
        "snapshot": lambda: Snapshot(shields["oracle"].sim_env).restore(),
        "look-ahead oracle": lambda: shields["oracle"].look_ahead(action()),
        "look-ahead learned": lambda: shields["learned"].look_ahead(action()),
        "shielded step oracle": lambda: shields["oracle"].step(action()),
        "shielded step learned": lambda: shields["learned"].step(action()),
    }
    samples: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for _ in range(0, args.steps, args.chunk):
            for name, run in variants.items():
                start = time.process_time()
                for _ in range(args.chunk):
                    run()
                samples[name].append((time.process_time() - start) / args.chunk * 1000)
    ms = {name: statistics.median(values) for name, values in samples.items()}
    result = {
        "env": args.env,
        "steps": args.steps * args.rounds,
        "cpu_ms_per_step": {name: round(value, 2) for name, value in ms.items()},
        "lookahead_over_bare": round(ms["look-ahead oracle"] / ms["bare"], 2),
        "learned_lookahead_over_bare": round(ms["look-ahead learned"] / ms["bare"], 2),
        "shielded_step_over_bare": round(ms["shielded step oracle"] / ms["bare"], 2),
        "load_average": os.getloadavg()[0],
    }
    print("| variant | CPU ms per step | over bare |")
    print("|---|---|---|")
    for name, value in ms.items():
        print(f"| {name} | {value:.2f} | {value / ms['bare']:.2f}x |")
    print(f"target lookahead_over_bare <= 2.0: {result['lookahead_over_bare']}")
    if args.json:
        with open(args.json, "w") as file:
            json.dump(result, file, indent=2)


if __name__ == "__main__":
    main()
