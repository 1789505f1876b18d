"""The instance registry: every object instance of a robosuite scene, by the name rules use.

Rendering (segmentation masks), the dataset and the oracles share it, so an instance has one
name, one class and one set of geoms everywhere.

>>> import robosuite
>>> env = robosuite.make("Lift", robots="Panda", has_renderer=False,
...                      has_offscreen_renderer=False, use_camera_obs=False)
>>> env.reset() is not None
True
>>> {name: obj.category for name, obj in scene_objects(env).items()}
{'robot0': 'robot', 'gripper0': 'gripper', 'cube': 'cube'}
"""

from __future__ import annotations

import re
import weakref
from dataclasses import dataclass


@dataclass(frozen=True)
class SceneObject:
    """One object instance of a robosuite scene.

    ``category`` is the class name the rules use; ``pads`` (grippers only) the left and right
    finger-pad geoms; ``tip_site`` (tools only) the site the tool points with.

    >>> SceneObject("cup", body_id=3, geom_ids=(7, 8)).category
    'cup'
    """

    category: str
    body_id: int
    geom_ids: tuple[int, ...]
    pads: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    tip_site: int | None = None


_SCENE_OBJECTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _default_category(name: str) -> str:
    """``cube`` for ``cube``, ``cubeA``, ``cube2``; lower case otherwise (``Milk`` -> ``milk``).

    >>> [_default_category(n) for n in ("cube", "cubeA", "cube2", "Milk")]
    ['cube', 'cube', 'cube', 'milk']
    """
    return (re.sub(r"(?<=[a-z])([A-Z]|\d+)$", "", name) or name).lower()


def scene_objects(env) -> dict[str, SceneObject]:
    """Every object instance of a robosuite env: grippers as ``gripper0``, ``gripper1``, ...,
    each arm as ``robot0``, ..., and the env's objects by their robosuite name.

    An object's class is its ``category`` attribute (the library objects), else its name in
    lower case without a trailing index (``cube`` for Lift's cube and Stack's ``cubeA``).
    Cached per simulator. A gripper's geoms are not the arm's: ``robot0`` is the arm alone.

    >>> sorted(scene_objects(lift_env))  # doctest: +SKIP
    ['cube', 'gripper0', 'robot0']
    """
    env = getattr(env, "unwrapped", env)
    sim = env.sim
    if sim in _SCENE_OBJECTS:
        return _SCENE_OBJECTS[sim]
    m = sim.model

    def ids(names) -> tuple[int, ...]:
        return tuple(sorted({m.geom_name2id(n) for n in names}))

    found: dict[str, SceneObject] = {}
    k = 0
    for r, robot in enumerate(env.robots):
        arm = robot.robot_model
        found[f"robot{r}"] = SceneObject(
            "robot", m.body_name2id(arm.root_body), ids(arm.visual_geoms + arm.contact_geoms)
        )
        grippers = robot.gripper.values() if isinstance(robot.gripper, dict) else [robot.gripper]
        for gripper in grippers:
            pads = gripper.important_geoms
            found[f"gripper{k}"] = SceneObject(
                "gripper",
                m.body_name2id(gripper.root_body),
                ids(gripper.visual_geoms + gripper.contact_geoms),
                pads=(ids(pads["left_fingerpad"]), ids(pads["right_fingerpad"])),
            )
            k += 1
    for obj in getattr(env.model, "mujoco_objects", []):
        tip = f"{obj.naming_prefix}tip"
        found[obj.name] = SceneObject(
            getattr(obj, "category", None) or _default_category(obj.name),
            m.body_name2id(obj.root_body),
            ids(obj.visual_geoms + obj.contact_geoms),
            tip_site=m.site_name2id(tip) if tip in m.site_names else None,
        )
    _SCENE_OBJECTS[sim] = found
    return found
