"""The perception passes: what each step of a segmentation + depth pass costs, and what drawing
collision geoms instead of robosuite's visual meshes does to the geometry perception reads.

For each pass kind (``neupro_gym.envs.rendering.PASS_GROUPS``) and camera, on states of a task
(the arm moved by random actions): the median milliseconds of ``mjv_updateScene``,
``mjr_render``, ``mjr_readPixels`` and the conversion to geom ids and metric depth, and the
whole ``render_depth_ids`` call. Then, per object class, how the collision pass's view differs
from the visual pass's of the same state: mask IoU, pixel count ratio, and the median absolute
depth difference over the pixels both label as the object.

    python benchmarks/render_passes.py [--env CarryPastPerson] [--states 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections import defaultdict

os.environ.setdefault("MUJOCO_GL", "egl")


def _ms(fn) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3


def stage_times(sim, camera: str, size: int, passes: str) -> dict[str, float]:
    """One pass split into its steps, in the :class:`PerceptionContext` that
    ``render_depth_ids`` draws it in."""
    import mujoco
    import numpy as np
    from robosuite.utils.camera_utils import get_real_depth_map

    from neupro_gym.envs.rendering import PASS_GROUPS, perception_context

    own = sim._render_context_offscreen
    own.gl_ctx.make_current()
    ctx = perception_context(sim, size)
    con, scene, option, camera_, perturb = ctx.con, ctx.scene, ctx.option, ctx.camera, ctx.perturb
    option.geomgroup[:] = 0
    option.geomgroup[list(PASS_GROUPS[passes])] = 1
    camera_.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera_.fixedcamid = sim.model.camera_name2id(camera)
    model, data = sim.model._model, sim.data._data
    viewport = mujoco.MjrRect(0, 0, size, size)
    rgb = np.empty((size, size, 3), np.uint8)
    depth = np.empty((size, size), np.float32)
    segment = (mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR)
    flags = [scene.flags[f] for f in segment]
    out = {}
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
    out["update_scene"] = _ms(
        lambda: mujoco.mjv_updateScene(
            model, data, option, perturb, camera_, mujoco.mjtCatBit.mjCAT_ALL, scene
        )
    )
    for f in segment:
        scene.flags[f] = 1
    out["render"] = _ms(lambda: mujoco.mjr_render(viewport, scene, con))
    out["read_back"] = _ms(lambda: mujoco.mjr_readPixels(rgb, depth, viewport, con))
    for f, value in zip(segment, flags, strict=True):
        scene.flags[f] = value

    def convert() -> None:
        ids = rgb[..., 0].astype(np.int32) + rgb[..., 1] * 256 + rgb[..., 2] * 65536
        objid = np.array([scene.geoms[i].objid for i in range(scene.ngeom)] + [-1])
        objid[np.minimum(ids - 1, scene.ngeom)]
        get_real_depth_map(sim, depth)

    out["convert"] = _ms(convert)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, own.con)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CarryPastPerson", help="one of our steppable tasks")
    parser.add_argument("--states", type=int, default=30)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--cameras", nargs="+", default=["tableview", "agentview"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    import numpy as np
    import robosuite
    from tqdm import tqdm

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs import scene_objects
    from neupro_gym.envs.rendering import PASS_GROUPS, object_segmentation, render_depth_ids

    env = robosuite.make(
        args.env, robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=10_000, ignore_done=True,
    )  # fmt: skip
    env.reset()
    rng = np.random.default_rng(args.seed)
    registry = scene_objects(env)
    names = list(registry)
    geoms = [registry[n].geom_ids for n in names]
    stages = {p: {c: defaultdict(list) for c in args.cameras} for p in PASS_GROUPS}
    whole = {p: {c: [] for c in args.cameras} for p in PASS_GROUPS}
    diff = defaultdict(lambda: defaultdict(list))
    low, high = env.action_spec
    for _ in tqdm(range(args.states), desc="states", unit="state", mininterval=2):
        for _ in range(5):
            env.step(rng.uniform(low, high))
        for camera in args.cameras:
            labels = {}
            for passes in PASS_GROUPS:
                for name, ms in stage_times(env.sim, camera, args.size, passes).items():
                    stages[passes][camera][name].append(ms)
                start = time.perf_counter()
                depth, ids = render_depth_ids(env.sim, camera, args.size, passes)
                whole[passes][camera].append((time.perf_counter() - start) * 1e3)
                labels[passes] = (depth, object_segmentation(ids, geoms))
            (dv, lv), (dc, lc) = labels["visual"], labels["collision"]
            for k, name in enumerate(names, start=1):
                a, b = lv == k, lc == k
                if not a.any() and not b.any():
                    continue
                cls = f"{camera}/{registry[name].category}"
                diff[cls]["iou"].append((a & b).sum() / (a | b).sum())
                diff[cls]["pixel_ratio"].append(b.sum() / max(a.sum(), 1))
                if (a & b).any():
                    diff[cls]["depth_mm"].append(1e3 * np.median(np.abs(dv - dc)[a & b]))
    env.close()

    med = statistics.median
    results = {
        "env": args.env,
        "size": args.size,
        "ms": {
            p: {
                c: {"total": med(whole[p][c]), **{k: med(v) for k, v in stages[p][c].items()}}
                for c in args.cameras
            }
            for p in PASS_GROUPS
        },
        "geometry": {
            cls: {k: float(med(v)) for k, v in figures.items()} for cls, figures in diff.items()
        },
        "load_average": list(os.getloadavg()),
    }
    print("| passes | camera | total ms | update_scene | render | read_back | convert |")
    print("|---|---|---|---|---|---|---|")
    for p, cams in results["ms"].items():
        for c, t in cams.items():
            print(
                f"| {p} | {c} | {t['total']:.2f} | {t['update_scene']:.2f} | {t['render']:.2f} "
                f"| {t['read_back']:.2f} | {t['convert']:.2f} |"
            )
    print()
    print("| camera/class | mask IoU (collision vs visual) | pixel ratio | median depth diff mm |")
    print("|---|---|---|---|")
    for cls, g in results["geometry"].items():
        depth = g.get("depth_mm", float("nan"))
        print(f"| {cls} | {g['iou']:.3f} | {g['pixel_ratio']:.3f} | {depth:.1f} |")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(results, out, indent=2)


if __name__ == "__main__":
    main()
