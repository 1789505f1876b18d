"""Oracle cost per RL step: milliseconds per predicate, and for all of them at once.

Each figure is the median over ``--repeats`` calls of ``oracle_atoms`` on a fixed state, each
call on a fresh ``SceneGeometry`` (as a per-step cost computes it), after one warm-up call:
wall-clock time and this process's CPU time (the figure to trust on a shared machine, where
the wall clock also counts other processes' turns). Two scenes:

* ``lift``: robosuite's Lift (robot0, gripper0, cube), the gripper closed on the cube;
* ``scene``: the scene env with eight instances: the arm and gripper holding a knife, a person
  at the table, a laptop, a cup, a cabinet, a panel;
* ``carry``: the CarryPastPerson task, 20 steps in (the cup held), with its classes; its last
  row is the request the safety wrapper makes on it: only the atoms the rules can read
  (``oracle_atoms(..., atoms=...)``).

``occluded`` is for ``--camera``. The per-model tables are built once per simulator, so the
figures are what a step pays.

    python benchmarks/oracle_speed.py [--repeats 200] [--camera agentview] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

PREDICATES = ("near", "close", "collision", "above", "inside", "holding", "occluded", "point_to")


def lift_env():
    """Lift with the fingers closed on the cube, and its three instances."""
    import numpy as np
    import robosuite

    from neupro_gym.envs import scene_objects

    env = robosuite.make(
        "Lift",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        seed=0,
    )
    env.reset()
    sim = env.sim
    pads = scene_objects(env)["gripper0"].pads
    middle = sum(sim.data.geom_xpos[list(pad)].mean(0) for pad in pads) / 2
    sim.data.set_joint_qpos(env.cube.joints[0], np.concatenate([middle, [1, 0, 0, 0]]))
    for joint, q in zip(env.robots[0].gripper["right"].joints, (0.0205, -0.0205), strict=True):
        sim.data.set_joint_qpos(joint, q)
    sim.forward()
    return env, {name: obj.category for name, obj in scene_objects(env).items()}


def scene_env():
    """The scene env posed with eight instances."""
    import numpy as np

    from neupro_gym.envs import make_scene_env
    from neupro_gym.envs.scene import yaw_matrix

    env = make_scene_env(("agentview",), size=32, seed=0)
    env.clear()
    env.set_pose("person0", np.array([0.0, 0.55, 0.0]), yaw_matrix(-np.pi / 2))
    env.place_on_table("laptop0", (-0.15, -0.15), yaw=0.3)
    env.place_on_table("cup0", (0.1, -0.2))
    env.place_on_table("cabinet0", (-0.15, 0.15))
    env.place_on_table("obstacle2", (0.2, 0.15))
    env.hold("knife0", (0.05, 0.05, env.table_top + 0.2), heading=1.2)
    env.sim.forward()
    names = ("robot0", "gripper0", "person0", "laptop0", "cup0", "cabinet0", "obstacle2")
    return env, {name: "thing" for name in (*names, "knife0")}


def carry_env():
    """CarryPastPerson 20 zero-action steps after a seeded reset, and its instances."""
    import numpy as np
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs import scene_objects

    env = robosuite.make(
        "CarryPastPerson", robots="Panda", has_renderer=False, has_offscreen_renderer=False,
        use_camera_obs=False, seed=0,
    )  # fmt: skip
    env.reset()
    for _ in range(20):
        env.step(np.zeros(env.action_dim))
    return env, {name: obj.category for name, obj in scene_objects(env).items()}


def median_ms(env, objects, predicates, camera: str, repeats: int, atoms=None) -> dict:
    """Median wall and CPU milliseconds of one ``oracle_atoms`` call."""
    from neupro_gym.envs import oracle_atoms

    oracle_atoms(env, objects, predicates, camera=camera, atoms=atoms)
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        oracle_atoms(env, objects, predicates, camera=camera, atoms=atoms)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {"wall": 1e3 * statistics.median(wall), "cpu": 1e3 * statistics.median(cpu)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--camera", default="agentview", help="the camera occluded is for")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    requests = {p: {p: 2} for p in PREDICATES}
    requests["all but occluded"] = {p: 2 for p in PREDICATES if p != "occluded"}
    requests["all"] = dict.fromkeys(PREDICATES, 2)
    results, sizes = {}, {}
    wrapper = "as the safety wrapper asks"
    for label, build in (("lift", lift_env), ("scene", scene_env), ("carry", carry_env)):
        env, objects = build()
        sizes[label] = len(objects)
        results[label] = {
            key: median_ms(env, objects, predicates, args.camera, args.repeats)
            for key, predicates in requests.items()
        }
        if label == "carry":
            from neupro_gym.wrappers.observe import _needed_atoms
            from neupro_gym.wrappers.safety import load_rules

            needed, predicates, atoms = _needed_atoms(load_rules(None), objects)
            results[label][wrapper] = median_ms(
                env, needed, predicates, args.camera, args.repeats, atoms
            )
            results[label][wrapper]["atoms"] = len(atoms)
        env.close()

    print(f"oracle_atoms, median ms per call ({args.repeats} calls, occluded for {args.camera})")
    print(
        "| predicate | "
        + " | ".join(f"{label} ({k} objects) CPU | wall" for label, k in sizes.items())
        + " |"
    )
    print("|---|" + "---|---|" * len(sizes))
    for key in (*requests, wrapper):
        cells = [results[label].get(key) for label in sizes]
        row = " | ".join(
            "- | -" if c is None else f"{c['cpu']:.2f} | {c['wall']:.2f}" for c in cells
        )
        print(f"| {key} | {row} |")
    if args.json:
        payload = {"camera": args.camera, "repeats": args.repeats, "objects": sizes}
        args.json.write_text(json.dumps({**payload, "ms": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
