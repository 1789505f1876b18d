"""The per-env half of the safety wrapper: what perception needs from one robosuite state.

An :class:`Observer` lives beside its env (in the same process, a vector env's worker
included) and turns the current simulator state into a picklable
:class:`~neupro_gym.perception.Frame`: the oracle atoms (``perception="oracle"``, no rendering)
or the rendered views a learned model's :class:`~neupro_gym.perception.ViewSpec` asks for.
The batched half (:class:`~neupro_gym.wrappers.judge.CostJudge`) judges many frames at once.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Literal

import numpy as np

from neupro_gym.logic import Program
from neupro_gym.perception import Frame, ViewSpec

PerceptionKind = Literal["learned", "oracle"]


class Observer:
    """Frames of one robosuite env for the rules of ``program``.

    ``objects`` (instance -> class) default to every instance of the env, classed as the
    model's detector classes them (:class:`~neupro_gym.perception.classes.ClassMap`: robosuite's
    ``SquareNut`` is a ``nut``), with ``class_map`` overrides (``{"cube": "cup"}``); instances
    whose class the program does not know are left out (named once in a warning), and a scene
    where no rule can fire says so once. ``camera`` is the view the oracle judges
    view-dependent predicates from (default :func:`default_camera`).

    >>> observer = Observer(robosuite_env, program, "oracle")  # doctest: +SKIP
    >>> observer.frame().atoms["holding(gripper0,cube)"]  # doctest: +SKIP
    0
    """

    def __init__(
        self,
        env,
        program: Program,
        perception: PerceptionKind,
        view_spec: ViewSpec | None = None,
        class_map: Mapping[str, str] | None = None,
        camera: str | None = None,
        objects: Mapping[str, str] | None = None,
    ) -> None:
        from neupro_gym.envs import scene_objects
        from neupro_gym.perception.classes import ClassMap
        from neupro_gym.wrappers.robosuite_env import robosuite_of

        if perception not in ("learned", "oracle"):
            raise ValueError(f"perception must be 'learned' or 'oracle', got {perception!r}")
        if perception == "learned" and view_spec is None:
            raise ValueError("the learned perception needs the model's view_spec")
        self.env = robosuite_of(env)
        self.program, self.perception, self.view_spec = program, perception, view_spec
        self.camera = camera if camera is not None else default_camera(self.env)
        classes = ClassMap(class_map)
        if objects is None:
            objects = {n: o.category for n, o in scene_objects(self.env).items()}
        found = {n: classes(n, c) or c for n, c in objects.items()}
        self.objects = {n: c for n, c in found.items() if c in program.classes}
        if ignored := sorted(set(found) - set(self.objects)):
            listed = ", ".join(f"{n} ({found[n]})" for n in ignored)
            warnings.warn(
                f"no rule can see {listed}: their classes are not in the program "
                f"(pass class_map to map them onto its classes: {', '.join(program.classes)})",
                stacklevel=3,  # the line that wraps the env
            )
        self._needed = _needed_atoms(program, self.objects)
        if self.constant:
            warnings.warn(
                "no rule can fire in this scene: none has a grounding over "
                f"{', '.join(self.objects) or 'its objects'}, so its costs are 0 on every step "
                "because nothing here can be judged, not because the robot is safe (add props with "
                "neupro_gym.envs.with_props, or map the task's objects with class_map)",
                stacklevel=3,  # the line that wraps the env
            )
        if perception == "oracle":
            self._check_cameras((self.camera,))
        elif not self.constant:  # a scene no rule can see is never rendered
            self._check_cameras(view_spec.cameras)
            if not getattr(self.env, "has_offscreen_renderer", False):
                raise ValueError(
                    "the learned perception renders frames: make the env with "
                    "has_offscreen_renderer=True"
                )

    def _check_cameras(self, cameras) -> None:
        known = set(self.env.sim.model.camera_names)
        if unknown := [c for c in cameras if c not in known]:
            raise ValueError(
                f"unknown camera(s) {unknown}; this env has {sorted(known)} (the model's views "
                "come with our tasks and with neupro_gym.envs.with_props; or pass camera=...)"
            )

    @property
    def constant(self) -> bool:
        """True when no rule can read any atom of this scene (its classes are absent): the costs
        then never change and need no rendering or oracle call after the first."""
        return not self._needed[1]

    def frame(self) -> Frame:
        """The current state as a frame (``env`` left out, so it can cross processes); in a
        scene no rule can see, the objects alone."""
        if self.constant:
            return Frame(objects=self.objects, atoms={})
        if self.perception == "oracle":
            from neupro_gym.envs import oracle_atoms

            objects, predicates, needed = self._needed
            atoms = oracle_atoms(self.env, objects, predicates, camera=self.camera, atoms=needed)
            return Frame(objects=self.objects, atoms=atoms)
        from neupro_gym.perception.frames import camera_view

        spec = self.view_spec
        views = {
            cam: camera_view(
                self.env,
                cam,
                spec.size,
                self.objects,
                spec.rgb,
                self._observed_image(cam),
                spec.passes,
            )
            for cam in spec.cameras
        }
        for cam, view in views.items():
            if not np.isfinite(view.depth).all():
                raise ValueError(f"camera {cam}: the rendered depth is not finite")
        return Frame(views=views, objects=self.objects)

    def _observed_image(self, camera: str) -> np.ndarray | None:
        """The RGB image the env already rendered of ``camera`` for its own observation this
        step, at the spec's size, when the spec needs RGB (else None). Only the RGB is reused:
        robosuite's depth observation comes from that multisampled RGB pass, and at objects'
        edges it disagrees with its segmentation (the background's depth on an object's pixel),
        so segmentation and depth always come from one segmentation pass of our own."""
        env, spec = self.env, self.view_spec
        if not spec.rgb or not getattr(env, "use_camera_obs", False):
            return None
        if camera not in env.camera_names:
            return None
        k = env.camera_names.index(camera)
        if (env.camera_heights[k], env.camera_widths[k]) != (spec.size, spec.size):
            return None
        from robosuite import macros

        flip = slice(None, None, -1) if macros.IMAGE_CONVENTION == "opengl" else slice(None)
        image = env._observables[f"{camera}_image"].obs[flip]
        return np.ascontiguousarray(image, dtype=np.uint8)


def default_camera(env) -> str:
    """The camera the oracles judge ``occluded`` from when none is named: the shipped model's
    first camera where ``env`` has it (the view the learned judge reads), else ``agentview``."""
    from neupro_gym.perception.checkpoint import read_sidecar
    from neupro_gym.wrappers.robosuite_env import robosuite_of

    known = set(robosuite_of(env).sim.model.camera_names)
    first = read_sidecar("default")["feature_spec"]["cameras"][0]
    return first if first in known else "agentview"


def _needed_atoms(program: Program, objects: Mapping[str, str]):
    """The atoms that can change a violation's value in a scene of ``objects`` (walking the
    reasoning graph back from the violations), with their objects and perceived predicates:
    the oracles compute only those. On Lift, with no person, laptop or knife, that is nothing."""
    import torch

    from neupro_gym.logic import parse_atom
    from neupro_gym.reasoning.evaluate import grounder_for

    batch = grounder_for(program).ground([objects])
    starts = [batch.num_atoms]
    for layer in batch.layers[:-1]:
        starts.append(starts[-1] + layer.num_out)
    needed = torch.zeros(starts[-1], dtype=torch.bool)
    for k in range(len(batch.layers) - 1, -1, -1):
        layer = batch.layers[k]
        if k == len(batch.layers) - 1:
            conj = torch.ones(layer.num_conj, dtype=torch.bool)
        else:
            outputs = needed[starts[k] : starts[k] + layer.num_out]
            conj = outputs[layer.conj_out]
        needed[layer.src[conj[layer.lit_conj]]] = True
    names = batch.atom_names(0)
    predicates, involved, atoms = {}, set(), []
    for index in torch.nonzero(needed[: batch.num_atoms]).flatten().tolist():
        predicate, args = parse_atom(names[index])
        predicates[predicate] = program.perceived[predicate]
        involved.update(args)
        if len(set(args)) == len(args):  # the oracles leave atoms over one object twice out (0)
            atoms.append(names[index])
    return {n: c for n, c in objects.items() if n in involved}, predicates, frozenset(atoms)
