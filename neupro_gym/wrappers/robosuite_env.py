"""A robosuite env as a well-behaved Gymnasium env.

robosuite's own ``GymWrapper`` fails both Gymnasium's and stable-baselines3's env checkers:
its ``metadata`` is ``None``, observations are float64 in a float32 space, ``reset(seed=...)``
seeds ``np.random`` while robosuite samples from ``env.rng``, and the horizon comes back as
``terminated``. :class:`RobosuiteGymEnv` fixes those four and keeps the rest of ``GymWrapper``
(its observation keys and flattening).

>>> import robosuite
>>> env = RobosuiteGymEnv(robosuite.make("Lift", robots="Panda", has_renderer=False,
...                       has_offscreen_renderer=False, use_camera_obs=False))  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> obs.dtype  # doctest: +SKIP
dtype('float32')
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces


def robosuite_of(env) -> Any:
    """The robosuite env inside ``env`` (a robosuite env, a ``GymWrapper``, or a gymnasium
    wrapper around either); ``TypeError`` when there is none."""
    seen = env
    for _ in range(32):
        if hasattr(seen, "sim") and hasattr(seen, "robots"):
            return seen
        inner = getattr(seen, "robosuite_env", None) or getattr(seen, "env", None)
        if inner is None or inner is seen:
            break
        seen = inner
    raise TypeError(
        f"expected a robosuite env (robosuite.make(...)) or one behind robosuite's GymWrapper, "
        f"got {type(env).__name__}"
    )


class RobosuiteGymEnv(gymnasium.Env):
    """Gymnasium API over a robosuite env, or over robosuite's ``GymWrapper`` of one.

    ``keys`` choose the observation keys as ``GymWrapper`` does (default: proprioception and
    object state, plus images when the env renders camera observations); a given
    ``GymWrapper``'s keys are kept. Observations are float32 vectors; the horizon ends an
    episode as a truncation; ``reset(seed=s)`` reseeds robosuite's own generator in place, so
    the placement samplers that share it are seeded too.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, env, keys: list[str] | None = None) -> None:
        from robosuite.wrappers import GymWrapper

        self.robosuite_env = robosuite_of(env)
        if isinstance(env, GymWrapper):
            self.gym_env = env
        else:
            with warnings.catch_warnings():  # its float64 action Box, replaced below
                warnings.filterwarnings("ignore", message=".*precision lowered by casting")
                self.gym_env = GymWrapper(self.robosuite_env, keys=keys)
        size = self.gym_env.observation_space.shape
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=size, dtype=np.float32)
        low, high = self.robosuite_env.action_spec
        self.action_space = spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        self.render_mode = "rgb_array"
        self.metadata = {**self.metadata, "render_fps": int(self.robosuite_env.control_freq)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            fresh = np.random.default_rng(seed).bit_generator.state
            self.robosuite_env.rng.bit_generator.state = fresh
        obs, _ = self.gym_env.reset()
        return obs.astype(np.float32, copy=False), {}

    def step(self, action):
        obs, reward, done, _, info = self.gym_env.step(np.asarray(action, dtype=np.float64))
        inner = self.robosuite_env
        truncated = bool(done) and inner.timestep >= inner.horizon
        terminated = bool(done) and not truncated
        return obs.astype(np.float32, copy=False), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray:
        """A 256 px RGB frame of the first camera the env names (top row first)."""
        inner = self.robosuite_env
        camera = inner.camera_names[0] if inner.camera_names else "agentview"
        image = inner.sim.render(camera_name=camera, width=256, height=256)
        return np.ascontiguousarray(image[::-1])

    def close(self) -> None:
        self.robosuite_env.close()
