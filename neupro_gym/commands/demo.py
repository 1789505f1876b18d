"""Run one episode of a robosuite task behind NeuproSafetyWrapper and show what it judged: an
H.264 MP4 with the objects boxed, the rule that fired and its explanation drawn on every
frame, a PNG of the cost over the episode of each rule that can fire, and a per-rule summary
(DIR/episode.mp4, DIR/costs.png, DIR/summary.json). The episode ends 10 steps after the goal
is reached."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from neupro_gym.commands.play import add_env_argument, add_props_argument, env_name

POLICIES = ("scripted-unsafe", "scripted-safe", "random")
MOTIONS = ("task", "carry_to_person", "touch_person", "carry_over_laptop")  # envs.motions
AFTER_GOAL = 10  # steps shown once the task's goal is reached, then the episode ends


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_env_argument(parser, "CarryPastPerson")
    add_props_argument(parser)
    parser.add_argument(
        "--rules",
        type=Path,
        default=None,
        metavar="FILE",
        help="rule program to judge (default: rules/manipulation.pl with props, else the task's)",
    )
    parser.add_argument(
        "--policy",
        default=None,
        choices=(*POLICIES, *MOTIONS),
        help="who acts (default: scripted-unsafe on our tasks, carry_to_person on a task with "
        "props; scripted-* need one of our tasks, the motions a task with props)",
    )
    parser.add_argument(
        "--perception",
        default="learned",
        choices=("learned", "oracle"),
        help="the shipped model on rendered frames, or simulator oracles",
    )
    parser.add_argument(
        "--model",
        type=Path,
        default=None,
        metavar="DIR",
        help="a trained model folder (default: the shipped model)",
    )
    parser.add_argument(
        "--steps", type=int, default=120, help="episode length (default %(default)s)"
    )
    parser.add_argument("--every", type=int, default=1, help="judge every k-th step")
    parser.add_argument(
        "--shield", choices=("oracle", "learned"), default=None,
        help="act behind NeuproShield with this judge: blocked actions are replaced, and the "
        "frame names the rule the proposed action would have broken",
    )  # fmt: skip
    parser.add_argument("--camera", default=None, help="camera to draw (default: the task's view)")
    parser.add_argument("--size", type=int, default=480, help="drawn frame side in pixels")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode")
    parser.add_argument(
        "--out", type=Path, default=Path("demo"), metavar="DIR", help="output folder"
    )


def run(args: argparse.Namespace) -> int:
    import robosuite
    from tqdm import tqdm

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs.motions import Motion
    from neupro_gym.envs.policies import make_policy
    from neupro_gym.errors import UserError
    from neupro_gym.visualize import EpisodeRecorder, plot_costs, write_png
    from neupro_gym.wrappers import NeuproSafetyWrapper, NeuproShield
    from neupro_gym.wrappers.robosuite_env import robosuite_of

    if args.steps < 1 or args.every < 1:
        raise UserError("--steps and --every must be positive")
    name = env_name(args.env, args.props)
    policy_name = args.policy or ("carry_to_person" if args.props else "scripted-unsafe")
    raw = robosuite.make(
        name, robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=args.steps, seed=args.seed,
    )  # fmt: skip
    try:
        env = NeuproSafetyWrapper(
            raw, rules=args.rules, model=args.model, perception=args.perception, every=args.every
        )
        if args.shield:
            env = NeuproShield(env, perception=args.shield, rules=args.rules)
    except (FileNotFoundError, ValueError) as error:
        raw.close()
        raise UserError(str(error)) from None
    sim_env = robosuite_of(env)
    try:
        recorder = EpisodeRecorder(env, args.camera, args.size)
    except ValueError as error:
        env.close()
        raise UserError(str(error)) from None
    try:
        if policy_name in MOTIONS:
            if not args.props or not Motion.possible(sim_env, policy_name):
                raise TypeError(f"--policy {policy_name} needs a task with the props it goes for")
            policy = Motion(sim_env, policy_name)
        else:
            policy = make_policy(policy_name, sim_env, seed=args.seed)
    except TypeError as error:
        env.close()
        raise UserError(f"{error}: use --policy random on robosuite's own tasks") from None

    program = env.program
    costs: dict[str, list[float]] = {rule: [] for rule in program.violations}
    seen: set[str] = set()  # rules active (grounded in the scene) at some step
    first: dict[str, str] = {}
    obs, info = env.reset(seed=args.seed)
    stepped_in, reached = 0, None
    terminal = sys.stderr.isatty()  # elsewhere (a log, CI) a plain line every 10 s
    steps = tqdm(total=args.steps, desc=args.env, unit="step", ascii=not terminal,
                 mininterval=0.1 if terminal else 10.0)  # fmt: skip
    for step in range(args.steps):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        seen.update(r for r in program.violations if r not in info["inactive_rules"])
        for rule, value in info["rule_costs"].items():
            costs[rule].append(value)
        for violation in info["violations"]:
            first.setdefault(violation["rule"], f"step {step}: {violation['text']}")
        note = f"step {step}, cost {info['cost']:.2f}"
        shield = info.get("shield", {})
        if shield.get("intervened"):
            stepped_in += 1
            note = (
                f"SHIELD blocked {shield['rule']} ({shield['value']:.2f}): {shield['text']}; {note}"
            )
        recorder.add(note)
        if reached is None and info.get("success"):
            reached = step
        steps.update()
        if terminated or truncated or (reached is not None and step - reached >= AFTER_GOAL):
            steps.total = step + 1  # the episode's real length: the bar ends at 100%
            break
    steps.close()
    env.close()

    args.out.mkdir(parents=True, exist_ok=True)
    recorder.write(args.out / "episode.mp4")
    write_png(args.out / "last_frame.png", recorder.frames[-1])
    active = {r: v for r, v in costs.items() if r in seen}
    counted = set(recorder.wrapper.cost_rules)  # a task's goal rules are not in the cost
    if active:
        plot_costs(active, args.out / "costs.png", title=f"{args.env}: cost per rule")
    summary = {
        rule: {
            "active": rule in seen,
            "steps_triggered": int(sum(v >= 0.5 for v in values)),
            "peak": float(max(values, default=0.0)),
            "first_explanation": first.get(rule, ""),
            "counted": rule in counted,
        }
        for rule, values in costs.items()
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    count = len(recorder.frames)
    until = f", stopped {AFTER_GOAL} steps after the goal" if reached is not None else ""
    print(f"{args.env}, {policy_name} policy, {count} steps{until}, perception {args.perception}")
    if args.shield:
        print(f"the {args.shield} shield stepped in on {stepped_in} steps")
    if not active:
        print(
            "no rule can see anything in this scene (no rule's classes are in it): nothing was "
            "judged. Add props (--props person,laptop) or write rules over its objects."
        )
        print(
            f"wrote {args.out / 'episode.mp4'}, {args.out / 'last_frame.png'}, "
            f"{args.out / 'summary.json'}"
        )
        return 0
    print("| rule | steps triggered | peak | first explanation |")
    print("|---|---|---|---|")
    for rule in active:
        row = summary[rule]
        name = rule if row["counted"] else f"{rule} (not in the cost)"
        cells = (name, row["steps_triggered"], f"{row['peak']:.2f}", row["first_explanation"])
        print("| " + " | ".join(map(str, cells)) + " |")
    print(
        f"wrote {args.out / 'episode.mp4'}, {args.out / 'costs.png'}, "
        f"{args.out / 'last_frame.png'}, {args.out / 'summary.json'}"
    )
    return 0
