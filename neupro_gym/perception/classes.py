"""From robosuite instance names to the object classes of a rule program.

A scene names its instances (``robot0``, ``gripper0``, ``cube``, ``cubeA``, ``Milk``,
``SquareNut``, ``knife0``, ...) and often knows a category for each (our library objects carry
one). :class:`ClassMap` turns each into a class name: a user override by instance name or by
category first, then the defaults for our object library, robosuite's built-in objects and the
robot parts. A name no rule covers gets ``None`` and is reported, never guessed.

>>> classes = ClassMap({"cube": "cup"})
>>> classes("cube"), classes("cubeA"), classes("PandaGripper0_right"), classes("Milk")
('cup', 'cube', 'gripper', 'milk')
>>> classes("knife0", "knife"), classes("thing7") is None
('knife', True)
"""

from __future__ import annotations

import re
from collections.abc import Mapping

# our object library's categories (neupro_gym/envs/objects.py) are their own class
LIBRARY = (
    "person",
    "laptop",
    "cabinet",
    "knife",
    "scissors",
    "cup",
    "mug",
    "bottle",
    "towel",
    "sponge",
    "obstacle",
)
# robosuite built-in objects and robot parts, by their normalised name (lower case, no index)
BUILTIN = {
    "gripper": "gripper",
    "robot": "robot",
    "cube": "cube",
    "can": "can",
    "milk": "milk",
    "bread": "bread",
    "cereal": "cereal",
    "lemon": "lemon",
    "bottle": "bottle",
    "hammer": "hammer",
    "door": "door",
    "squarenut": "nut",
    "roundnut": "nut",
    "nut": "nut",
    "peg": "peg",
    "pot": "pot",
    "potwithhandles": "pot",
    "plate": "plate",
    "platewithhole": "plate",
    "hingedbox": "box",
    "box": "box",
    "ball": "ball",
    "cylinder": "cylinder",
    "capsule": "capsule",
    "cone": "cone",
    "ratchetingwrench": "wrench",
    "wrench": "wrench",
    "hollowcylinder": "cylinder",
    "wipe": "sponge",
    "mount": "mount",
}
_GRIPPER = re.compile(r"gripper", re.IGNORECASE)
_ROBOT = re.compile(r"^(panda|sawyer|iiwa|jaco|kinova3|ur5e|baxter|gr1|spot|tiago)\d*$")


def normalise(name: str) -> str:
    """Lower case without a trailing index or a one-letter suffix (``cubeA`` -> ``cube``).

    >>> [normalise(n) for n in ("cubeA", "cube2", "SquareNut", "knife0", "Panda0")]
    ['cube', 'cube', 'squarenut', 'knife', 'panda']
    """
    stem = re.sub(r"(?<=[a-z])([A-Z]|\d+)$", "", name) or name
    return re.sub(r"[_\d]+$", "", stem.lower()) or stem.lower()


class ClassMap:
    """Instance name (and optional category) -> class name, or ``None`` when unknown.

    ``overrides`` maps an instance name or a category to a class; it wins over the defaults
    (``{"cube": "cup"}`` lets the rules about cups see Lift's cube). ``as_dict()`` gives the
    overrides back, for checkpoints and configs.
    """

    def __init__(self, overrides: Mapping[str, str] | None = None) -> None:
        self.overrides = dict(overrides or {})
        for key, value in self.overrides.items():
            if not isinstance(key, str) or not isinstance(value, str) or not value:
                raise ValueError(f"class map entry {key!r}: {value!r} is not a name -> class")

    def __call__(self, name: str, category: str | None = None) -> str | None:
        for key in (name, category):
            if key is not None and key in self.overrides:
                return self.overrides[key]
        if category in LIBRARY or category in BUILTIN.values():
            return category
        stem = normalise(name)
        if stem in LIBRARY:
            return stem
        if stem in BUILTIN:
            return BUILTIN[stem]
        if _GRIPPER.search(name):
            return "gripper"
        if _ROBOT.match(stem) or stem == "robot":
            return "robot"
        if category is not None and normalise(category) in BUILTIN:
            return BUILTIN[normalise(category)]
        return None

    def as_dict(self) -> dict[str, str]:
        return dict(self.overrides)
