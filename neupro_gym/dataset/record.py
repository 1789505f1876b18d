"""Record a dataset from a steppable robosuite env: the arm in motion, labelled by the oracles.

Where :mod:`~neupro_gym.dataset.generate` poses sim-REASON scenes one by one, ``record`` drives
an env through whole episodes and keeps every ``every``-th state: robosuite's own tasks with
props (``with_props``: the task's motion, carrying its object to the person and over the
laptop, touching the person, :mod:`neupro_gym.envs.motions`) and our steppable tasks (the safe
and the unsafe path, :mod:`neupro_gym.envs.policies`), each also with noisy actions, and
uniform random actions. So a model trained on it sees robosuite's objects and arenas, the props
where the tasks place them, and the states agents and shields visit: approach, grasp, carry,
contact and retreat, across every rule's threshold.

The folder has the files of a generated dataset (``dataset.json``, ``manifest.jsonl``, the
PNGs; a record's ``task`` is the env's name and its ``group`` follows its seed, so an episode
never straddles the validation split), and ``train --data`` takes it beside a generated one.

>>> config = RecordingConfig(env="Lift", seeds=(0, 1))
>>> summary = record(config, "data/recorded/Lift")  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from neupro_gym.dataset.generate import (
    DatasetError,
    active_rules,
    camera_parameters,
    remove_dataset,
    write_meta,
    write_views,
)
from neupro_gym.dataset.manifest import GROUPS, MANIFEST, Observation

MOTION_STEPS = 260  # steps a scripted motion may take (it ends earlier when done)
RANDOM_STEPS = 80  # steps of an episode of uniform random actions
Policy = Callable[[object], np.ndarray]


@dataclass(frozen=True)
class RecordingConfig:
    """What to record. ``env``: a robosuite env name (a built-in task gets ``props``, default
    the task's: ``neupro_gym.envs.props``; our steppable tasks bring their own); ``seeds``: one
    group of episodes each; ``every``: keep every k-th state; ``steps``: the most an episode
    takes (a scripted one ends earlier when done, a random one after at most
    :data:`RANDOM_STEPS`); ``noise``: standard deviation of the Gaussian noise added to the
    arm's actions in the noisy copy of every scripted episode; ``rules``: the program whose
    atoms and labels are recorded (default ``sim_reason.pl``); cameras, size and passes as in
    :class:`~neupro_gym.dataset.generate.GenerationConfig`; ``rgb``: also write each camera's
    RGB image (for people; the model reads none)."""

    env: str
    seeds: tuple[int, ...]
    every: int = 3
    steps: int = MOTION_STEPS
    noise: float = 0.3
    props: dict[str, str] | None = None
    rules: str = field(default="")
    size: int = 128
    cameras: tuple[str, ...] = ("tableview", "agentview")
    passes: str = "collision"
    rgb: bool = False

    def __post_init__(self) -> None:
        from neupro_gym.envs.rendering import PASS_GROUPS
        from neupro_gym.rules import rule_path

        if not self.seeds or min(self.every, self.steps) < 1 or self.noise < 0 or self.size < 16:
            raise DatasetError(
                "need at least one seed, every >= 1, steps >= 1, noise >= 0 and size >= 16"
            )
        if self.passes not in PASS_GROUPS:
            raise DatasetError(
                f"unknown passes {self.passes!r}; valid passes: {', '.join(PASS_GROUPS)}"
            )
        if not self.rules:
            object.__setattr__(self, "rules", str(rule_path("sim_reason.pl")))


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording wrote: records per episode kind and how many violate a rule."""

    folder: Path
    observations: int
    episodes: dict[str, int]
    violating: int


def make_recording_env(config: RecordingConfig):
    """The robosuite env of ``config``: one of our tasks as it is, a built-in task with props."""
    import robosuite

    from neupro_gym.envs import TASK_ENVS, with_props

    name = config.env
    if name not in TASK_ENVS:
        try:
            name = with_props(config.env, config.props).__name__
        except (ValueError, TypeError) as error:
            raise DatasetError(str(error)) from None
    return robosuite.make(
        name, robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=config.steps, ignore_done=True, hard_reset=False,
    )  # fmt: skip


def episodes(env, seed: int, noise: float, steps: int) -> Iterator[tuple[str, Policy, int]]:
    """(kind, policy, steps) of every episode of one seed: each scripted motion the env allows,
    clean and with noisy arm actions, then uniform random actions."""
    from neupro_gym.envs.motions import MOTIONS, Motion
    from neupro_gym.envs.policies import ScriptedPolicy

    rng = np.random.default_rng([seed, 1])
    if hasattr(env, "waypoints"):
        scripted = {
            f"scripted-{w}": partial(ScriptedPolicy, env, w == "safe") for w in ("safe", "unsafe")
        }
    else:
        scripted = {k: partial(Motion, env, k) for k in MOTIONS if Motion.possible(env, k)}
    for kind, policy in scripted.items():  # a fresh policy per episode
        yield kind, policy(), steps
        yield f"{kind}-noisy", _Noisy(policy(), rng, noise), steps
    low, high = env.action_spec
    yield "random", lambda obs: rng.uniform(low, high), min(steps, RANDOM_STEPS)


class _Noisy:
    """``policy`` with Gaussian noise on every action but the gripper's; done when it is."""

    def __init__(self, policy: Policy, rng: np.random.Generator, noise: float) -> None:
        self.policy, self.rng, self.noise = policy, rng, noise

    @property
    def done(self) -> bool:
        return bool(getattr(self.policy, "done", False))

    def __call__(self, obs) -> np.ndarray:
        action = np.array(self.policy(obs), dtype=float)
        action[:-1] += self.rng.normal(0.0, self.noise, len(action) - 1)
        return np.clip(action, -1.0, 1.0)


def record(
    config: RecordingConfig,
    folder: str | Path,
    *,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordingSummary:
    """Record ``config`` into ``folder`` (refused when not empty, unless ``overwrite``, which
    removes only dataset files) and return what was written."""
    from neupro_gym.wrappers.robosuite_env import RobosuiteGymEnv

    folder = Path(folder)
    if folder.is_dir() and any(folder.iterdir()):
        if not overwrite:
            raise DatasetError(f"{folder} is not empty; pass --overwrite to replace it")
        remove_dataset(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = _StateWriter(config, folder, make_recording_env(config))
    env = RobosuiteGymEnv(state.env)
    counts: dict[str, int] = {}
    violating = 0
    try:
        _write_config(folder, config, state.env)
        with open(folder / MANIFEST, "w", encoding="utf-8") as manifest:
            bar = tqdm(config.seeds, desc=f"record {config.env}", unit="seed", disable=not progress)
            for seed in bar:
                for kind, policy, steps in episodes(state.env, seed, config.noise, config.steps):
                    obs, _ = env.reset(seed=seed)
                    for step in range(steps):
                        if step % config.every == 0:
                            ident = f"{config.env}-{seed:05d}-{kind}-{step:03d}"
                            observation = state(ident, seed % GROUPS)
                            manifest.write(observation.to_json() + "\n")
                            counts[kind] = counts.get(kind, 0) + 1
                            violating += bool(observation.violated)
                        if getattr(policy, "done", False):
                            break
                        obs, *_ = env.step(policy(obs))
    finally:
        env.close()
    return RecordingSummary(folder, sum(counts.values()), counts, violating)


class _StateWriter:
    """Turns the current state of ``env`` into PNGs and a manifest record: every instance whose
    class the program knows, its oracle atoms, the program's labels and scene mask."""

    def __init__(self, config: RecordingConfig, folder: Path, env) -> None:
        from neupro_gym.envs import scene_objects
        from neupro_gym.logic import load_program
        from neupro_gym.perception.classes import ClassMap

        self.config, self.folder, self.env = config, folder, env
        self.program = load_program(config.rules)
        classes = ClassMap()
        found = {n: classes(n, o.category) for n, o in scene_objects(env).items()}
        self.objects = {n: c for n, c in found.items() if c in self.program.classes}
        self.mask = active_rules(self.program, self.objects)

    def __call__(self, ident: str, group: int) -> Observation:
        from neupro_gym.envs import oracle_atoms
        from neupro_gym.perception.frames import camera_view
        from neupro_gym.reasoning import evaluate

        config, objects = self.config, self.objects
        atoms = oracle_atoms(self.env, objects, self.program.perceived, camera=config.cameras[0])
        values = evaluate(self.program, objects, atoms)
        observation = Observation(
            id=ident,
            task=config.env,
            group=group,
            images={},
            depth={},
            segmentation={},
            objects=[{"name": n, "class": c, "bbox": {}} for n, c in objects.items()],
            atoms=atoms,
            labels={name: int(v >= 0.5) for name, v in values.items()},
            mask=dict(self.mask),
        )
        views = {}
        for camera in config.cameras:
            view = camera_view(
                self.env, camera, config.size, objects, config.rgb, passes=config.passes
            )
            views[camera] = (view.rgb, view.depth, view.labels)
        write_views(self.folder, observation, views)
        return observation


def _write_config(folder: Path, config: RecordingConfig, env) -> None:
    data = asdict(config)
    data["seeds"], data["cameras"] = list(config.seeds), list(config.cameras)
    data["rules"] = Path(config.rules).name
    write_meta(
        folder, {**data, "kind": "recording"}, Path(config.rules).read_text(),
        camera_parameters(env.sim, config.cameras, config.size),
        {"occluded": config.cameras[0]}, "scene", config.passes,
    )  # fmt: skip
