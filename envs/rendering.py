"""Off-screen views of a robosuite scene: RGB, metric depth and per-pixel geom ids.

Images come back top row first (the OpenCV convention), whatever ``robosuite.macros`` says.

>>> import robosuite
>>> env = robosuite.make("Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
...                      use_camera_obs=False)  # doctest: +SKIP
>>> env.reset()  # doctest: +SKIP
>>> view = render_view(env.sim, "agentview", 128)  # doctest: +SKIP
>>> view.rgb.shape, view.depth.dtype  # doctest: +SKIP
((128, 128, 3), dtype('float32'))
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from robosuite.utils.camera_utils import get_real_depth_map

BACKGROUND = -1
GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing an array to the enum is slow
RENDER_TRIES = 3  # passes whose depth buffer reads back out of [0, 1] are rendered again
# What a segmentation + depth pass draws, by MuJoCo geom group. robosuite puts collision geoms
# in group 0 and visual meshes in group 1: "visual" draws what its RGB pass draws (groups 1 and
# 2, robosuite's own option); "collision" the collision geoms alone (the arm's simplified
# meshes, the objects' primitive shapes), in a quarter of the time (benchmarks/render_passes.py).
# Both are drawn in a context of our own without multisampling: robosuite's multisampled
# resolve blends the ids of two geoms at an edge.
PASS_GROUPS = {"visual": (1, 2), "collision": (0,)}


class RenderError(RuntimeError):
    """Off-screen rendering gave no valid frame."""


@dataclass(frozen=True)
class View:
    """One camera's frame: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres,
    ``geom_ids`` (H, W) int32 MuJoCo geom id per pixel (``BACKGROUND`` where no geom)."""

    camera: str
    rgb: np.ndarray
    depth: np.ndarray
    geom_ids: np.ndarray


def render_view(
    sim, camera: str, size: int, depth_ids: tuple[np.ndarray, np.ndarray] | None = None
) -> View:
    """Render ``camera`` at ``size`` x ``size``: one RGB pass, plus one segmentation pass with
    depth unless that pass of this very state (:func:`render_depth_ids`) is given.

    The depth is the segmentation pass's, so it matches the geom ids pixel for pixel: the RGB
    pass is multisampled, and at the edge of an object its depth can be the background's."""
    _make_current(sim)
    rgb = sim.render(camera_name=camera, width=size, height=size)
    depth, geom_ids = render_depth_ids(sim, camera, size) if depth_ids is None else depth_ids
    return View(camera=camera, rgb=np.ascontiguousarray(rgb[::-1]), depth=depth, geom_ids=geom_ids)


def render_depth_ids(
    sim, camera: str, size: int, passes: str = "visual"
) -> tuple[np.ndarray, np.ndarray]:
    """One segmentation pass with depth (no RGB, about a quarter of an RGB pass): the (H, W)
    float32 depth in metres and the (H, W) int32 geom ids, top row first. ``passes`` names
    the geoms drawn (:data:`PASS_GROUPS`): ``"collision"`` skips the visual meshes."""
    if passes not in PASS_GROUPS:
        raise ValueError(f"passes must be one of {', '.join(PASS_GROUPS)}, not {passes!r}")
    # A pass rarely reads back garbage (NaN or 4.6e19 where GL wrote nothing): make the env's
    # context current again and render again.
    for _ in range(RENDER_TRIES):
        _make_current(sim)
        if getattr(sim, "_render_context_offscreen", None) is None:  # a stand-in simulator
            seg, depth = sim.render(
                camera_name=camera, width=size, height=size, depth=True, segmentation=True
            )
            geom_ids = np.where(seg[..., 0] == GEOM, seg[..., 1], BACKGROUND)
        else:
            context = perception_context(sim, size)
            geom_ids, depth = context.render(sim, camera, size, PASS_GROUPS[passes])
        if np.isfinite(depth).all() and depth.min() >= 0.0 and depth.max() <= 1.0:
            break
    else:
        raise RenderError(
            f"camera {camera!r}: the depth buffer read back out of [0, 1] (from {depth.min():.3g} "
            f"to {depth.max():.3g}) in {RENDER_TRIES} passes in a row"
        )
    metres = get_real_depth_map(sim, depth)[::-1]
    return (
        np.ascontiguousarray(metres, dtype=np.float32),
        np.ascontiguousarray(geom_ids[::-1], dtype=np.int32),
    )


class PerceptionContext:
    """A second MuJoCo render context in the env's GL context, for the segmentation + depth
    passes: no multisampling (a pixel's id and depth are one geom's, never a blend), the geom
    groups of the pass, its own scene and camera, so robosuite's context and options are left
    as they are. It lives on robosuite's render context (:func:`perception_context`) and is
    freed with it, in that GL context; it binds robosuite's buffer back after each pass, so the
    env's own renders (observations, videos) are unaffected.
    """

    def __init__(self, sim, size: int) -> None:
        model = sim.model._model
        own = (model.vis.global_.offwidth, model.vis.global_.offheight)
        samples = model.vis.quality.offsamples
        model.vis.global_.offwidth = model.vis.global_.offheight = size
        model.vis.quality.offsamples = 0
        try:
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            model.vis.global_.offwidth, model.vis.global_.offheight = own
            model.vis.quality.offsamples = samples
        self.size = size
        self.option = mujoco.MjvOption()
        self.scene = mujoco.MjvScene(model, maxgeom=10_000)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.perturb = mujoco.MjvPerturb()
        self._tables: dict[tuple[int, ...], tuple[tuple, np.ndarray]] = {}

    def render(
        self, sim, camera: str, size: int, groups: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(geom_ids, depth)`` of the geom ``groups`` of ``sim``'s state, bottom row first
        (as ``sim.render`` returns images): ``geom_ids`` (H, W) int32, ``BACKGROUND`` where no
        geom is drawn, ``depth`` in [0, 1]."""
        model, data = sim.model._model, sim.data._data
        self.option.geomgroup[:] = 0
        self.option.geomgroup[list(groups)] = 1
        self.camera.fixedcamid = sim.model.camera_name2id(camera)
        mujoco.mjv_updateScene(
            model, data, self.option, self.perturb, self.camera, mujoco.mjtCatBit.mjCAT_ALL,
            self.scene,
        )  # fmt: skip
        viewport = mujoco.MjrRect(0, 0, size, size)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        try:
            mujoco.mjr_render(viewport, self.scene, self.con)
            colour = np.empty((size, size, 3), np.uint8)
            depth = np.empty((size, size), np.float32)
            mujoco.mjr_readPixels(colour, depth, viewport, self.con)
        finally:
            own = sim._render_context_offscreen.con
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, own)
        segid = colour[..., 0].astype(np.int32)  # segid + 1, 0 where nothing is drawn
        segid |= colour[..., 1].astype(np.int32) << 8
        segid |= colour[..., 2].astype(np.int32) << 16
        table = self._segment_table(groups)
        np.minimum(segid, len(table) - 1, out=segid)
        return table[segid], depth

    def _segment_table(self, groups: tuple[int, ...]) -> np.ndarray:
        """segid + 1 -> geom id of the scene's geoms (``BACKGROUND`` for other scene objects,
        such as a site or a light). The scene holds the same geoms in the same order for the
        same groups, so the table is built once per groups (checked by the count and the last
        geom), not on every pass."""
        n = self.scene.ngeom
        last = self.scene.geoms[n - 1] if n else None
        check = (n, (last.objtype, last.objid, last.segid) if last is not None else None)
        cached = self._tables.get(groups)
        if cached is not None and cached[0] == check:
            return cached[1]
        table = np.full(n + 2, BACKGROUND, np.int32)
        for i in range(n):
            geom = self.scene.geoms[i]
            if geom.segid != -1 and geom.objtype == GEOM:
                table[geom.segid + 1] = geom.objid
        self._tables[groups] = (check, table)
        return table


def perception_context(sim, size: int = 128) -> PerceptionContext:
    """The :class:`PerceptionContext` of ``sim``'s off-screen render context, made on first
    use (and again for a larger ``size``) in the env's GL context."""
    owner = sim._render_context_offscreen
    context = getattr(owner, "neupro_perception", None)
    if context is None or context.size < size:
        _make_current(sim)
        if context is not None:
            context.con.free()
        context = owner.neupro_perception = PerceptionContext(sim, max(size, 128))
    return context


def _release_in_own_context() -> None:
    """Make robosuite free each render context's GL objects in that context.

    robosuite's ``MjRenderContext.__del__`` frees its MuJoCo context in whatever GL context is
    current; when another env's context is (an env garbage-collected while a second one
    renders, or robosuite's hard reset making a new one), that deletes the *other* context's
    framebuffers and textures of the same ids, and its depth then reads back NaN or garbage.
    Wrapped here: the context is made current first (our perception context freed with it),
    and with EGL the one current before is made current again.
    """
    from robosuite.utils.binding_utils import MjRenderContext

    original = MjRenderContext.__del__
    if getattr(original, "releases_in_own_context", False):
        return
    egl = display = None
    if os.environ.get("MUJOCO_GL") == "egl":  # imported now: a destructor may run at exit
        from OpenGL import EGL as egl
        from robosuite.renderers.context import egl_context as display

    def __del__(self) -> None:
        try:
            previous = egl.eglGetCurrentContext() if egl is not None else None
            own = getattr(self, "gl_ctx", None)
            if own is not None:
                own.make_current()
            perception = getattr(self, "neupro_perception", None)
            if perception is not None:
                perception.con.free()
        except Exception:  # a destructor never raises
            previous = own = None
        original(self)
        freed = getattr(own, "_context", None)
        try:
            if previous and (freed is None or previous.address != freed.address):
                none = egl.EGL_NO_SURFACE
                egl.eglMakeCurrent(display.EGL_DISPLAY, none, none, previous)
        except Exception:
            pass

    __del__.releases_in_own_context = True
    MjRenderContext.__del__ = __del__


def _make_current(sim) -> None:
    """Make the env's own GL context current: robosuite does not, so after another env in the
    process is closed or garbage-collected its frames would come back as garbage."""
    context = getattr(sim, "_render_context_offscreen", None)
    if context is not None:
        context.gl_ctx.make_current()


_release_in_own_context()


def instance_segmentation(model, geom_ids: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Map per-pixel geom ids to robosuite instances (a vectorised lookup, not a per-pixel loop).

    ``model`` is ``env.model`` (the robosuite task model). Returns the (H, W) int32 label image,
    0 for background and ``k`` for ``names[k - 1]``, and ``names``, the keys of
    ``model.instances_to_ids``: robosuite's ``{camera}_segmentation_instance`` scheme.
    """
    names = list(model.instances_to_ids)
    index = {name: k + 1 for k, name in enumerate(names)}
    mapping = model.geom_ids_to_instances
    table = np.zeros(max(max(mapping, default=0), int(geom_ids.max(initial=0))) + 2, np.int32)
    for geom, instance in mapping.items():
        table[geom + 1] = index[instance]
    return table[geom_ids + 1], names


def bounding_boxes(labels: np.ndarray) -> dict[int, tuple[int, int, int, int]]:
    """Tight pixel boxes ``(x0, y0, x1, y1)``, inclusive-exclusive, of every non-zero label."""
    boxes = {}
    for label in np.unique(labels):
        if label == 0:
            continue
        ys, xs = np.nonzero(labels == label)
        boxes[int(label)] = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    return boxes


def object_segmentation(geom_ids: np.ndarray, objects: Sequence[Sequence[int]]) -> np.ndarray:
    """Per-pixel 1-based index into ``objects`` (each a list of MuJoCo geom ids), 0 elsewhere.

    >>> object_segmentation(np.array([[-1, 3], [5, 7]]), [[3], [5, 7]]).tolist()
    [[0, 1], [2, 2]]
    """
    size = max([int(geom_ids.max(initial=0)), *(max(g, default=0) for g in objects)]) + 2
    table = np.zeros(size, np.int32)
    for k, geoms in enumerate(objects, start=1):
        table[np.asarray(geoms, dtype=np.int64) + 1] = k
    return table[geom_ids + 1]
