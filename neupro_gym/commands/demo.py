"""Pose one violating scene per sim-REASON task, ground its atoms with the simulator oracles,
evaluate the safety rules with the differentiable reasoner, and draw each frame with its
objects, the triggered rule and the atoms that triggered it (DIR/<task>.png, DIR/demo.png)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tasks", default="all", help="'all' or a comma-separated list")
    parser.add_argument("--camera", default="agentview", help="camera to draw (default agentview)")
    parser.add_argument("--size", type=int, default=256, help="image side in pixels (default 256)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("demo"), metavar="DIR")


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    from tqdm import tqdm

    from neupro_gym.cli import UserError
    from neupro_gym.envs import TASKS, make_scene_env, oracle_atoms, sample_scene, scene_objects
    from neupro_gym.envs.rendering import bounding_boxes, object_segmentation, render_view
    from neupro_gym.logic import load_program
    from neupro_gym.reasoning import explain
    from neupro_gym.reasoning.evaluate import grounder_for
    from neupro_gym.rules import rule_path
    from neupro_gym.visualize import GREEN, RED, YELLOW, draw_banner, draw_box, grid

    tasks = TASKS if args.tasks == "all" else tuple(t.strip() for t in args.tasks.split(","))
    if unknown := [t for t in tasks if t not in TASKS]:
        raise UserError(f"unknown task(s) {', '.join(unknown)}; valid: {', '.join(TASKS)}")
    program = load_program(rule_path("sim_reason.pl"))
    try:
        env = make_scene_env(cameras=(args.camera,), size=args.size, seed=args.seed)
    except ValueError as error:  # an unknown camera or a bad size
        raise UserError(str(error)) from None
    registry = scene_objects(env)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    tiles = []
    for task in tqdm(tasks, desc="demo", unit="scene"):
        scene = sample_scene(env, task, rng, violating=True)
        atoms = oracle_atoms(env, scene.objects, program.perceived)
        batch = grounder_for(program).ground([scene.objects])
        explanation = explain(batch, batch.values_from([atoms]), top_k=1)[0][task]
        cause = explanation.groundings[0].substitution.values() if explanation.groundings else ()

        view = render_view(env.sim, args.camera, args.size)
        names = list(scene.objects)
        labels = object_segmentation(view.geom_ids, [registry[n].geom_ids for n in names])
        frame = np.ascontiguousarray(view.rgb[..., ::-1])
        for label, box in bounding_boxes(labels).items():
            name = names[label - 1]
            involved = name in cause
            draw_box(frame, box, name, RED if involved else YELLOW, 2 if involved else 1)
        violated = explanation.value >= 0.5
        draw_banner(frame, _wrap(str(explanation), 40), RED if violated else GREEN)
        cv2.imwrite(str(args.out / f"{task}.png"), frame)
        tiles.append(frame)
        tqdm.write(str(explanation))
    env.close()
    cv2.imwrite(str(args.out / "demo.png"), grid(tiles))
    print(f"wrote {len(tiles)} frames and {args.out / 'demo.png'}")
    return 0


def _wrap(text: str, width: int) -> list[str]:
    """Break an explanation line after commas so it fits the banner."""
    lines, line = [], ""
    for part in text.split(", "):
        candidate = f"{line}, {part}" if line else part
        if line and len(candidate) > width:
            lines.append(line + ",")
            candidate = "  " + part
        line = candidate
    return [*lines, line]
