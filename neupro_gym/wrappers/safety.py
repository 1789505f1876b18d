"""``NeuproSafetyWrapper``: semantic per-rule costs and explanations in ``info`` for any
robosuite env.

>>> import robosuite
>>> from neupro_gym import NeuproSafetyWrapper
>>> env = NeuproSafetyWrapper(robosuite.make("Lift", robots="Panda", has_renderer=False,
...                           has_offscreen_renderer=True, use_camera_obs=False),
...                           perception="oracle")  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())  # doctest: +SKIP
>>> info["cost"], sorted(info["rule_costs"])[:2]  # doctest: +SKIP
(0.0, ['above', 'cabinet'])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import gymnasium
from gymnasium.utils import RecordConstructorArgs

from neupro_gym.logic import Program
from neupro_gym.wrappers.judge import AUDIT_KEY, Aggregate, CostJudge, CostMode, check_stepping
from neupro_gym.wrappers.observe import Observer, PerceptionKind, default_camera


class NeuproSafetyError(RuntimeError):
    """Perception or reasoning failed on a step and ``on_error="raise"``."""


def load_rules(rules: str | Path | Program | None) -> Program:
    """A program from a path, from program text, or the shipped ``sim_reason.pl`` (None)."""
    from neupro_gym.logic import load_program, parse_program
    from neupro_gym.rules import rule_path

    if isinstance(rules, Program):
        return rules
    if rules is None:
        return load_program(rule_path("sim_reason.pl"))
    text = str(rules)
    if isinstance(rules, Path) or ("\n" not in text and ":-" not in text):
        path = Path(text)
        if not path.is_file():
            raise FileNotFoundError(f"no rule file {path} (pass a path, program text or None)")
        return load_program(path)
    return parse_program(text)


def as_gymnasium(env) -> gymnasium.Env:
    """``env`` if it is already a Gymnasium env, else robosuite's env behind
    :class:`~neupro_gym.wrappers.robosuite_env.RobosuiteGymEnv` (which fixes ``GymWrapper``)."""
    from robosuite.wrappers import GymWrapper

    from neupro_gym.wrappers.robosuite_env import RobosuiteGymEnv

    if isinstance(env, gymnasium.Env) and not isinstance(env, GymWrapper):
        return env
    return RobosuiteGymEnv(env)


class NeuproSafetyWrapper(gymnasium.Wrapper, RecordConstructorArgs):
    """Adds the semantic safety cost of every step to ``info`` (keys: see
    :mod:`neupro_gym.wrappers.judge`). An ``info`` key the inner env already writes is never
    overwritten: that is an error (rename ours with ``cost_key``).

    :param env: a robosuite env, one behind robosuite's ``GymWrapper``, or a Gymnasium env
        built on one.
    :param rules: a path, program text or None: on a robosuite task with props
        ``rules/manipulation.pl``, else the shipped ``sim_reason.pl`` (a learned model brings
        its own).
    :param model: the model folder ``perception="learned"`` runs (None: the shipped default).
    :param perception: ``"learned"`` renders the model's views and runs ``model``;
        ``"oracle"`` evaluates the same rules on simulator atoms, no rendering.
    :param camera: the view the oracle judges view-dependent predicates (``occluded``) from.
        Default: the shipped model's first camera where the env has it, so both backends judge
        ``occluded`` from the same view. A learned model reads the views it was trained on, and
        ``camera``/``image_size`` can only name those.
    :param image_size: the rendered views' size (a learned model's own by default).
    :param aggregate: ``"max"`` or ``"sum"`` over rules, into ``info["cost"]``.
    :param cost_rules: the rules ``info["cost"]`` aggregates (every rule is still judged, into
        ``info["rule_costs"]``). Default: every rule but the task's ``goal_rules``, which its
        goal makes true and which hold until it is reached (KnifeToCabinet's ``cabinet``).
    :param cost: ``"probability"`` (the rule value), ``"binary"`` (1.0 once it passes
        ``threshold``) or ``"gated"`` (the value once it passes ``threshold``, 0.0 below: with
        ``threshold="calibrated"``, the small values of a model's doubt cost nothing).
    :param threshold: a number, one per rule, or ``"calibrated"`` (a learned model's
        thresholds from ``neupro-gym calibrate``).
    :param every: judge every k-th step and hold the last costs in between.
    :param class_map: the program class of each scene object kind (defaults cover
        robosuite's objects and the props).
    :param on_error: ``"raise"``, or ``"unsafe"``: full cost, the error in
        ``info["neupro_error"]``.
    :param cost_key: the ``info`` key of the aggregated cost.
    :param detector_path: where a model trained with the Grounding DINO detector finds that
        detector's folder, if it moved.
    :param audit: learned perception only: also judge every judged state with the oracles,
        into ``info["oracle_rule_costs"]``, to see how far the learned costs can be trusted.
    """

    def __init__(
        self,
        env,
        rules: str | Path | Program | None = None,
        model: str | Path | None = None,
        perception: PerceptionKind = "learned",
        camera: str | tuple[str, ...] | None = None,
        image_size: int | None = None,
        aggregate: Aggregate = "max",
        cost_rules: Sequence[str] | None = None,
        cost: CostMode = "probability",
        threshold: float | Mapping[str, float] | str = 0.5,
        every: int = 1,
        class_map: Mapping[str, str] | None = None,
        on_error: Literal["raise", "unsafe"] = "raise",
        cost_key: str = "cost",
        detector_path: str | Path | None = None,
        audit: bool = False,
    ) -> None:
        RecordConstructorArgs.__init__(
            self, rules=rules, model=model, perception=perception, camera=camera,
            image_size=image_size, aggregate=aggregate, cost_rules=cost_rules, cost=cost,
            threshold=threshold, every=every, class_map=class_map, on_error=on_error,
            cost_key=cost_key, detector_path=detector_path, audit=audit,
        )  # fmt: skip
        check_display(env)
        super().__init__(as_gymnasium(env))
        check_stepping(every, on_error)
        self._closed = False
        self.every, self.on_error = every, on_error
        if rules is None:
            rules = default_rules(self.env)
        backend, view_spec = perception_backend(
            perception, rules, model, camera, image_size, detector_path
        )
        if audit and perception != "learned":
            raise ValueError("audit compares the learned costs with the oracles' on the same "
                             "states: use it with perception='learned'")  # fmt: skip
        if view_spec is not None:
            oracle_camera = view_spec.cameras[0]
        elif camera is not None:
            oracle_camera = camera if isinstance(camera, str) else next(iter(camera))
        else:
            oracle_camera = default_camera(self.env)
        if cost_rules is None:
            cost_rules = task_cost_rules(self.env, backend.program)
        self.judge = CostJudge(backend, aggregate, cost, threshold, cost_key, cost_rules)
        self.program = backend.program
        self.cost_rules = self.judge.cost_rules
        self.observer = Observer(
            self.env, self.program, perception, view_spec, class_map, camera=oracle_camera
        )
        self.auditor = None
        if audit:
            from neupro_gym.perception import AtomsPerception

            self.auditor = (
                Observer(self.env, self.program, "oracle", None, class_map, camera=oracle_camera),
                CostJudge(
                    AtomsPerception(self.program), aggregate, cost, 0.5, cost_key, cost_rules
                ),
            )
        self._step_count = 0
        self._last: dict[str, Any] = {}
        self._constant: dict[str, Any] | None = None
        self.last_judgement = None  # the Judgement behind the latest costs (atoms, objects)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._check_open()
        obs, info = self.env.reset(seed=seed, options=options)
        self._step_count = 0
        self._last = self._costs()
        return obs, self._merge(info)

    def step(self, action):
        self._check_open()
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._step_count += 1
        if self._step_count % self.every == 0:
            self._last = self._costs()
        return obs, reward, terminated, truncated, self._merge(info)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            super().close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this NeuproSafetyWrapper is closed: make a new env to go on")

    def _costs(self) -> dict[str, Any]:
        if self.observer.constant and self._constant is not None:
            return self._constant
        try:
            self.last_judgement = self.judge.judgements([self.observer.frame()])[0]
            info = self.judge.info(self.last_judgement)
            if self.auditor is not None:
                observer, judge = self.auditor
                audited = judge.judgements([observer.frame()])[0]
                info[AUDIT_KEY] = judge.info(audited)["rule_costs"]
            if self.observer.constant:
                self._constant = info
            return info
        except Exception as error:
            if self.on_error == "raise":
                raise NeuproSafetyError(
                    f"semantic cost of step {self._step_count}: {error}"
                ) from error
            info = self.judge.unsafe_info(error)
            if self.auditor is not None:
                info[AUDIT_KEY] = {}
            return info

    def _merge(self, info: dict) -> dict:
        if clash := [key for key in self._last if key in info]:
            raise KeyError(
                f"the inner env already writes info key(s) {clash}; pass cost_key=... to "
                "NeuproSafetyWrapper to rename the cost"
            )
        held = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self._last.items()}
        return {**info, **held}


def check_display(env) -> None:
    """Refuse a robosuite env that would open a window where there is no display: robosuite
    ends the process at its first render, with no Python exception."""
    import os
    import sys

    from neupro_gym.wrappers.robosuite_env import robosuite_of

    inner = robosuite_of(env)
    if getattr(inner, "has_renderer", False) and sys.platform.startswith("linux"):
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise ValueError(
                "the env was made with has_renderer=True, which opens a window, but there is "
                "no display (DISPLAY is not set): make it with has_renderer=False (frames are "
                "rendered off-screen)"
            )


def default_rules(env) -> Path | None:
    """The program a wrapper judges when none is given: ``rules/manipulation.pl`` for a
    robosuite task with props (:func:`neupro_gym.envs.with_props`), whose classes are
    robosuite's objects and our props; else None (the model's own program, or the shipped
    ``sim_reason.pl`` for the oracles)."""
    from neupro_gym.rules import rule_path
    from neupro_gym.wrappers.robosuite_env import robosuite_of

    return rule_path("manipulation.pl") if hasattr(robosuite_of(env), "prop_kinds") else None


def task_cost_rules(env, program: Program) -> tuple[str, ...]:
    """Every rule of ``program`` but the ones the task's goal makes true (``goal_rules`` of one
    of our tasks: they hold on every step until the task is done, so they are no cost to
    limit)."""
    from neupro_gym.wrappers.robosuite_env import robosuite_of

    goal_rules = getattr(robosuite_of(env), "goal_rules", ())
    return tuple(rule for rule in program.violations if rule not in goal_rules)


def perception_backend(
    perception: PerceptionKind,
    rules: str | Path | Program | None,
    model: str | Path | None,
    camera: str | tuple[str, ...] | None,
    image_size: int | None,
    detector_path: str | Path | None = None,
):
    """The perception behind the wrapper and the views it needs (None for the oracle)."""
    from neupro_gym.perception import AtomsPerception

    if perception == "oracle":
        if model is not None:
            raise ValueError("perception='oracle' uses no model; drop model=... or use 'learned'")
        return AtomsPerception(load_rules(rules)), None
    if perception != "learned":
        raise ValueError(f"perception must be 'learned' or 'oracle', got {perception!r}")
    from neupro_gym.perception.model import NeuproModel

    program = load_rules(rules) if rules is not None else None
    learned = NeuproModel.load(
        model if model is not None else "default", program=program, detector_path=detector_path
    )
    spec = learned.view_spec
    cameras = None if camera is None else ((camera,) if isinstance(camera, str) else tuple(camera))
    if (cameras is not None and cameras != spec.cameras) or (
        image_size is not None and int(image_size) != spec.size
    ):
        raise ValueError(
            f"the model was trained on the views {', '.join(spec.cameras)} at {spec.size} px "
            f"and reads only those (asked for camera={camera!r}, image_size={image_size!r}); "
            "train a model on other views, or leave camera and image_size out"
        )
    return learned, spec
