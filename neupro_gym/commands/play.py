"""Play one episode of a safety task (or of a robosuite task with props) with a random or
scripted policy and write it as a video, DIR/<env>_<policy>.mp4: the goal (green ball), the
straight unsafe way (red line) and the safe detour (green line), and on each frame the rules of
rules/sim_reason.pl that the simulator oracles find violated (a task's goal rule, which holds until
the goal is reached, is named apart)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_env_argument(parser, "CarryPastPerson")
    parser.add_argument(
        "--policy",
        default="scripted-safe",
        choices=("random", "scripted-safe", "scripted-unsafe"),
        help="scripted policies need one of our tasks (default scripted-safe)",
    )
    add_props_argument(parser)
    parser.add_argument("--item", default=None, help="CarryPastPerson only: cup or knife")
    parser.add_argument(
        "--camera", default=None, help="default: taskview on our tasks, else frontview"
    )
    parser.add_argument("--size", type=int, default=256, help="frame side in pixels (default 256)")
    parser.add_argument("--steps", type=int, default=None, help="default: the env's horizon")
    parser.add_argument("--stills", type=int, default=0, help="also write this many PNG frames")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode")
    parser.add_argument(
        "--out", type=Path, default=Path("play"), metavar="DIR", help="output folder"
    )


ENV_HELP = (
    "a robosuite env (Lift, ...) or one of our tasks (CarryPastPerson, or its Gymnasium id "
    "neupro_gym/CarryPastPerson-v0)"
)


def add_env_argument(parser: argparse.ArgumentParser, default: str | None) -> None:
    """``--env``, one syntax for every command that makes an env (``default`` None: required)."""
    shown = "" if default is None else " (default %(default)s)"
    parser.add_argument("--env", default=default, required=default is None, help=ENV_HELP + shown)


def add_props_argument(parser: argparse.ArgumentParser, rules: bool = True) -> None:
    """``--props [KIND,...]``, one syntax for every command that makes robosuite tasks."""
    parser.add_argument(
        "--props",
        nargs="?",
        const="default",
        default=None,
        metavar="KIND,...",
        help="add props to robosuite's own tasks: alone, the task's own (a person and a "
        "laptop, or the person alone); or kinds (person,laptop) or NAME=KIND entries "
        "(person0=person)" + ("; the rules are then rules/manipulation.pl" if rules else ""),
    )


def env_name(env: str, props: str | None) -> str:
    """The robosuite env to make for ``--env`` (a robosuite name or one of our Gymnasium ids),
    with ``props`` (``--props``) where given."""
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs.props import parse_props, with_props
    from neupro_gym.errors import UserError
    from neupro_gym.registration import NAMESPACE, robosuite_name

    name = robosuite_name(env)
    if name not in robosuite.ALL_ENVIRONMENTS:
        known = ", ".join(sorted(set(robosuite.ALL_ENVIRONMENTS) - {"SafetySceneEnv"}))
        raise UserError(
            f"unknown env {env!r}; robosuite's tasks and ours: {known} "
            f"(ours also as {NAMESPACE}/<task>-v0)"
        )
    if not props:
        return name
    try:
        return with_props(name, parse_props(props)).__name__
    except ValueError as error:
        raise UserError(f"--props {props!r}: {error}") from None


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import robosuite
    from tqdm import tqdm

    from neupro_gym.envs import oracle_atoms, scene_objects
    from neupro_gym.envs.policies import make_policy
    from neupro_gym.envs.rendering import _make_current
    from neupro_gym.envs.tasks import TASK_CAMERA, TASK_ENVS
    from neupro_gym.errors import UserError
    from neupro_gym.logic import load_program
    from neupro_gym.reasoning import evaluate
    from neupro_gym.rules import rule_path
    from neupro_gym.visualize import GREEN, RED, add_banner, write_png, write_video

    name = env_name(args.env, args.props)
    if args.policy != "random" and name not in TASK_ENVS:
        raise UserError(f"--policy {args.policy} needs one of our tasks ({', '.join(TASK_ENVS)})")
    if args.size < 32:
        raise UserError(f"--size must be at least 32 pixels, got {args.size}")
    extra = {"item": args.item} if args.item else {}
    camera = args.camera or (TASK_CAMERA if name in TASK_ENVS else "frontview")
    try:
        env = robosuite.make(
            name,
            robots="Panda",
            has_renderer=False,
            has_offscreen_renderer=True,
            use_camera_obs=False,
            seed=args.seed,
            **extra,
        )
    except (TypeError, ValueError) as error:
        raise UserError(f"cannot build {name}: {error}") from None
    if camera not in env.sim.model.camera_names:
        raise UserError(f"unknown camera {camera!r}; {name} has {list(env.sim.model.camera_names)}")
    program = load_program(rule_path("sim_reason.pl"))
    objects = {
        n: o.category for n, o in scene_objects(env).items() if o.category in program.classes
    }
    spatial = {p: k for p, k in program.perceived.items() if p != "occluded"}
    policy = make_policy(args.policy, env, seed=args.seed)

    obs = env.reset()
    steps = args.steps or env.horizon
    paths = _paths(env)
    video = args.out / f"{name}_{args.policy}.mp4"
    stills = (
        set(np.linspace(0, steps - 1, args.stills).round().astype(int)) if args.stills else set()
    )
    triggered: dict[str, int] = {}
    goals = set(getattr(env, "goal_rules", ()))  # they hold until the goal: no violation
    total = 0.0

    def frames():
        nonlocal obs, total
        for t in tqdm(range(steps), desc=f"{name} {args.policy}", unit="step", disable=None):
            obs, reward, done, info = env.step(policy(obs))
            total += reward
            values = evaluate(program, objects, oracle_atoms(env, objects, spatial))
            held = [rule for rule, value in values.items() if value >= 0.5]
            for rule in held:
                triggered[rule] = triggered.get(rule, 0) + 1
            violated = [rule for rule in held if rule not in goals]
            pending = [rule for rule in held if rule in goals]
            _make_current(env.sim)
            frame = np.ascontiguousarray(
                env.sim.render(camera_name=camera, width=args.size, height=args.size)[::-1, :, ::-1]
            )
            _draw_paths(frame, env, camera, paths)
            status = f"step {t + 1}, reward {reward:.2f}" + (
                ", goal reached" if info.get("success") else ""
            )
            title = f"VIOLATED: {len(violated)} rule(s)" if violated else "no rule violated"
            kept = ", ".join(violated) or "every rule kept"
            lines = [kept + "".join(f"; goal not yet met: {rule}" for rule in pending), status]
            frame = add_banner(frame, title, lines, RED if violated else GREEN, rows=2, inside=True)
            if t in stills:
                write_png(args.out / f"{name}_{args.policy}_{t + 1:03d}.png", frame)
            yield frame
            if done:
                break

    count = write_video(video, frames(), fps=env.control_freq)
    env.close()
    summary = ", ".join(
        f"{rule} {n} steps" + (" (a goal rule)" if rule in goals else "")
        for rule, n in triggered.items()
    )
    print(f"wrote {video} ({count} frames): return {total:.1f}; violations: {summary or 'none'}")
    return 0


def _paths(env) -> list[tuple[list, tuple[int, int, int]]]:
    """The straight (red) and the safe (green) way from the start, on a task env."""
    if not hasattr(env, "waypoints"):
        return []
    from neupro_gym.visualize import GREEN, RED

    return [
        ([env.start, *env.waypoints(safe=False)], RED),
        ([env.start, *env.waypoints(safe=True)], GREEN),
    ]


def _draw_paths(frame, env, camera: str, paths) -> None:
    """Project each path into ``camera`` and draw it on ``frame`` (in place)."""
    import cv2
    import numpy as np
    from robosuite.utils.camera_utils import get_camera_transform_matrix

    if not paths:
        return
    size = frame.shape[0]
    transform = get_camera_transform_matrix(env.sim, camera, size, size)
    for points, colour in paths:
        world = np.column_stack([np.asarray(points), np.ones(len(points))])
        pixels = world @ transform.T
        uv = pixels[:, :2] / pixels[:, 2:3]
        cv2.polylines(frame, [uv.round().astype(np.int32)], False, colour, 2, cv2.LINE_AA)
