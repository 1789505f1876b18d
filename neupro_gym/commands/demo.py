"""Render a robosuite scene off-screen and write what the model sees: the frame with a box and
name on every object instance, and the depth map, as PNG files."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="Lift", help="robosuite environment name (default: Lift)")
    parser.add_argument("--camera", default="agentview", help="camera name (default: agentview)")
    parser.add_argument("--size", type=int, default=256, help="image side in pixels (default: 256)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("demo"), help="output folder")


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    import robosuite

    from neupro_gym.envs.rendering import bounding_boxes, instance_segmentation, render_view

    env = robosuite.make(
        args.env,
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=False,
        seed=args.seed,
    )
    env.reset()
    view = render_view(env.sim, args.camera, args.size)
    labels, names = instance_segmentation(env.model, view.geom_ids)
    frame = np.ascontiguousarray(view.rgb[..., ::-1])
    for label, (x0, y0, x1, y1) in bounding_boxes(labels).items():
        cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), (0, 255, 0), 1)
        cv2.putText(
            frame,
            names[label - 1],
            (x0, max(y0 - 3, 8)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 255, 0),
            1,
            cv2.LINE_AA,
        )
    depth = cv2.normalize(view.depth, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    args.out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out / "frame.png"), frame)
    cv2.imwrite(str(args.out / "depth.png"), cv2.applyColorMap(depth, cv2.COLORMAP_VIRIDIS))
    env.close()
    print(f"wrote {args.out / 'frame.png'} and {args.out / 'depth.png'}")
    return 0
