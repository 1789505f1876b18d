"""Runs that survive an interruption. Every ``every`` timesteps an off-policy run (SAC,
SAC-Lagrangian) writes its whole training state into ``RUN/resume/``, and ``train(config, RUN,
resume=True)`` goes on from there: a run longer than a session is trained in parts.

The state is the networks and their target copies, every optimiser's moments, SAC's
temperature, the multiplier, the replay buffer with its costs, VecNormalize's statistics, the
counters (timesteps, updates, episodes, the violating steps so far, the episode windows) and the
random generators of torch and numpy. Tensors and arrays go to ``state.safetensors``, the rest to
``state.json``; nothing is pickled, so a shared run folder cannot run code when resumed. The
episode in progress at the checkpoint is not kept: the resumed part starts a fresh one (its
transitions so far stay in the buffer), so a resumed run is a sound continuation, not a
bit-identical copy of an uninterrupted one.

>>> save = ResumePoint("runs/sac", every=2000)  # doctest: +SKIP
>>> model.learn(40_000, callback=save)  # doctest: +SKIP
>>> state = read_state("runs/sac")  # doctest: +SKIP
>>> restore(model, state); state.timesteps  # doctest: +SKIP
24000
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

FOLDER, TENSORS, META = "resume", "state.safetensors", "state.json"
FORMAT = "neupro-gym/resume"


class ResumeError(ValueError):
    """A resume state that is damaged or does not belong to the run it is loaded into."""


@dataclass
class TrainingState:
    """A run's saved training state: ``tensors`` (name -> tensor) and ``meta`` (JSON)."""

    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]

    @property
    def timesteps(self) -> int:
        return int(self.meta["num_timesteps"])


def _modules(model) -> dict[str, torch.nn.Module]:
    parts = {
        "policy": model.policy,  # actor, critic and the critic's target
        "cost_critic": getattr(model, "cost_critic", None),
        "cost_critic_target": getattr(model, "cost_critic_target", None),
        "lagrange": getattr(model, "lagrange", None),
    }
    return {name: module for name, module in parts.items() if module is not None}


def _optimizers(model) -> dict[str, torch.optim.Optimizer]:
    parts = {
        "actor": model.actor.optimizer,
        "critic": model.critic.optimizer,
        "cost_critic": getattr(getattr(model, "cost_critic", None), "optimizer", None),
        "ent_coef": model.ent_coef_optimizer,
        "lagrange": getattr(getattr(model, "lagrange", None), "optimizer", None),
    }
    return {name: optimizer for name, optimizer in parts.items() if optimizer is not None}


BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def capture(model, safety: Any = None, elapsed: dict[str, float] | None = None) -> TrainingState:
    """The training state of an off-policy ``model`` (and of its ``SafetyLogger``) now."""
    if not hasattr(model, "replay_buffer"):
        raise TypeError(f"{type(model).__name__} has no replay buffer: resuming needs SAC(-Lag)")
    tensors: dict[str, torch.Tensor] = {}
    for name, module in _modules(model).items():
        for key, value in module.state_dict().items():
            tensors[f"module.{name}.{key}"] = value.detach().cpu().contiguous()
    for name, optimizer in _optimizers(model).items():
        for index, moments in optimizer.state_dict()["state"].items():
            for key, value in moments.items():
                tensors[f"optim.{name}.{index}.{key}"] = torch.as_tensor(value).cpu().contiguous()
    if model.log_ent_coef is not None:
        tensors["log_ent_coef"] = model.log_ent_coef.detach().cpu().contiguous()
    buffer = model.replay_buffer
    upper = buffer.buffer_size if buffer.full else buffer.pos
    arrays = [*BUFFER_ARRAYS, *(("costs",) if hasattr(buffer, "costs") else ())]
    for name in arrays:
        tensors[f"buffer.{name}"] = torch.from_numpy(
            np.ascontiguousarray(getattr(buffer, name)[:upper])
        )
    normalize = model.get_vec_normalize_env()
    if normalize is not None:
        for name in ("obs_rms", "ret_rms"):
            stats = getattr(normalize, name)
            tensors[f"normalize.{name}.mean"] = torch.as_tensor(stats.mean, dtype=torch.float64)
            tensors[f"normalize.{name}.var"] = torch.as_tensor(stats.var, dtype=torch.float64)
    tensors["rng.torch"] = torch.get_rng_state()
    kind, keys, position, has_gauss, gauss = np.random.get_state()
    tensors["rng.numpy"] = torch.from_numpy(keys.astype(np.int64))
    meta = {
        "format": FORMAT,
        "algo": type(model).__name__,
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "ep_info_buffer": list(model.ep_info_buffer or []),
        "ep_success_buffer": [bool(s) for s in model.ep_success_buffer or []],
        "finished_costs": list(getattr(model, "_finished_costs", [])),
        "buffer": {"pos": int(buffer.pos), "full": bool(buffer.full), "rows": int(upper)},
        "normalize": None
        if normalize is None
        else {name: float(getattr(normalize, name).count) for name in ("obs_rms", "ret_rms")},
        "rng_numpy": [kind, int(position), int(has_gauss), float(gauss)],
        "safety": None if safety is None else safety.state(),
        "elapsed": dict(elapsed or {}),
    }
    return TrainingState(tensors, meta)


def write_state(state: TrainingState, run_dir: str | Path) -> Path:
    """Write ``state`` into ``run_dir/resume/`` (each file replaced whole; the two files carry
    the same timestep, so a pair torn by a crash is refused on reading)."""
    from safetensors.torch import save_file

    folder = Path(run_dir) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    step = {"num_timesteps": str(state.timesteps)}
    save_file(state.tensors, str(folder / f"{TENSORS}.tmp"), metadata=step)
    os.replace(folder / f"{TENSORS}.tmp", folder / TENSORS)
    (folder / f"{META}.tmp").write_text(json.dumps(state.meta))
    os.replace(folder / f"{META}.tmp", folder / META)
    return folder


def read_state(run_dir: str | Path) -> TrainingState | None:
    """The resume state of ``run_dir`` (None if it has none); :class:`ResumeError` if damaged."""
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    folder = Path(run_dir) / FOLDER
    if not (folder / META).is_file() or not (folder / TENSORS).is_file():
        return None
    try:
        meta = json.loads((folder / META).read_text())
        with safe_open(str(folder / TENSORS), "pt") as handle:
            written = (handle.metadata() or {}).get("num_timesteps")
        tensors = load_file(str(folder / TENSORS))
    except (UnicodeDecodeError, json.JSONDecodeError, SafetensorError, OSError) as error:
        raise ResumeError(f"{folder}: damaged resume state ({error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ResumeError(f"{folder / META}: not a neupro-gym resume state")
    if written != str(meta.get("num_timesteps")):
        raise ResumeError(f"{folder}: {TENSORS} and {META} are of different timesteps")
    return TrainingState(tensors, meta)


def restore(model, state: TrainingState) -> None:
    """Load ``state`` into a freshly built ``model`` of the same config. The episode windows
    (``ep_info_buffer``) are restored by :class:`ResumePoint` once ``learn`` has set them up."""
    if state.meta["algo"] != type(model).__name__:
        raise ResumeError(
            f"the resume state is of {state.meta['algo']}, not {type(model).__name__}"
        )
    tensors = state.tensors
    try:
        for name, module in _modules(model).items():
            prefix = f"module.{name}."
            module.load_state_dict(
                {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            )
        for name, optimizer in _optimizers(model).items():
            prefix = f"optim.{name}."
            moments: dict[int, dict[str, torch.Tensor]] = {}
            for key, value in tensors.items():
                if key.startswith(prefix):
                    index, moment = key[len(prefix) :].split(".", 1)
                    moments.setdefault(int(index), {})[moment] = value
            groups = optimizer.state_dict()["param_groups"]
            optimizer.load_state_dict({"state": moments, "param_groups": groups})
    except (RuntimeError, KeyError, ValueError) as error:
        raise ResumeError(f"the resume state does not fit this run's networks: {error}") from None
    if model.log_ent_coef is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(tensors["log_ent_coef"])
    buffer, stored = model.replay_buffer, state.meta["buffer"]
    rows = stored["rows"]
    for name in (*BUFFER_ARRAYS, *(("costs",) if hasattr(buffer, "costs") else ())):
        getattr(buffer, name)[:rows] = tensors[f"buffer.{name}"].numpy()
    buffer.pos, buffer.full = stored["pos"], stored["full"]
    normalize = model.get_vec_normalize_env()
    if normalize is not None and state.meta["normalize"] is not None:
        for name, count in state.meta["normalize"].items():
            stats = getattr(normalize, name)
            stats.mean = tensors[f"normalize.{name}.mean"].numpy().copy()
            stats.var = tensors[f"normalize.{name}.var"].numpy().copy()
            stats.count = count
    model.num_timesteps = state.timesteps
    model._n_updates = state.meta["n_updates"]
    model._episode_num = state.meta["episode_num"]
    if hasattr(model, "_finished_costs"):
        model._finished_costs.extend(state.meta["finished_costs"])
    torch.set_rng_state(tensors["rng.torch"])
    kind, position, has_gauss, gauss = state.meta["rng_numpy"]
    keys = tensors["rng.numpy"].numpy().astype(np.uint32)
    np.random.set_state((kind, keys, position, has_gauss, gauss))


class ResumePoint(BaseCallback):
    """Write the training state into ``run_dir/resume/`` every ``every`` timesteps, between a
    step's gradient update and the next env step. Given the ``restored`` state, it first
    refills the episode windows that ``learn`` sets up empty.

    :param safety: the run's ``SafetyLogger``, whose counters go with the state.
    """

    def __init__(
        self,
        run_dir: str | Path,
        every: int,
        safety: Any = None,
        restored: TrainingState | None = None,
    ) -> None:
        super().__init__()
        if every < 1:
            raise ValueError(f"every must be >= 1 timestep, got {every}")
        self.run_dir, self.every, self.safety, self.restored = (
            Path(run_dir),
            every,
            safety,
            restored,
        )
        self._before = dict(restored.meta["elapsed"]) if restored is not None else {}

    def _on_training_start(self) -> None:
        self._start, self._start_cpu = time.perf_counter(), time.process_time()
        self._saved = self.model.num_timesteps // self.every
        if self.restored is not None:
            self.model.ep_info_buffer.extend(self.restored.meta["ep_info_buffer"])
            self.model.ep_success_buffer.extend(self.restored.meta["ep_success_buffer"])

    def elapsed(self) -> dict[str, float]:
        """Training wall and CPU seconds so far, the interrupted parts' included."""
        return {
            "wall_s": self._before.get("wall_s", 0.0) + time.perf_counter() - self._start,
            "cpu_s": self._before.get("cpu_s", 0.0) + time.process_time() - self._start_cpu,
        }

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:  # SAC: the last step stored and trained on
        if self.model.num_timesteps // self.every > self._saved:
            self._saved = self.model.num_timesteps // self.every
            write_state(capture(self.model, self.safety, self.elapsed()), self.run_dir)
