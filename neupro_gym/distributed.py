"""Work on Ray: a local Ray or a cluster runs dataset generation and experiment sweeps.

Ray is an optional extra (``pip install -e '.[ray]'``). :func:`ray_session` starts a local Ray
for ``"local"`` or connects to a running cluster for an address (``"auto"`` on a cluster's node,
``"ray://head:10001"`` from outside), and shuts down only what it started;
:func:`ordered_map` runs jobs on Ray actors and gives the results back in job order, so what a
driver writes from them is the same whatever ran them; :class:`RayVecEnv` is an SB3 ``VecEnv``
of sub-envs in Ray actors. Every node needs this package installed
(the same version) and, for rendering, ``MUJOCO_GL`` set as here, which the session passes on.

>>> with ray_session("local", num_cpus=2) as ray:  # doctest: +SKIP
...     ray.get(ray.remote(lambda: 1 + 1).remote())
2
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

LOCAL = "local"  # the address that starts a Ray on this machine
PASSED_ON = ("MUJOCO_GL", "PYOPENGL_PLATFORM")  # environment every Ray worker gets from us


class RayUnavailable(RuntimeError):
    """``--ray`` asked for, and Ray is not installed."""


def require_ray() -> Any:
    """The ``ray`` module, or a clear error naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable(
            "Ray is not installed: pip install -e '.[ray]' (or pip install 'ray==2.60.0')"
        ) from None
    return ray


@contextmanager
def ray_session(address: str = LOCAL, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for ``address`` (``"local"``: a new Ray on this machine with
    ``num_cpus``, default all; else a running cluster), shut down afterwards if this started it.
    A Ray already initialised in this process is used as it is."""
    ray = require_ray()
    started = start_ray(address, num_cpus)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def start_ray(address: str = LOCAL, num_cpus: int | None = None) -> bool:
    """Initialise Ray for ``address`` unless it is already; whether this call started it."""
    ray = require_ray()
    if ray.is_initialized():
        return False
    env = {name: os.environ[name] for name in PASSED_ON if name in os.environ}
    ray.init(
        address=None if address == LOCAL else address,
        num_cpus=num_cpus if address == LOCAL else None,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": env},
    )
    return True


def ordered_map(actors: Sequence[Any], method: str, jobs: Iterable[Any]) -> Iterator[Any]:
    """``actor.method(job)`` for every job, on whichever actor is free, yielded in job order.
    A job that raised raises its own exception here (not Ray's wrapper), after every result
    before it."""
    ray = require_ray()
    from ray.util import ActorPool

    results = ActorPool(list(actors)).map(
        lambda actor, job: getattr(actor, method).remote(job), list(jobs)
    )
    while True:
        try:
            yield next(results)
        except StopIteration:
            return
        except ray.exceptions.RayTaskError as error:
            raise error.cause from None


class _OneEnv:
    """One sub-env inside a Ray actor: a one-env ``DummyVecEnv`` (SB3's auto-reset and info
    conventions, kept as they are) of what ``make`` builds."""

    def __init__(self, make: Callable[[], Any]) -> None:
        from stable_baselines3.common.vec_env import DummyVecEnv

        self.venv = DummyVecEnv([make])

    def spaces(self) -> tuple[Any, Any]:
        return self.venv.observation_space, self.venv.action_space

    def reset(self, seed: int | None, options: dict | None) -> tuple[Any, dict]:
        self.venv.seed(seed)
        self.venv.set_options(options or {})
        obs = self.venv.reset()
        return _first(obs), self.venv.reset_infos[0]

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, dict, dict | None]:
        """One step; the reset's info too where the episode ended (SB3 reset the env)."""
        obs, rewards, dones, infos = self.venv.step(action[None])
        reset_info = self.venv.reset_infos[0] if dones[0] else None
        return _first(obs), float(rewards[0]), bool(dones[0]), infos[0], reset_info

    def call(self, what: str, name: str, *args: Any, **kwargs: Any) -> Any:
        return getattr(self.venv, what)(name, *args, **kwargs)[0]

    def close(self) -> None:
        self.venv.close()


def _first(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {key: value[0] for key, value in obs.items()}
    return obs[0]


class RayVecEnv(VecEnv):
    """A stable-baselines3 ``VecEnv`` whose sub-envs run in Ray actors (``num_cpus`` each), each
    rendering where it runs: the drop-in for ``SubprocVecEnv``. On the Ray this process has
    initialised (a cluster: ``ray.init(address=...)`` or :func:`ray_session` first), else on a
    local one that ``close`` shuts down.

    >>> venv = RayVecEnv([make_env, make_env])  # doctest: +SKIP
    >>> obs = venv.reset()  # doctest: +SKIP
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]], num_cpus: float = 1.0) -> None:
        ray = require_ray()
        self._started = start_ray()
        actor = ray.remote(num_cpus=num_cpus)(_OneEnv)
        self._ray, self.actors = ray, [actor.remote(fn) for fn in env_fns]
        observation_space, action_space = ray.get(self.actors[0].spaces.remote())
        super().__init__(len(env_fns), observation_space, action_space)
        self._pending: list[Any] = []

    def reset(self) -> Any:
        results = self._ray.get(
            [a.reset.remote(s, o) for a, s, o in zip(self.actors, self._seeds, self._options,
                                                     strict=True)]
        )  # fmt: skip
        self.reset_infos = [info for _, info in results]
        self._reset_seeds()
        self._reset_options()
        return _stack_obs([obs for obs, _ in results], self.observation_space)

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = [a.step.remote(x) for a, x in zip(self.actors, actions, strict=True)]

    def step_wait(self) -> Any:
        results, self._pending = self._ray.get(self._pending), []
        for i, (*_, reset_info) in enumerate(results):
            if reset_info is not None:
                self.reset_infos[i] = reset_info
        obs, rewards, dones, infos, _ = zip(*results, strict=True)
        return (_stack_obs(list(obs), self.observation_space), np.array(rewards, np.float32),
                np.array(dones), list(infos))  # fmt: skip

    def close(self) -> None:
        for actor in self.actors:
            self._ray.kill(actor)
        self.actors = []
        if self._started:
            self._ray.shutdown()
            self._started = False

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return self._call("get_attr", attr_name, indices=indices)

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self._call("set_attr", attr_name, value, indices=indices)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any):
        return self._call("env_method", method_name, *args, indices=indices, **kwargs)

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return self._call("env_is_wrapped", wrapper_class, indices=indices)

    def _call(self, what: str, name: Any, *args: Any, indices: Any = None, **kwargs: Any):
        actors = [self.actors[i] for i in self._get_indices(indices)]
        return self._ray.get([a.call.remote(what, name, *args, **kwargs) for a in actors])
