"""The scene env: a Panda at a table with the whole object library, posed directly (no rollout).

``SafetySceneEnv`` is a registered robosuite ``ManipulationEnv``, so ``robosuite.make`` builds it
too. Objects that a scene does not use are parked under the floor, out of every camera's view.
Setting poses, the arm (inverse kinematics on the grip site) and the fingers is all a sampler
needs; ``sim.forward()`` then gives contacts and a frame ready to render.

>>> env = make_scene_env(size=64)  # doctest: +SKIP
>>> env.place_on_table("cup0", (0.1, 0.0), yaw=0.0)  # doctest: +SKIP
>>> env.sim.forward()  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import robosuite
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.control_utils import orientation_error
from robosuite.utils.transform_utils import convert_quat, mat2quat

from .objects import LIBRARY, PERSON_EDGE, LibraryObject, make_object

TABLE_FULL_SIZE = (0.8, 0.8, 0.05)
TABLE_OFFSET = (0.0, 0.0, 0.8)
REACHED = 5e-3  # metres: inverse kinematics closer than this reached its target
# radians (orientation error) inverse kinematics settles for: near the wrist's limits the last
# milliradians take hundreds of iterations, and a held object follows the pads' actual pose
TURN_TOLERANCE = 0.01
NULL_GAIN = 0.05  # share of the way back to the home configuration per iteration (null space)
PARKING_DEPTH = -1.0  # metres below the floor: no camera sees through the floor


class UnreachableError(ValueError):
    """The arm cannot put its grip site where a scene needs it."""


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` radians about the world z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(pos, target) -> np.ndarray:
    """MuJoCo camera quaternion (w, x, y, z) at ``pos`` looking at ``target``, image up ~ +z."""
    back = np.asarray(pos, float) - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    return convert_quat(mat2quat(np.column_stack([right, np.cross(back, right), back])), "wxyz")


# cameras the scene adds to the arena's: name -> (position, point looked at, vertical fov deg).
# tableview looks across the table from the robot's right, at the workspace, the arm and the
# person seated at the far (+y) edge, from above enough that flat tools show their shape.
SCENE_CAMERAS = {"tableview": ((0.05, -0.85, 1.65), (-0.1, 0.12, 0.9), 47.0)}


def bind_arm(env) -> None:
    """Look up, on a posed env, the arm's joint addresses and range, the finger joints, the
    grip site and the finger pads that posing and grasp checks use."""
    m = env.sim.model
    robot = env.robots[0]
    joints = [m.joint_name2id(j) for j in robot.robot_joints]
    env._arm_qpos = np.array([m.get_joint_qpos_addr(j) for j in robot.robot_joints])
    env._arm_dofs = np.array([m.jnt_dofadr[j] for j in joints])
    env._arm_range = m.jnt_range[joints]
    gripper = robot.gripper[robot.arms[0]]
    env._finger_qpos = np.array([m.get_joint_qpos_addr(j) for j in gripper.joints])
    env._grip_site = m.site_name2id(gripper.important_sites["grip_site"])
    pads = gripper.important_geoms
    env._pads = (
        m.geom_name2id(pads["left_fingerpad"][0]),
        m.geom_name2id(pads["right_fingerpad"][0]),
    )


class SafetySceneEnv(ManipulationEnv):
    """A Panda at a table with every library object (``objects.LIBRARY``); static observations.

    >>> import robosuite
    >>> env = robosuite.make("SafetySceneEnv", robots="Panda",
    ...                      use_camera_obs=False)  # doctest: +SKIP
    """

    def __init__(self, robots="Panda", **kwargs):
        self.table_full_size = TABLE_FULL_SIZE
        self.table_offset = np.array(TABLE_OFFSET)
        kwargs.setdefault("initialization_noise", None)
        kwargs.setdefault("hard_reset", False)
        super().__init__(robots=robots, **kwargs)

    def close(self) -> None:
        """Free the simulator with its own GL context current: robosuite frees it in whichever
        context is current, which destroys the frame buffers of another env in the process."""
        sim = getattr(self, "sim", None)
        context = getattr(sim, "_render_context_offscreen", None)
        if context is not None:
            context.gl_ctx.make_current()
        super().close()

    # robosuite's task interface: a scene env has no task reward
    def reward(self, action=None) -> float:
        return 0.0

    def _check_success(self) -> bool:
        return False

    def _load_model(self):
        super()._load_model()
        robot = self.robots[0].robot_model
        robot.set_base_xpos(robot.base_xpos_offset["table"](self.table_full_size[0]))
        arena = TableArena(table_full_size=self.table_full_size, table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        for name, (pos, target, fovy) in SCENE_CAMERAS.items():
            arena.set_camera(name, pos, look_at(pos, target), {"fovy": str(fovy)})
        self.library: dict[str, LibraryObject] = {
            name: make_object(kind, name) for name, kind in LIBRARY.items()
        }
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[r.robot_model for r in self.robots],
            mujoco_objects=list(self.library.values()),
        )

    def _setup_references(self):
        super()._setup_references()
        self._object_joint = {n: o.joints[0] for n, o in self.library.items()}
        bind_arm(self)
        self._home = np.array(self.robots[0].init_qpos, dtype=float)

    def _reset_internal(self):
        super()._reset_internal()
        self.clear()

    # --- posing -------------------------------------------------------------------------------
    @property
    def table_top(self) -> float:
        return float(self.table_offset[2])

    def clear(self) -> None:
        """Park every object below the floor, the arm at home with open fingers."""
        for k, (name, obj) in enumerate(self.library.items()):
            depth = PARKING_DEPTH - obj.top_offset[2]  # its top under the floor
            self.set_pose(name, (-0.6 + 0.25 * (k % 6), -0.3 + 0.3 * (k // 6), depth))
        self.set_arm(self._home)
        self._last_reach: np.ndarray | None = None
        self.set_fingers(0.08)
        self.sim.forward()
        self._home_rot = self.sim.data.site_xmat[self._grip_site].reshape(3, 3).copy()
        forward = self.grip_frame()[1][:, 0]
        self._home_heading = float(np.arctan2(forward[1], forward[0]))

    def set_pose(self, name: str, pos, rot: np.ndarray | None = None) -> None:
        """Put object ``name`` at world ``pos`` with rotation matrix ``rot`` (identity if None)."""
        quat = np.array([1.0, 0, 0, 0]) if rot is None else convert_quat(mat2quat(rot), "wxyz")
        self.sim.data.set_joint_qpos(self._object_joint[name], np.concatenate([pos, quat]))
        self.sim.data.set_joint_qvel(self._object_joint[name], np.zeros(6))

    def place_on_table(self, name: str, xy, yaw: float = 0.0, lift: float = 0.0) -> np.ndarray:
        """Stand object ``name`` at ``xy`` turned by ``yaw``, its bottom ``lift`` metres above the
        table top (on something else lying there); returns its position."""
        obj = self.library[name]
        pos = np.array([xy[0], xy[1], self.table_top + lift - obj.bottom_offset[2]])
        self.set_pose(name, pos, yaw_matrix(yaw))
        return pos

    def seat_person(self, name: str, x: float, side: int, turn: float = 0.0) -> np.ndarray:
        """Seat person ``name`` at the table's long edge on ``side`` (+1: world +y, -1: -y),
        ``x`` along it, facing the table (turned by ``turn`` radians); returns its position."""
        edge = self.table_full_size[1] / 2 + PERSON_EDGE
        pos = np.array([x, side * edge, 0.0])
        self.set_pose(name, pos, yaw_matrix(-side * np.pi / 2 + turn))
        return pos

    def seat_person_at_end(self, name: str, y: float, turn: float = 0.0) -> np.ndarray:
        """Seat person ``name`` at the table's far end (world +x), ``y`` across it, facing the
        robot (turned by ``turn`` radians), as the steppable tasks seat them; returns its
        position."""
        pos = np.array([self.table_full_size[0] / 2 + PERSON_EDGE, y, 0.0])
        self.set_pose(name, pos, yaw_matrix(np.pi + turn))
        return pos

    def set_arm(self, qpos) -> None:
        self.sim.data.qpos[self._arm_qpos] = qpos
        self.sim.data.qvel[self._arm_dofs] = 0.0

    def set_fingers(self, opening: float) -> None:
        """Open the fingers so that the pads' inner faces are ``opening`` metres apart."""
        m, d = self.sim.model._model, self.sim.data._data
        d.qpos[self._finger_qpos] = (0.0, 0.0)
        mujoco.mj_kinematics(m, d)
        closed = self.pad_gap()
        q = np.clip((opening - closed) / 2.0, 0.0, 0.04)
        d.qpos[self._finger_qpos] = (q, -q)
        mujoco.mj_kinematics(m, d)

    def pad_gap(self) -> float:
        """Distance between the inner faces of the finger pads (kinematics must be current)."""
        d = self.sim.data._data
        a, b = self._pads
        half = self.sim.model._model.geom_size[a][1]
        return float(np.linalg.norm(d.geom_xpos[a] - d.geom_xpos[b]) - 2 * half)

    def grip_position(self) -> np.ndarray:
        """World position of the grip site (kinematics must be current)."""
        return self.sim.data.site_xpos[self._grip_site].copy()

    def grip_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Midpoint between the pads and a frame (x forward, y across the fingers, z up)."""
        d = self.sim.data._data
        a, b = self._pads
        across = d.geom_xpos[a] - d.geom_xpos[b]
        across[2] = 0.0
        y = across / np.linalg.norm(across)
        z = np.array([0.0, 0.0, 1.0])
        return (d.geom_xpos[a] + d.geom_xpos[b]) / 2.0, np.column_stack([np.cross(y, z), y, z])

    def down_rotation(self, heading: float) -> np.ndarray:
        """The grip site pointing down, ``grip_frame``'s x axis along world angle ``heading``."""
        return yaw_matrix(heading - self._home_heading) @ self._home_rot

    def reach(self, pos, heading: float = 0.0, iterations: int = 200) -> float:
        """Inverse kinematics: put the grip site at ``pos``, pointing down, facing ``heading``.

        Damped least squares, warm-started from the last pose this scene reached (``clear``
        forgets it; a sampler's next pose is usually a few centimetres away) and from the home
        configuration when that fails; returns the remaining position error (metres). The arm
        stays at the last configuration tried.
        """
        if self._last_reach is not None:
            err = self._solve(pos, heading, self._last_reach, iterations)
            if err <= REACHED:
                return err
        return self._solve(pos, heading, self._home, iterations)

    def _solve(self, pos, heading: float, start: np.ndarray, iterations: int) -> float:
        m, d = self.sim.model._model, self.sim.data._data
        target_rot = self.down_rotation(heading)
        q = start.copy()
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        dq = np.zeros(6)
        err, history = np.inf, []
        for _ in range(iterations):
            d.qpos[self._arm_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e = np.concatenate(
                [
                    np.asarray(pos) - d.site_xpos[self._grip_site],
                    orientation_error(target_rot, d.site_xmat[self._grip_site].reshape(3, 3)),
                ]
            )
            err, turn = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            history.append(err + turn)
            if err < 1e-4 and turn < TURN_TOLERANCE:
                break
            if len(history) > 20 and history[-21] - history[-1] < 1e-4:
                break  # no progress in 20 iterations: as close as the joint limits let it get

            mujoco.mj_jacSite(m, d, jacp, jacr, self._grip_site)
            jac = np.vstack([jacp[:, self._arm_dofs], jacr[:, self._arm_dofs]])
            # a step towards home in the null space keeps the arm away from its joint limits:
            # q += v + J^T (J J^T + l I)^-1 (e - J v), v = k (home - q)
            v = NULL_GAIN * (self._home - q)
            gram = jac @ jac.T + 1e-4 * np.eye(6)  # MuJoCo's Cholesky: no BLAS threads to wait on
            mujoco.mju_cholFactor(gram, 0.0)
            mujoco.mju_cholSolve(dq, gram, e - jac @ v)
            q = np.clip(q + v + jac.T @ dq, self._arm_range[:, 0], self._arm_range[:, 1])
        d.qvel[self._arm_dofs] = 0.0
        if err <= REACHED:
            self._last_reach = q.copy()
        return err

    def hold(self, name: str, pos, heading: float = 0.0) -> None:
        """Put the grip site at ``pos`` (pointing down) and close the fingers on object ``name``.

        The object's grasp point goes between the pads, its local y across the fingers, its
        local x along world angle ``heading``; the pads press 1.5 mm into it, so MuJoCo reports
        contacts.
        """
        obj = self.library[name]
        if obj.grasp_width is None:
            raise ValueError(f"{name} ({obj.category}) cannot be grasped")
        err = self.reach(pos, heading)
        if err > REACHED:
            raise UnreachableError(f"target {np.round(pos, 3).tolist()} is out of the arm's reach")
        self.set_fingers(obj.grasp_width - 0.003)
        centre, rot = self.grip_frame()
        self.set_pose(name, centre - rot @ obj.grasp_point, rot)


# the cameras of the scene: its own, the table arena's four and the Panda's two
CAMERAS = (
    "tableview",
    "frontview",
    "birdview",
    "agentview",
    "sideview",
    "robot0_robotview",
    "robot0_eye_in_hand",
)


DEFAULT_CAMERAS = ("tableview", "agentview")


def make_scene_env(
    cameras: Sequence[str] = DEFAULT_CAMERAS, size: int = 128, seed: int | None = None
) -> SafetySceneEnv:
    """Build the scene env once; ``sample_scene`` then poses it for any task.

    The first camera is the scene's ``occlusion_camera``: the view the occlusion task's
    scenes are posed for, and the one its ``occluded`` atoms are about.

    >>> env = make_scene_env(("tableview", "agentview"), size=128, seed=0)  # doctest: +SKIP
    >>> env.scene_cameras, env.occlusion_camera  # doctest: +SKIP
    (('tableview', 'agentview'), 'tableview')
    """
    cameras = tuple(cameras)
    if not cameras:
        raise ValueError("give at least one camera")
    if missing := [c for c in cameras if c not in CAMERAS]:
        raise ValueError(f"unknown camera(s) {missing}; this scene has {list(CAMERAS)}")
    if size < 16:
        raise ValueError(f"size must be at least 16 pixels, got {size}")
    env = robosuite.make(
        "SafetySceneEnv",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=False,
        camera_names=list(cameras),
        camera_heights=size,
        camera_widths=size,
        seed=seed,
    )
    env.reset()
    env.scene_cameras, env.scene_size, env.occlusion_camera = cameras, size, cameras[0]
    return env
