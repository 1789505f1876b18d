"""The perception interface backed by the simulator oracles: exact 0/1 atoms, no rendering.

>>> import robosuite
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> env = robosuite.make("Lift", robots="Panda", has_renderer=False,
...                      has_offscreen_renderer=False, use_camera_obs=False)  # doctest: +SKIP
>>> perception = OraclePerception(load_program(rule_path("sim_reason.pl")))  # doctest: +SKIP
>>> SafetyJudge(perception).judge([Frame(env=env)])[0].rule_values  # doctest: +SKIP
{'occlusion': 0.0, 'cabinet': 0.0, ...}
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from neupro_gym.envs import THRESHOLDS, Thresholds, oracle_atoms, scene_objects
from neupro_gym.logic import Program
from neupro_gym.perception.pipeline import Frame, Percept, class_map
from neupro_gym.reasoning import Grounder


class OraclePerception:
    """Reads every perceived atom from MuJoCo state (``frame.env``), for the frame's objects.

    A frame without ``objects`` uses every instance of the env whose class the program declares
    (``scene_objects(env)``; ``class_map`` renames instances' classes, e.g.
    ``{"cube": "cup"}``). Objects of classes the program does not know are left out and listed
    in ``unknown``. ``camera`` is the view that view-dependent predicates (``occluded``) are
    judged from; ``thresholds`` those of :func:`neupro_gym.envs.oracle_atoms`.
    """

    def __init__(
        self,
        program: Program,
        camera: str = "agentview",
        class_map: Mapping[str, str] | None = None,
        thresholds: Thresholds = THRESHOLDS,
    ) -> None:
        self.program = program
        self.camera = camera
        self.class_map = dict(class_map or {})
        self.thresholds = thresholds
        self.grounder = Grounder(program)
        self.unknown: dict[str, str] = {}

    def objects_of(self, env) -> dict[str, str]:
        """The instances of ``env`` this program can reason about, name -> class."""
        found = {
            name: self.class_map.get(name, obj.category) for name, obj in scene_objects(env).items()
        }
        known, self.unknown = class_map(found, self.program)
        return known

    def perceive(self, frames: Sequence[Frame]) -> Percept:
        objects, atoms = [], []
        for i, frame in enumerate(frames):
            if frame.env is None:
                raise ValueError(f"frame {i}: the oracle perception needs the live env (Frame.env)")
            scene = dict(frame.objects) if frame.objects is not None else self.objects_of(frame.env)
            objects.append(scene)
            atoms.append(
                oracle_atoms(
                    frame.env, scene, self.program.perceived, self.thresholds, camera=self.camera
                )
            )
        batch = self.grounder.ground(objects)
        return Percept(objects, batch, batch.values_from(atoms, dtype=torch.float32))
