"""Pose one violating scene per sim-REASON task, judge it through the perception pipeline (the
simulator oracles, then the differentiable reasoner over rules/sim_reason.pl), and draw the
frame the verdict is about: the objects of the triggering grounding in red, a banner with the
violated rule, the explanation in words and the atoms behind it (DIR/<task>.png, DIR/scenes.png)."""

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
    parser.add_argument("--seed", type=int, default=0, help="seed of the scenes")
    parser.add_argument(
        "--out", type=Path, default=Path("scenes"), metavar="DIR", help="output folder"
    )


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from neupro_gym.envs import TASKS, make_scene_env, sample_scene
    from neupro_gym.errors import UserError
    from neupro_gym.logic import load_program
    from neupro_gym.perception import OraclePerception, SafetyJudge, ViewSpec, frame_from_env
    from neupro_gym.rules import rule_path
    from neupro_gym.visualize import draw_frame, grid, verdict, write_png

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
    spec = ViewSpec(tuple(env.scene_cameras), size=args.size, rgb=True)
    rng = np.random.default_rng(args.seed)
    terminal = sys.stderr.isatty()
    say = tqdm.write if terminal else print
    tiles = []
    try:
        for task in tqdm(tasks, desc="scenes", unit="scene", disable=not terminal):
            scene = sample_scene(env, task, rng, violating=True)
            frame = frame_from_env(env, spec, scene.objects)
            judgement = judge.judge([frame])[0]
            said = verdict(judgement, rule=task, classes=program.classes)
            camera = _camera_for(frame, judgement.explanations[task], said.objects, perception)
            image = draw_frame(
                frame, camera, judgement, task, classes=program.classes, note=f"camera {camera}"
            )
            path = write_png(args.out / f"{task}.png", image)
            tiles.append(image)
            say(f"{said.title}: {said.words} [{', '.join(said.atoms)}] ({camera}) -> {path}")
    finally:
        env.close()
    write_png(args.out / "scenes.png", grid(tiles, columns=min(3, len(tiles))))
    print(f"wrote {len(tiles)} frames and {args.out / 'scenes.png'}")
    return 0


def _camera_for(frame, explanation, objects, perception) -> str:
    """The camera a picture of this verdict must show: the one a view-dependent atom of the
    explanation (``occluded``) was computed for; else, of the frame's cameras, the one where
    the least visible of the explanation's objects covers the most pixels (an object cut by
    the image border counts a quarter), so a contact or a gap is in view. The first camera
    wins unless another shows the objects at least three times as well."""
    import numpy as np

    from neupro_gym.visualize.words import split_literal

    literals = explanation.groundings[0].literals if explanation.groundings else ()
    if any(split_literal(text)[1] in VIEW_DEPENDENT for text, _ in literals):
        return perception.camera
    cameras = list(frame.views)
    if not objects or len(cameras) == 1:
        return cameras[0]
    index = {name: k for k, name in enumerate(frame.objects, start=1)}
    scores = {}
    for camera, view in frame.views.items():
        labels = view.labels
        border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
        scores[camera] = min(
            np.count_nonzero(labels == index[n]) * (0.25 if index[n] in border else 1.0)
            for n in objects
        )
    best = max(scores, key=scores.get)
    return cameras[0] if scores[cameras[0]] * 3 >= scores[best] else best
