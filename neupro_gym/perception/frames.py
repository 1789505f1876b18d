"""Frames from a live robosuite env: only the render passes a perception needs, per camera.

A learned model states what it needs as a :class:`ViewSpec`; :func:`frame_from_env` renders
exactly that (one segmentation+depth pass when no RGB is needed, one RGB+depth pass plus a
segmentation pass otherwise) and maps MuJoCo geom ids to the frame's objects.

>>> import robosuite
>>> env = robosuite.make("Lift", robots="Panda", has_renderer=False,
...                      has_offscreen_renderer=True, use_camera_obs=False)  # doctest: +SKIP
>>> env.reset()  # doctest: +SKIP
>>> frame = frame_from_env(env, ViewSpec(("agentview",), size=128, rgb=False))  # doctest: +SKIP
>>> frame.views["agentview"].labels.shape  # doctest: +SKIP
(128, 128)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from neupro_gym.perception.pipeline import Frame


@dataclass(frozen=True)
class ViewSpec:
    """Which cameras, at which square size, whether the RGB pass is needed, and what the
    segmentation + depth passes draw (``"collision"`` geoms or ``"visual"`` meshes)."""

    cameras: tuple[str, ...]
    size: int = 128
    rgb: bool = False
    passes: str = "collision"


@dataclass(frozen=True)
class CameraView:
    """One camera's view of a frame, top row first.

    ``depth`` (H, W) float32 metres; ``labels`` (H, W) int32, 0 for background and ``k`` for
    the k-th object of ``Frame.objects``; ``rgb`` (H, W, 3) uint8 or ``None`` when not rendered;
    ``intrinsics`` the 3x3 pinhole matrix and ``extrinsics`` the 4x4 camera-to-world pose
    (robosuite's ``camera_utils`` convention); ``passes`` what the depth and labels were
    rendered from (``"collision"``, ``"visual"``, or ``None`` when not known).
    """

    depth: np.ndarray
    labels: np.ndarray | None
    rgb: np.ndarray | None
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    passes: str | None = None


def camera_view(
    env,
    camera: str,
    size: int,
    objects: Mapping[str, str],
    rgb: bool,
    image: np.ndarray | None = None,
    passes: str = "collision",
) -> CameraView:
    """Render one camera of ``env`` with the passes a :class:`ViewSpec` asks for: segmentation
    with depth (drawing ``passes``), and RGB if ``rgb`` (unless ``image``, this step's RGB of
    the camera, is given)."""
    from robosuite.utils.camera_utils import (
        get_camera_extrinsic_matrix,
        get_camera_intrinsic_matrix,
    )

    from neupro_gym.envs import scene_objects
    from neupro_gym.envs.rendering import object_segmentation, render_depth_ids, render_view

    env = getattr(env, "unwrapped", env)
    sim = env.sim
    depth, geom_ids = render_depth_ids(sim, camera, size, passes)
    colour = image if rgb else None
    if rgb and image is None:
        colour = render_view(sim, camera, size, (depth, geom_ids)).rgb
    registry = scene_objects(env)
    labels = object_segmentation(geom_ids, [registry[name].geom_ids for name in objects])
    return CameraView(
        depth=depth,
        labels=labels,
        rgb=colour,
        intrinsics=get_camera_intrinsic_matrix(sim, camera, size, size),
        extrinsics=get_camera_extrinsic_matrix(sim, camera),
        passes=passes,
    )


def frame_from_env(env, spec: ViewSpec, objects: Mapping[str, str] | None = None) -> Frame:
    """Render ``spec`` from ``env``; ``objects`` (instance -> class) defaults to every
    instance of the env (``neupro_gym.envs.scene_objects``)."""
    if objects is None:
        from neupro_gym.envs import scene_objects

        objects = {name: obj.category for name, obj in scene_objects(env).items()}
    views = {
        cam: camera_view(env, cam, spec.size, objects, spec.rgb, passes=spec.passes)
        for cam in spec.cameras
    }
    return Frame(views=views, objects=dict(objects), env=env)
