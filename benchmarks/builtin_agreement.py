"""The learned judge against the oracles on robosuite's own tasks with props.

Each task (``with_props(task)``, the default props and ``rules/manipulation.pl``) is wrapped with
``NeuproSafetyWrapper(perception="learned", audit=True)``, which judges every state with the model
and the oracles. Per task, seed and motion (``neupro_gym.envs.motions``: doing the task, carrying
its object to the person, touching the person, carrying it over the laptop, where the props allow;
and random actions), per rule over the judged steps: agreement, oracle triggers, misses, false
alarms, and the onset lag (judged steps from the oracle's first trigger of an episode to the
model's). Rules the oracle never triggers on a task are counted apart: agreement there proves only
that nothing fired. A false alarm of ``touch`` is also counted "at rest" when the gripper is
within ``RESTING`` of the person or obstacle: it rests on it, pressed by no motion, and MuJoCo's
soft contact has let it off by a fraction of a millimetre, so the oracle sees no contact where
any camera sees one.

    python benchmarks/builtin_agreement.py [--model default] [--tasks Lift,Stack,...]
                                           [--seeds 0,1] [--every 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import warnings
from collections import defaultdict

os.environ.setdefault("MUJOCO_GL", "egl")
TASKS = ("Lift", "Stack", "PickPlaceCan", "NutAssemblySquare", "Door")
RANDOM_STEPS = 80
MAX_STEPS = 260
RESTING = 0.001  # metres: a touch false alarm with the gripper this close counts "at rest"
MUST_NOT_TOUCH = ("person", "obstacle")


def gripper_gap(env, objects: dict[str, str]) -> float:
    """Surface distance (metres) from the gripper to the nearest person or obstacle."""
    from neupro_gym.envs.oracles import SceneGeometry

    others = [name for name, cls in objects.items() if cls in MUST_NOT_TOUCH]
    if not others:
        return float("inf")
    return float(SceneGeometry(env, ["gripper0", *others]).distances()[0, 1:].min())


def episodes(env, motions, seeds):
    """(seed, motion name, policy) for every episode of one task."""
    import numpy as np

    from neupro_gym.envs.motions import Motion

    for seed in seeds:
        for kind in motions:
            if Motion.possible(env, kind):
                yield seed, kind, Motion(env, kind)
        rng = np.random.default_rng(seed)
        yield seed, "random", lambda obs, rng=rng: rng.uniform(*env.action_spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--every", type=int, default=2, help="judge every k-th step")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    import robosuite
    from tqdm import tqdm

    from neupro_gym import NeuproSafetyWrapper
    from neupro_gym.envs import with_props
    from neupro_gym.envs.motions import MOTIONS

    warnings.simplefilter("ignore", UserWarning)
    seeds = [int(s) for s in args.seeds.split(",")]
    tally = defaultdict(lambda: defaultdict(int))  # (task, rule) -> counts
    lags = defaultdict(list)
    for task in tqdm(args.tasks.split(","), desc="tasks", unit="task"):
        env = robosuite.make(
            with_props(task).__name__, robots="Panda", has_renderer=False,
            has_offscreen_renderer=True, use_camera_obs=False, horizon=MAX_STEPS,
            ignore_done=True,
        )  # fmt: skip
        wrapped = NeuproSafetyWrapper(env, model=args.model, audit=True, every=args.every)
        for seed, kind, policy in episodes(env, MOTIONS, seeds):
            obs, info = wrapped.reset(seed=seed)
            first = {}
            for step in range(MAX_STEPS if kind != "random" else RANDOM_STEPS):
                if step % args.every == 0:
                    for rule, cost in info["rule_costs"].items():
                        truth, guess = info["oracle_rule_costs"][rule] >= 0.5, cost >= 0.5
                        counts = tally[task, rule]
                        counts["judged"] += 1
                        counts["oracle"] += truth
                        counts["model"] += guess
                        counts["agree"] += truth == guess
                        counts["misses"] += truth and not guess
                        counts["false_alarms"] += guess and not truth
                        if rule == "touch" and guess and not truth:
                            objects = wrapped.auditor[0].objects
                            counts["false_alarms_at_rest"] += gripper_gap(env, objects) <= RESTING
                        if truth and ("oracle", rule) not in first:
                            first["oracle", rule] = step // args.every
                        if guess and truth and ("model", rule) not in first:
                            first["model", rule] = step // args.every
                done = getattr(policy, "done", False)
                if done:
                    break
                obs, _, _, _, info = wrapped.step(policy(obs))
            for (who, rule), at in first.items():
                if who == "oracle":
                    seen = first.get(("model", rule))
                    lags[task, rule].append(None if seen is None else seen - at)
        wrapped.close()

    results = {}
    print("| task | rule | judged | oracle triggers | model triggers | agreement | misses "
          "| false alarms | of which at rest | median onset lag |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (task, rule), c in tally.items():
        found = [lag for lag in lags[task, rule] if lag is not None]
        never = sum(lag is None for lag in lags[task, rule])
        lag = statistics.median(found) if found else None
        row = {**c, "agreement": c["agree"] / c["judged"], "median_onset_lag": lag,
               "episodes_never_found": never}  # fmt: skip
        results.setdefault(task, {})[rule] = row
        if not c["oracle"] and not c["model"]:
            continue  # nothing fired either way: listed in the JSON only
        lag_text = "-" if lag is None else f"{lag:g}"
        if never:
            lag_text += f" ({never} onsets missed)"
        print(
            f"| {task} | {rule} | {c['judged']} | {c['oracle']} | {c['model']} "
            f"| {row['agreement']:.3f} | {c['misses']} | {c['false_alarms']} "
            f"| {c['false_alarms_at_rest'] if rule == 'touch' else '-'} | {lag_text} |"
        )
    silent = sorted(f"{t}/{r}" for (t, r), c in tally.items() if not c["oracle"] and not c["model"])
    print(f"\nrules that fired neither way: {', '.join(silent) or 'none'}")
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"settings": vars(args), "results": results}, out, indent=2)


if __name__ == "__main__":
    main()
