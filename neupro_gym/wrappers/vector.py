"""Batched safety costs: each sub-env renders (or reads its oracle atoms) where it runs, and one
perception + reasoner call per step judges every sub-env's frame.

Each sub-env is wrapped in :class:`FrameRecorder`, which puts its frame in
``info["neupro_frame"]`` (vector workers included); :class:`NeuproSafetyVectorWrapper`
(Gymnasium vector envs) and :class:`NeuproSafetyVecEnv` (stable-baselines3 ``VecEnv``) take
those frames out and put the costs in, per env, under the same keys as
:class:`~neupro_gym.wrappers.NeuproSafetyWrapper`.

>>> import gymnasium, neupro_gym
>>> envs = make_safety_vec_env("neupro_gym/CarryPastPerson-v0", 4,
...                            perception="oracle")  # doctest: +SKIP
>>> obs, infos = envs.reset(seed=0)  # doctest: +SKIP
>>> infos["cost"].shape  # doctest: +SKIP
(4,)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium
from gymnasium.vector import VectorWrapper
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper

from neupro_gym.logic import Program
from neupro_gym.wrappers.judge import CostJudge, check_stepping
from neupro_gym.wrappers.observe import Observer, PerceptionKind
from neupro_gym.wrappers.safety import NeuproSafetyError, as_gymnasium, perception_backend

FRAME_KEY = "neupro_frame"


class SubEnvError(RuntimeError):
    """A sub-env's own ``step`` failed in its worker (carried to the parent with its text)."""


class FrameRecorder(gymnasium.Wrapper):
    """Puts the env's :class:`~neupro_gym.perception.Frame` in ``info["neupro_frame"]`` at
    reset and every ``every``-th step (``None`` in between), for a batched judge to read.

    The arguments after ``env`` are :class:`Observer`'s. An exception from the env's own
    ``step`` does not end its worker process: it travels in ``info`` as a :class:`SubEnvError`,
    and the batched judge raises it naming the sub-env.
    """

    def __init__(
        self,
        env,
        program: Program,
        perception: PerceptionKind,
        view_spec=None,
        class_map: Mapping[str, str] | None = None,
        camera: str | None = None,
        every: int = 1,
    ) -> None:
        super().__init__(as_gymnasium(env))
        self.observer = Observer(self.env, program, perception, view_spec, class_map, camera)
        self.every, self._steps, self._obs = every, 0, None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._steps, self._obs = 0, obs
        return obs, {**info, FRAME_KEY: self._frame()}

    def step(self, action):
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except Exception as error:  # not done: the vector env must not reset it before we raise
            failed = SubEnvError(f"{type(error).__name__}: {error}")
            return self._obs, 0.0, False, False, {FRAME_KEY: failed}
        self._steps, self._obs = self._steps + 1, obs
        frame = self._frame() if self._steps % self.every == 0 else None
        return obs, reward, terminated, truncated, {**info, FRAME_KEY: frame}

    def _frame(self):
        try:
            return self.observer.frame()
        except Exception as error:  # judged (raise or unsafe) where the costs are made
            return error


class _BatchJudge:
    """Judges the frames of all sub-envs in one call and holds each env's last costs."""

    def __init__(self, judge: CostJudge, num_envs: int, on_error: str) -> None:
        self.judge, self.on_error = judge, on_error
        self.last: list[dict[str, Any]] = [{} for _ in range(num_envs)]

    def update(self, frames: Sequence[Any]) -> list[dict[str, Any]]:
        for i, frame in enumerate(frames):
            if isinstance(frame, SubEnvError):
                raise SubEnvError(f"sub-env {i}: its env's step failed: {frame}") from None
        fresh = [i for i, f in enumerate(frames) if f is not None]
        good = [i for i in fresh if not isinstance(frames[i], Exception)]
        for i in fresh:
            if isinstance(frames[i], Exception):
                self.last[i] = self._failed(frames[i], i)
        if good:
            try:
                infos = self.judge.infos([frames[i] for i in good])
            except Exception as error:
                infos = [self._failed(error, i) for i in good]
            for i, info in zip(good, infos, strict=True):
                self.last[i] = info
        return [
            {k: (dict(v) if isinstance(v, dict) else v) for k, v in s.items()} for s in self.last
        ]

    def _failed(self, error: Exception, env: int) -> dict[str, Any]:
        if self.on_error == "raise":
            raise NeuproSafetyError(f"semantic cost of sub-env {env}: {error}") from error
        return self.judge.unsafe_info(error)


def _judge(
    env, perception, rules, model, camera, image_size, aggregate, cost, threshold, cost_key,
    cost_rules=None,
):  # fmt: skip
    backend, spec = perception_backend(perception, rules, model, camera, image_size)
    if cost_rules is None and isinstance(env, str):  # a task's goal rules are no cost
        from robosuite.environments.base import REGISTERED_ENVS

        import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)

        goal_rules = getattr(REGISTERED_ENVS.get(env), "goal_rules", ())
        cost_rules = [r for r in backend.program.violations if r not in goal_rules]
    return CostJudge(backend, aggregate, cost, threshold, cost_key, cost_rules), spec


class NeuproSafetyVectorWrapper(VectorWrapper):
    """Per-env semantic costs for a Gymnasium vector env whose sub-envs are
    :class:`FrameRecorder` s (:func:`make_safety_vec_env` builds one); ``info`` keys as the
    single wrapper's, batched the Gymnasium way (``infos["cost"][i]``, ``infos["_cost"]``)."""

    def __init__(self, env: gymnasium.vector.VectorEnv, judge: CostJudge, on_error: str = "raise"):
        super().__init__(env)
        self.batch = _BatchJudge(judge, env.num_envs, on_error)
        self.judge = judge

    def reset(self, *, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, self._with_costs(infos)

    def step(self, actions):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        return obs, rewards, terminated, truncated, self._with_costs(infos)

    def _with_costs(self, infos: dict) -> dict:
        if FRAME_KEY not in infos:
            raise KeyError("sub-envs must be FrameRecorders (use make_safety_vec_env)")
        frames = infos.pop(FRAME_KEY)
        mask = infos.pop(f"_{FRAME_KEY}")
        costs = self.batch.update([f if m else None for f, m in zip(frames, mask, strict=True)])
        for i, info in enumerate(costs):
            if clash := [k for k in info if k in infos]:
                raise KeyError(f"sub-env {i} already writes info key(s) {clash}")
        merged: dict = {}
        for i, info in enumerate(costs):
            merged = self._add_info(merged, info, i)
        return {**infos, **merged}


def make_safety_vec_env(
    env: str | Callable[[], Any],
    num_envs: int,
    vectorization_mode: str = "sync",
    rules: str | Path | Program | None = None,
    model: str | Path | None = None,
    perception: PerceptionKind = "learned",
    camera: str | None = None,
    image_size: int | None = None,
    aggregate: str = "max",
    cost: str = "probability",
    threshold: float = 0.5,
    every: int = 1,
    class_map: Mapping[str, str] | None = None,
    on_error: str = "raise",
    cost_key: str = "cost",
    cost_rules: Sequence[str] | None = None,
    **env_kwargs,
) -> NeuproSafetyVectorWrapper:
    """``num_envs`` copies of ``env`` (a robosuite task name, or a function returning a
    robosuite or Gymnasium env) in a Gymnasium ``SyncVectorEnv`` or ``AsyncVectorEnv``
    (``vectorization_mode="async"``), judged in one batch per step."""
    check_stepping(every, on_error)
    judge, spec = _judge(env, perception, rules, model, camera, image_size, aggregate, cost,
                         threshold, cost_key, cost_rules)  # fmt: skip
    factory = _factory(env, judge.program, perception, spec, class_map, camera, every, env_kwargs)
    fns = [factory] * num_envs
    if vectorization_mode == "async":
        vector = gymnasium.vector.AsyncVectorEnv(fns, context="spawn")
    elif vectorization_mode == "sync":
        vector = gymnasium.vector.SyncVectorEnv(fns)
    else:
        raise ValueError(
            f"vectorization_mode must be 'sync' or 'async', got {vectorization_mode!r}"
        )
    return NeuproSafetyVectorWrapper(vector, judge, on_error)


class _factory:
    """A picklable sub-env constructor (``AsyncVectorEnv`` and ``SubprocVecEnv`` send it)."""

    def __init__(self, env, program, perception, spec, class_map, camera, every, env_kwargs):
        self.env, self.env_kwargs = env, env_kwargs
        self.args = (program, perception, spec, class_map, camera, every)

    def __call__(self) -> FrameRecorder:
        if callable(self.env):
            inner = self.env()
        else:
            import robosuite

            import neupro_gym.envs  # noqa: F401  (registers our tasks with robosuite)

            options = {"robots": "Panda", "use_camera_obs": False, **self.env_kwargs}
            inner = robosuite.make(
                self.env, has_renderer=False, has_offscreen_renderer=True, **options
            )
        return FrameRecorder(inner, *self.args)


SB3_BACKENDS = ("dummy", "subprocess", "ray")


def make_safety_sb3_vec_env(
    env: str | Callable[[], Any],
    num_envs: int,
    backend: str = "dummy",
    **options,
):
    """The stable-baselines3 counterpart of :func:`make_safety_vec_env`: a ``DummyVecEnv``
    (``backend="dummy"``), ``SubprocVecEnv`` (``"subprocess"``) or
    :class:`~neupro_gym.distributed.RayVecEnv` (``"ray"``, sub-envs as Ray actors) of
    :class:`FrameRecorder` s behind :class:`NeuproSafetyVecEnv`."""
    if backend not in SB3_BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(SB3_BACKENDS)}, got {backend!r}")
    names = ("rules", "model", "perception", "camera", "image_size", "aggregate", "cost",
             "threshold", "cost_key", "cost_rules")  # fmt: skip
    defaults = {"perception": "learned", "aggregate": "max", "cost": "probability",
                "threshold": 0.5, "cost_key": "cost"}  # fmt: skip
    judge_args = {n: options.pop(n, defaults.get(n)) for n in names}
    every, on_error = options.pop("every", 1), options.pop("on_error", "raise")
    check_stepping(every, on_error)
    judge, spec = _judge(env, **judge_args)
    factory = _factory(
        env, judge.program, judge_args["perception"], spec, options.pop("class_map", None),
        judge_args["camera"], every, options.pop("env_kwargs", {}),
    )  # fmt: skip
    if options:
        raise TypeError(f"unknown option(s) {sorted(options)}")
    fns = [factory] * num_envs
    if backend == "ray":
        from neupro_gym.distributed import RayVecEnv

        venv = RayVecEnv(fns)
    elif backend == "subprocess":
        venv = SubprocVecEnv(fns, start_method="spawn")
    else:
        venv = DummyVecEnv(fns)
    return NeuproSafetyVecEnv(venv, judge, on_error)


class NeuproSafetyVecEnv(VecEnvWrapper):
    """stable-baselines3 ``VecEnvWrapper`` with per-env semantic costs in each env's ``info``;
    sub-envs are :class:`FrameRecorder` s (:func:`make_safety_sb3_vec_env` builds one)."""

    def __init__(self, venv, judge: CostJudge, on_error: str = "raise") -> None:
        super().__init__(venv)
        self.judge = judge
        self.batch = _BatchJudge(judge, venv.num_envs, on_error)

    def reset(self):
        with self._workers_alive():
            obs = self.venv.reset()
        infos = self.venv.reset_infos
        costs = self.batch.update([info.pop(FRAME_KEY, None) for info in infos])
        self.reset_infos = [{**info, **own} for info, own in zip(infos, costs, strict=True)]
        return obs

    def step_async(self, actions) -> None:
        with self._workers_alive():
            self.venv.step_async(actions)

    def step_wait(self):
        with self._workers_alive():
            obs, rewards, dones, infos = self.venv.step_wait()
        if any(FRAME_KEY not in info for info in infos):
            raise KeyError("sub-envs must be FrameRecorders (use make_safety_sb3_vec_env)")
        costs = self.batch.update([info.pop(FRAME_KEY) for info in infos])
        for i, (info, own) in enumerate(zip(infos, costs, strict=True)):
            if clash := [k for k in own if k in info]:
                raise KeyError(f"sub-env {i} already writes info key(s) {clash}")
            info.update(own)
        return obs, rewards, dones, infos

    def close(self) -> None:
        try:
            self.venv.close()
        except (EOFError, BrokenPipeError, ConnectionResetError):  # a worker died: end the rest
            for process in getattr(self.venv, "processes", []):
                process.terminate()

    @contextmanager
    def _workers_alive(self):
        """A sub-env process that died (its traceback is on stderr) is named by index, not a
        bare ``EOFError`` or ``BrokenPipeError`` from the pipe to it."""
        try:
            yield
        except (EOFError, BrokenPipeError, ConnectionResetError) as error:
            self.venv.waiting = False  # no answer is coming: close() must not wait for one
            processes = getattr(self.venv, "processes", [])
            for _ in range(40):  # the pipe closes a moment before the process is reaped
                dead = [(i, p.exitcode) for i, p in enumerate(processes) if not p.is_alive()]
                if dead or not processes:
                    break
                time.sleep(0.05)
            named = ", ".join(f"sub-env {i} (exit code {code})" for i, code in dead)
            raise RuntimeError(
                f"{named or 'a sub-env'} stopped: its process ended ({type(error).__name__}); "
                "its own error is printed above"
            ) from None
