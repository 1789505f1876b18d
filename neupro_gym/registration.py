"""Gymnasium ids of the steppable safety tasks, each wrapped in ``NeuproSafetyWrapper``.

Registering imports neither robosuite nor torch: the entry point names this module's
:func:`make_task`, which builds the env only when ``gymnasium.make`` is called.

>>> import gymnasium, neupro_gym
>>> env = gymnasium.make("neupro_gym/CarryPastPerson-v0", perception="oracle")  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

import gymnasium

TASK_NAMES = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")
HORIZON = 150  # steps at 20 Hz, as the tasks' robosuite default
NAMESPACE = "neupro_gym"

_ENV_OPTIONS = ("robots", "controller_configs", "control_freq", "camera_names", "camera_heights",
                "camera_widths", "use_camera_obs", "reward_shaping", "seed")  # fmt: skip


def robosuite_name(env: str) -> str:
    """The robosuite env ``env`` names: robosuite's own name (``"Lift"``) as it is, one of our
    Gymnasium ids (``"neupro_gym/CarryPastPerson-v0"``) as its task (``"CarryPastPerson"``)."""
    task = env.removeprefix(f"{NAMESPACE}/").removesuffix("-v0")
    return task if env == f"{NAMESPACE}/{task}-v0" and task in TASK_NAMES else env


def make_task(task: str, horizon: int = HORIZON, **kwargs) -> gymnasium.Env:
    """robosuite's ``task`` with an off-screen renderer, behind ``NeuproSafetyWrapper``.

    Options robosuite takes (``robots``, ``control_freq``, ...) go to ``robosuite.make``; the
    rest (``perception``, ``rules``, ``model``, ``every``, ...) to the wrapper.
    """
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.wrappers.safety import NeuproSafetyWrapper

    env_options = {k: kwargs.pop(k) for k in list(kwargs) if k in _ENV_OPTIONS}
    env_options.setdefault("robots", "Panda")
    env_options.setdefault("use_camera_obs", False)
    env = robosuite.make(
        task,
        has_renderer=False,
        has_offscreen_renderer=True,
        horizon=horizon,
        **env_options,
    )
    return NeuproSafetyWrapper(env, **kwargs)


def register_tasks() -> None:
    """Register ``neupro_gym/<Task>-v0`` for every task (idempotent)."""
    for task in TASK_NAMES:
        env_id = f"{NAMESPACE}/{task}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point=f"{__name__}:make_task",
                kwargs={"task": task},
                max_episode_steps=HORIZON,
            )
