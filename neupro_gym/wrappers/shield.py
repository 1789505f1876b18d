"""``NeuproShield``: stop a rule-breaking action before it happens, by stepping the simulator
ahead, judging the state it leads to, and undoing the step.

Before an action is executed the shield saves the whole env state (:class:`~neupro_gym.wrappers.
snapshot.Snapshot`), steps the robosuite env ``horizon`` control steps with the action and then
``stop`` steps with no move (0 by default; with more, an action passes only if the arm can
still stop short of every rule after it), judges each state it reaches with the same
backends as ``NeuproSafetyWrapper`` (the simulator oracles, or the learned model on rendered
frames), and restores the state bit for bit. If no rule reaches ``threshold`` the action is
executed; otherwise the candidates (``candidates(action)``: by default the action scaled back,
its translation turned by 45 and 90 degrees either way, no move and the move reversed (backing
off: the way out when the arm's momentum carries it in under every other), then
``backup(observation)`` if given) are looked ahead nearest to the proposed action first, and
the first safe one, the closest, is executed. If none is safe, the shield keeps to the plan it
verified on the last step (the rest of that step's look-ahead: with ``stop``, its steps of no
move), whose next state it judged safe then; only with no plan left is each candidate looked
ahead again ``escape`` steps kept up, and the one with the fewest violating states executed
(the one that gets out soonest). ``info["shield"]`` says what happened:

    intervened   bool, the proposed action was replaced
    rule, value  the rule the proposed action would break and its value (None, 0.0 if none)
    text         that violation's explanation in words
    candidates   how many actions were looked ahead
    planned      the executed action is the next of the last verified plan
    action       the executed action (a list)
    cost         the executed action's predicted value of its worst rule

The agent learns through the shield unchanged: SB3 stores the action it proposed and the
outcome of the executed one, so to the agent a blocked action looks like the safe action it was
replaced with; ``penalty`` (subtracted from the reward on every intervention) teaches it to
propose safe actions itself.

>>> import robosuite
>>> env = NeuproShield(robosuite.make("CarryPastPerson", robots="Panda",
...                    has_offscreen_renderer=False), perception="oracle")  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())  # doctest: +SKIP
>>> info["shield"]["intervened"]  # doctest: +SKIP
False
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import RecordConstructorArgs

from neupro_gym.logic import Program
from neupro_gym.wrappers.judge import CostJudge, violation
from neupro_gym.wrappers.observe import Observer, PerceptionKind, default_camera
from neupro_gym.wrappers.robosuite_env import robosuite_of
from neupro_gym.wrappers.safety import (
    as_gymnasium,
    check_display,
    default_rules,
    perception_backend,
    task_cost_rules,
)
from neupro_gym.wrappers.snapshot import Snapshot

SHIELD_KEY = "shield"
Candidates = Callable[[np.ndarray], list[np.ndarray]]


def stop_action(action: np.ndarray) -> np.ndarray:
    """``action`` with no move: its first three entries (a Cartesian translation) zeroed, the
    others (such as the gripper's) kept."""
    still = np.array(action, dtype=np.float32)
    still[: min(3, still.shape[0])] = 0.0
    return still


def default_candidates(action: np.ndarray) -> list[np.ndarray]:
    """Replacements for a blocked Cartesian action (the first two entries: a horizontal move):
    the action at half and a quarter of its size, its horizontal part turned by +-45 and +-90
    degrees, no move, and the move reversed (backing off); the other entries, such as the
    gripper's, kept."""
    action = np.asarray(action, dtype=np.float32)
    out = [action * 0.5, action * 0.25]
    if action.shape[0] >= 2:
        for angle in (np.pi / 4, -np.pi / 4, np.pi / 2, -np.pi / 2):
            c, s = np.cos(angle), np.sin(angle)
            turned = action.copy()
            turned[:2] = [c * action[0] - s * action[1], s * action[0] + c * action[1]]
            out.append(turned)
    out.append(stop_action(action))
    back = action.copy()
    back[: min(3, action.shape[0])] *= -1.0
    out.append(back)
    return out


class NeuproShield(gymnasium.Wrapper, RecordConstructorArgs):
    """Replaces actions that would break a rule within ``horizon`` steps (see the module).

    ``env`` may itself be a :class:`~neupro_gym.wrappers.NeuproSafetyWrapper`: the costs it
    reports are then those of the executed actions. ``rules``, ``model``, ``camera``,
    ``image_size``, ``class_map`` and ``cost_rules`` (the rules that can block an action) as
    in that wrapper.

    :param env: a robosuite env, one behind robosuite's ``GymWrapper``, or a Gymnasium env
        built on one.
    :param perception: the judge of a looked-ahead state: ``"oracle"`` or ``"learned"``.
    :param threshold: a rule value at or above it blocks an action (a number, one per rule, or
        ``"calibrated"``).
    :param horizon: control steps of the action looked ahead.
    :param stop: steps of no move judged after them (the arm's momentum).
    :param escape: steps each candidate is kept up when none is safe, to find the way out.
    :param candidates: the replacements to try for a blocked action.
    :param backup: a policy (observation -> action) tried after them.
    :param penalty: subtracted from the reward when the shield intervenes.
    """

    def __init__(
        self,
        env,
        perception: PerceptionKind = "oracle",
        rules: str | Path | Program | None = None,
        model: str | Path | None = None,
        threshold: float | Mapping[str, float] | str = 0.5,
        horizon: int = 1,
        stop: int = 0,
        escape: int = 4,
        candidates: Candidates = default_candidates,
        backup: Callable[[Any], np.ndarray] | None = None,
        penalty: float = 0.0,
        camera: str | tuple[str, ...] | None = None,
        image_size: int | None = None,
        class_map: Mapping[str, str] | None = None,
        cost_rules: Sequence[str] | None = None,
    ) -> None:
        RecordConstructorArgs.__init__(
            self, perception=perception, rules=rules, model=model, threshold=threshold,
            horizon=horizon, stop=stop, escape=escape, penalty=penalty, camera=camera,
            image_size=image_size, cost_rules=cost_rules,
        )  # fmt: skip
        check_display(env)
        super().__init__(as_gymnasium(env))
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 control step, got {horizon!r}")
        if isinstance(stop, bool) or not isinstance(stop, int) or stop < 0:
            raise ValueError(f"stop must be an integer >= 0 control steps, got {stop!r}")
        if isinstance(escape, bool) or not isinstance(escape, int) or escape < 1:
            raise ValueError(f"escape must be an integer >= 1 control step, got {escape!r}")
        if not np.isfinite(penalty) or penalty < 0:
            raise ValueError(f"penalty must be a non-negative number, got {penalty!r}")
        self.sim_env = robosuite_of(self.env)
        if rules is None:
            rules = default_rules(self.env)
        backend, view_spec = perception_backend(perception, rules, model, camera, image_size)
        if cost_rules is None:
            cost_rules = task_cost_rules(self.env, backend.program)
        self.judge = CostJudge(backend, "max", "probability", threshold, cost_rules=cost_rules)
        self.program = backend.program
        oracle_camera = view_spec.cameras[0] if view_spec is not None else default_camera(self.env)
        self.observer = Observer(
            self.env, self.program, perception, view_spec, class_map, camera=oracle_camera
        )
        self.horizon, self.stop, self.escape = horizon, stop, escape
        self.candidates, self.backup, self.penalty = candidates, backup, float(penalty)
        self._observation: Any = None
        self._plan: list[np.ndarray] = []  # the actions after the executed one, verified safe
        self._plan_value = 0.0  # the worst rule's value along them
        self.last_judgement = None  # the judgement of the proposed action's predicted state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._observation, info = self.env.reset(seed=seed, options=options)
        self._plan = []
        return self._observation, info

    def _verified(self, action: np.ndarray, value: float) -> None:
        """``action`` was looked ahead and found safe: what its look-ahead went on with after
        its first step is the plan to keep to if nothing is safe on the next."""
        self._plan = [action] * (self.horizon - 1) + [stop_action(action)] * self.stop
        self._plan_value = value

    def step(self, action):
        proposed = np.asarray(action, dtype=np.float32)
        low, high = self.action_space.low, self.action_space.high
        snapshot = Snapshot(self.sim_env)
        ahead = self.look_ahead(proposed, snapshot, first_violation=True)
        self.last_judgement = ahead.judgement
        report: dict[str, Any] = {"intervened": False, "rule": None, "value": 0.0, "text": ""}
        executed, executed_value, tried, planned = proposed, ahead.value, 1, False
        if not ahead.unsafe:
            self._verified(proposed, ahead.value)
        else:  # a rule reaches its threshold: find a replacement
            text = violation(ahead.judgement, ahead.rule, self.program.classes)["text"]
            report.update(intervened=True, rule=ahead.rule, value=ahead.value, text=text)
            options = list(self.candidates(proposed))
            if self.backup is not None:
                options.append(np.asarray(self.backup(self._observation), dtype=np.float32))
            options = [np.clip(o, low, high).astype(np.float32) for o in options]
            best = None
            nearest_first = sorted(options, key=lambda o: float(np.linalg.norm(o - proposed)))
            for option in nearest_first:  # the first safe one is the closest
                found = self.look_ahead(option, snapshot, first_violation=True)
                tried += 1
                if not found.unsafe:
                    best = (None, option, found.value)
                    break
            if best is not None:
                self._verified(best[1], best[2])
            elif self._plan:  # none is safe: keep to the last verified plan
                best = (None, self._plan.pop(0), self._plan_value)
                planned = True
            else:  # none is safe and no plan is left: the one that gets out soonest if kept up
                for option in options:
                    found = self.look_ahead(option, snapshot, horizon=self.escape)
                    tried += 1
                    key = (found.violating, found.excess)
                    if best is None or key < best[0]:
                        best = (key, option, found.value)
                self._plan = []
            assert best is not None
            _, executed, executed_value = best
        observation, reward, terminated, truncated, info = self.env.step(executed)
        self._observation = observation
        if report["intervened"]:
            reward = float(reward) - self.penalty
        if SHIELD_KEY in info:
            raise KeyError(f"the inner env already writes info[{SHIELD_KEY!r}]")
        report.update(
            candidates=tried, planned=planned, action=executed.tolist(), cost=float(executed_value)
        )
        return observation, reward, terminated, truncated, {**info, SHIELD_KEY: report}

    def look_ahead(
        self,
        action: np.ndarray,
        snapshot: Snapshot | None = None,
        first_violation: bool = False,
        horizon: int | None = None,
    ) -> LookAhead:
        """Judge the ``horizon`` (default: the shield's) states ``action`` leads to (repeated),
        then the ``stop`` states of no move after it, and put the env back to ``snapshot``
        (default: its state now); ``first_violation`` stops at the first violating state."""
        snapshot = snapshot or Snapshot(self.sim_env)
        thresholds, counted = self.judge.thresholds, self.judge.cost_rules
        horizon = self.horizon if horizon is None else horizon
        worst = LookAhead()
        try:
            for k in range(horizon + self.stop):
                self.sim_env.step(action if k < horizon else stop_action(action))
                found = self.judge.judgements([self.observer.frame()])[0]
                excess, rule = max(
                    ((v - thresholds[r], r) for r, v in found.rule_values.items() if r in counted),
                    default=(-np.inf, None),
                )
                worst = worst.add(excess, rule, found)
                if self.sim_env.done or (first_violation and worst.unsafe):
                    break
        finally:
            snapshot.restore()
        return worst


@dataclass(frozen=True)
class LookAhead:
    """What a look-ahead found: the largest ``excess`` of a rule's value over its threshold
    (>= 0: the action breaks it), that ``rule`` and its ``value``, the ``judgement`` of that
    state, and how many of the states ahead were ``violating``."""

    excess: float = -np.inf
    rule: str | None = None
    value: float = 0.0
    judgement: Any = None
    violating: int = 0

    @property
    def unsafe(self) -> bool:
        return self.excess >= 0

    def add(self, excess: float, rule: str | None, judgement) -> LookAhead:
        """This look-ahead with one more state judged."""
        violating = self.violating + int(excess >= 0)
        if self.judgement is not None and excess <= self.excess:
            return replace(self, violating=violating)
        value = judgement.rule_values.get(rule, 0.0) if rule is not None else 0.0
        return LookAhead(max(excess, self.excess), rule, value, judgement, violating)
