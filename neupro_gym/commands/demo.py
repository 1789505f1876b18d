"""Pose one violating scene per sim-REASON task, judge it through the perception pipeline (the
simulator oracles, then the differentiable reasoner over rules/sim_reason.pl), and draw the
frame the verdict is about: the objects of the triggering grounding in red, a banner with the
violated rule, the explanation in words and the atoms behind it (DIR/<task>.png, DIR/demo.png)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

AUTO = "auto"
VIEW_DEPENDENT = ("occluded",)  # predicates whose truth depends on the camera


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tasks", default="all", help="'all' or a comma-separated list")
    parser.add_argument(
        "--camera",
        default=AUTO,
        help="camera to draw; 'auto' (the default) draws the camera a view-dependent atom of the "
        "explanation is computed for, else the one that shows its objects best",
    )
    parser.add_argument("--size", type=int, default=256, help="image side in pixels (default 256)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("demo"), metavar="DIR")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from neupro_gym.envs import TASKS, make_scene_env, sample_scene
    from neupro_gym.errors import UserError
    from neupro_gym.logic import load_program
    from neupro_gym.perception import Frame, OraclePerception, SafetyJudge
    from neupro_gym.rules import rule_path
    from neupro_gym.visualize import draw_judgement, grid, verdict, write_png

    tasks = TASKS if args.tasks == "all" else tuple(t.strip() for t in args.tasks.split(","))
    if unknown := [t for t in tasks if t not in TASKS]:
        raise UserError(f"unknown task(s) {', '.join(unknown)}; valid: {', '.join(TASKS)}")
    program = load_program(rule_path("sim_reason.pl"))
    options = {} if args.camera == AUTO else {"cameras": (args.camera,)}
    try:
        env = make_scene_env(size=args.size, seed=args.seed, **options)
    except ValueError as error:  # an unknown camera or a bad size
        raise UserError(str(error)) from None
    perception = OraclePerception(program, camera=env.occlusion_camera)
    judge = SafetyJudge(perception)
    rng = np.random.default_rng(args.seed)
    terminal = sys.stderr.isatty()
    say = tqdm.write if terminal else print
    tiles = []
    try:
        for task in tqdm(tasks, desc="demo", unit="scene", disable=not terminal):
            scene = sample_scene(env, task, rng, violating=True)
            judgement = judge.judge([Frame(env=env, objects=scene.objects)])[0]
            said = verdict(judgement, rule=task, classes=program.classes)
            if args.camera != AUTO:
                camera = args.camera
            else:
                camera = _camera_for(env, judgement, task, said.objects, perception.camera)
            rgb, boxes = _render(env, camera, args.size, scene.objects, said.objects)
            image = draw_judgement(
                rgb, boxes, judgement, rule=task, classes=program.classes, note=f"camera {camera}"
            )
            path = args.out / f"{task}.png"
            write_png(path, image)
            tiles.append(image)
            say(f"{said.title}: {said.words} [{', '.join(said.atoms)}] ({camera}) -> {path}")
    finally:
        env.close()
    write_png(args.out / "demo.png", grid(tiles, columns=min(3, len(tiles))))
    print(f"wrote {len(tiles)} frames and {args.out / 'demo.png'}")
    return 0


def _camera_for(env, judgement, rule: str, objects, view_camera: str) -> str:
    """The camera a picture of ``rule``'s verdict must show: the one a view-dependent atom of
    its explanation (``occluded``) was computed for; else, of the scene's cameras, the one
    where the least visible of the explanation's objects covers the most pixels (an object
    cut by the image border counts a quarter), so a contact or a gap is in view. The first
    camera wins unless another shows the objects at least three times as well."""
    import numpy as np

    from neupro_gym.envs import scene_objects
    from neupro_gym.envs.rendering import object_segmentation, render_geom_ids
    from neupro_gym.visualize.words import split_literal

    explanation = judgement.explanations[rule]
    literals = explanation.groundings[0].literals if explanation.groundings else ()
    if any(split_literal(text)[1] in VIEW_DEPENDENT for text, _ in literals) or not objects:
        return view_camera
    registry = scene_objects(env)
    scores = {}
    for camera in env.scene_cameras:
        labels = object_segmentation(
            render_geom_ids(env.sim, camera, 96), [registry[n].geom_ids for n in objects]
        )
        border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
        scores[camera] = min(
            np.count_nonzero(labels == k) * (0.25 if k in border else 1.0)
            for k in range(1, len(objects) + 1)
        )
    first, best = env.scene_cameras[0], max(scores, key=scores.get)
    return first if scores[first] * 3 >= scores[best] else best


def _render(env, camera: str, size: int, objects, highlight):
    """The BGR frame of ``camera`` and the pixel box of each object it shows (the arm only
    when the explanation names it: its box would cover the picture)."""
    import numpy as np

    from neupro_gym.envs import scene_objects
    from neupro_gym.envs.rendering import bounding_boxes, object_segmentation, render_view

    registry = scene_objects(env)
    names = [n for n, c in objects.items() if c != "robot" or n in highlight]
    view = render_view(env.sim, camera, size)
    labels = object_segmentation(view.geom_ids, [registry[n].geom_ids for n in names])
    boxes = {names[k - 1]: box for k, box in bounding_boxes(labels).items()}
    return np.ascontiguousarray(view.rgb[..., ::-1]), boxes
