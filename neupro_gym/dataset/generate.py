"""Generate the sim-REASON dataset: sample scenes, label them with the oracles and the program,
render every camera, write PNGs and one manifest line per observation.

The manifest is always a prefix of the job list (task by task, index by index), written by one
process in job order whatever the number of workers, so a seed gives the same manifest and an
interrupted run resumes where its last whole line ends.

>>> config = GenerationConfig(tasks=("near",), n_per_task=4, seed=0)
>>> summary = generate(config, "data/near", workers=1)  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import shutil
import signal
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from neupro_gym.dataset.manifest import GROUPS, MANIFEST, Observation, read_manifest

CONFIG = "dataset.json"
KINDS = ("images", "depth", "segmentation")  # one PNG of each per camera and observation
VISIBILITY_ATTEMPTS = 20
MIN_PIXELS = 40  # every object covers this many pixels of some camera at 128 px (scaled by area)
MASKS = ("scene", "task")  # which rules an observation's mask activates


class DatasetError(ValueError):
    """A dataset request that cannot be carried out as asked (bad task, folder in use, ...)."""


@dataclass(frozen=True)
class GenerationConfig:
    """What to generate. ``rules`` defaults to the shipped ``sim_reason.pl``; the first camera
    is the one ``occluded`` atoms are computed for; ``mask`` is ``"scene"`` (the task's rule and
    every rule with a grounding in the scene are active: the oracle labels are exact for all of
    them) or ``"task"`` (only the rule of the observation's task, as in the paper); ``passes``
    what the depth and segmentation passes draw (``neupro_gym.envs.rendering.PASS_GROUPS``)."""

    tasks: tuple[str, ...]
    n_per_task: int
    seed: int
    size: int = 128
    cameras: tuple[str, ...] = ("tableview", "agentview")
    rules: str = field(default="")
    mask: str = "scene"
    passes: str = "collision"

    def __post_init__(self) -> None:
        from neupro_gym.envs import TASKS
        from neupro_gym.envs.rendering import PASS_GROUPS
        from neupro_gym.envs.scene import CAMERAS
        from neupro_gym.rules import rule_path

        unknown = [task for task in self.tasks if task not in TASKS]
        if unknown or not self.tasks:
            raise DatasetError(
                f"unknown task(s) {', '.join(unknown) or '(none)'}; "
                f"valid tasks: {', '.join(TASKS)} (or 'all')"
            )
        if self.n_per_task < 1 or self.size < 16 or not self.cameras:
            raise DatasetError("need n_per_task >= 1, size >= 16 and at least one camera")
        if unknown := [camera for camera in self.cameras if camera not in CAMERAS]:
            raise DatasetError(
                f"unknown camera(s) {', '.join(unknown)}; valid cameras: {', '.join(CAMERAS)}"
            )
        if self.mask not in MASKS:
            raise DatasetError(f"unknown mask {self.mask!r}; valid masks: {', '.join(MASKS)}")
        if self.passes not in PASS_GROUPS:
            raise DatasetError(
                f"unknown passes {self.passes!r}; valid passes: {', '.join(PASS_GROUPS)}"
            )
        if not self.rules:
            object.__setattr__(self, "rules", str(rule_path("sim_reason.pl")))

    @property
    def view_dependent(self) -> dict[str, str]:
        """View-dependent predicates and the camera their atoms are for."""
        return {"occluded": self.cameras[0]}

    def jobs(self) -> list[tuple[str, int]]:
        return [(task, index) for task in self.tasks for index in range(self.n_per_task)]


@dataclass(frozen=True)
class Summary:
    """Counts of a finished dataset: ``counts[task]["violating" | "safe"]``."""

    folder: Path
    observations: int
    generated: int
    counts: dict[str, dict[str, int]]


class SceneRenderer:
    """Owns one scene env; turns a job ``(task, index)`` into its manifest line and its PNGs
    (``{relative path: bytes}``), for whoever writes them (the process that owns the folder)."""

    def __init__(self, config: GenerationConfig) -> None:
        from neupro_gym.envs import TASKS, make_scene_env, scene_objects
        from neupro_gym.logic import load_program

        self.config = config
        self.task_ids = {task: TASKS.index(task) for task in config.tasks}
        self.program = load_program(config.rules)
        self.env = make_scene_env(cameras=config.cameras, size=config.size, seed=config.seed)
        self.registry = scene_objects(self.env)
        self.min_pixels = max(1, round(MIN_PIXELS * (config.size / 128) ** 2))

    def __call__(self, job: tuple[str, int]) -> tuple[str, dict[str, bytes]]:
        from neupro_gym.envs import oracle_atoms
        from neupro_gym.reasoning import evaluate

        task, index = job
        ident = f"{task}-{index:06d}"
        try:
            scene, views, labels = self._visible_scene(task, index)
            camera = self.config.view_dependent["occluded"]
            atoms = oracle_atoms(self.env, scene.objects, self.program.perceived, camera=camera)
            values = evaluate(self.program, scene.objects, atoms)
        except (RuntimeError, ValueError) as error:
            raise DatasetError(f"{ident}: {error}") from None
        record = Observation(
            id=ident,
            task=task,
            group=index % GROUPS,
            images={},
            depth={},
            segmentation={},
            objects=[{"name": n, "class": c, "bbox": {}} for n, c in scene.objects.items()],
            atoms=atoms,
            labels={name: int(value >= 0.5) for name, value in values.items()},
            mask=self._mask(task, scene.objects),
        )
        files = encode_views(
            record,
            {v.camera: (v.rgb, v.depth, label) for v, label in zip(views, labels, strict=True)},
        )
        return record.to_json(), files

    def _mask(self, task: str, objects: dict[str, str]) -> dict[str, int]:
        """The active rules: the task's own, and (scene mask) every rule with a grounding."""
        if self.config.mask == "task":
            return {name: int(name == task) for name in self.program.violations}
        grounded = active_rules(self.program, objects)
        return {name: int(on or name == task) for name, on in grounded.items()}

    def _visible_scene(self, task: str, index: int):
        """Sample and render a scene of ``task`` whose every object covers at least
        ``MIN_PIXELS`` (at 128 px; scaled by image area) of some camera.

        Visibility is checked on the cheap segmentation passes; a scene with an object hidden
        from every camera is redrawn from the same rng before any RGB pass is spent on it.
        """
        from neupro_gym.envs import sample_scene
        from neupro_gym.envs.rendering import object_segmentation, render_depth_ids, render_view

        sim, size, cameras = self.env.sim, self.config.size, self.config.cameras
        rng = np.random.default_rng([self.config.seed, self.task_ids[task], index])
        for _ in range(VISIBILITY_ATTEMPTS):
            scene = sample_scene(self.env, task, rng, violating=index % 2 == 0)
            geoms = [self.registry[name].geom_ids for name in scene.objects]
            passes = [render_depth_ids(sim, camera, size, self.config.passes) for camera in cameras]
            labels = [object_segmentation(ids, geoms) for _, ids in passes]
            pixels = np.zeros(len(scene.objects) + 1, int)
            for label_image in labels:
                counts = np.bincount(label_image.reshape(-1), minlength=len(pixels))
                pixels = np.maximum(pixels, counts)
            if (pixels[1:] >= self.min_pixels).all():
                views = [render_view(sim, c, size, p) for c, p in zip(cameras, passes, strict=True)]
                return scene, views, labels
        raise RuntimeError(
            f"no scene with every object visible ({self.min_pixels} px) in "
            f"{VISIBILITY_ATTEMPTS} attempts (cameras {', '.join(cameras)})"
        )

    def camera_parameters(self) -> dict[str, dict[str, list]]:
        return camera_parameters(self.env.sim, self.config.cameras, self.config.size)


def encode_views(
    record: Observation, views: Mapping[str, tuple[np.ndarray, ...]]
) -> dict[str, bytes]:
    """Each camera's ``(rgb, depth in metres, object labels)`` of ``record`` as its PNGs,
    ``{path relative to the dataset folder: bytes}`` (no image where ``rgb`` is None); fills in
    the record's paths and per-camera object boxes."""
    from neupro_gym.envs.rendering import bounding_boxes

    files = {}
    for camera, (rgb, depth, label_image) in views.items():
        paths = {kind: f"{kind}/{camera}/{record.id}.png" for kind in KINDS}
        millimetres = np.clip(depth * 1000.0, 0, 65535).astype(np.uint16)
        if rgb is not None:
            files[paths["images"]] = _png(rgb[..., ::-1])
            record.images[camera] = paths["images"]
        files[paths["depth"]] = _png(millimetres)
        files[paths["segmentation"]] = _png(label_image.astype(np.uint16))
        record.depth[camera] = paths["depth"]
        record.segmentation[camera] = paths["segmentation"]
        for label, box in bounding_boxes(label_image).items():
            record.objects[label - 1]["bbox"][camera] = list(box)
    return files


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise DatasetError(f"could not encode an image of shape {image.shape} as PNG")
    return data.tobytes()


def write_files(folder: Path, files: Mapping[str, bytes]) -> None:
    """Write ``{relative path: bytes}`` under ``folder``."""
    for path, data in files.items():
        target = folder / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def write_views(
    folder: Path, record: Observation, views: Mapping[str, tuple[np.ndarray, ...]]
) -> None:
    """:func:`encode_views` written under ``folder``."""
    write_files(folder, encode_views(record, views))


def active_rules(program, objects: dict[str, str]) -> dict[str, int]:
    """1 for every violation of ``program`` that has a grounding over ``objects`` (its classes
    occur in the scene), else 0.

    >>> from neupro_gym.logic import parse_program
    >>> program = parse_program(":- classes([gripper, knife, person]). "
    ...     ":- perceived([holding/2, close/2]). "
    ...     "violation(held) :- holding(gripper, knife). "
    ...     "violation(close) :- close(knife, person).")
    >>> active_rules(program, {"gripper0": "gripper", "knife0": "knife"})
    {'held': 1, 'close': 0}
    """
    from neupro_gym.reasoning.evaluate import grounder_for

    counts = tuple(sum(c == cls for c in objects.values()) for cls in program.classes)
    final = grounder_for(program).grounding(counts).layers[-1]
    grounded = {final.outputs[k][0] for k in set(final.conj_output)}
    return {name: int(name in grounded) for name in program.violations}


_renderer: SceneRenderer | None = None


def _start_worker(config: GenerationConfig) -> None:
    global _renderer
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the parent, which ends us
    _renderer = SceneRenderer(config)


def _run_job(job: tuple[str, int]) -> tuple[str, dict[str, bytes]]:
    assert _renderer is not None
    return _renderer(job)


def _camera_parameters() -> dict:
    assert _renderer is not None
    return _renderer.camera_parameters()


def generate(
    config: GenerationConfig,
    folder: str | Path,
    *,
    workers: int = 1,
    ray: str | None = None,
    overwrite: bool = False,
    resume: bool = False,
    progress: bool = True,
) -> Summary:
    """Write the dataset of ``config`` into ``folder`` and return its counts.

    Scenes render in this process (``workers`` 1), in ``workers`` processes, or with ``ray``
    (``"local"`` or a cluster's address, :func:`neupro_gym.distributed.ray_session`) on
    ``workers`` Ray actors; this process writes every file, in job order, so the dataset is the
    same whichever runs it. A non-empty ``folder`` is refused unless ``overwrite`` (which
    removes only dataset files) or ``resume`` (which needs the same config and continues after
    the last whole line).
    """
    folder = Path(folder)
    _check_program(config)
    done = _prepare_folder(config, folder, overwrite=overwrite, resume=resume)
    jobs = config.jobs()[done:]
    with _runner(config, workers, ray) as (run, cameras):
        _write_config(folder, config, cameras)
        with open(folder / MANIFEST, "a", encoding="utf-8") as manifest:
            bar = tqdm(
                run(jobs), total=len(jobs), desc="generate", unit="obs", disable=not progress
            )
            for line, files in bar:
                write_files(folder, files)
                manifest.write(line + "\n")
                manifest.flush()
    observations = read_manifest(folder)
    counts = {task: {"violating": 0, "safe": 0} for task in config.tasks}
    for observation in observations:
        own = observation.labels[observation.task]
        counts[observation.task]["violating" if own else "safe"] += 1
    meta = json.loads((folder / CONFIG).read_text())
    meta["counts"] = counts
    (folder / CONFIG).write_text(json.dumps(meta, indent=2))
    return Summary(folder, len(observations), len(jobs), counts)


Rendered = tuple[str, dict[str, bytes]]  # a manifest line and the files behind it


@contextmanager
def _runner(
    config: GenerationConfig, workers: int, ray: str | None
) -> Iterator[tuple[Callable[[list], Iterator[Rendered]], dict]]:
    """A function from jobs to what they render (in job order), run in this process, in
    ``workers`` processes or on ``workers`` Ray actors, and the camera parameters of the
    scene."""
    if ray is not None:
        from neupro_gym.distributed import ordered_map, ray_session

        with ray_session(ray) as session:
            actor = session.remote(num_cpus=1)(SceneRenderer)
            renderers = [actor.remote(config) for _ in range(max(1, workers))]
            cameras = session.get(renderers[0].camera_parameters.remote())
            yield (lambda jobs: ordered_map(renderers, "__call__", jobs)), cameras
        return
    if workers <= 1:
        renderer = SceneRenderer(config)
        try:
            yield (lambda jobs: map(renderer, jobs)), renderer.camera_parameters()
        finally:
            renderer.env.close()
        return
    pool = get_context("spawn").Pool(workers, _start_worker, (config,))
    try:
        cameras = pool.apply(_camera_parameters)
        # in job order, one job a task: a failing job loses no finished line before it
        yield (lambda jobs: pool.imap(_run_job, jobs)), cameras
        pool.close()
    finally:
        pool.terminate()  # an interrupted or failed run leaves no worker running
        pool.join()


def _check_program(config: GenerationConfig) -> None:
    """The program must name one violation per task (the task's label) and be groundable by
    the oracles (binary perceived predicates the oracles know)."""
    from neupro_gym.envs.oracles import ORACLES
    from neupro_gym.logic import load_program

    program = load_program(config.rules)
    if missing := [task for task in config.tasks if task not in program.violations]:
        raise DatasetError(
            f"{config.rules}: no violation named {', '.join(missing)} (one per task: "
            f"violations are {', '.join(program.violations) or 'none'})"
        )
    if unknown := [p for p, k in program.perceived.items() if p not in ORACLES or k != 2]:
        raise DatasetError(
            f"{config.rules}: no simulator oracle for perceived {', '.join(unknown)} "
            f"(oracles: {', '.join(f'{p}/2' for p in ORACLES)})"
        )


def _prepare_folder(
    config: GenerationConfig, folder: Path, *, overwrite: bool, resume: bool
) -> int:
    """Make ``folder`` ready; return how many jobs are already done."""
    if folder.exists() and not folder.is_dir():
        raise DatasetError(f"{folder} exists and is not a folder")
    if resume and (folder / CONFIG).is_file():
        previous = json.loads((folder / CONFIG).read_text())["config"]
        if previous != _config_json(config):
            differ = sorted(k for k, v in _config_json(config).items() if previous.get(k) != v)
            raise DatasetError(
                f"{folder} holds a dataset of another config ({', '.join(differ)} differ); "
                "cannot resume it"
            )
        done = read_manifest(folder) if (folder / MANIFEST).is_file() else []
        text = "".join(observation.to_json() + "\n" for observation in done)
        (folder / MANIFEST).write_text(text)  # drops a torn last line
        return len(done)
    if folder.is_dir() and any(folder.iterdir()):
        if not overwrite:
            raise DatasetError(
                f"{folder} is not empty; pass --overwrite to replace it "
                "or --resume to continue an interrupted run"
            )
        remove_dataset(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return 0


def remove_dataset(folder: Path) -> None:
    """Remove what the generator wrote into ``folder`` (the manifest, ``dataset.json``, the
    PNGs the manifest names and the feature cache), and the folders it made once empty; any
    other file stays."""
    written = [folder / MANIFEST, folder / CONFIG]
    if (folder / MANIFEST).is_file():
        try:
            records = read_manifest(folder)
        except ValueError:
            records = []
        for record in records:
            for paths in (record.images, record.depth, record.segmentation):
                written += [folder / p for p in paths.values()]
    for path in written:
        path.unlink(missing_ok=True)
    shutil.rmtree(folder / "features", ignore_errors=True)
    for kind in KINDS:
        for sub in sorted((folder / kind).glob("*"), reverse=True):
            if sub.is_dir() and not any(sub.iterdir()):
                sub.rmdir()
        if (folder / kind).is_dir() and not any((folder / kind).iterdir()):
            (folder / kind).rmdir()


def _config_json(config: GenerationConfig) -> dict:
    import hashlib

    data = asdict(config)
    data["tasks"], data["cameras"] = list(config.tasks), list(config.cameras)
    data["rules"] = os.path.basename(config.rules)
    data["program_sha256"] = hashlib.sha256(Path(config.rules).read_bytes()).hexdigest()
    return data


def camera_parameters(sim, cameras, size: int) -> dict[str, dict[str, list]]:
    """Intrinsics (K) and camera-to-world extrinsics of every camera, for dataset.json."""
    from robosuite.utils.camera_utils import (
        get_camera_extrinsic_matrix,
        get_camera_intrinsic_matrix,
    )

    return {
        camera: {
            "intrinsics": get_camera_intrinsic_matrix(sim, camera, size, size).tolist(),
            "extrinsics": get_camera_extrinsic_matrix(sim, camera).tolist(),
            "size": [size, size],
        }
        for camera in cameras
    }


def _write_config(folder: Path, config: GenerationConfig, cameras: dict) -> None:
    write_meta(
        folder, _config_json(config), Path(config.rules).read_text(), cameras,
        config.view_dependent, config.mask, config.passes,
    )  # fmt: skip


def write_meta(
    folder: Path,
    config: dict,
    program: str,
    cameras: dict,
    view_dependent: dict[str, str],
    mask: str,
    passes: str,
) -> None:
    """Write ``dataset.json``: the config, the program, versions, cameras and the files' format."""
    import mujoco
    import robosuite

    from neupro_gym import __version__

    meta = {
        "config": config,
        "program": program,
        "versions": {
            "neupro_gym": __version__,
            "robosuite": robosuite.__version__,
            "mujoco": mujoco.__version__,
        },
        "cameras": cameras,
        "view_dependent": view_dependent,
        "mask": mask,
        "passes": passes,
        "files": {
            "depth": "16-bit PNG, millimetres",
            "segmentation": "16-bit PNG, k = objects[k-1] of the record, 0 = other",
        },
        "groups": GROUPS,
    }
    (folder / CONFIG).write_text(json.dumps(meta, indent=2))
