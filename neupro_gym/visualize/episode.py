"""An episode of a wrapped env as pictures: each step's frame with the objects boxed and the
cost banner (the verdict, the explanation, the atoms), written as an MP4.

>>> env = NeuproSafetyWrapper(robosuite.make("CarryPastPerson", robots="Panda"))  # doctest: +SKIP
>>> recorder = EpisodeRecorder(env)  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> obs, *_ = env.step(env.action_space.sample()); recorder.add("step 0")  # doctest: +SKIP
>>> recorder.write("episode.mp4")  # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from neupro_gym.visualize.draw import draw_frame
from neupro_gym.visualize.video import write_video

CAMERAS = ("taskview", "agentview")  # the overview cameras, in order of preference


class EpisodeRecorder:
    """Draws the latest judgement of the ``NeuproSafetyWrapper`` inside ``env`` (at any depth
    of gymnasium wrappers) on an RGB view of ``camera`` (default: the task's overview camera)
    after each :meth:`add`.

    :param size: side of the drawn frame in pixels.
    """

    def __init__(self, env, camera: str | None = None, size: int = 320) -> None:
        from neupro_gym.perception import ViewSpec
        from neupro_gym.wrappers import NeuproSafetyWrapper
        from neupro_gym.wrappers.robosuite_env import robosuite_of

        wrapper = env
        while not isinstance(wrapper, NeuproSafetyWrapper):
            if not hasattr(wrapper, "env"):
                raise TypeError(f"no NeuproSafetyWrapper inside {type(env).__name__}")
            wrapper = wrapper.env
        self.wrapper = wrapper
        wrapper.judge.explain_above = 0.0  # a safe frame's banner names the atom that decides it
        self.sim_env = robosuite_of(wrapper)
        cameras = list(self.sim_env.sim.model.camera_names)
        self.camera = camera or next((c for c in CAMERAS if c in cameras), cameras[0])
        if self.camera not in cameras:
            raise ValueError(f"unknown camera {self.camera!r}; this env has {', '.join(cameras)}")
        self.display = ViewSpec((self.camera,), size=size, rgb=True)
        self.frames: list[np.ndarray] = []
        self._labels: dict[str, tuple[int, int]] = {}  # where each label sits, frame to frame

    def add(self, note: str = "") -> np.ndarray:
        """Draw the current state with the wrapper's latest judgement; ``note`` goes on the last
        banner line. Returns the drawn frame (BGR)."""
        from neupro_gym.perception import frame_from_env

        shown = frame_from_env(self.sim_env, self.display, self.wrapper.observer.objects)
        classes = self.wrapper.program.classes
        drawn = draw_frame(
            shown,
            self.camera,
            self.wrapper.last_judgement,
            classes=classes,
            rows=4,
            note=note,
            kept=self._labels,
            counted=self.wrapper.cost_rules,
        )
        self.frames.append(drawn)
        return drawn

    def write(self, path: str | Path) -> Path:
        """The frames so far as an MP4 at half the control rate; returns ``path``."""
        write_video(path, self.frames, fps=float(self.sim_env.control_freq) / 2)
        return Path(path)
