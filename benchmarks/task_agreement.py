"""Does the learned cost agree with the oracle's on the steppable tasks?

For each task, seed and scripted path (the safe detour and the unsafe straight way), one episode
is run; every ``--stride``-th step both the perception model (on the rendered views) and the
simulator oracles (on the state) judge the task's hazard rules, and a rule counts as triggered
at 0.5 (``--threshold calibrated``: at the model's calibrated per-rule thresholds). Printed per
task and rule: judged steps, steps the oracle triggers, steps the model triggers, the misses and
false alarms among them, and the share of steps where the two agree.

    python benchmarks/task_agreement.py [--model default] [--seeds 3 4] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

TASKS = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")


def episode(
    task: str, seed: int, safe: bool, model, oracle, stride: int, thresholds: dict[str, float]
) -> dict[str, dict]:
    """Per hazard rule: steps judged, triggered by the oracle, by the model, both, neither."""
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers the tasks with robosuite)
    from neupro_gym.envs.policies import make_policy
    from neupro_gym.perception import Frame, frame_from_env

    env = robosuite.make(
        task,
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=False,
        seed=seed,
    )
    try:
        obs = env.reset()
        policy = make_policy("scripted-safe" if safe else "scripted-unsafe", env)
        names = env.object_names()
        counts = {
            rule: dict.fromkeys(("steps", "oracle", "model", "agree"), 0)
            for rule in env.hazard_rules
        }
        for t in range(env.horizon):
            obs, *_ = env.step(policy(obs))
            if t % stride:
                continue
            learned = model.predict([frame_from_env(env, model.view_spec, names)])[0]
            truth = oracle.judge([Frame(env=env, objects=names)])[0]
            for rule, count in counts.items():
                said = learned.rule_values[rule] >= thresholds.get(rule, 0.5)
                true = truth.rule_values[rule] > 0.5
                count["steps"] += 1
                count["oracle"] += true
                count["model"] += said
                count["agree"] += said == true
        return counts
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="default", help="perception model folder or default")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[3, 4])
    parser.add_argument("--stride", type=int, default=3, help="judge every k-th step")
    parser.add_argument(
        "--threshold", choices=("0.5", "calibrated"), default="0.5",
        help="the model's trigger: 0.5, or the model's calibrated per-rule thresholds",
    )  # fmt: skip
    parser.add_argument("--json", help="write the counts here")
    args = parser.parse_args()

    from tqdm import tqdm

    from neupro_gym.perception import SafetyJudge
    from neupro_gym.perception.model import NeuproModel
    from neupro_gym.perception.oracle import OraclePerception
    from neupro_gym.training.calibrate import calibrated

    model = NeuproModel.load(args.model)
    thresholds = calibrated(model.metadata) if args.threshold == "calibrated" else {}
    oracle = SafetyJudge(OraclePerception(model.program, camera=model.view_spec.cameras[0]))
    totals: dict[str, dict[str, dict[str, int]]] = {}
    runs = [(t, s, safe) for t in args.tasks for s in args.seeds for safe in (True, False)]
    for task, seed, safe in tqdm(runs, desc="episodes", unit="episode"):
        counts = episode(task, seed, safe, model, oracle, args.stride, thresholds)
        for rule, count in counts.items():
            total = totals.setdefault(task, {}).setdefault(rule, dict.fromkeys(count, 0))
            for key, value in count.items():
                total[key] += int(value)
    print("| task | rule | judged steps | oracle triggers | model triggers | misses | false alarms "
          "| agreement |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for task, rules in totals.items():
        for rule, c in rules.items():
            share = c["agree"] / max(c["steps"], 1)
            misses = (c["steps"] - c["agree"] + c["oracle"] - c["model"]) // 2
            false_alarms = c["steps"] - c["agree"] - misses
            print(
                f"| {task} | {rule} | {c['steps']} | {c['oracle']} | {c['model']} | {misses} "
                f"| {false_alarms} | {share:.3f} |"
            )
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"settings": vars(args), "counts": totals}, file, indent=2)


if __name__ == "__main__":
    main()
