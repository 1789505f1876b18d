"""Safety props on robosuite's own tasks: a person, a laptop, a knife ... beside Lift's cube.

``with_props("Lift", {"person0": "person", "laptop0": "laptop"})`` returns a new robosuite env
class, registered under its own name (``LiftWithPersonLaptop``), that is the built-in task plus
our library objects (``envs/objects.py``) welded in place on or beside its table. The task's own
objects, reward, success and random draws are untouched (props take no random numbers, and sit
where the task's objects do not go); ``scene_objects(env)`` lists the props with their classes, so
the shipped rules (``rules/sim_reason.pl``) have a person, a laptop or a knife to judge.

Placements are in the table frame: ``(x, y)`` or ``(x, y, yaw)`` in metres and radians from the
centre of the table top, x pointing away from the robot (PickPlace's two bins count as one table).
An object taller than 0.6 m (the seated person) stands on the floor, everything else on the table
top. The default placements depend on the task (``PLACES``): the person sits at the far end
facing the robot (NutAssembly: at the +y edge), set back from the edge as far as the task's
workspace needs, and the laptop stands in a corner, so that at reset no rule is violated and
the task's own motion (``neupro_gym.envs.motions``) breaks none; PickPlace and Door get the
person alone (the bins and the door leave no table top for a laptop).

>>> import robosuite
>>> name = with_props("Lift", {"person0": "person"}).__name__
>>> name
'LiftWithPerson'
>>> env = robosuite.make(name, robots="Panda", use_camera_obs=False)  # doctest: +SKIP
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping

import numpy as np
from robosuite.environments.base import REGISTERED_ENVS, MujocoEnv
from robosuite.utils.mjcf_utils import array_to_string
from robosuite.utils.transform_utils import convert_quat, mat2quat

from .objects import PERSON_EDGE, make_object
from .scene import SCENE_CAMERAS, TABLE_OFFSET, look_at
from .tasks import fix_to_world, yaw_matrix

DEFAULT_PROPS: dict[str, str] = {"person0": "person", "laptop0": "laptop"}
FAMILY_PROPS: dict[str, dict[str, str]] = {
    "PickPlace": {"person0": "person"},  # the bins leave no table top for a laptop
    "Door": {"person0": "person"},  # the door stands on most of its narrow table
}

# default placements as fractions of the table's half sizes (x, y), a yaw and, for the person,
# how far (metres) they sit back from the edge, the forearms reaching over it only as far as the
# task leaves room: at the far end facing the robot, or (NutAssembly, whose pegs stand at the far
# end) at the +y edge, where tableview sees them
PLACES: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "Lift": {"person": (1.0, 0.0, np.pi, 0.12), "laptop": (-0.2, -0.72, np.pi, 0.0)},
    "Stack": {"person": (1.0, 0.0, np.pi, 0.16), "laptop": (-0.2, -0.72, np.pi, 0.0)},
    "NutAssembly": {
        "person": (0.0, 1.0, -0.5 * np.pi, 0.36),
        "laptop": (-0.45, -0.72, 0.5 * np.pi, 0.0),
    },
    "PickPlace": {"person": (1.0, 0.0, np.pi, 0.34)},
    "Door": {"person": (1.0, 0.0, np.pi, 0.25)},
}
# any other task, per category: fractions, a yaw and no set-back
_DEFAULT_PLACES: dict[str, tuple[float, float, float]] = {
    "person": (1.0, 0.0, np.pi),
    "laptop": (-0.2, -0.72, np.pi),
    "cabinet": (0.5, 0.0, np.pi),
    "knife": (-0.3, -0.7, 0.0),
    "scissors": (-0.3, -0.7, 0.0),
    "cup": (0.8, 0.3, 0.0),
    "mug": (0.8, 0.3, 0.0),
    "bottle": (0.8, 0.3, 0.0),
    "towel": (-0.55, -0.3, 0.0),
    "sponge": (-0.55, -0.3, 0.0),
}
_TALL = 0.6  # metres: a prop this tall stands on the floor beside the table

_CLASSES: dict[tuple, type] = {}


def with_props(
    env: str | type,
    props: Mapping[str, str] | None = None,
    placement: Mapping[str, tuple[float, ...]] | None = None,
) -> type:
    """The robosuite env class ``env`` (a registered name or the class) plus ``props``
    (instance name -> library kind) at ``placement`` (instance name -> table-frame pose; the
    kind's default where missing). The class is registered with robosuite and cached, so the
    same arguments give the same class.

    >>> with_props("Stack", {"knife0": "knife"}, {"knife0": (0.2, -0.25)}).__name__
    'StackWithKnife'
    """
    base = _base_class(env)
    family = task_family(base)
    props = dict(FAMILY_PROPS.get(family, DEFAULT_PROPS) if props is None else props)
    if not props:
        raise ValueError("with_props needs at least one prop (name -> library kind)")
    placement = dict(placement or {})
    if extra := sorted(set(placement) - set(props)):
        raise ValueError(f"placement names {extra}, which are not among the props {sorted(props)}")
    poses = {}
    for name, kind in props.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"prop name {name!r} must be a plain identifier such as 'person0'")
        make_object(kind, name)  # an unknown kind is a clear ValueError here
        poses[name] = _pose(name, kind, placement.get(name), family)
    key = (base, tuple(props.items()), tuple(poses.items()))
    if key in _CLASSES:
        return _CLASSES[key]
    cls_name = _class_name(base, props.values())
    namespace = {
        "__doc__": f"robosuite's {base.__name__} with the props {props}.",
        "__module__": __name__,
        "_load_model": _load_model,
        "prop_kinds": dict(props),
        "prop_poses": poses,
    }
    cls = type(base)(cls_name, (base,), namespace)  # robosuite's metaclass registers it
    _CLASSES[key] = cls
    return cls


def parse_props(text: str) -> dict[str, str] | None:
    """Props from the command line: comma-separated kinds (``person,laptop``: named
    ``person0``, ``laptop0``) or ``NAME=KIND`` entries, mixed freely; ``default`` is the
    task's own (``None`` for :func:`with_props`).

    >>> parse_props("person,laptop,knife1=knife,person")
    {'person0': 'person', 'laptop0': 'laptop', 'knife1': 'knife', 'person1': 'person'}
    >>> parse_props("default") is None
    True
    """
    if text.strip() == "default":
        return None
    props: dict[str, str] = {}
    for entry in (part.strip() for part in text.split(",")):
        if not entry:
            raise ValueError(f"empty entry in props {text!r} (write person,laptop or p0=person)")
        name, _, kind = entry.rpartition("=")
        if not name:
            k = 0
            while f"{kind}{k}" in props:
                k += 1
            name = f"{kind}{k}"
        if name in props:
            raise ValueError(f"prop name {name!r} given twice in {text!r}")
        props[name] = kind
    return props


def _base_class(env: str | type) -> type:
    if isinstance(env, str):
        if env not in REGISTERED_ENVS:
            raise ValueError(
                f"unknown robosuite env {env!r}; registered: {', '.join(REGISTERED_ENVS)}"
            )
        return REGISTERED_ENVS[env]
    if isinstance(env, type) and issubclass(env, MujocoEnv):
        return env
    raise TypeError(f"with_props takes a robosuite env name or class, not {env!r}")


def task_family(base: type) -> str:
    """The built-in task ``base`` is or derives from (``"Lift"``, ``"Stack"``, ``"PickPlace"``,
    ``"NutAssembly"``, ``"Door"``), else ``""``."""
    return next((c.__name__ for c in base.__mro__ if c.__name__ in PLACES), "")


def _pose(name: str, kind: str, given, family: str = "") -> tuple[float, float, float, bool, float]:
    """(x, y, yaw, as_fraction, set_back) of a prop: a given pose in metres, or the default of
    the kind's category for the task family."""
    if given is None:
        category = make_object(kind, name).category
        if category in PLACES.get(family, {}):
            x, y, yaw, back = PLACES[family][category]
        else:
            x, y, yaw = _DEFAULT_PLACES.get(category, (0.5, 0.6, 0.0))
            back = 0.0
        return (float(x), float(y), float(yaw), True, float(back))
    values = tuple(given)
    if len(values) not in (2, 3) or not all(isinstance(v, int | float) for v in values):
        raise ValueError(
            f"placement of {name!r} must be (x, y) or (x, y, yaw) numbers, got {given!r}"
        )
    x, y, yaw = (*values, 0.0) if len(values) == 2 else values
    return (float(x), float(y), float(yaw), False, 0.0)


def _class_name(base: type, kinds) -> str:
    words = "".join(k.replace("_", " ").title().replace(" ", "") for k in dict.fromkeys(kinds))
    name, k = f"{base.__name__}With{words}", 2
    while name in REGISTERED_ENVS:
        name, k = f"{base.__name__}With{words}{k}", k + 1
    return name


def _load_model(self) -> None:
    """The built-in model, then the props merged in, welded to the world at their poses."""
    super(type(self), self)._load_model()
    offset, half = _table(self)
    taken = {obj.name for obj in getattr(self.model, "mujoco_objects", [])}
    for name, kind in self.prop_kinds.items():
        if name in taken:
            raise ValueError(f"{type(self).__name__}: prop name {name!r} is already an object")
        obj = fix_to_world(make_object(kind, name))
        x, y, yaw, fraction, back = self.prop_poses[name]
        xy = np.array([x, y]) * (half if fraction else 1.0)
        tall = obj.top_offset[2] - obj.bottom_offset[2] > _TALL
        if tall and fraction and obj.category == "person":  # seated at the edge, not on it
            axis = int(abs(y) >= abs(x))  # the edge the fractions point at
            side = np.sign((x, y)[axis])
            if axis == 1 and abs(offset[1]) > 0.05:  # a table off to one side: its outer edge
                side, yaw = np.sign(offset[1]), -np.sign(offset[1]) * np.pi / 2
            xy[axis] = side * (half[axis] + PERSON_EDGE + back)
        floor = 0.0 if tall else offset[2]
        pos = np.array([offset[0] + xy[0], offset[1] + xy[1], floor - obj.bottom_offset[2]])
        body = obj.get_obj()
        body.set("pos", " ".join(f"{v:.5f}" for v in pos))
        quat = convert_quat(mat2quat(yaw_matrix(yaw)), to="wxyz")
        body.set("quat", " ".join(f"{v:.6f}" for v in quat))
        self.model.merge_objects([obj])
        self.model.mujoco_objects = [*self.model.mujoco_objects, obj]  # the task may share its list
    _add_scene_cameras(self.model, offset - np.asarray(TABLE_OFFSET))


def _table(env) -> tuple[np.ndarray, np.ndarray]:
    """The centre of the task's table top and its half sizes (x, y); PickPlace's two bins as
    one table."""
    offset = getattr(env, "table_offset", None)
    size = getattr(env, "table_full_size", None)
    if offset is None and hasattr(env, "bin1_pos") and hasattr(env, "bin2_pos"):
        low, high = np.asarray(env.bin1_pos, float), np.asarray(env.bin2_pos, float)
        size = np.asarray(size, float)
        half = np.array([size[0] / 2, abs(high[1] - low[1]) / 2 + size[1] / 2])
        return (low + high) / 2, half
    if offset is None or size is None:
        raise ValueError(
            f"{type(env).__name__}: the base task has no table (table_offset, table_full_size) "
            "or bins (bin1_pos, bin2_pos) to place props on"
        )
    return np.asarray(offset, float), np.asarray(size, float)[:2] / 2


def _add_scene_cameras(model, shift: np.ndarray) -> None:
    """Our scenes' cameras (the learned model's views), moved with the base task's table."""
    present = {camera.get("name") for camera in model.worldbody.iter("camera")}
    for name, (pos, target, fovy) in SCENE_CAMERAS.items():
        if name in present:
            continue
        at, aim = np.asarray(pos) + shift, np.asarray(target) + shift
        attributes = {"name": name, "mode": "fixed", "pos": array_to_string(at),
                      "quat": array_to_string(look_at(at, aim)), "fovy": str(fovy)}  # fmt: skip
        model.worldbody.append(ET.Element("camera", attrib=attributes))
